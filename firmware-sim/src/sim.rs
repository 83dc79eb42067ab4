//! The simulated world around the firmware: the plant integrated at a finer step than the
//! control period, the sensors (ADC quantisation, noise, latency) and the actuator (saturation,
//! rate limit), faults, and the bookkeeping of every episode.

use envs::{AnyEnv, Model};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::firmware::{BootError, Fallback, FilterKind, Firmware};
use crate::pil::{Pil, PilError, Target};
use crate::report::{
    EpisodeTrace, FaultReport, InstructionStats, PilReport, QpRecorder, REFERENCE_TOLERANCE,
    Report, ReturnRecorder,
};
use crate::scenario::{Fault, Resolved};
use crate::timing::TickCost;
use crate::world::World;
use deployment::cost::OpCount;

/// What a run needs besides the scenario.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// Episodes to run.
    pub episodes: u32,
    /// The filter.
    pub filter: FilterKind,
    /// Seed of initial states and sensor noise.
    pub seed: u64,
    /// Print a line on stderr every few seconds of a long run.
    pub progress: bool,
    /// Run the control task in the loop on this target too, and check it agrees.
    pub target: Option<Target>,
}

/// Seconds between progress lines of a long run.
const PROGRESS_EVERY_S: f64 = 5.0;

/// A run could not start.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The firmware refused the policy file, and the scenario did not expect it to.
    #[error("{0}")]
    Boot(#[from] BootError),
    /// The plant rejected a state (a non-finite integration).
    #[error("plant: {0}")]
    Plant(envs::EnvError),
    /// The target could not be run, or answered out of step.
    #[error("{0}")]
    Pil(#[from] PilError),
    /// The target booted a bundle the simulated firmware refused, or refused one it booted.
    #[error("the target and the simulated firmware disagree at boot: {0}")]
    BootDisagrees(String),
    /// The episode count is zero: a run that checks nothing is not a pass.
    #[error("--episodes must be at least 1")]
    NoEpisodes,
    /// A `corrupt_policy` fault names a byte beyond the policy file.
    #[error("corrupt_policy.byte {byte} is beyond the {len}-byte policy file")]
    CorruptByteOutside {
        /// The fault's byte offset.
        byte: usize,
        /// The file's length.
        len: usize,
    },
}

/// The continuous plant: the `envs` model's `x_dot = f(x) + g(x) u`, integrated with RK4 at
/// `dt`; after each step the plant's own limits (cartpole's rail stop) are applied.
pub struct ContinuousPlant<M = AnyEnv> {
    env: M,
    obs: Vec<f32>,
}

impl<M: Model> ContinuousPlant<M> {
    /// A plant in the given initial state.
    pub fn new(env: M, state: &[f64]) -> Result<Self, RunError> {
        let spec = env.spec();
        let mut plant = ContinuousPlant {
            env,
            obs: vec![0.0; spec.obs_dim],
        };
        plant.set(state)?;
        Ok(plant)
    }

    fn set(&mut self, state: &[f64]) -> Result<(), RunError> {
        self.env
            .reset_to_state(state, &mut self.obs)
            .map_err(RunError::Plant)
    }

    /// The plant's reward for a tick from `before` to its current state under `u`, if its
    /// reward is a function of those.
    pub fn reward(&self, before: &[f64], u: f64) -> Option<f64> {
        self.env.step_reward(before, &[u as f32], self.state())
    }

    /// The true state.
    pub fn state(&self) -> &[f64] {
        self.env.state()
    }

    /// Integrates one RK4 step of `dt` seconds under the input `u`.
    pub fn step(&mut self, u: &[f64], dt: f64) -> Result<(), RunError> {
        let mut next = self.state().to_vec();
        if let Some(model) = self.env.control_affine() {
            envs::rk4_control_affine(model, &mut next, u, dt);
        }
        self.set(&next)
    }
}

/// Quantises a reading to a `bits`-bit ADC over `[low, high]` (saturating at the ends).
///
/// ```
/// assert_eq!(firmware_sim::sim::adc(0.3, 1, 0.0, 1.0), 0.0);
/// assert_eq!(firmware_sim::sim::adc(7.0, 12, -1.0, 1.0), 1.0);
/// ```
pub fn adc(v: f64, bits: u32, low: f64, high: f64) -> f64 {
    let levels = f64::from((1u32 << bits) - 1);
    let code = ((v - low) / (high - low) * levels)
        .round()
        .clamp(0.0, levels);
    low + code * (high - low) / levels
}

/// Runs the scenario's episodes with the policy file's bytes and gathers the report.
pub fn run<M: Model>(
    scenario: &Resolved<M>,
    policy_bytes: &[u8],
    options: &RunOptions,
) -> Result<Report, RunError> {
    let sc = &scenario.scenario;
    if options.episodes == 0 {
        return Err(RunError::NoEpisodes);
    }
    let mut bytes = policy_bytes.to_vec();
    let corrupt = scenario.corrupt_policy;
    if let Some((byte, mask)) = corrupt {
        let len = bytes.len();
        *bytes
            .get_mut(byte)
            .ok_or(RunError::CorruptByteOutside { byte, len })? ^= mask;
    }
    let mut report = Report::new(scenario, options.filter, options.episodes, options.seed);
    let config = scenario.deployment_bytes(options.filter != FilterKind::None);
    let local = Firmware::<M>::boot(&bytes, &config, options.filter);
    let mut pil = match &options.target {
        Some(t) => match (Pil::start(t, &bytes, &config), &local) {
            (Ok(p), Ok(_)) => Some((p, t)),
            (Err(PilError::Refused(_)), Err(_)) => None,
            (Err(PilError::Refused(e)), Ok(_)) => return Err(RunError::BootDisagrees(e)),
            (Ok(_), Err(e)) => return Err(RunError::BootDisagrees(e.to_string())),
            (Err(e), _) => return Err(e.into()),
        },
        None => None,
    };
    let mut firmware = match local {
        Ok(fw) => fw,
        // A corrupted file must never run; whichever check catches it is a refusal.
        Err(e) if corrupt.is_some() => {
            report.refused_boot(&e.to_string());
            return Ok(report);
        }
        Err(e) => return Err(e.into()),
    };
    let mut instructions =
        hdrhistogram::Histogram::<u64>::new(3).expect("3 significant digits is valid");
    let (mut pil_ticks, mut mismatched, mut first_mismatch, mut pil_misses) =
        (0u64, 0u64, None, 0u64);
    if corrupt.is_some() {
        report.check(
            "a corrupted policy file is refused at boot",
            Some("the corrupted policy file was accepted at boot".into()),
        );
    }
    report.policy_env = firmware.policy().env().to_string();

    let filtered = options.filter != FilterKind::None && !scenario.barriers().is_empty();
    let plant = scenario.env.spec().name;
    let cost = TickCost::model(
        OpCount::of(firmware.policy().header()),
        &sc.mcu,
        filtered,
        sc.control_period_s,
        plant,
    );
    report.timing = Some(cost);

    let spec = scenario.env.spec();
    let mut qp = QpRecorder::default();
    let mut returns = ReturnRecorder::default();
    let mut worst: Option<(f64, f64, EpisodeTrace)> = None;
    let mut faults: Vec<FaultReport> = scenario
        .faults
        .iter()
        .map(|f| FaultReport::new(f.fault.clone()))
        .collect();
    let started = std::time::Instant::now();
    let mut last_progress = 0.0;

    for episode in 0..options.episodes {
        let elapsed = started.elapsed().as_secs_f64();
        if options.progress && elapsed - last_progress >= PROGRESS_EVERY_S {
            last_progress = elapsed;
            eprintln!(
                "firmware-sim: episode {episode}/{} ({elapsed:.0} s)",
                options.episodes
            );
        }
        let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
        rng.set_stream(u64::from(episode));
        let mut world = World::start(scenario, scenario.env.clone(), rng)?;
        firmware.reset();
        if let Some((p, _)) = pil.as_mut() {
            p.reset()?;
        }
        let mut trace = EpisodeTrace::new(episode, spec.state_dim);
        let (mut ep_worst, mut ep_correction) = (0.0f64, 0.0f64);
        // The task's return (the plant's own reward at each tick), where it has one.
        let mut episode_return = Some(0.0f64);

        for tick in 0..sc.ticks {
            let sensed = world.sense();
            for (fi, on) in sensed.active.iter().enumerate() {
                faults[fi].active_ticks += u64::from(*on);
            }
            let sample = sensed.sample;
            let out = firmware.tick(sample.as_deref());
            // The deadline: for the core in the loop, its measured instructions at its clock;
            // otherwise the scenario's target's timing model.
            let mut missed = cost.misses();
            if let Some((p, t)) = pil.as_mut() {
                let remote = p.tick(sample.as_deref())?;
                pil_ticks += 1;
                let _ = instructions.record(remote.instructions);
                missed = t.spec.tick_us(remote.instructions) > cost.budget_us;
                pil_misses += u64::from(missed);
                let agrees = remote.command.to_bits() == out.u_command.to_bits()
                    && remote.policy_action.to_bits() == out.u_policy.to_bits()
                    && remote.status == out.status.0;
                if !agrees {
                    mismatched += 1;
                    first_mismatch.get_or_insert_with(|| {
                        format!(
                            "episode {episode} tick {tick}: target command {} status {:#06x}, simulated {} status {:#06x}",
                            remote.command, remote.status, out.u_command, out.status.0
                        )
                    });
                }
            }

            let u = world.actuate(out.u_command);

            // Bookkeeping for the tick.
            if let Some(s) = out.qp {
                qp.record(s.micros, s.iterations);
            }
            if let Some(d) = out.embedded_diff {
                let bound = out.margin + REFERENCE_TOLERANCE;
                report.embedded_max_diff = report.embedded_max_diff.max(d);
                report.embedded_max_bound = report.embedded_max_bound.max(bound);
                report.embedded_beyond_bound += u64::from(d > bound);
            }
            if out.predicted {
                report.predicted_ticks += 1;
            }
            if out.fallback.is_some() {
                report.fallback_ticks += 1;
                if out.fallback == Some(Fallback::Filter) {
                    report.filter_failures += 1;
                }
            } else {
                report.policy_ticks += 1;
            }
            if out.fallback.is_none() && out.intervened {
                report.interventions += 1;
                let correction =
                    (out.u_command - out.u_policy.clamp(out.bounds[0], out.bounds[1])).abs();
                report.largest_correction = report.largest_correction.max(correction);
                ep_correction = ep_correction.max(correction);
            }
            if out.infeasible {
                report.infeasible_ticks += 1;
            }
            if missed {
                report.deadline_misses += 1;
            }

            // The plant between this tick and the next, checked at every integration step.
            let step = world.advance()?;
            let tick_violation = step.violation.max(0.0);
            if step.violation > report.worst_violation {
                report.worst_violation = step.violation;
                report.worst_violation_bound = step.violated;
            }
            if tick_violation > 0.0 {
                report.violations += 1;
                ep_worst = ep_worst.max(tick_violation);
            }
            episode_return = episode_return.zip(step.reward).map(|(sum, r)| sum + r);
            for (fi, f) in scenario.faults.iter().enumerate() {
                // A bad reading reaches the firmware `latency_ticks` after it was taken.
                let seen = match f.fault {
                    Fault::NonFiniteSensor { .. } | Fault::StuckSensor { .. } => tick
                        .checked_sub(sc.sensor.latency_ticks)
                        .is_some_and(|t| f.active(t)),
                    _ => f.active(tick),
                };
                if seen {
                    if out.fallback.is_some() {
                        faults[fi].safe_action_ticks += 1;
                    }
                    if out.predicted {
                        faults[fi].predicted_ticks += 1;
                    }
                    if tick_violation > 0.0 {
                        faults[fi].violations += 1;
                    }
                }
            }
            trace.push(
                tick as f64 * sc.control_period_s,
                world.state(),
                out.u_policy,
                out.u_command,
                u,
            );
        }
        if let Some(r) = episode_return {
            returns.record(r);
        }
        if ep_worst > 0.0 {
            report.violation_episodes += 1;
        }
        let better = match &worst {
            None => true,
            Some((w, c, _)) => (ep_worst, ep_correction) > (*w, *c),
        };
        if better {
            worst = Some((ep_worst, ep_correction, trace));
        }
    }
    report.pil = pil.map(|(_, t)| PilReport {
        target: format!("qemu:{}", t.spec.machine),
        ticks: pil_ticks,
        mismatched_ticks: mismatched,
        first_mismatch,
        instructions: InstructionStats::of(&instructions),
        clock_hz: t.spec.clock_hz,
        worst_tick_us: t.spec.tick_us(instructions.max()),
        budget_us: cost.budget_us,
        deadline_misses: pil_misses,
        // The model of the target the ticks ran on, not the scenario's.
        model_tick_cycles: TickCost::model(
            cost.ops,
            &crate::scenario::Mcu {
                target: t.spec.machine.to_string(),
                clock_hz: None,
                budget_fraction: sc.mcu.budget_fraction,
            },
            filtered,
            sc.control_period_s,
            plant,
        )
        .cycles
        .tick_cycles,
        wall_s: started.elapsed().as_secs_f64(),
    });
    (report.tick_instructions, report.tick_instructions_from) = match &report.pil {
        Some(p) => (p.instructions.map(|i| i.max as f64), Some(p.target.clone())),
        None => (
            Some(cost.cycles.tick_cycles),
            Some(format!("model:{}", sc.mcu.target)),
        ),
    };
    if let Some(target) = crate::targets::find(&sc.mcu.target)
        && let Ok(f) = crate::fit::footprint(target, plant, policy_bytes.len() as u64)
    {
        (report.flash_bytes, report.ram_bytes) = (Some(f.flash_bytes), Some(f.ram_bytes));
    }
    report.task_return = returns.stats();
    report.qp = qp.stats();
    report.qp_p99_us = report.qp.as_ref().map(|q| q.p99_us);
    report.faults = faults;
    report.worst = worst.map(|(_, _, t)| t);
    report.finish();
    Ok(report)
}
