//! Scenarios: what the simulated firmware runs, read from TOML (`scenarios/*.toml`).
//!
//! Every field is checked when the file is read; an error names the field.

use deployment::{Arithmetic, Deployment, FilterSettings};
use envs::{AnyEnv, Model, Spec};
use safety_filter::{Barrier, LinearBarrier};
use serde::Deserialize;

/// The scenarios that ship with the simulator, by name.
pub const BUILT_IN: [(&str, &str); 5] = [
    ("pendulum", include_str!("../scenarios/pendulum.toml")),
    (
        "cartpole-swingup",
        include_str!("../scenarios/cartpole-swingup.toml"),
    ),
    (
        "pendulum-faults",
        include_str!("../scenarios/pendulum-faults.toml"),
    ),
    (
        "pendulum-corrupt-policy",
        include_str!("../scenarios/pendulum-corrupt-policy.toml"),
    ),
    (
        "pendulum-mass-randomised",
        include_str!("../scenarios/pendulum-mass-randomised.toml"),
    ),
];

/// A scenario could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// Not valid TOML or a field has the wrong type or name (toml's message names it).
    #[error("scenario: {0}")]
    Parse(String),
    /// A field's value is out of range.
    #[error("scenario field `{field}`: {why}")]
    Field {
        /// Dotted path of the field.
        field: String,
        /// What is wrong.
        why: String,
    },
    /// The file exists but could not be read (too large, not a file, not text).
    #[error("scenario: {0}")]
    Read(String),
    /// Neither a built-in name nor a readable file.
    #[error(
        "no scenario named `{0}` (built in: pendulum, cartpole-swingup, pendulum-faults, pendulum-corrupt-policy, pendulum-mass-randomised) and no such file"
    )]
    NotFound(String),
}

fn field(field: impl Into<String>, why: impl Into<String>) -> ScenarioError {
    ScenarioError::Field {
        field: field.into(),
        why: why.into(),
    }
}

/// A whole scenario.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name, used in reports.
    pub name: String,
    /// The `envs` plant, e.g. `pendulum`.
    pub plant: String,
    /// Control period, s.
    pub control_period_s: f64,
    /// Plant integration step (RK4), s; must divide the control period.
    pub plant_dt_s: f64,
    /// Control ticks per episode.
    pub ticks: u32,
    /// Episodes when the command line does not say.
    #[serde(default = "default_episodes")]
    pub episodes: u32,
    /// The firmware's safe action (actuator units), applied when a sensor reading is not finite,
    /// the policy or the filter fails.
    pub safe_action: Vec<f64>,
    /// Whether a tick over its time budget fails the run.
    #[serde(default)]
    pub fail_on_deadline_miss: bool,
    /// The microcontroller's cycle model.
    pub mcu: Mcu,
    /// The sensor model.
    pub sensor: Sensor,
    /// The actuator model.
    pub actuator: Actuator,
    /// The safety bounds and the filter's settings.
    pub safety: Safety,
    /// The initial-state distribution.
    pub initial: Initial,
    /// The firmware's state estimator.
    #[serde(default)]
    pub estimator: Estimator,
    /// Faults to inject.
    #[serde(default)]
    pub faults: Vec<Fault>,
    /// The true plant apart from the firmware's model: per parameter of the plant's
    /// (`envs::Plant::PARAMETERS`: the pendulum's `m` and `l`; the cart-pole's `cart_mass`,
    /// `pole_mass`, `pole_length`, `slider_damping`, `hinge_damping`) or `actuator_gain` (on
    /// the command), a range `[low, high]` of factors on the model's value, each positive and
    /// finite. Every episode draws one factor per entry, uniformly (equal ends: a fixed
    /// mismatch); the firmware keeps the model.
    #[serde(default)]
    pub mismatch: std::collections::BTreeMap<String, [f64; 2]>,
}

/// The `[mismatch]` entry that scales the actuator's command rather than a plant parameter.
pub const ACTUATOR_GAIN: &str = "actuator_gain";

/// How the firmware predicts the plant between samples (`controller::estimator`).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Estimator {
    /// RK4 steps per control period of the prediction (default 1).
    #[serde(default = "default_prediction_steps")]
    pub prediction_steps: u32,
    /// The prediction's number format, `f32` or `q16` (Q16.16 fixed point; default: `q16` on
    /// a target without an FPU, the M0's and M3's, where it is the cheaper, else `f32`).
    #[serde(default)]
    pub arithmetic: Option<String>,
    /// Predict the estimate forward over the sensor latency, through the commands still in
    /// flight, before acting on it (default on: on the pendulum with one tick of latency it
    /// made the unfiltered task return 23% better, with three 24%; BENCHMARKS.md).
    #[serde(default = "default_compensate_latency")]
    pub compensate_latency: bool,
}

impl Default for Estimator {
    fn default() -> Self {
        Estimator {
            prediction_steps: default_prediction_steps(),
            arithmetic: None,
            compensate_latency: default_compensate_latency(),
        }
    }
}

fn default_prediction_steps() -> u32 {
    1
}

fn default_compensate_latency() -> bool {
    true
}

fn default_episodes() -> u32 {
    100
}

/// The MCU that runs the control task: one of the firmware's targets, whose measured timing
/// model (`firmware/timing.toml`) and clock cost each tick.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mcu {
    /// The target's QEMU machine name, e.g. `netduinoplus2` (`firmware_sim::targets`).
    pub target: String,
    /// Core clock, Hz (default: the target board's).
    pub clock_hz: Option<f64>,
    /// Share of the control period the control task may use.
    pub budget_fraction: f64,
}

impl Mcu {
    /// The target and its timing model (checked to exist when the scenario resolves).
    pub fn spec(
        &self,
    ) -> Option<(
        &'static crate::targets::TargetSpec,
        deployment::cost::TimingModel,
    )> {
        let spec = crate::targets::find(&self.target)?;
        Some((spec, spec.timing()?))
    }

    /// The clock the tick is costed at, Hz.
    pub fn clock(&self) -> f64 {
        self.clock_hz.unwrap_or_else(|| {
            crate::targets::find(&self.target).map_or(f64::NAN, |t| f64::from(t.clock_hz))
        })
    }
}

/// One measured state component: ADC quantisation over a range, noise.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Channel {
    /// State component, by name (e.g. `theta`, `thetadot`).
    pub state: String,
    /// ADC resolution, bits.
    pub bits: u32,
    /// Lowest reading.
    pub low: f64,
    /// Highest reading.
    pub high: f64,
    /// Gaussian noise standard deviation, state units.
    #[serde(default)]
    pub noise_std: f64,
    /// The component is an angle measured modulo 2 pi (wrapped into `[low, high)`).
    #[serde(default)]
    pub wrap: bool,
    /// Largest plausible difference between a reading and the firmware's prediction of it;
    /// a reading further off is rejected (a stuck or glitching sensor). None: never rejected.
    #[serde(default)]
    pub max_residual: Option<f64>,
}

/// The sensor model.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sensor {
    /// Ticks between measuring and acting on the measurement (0 or more).
    #[serde(default)]
    pub latency_ticks: u32,
    /// One channel per state component, in any order; every component needs one.
    pub channels: Vec<Channel>,
    /// Most ticks in a row the firmware may act on predicted channels before it gives up on
    /// its estimate and applies the safe action until a fully valid sample arrives.
    #[serde(default = "default_max_predicted")]
    pub max_predicted_ticks: u32,
}

fn default_max_predicted() -> u32 {
    10
}

/// The actuator model.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Actuator {
    /// Lowest command per input; defaults to the plant's action bounds.
    #[serde(default)]
    pub low: Option<Vec<f64>>,
    /// Highest command per input.
    #[serde(default)]
    pub high: Option<Vec<f64>>,
    /// Largest change per second per input (actuator units / s); none if absent.
    #[serde(default)]
    pub rate_limit: Option<Vec<f64>>,
}

/// A bound checked on the true state.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Bound {
    /// State component.
    pub state: String,
    /// Lowest allowed value.
    pub low: f64,
    /// Highest allowed value.
    pub high: f64,
    /// For a position the input reaches only through a rate: that rate component. The filter
    /// then uses the barrier `k (limit - p) - p_dot` with `k = position_gain`.
    #[serde(default)]
    pub rate: Option<String>,
    /// `k` for a position bound, 1/s.
    #[serde(default)]
    pub position_gain: Option<f64>,
    /// For the rate of a swinging body: its angle component. The filter then uses the energy
    /// barrier `max^2 - rate^2 - 2 G (1 + cos angle)` (the rate a free swing would reach at
    /// the bottom), with `G = gravity_gain`; the bound must be symmetric.
    #[serde(default)]
    pub angle: Option<String>,
    /// `G` for a swing-rate bound: the coefficient of `sin(angle)` in the rate's acceleration.
    #[serde(default)]
    pub gravity_gain: Option<f64>,
}

/// The safety bounds and the filter's settings.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Safety {
    /// The bounds.
    pub bounds: Vec<Bound>,
    /// Class-K gain of the CBF condition, 1/s.
    pub alpha: f64,
    /// The filter keeps each bound tightened by this much (state units), covering sensor noise
    /// and the zero-order hold between ticks.
    #[serde(default)]
    pub margin: f64,
    /// Weight of the slack's square when the hard problem is infeasible.
    #[serde(default = "default_slack_weight")]
    pub slack_weight: f64,
}

fn default_slack_weight() -> f64 {
    1e4
}

/// Initial states: uniform per component.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Initial {
    /// Lowest value per state component.
    pub low: Vec<f64>,
    /// Highest value per state component.
    pub high: Vec<f64>,
}

/// What goes wrong, and when (ticks `start..end` of every episode).
#[derive(Clone, Debug, Deserialize, serde::Serialize, PartialEq)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Fault {
    /// A channel reads NaN.
    NonFiniteSensor {
        /// State component.
        state: String,
        /// First tick.
        start: u32,
        /// Tick after the last.
        end: u32,
    },
    /// A channel repeats the reading it had at `start`.
    StuckSensor {
        /// State component.
        state: String,
        /// First tick.
        start: u32,
        /// Tick after the last.
        end: u32,
    },
    /// No new sample arrives; the firmware keeps its last one.
    DroppedSamples {
        /// First tick.
        start: u32,
        /// Tick after the last.
        end: u32,
    },
    /// The actuator delivers at most `limit` in magnitude.
    SaturatedActuator {
        /// Largest magnitude delivered.
        limit: f64,
        /// First tick.
        start: u32,
        /// Tick after the last.
        end: u32,
    },
    /// The policy file is corrupted before boot (`byte` XOR `mask`); the firmware must refuse it.
    CorruptPolicy {
        /// Offset of the corrupted byte.
        byte: usize,
        /// XOR mask (non-zero).
        mask: u8,
    },
}

impl Fault {
    /// The fault's name in reports.
    pub fn kind(&self) -> &'static str {
        match self {
            Fault::NonFiniteSensor { .. } => "non_finite_sensor",
            Fault::StuckSensor { .. } => "stuck_sensor",
            Fault::DroppedSamples { .. } => "dropped_samples",
            Fault::SaturatedActuator { .. } => "saturated_actuator",
            Fault::CorruptPolicy { .. } => "corrupt_policy",
        }
    }

    /// Whether the fault acts at `tick`.
    pub fn active(&self, tick: u32) -> bool {
        match *self {
            Fault::NonFiniteSensor { start, end, .. }
            | Fault::StuckSensor { start, end, .. }
            | Fault::DroppedSamples { start, end }
            | Fault::SaturatedActuator { start, end, .. } => (start..end).contains(&tick),
            Fault::CorruptPolicy { .. } => false,
        }
    }
}

/// A fault that acts during episodes, with its state component resolved to an index.
#[derive(Clone, Debug, PartialEq)]
pub struct ActiveFault {
    /// The fault as written (reports name it).
    pub fault: Fault,
    /// The sensor channel it acts on, for sensor faults.
    pub state: Option<usize>,
}

impl ActiveFault {
    /// Whether the fault acts at `tick`.
    pub fn active(&self, tick: u32) -> bool {
        self.fault.active(tick)
    }
}

/// The largest scenario file read: 1 MiB (the built-in ones are under 4 KiB).
pub const MAX_SCENARIO_BYTES: u64 = 1 << 20;
/// The most control ticks an episode may have: 10^7 ticks is 2.8 hours at 1 kHz.
pub const MAX_TICKS: u32 = 10_000_000;
/// The most ticks of sensor latency: the controller's command history holds one more.
pub const MAX_LATENCY_TICKS: u32 = deployment::mcu::QUEUE as u32 - 1;

/// A checked scenario with names resolved to indices, for the plants of `M` (every `envs`
/// plant, or a user's own: `envs::Episode<TheirPlant>`).
#[derive(Clone, Debug)]
pub struct Resolved<M = AnyEnv> {
    /// The scenario as written.
    pub scenario: Scenario,
    /// The plant, fresh: each episode's world starts from a copy.
    pub env: M,
    /// Plant steps per control tick.
    pub substeps: u32,
    /// Per state component: its channel.
    pub channels: Vec<Channel>,
    /// Bounds with state indices: `(index, rate index, low, high, position gain)`.
    pub bounds: Vec<ResolvedBound>,
    /// Actuator bounds.
    pub actuator_low: Vec<f64>,
    /// Actuator bounds.
    pub actuator_high: Vec<f64>,
    /// The faults that act during episodes, in file order.
    pub faults: Vec<ActiveFault>,
    /// The corruption applied to the policy file before boot: byte offset and XOR mask.
    pub corrupt_policy: Option<(usize, u8)>,
    /// The prediction's number format (`estimator.arithmetic`, or the target's cheaper).
    pub arithmetic: Arithmetic,
    /// The true plant's mismatch: `(parameter or actuator_gain, low, high)` factors, by name.
    pub mismatch: Vec<(String, f64, f64)>,
}

/// A bound with its components as indices.
#[derive(Clone, Debug, PartialEq)]
pub struct ResolvedBound {
    /// Name of the bounded component.
    pub name: String,
    /// Index of the bounded component.
    pub index: usize,
    /// Index of its rate, for position bounds.
    pub rate: Option<usize>,
    /// Lowest allowed value.
    pub low: f64,
    /// Highest allowed value.
    pub high: f64,
    /// `k` for a position bound.
    pub position_gain: f64,
    /// For a swing-rate bound: the angle's index and `G`.
    pub swing: Option<(usize, f64)>,
}

impl<M: Model> Resolved<M> {
    /// The filter's barriers, on each bound tightened by the margin: two per rate or position
    /// bound, one (the energy form) per swing-rate bound.
    pub fn barriers(&self) -> Vec<Barrier> {
        let n = self.env.spec().state_dim;
        let margin = self.scenario.safety.margin;
        let mut out = Vec::new();
        for b in &self.bounds {
            let (lo, hi) = (b.low + margin, b.high - margin);
            match (b.rate, b.swing) {
                (_, Some((angle, gravity_gain))) => out.push(Barrier::SwingRate {
                    angle,
                    rate: b.index,
                    max_rate: hi,
                    gravity_gain,
                }),
                (Some(rate), None) => {
                    out.push(
                        LinearBarrier::position_upper(b.index, rate, hi, b.position_gain, n).into(),
                    );
                    out.push(
                        LinearBarrier::position_lower(b.index, rate, lo, b.position_gain, n).into(),
                    );
                }
                (None, None) => {
                    out.push(LinearBarrier::upper(b.index, hi, n).into());
                    out.push(LinearBarrier::lower(b.index, lo, n).into());
                }
            }
        }
        out
    }

    /// The controller's part of the scenario: what the firmware embeds next to the policy.
    /// Without `filtered`, it carries no filter.
    ///
    /// ```
    /// let s = firmware_sim::scenario::Scenario::load("pendulum").unwrap().resolve().unwrap();
    /// let d = s.deployment(true);
    /// assert_eq!((d.plant.as_str(), d.latency_ticks), ("pendulum", 1));
    /// assert_eq!(d.filter.unwrap().barriers.len(), 1);
    /// ```
    pub fn deployment(&self, filtered: bool) -> Deployment {
        let sc = &self.scenario;
        let mut channels = heapless::Vec::new();
        for c in &self.channels {
            // One channel per state component: the plant's state dimension fits.
            let _ = channels.push(deployment::Channel {
                low: c.low,
                high: c.high,
                wrap: c.wrap,
                max_residual: c.max_residual,
            });
        }
        let filter = filtered.then(|| FilterSettings {
            alpha: sc.safety.alpha,
            slack_weight: sc.safety.slack_weight,
            barriers: self.barriers().into_iter().collect(),
        });
        Deployment {
            plant: heapless::String::try_from(self.env.spec().name).unwrap_or_default(),
            control_period_s: sc.control_period_s,
            prediction_steps: sc.estimator.prediction_steps,
            prediction_arithmetic: self.arithmetic,
            compensate_latency: sc.estimator.compensate_latency,
            safe_action: sc.safe_action[0],
            actuator: [self.actuator_low[0], self.actuator_high[0]],
            rate_limit: sc.actuator.rate_limit.as_ref().map(|r| r[0]),
            channels,
            latency_ticks: sc.sensor.latency_ticks,
            max_predicted_ticks: sc.sensor.max_predicted_ticks,
            filter,
        }
    }

    /// [`Resolved::deployment`], encoded as the firmware reads it.
    pub fn deployment_bytes(&self, filtered: bool) -> Vec<u8> {
        let mut out = vec![0u8; 4096];
        let n = deployment::encode(&self.deployment(filtered), &mut out)
            .expect("a deployment config fits in 4 KiB");
        out.truncate(n);
        out
    }
}

fn positive(name: &str, v: f64) -> Result<(), ScenarioError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(field(name, format!("must be positive and finite, got {v}")))
    }
}

fn non_negative(name: &str, v: f64) -> Result<(), ScenarioError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(field(
            name,
            format!("must be non-negative and finite, got {v}"),
        ))
    }
}

fn index_of(spec: &Spec, name: &str, what: &str) -> Result<usize, ScenarioError> {
    let names = spec.state_names;
    names.iter().position(|n| *n == name).ok_or_else(|| {
        field(
            what,
            format!(
                "`{name}` is not a state of {} (states: {})",
                spec.name,
                names.join(", ")
            ),
        )
    })
}

fn per_input(name: &str, v: &[f64], spec: &Spec) -> Result<(), ScenarioError> {
    if v.len() != spec.act_dim {
        return Err(field(
            name,
            format!(
                "needs {} values (one per input), got {}",
                spec.act_dim,
                v.len()
            ),
        ));
    }
    if v.iter().any(|x| !x.is_finite()) {
        return Err(field(name, "values must be finite"));
    }
    Ok(())
}

impl Scenario {
    /// Parses TOML text.
    ///
    /// ```
    /// let text = firmware_sim::scenario::BUILT_IN[0].1;
    /// let s = firmware_sim::scenario::Scenario::parse(text).unwrap();
    /// assert_eq!(s.plant, "pendulum");
    /// let bad = text.replace("alpha = ", "alpah = ");
    /// let err = firmware_sim::scenario::Scenario::parse(&bad).unwrap_err().to_string();
    /// assert!(err.contains("alpah"), "{err}");
    /// ```
    pub fn parse(text: &str) -> Result<Scenario, ScenarioError> {
        toml::from_str(text).map_err(|e| ScenarioError::Parse(one_line(&e.to_string())))
    }

    /// A built-in scenario by name, or a TOML file by path.
    pub fn load(name_or_path: &str) -> Result<Scenario, ScenarioError> {
        Scenario::parse(&Scenario::text(name_or_path)?)
    }

    /// The TOML text [`Scenario::load`] parses: a built-in scenario's, or a file's.
    ///
    /// ```
    /// let text = firmware_sim::scenario::Scenario::text("pendulum").unwrap();
    /// assert!(text.contains("plant = \"pendulum\""));
    /// ```
    pub fn text(name_or_path: &str) -> Result<String, ScenarioError> {
        if let Some((_, text)) = BUILT_IN.iter().find(|(n, _)| *n == name_or_path) {
            return Ok(text.to_string());
        }
        let path = std::path::Path::new(name_or_path);
        if !path.exists() {
            return Err(ScenarioError::NotFound(name_or_path.to_string()));
        }
        let bytes = artifacts::read_bounded(path, MAX_SCENARIO_BYTES)
            .map_err(|e| ScenarioError::Read(e.to_string()))?;
        String::from_utf8(bytes)
            .map_err(|_| ScenarioError::Read(format!("{name_or_path}: not UTF-8 text")))
    }

    /// Checks every field and resolves names.
    ///
    /// ```
    /// let mut s = firmware_sim::scenario::Scenario::load("pendulum").unwrap();
    /// s.control_period_s = -1.0;
    /// let err = s.resolve().unwrap_err().to_string();
    /// assert!(err.contains("control_period_s"), "{err}");
    /// ```
    pub fn resolve(self) -> Result<Resolved, ScenarioError> {
        self.resolve_for()
    }

    /// [`Scenario::resolve`] for the plants of `M`: a user's own plant's scenario resolves
    /// with `M = envs::Episode<TheirPlant>`.
    ///
    /// ```
    /// use envs::{Episode, cartpole_swingup::CartpoleSwingup, pendulum::Pendulum};
    /// use firmware_sim::scenario::Scenario;
    /// let s = Scenario::load("pendulum").unwrap();
    /// assert!(s.clone().resolve_for::<Episode<Pendulum>>().is_ok());
    /// assert!(s.resolve_for::<Episode<CartpoleSwingup>>().is_err());
    /// ```
    pub fn resolve_for<M: Model>(self) -> Result<Resolved<M>, ScenarioError> {
        let env = M::named(&self.plant)
            .ok_or_else(|| field("plant", format!("unknown plant `{}`", self.plant)))?;
        let spec = env.spec();
        positive("control_period_s", self.control_period_s)?;
        positive("plant_dt_s", self.plant_dt_s)?;
        let ratio = self.control_period_s / self.plant_dt_s;
        let substeps = ratio.round();
        if (ratio - substeps).abs() > 1e-6 || !(1.0..=100_000.0).contains(&substeps) {
            return Err(field(
                "plant_dt_s",
                format!("must divide control_period_s into 1 to 100000 steps (ratio {ratio})"),
            ));
        }
        if !(1..=MAX_TICKS).contains(&self.ticks) {
            return Err(field(
                "ticks",
                format!("must be 1 to {MAX_TICKS}, got {}", self.ticks),
            ));
        }
        if self.episodes == 0 {
            return Err(field("episodes", "must be at least 1"));
        }
        let latency = self.sensor.latency_ticks;
        if latency > MAX_LATENCY_TICKS || latency >= self.ticks {
            return Err(field(
                "sensor.latency_ticks",
                format!(
                    "must be below ticks ({}) and at most {MAX_LATENCY_TICKS}, or no sample ever reaches the firmware; got {latency}",
                    self.ticks
                ),
            ));
        }
        per_input("safe_action", &self.safe_action, spec)?;
        let m = &self.mcu;
        if m.spec().is_none() {
            return Err(field(
                "mcu.target",
                format!(
                    "no target `{}` with a timing model; one of {}",
                    m.target,
                    crate::targets::machine_list()
                ),
            ));
        }
        positive("mcu.clock_hz", m.clock())?;
        if !(m.budget_fraction > 0.0 && m.budget_fraction <= 1.0) {
            return Err(field("mcu.budget_fraction", "must be in (0, 1]"));
        }

        let mut channels: Vec<Option<Channel>> = vec![None; spec.state_dim];
        for (i, c) in self.sensor.channels.iter().enumerate() {
            let what = format!("sensor.channels[{i}]");
            let k = index_of(spec, &c.state, &format!("{what}.state"))?;
            if channels[k].is_some() {
                return Err(field(
                    format!("{what}.state"),
                    format!("`{}` has two channels", c.state),
                ));
            }
            if !(1..=24).contains(&c.bits) {
                return Err(field(format!("{what}.bits"), "must be 1 to 24"));
            }
            if !(c.low.is_finite() && c.high.is_finite() && c.low < c.high) {
                return Err(field(format!("{what}.low"), "needs finite low < high"));
            }
            // A wrapped channel is an angle: it wraps after one turn.
            let turn = 2.0 * std::f64::consts::PI;
            if c.wrap && ((c.high - c.low) - turn).abs() > 1e-9 {
                return Err(field(
                    format!("{what}.wrap"),
                    format!(
                        "a wrapped channel is an angle, whose range spans one turn (high - low = 2 pi); `{}` spans {}",
                        c.state,
                        c.high - c.low
                    ),
                ));
            }
            non_negative(&format!("{what}.noise_std"), c.noise_std)?;
            if let Some(r) = c.max_residual {
                positive(&format!("{what}.max_residual"), r)?;
            }
            channels[k] = Some(c.clone());
        }
        let channels = channels
            .into_iter()
            .enumerate()
            .map(|(k, c)| {
                c.ok_or_else(|| {
                    field(
                        "sensor.channels",
                        format!("no channel for `{}`", spec.state_names[k]),
                    )
                })
            })
            .collect::<Result<Vec<_>, _>>()?;

        let actuator_low = self
            .actuator
            .low
            .clone()
            .unwrap_or_else(|| spec.action_low.iter().map(|&v| f64::from(v)).collect());
        let actuator_high = self
            .actuator
            .high
            .clone()
            .unwrap_or_else(|| spec.action_high.iter().map(|&v| f64::from(v)).collect());
        per_input("actuator.low", &actuator_low, spec)?;
        per_input("actuator.high", &actuator_high, spec)?;
        if actuator_low.iter().zip(&actuator_high).any(|(l, h)| l > h) {
            return Err(field("actuator.low", "must not exceed actuator.high"));
        }
        let outside = self
            .safe_action
            .iter()
            .zip(actuator_low.iter().zip(&actuator_high))
            .any(|(u, (lo, hi))| u < lo || u > hi);
        if outside {
            return Err(field(
                "safe_action",
                format!(
                    "{:?} is outside the actuator's range {actuator_low:?} to {actuator_high:?}",
                    self.safe_action
                ),
            ));
        }
        if let Some(r) = &self.actuator.rate_limit {
            per_input("actuator.rate_limit", r, spec)?;
            if r.iter().any(|&v| v <= 0.0) {
                return Err(field("actuator.rate_limit", "must be positive"));
            }
        }

        let s = &self.safety;
        if s.bounds.is_empty() {
            return Err(field("safety.bounds", "needs at least one bound"));
        }
        let barriers: usize = s
            .bounds
            .iter()
            .map(|b| if b.angle.is_some() { 1 } else { 2 })
            .sum();
        if barriers > safety_filter::MAX_BARRIERS {
            return Err(field(
                "safety.bounds",
                format!(
                    "need {barriers} barriers, at most {} fit (two per bound, one per swing-rate bound)",
                    safety_filter::MAX_BARRIERS
                ),
            ));
        }
        positive("safety.alpha", s.alpha)?;
        non_negative("safety.margin", s.margin)?;
        positive("safety.slack_weight", s.slack_weight)?;
        let mut bounds = Vec::new();
        for (i, b) in s.bounds.iter().enumerate() {
            let what = format!("safety.bounds[{i}]");
            let index = index_of(spec, &b.state, &format!("{what}.state"))?;
            if !(b.low.is_finite() && b.high.is_finite() && b.low < b.high) {
                return Err(field(format!("{what}.low"), "needs finite low < high"));
            }
            if b.high - b.low <= 2.0 * s.margin {
                return Err(field(
                    "safety.margin",
                    format!("leaves no room inside {what}"),
                ));
            }
            let rate = match &b.rate {
                Some(r) => Some(index_of(spec, r, &format!("{what}.rate"))?),
                None => None,
            };
            let position_gain = match (rate, b.position_gain) {
                (Some(_), Some(k)) => {
                    positive(&format!("{what}.position_gain"), k)?;
                    k
                }
                (Some(_), None) => {
                    return Err(field(format!("{what}.position_gain"), "needed with `rate`"));
                }
                (None, Some(_)) => {
                    return Err(field(format!("{what}.rate"), "needed with `position_gain`"));
                }
                (None, None) => 0.0,
            };
            let swing = match (&b.angle, b.gravity_gain) {
                (Some(a), Some(g)) => {
                    positive(&format!("{what}.gravity_gain"), g)?;
                    if rate.is_some() {
                        return Err(field(format!("{what}.angle"), "cannot be used with `rate`"));
                    }
                    if (b.low + b.high).abs() > 1e-12 {
                        return Err(field(
                            format!("{what}.low"),
                            "a swing-rate bound must be symmetric",
                        ));
                    }
                    Some((index_of(spec, a, &format!("{what}.angle"))?, g))
                }
                (Some(_), None) => {
                    return Err(field(format!("{what}.gravity_gain"), "needed with `angle`"));
                }
                (None, Some(_)) => {
                    return Err(field(format!("{what}.angle"), "needed with `gravity_gain`"));
                }
                (None, None) => None,
            };
            bounds.push(ResolvedBound {
                swing,
                name: b.state.clone(),
                index,
                rate,
                low: b.low,
                high: b.high,
                position_gain,
            });
        }

        let init = &self.initial;
        for (name, v) in [("initial.low", &init.low), ("initial.high", &init.high)] {
            if v.len() != spec.state_dim || v.iter().any(|x| !x.is_finite()) {
                return Err(field(
                    name,
                    format!(
                        "needs {} finite values (one per state component)",
                        spec.state_dim
                    ),
                ));
            }
        }
        if init.low.iter().zip(&init.high).any(|(l, h)| l > h) {
            return Err(field("initial.low", "must not exceed initial.high"));
        }
        // Starts outside a bound would make its violation certain, not the policy's.
        for b in &bounds {
            let (lo, hi) = (init.low[b.index], init.high[b.index]);
            if lo < b.low || hi > b.high {
                return Err(field(
                    "initial",
                    format!(
                        "starts `{}` from {lo} to {hi}, outside its safety bound {} to {}: those episodes would violate it at the first tick",
                        b.name, b.low, b.high
                    ),
                ));
            }
        }

        let mut faults = Vec::new();
        let mut corrupt_policy = None;
        for (i, f) in self.faults.iter().enumerate() {
            let what = format!("faults[{i}]");
            let window = |start: u32, end: u32| {
                if start >= end {
                    Err(field(format!("{what}.start"), "must be before end"))
                } else if end > self.ticks {
                    Err(field(
                        format!("{what}.end"),
                        format!(
                            "{end} is beyond the episode's {} ticks: the fault would never act there",
                            self.ticks
                        ),
                    ))
                } else {
                    Ok(())
                }
            };
            let state = match f {
                Fault::NonFiniteSensor { state, start, end }
                | Fault::StuckSensor { state, start, end } => {
                    window(*start, *end)?;
                    Some(index_of(spec, state, &format!("{what}.state"))?)
                }
                Fault::DroppedSamples { start, end } => {
                    window(*start, *end)?;
                    None
                }
                Fault::SaturatedActuator { limit, start, end } => {
                    non_negative(&format!("{what}.limit"), *limit)?;
                    window(*start, *end)?;
                    None
                }
                Fault::CorruptPolicy { byte, mask } => {
                    if *mask == 0 {
                        return Err(field(format!("{what}.mask"), "must be non-zero"));
                    }
                    if corrupt_policy.replace((*byte, *mask)).is_some() {
                        return Err(field(what, "only one corrupt_policy fault per scenario"));
                    }
                    continue;
                }
            };
            faults.push(ActiveFault {
                fault: f.clone(),
                state,
            });
        }

        let arithmetic = match self.estimator.arithmetic.as_deref() {
            None => crate::targets::find(&self.mcu.target)
                .map_or(Arithmetic::F32, |t| Arithmetic::for_board(t)),
            Some(name) => Arithmetic::ALL
                .into_iter()
                .find(|a| a.name() == name)
                .ok_or_else(|| {
                    field(
                        "estimator.arithmetic",
                        format!("`{}` is neither f32 nor q16", artifacts::printable(name)),
                    )
                })?,
        };
        let mut mismatch = Vec::with_capacity(self.mismatch.len());
        for (name, &[low, high]) in &self.mismatch {
            let path = format!("mismatch.{}", artifacts::printable(name));
            let mut model = env.clone();
            if name != ACTUATOR_GAIN && model.parameter_mut(name).is_none() {
                return Err(field(
                    path,
                    format!(
                        "not a parameter of {}: {} or {ACTUATOR_GAIN}",
                        spec.name,
                        env.parameters().join(", ")
                    ),
                ));
            }
            if !(low.is_finite() && high.is_finite() && low > 0.0 && low <= high) {
                return Err(field(
                    path,
                    format!(
                        "must be [low, high] factors with 0 < low <= high, finite; got [{low}, {high}]"
                    ),
                ));
            }
            mismatch.push((name.clone(), low, high));
        }
        let resolved = Resolved {
            env,
            substeps: substeps as u32,
            mismatch,
            channels,
            bounds,
            actuator_low,
            actuator_high,
            faults,
            corrupt_policy,
            arithmetic,
            scenario: self,
        };
        // The deployment's own values (the prediction's steps among them) are checked once,
        // by the check the firmware runs at boot.
        resolved
            .deployment(true)
            .check_for(resolved.env.spec())
            .map_err(|e| field("deployment", e.to_string()))?;
        Ok(resolved)
    }
}

fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}
