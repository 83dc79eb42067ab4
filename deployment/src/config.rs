use envs::{EnvId, MAX_STATE_DIM, Model, Spec};
use policy_core::format::{seal, unseal};
use safety_filter::{Barrier, MAX_BARRIERS};
use serde::{Deserialize, Serialize};

/// The first four bytes of a deployment config.
pub const MAGIC: [u8; 4] = *b"DCFG";
/// The format version this crate reads and writes (2: the prediction's steps per period and
/// the latency compensation replaced the plant step and its substeps; 3: the prediction's
/// arithmetic).
pub const VERSION: u16 = 3;
/// The longest plant name.
pub const MAX_PLANT_NAME: usize = 32;
/// The most RK4 steps per control period the prediction integrates (a 1 kHz model over a
/// 100 s tick).
pub const MAX_PREDICTION_STEPS: u32 = 100_000;

/// One sensor channel as the firmware sees it: the ADC's range, whether it wraps (an angle),
/// and how far a reading may be from the model's prediction before it is rejected.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Channel {
    /// Lowest reading, state units.
    pub low: f64,
    /// Highest reading, state units.
    pub high: f64,
    /// The component is an angle, wrapped into `[low, high)`.
    pub wrap: bool,
    /// Largest plausible |reading - prediction|; a reading further off is rejected. None:
    /// never rejected for implausibility.
    pub max_residual: Option<f64>,
}

/// The number format of the estimator's prediction: the core's FPU where it has one, fixed
/// point where it has none (there it took the pendulum's RK4 step from 11,067 instructions in
/// software f32 to 2,191 on the Cortex-M0: `envs::q16`).
///
/// ```
/// use deployment::{Arithmetic, boards};
/// assert_eq!(Arithmetic::for_board(boards::find("microbit").unwrap()), Arithmetic::Q16);
/// assert_eq!(Arithmetic::for_board(boards::find("netduinoplus2").unwrap()), Arithmetic::F32);
/// assert_eq!(Arithmetic::Q16.name(), "q16");
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Arithmetic {
    /// Single precision (the Cortex-M4F's, M7's, M33's and M55's FPUs).
    F32,
    /// Q16.16 fixed point (`envs::q16::Q16`), for plants with a Q16.16 form
    /// (`envs::ControlAffine::rk4_q16`); the others predict in f32.
    Q16,
}

impl Arithmetic {
    /// Every arithmetic, by [`Arithmetic::name`].
    pub const ALL: [Arithmetic; 2] = [Arithmetic::F32, Arithmetic::Q16];

    /// The cheaper on `board`: f32 on a core with an FPU, Q16.16 on one without.
    pub fn for_board(board: &crate::boards::Board) -> Arithmetic {
        match board.fpu {
            crate::boards::Fpu::None => Arithmetic::Q16,
            _ => Arithmetic::F32,
        }
    }

    /// Its name in a scenario (`f32`, `q16`).
    pub fn name(self) -> &'static str {
        match self {
            Arithmetic::F32 => "f32",
            Arithmetic::Q16 => "q16",
        }
    }
}

/// The safety filter's settings: the barriers (bounds already tightened by the scenario's
/// margin), the class-K gain and the slack weight.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FilterSettings {
    /// Class-K gain of the CBF condition, 1/s.
    pub alpha: f64,
    /// Weight of the normalised slack's square when the hard problem is infeasible.
    pub slack_weight: f64,
    /// The barriers.
    pub barriers: heapless::Vec<Barrier, MAX_BARRIERS>,
}

/// Everything the control task needs besides the policy.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Deployment {
    /// The `envs` plant whose model the firmware predicts with; the policy must be trained on it.
    pub plant: heapless::String<MAX_PLANT_NAME>,
    /// Control period, s.
    pub control_period_s: f64,
    /// RK4 steps per control period of the estimator's prediction (one is within a few
    /// millionths of a radian of a 1 kHz integration on the pendulum: `controller::estimator`).
    pub prediction_steps: u32,
    /// The number format the prediction computes in.
    pub prediction_arithmetic: Arithmetic,
    /// Whether the estimate acted on is predicted forward from the sample's time to the tick's,
    /// over the `latency_ticks` commands still in flight (a Smith-predictor-style forward
    /// prediction); without it the policy acts on the state `latency_ticks` periods old.
    pub compensate_latency: bool,
    /// The action applied when no estimate is usable or the policy or filter fails, actuator
    /// units.
    pub safe_action: f64,
    /// The actuator's range `[low, high]`, actuator units.
    pub actuator: [f64; 2],
    /// The actuator's slew limit, units per second (None: none).
    pub rate_limit: Option<f64>,
    /// One channel per state component, in the plant's state order.
    pub channels: heapless::Vec<Channel, MAX_STATE_DIM>,
    /// Ticks between a measurement and the tick that receives it.
    pub latency_ticks: u32,
    /// Most ticks in a row the firmware acts on predicted channels before it gives up on its
    /// estimate and applies the safe action until a fully valid sample arrives.
    pub max_predicted_ticks: u32,
    /// The safety filter (None: the policy's clipped action goes to the actuator).
    pub filter: Option<FilterSettings>,
}

/// Why a deployment config was refused, or could not be written.
///
/// ```
/// use deployment::{DeploymentError, decode};
/// assert_eq!(decode(b"DPOL..").unwrap_err(), DeploymentError::BadMagic);
/// assert_eq!(DeploymentError::BadMagic.to_string(), "not a deployment config (bad magic)");
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DeploymentError {
    /// It does not start with `DCFG`.
    BadMagic,
    /// A format version this build does not read.
    UnsupportedVersion(u16),
    /// Shorter than its contents.
    Truncated,
    /// The CRC-32 at the end does not match the bytes before it.
    BadCrc,
    /// The bytes do not decode as a deployment config, or there are bytes after it.
    Malformed,
    /// A value is out of range or disagrees with another; says which.
    Invalid(&'static str),
    /// The output buffer cannot hold the config.
    BufferTooSmall,
}

impl core::fmt::Display for DeploymentError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            DeploymentError::BadMagic => f.write_str("not a deployment config (bad magic)"),
            DeploymentError::UnsupportedVersion(v) => {
                write!(f, "unsupported deployment config version {v}")
            }
            DeploymentError::Truncated => f.write_str("deployment config is truncated"),
            DeploymentError::BadCrc => f.write_str("deployment config CRC mismatch"),
            DeploymentError::Malformed => f.write_str("deployment config is malformed"),
            DeploymentError::Invalid(what) => write!(f, "deployment config: {what}"),
            DeploymentError::BufferTooSmall => {
                f.write_str("the output buffer is too small for the deployment config")
            }
        }
    }
}

impl core::error::Error for DeploymentError {}

fn require(ok: bool, what: &'static str) -> Result<(), DeploymentError> {
    if ok {
        Ok(())
    } else {
        Err(DeploymentError::Invalid(what))
    }
}

fn positive(v: f64) -> bool {
    v.is_finite() && v > 0.0
}

impl Deployment {
    /// The plant.
    pub fn env(&self) -> Result<EnvId, DeploymentError> {
        self.plant
            .parse()
            .map_err(|_| DeploymentError::Invalid("unknown plant"))
    }

    /// The estimator's discretisation: the length of one of the prediction's
    /// `prediction_steps` RK4 steps, s (the whole period for a config that has not passed
    /// [`Deployment::check`], whose zero steps it refuses).
    ///
    /// ```
    /// let mut config = deployment::testing::pendulum_deployment();
    /// assert_eq!(config.prediction_step_s(), 0.05);
    /// config.prediction_steps = 50;
    /// assert_eq!(config.prediction_step_s(), 0.001);
    /// ```
    pub fn prediction_step_s(&self) -> f64 {
        self.control_period_s / f64::from(self.prediction_steps.max(1))
    }

    /// Checks every value, and that the parts agree with each other and with the plant.
    ///
    /// ```
    /// # let mut config = deployment::testing::pendulum_deployment();
    /// config.safe_action = 5.0; // beyond the ±2 N·m actuator
    /// assert!(config.check().unwrap_err().to_string().contains("safe action"));
    /// ```
    pub fn check(&self) -> Result<(), DeploymentError> {
        self.check_for(self.env()?.spec())
    }

    /// [`Deployment::check`] against a plant given by its spec (one outside `envs`).
    ///
    /// ```
    /// # let config = deployment::testing::pendulum_deployment();
    /// use envs::Plant;
    /// assert!(config.check_for(envs::pendulum::Pendulum::SPEC).is_ok());
    /// assert!(config.check_for(envs::reacher::Reacher::SPEC).is_err());
    /// ```
    pub fn check_for(&self, spec: &Spec) -> Result<(), DeploymentError> {
        require(
            positive(self.control_period_s),
            "control period must be positive and finite",
        )?;
        require(
            (1..=MAX_PREDICTION_STEPS).contains(&self.prediction_steps),
            "prediction steps out of range",
        )?;
        require(spec.act_dim == 1, "the controller drives one-input plants")?;
        let [lo, hi] = self.actuator;
        require(
            lo.is_finite() && hi.is_finite() && lo <= hi,
            "actuator range not finite and ordered",
        )?;
        require(
            self.safe_action.is_finite() && (lo..=hi).contains(&self.safe_action),
            "safe action outside the actuator's range",
        )?;
        require(
            self.rate_limit.is_none_or(positive),
            "rate limit must be positive and finite",
        )?;
        require(
            self.channels.len() == spec.state_dim,
            "one channel per state component",
        )?;
        for c in &self.channels {
            require(
                c.low.is_finite() && c.high.is_finite() && c.low < c.high,
                "channel range not finite and ordered",
            )?;
            require(
                c.max_residual.is_none_or(positive),
                "channel plausibility limit must be positive and finite",
            )?;
        }
        if let Some(f) = &self.filter {
            require(
                positive(f.alpha) && positive(f.slack_weight),
                "filter alpha and slack weight must be positive and finite",
            )?;
            require(!f.barriers.is_empty(), "a filter needs barriers")?;
            for b in &f.barriers {
                let ok = match *b {
                    Barrier::Linear(l) => {
                        l.state_dim == spec.state_dim
                            && l.d.is_finite()
                            && l.c.iter().all(|c| c.is_finite())
                    }
                    Barrier::SwingRate {
                        angle,
                        rate,
                        max_rate,
                        gravity_gain,
                    } => {
                        angle < spec.state_dim
                            && rate < spec.state_dim
                            && positive(max_rate)
                            && positive(gravity_gain)
                    }
                };
                require(ok, "a barrier does not fit the plant's state")?;
            }
        }
        Ok(())
    }
}

/// Writes a deployment config into `out` and returns its length.
pub fn encode(config: &Deployment, out: &mut [u8]) -> Result<usize, DeploymentError> {
    let head = out.get_mut(..6).ok_or(DeploymentError::BufferTooSmall)?;
    head[..4].copy_from_slice(&MAGIC);
    head[4..6].copy_from_slice(&VERSION.to_le_bytes());
    let body = out.get_mut(6..).ok_or(DeploymentError::BufferTooSmall)?;
    let n = postcard::to_slice(config, body)
        .map_err(|_| DeploymentError::BufferTooSmall)?
        .len();
    seal(out, 6 + n).ok_or(DeploymentError::BufferTooSmall)
}

/// Reads and checks a deployment config for one of `envs`' plants: magic, version, CRC, then
/// every value ([`Deployment::check`]).
pub fn decode(bytes: &[u8]) -> Result<Deployment, DeploymentError> {
    decode_for::<envs::AnyEnv>(bytes)
}

/// [`decode`] for the plants of a [`Model`] type (a user's own plant): the config's plant
/// must be one `M` knows.
///
/// ```
/// use deployment::{decode_for, encode};
/// use envs::{Episode, cartpole_swingup::CartpoleSwingup, pendulum::Pendulum};
/// # let config = deployment::testing::pendulum_deployment();
/// let mut buf = [0u8; 1024];
/// let n = encode(&config, &mut buf).unwrap();
/// assert!(decode_for::<Episode<Pendulum>>(&buf[..n]).is_ok());
/// assert!(decode_for::<Episode<CartpoleSwingup>>(&buf[..n]).is_err());
/// ```
pub fn decode_for<M: Model>(bytes: &[u8]) -> Result<Deployment, DeploymentError> {
    decode_with::<M>(bytes).map(|(config, _)| config)
}

/// [`decode_for`], also giving the plant's model (what a controller boots with).
///
/// ```
/// use deployment::{decode_with, encode};
/// use envs::{Env, Episode, pendulum::Pendulum};
/// # let config = deployment::testing::pendulum_deployment();
/// let mut buf = [0u8; 1024];
/// let n = encode(&config, &mut buf).unwrap();
/// let (_, model) = decode_with::<Episode<Pendulum>>(&buf[..n]).unwrap();
/// assert_eq!(model.spec().name, "pendulum");
/// ```
pub fn decode_with<M: Model>(bytes: &[u8]) -> Result<(Deployment, M), DeploymentError> {
    let config = unpack(bytes)?;
    let model = M::named(&config.plant).ok_or(DeploymentError::Invalid(
        "a plant this build has no model of",
    ))?;
    config.check_for(model.spec())?;
    Ok((config, model))
}

/// The plant a deployment config names, after its magic, version and CRC are checked (its
/// values are not: that needs the plant's model), e.g. for a firmware build to pick the one
/// plant it links.
///
/// ```
/// use deployment::plant_of;
/// # let config = deployment::testing::pendulum_deployment_bytes();
/// assert_eq!(plant_of(&config).unwrap(), "pendulum");
/// ```
pub fn plant_of(bytes: &[u8]) -> Result<heapless::String<MAX_PLANT_NAME>, DeploymentError> {
    unpack(bytes).map(|config| config.plant)
}

/// Magic, version, CRC and postcard: the config as written, its values unchecked. Out of
/// line, so that a caller's frame does not also hold postcard's 1.3 KB of temporaries: inlined
/// into the processor-in-the-loop boot it took that frame from 4,052 to 5,356 bytes, past the
/// micro:bit's room (16 KiB of RAM hold the boot buffer, the controller and the stack).
#[inline(never)]
fn unpack(bytes: &[u8]) -> Result<Deployment, DeploymentError> {
    let magic = bytes.get(..4).ok_or(if MAGIC.starts_with(bytes) {
        DeploymentError::Truncated
    } else {
        DeploymentError::BadMagic
    })?;
    if magic != MAGIC {
        return Err(DeploymentError::BadMagic);
    }
    let version = bytes.get(4..6).ok_or(DeploymentError::Truncated)?;
    let version = u16::from_le_bytes([version[0], version[1]]);
    if version != VERSION {
        return Err(DeploymentError::UnsupportedVersion(version));
    }
    let sealed = unseal(bytes)
        .filter(|s| s.body.len() >= 6)
        .ok_or(DeploymentError::Truncated)?;
    if !sealed.intact() {
        return Err(DeploymentError::BadCrc);
    }
    let (config, rest): (Deployment, &[u8]) =
        postcard::take_from_bytes(&sealed.body[6..]).map_err(|_| DeploymentError::Malformed)?;
    if !rest.is_empty() {
        return Err(DeploymentError::Malformed);
    }
    Ok(config)
}
