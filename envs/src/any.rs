//! Choosing an environment by name, without a heap: [`EnvId`] and the [`AnyEnv`] enum.

use crate::cartpole_swingup::CartpoleSwingup;
use crate::math::Math;
use crate::mountain_car::MountainCar;
use crate::pendulum::Pendulum;
use crate::reacher::Reacher;
use crate::{ControlAffine, Env, EnvError, Episode, Plant, Spec, Step};

/// The environments this crate provides.
///
/// ```
/// use envs::EnvId;
/// let id: EnvId = "cartpole-swingup".parse().unwrap();
/// assert_eq!(id.spec().obs_dim, 5);
/// assert!("cartpole".parse::<EnvId>().is_err());
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
// Serialised by its command-line name.
#[cfg_attr(feature = "serde", serde(rename_all = "kebab-case"))]
pub enum EnvId {
    /// Gymnasium `Pendulum-v1`.
    Pendulum,
    /// Gymnasium `MountainCarContinuous-v0`.
    MountainCar,
    /// DMC `cartpole/swingup`.
    CartpoleSwingup,
    /// The two-link reacher.
    Reacher,
}

/// A name that is not one of [`EnvId::ALL`].
///
/// ```
/// let err = "walker".parse::<envs::EnvId>().unwrap_err();
/// assert!(err.to_string().contains("pendulum"));
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct UnknownEnv;

impl core::fmt::Display for UnknownEnv {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("unknown environment; expected one of")?;
        for id in EnvId::ALL {
            write!(f, " {}", id.name())?;
        }
        Ok(())
    }
}

impl core::error::Error for UnknownEnv {}

impl EnvId {
    /// Every environment, in a fixed order.
    pub const ALL: [EnvId; 4] = [
        EnvId::Pendulum,
        EnvId::MountainCar,
        EnvId::CartpoleSwingup,
        EnvId::Reacher,
    ];

    /// The environment's specification.
    ///
    /// ```
    /// assert_eq!(envs::EnvId::Reacher.spec().act_dim, 2);
    /// ```
    pub fn spec(self) -> &'static Spec {
        match self {
            EnvId::Pendulum => Pendulum::SPEC,
            EnvId::MountainCar => MountainCar::SPEC,
            EnvId::CartpoleSwingup => CartpoleSwingup::SPEC,
            EnvId::Reacher => Reacher::SPEC,
        }
    }

    /// The command-line name, e.g. `mountain-car`.
    ///
    /// ```
    /// assert_eq!(envs::EnvId::MountainCar.name(), "mountain-car");
    /// ```
    pub fn name(self) -> &'static str {
        self.spec().name
    }

    /// A fresh environment with default parameters.
    ///
    /// ```
    /// use envs::{Env, EnvId};
    /// assert_eq!(EnvId::Pendulum.make().spec().name, "pendulum");
    /// ```
    pub fn make(self) -> AnyEnv {
        self.make_with(Math::Portable)
    }

    /// A fresh environment whose transcendental functions come from `math` where it reproduces a
    /// Python reference's arithmetic (pendulum, mountain car); the others ignore it.
    ///
    /// ```
    /// use envs::{EnvId, math::Math};
    /// assert_eq!(EnvId::Reacher.make_with(Math::Portable).control_affine().is_some(), true);
    /// ```
    pub fn make_with(self, math: Math) -> AnyEnv {
        match self {
            EnvId::Pendulum => {
                let mut plant = Pendulum::default();
                plant.math = math;
                AnyEnv::Pendulum(Episode::new(plant))
            }
            EnvId::MountainCar => {
                let mut plant = MountainCar::default();
                plant.math = math;
                AnyEnv::MountainCar(Episode::new(plant))
            }
            EnvId::CartpoleSwingup => {
                AnyEnv::CartpoleSwingup(Episode::new(CartpoleSwingup::default()))
            }
            EnvId::Reacher => AnyEnv::Reacher(Episode::new(Reacher::default())),
        }
    }
}

impl core::str::FromStr for EnvId {
    type Err = UnknownEnv;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        EnvId::ALL
            .into_iter()
            .find(|id| id.name() == s)
            .ok_or(UnknownEnv)
    }
}

/// Any of this crate's environments, chosen at run time.
///
/// ```
/// use envs::{Env, EnvId};
/// let mut env = EnvId::Reacher.make();
/// let mut obs = [0.0f32; 10];
/// env.reset(Some(3), &mut obs).unwrap();
/// assert!(env.control_affine().is_some());
/// ```
#[derive(Clone, Debug)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum AnyEnv {
    /// Pendulum-v1.
    Pendulum(Episode<Pendulum>),
    /// MountainCarContinuous-v0.
    MountainCar(Episode<MountainCar>),
    /// Cartpole swing-up.
    CartpoleSwingup(Episode<CartpoleSwingup>),
    /// Two-link reacher.
    Reacher(Episode<Reacher>),
}

macro_rules! each_env {
    ($self:expr, $env:ident => $body:expr) => {
        match $self {
            AnyEnv::Pendulum($env) => $body,
            AnyEnv::MountainCar($env) => $body,
            AnyEnv::CartpoleSwingup($env) => $body,
            AnyEnv::Reacher($env) => $body,
        }
    };
}

impl AnyEnv {
    /// The plant's control-affine model, where its dynamics have one (not mountain car,
    /// whose state update clips inside the step).
    ///
    /// ```
    /// use envs::EnvId;
    /// assert!(EnvId::MountainCar.make().control_affine().is_none());
    /// ```
    pub fn control_affine(&self) -> Option<&dyn ControlAffine> {
        match self {
            AnyEnv::Pendulum(e) => Some(e.plant()),
            AnyEnv::MountainCar(_) => None,
            AnyEnv::CartpoleSwingup(e) => Some(e.plant()),
            AnyEnv::Reacher(e) => Some(e.plant()),
        }
    }

    /// The plant's reward for a step from `before` to `after` under `action`, for the plants
    /// whose reward is a function of those ([`crate::StepReward`]).
    pub fn step_reward(&self, before: &[f64], action: &[f32], after: &[f64]) -> Option<f64> {
        use crate::StepReward;
        match self {
            AnyEnv::Pendulum(e) => Some(e.plant().step_reward(before, action, after)),
            AnyEnv::CartpoleSwingup(e) => Some(e.plant().step_reward(before, action, after)),
            AnyEnv::MountainCar(_) | AnyEnv::Reacher(_) => None,
        }
    }

    /// Which environment this is.
    ///
    /// ```
    /// use envs::EnvId;
    /// assert_eq!(EnvId::Reacher.make().id(), EnvId::Reacher);
    /// ```
    pub fn id(&self) -> EnvId {
        match self {
            AnyEnv::Pendulum(_) => EnvId::Pendulum,
            AnyEnv::MountainCar(_) => EnvId::MountainCar,
            AnyEnv::CartpoleSwingup(_) => EnvId::CartpoleSwingup,
            AnyEnv::Reacher(_) => EnvId::Reacher,
        }
    }
}

impl crate::Model for AnyEnv {
    fn named(name: &str) -> Option<Self> {
        name.parse::<EnvId>().ok().map(EnvId::make)
    }

    fn control_affine(&self) -> Option<&dyn ControlAffine> {
        AnyEnv::control_affine(self)
    }

    fn step_reward(&self, before: &[f64], action: &[f32], after: &[f64]) -> Option<f64> {
        AnyEnv::step_reward(self, before, action, after)
    }

    fn observe_f32(&self, state: &[f32], obs: &mut [f32]) -> bool {
        use crate::Plant;
        let spec = Env::spec(self);
        state.len() == spec.state_dim
            && obs.len() == spec.obs_dim
            && each_env!(self, e => e.plant().observe_f32(state, obs))
    }

    fn parameters(&self) -> &'static [&'static str] {
        each_env!(self, e => e.parameters())
    }

    fn parameter_mut(&mut self, name: &str) -> Option<&mut f64> {
        each_env!(self, e => e.parameter_mut(name))
    }
}

impl Env for AnyEnv {
    fn spec(&self) -> &'static Spec {
        each_env!(self, e => e.spec())
    }

    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) -> Result<(), EnvError> {
        each_env!(self, e => e.reset(seed, obs))
    }

    fn reset_to_state(&mut self, state: &[f64], obs: &mut [f32]) -> Result<(), EnvError> {
        each_env!(self, e => e.reset_to_state(state, obs))
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Result<Step, EnvError> {
        each_env!(self, e => e.step(action, obs))
    }

    fn state(&self) -> &[f64] {
        each_env!(self, e => e.state())
    }

    fn observe(&self, obs: &mut [f32]) -> Result<(), EnvError> {
        each_env!(self, e => e.observe(obs))
    }

    fn elapsed_steps(&self) -> u32 {
        each_env!(self, e => e.elapsed_steps())
    }
}
