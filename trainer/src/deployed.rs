//! Training on what ships: a plant seen through a deployment (`trainer train --deployment
//! S`, a `firmware-sim` scenario). Each step is one control tick of the deployment: the
//! world of `firmware_sim::world` (sensor noise, ADC quantisation, latency, the actuator's
//! range and slew, the plant integrated between ticks) around the control task of
//! `controller::ControlLoop` (the sample checks, the estimator, switchably the embedded safety
//! filter), with the network being trained as its policy. The agent observes what the
//! policy observes on the microcontroller (the estimate's observation), its action is the
//! policy's proposal (what the replay stores), and the reward is the plant's minus the
//! filter's correction, penalised (after Pizarro Bejarano, Brunke and Schoellig, RA-L 2024,
//! "Safety Filtering While Training": filter the training actions, penalise the correction,
//! store the proposed action).
//!
//! The same code as `firmware-sim run`: not a copy of it (tests/tests/deployed_training.rs
//! checks the bits of a recorded episode).
//!
//! ```
//! use trainer::deployed::{DeployedEnv, DeployedTraining};
//! use trainer::environment::TrainEnv;
//! let task = DeployedTraining::load("pendulum").unwrap();
//! let mut env = DeployedEnv::new(&task).unwrap();
//! let mut obs = vec![0.0f32; env.spec().obs_dim];
//! env.reset(Some(0), &mut obs).unwrap();
//! let step = env.step(&[0.5], &mut obs).unwrap();
//! assert!(step.reward <= 0.0 && !step.done());
//! ```

use std::sync::Mutex;

use controller::{ControlLoop, Status};
use deployment::mcu;
use envs::{AnyEnv, Spec, Step};
use firmware_sim::scenario::{Resolved, Scenario};
use firmware_sim::world::World;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::environment::{EnvFailure, TrainEnv};

/// The correction penalty's weight by default: the reward loses this much per tick for a
/// correction of the whole actuator half-range (squared, so a small correction costs little).
pub const DEFAULT_CORRECTION_PENALTY: f64 = 1.0;

/// A deployment to train through: the scenario (its TOML text, kept whole so that a resumed
/// run sees the same bytes), whether the safety filter is in the loop, and the correction
/// penalty's weight.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeployedTraining {
    /// What `--deployment` named: a built-in scenario or a file.
    pub source: String,
    /// The scenario's TOML text.
    pub scenario: String,
    /// The embedded safety filter in the training loop (the MCU's closed form).
    #[serde(default = "yes")]
    pub filter: bool,
    /// Weight of the filter's correction in the reward: `-w ((u_filtered - u_proposed) /
    /// half_range)^2` per tick.
    #[serde(default = "default_penalty")]
    pub correction_penalty: f64,
}

fn yes() -> bool {
    true
}

fn default_penalty() -> f64 {
    DEFAULT_CORRECTION_PENALTY
}

/// Why a deployment cannot be trained through.
#[derive(Debug, thiserror::Error)]
pub enum DeployedError {
    /// The scenario does not load or resolve.
    #[error("--deployment: {0}")]
    Scenario(String),
    /// The scenario's deployment does not boot the control task.
    #[error("--deployment: the control task refuses the deployment: {0}")]
    Boot(String),
    /// The scenario's plant is not the run's environment.
    #[error("--deployment is for {scenario}, the run trains on {env}")]
    WrongPlant {
        /// The scenario's plant.
        scenario: String,
        /// The run's environment.
        env: String,
    },
    /// The penalty weight is negative or not finite.
    #[error("--correction-penalty must be finite and at least 0, got {0}")]
    Penalty(f64),
}

impl DeployedTraining {
    /// A built-in scenario by name or a TOML file, with the filter in the loop and the
    /// default penalty.
    pub fn load(name_or_path: &str) -> Result<Self, DeployedError> {
        let text =
            Scenario::text(name_or_path).map_err(|e| DeployedError::Scenario(e.to_string()))?;
        let task = DeployedTraining {
            source: name_or_path.to_string(),
            scenario: text,
            filter: true,
            correction_penalty: DEFAULT_CORRECTION_PENALTY,
        };
        task.check()?;
        Ok(task)
    }

    /// Everything checked: the scenario resolves, its deployment boots, the weight is usable.
    pub fn check(&self) -> Result<(), DeployedError> {
        if !self.correction_penalty.is_finite() || self.correction_penalty < 0.0 {
            return Err(DeployedError::Penalty(self.correction_penalty));
        }
        resolved(self).map(|_| ())
    }

    /// The plant the scenario flies, by its `envs` name.
    pub fn plant(&self) -> Result<&'static str, DeployedError> {
        Ok(resolved(self)?.scenario.env.spec().name)
    }
}

/// What one deployment resolves to, made once per process: the scenario (which the worlds
/// borrow), the control task as booted and reset, and the spec a step of it has.
struct Resolution {
    scenario: &'static Resolved,
    task: ControlLoop<{ mcu::QUEUE }, AnyEnv>,
    spec: &'static Spec,
}

type Cached = (String, bool, &'static Resolution);

/// Every deployment resolved so far (a handful per process: runs, evaluations, sweeps).
static RESOLVED: Mutex<Vec<Cached>> = Mutex::new(Vec::new());

fn resolved(task: &DeployedTraining) -> Result<&'static Resolution, DeployedError> {
    let mut cache = RESOLVED.lock().unwrap_or_else(|e| e.into_inner());
    if let Some((_, _, r)) = cache
        .iter()
        .find(|(text, filter, _)| *text == task.scenario && *filter == task.filter)
    {
        return Ok(r);
    }
    let scenario = Scenario::parse(&task.scenario)
        .and_then(Scenario::resolve)
        .map_err(|e| DeployedError::Scenario(e.to_string()))?;
    let bytes = scenario.deployment_bytes(task.filter);
    let (config, model) = deployment::decode_with::<AnyEnv>(&bytes)
        .map_err(|e| DeployedError::Boot(e.to_string()))?;
    let control =
        ControlLoop::new(config, model).map_err(|e| DeployedError::Boot(e.to_string()))?;
    let plant = scenario.env.spec();
    let sc = &scenario.scenario;
    let spec = Spec {
        max_episode_steps: sc.ticks,
        dt: sc.control_period_s,
        ..*plant
    };
    // Leaked on purpose: one per distinct deployment in the process, borrowed by every world.
    let r: &'static Resolution = Box::leak(Box::new(Resolution {
        scenario: Box::leak(Box::new(scenario)),
        task: control,
        spec: Box::leak(Box::new(spec)),
    }));
    cache.push((task.scenario.clone(), task.filter, r));
    Ok(r)
}

/// The plant through a deployment, as a [`TrainEnv`]: one step per control tick.
pub struct DeployedEnv {
    resolution: &'static Resolution,
    penalty: f64,
    task: ControlLoop<{ mcu::QUEUE }, AnyEnv>,
    world: World<'static, AnyEnv>,
    /// The sample the sensors delivered for the tick the agent acts on next.
    sample: Option<Vec<f64>>,
    seed: u64,
    /// Episodes started since the seed was set.
    episode: u64,
    /// This episode's actions: with the seed and the episode, all a snapshot needs.
    actions: Vec<f32>,
}

/// A [`DeployedEnv`] mid-episode: it is rebuilt by replaying the episode's actions.
#[derive(Serialize, Deserialize)]
struct Snapshot {
    seed: u64,
    episode: u64,
    actions: Vec<f32>,
}

impl DeployedEnv {
    /// A fresh environment for the deployment.
    pub fn new(task: &DeployedTraining) -> Result<Self, DeployedError> {
        task.check()?;
        let resolution = resolved(task)?;
        let scenario = resolution.scenario;
        let world = World::start(scenario, scenario.env.clone(), ChaCha8Rng::seed_from_u64(0))
            .map_err(|e| DeployedError::Scenario(e.to_string()))?;
        let mut env = DeployedEnv {
            resolution,
            penalty: task.correction_penalty,
            task: resolution.task.clone(),
            world,
            sample: None,
            seed: 0,
            episode: 0,
            actions: Vec::new(),
        };
        let mut obs = vec![0.0f32; resolution.spec.obs_dim];
        env.start(&mut obs)
            .map_err(|e| DeployedError::Scenario(e.to_string()))?;
        Ok(env)
    }

    /// The environment a [`TrainEnv::snapshot`] was taken of.
    pub fn restore(task: &DeployedTraining, snapshot: &[u8]) -> Result<Self, EnvFailure> {
        let bad = |why: String| EnvFailure::Snapshot {
            name: format!("the deployment {}", task.source),
            why,
        };
        let s: Snapshot = postcard::from_bytes(snapshot).map_err(|e| bad(e.to_string()))?;
        let mut env = DeployedEnv::new(task).map_err(|e| bad(e.to_string()))?;
        let mut obs = vec![0.0f32; env.spec().obs_dim];
        env.seed = s.seed;
        env.episode = s.episode.saturating_sub(1);
        env.start(&mut obs)?;
        for a in &s.actions {
            env.step(&[*a], &mut obs)?;
        }
        Ok(env)
    }

    /// Starts the next episode of the seed.
    fn start(&mut self, obs: &mut [f32]) -> Result<(), EnvFailure> {
        let scenario = self.resolution.scenario;
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        rng.set_stream(self.episode);
        self.episode += 1;
        self.world = World::start(scenario, scenario.env.clone(), rng).map_err(plant)?;
        self.task = self.resolution.task.clone();
        self.actions.clear();
        let mut reward = 0.0;
        self.sense_until_observed(obs, &mut reward)?;
        Ok(())
    }

    /// Senses the next tick and, while the control task has no estimate to act on (the
    /// sensor's latency at the start), runs its ticks without the agent (the safe action),
    /// adding their reward; whether the episode ended meanwhile.
    fn sense_until_observed(
        &mut self,
        obs: &mut [f32],
        reward: &mut f64,
    ) -> Result<bool, EnvFailure> {
        let ticks = self.resolution.scenario.scenario.ticks;
        loop {
            if self.world.tick() >= ticks {
                return Ok(true);
            }
            let sample = self.world.sense().sample;
            // What the policy would see this tick: the control task's first half on a copy.
            let mut probe = self.task.clone();
            let mut seen = false;
            probe.tick_with(sample.as_deref(), |o, _| {
                obs.copy_from_slice(o);
                seen = true;
                false
            });
            if seen {
                self.sample = sample;
                return Ok(false);
            }
            let tick = self.task.tick_with(sample.as_deref(), |_, _| false);
            *reward += self.apply(&tick, None)?;
        }
    }

    /// The tick's command through the actuator and the plant over the tick: its reward, less
    /// the correction penalty when the filter changed `proposed`.
    fn apply(&mut self, tick: &controller::Tick, proposed: Option<f64>) -> Result<f64, EnvFailure> {
        let sc = self.resolution.scenario;
        let half_range = 0.5 * (sc.actuator_high[0] - sc.actuator_low[0]);
        self.world.actuate(tick.command);
        let step = self.world.advance().map_err(plant)?;
        let mut reward = step.reward.unwrap_or(0.0);
        if let Some(u) = proposed
            && tick.status.has(Status::INTERVENED)
        {
            let correction = tick.command - u.clamp(tick.bounds[0], tick.bounds[1]);
            reward -= self.penalty * (correction / half_range).powi(2);
        }
        Ok(reward)
    }
}

fn plant(e: firmware_sim::sim::RunError) -> EnvFailure {
    match e {
        firmware_sim::sim::RunError::Plant(e) => EnvFailure::Refused(e),
        other => EnvFailure::Snapshot {
            name: "deployment".into(),
            why: other.to_string(),
        },
    }
}

impl TrainEnv for DeployedEnv {
    fn spec(&self) -> &'static Spec {
        self.resolution.spec
    }

    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) -> Result<(), EnvFailure> {
        if let Some(seed) = seed {
            self.seed = seed;
            self.episode = 0;
        }
        self.start(obs)
    }

    fn reset_to_state(&mut self, _state: &[f64], _obs: &mut [f32]) -> Result<(), EnvFailure> {
        Err(EnvFailure::NoState(
            "a deployment (its episodes start from the scenario's initial states)".into(),
        ))
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Result<Step, EnvFailure> {
        let [a] = *action else {
            return Err(EnvFailure::Refused(envs::EnvError::ActionLength {
                expected: 1,
                got: action.len(),
            }));
        };
        if !a.is_finite() {
            return Err(EnvFailure::Refused(envs::EnvError::NonFiniteAction));
        }
        let sample = self.sample.take();
        let tick = self.task.tick_with(sample.as_deref(), |_, out| {
            out[0] = a;
            true
        });
        let mut reward = self.apply(&tick, Some(f64::from(a)))?;
        self.actions.push(a);
        let done = self.sense_until_observed(obs, &mut reward)?;
        Ok(Step {
            reward,
            terminated: false,
            truncated: done,
        })
    }

    fn snapshot(&self) -> Vec<u8> {
        postcard::to_allocvec(&Snapshot {
            seed: self.seed,
            episode: self.episode,
            actions: self.actions.clone(),
        })
        .expect("a snapshot always serialises")
    }

    fn state(&self) -> Option<&[f64]> {
        Some(self.world.state())
    }
}
