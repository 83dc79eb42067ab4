//! The run's report: `report.json` (every figure) and `trajectory.png` (the worst episode).

use std::path::Path;

use plotters::prelude::*;
use serde::Serialize;

use crate::firmware::FilterKind;
use crate::scenario::{Fault, Resolved};
use crate::timing::TickCost;
use envs::Model;

/// Writing the report failed.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// The folder or a file could not be written.
    #[error("{path}: {source}")]
    Io {
        /// The path.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// The plot could not be drawn.
    #[error("trajectory.png: {0}")]
    Plot(String),
}

/// clarabel's solve times and iterations over every filtered tick.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct QpStats {
    /// Solves.
    pub solves: usize,
    /// Median solve time, µs (host).
    pub median_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
    /// Slowest, µs.
    pub max_us: f64,
    /// Median interior-point iterations.
    pub iterations_median: u32,
    /// Most iterations.
    pub iterations_max: u32,
}

/// Gathers clarabel's solve times and iterations tick by tick in fixed memory (histograms
/// with 3 significant digits), so a run of any length needs no per-tick storage.
#[derive(Clone, Debug)]
pub struct QpRecorder {
    nanos: hdrhistogram::Histogram<u64>,
    iterations: hdrhistogram::Histogram<u64>,
}

impl Default for QpRecorder {
    fn default() -> Self {
        let histogram =
            || hdrhistogram::Histogram::new(3).expect("3 significant digits is a valid precision");
        QpRecorder {
            nanos: histogram(),
            iterations: histogram(),
        }
    }
}

impl QpRecorder {
    /// Records one solve.
    pub fn record(&mut self, micros: f64, iterations: u32) {
        // Auto-resizing histograms accept any u64; a solve of more than 584 years saturates.
        let _ = self.nanos.record((micros * 1e3).round().max(0.0) as u64);
        let _ = self.iterations.record(u64::from(iterations));
    }

    /// Statistics of the solves (none if there were none).
    ///
    /// ```
    /// let mut r = firmware_sim::report::QpRecorder::default();
    /// assert!(r.stats().is_none());
    /// for (us, it) in [(2.0, 7), (1.0, 8), (1.5, 9)] {
    ///     r.record(us, it);
    /// }
    /// let s = r.stats().unwrap();
    /// // Exact below 2.048 us; within 0.1% (3 significant digits) above.
    /// assert_eq!((s.solves, s.median_us, s.max_us, s.iterations_max), (3, 1.5, 2.0, 9));
    /// ```
    pub fn stats(&self) -> Option<QpStats> {
        if self.nanos.is_empty() {
            return None;
        }
        let us = |q: f64| self.nanos.value_at_quantile(q) as f64 / 1e3;
        Some(QpStats {
            solves: self.nanos.len() as usize,
            median_us: us(0.5),
            p99_us: us(0.99),
            max_us: self.nanos.max() as f64 / 1e3,
            iterations_median: self.iterations.value_at_quantile(0.5) as u32,
            iterations_max: self.iterations.max() as u32,
        })
    }
}

/// The processor-in-the-loop run: the target's agreement with the simulated firmware, and the
/// instructions it measured per tick beside the timing model's estimate.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PilReport {
    /// `qemu:<machine>`.
    pub target: String,
    /// Ticks the target computed.
    pub ticks: u64,
    /// Ticks whose command, policy action or status word differed in any bit from the
    /// simulated firmware's.
    pub mismatched_ticks: u64,
    /// The first mismatch, if any.
    pub first_mismatch: Option<String>,
    /// Instructions per tick of the control task on the target (QEMU `-icount`, SysTick).
    pub instructions: Option<InstructionStats>,
    /// The core's clock the ticks are timed at, Hz (its board's, `firmware_sim::targets`).
    pub clock_hz: u32,
    /// The longest tick at that clock, microseconds (one instruction per cycle).
    pub worst_tick_us: f64,
    /// The tick's budget, microseconds.
    pub budget_us: f64,
    /// Ticks longer than the budget on this core: the run's deadline misses.
    pub deadline_misses: u64,
    /// The timing model's estimate of a tick, in cycles (one instruction per cycle would make
    /// them equal).
    pub model_tick_cycles: f64,
    /// Wall-clock seconds of the run in the loop.
    pub wall_s: f64,
}

/// One check a run makes: its name and, if it failed, why. `report.json` lists them, and
/// `--junit` writes them as test cases.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Check {
    /// What was checked.
    pub name: String,
    /// Why it failed (None: it held).
    pub failure: Option<String>,
}

/// Instructions per tick: minimum, median, 99th percentile, maximum.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct InstructionStats {
    /// Fewest.
    pub min: u64,
    /// Median.
    pub median: u64,
    /// 99th percentile.
    pub p99: u64,
    /// Most.
    pub max: u64,
}

impl InstructionStats {
    /// Statistics of a histogram of instruction counts (none if it is empty).
    pub fn of(h: &hdrhistogram::Histogram<u64>) -> Option<InstructionStats> {
        (!h.is_empty()).then(|| InstructionStats {
            min: h.min(),
            median: h.value_at_quantile(0.5),
            p99: h.value_at_quantile(0.99),
            max: h.max(),
        })
    }
}

/// Gathers episode returns in fixed memory (Welford's running mean and variance), so a run of
/// any length keeps nothing per episode.
#[derive(Clone, Copy, Debug, Default)]
pub struct ReturnRecorder {
    count: u64,
    mean: f64,
    m2: f64,
    min: f64,
}

impl ReturnRecorder {
    /// Records one episode's return.
    pub fn record(&mut self, r: f64) {
        self.min = if self.count == 0 { r } else { self.min.min(r) };
        self.count += 1;
        let delta = r - self.mean;
        self.mean += delta / self.count as f64;
        self.m2 += delta * (r - self.mean);
    }

    /// Statistics of the returns (none if there were none).
    ///
    /// ```
    /// let mut r = firmware_sim::report::ReturnRecorder::default();
    /// assert!(r.stats().is_none());
    /// r.record(1.0);
    /// r.record(3.0);
    /// let s = r.stats().unwrap();
    /// assert_eq!((s.mean, s.std, s.min), (2.0, 1.0, 1.0));
    /// ```
    pub fn stats(&self) -> Option<ReturnStats> {
        (self.count > 0).then(|| ReturnStats {
            mean: self.mean,
            std: (self.m2 / self.count as f64).sqrt(),
            min: self.min,
        })
    }
}

/// The task's return over the episodes: the plant's own reward summed over each episode's
/// ticks (the same reward the trainer's evaluation sums), so a filter's cost to the task
/// shows beside its violations.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ReturnStats {
    /// Mean episode return.
    pub mean: f64,
    /// Population standard deviation.
    pub std: f64,
    /// Worst episode.
    pub min: f64,
}

/// One injected fault and what the firmware did while it acted.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FaultReport {
    /// The fault as the scenario gives it.
    pub fault: Fault,
    /// Ticks it was active (over all episodes).
    pub active_ticks: u64,
    /// Of those, ticks on which the firmware applied its safe action.
    pub safe_action_ticks: u64,
    /// Of those, ticks on which the firmware acted on predicted channels.
    pub predicted_ticks: u64,
    /// Of those, ticks with a bound violated.
    pub violations: u64,
}

impl FaultReport {
    /// An empty record of a fault.
    pub fn new(fault: Fault) -> Self {
        FaultReport {
            fault,
            active_ticks: 0,
            safe_action_ticks: 0,
            predicted_ticks: 0,
            violations: 0,
        }
    }
}

/// The time series of one episode, for the plot.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct EpisodeTrace {
    /// Episode index.
    pub episode: u32,
    /// Time, s.
    pub t: Vec<f64>,
    /// True state per component, after each tick.
    pub states: Vec<Vec<f64>>,
    /// The policy's action (NaN when it did not run).
    pub u_policy: Vec<f64>,
    /// The firmware's command (filtered).
    pub u_command: Vec<f64>,
    /// What the actuator delivered.
    pub u_applied: Vec<f64>,
}

impl EpisodeTrace {
    /// An empty trace.
    pub fn new(episode: u32, state_dim: usize) -> Self {
        EpisodeTrace {
            episode,
            states: vec![Vec::new(); state_dim],
            ..Default::default()
        }
    }

    /// Records one tick.
    pub fn push(&mut self, t: f64, state: &[f64], u_policy: f64, u_command: f64, u_applied: f64) {
        self.t.push(t);
        for (s, v) in self.states.iter_mut().zip(state) {
            s.push(*v);
        }
        self.u_policy.push(u_policy);
        self.u_command.push(u_command);
        self.u_applied.push(u_applied);
    }
}

/// Whether the firmware booted.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Boot {
    /// It accepted the policy and ran.
    pub ok: bool,
    /// Why it refused, if it did.
    pub error: Option<String>,
}

/// How closely clarabel's interior-point answer matches the exact QP's (its tolerances are
/// set for agreement to 1e-6, `qp.rs`), in the action's units: the part of the embedded
/// filter's bound that is the reference's, not the filter's.
pub const REFERENCE_TOLERANCE: f64 = 1e-6;

/// Everything a run measured. `passed` is false, with reasons in `failures`, if any bound was
/// violated, a deadline was missed where the scenario forbids it, or a corrupted policy booted.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Report {
    /// Scenario name.
    pub scenario: String,
    /// The plant.
    pub plant: String,
    /// The environment the policy was trained on.
    pub policy_env: String,
    /// The filter.
    pub filter: FilterKind,
    /// Episodes run.
    pub episodes: u32,
    /// Control ticks per episode.
    pub ticks_per_episode: u32,
    /// Control period, s.
    pub control_period_s: f64,
    /// Seed.
    pub seed: u64,
    /// Boot result.
    pub boot: Boot,
    /// Ticks with any bound violated (checked at every plant integration step).
    pub violations: u64,
    /// Episodes with any violation.
    pub violation_episodes: u32,
    /// Largest violation, in the bound's units.
    pub worst_violation: f64,
    /// Which bound it was.
    pub worst_violation_bound: Option<String>,
    /// Ticks on which the filter changed the policy's action.
    pub interventions: u64,
    /// Largest change the filter made, in actuator units.
    pub largest_correction: f64,
    /// Ticks on which the hard filter problem was infeasible (the slack was used).
    pub infeasible_ticks: u64,
    /// Ticks on which the firmware acted on predicted channels (missing, non-finite or
    /// rejected samples).
    pub predicted_ticks: u64,
    /// Ticks on which the policy's action (filtered) reached the actuator.
    pub policy_ticks: u64,
    /// Ticks on which the safe action was applied (including each episode's first tick, before
    /// the first sample arrives through the sensor latency).
    pub fallback_ticks: u64,
    /// Of those, ticks on which the filter itself failed.
    pub filter_failures: u64,
    /// Ticks over the time budget: in the loop, measured on the core there at its clock;
    /// otherwise modelled for the scenario's target.
    pub deadline_misses: u64,
    /// clarabel's solves, with `--filter cbf-qp`.
    pub qp: Option<QpStats>,
    /// `qp.p99_us`, at the top level.
    pub qp_p99_us: Option<f64>,
    /// Largest |clarabel - closed form| action difference, with `--filter cbf-qp`.
    pub embedded_max_diff: f64,
    /// Largest bound the embedded filter gave on that difference (its f32 rounding margin,
    /// [`controller::Tick::margin`], plus [`REFERENCE_TOLERANCE`]).
    pub embedded_max_bound: f64,
    /// Ticks on which |clarabel - closed form| exceeded the embedded filter's bound.
    pub embedded_beyond_bound: u64,
    /// The modelled cost of one tick on the MCU.
    pub timing: Option<TickCost>,
    /// The task's return per episode (for plants whose reward is a function of the state and
    /// action: pendulum, cartpole swing-up).
    pub task_return: Option<ReturnStats>,
    /// Each injected fault.
    pub faults: Vec<FaultReport>,
    /// The run in the loop on a target, with `--target`.
    pub pil: Option<PilReport>,
    /// The episode plotted in trajectory.png.
    pub worst_episode: Option<u32>,
    /// Whether every check held.
    pub passed: bool,
    /// What failed.
    pub failures: Vec<String>,
    /// Every check the run made, held or failed.
    pub checks: Vec<Check>,
    /// Instructions of the worst tick: measured on the core in the loop with `--target`,
    /// modelled for the scenario's target otherwise (`tick_instructions_from` says which).
    pub tick_instructions: Option<f64>,
    /// `qemu:<machine>` (measured) or `model:<machine>`.
    pub tick_instructions_from: Option<String>,
    /// The firmware's flash for this policy on the scenario's target, bytes, as `firmware-sim
    /// fit` models it (the firmware test's measurement for the plant, plus the policy file).
    pub flash_bytes: Option<u64>,
    /// Its RAM, bytes, likewise.
    pub ram_bytes: Option<u64>,
    /// The worst episode's time series (not serialised).
    #[serde(skip)]
    pub worst: Option<EpisodeTrace>,
    #[serde(skip)]
    fail_on_deadline_miss: bool,
    #[serde(skip)]
    bounds: Vec<(String, usize, f64, f64)>,
    #[serde(skip)]
    state_names: Vec<String>,
}

impl Report {
    /// An empty report for a run of `episodes` with `filter`, seeded with `seed`.
    pub fn new<M: Model>(
        scenario: &Resolved<M>,
        filter: FilterKind,
        episodes: u32,
        seed: u64,
    ) -> Self {
        let sc = &scenario.scenario;
        Report {
            scenario: sc.name.clone(),
            plant: scenario.env.spec().name.to_string(),
            policy_env: String::new(),
            filter,
            episodes,
            ticks_per_episode: sc.ticks,
            control_period_s: sc.control_period_s,
            seed,
            boot: Boot {
                ok: true,
                error: None,
            },
            violations: 0,
            violation_episodes: 0,
            worst_violation: 0.0,
            worst_violation_bound: None,
            interventions: 0,
            largest_correction: 0.0,
            infeasible_ticks: 0,
            predicted_ticks: 0,
            policy_ticks: 0,
            fallback_ticks: 0,
            filter_failures: 0,
            deadline_misses: 0,
            qp: None,
            qp_p99_us: None,
            embedded_max_diff: 0.0,
            embedded_max_bound: 0.0,
            embedded_beyond_bound: 0,
            timing: None,
            faults: Vec::new(),
            task_return: None,
            pil: None,
            worst_episode: None,
            passed: false,
            failures: Vec::new(),
            checks: Vec::new(),
            tick_instructions: None,
            tick_instructions_from: None,
            flash_bytes: None,
            ram_bytes: None,
            worst: None,
            fail_on_deadline_miss: sc.fail_on_deadline_miss,
            bounds: scenario
                .bounds
                .iter()
                .map(|b| (b.name.clone(), b.index, b.low, b.high))
                .collect(),
            state_names: scenario
                .env
                .spec()
                .state_names
                .iter()
                .map(|s| s.to_string())
                .collect(),
        }
    }

    /// Records that the firmware refused a corrupted policy at boot, as it must.
    pub fn refused_boot(&mut self, why: &str) {
        self.boot = Boot {
            ok: false,
            error: Some(why.to_string()),
        };
        self.episodes = 0;
        self.finish();
    }

    /// Records a check and, if it failed, its failure; `passed` follows.
    pub fn check(&mut self, name: &str, failure: Option<String>) {
        if let Some(f) = &failure {
            self.failures.push(f.clone());
        }
        self.checks.push(Check {
            name: name.to_string(),
            failure,
        });
        self.passed = self.failures.is_empty();
    }

    /// Makes the run's checks from the figures and decides `passed`.
    pub fn finish(&mut self) {
        // A run in which the policy never reached the actuator checked nothing about it.
        let commanded = (self.boot.ok && self.policy_ticks == 0).then(|| {
            "the policy commanded no tick: every tick applied the safe action, so nothing about the policy was checked".to_string()
        });
        self.check("the policy commands the actuator", commanded);
        let bounds = (self.violations > 0).then(|| {
            format!(
                "{} ticks in {} episodes violated a bound (worst {:.4} on {})",
                self.violations,
                self.violation_episodes,
                self.worst_violation,
                self.worst_violation_bound.as_deref().unwrap_or("?")
            )
        });
        self.check("the true state stays within the bounds", bounds);
        if let Some(p) = &self.pil {
            let differed = (p.mismatched_ticks > 0).then(|| {
                format!(
                    "{} of {} ticks on {} differed from the simulated firmware (first: {})",
                    p.mismatched_ticks,
                    p.ticks,
                    p.target,
                    p.first_mismatch.as_deref().unwrap_or("?")
                )
            });
            self.check(
                "the target's ticks are the simulated firmware's, bit for bit",
                differed,
            );
        }
        let beyond = (self.embedded_beyond_bound > 0).then(|| {
            format!(
                "on {} ticks the embedded filter's action was further from clarabel's than its rounding bound (largest difference {:.3e})",
                self.embedded_beyond_bound, self.embedded_max_diff
            )
        });
        self.check(
            "the embedded filter is within its bound of clarabel's",
            beyond,
        );
        if self.fail_on_deadline_miss {
            let missed = (self.deadline_misses > 0)
                .then(|| format!("{} ticks missed their deadline", self.deadline_misses));
            self.check("every tick meets its deadline", missed);
        }
        self.worst_episode = self.worst.as_ref().map(|t| t.episode);
        self.passed = self.failures.is_empty();
    }

    /// Writes `dir/report.json` and, if episodes ran, `dir/trajectory.png`, each atomically.
    /// A `trajectory.png` from an earlier run is removed when this one has none, so the
    /// folder never pairs a report with another run's plot.
    pub fn write(&self, dir: &Path) -> Result<(), ReportError> {
        let io = |path: &Path| {
            let path = path.display().to_string();
            move |source| ReportError::Io { path, source }
        };
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let json = serde_json::to_string_pretty(self).expect("the report serialises");
        let report = dir.join("report.json");
        artifacts::write_atomic(&report, json.as_bytes()).map_err(io(&report))?;
        let png = dir.join("trajectory.png");
        match &self.worst {
            Some(trace) => artifacts::replace_with(&png, |tmp| {
                self.plot(tmp, trace).map_err(std::io::Error::other)
            })
            .map_err(|e| ReportError::Plot(e.to_string()))?,
            None => match std::fs::remove_file(&png) {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(io(&png)(e))?,
                _ => {}
            },
        }
        Ok(())
    }

    fn plot(&self, path: &Path, trace: &EpisodeTrace) -> Result<(), String> {
        artifacts::register_font();
        let err = |e: &dyn std::fmt::Display| e.to_string();
        let panels = self.bounds.len() + 1;
        let root = BitMapBackend::new(path, (1000, 280 * panels as u32)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(&e))?;
        let areas = root.split_evenly((panels, 1));
        let t_end = trace.t.last().copied().unwrap_or(1.0).max(1e-9);
        let title = format!(
            "{} / {}: episode {} ({} filter)",
            self.scenario,
            self.policy_env,
            trace.episode,
            serde_json::to_string(&self.filter)
                .unwrap_or_default()
                .trim_matches('"')
        );
        for (area, (name, index, low, high)) in areas.iter().zip(&self.bounds) {
            let series = &trace.states[*index];
            let (mut lo, mut hi) = (low.min(min(series)), high.max(max(series)));
            let pad = 0.05 * (hi - lo);
            lo -= pad;
            hi += pad;
            let mut chart = ChartBuilder::on(area)
                .caption(
                    if *index == self.bounds[0].1 {
                        title.as_str()
                    } else {
                        ""
                    },
                    ("sans-serif", 18),
                )
                .margin(10)
                .x_label_area_size(30)
                .y_label_area_size(60)
                .build_cartesian_2d(0.0..t_end, lo..hi)
                .map_err(|e| err(&e))?;
            chart
                .configure_mesh()
                .y_desc(name.as_str())
                .label_style(("sans-serif", 13))
                .draw()
                .map_err(|e| err(&e))?;
            chart
                .draw_series(LineSeries::new(
                    trace.t.iter().copied().zip(series.iter().copied()),
                    BLUE.stroke_width(2),
                ))
                .map_err(|e| err(&e))?
                .label(self.state_names.get(*index).cloned().unwrap_or_default())
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE.stroke_width(2)));
            for bound in [*low, *high] {
                chart
                    .draw_series(LineSeries::new(
                        [(0.0, bound), (t_end, bound)],
                        RED.stroke_width(1),
                    ))
                    .map_err(|e| err(&e))?;
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .label_font(("sans-serif", 13))
                .draw()
                .map_err(|e| err(&e))?;
        }
        let area = &areas[panels - 1];
        let all = trace
            .u_policy
            .iter()
            .chain(&trace.u_command)
            .copied()
            .filter(|v| v.is_finite());
        let (lo, hi) = all.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
        let (lo, hi) = if lo < hi {
            (lo - 0.1 * (hi - lo), hi + 0.1 * (hi - lo))
        } else {
            (-1.0, 1.0)
        };
        let mut chart = ChartBuilder::on(area)
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..t_end, lo..hi)
            .map_err(|e| err(&e))?;
        chart
            .configure_mesh()
            .x_desc("time, s")
            .y_desc("action")
            .label_style(("sans-serif", 13))
            .draw()
            .map_err(|e| err(&e))?;
        let pairs = |v: &[f64]| -> Vec<(f64, f64)> {
            trace
                .t
                .iter()
                .copied()
                .zip(v.iter().copied())
                .filter(|(_, v)| v.is_finite())
                .collect()
        };
        chart
            .draw_series(LineSeries::new(
                pairs(&trace.u_policy),
                BLACK.mix(0.5).stroke_width(1),
            ))
            .map_err(|e| err(&e))?
            .label("policy action")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.mix(0.5)));
        chart
            .draw_series(LineSeries::new(
                pairs(&trace.u_command),
                GREEN.stroke_width(2),
            ))
            .map_err(|e| err(&e))?
            .label("filtered action")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], GREEN.stroke_width(2)));
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 13))
            .draw()
            .map_err(|e| err(&e))?;
        root.present().map_err(|e| err(&e))
    }
}

fn min(v: &[f64]) -> f64 {
    v.iter().copied().fold(f64::INFINITY, f64::min)
}

fn max(v: &[f64]) -> f64 {
    v.iter().copied().fold(f64::NEG_INFINITY, f64::max)
}
