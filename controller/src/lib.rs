//! The control task that ships on the microcontroller, and that `firmware-sim` runs unchanged:
//! it boots from two byte strings, a policy file (`policy-core`) and a deployment config
//! (the `deployment` crate), and then turns each tick's sensor sample into an actuator command.
//!
//! Each tick: check every channel (missing, non-finite, outside its ADC range, implausible
//! against the model's prediction), estimate the state (predicting rejected channels for up to
//! the configured number of ticks), run policy-core's int8 path, filter the action with the
//! closed-form CBF filter of `safety-filter`, keep it in the actuator's range and slew, or fall
//! back to the safe action when no estimate is usable; a [`Status`] word says what happened.
//!
//! [`ControlLoop`] is the same tick without the policy: a trainer runs it around the network it
//! trains (`trainer train --deployment`), so that training sees what the MCU applies.
//!
//! `#![no_std]`, no heap, `forbid(unsafe_code)`, no panic and no unbounded loop on any input:
//! capacities are const generics (the MCU's: [`mcu`]), every buffer is fixed size.
//!
//! Not here: the world around the firmware (plant, sensors, actuator dynamics, faults, bounds
//! on the true state: `firmware-sim`), the clarabel reference filter (`firmware-sim`).
//!
//! ```
//! use controller::{Controller, Status};
//! # let policy = policy_core::testing::tiny_policy_bytes();
//! # let config = deployment::testing::pendulum_deployment_bytes();
//! let mut c = Controller::<4, 64, 8>::boot(&policy, &config).unwrap();
//! c.reset();
//! // No sample yet: the safe action.
//! let t = c.tick(None);
//! assert!(t.status.has(Status::NO_ESTIMATE) && t.command == 0.0);
//! // A hanging, still pendulum (theta = pi, thetadot = 0): the policy acts.
//! let t = c.tick(Some(&[3.14159, 0.0]));
//! assert!(!t.status.has(Status::NO_ESTIMATE) && (-2.0..=2.0).contains(&t.command));
//! ```
#![no_std]
#![forbid(unsafe_code)]
#![warn(missing_docs)]

pub mod estimator;
pub mod link;

pub use deployment::mcu;
use deployment::{Deployment, DeploymentError};
use envs::{AnyEnv, MAX_ACT_DIM, MAX_OBS_DIM, MAX_STATE_DIM, Model};
use estimator::{Estimator, Source};
use policy_core::{LoadError, Policy, Scratch};
use safety_filter::{BarrierFilter, FilterError};

/// What happened in a tick: a set of flags.
///
/// ```
/// use controller::Status;
/// let s = Status(Status::PREDICTED | Status::INTERVENED);
/// assert!(s.has(Status::INTERVENED) && !s.has(Status::NO_ESTIMATE));
/// ```
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Status(pub u16);

impl Status {
    /// No sample arrived this tick.
    pub const SAMPLE_MISSING: u16 = 1 << 0;
    /// A channel was rejected: non-finite, outside its range, or implausible.
    pub const CHANNEL_REJECTED: u16 = 1 << 1;
    /// Some channels of the estimate acted on were predicted, not measured.
    pub const PREDICTED: u16 = 1 << 2;
    /// No usable estimate: the safe action was applied.
    pub const NO_ESTIMATE: u16 = 1 << 3;
    /// The policy refused the observation: the safe action was applied.
    pub const POLICY_REFUSED: u16 = 1 << 4;
    /// The filter could not compute a safe action: the safe action was applied.
    pub const FILTER_FAILED: u16 = 1 << 5;
    /// The filter changed the policy's (range- and slew-limited) action.
    pub const INTERVENED: u16 = 1 << 6;
    /// The hard filter problem was infeasible; the slack was used.
    pub const INFEASIBLE: u16 = 1 << 7;

    /// Whether `flag` is set.
    pub fn has(self, flag: u16) -> bool {
        self.0 & flag != 0
    }

    /// Sets `flag`.
    pub fn set(&mut self, flag: u16) {
        self.0 |= flag;
    }

    /// Whether the safe action was applied (for any reason).
    pub fn fell_back(self) -> bool {
        self.has(Self::NO_ESTIMATE | Self::POLICY_REFUSED | Self::FILTER_FAILED)
    }
}

/// Why the controller refused to start: it then never drives the actuator.
///
/// ```
/// use controller::{BootError, Controller};
/// # let config = deployment::testing::pendulum_deployment_bytes();
/// let err = Controller::<4, 64, 8>::boot(b"not a policy", &config).unwrap_err();
/// assert!(matches!(err, BootError::Policy(_)));
/// assert_eq!(err.to_string(), "policy file rejected: not a policy file (bad magic)");
/// ```
#[derive(Clone, Debug, PartialEq)]
pub enum BootError {
    /// The policy file failed its checks (magic, version, CRC, capacity, ...).
    Policy(LoadError),
    /// The deployment config failed its checks.
    Deployment(DeploymentError),
    /// The policy was trained on another plant than the config's.
    WrongPlant {
        /// The policy's plant.
        policy: heapless::String<{ policy_core::format::MAX_ENV_NAME }>,
        /// The deployment's.
        deployment: &'static str,
    },
    /// The policy's observation or action does not match the plant's.
    Dimensions,
    /// The config's sensor latency needs a longer command history than `QUEUE`.
    LatencyTooLong,
    /// The filter could not be built from the config's barriers.
    Filter(FilterError),
}

impl core::fmt::Display for BootError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            BootError::Policy(e) => write!(f, "policy file rejected: {e}"),
            BootError::Deployment(e) => write!(f, "{e}"),
            BootError::WrongPlant { policy, deployment } => write!(
                f,
                "the policy was trained on `{policy}`, the deployment's plant is `{deployment}`"
            ),
            BootError::Dimensions => {
                f.write_str("the policy's observation or action size is not the deployment plant's")
            }
            BootError::LatencyTooLong => {
                f.write_str("the sensor latency is longer than this build's command history")
            }
            BootError::Filter(e) => write!(f, "safety filter: {e}"),
        }
    }
}

impl core::error::Error for BootError {}

/// One tick's result.
#[derive(Clone, Debug, PartialEq)]
pub struct Tick {
    /// The command sent to the actuator, within its reachable range.
    pub command: f64,
    /// The policy's action (NaN if the policy did not run).
    pub policy_action: f64,
    /// What happened.
    pub status: Status,
    /// The actuator's reachable range this tick: its limits narrowed by its slew from the
    /// previous command.
    pub bounds: [f64; 2],
    /// The state the filter acted on (empty when it did not run), for a host to check the
    /// filter's answer against an exact reference.
    pub state: heapless::Vec<f64, MAX_STATE_DIM>,
    /// The filter's [`Filtered::margin`](safety_filter::Filtered::margin): how far inside
    /// the exact CBF constraints its single-precision answer may sit.
    pub margin: f64,
}

/// The control task: a policy borrowed from its bytes and the [`ControlLoop`] it acts in (the
/// deployment config, the estimator, the filter). `M` is the plant models it can boot with:
/// every `envs` plant, or one plant of the user's (`envs::Episode<TheirPlant>`).
pub struct Controller<
    'a,
    const LAYERS: usize,
    const WIDTH: usize,
    const QUEUE: usize,
    M: Model = AnyEnv,
> {
    policy: Policy<'a, LAYERS, WIDTH>,
    scratch: Scratch<WIDTH>,
    task: ControlLoop<QUEUE, M>,
}

impl<const LAYERS: usize, const WIDTH: usize, const QUEUE: usize, M: Model> core::fmt::Debug
    for Controller<'_, LAYERS, WIDTH, QUEUE, M>
{
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Controller")
            .field("plant", &self.task.config.plant)
            .field("policy", self.policy.header())
            .field("last_command", &self.task.last_command)
            .finish_non_exhaustive()
    }
}

impl<'a, const LAYERS: usize, const WIDTH: usize, const QUEUE: usize, M: Model>
    Controller<'a, LAYERS, WIDTH, QUEUE, M>
{
    /// Boots: checks the policy file and the deployment config completely, and that they
    /// belong together.
    pub fn boot(policy: &'a [u8], config: &[u8]) -> Result<Self, BootError> {
        let mut slot = None;
        Self::boot_into(&mut slot, policy, config)?;
        // `boot_into` fills the slot whenever it succeeds.
        slot.ok_or(BootError::Dimensions)
    }

    /// Boots as [`Controller::boot`] does, into `slot` in place: on an MCU whose stack
    /// cannot hold the controller's moves (the micro:bit has 16 KiB of RAM for everything),
    /// the controller is written once, into memory the caller owns. On an error `slot` is
    /// left as it was.
    ///
    /// ```
    /// use controller::{Controller, mcu};
    /// use deployment::testing;
    /// # let policy = policy_core::testing::tiny_policy_bytes();
    /// let config = testing::pendulum_deployment_bytes();
    /// let mut slot = None;
    /// Controller::<{ mcu::LAYERS }, { mcu::WIDTH }, { mcu::QUEUE }>::boot_into(&mut slot, &policy, &config).unwrap();
    /// assert!(slot.is_some());
    /// ```
    pub fn boot_into(
        slot: &mut Option<Self>,
        policy: &'a [u8],
        config: &[u8],
    ) -> Result<(), BootError> {
        let policy = Policy::<LAYERS, WIDTH>::load(policy).map_err(BootError::Policy)?;
        let (config, model) =
            deployment::decode_with::<M>(config).map_err(BootError::Deployment)?;
        let spec = model.spec();
        if policy.env() != spec.name {
            return Err(BootError::WrongPlant {
                policy: policy.header().env.clone(),
                deployment: spec.name,
            });
        }
        let h = policy.header();
        if usize::from(h.obs_dim) != spec.obs_dim || usize::from(h.act_dim) != spec.act_dim {
            return Err(BootError::Dimensions);
        }
        let filter = ControlLoop::<QUEUE, M>::check(&config, spec)?;
        let controller = slot.insert(Controller {
            policy,
            scratch: Scratch::new(),
            task: ControlLoop::assemble(config, model, filter),
        });
        controller.reset();
        Ok(())
    }

    /// The loaded policy.
    pub fn policy(&self) -> &Policy<'a, LAYERS, WIDTH> {
        &self.policy
    }

    /// The deployment config.
    pub fn config(&self) -> &Deployment {
        &self.task.config
    }

    /// The plant's model the controller estimates and filters with (built from the config's
    /// plant).
    pub fn model(&self) -> &M {
        &self.task.model
    }

    /// The safety filter built from the config (None without one).
    pub fn filter(&self) -> Option<&BarrierFilter> {
        self.task.filter.as_ref()
    }

    /// Power-up state: no estimate, the actuator at the safe action.
    pub fn reset(&mut self) {
        self.task.reset();
    }

    /// One tick: `sample` is the newest sensor sample in state order (`None` if none arrived;
    /// a NaN component is a missing channel).
    pub fn tick(&mut self, sample: Option<&[f64]>) -> Tick {
        let (policy, scratch) = (&self.policy, &mut self.scratch);
        self.task.tick_with(sample, |obs, action| {
            policy.act(obs, scratch, action).is_ok()
        })
    }
}

/// The control task without its policy: each tick checks the sample, estimates the state,
/// asks a policy for the action on its observation, and takes the action through the safety
/// filter and the actuator's range and slew. [`Controller::tick`] is this tick with the int8
/// policy; a trainer runs it with the network it trains, so that training sees the estimate,
/// the filter and the limits the microcontroller applies, by the same code.
///
/// ```
/// use controller::{ControlLoop, Status};
/// let config = deployment::testing::pendulum_deployment_bytes();
/// let (config, model) = deployment::decode_with::<envs::AnyEnv>(&config).unwrap();
/// let mut task = ControlLoop::<8>::new(config, model).unwrap();
/// // No sample yet: the safe action, and the policy is not asked.
/// let t = task.tick_with(None, |_, _| unreachable!());
/// assert!(t.status.has(Status::NO_ESTIMATE));
/// // A hanging, still pendulum: the policy sees (cos, sin, rate) and its action goes out.
/// let t = task.tick_with(Some(&[3.14159, 0.0]), |obs, action| {
///     assert_eq!(obs.len(), 3);
///     action[0] = 0.5;
///     true
/// });
/// assert_eq!(t.policy_action, 0.5);
/// ```
#[derive(Clone, Debug)]
pub struct ControlLoop<const QUEUE: usize, M: Model = AnyEnv> {
    config: Deployment,
    model: M,
    filter: Option<BarrierFilter>,
    estimator: Estimator<QUEUE, M>,
    last_command: f64,
    /// The actuator's largest change in one control period (its slew limit times the period).
    slew_per_tick: Option<f64>,
    obs: [f32; MAX_OBS_DIM],
}

impl<const QUEUE: usize, M: Model> ControlLoop<QUEUE, M> {
    /// The loop for a decoded deployment config and its plant model (`deployment::decode_with`),
    /// after the checks [`Controller::boot`] makes of them, reset.
    pub fn new(config: Deployment, model: M) -> Result<Self, BootError> {
        let filter = Self::check(&config, model.spec())?;
        let mut task = Self::assemble(config, model, filter);
        task.reset();
        Ok(task)
    }

    /// The config's checks against the capacities, and its filter.
    // Out of line: inlined into the boot it took 144 bytes more flash on the M7 (2026-12-22).
    #[inline(never)]
    fn check(config: &Deployment, spec: &envs::Spec) -> Result<Option<BarrierFilter>, BootError> {
        let fits = spec.obs_dim <= MAX_OBS_DIM
            && spec.act_dim <= MAX_ACT_DIM
            && spec.state_dim <= MAX_STATE_DIM;
        if !fits {
            return Err(BootError::Dimensions);
        }
        if config.latency_ticks as usize + 1 > QUEUE {
            return Err(BootError::LatencyTooLong);
        }
        match &config.filter {
            Some(f) => BarrierFilter::new(&f.barriers, spec.state_dim, f.alpha, config.actuator)
                .and_then(|b| b.with_slack_weight(f.slack_weight))
                .map(Some)
                .map_err(BootError::Filter),
            None => Ok(None),
        }
    }

    // Inlined into the boot, so that the controller is built in its slot, not moved there.
    #[inline(always)]
    fn assemble(config: Deployment, model: M, filter: Option<BarrierFilter>) -> Self {
        ControlLoop {
            estimator: Estimator::new(model.clone()),
            model,
            filter,
            last_command: config.safe_action,
            slew_per_tick: config.rate_limit.map(|r| r * config.control_period_s),
            obs: [0.0; MAX_OBS_DIM],
            config,
        }
    }

    /// The deployment config.
    pub fn config(&self) -> &Deployment {
        &self.config
    }

    /// Power-up state: no estimate, the actuator at the safe action.
    pub fn reset(&mut self) {
        self.estimator.reset(&self.config);
        self.last_command = self.config.safe_action;
    }

    /// The actuator's reachable range from the previous command.
    fn reachable(&self) -> [f64; 2] {
        let [lo, hi] = self.config.actuator;
        match self.slew_per_tick {
            Some(step) => [
                (self.last_command - step).max(lo).min(hi),
                (self.last_command + step).min(hi).max(lo),
            ],
            None => [lo, hi],
        }
    }

    /// One tick: `sample` as for [`Controller::tick`]; `act` is the policy, asked only when
    /// there is a usable estimate: it gets the observation and writes the action, or refuses
    /// (`false`: the safe action).
    pub fn tick_with(
        &mut self,
        sample: Option<&[f64]>,
        act: impl FnOnce(&[f32], &mut [f32]) -> bool,
    ) -> Tick {
        let bounds = self.reachable();
        let mut tick = self.decide(sample, bounds, act);
        tick.command = envs::real::clamp(tick.command, bounds[0], bounds[1]);
        self.estimator.commanded(&self.config, tick.command);
        self.last_command = tick.command;
        tick
    }

    fn decide(
        &mut self,
        sample: Option<&[f64]>,
        bounds: [f64; 2],
        act: impl FnOnce(&[f32], &mut [f32]) -> bool,
    ) -> Tick {
        let mut status = Status::default();
        let (source, estimate) = self.estimator.update(&self.config, sample, &mut status);
        if source == Source::Predicted {
            status.set(Status::PREDICTED);
        }
        let mut tick = Tick {
            command: self.config.safe_action,
            policy_action: f64::NAN,
            status,
            bounds,
            state: heapless::Vec::new(),
            margin: 0.0,
        };
        let mut single = [0.0f32; MAX_STATE_DIM];
        let n = match estimate {
            Some(e) => {
                single[..e.len()].copy_from_slice(e);
                e.len()
            }
            None => {
                tick.status.set(Status::NO_ESTIMATE);
                return tick;
            }
        };
        let mut x = [0.0f64; MAX_STATE_DIM];
        for (d, s) in x.iter_mut().zip(&single) {
            *d = f64::from(*s);
        }
        let obs = &mut self.obs[..self.model.spec().obs_dim];
        if !observe(&mut self.model, &single[..n], &x[..n], obs) {
            tick.status.set(Status::NO_ESTIMATE);
            return tick;
        }
        let mut action = [0.0f32];
        if !act(obs, &mut action) {
            tick.status.set(Status::POLICY_REFUSED);
            return tick;
        }
        let u_policy = f64::from(action[0]);
        tick.policy_action = u_policy;
        let (Some(filter), Some(model)) = (&self.filter, self.model.control_affine()) else {
            tick.command = envs::real::clamp(u_policy, bounds[0], bounds[1]);
            return tick;
        };
        // Single precision where it is provably safe (the MCU's FPU), f64 otherwise.
        let Ok(filtered) = filter.filter_f32_within(model, &x[..n], u_policy, bounds) else {
            tick.status.set(Status::FILTER_FAILED);
            return tick;
        };
        tick.state = heapless::Vec::from_slice(&x[..n]).unwrap_or_default();
        tick.margin = filtered.margin;
        tick.command = filtered.u;
        if filtered.intervened {
            tick.status.set(Status::INTERVENED);
        }
        if !filtered.feasible {
            tick.status.set(Status::INFEASIBLE);
        }
        tick
    }
}

/// The policy's observation of the estimate (`single`, and `double` the same values in f64):
/// in f32 where the plant has an f32 form (an MCU's FPU is single precision; libm's f64 sine
/// and cosine cost about 2,500 instructions each in software on the Cortex-M4F), else
/// through the plant in f64. `false` for a state the plant refuses (beyond
/// [`envs::MAX_STATE_MAGNITUDE`]).
fn observe<M: Model>(model: &mut M, single: &[f32], double: &[f64], obs: &mut [f32]) -> bool {
    const LIMIT: f32 = envs::MAX_STATE_MAGNITUDE as f32;
    if single.iter().any(|v| !v.is_finite() || v.abs() > LIMIT) {
        return false;
    }
    model.observe_f32(single, obs) || model.reset_to_state(double, obs).is_ok()
}
