//! The plants that the trainer learns on, the firmware simulator checks against, and the
//! firmware runs on the microcontroller: `#![no_std]`, no heap, `libm` for all math.
//!
//! Each environment is a [`Plant`] (dynamics, reward, reset distribution, limits) wrapped in an
//! [`Episode`] that adds what Gymnasium's `make` adds around an env: seeding, the time limit
//! (truncation) and input checks. [`Env`] is the object-safe interface over both, in the
//! spirit of Gymnasium's API. Plants whose dynamics are control-affine, `x_dot = f(x) + g(x) u`,
//! also implement [`ControlAffine`], which the CBF safety filter is built on.
//!
//! | name | reference | obs | act | steps |
//! | --- | --- | --- | --- | --- |
//! | `pendulum` | Gymnasium `Pendulum-v1`, bit-faithful | 3 | 1 | 200 |
//! | `mountain-car` | Gymnasium `MountainCarContinuous-v0`, bit-faithful | 2 | 1 | 999 |
//! | `cartpole-swingup` | DeepMind Control Suite `cartpole/swingup`, rigid-rod ODE + RK4 | 5 | 1 | 1000 |
//! | `reacher` | Gymnasium `Reacher-v5`'s arm, rigid two-link ODE + RK4 | 10 | 2 | 50 |
//!
//! [`render`] draws each plant's state as a 64x64 RGB frame, for learning from pixels.
//!
//! Not here: vectorised envs, anything that allocates.
//!
//! ```
//! use envs::{Env, EnvId};
//! let mut env = EnvId::Pendulum.make();
//! let mut obs = [0.0f32; 3];
//! env.reset(Some(0), &mut obs).unwrap();
//! let step = env.step(&[0.5], &mut obs).unwrap();
//! assert!(step.reward <= 0.0 && !step.terminated && !step.truncated);
//! ```
#![no_std]
#![forbid(unsafe_code)]
#![warn(missing_docs)]

#[cfg(feature = "std")]
extern crate std;

mod any;
pub mod bounded;
pub mod cartpole_swingup;
pub mod math;
pub mod mountain_car;
pub mod pendulum;
pub mod q16;
pub mod reacher;
pub mod real;
pub mod render;
pub mod rng;

pub use any::{AnyEnv, EnvId, UnknownEnv};

use rng::NumpyRng;

/// Largest observation dimension of any environment here (reacher), for fixed-size buffers.
pub const MAX_OBS_DIM: usize = 10;
/// Largest action dimension of any environment here (reacher).
pub const MAX_ACT_DIM: usize = 2;
/// Largest physical state dimension of any environment here (reacher).
pub const MAX_STATE_DIM: usize = 6;

/// What an environment is: its name, dimensions, bounds and time base.
///
/// ```
/// use envs::{pendulum::Pendulum, Plant};
/// assert_eq!(Pendulum::SPEC.obs_dim, 3);
/// assert_eq!(Pendulum::SPEC.max_episode_steps, 200);
/// ```
#[derive(Debug, PartialEq)]
pub struct Spec {
    /// Short name used on the command line, e.g. `pendulum`.
    pub name: &'static str,
    /// What it reproduces, e.g. `Gymnasium Pendulum-v1`.
    pub reference: &'static str,
    /// Observation dimension.
    pub obs_dim: usize,
    /// Action dimension.
    pub act_dim: usize,
    /// Physical state dimension (what [`Env::reset_to_state`] takes and [`Env::state`] gives).
    pub state_dim: usize,
    /// The physical state's components by name, in order (scenario files, `--init-state`
    /// and reports use these).
    pub state_names: &'static [&'static str],
    /// Lower observation bounds (may be `-inf`).
    pub obs_low: &'static [f32],
    /// Upper observation bounds (may be `inf`).
    pub obs_high: &'static [f32],
    /// Lower action bounds; actions below are clipped as the reference clips them.
    pub action_low: &'static [f32],
    /// Upper action bounds.
    pub action_high: &'static [f32],
    /// Steps after which an episode is truncated (Gymnasium's `max_episode_steps`).
    pub max_episode_steps: u32,
    /// Simulated time per step, in seconds.
    pub dt: f64,
}

/// What one step returned, besides the observation.
///
/// ```
/// let s = envs::Step { reward: -1.0, terminated: false, truncated: true };
/// assert!(s.done());
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Step {
    /// The reward for this transition.
    pub reward: f64,
    /// The episode reached a terminal state (no bootstrapping past it).
    pub terminated: bool,
    /// The time limit ended the episode (the state is not terminal: bootstrap past it).
    pub truncated: bool,
}

impl Step {
    /// Whether the episode is over, for either reason.
    ///
    /// ```
    /// let s = envs::Step { reward: 0.0, terminated: false, truncated: false };
    /// assert!(!s.done());
    /// ```
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// Why an environment refused a call.
///
/// ```
/// use envs::{Env, EnvError, EnvId};
/// let mut env = EnvId::Pendulum.make();
/// let mut obs = [0.0f32; 3];
/// env.reset(Some(0), &mut obs).unwrap();
/// assert_eq!(env.step(&[f32::NAN], &mut obs), Err(EnvError::NonFiniteAction));
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EnvError {
    /// The action slice has the wrong length.
    ActionLength {
        /// The environment's action dimension.
        expected: usize,
        /// The length given.
        got: usize,
    },
    /// The observation buffer has the wrong length.
    ObservationLength {
        /// The environment's observation dimension.
        expected: usize,
        /// The length given.
        got: usize,
    },
    /// The state slice has the wrong length.
    StateLength {
        /// The environment's state dimension.
        expected: usize,
        /// The length given.
        got: usize,
    },
    /// An action component is NaN or infinite.
    NonFiniteAction,
    /// A state component is NaN or infinite.
    NonFiniteState,
    /// A state component's magnitude exceeds [`MAX_STATE_MAGNITUDE`].
    StateOutOfRange {
        /// Which component.
        index: usize,
    },
}

/// The largest magnitude a state component may be set to: no plant here has a state beyond
/// 10^6 of its units (rad, m, rad/s, m/s), and an angle of 10^6 rad still keeps 1e-10 rad
/// of f64 precision for the dynamics.
pub const MAX_STATE_MAGNITUDE: f64 = 1e6;

impl core::fmt::Display for EnvError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            EnvError::ActionLength { expected, got } => {
                write!(
                    f,
                    "action has {got} components, the environment takes {expected}"
                )
            }
            EnvError::ObservationLength { expected, got } => write!(
                f,
                "observation buffer has {got} slots, the environment gives {expected}"
            ),
            EnvError::StateLength { expected, got } => {
                write!(
                    f,
                    "state has {got} components, the environment has {expected}"
                )
            }
            EnvError::NonFiniteAction => f.write_str("action is not finite"),
            EnvError::NonFiniteState => f.write_str("state is not finite"),
            EnvError::StateOutOfRange { index } => write!(
                f,
                "state component {index} is beyond {MAX_STATE_MAGNITUDE:e} in magnitude"
            ),
        }
    }
}

impl core::error::Error for EnvError {}

/// A plant: dynamics, reward and reset distribution, with no episode bookkeeping.
///
/// Inputs arrive already checked by [`Episode`]: slices of the right length, finite values.
///
/// ```
/// use envs::{pendulum::Pendulum, Plant};
/// let mut p = Pendulum::default();
/// p.set_state(&[0.0, 0.0]);
/// let (reward, terminated) = p.advance(&[0.0]);
/// assert_eq!((reward, terminated), (0.0, false));
/// ```
pub trait Plant {
    /// Dimensions, bounds and time base.
    const SPEC: &'static Spec;
    /// Draws an initial state from the reset distribution.
    fn sample_state(&mut self, rng: &mut NumpyRng);
    /// Sets the physical state (length `SPEC.state_dim`, finite).
    fn set_state(&mut self, state: &[f64]);
    /// The physical state.
    fn state(&self) -> &[f64];
    /// Writes the observation of the current state (length `SPEC.obs_dim`).
    fn observe(&self, obs: &mut [f32]);
    /// Writes the observation of `state` computed in f32 alone (length `SPEC.state_dim` and
    /// `SPEC.obs_dim`), for a controller on an MCU whose FPU is single precision; `false` if
    /// the plant has no such form. It may differ from [`Plant::observe`] in the last bits.
    ///
    /// ```
    /// use envs::{Plant, pendulum::Pendulum};
    /// let mut obs = [0.0f32; 3];
    /// assert!(Pendulum::default().observe_f32(&[0.0, 2.0], &mut obs));
    /// assert_eq!(obs, [1.0, 0.0, 2.0]);
    /// ```
    fn observe_f32(&self, _state: &[f32], _obs: &mut [f32]) -> bool {
        false
    }
    /// Applies one action (length `SPEC.act_dim`, finite, not yet clipped) for one step;
    /// returns the reward and whether the new state is terminal.
    fn advance(&mut self, action: &[f32]) -> (f64, bool);
    /// The physical parameters a true plant may have apart from its model's (a firmware-sim
    /// scenario's `[mismatch]`), by name: none by default.
    const PARAMETERS: &'static [&'static str] = &[];
    /// The parameter of that name, to read or change (None for a name not in
    /// [`Plant::PARAMETERS`]).
    ///
    /// ```
    /// use envs::{Plant, pendulum::Pendulum};
    /// let mut p = Pendulum::default();
    /// *p.parameter_mut("m").unwrap() *= 1.3;
    /// assert_eq!(p.m, 1.3);
    /// assert!(p.parameter_mut("mass").is_none());
    /// ```
    fn parameter_mut(&mut self, _name: &str) -> Option<&mut f64> {
        None
    }
}

/// The interface the trainer, simulator and firmware program against.
///
/// ```
/// use envs::{Env, EnvId};
/// let mut env = EnvId::MountainCar.make();
/// let mut obs = [0.0f32; 2];
/// env.reset_to_state(&[-0.5, 0.0], &mut obs).unwrap();
/// assert_eq!(obs, [-0.5, 0.0]);
/// ```
pub trait Env {
    /// Dimensions, bounds and time base.
    fn spec(&self) -> &'static Spec;
    /// Starts an episode. `Some(seed)` reseeds the reset stream as Gymnasium's
    /// `reset(seed=...)` does; `None` continues it.
    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) -> Result<(), EnvError>;
    /// Starts an episode from an explicit physical state.
    fn reset_to_state(&mut self, state: &[f64], obs: &mut [f32]) -> Result<(), EnvError>;
    /// Advances one step, writing the new observation.
    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Result<Step, EnvError>;
    /// The physical state.
    fn state(&self) -> &[f64];
    /// Writes the observation of the current state.
    fn observe(&self, obs: &mut [f32]) -> Result<(), EnvError>;
    /// Steps taken since the last reset.
    fn elapsed_steps(&self) -> u32;
}

/// A plant model chosen by name when a controller boots: what the controller predicts and
/// filters with, and what `firmware-sim` simulates. [`AnyEnv`] is every plant of this crate;
/// an [`Episode`] of one plant, a user's own among them, is that plant alone.
///
/// ```
/// use envs::{AnyEnv, Env, Episode, Model, pendulum::Pendulum};
/// let any = AnyEnv::named("reacher").unwrap();
/// assert!(any.control_affine().is_some());
/// let one = Episode::<Pendulum>::named("pendulum").unwrap();
/// assert_eq!(one.spec().state_dim, 2);
/// assert!(Episode::<Pendulum>::named("reacher").is_none());
/// ```
pub trait Model: Env + Clone {
    /// The model of the plant named `name` (a deployment config's `plant`), if this type
    /// has it.
    fn named(name: &str) -> Option<Self>;
    /// The plant's control-affine dynamics, if it has them.
    fn control_affine(&self) -> Option<&dyn ControlAffine>;
    /// The plant's reward for a step from `before` to `after` under `action`, if its reward
    /// is a function of those ([`StepReward`]).
    fn step_reward(&self, before: &[f64], action: &[f32], after: &[f64]) -> Option<f64>;
    /// The plant's [`Plant::observe_f32`]: the observation of `state` in f32 alone, `false`
    /// if it has none. Lengths are checked: `false` on a wrong one.
    fn observe_f32(&self, state: &[f32], obs: &mut [f32]) -> bool;
    /// The plant's [`Plant::PARAMETERS`] (none by default).
    fn parameters(&self) -> &'static [&'static str] {
        &[]
    }
    /// The plant's [`Plant::parameter_mut`] (none by default).
    fn parameter_mut(&mut self, _name: &str) -> Option<&mut f64> {
        None
    }
}

impl<P> Model for Episode<P>
where
    P: Plant + ControlAffine + StepReward + Default + Clone,
{
    fn named(name: &str) -> Option<Self> {
        (name == P::SPEC.name).then(|| Episode::new(P::default()))
    }

    fn control_affine(&self) -> Option<&dyn ControlAffine> {
        Some(&self.plant)
    }

    fn step_reward(&self, before: &[f64], action: &[f32], after: &[f64]) -> Option<f64> {
        Some(self.plant.step_reward(before, action, after))
    }

    fn observe_f32(&self, state: &[f32], obs: &mut [f32]) -> bool {
        state.len() == P::SPEC.state_dim
            && obs.len() == P::SPEC.obs_dim
            && self.plant.observe_f32(state, obs)
    }

    fn parameters(&self) -> &'static [&'static str] {
        Episode::parameters(self)
    }

    fn parameter_mut(&mut self, name: &str) -> Option<&mut f64> {
        Episode::parameter_mut(self, name)
    }
}

/// A plant inside an episode: seeding, time limit and input checks, like Gymnasium's
/// `np_random` + `TimeLimit` + `PassiveEnvChecker` around an env.
///
/// A never-seeded episode behaves as if reset with seed 0 (there is no OS entropy here).
///
/// ```
/// use envs::{Env, Episode, pendulum::Pendulum};
/// let mut env = Episode::new(Pendulum::default());
/// let mut obs = [0.0f32; 3];
/// env.reset(Some(1), &mut obs).unwrap();
/// assert_eq!(env.elapsed_steps(), 0);
/// ```
#[derive(Clone, Debug)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Episode<P> {
    plant: P,
    rng: NumpyRng,
    elapsed: u32,
}

impl<P: Plant> Episode<P> {
    /// Wraps a plant.
    ///
    /// ```
    /// use envs::{Episode, mountain_car::MountainCar};
    /// let env = Episode::new(MountainCar::default());
    /// ```
    pub fn new(plant: P) -> Self {
        Episode {
            plant,
            rng: NumpyRng::from_seed(0),
            elapsed: 0,
        }
    }

    /// The plant, e.g. for its [`ControlAffine`] model.
    ///
    /// ```
    /// use envs::{Episode, pendulum::Pendulum};
    /// let env = Episode::new(Pendulum::default());
    /// assert_eq!(env.plant().g, 10.0);
    /// ```
    pub fn plant(&self) -> &P {
        &self.plant
    }

    /// The plant's [`Plant::PARAMETERS`].
    pub fn parameters(&self) -> &'static [&'static str] {
        P::PARAMETERS
    }

    /// The plant's [`Plant::parameter_mut`]: a parameter to read or change, by name.
    ///
    /// ```
    /// use envs::{Episode, pendulum::Pendulum};
    /// let mut env = Episode::new(Pendulum::default());
    /// *env.parameter_mut("l").unwrap() = 1.2;
    /// assert_eq!(env.plant().l, 1.2);
    /// ```
    pub fn parameter_mut(&mut self, name: &str) -> Option<&mut f64> {
        self.plant.parameter_mut(name)
    }
}

fn check_len(
    expected: usize,
    got: usize,
    err: fn(usize, usize) -> EnvError,
) -> Result<(), EnvError> {
    if expected == got {
        Ok(())
    } else {
        Err(err(expected, got))
    }
}

fn obs_len_error(expected: usize, got: usize) -> EnvError {
    EnvError::ObservationLength { expected, got }
}

impl<P: Plant> Env for Episode<P> {
    fn spec(&self) -> &'static Spec {
        P::SPEC
    }

    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) -> Result<(), EnvError> {
        check_len(P::SPEC.obs_dim, obs.len(), obs_len_error)?;
        if let Some(seed) = seed {
            self.rng = NumpyRng::from_seed(seed);
        }
        self.plant.sample_state(&mut self.rng);
        self.elapsed = 0;
        self.plant.observe(obs);
        Ok(())
    }

    fn reset_to_state(&mut self, state: &[f64], obs: &mut [f32]) -> Result<(), EnvError> {
        check_len(P::SPEC.obs_dim, obs.len(), obs_len_error)?;
        check_len(P::SPEC.state_dim, state.len(), |expected, got| {
            EnvError::StateLength { expected, got }
        })?;
        if !state.iter().all(|x| x.is_finite()) {
            return Err(EnvError::NonFiniteState);
        }
        if let Some(index) = state.iter().position(|x| x.abs() > MAX_STATE_MAGNITUDE) {
            return Err(EnvError::StateOutOfRange { index });
        }
        self.plant.set_state(state);
        self.elapsed = 0;
        self.plant.observe(obs);
        Ok(())
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Result<Step, EnvError> {
        check_len(P::SPEC.obs_dim, obs.len(), obs_len_error)?;
        check_len(P::SPEC.act_dim, action.len(), |expected, got| {
            EnvError::ActionLength { expected, got }
        })?;
        if !action.iter().all(|a| a.is_finite()) {
            return Err(EnvError::NonFiniteAction);
        }
        let (reward, terminated) = self.plant.advance(action);
        self.elapsed = self.elapsed.saturating_add(1);
        self.plant.observe(obs);
        Ok(Step {
            reward,
            terminated,
            truncated: self.elapsed >= P::SPEC.max_episode_steps,
        })
    }

    fn state(&self) -> &[f64] {
        self.plant.state()
    }

    fn observe(&self, obs: &mut [f32]) -> Result<(), EnvError> {
        check_len(P::SPEC.obs_dim, obs.len(), obs_len_error)?;
        self.plant.observe(obs);
        Ok(())
    }

    fn elapsed_steps(&self) -> u32 {
        self.elapsed
    }
}

/// A plant's reward for one step as a function of the state it started from, the action (as
/// given, before clipping) and the state it ended in: the value its step returns, also for
/// states another integrator produced (firmware-sim's finer RK4 between ticks).
///
/// ```
/// use envs::{Plant, StepReward, pendulum::Pendulum};
/// let mut p = Pendulum::default();
/// p.set_state(&[0.5, 1.0]);
/// let before = [0.5, 1.0];
/// let (reward, _) = p.advance(&[0.3]);
/// assert_eq!(reward, p.step_reward(&before, &[0.3], p.state()));
/// ```
pub trait StepReward {
    /// The reward of the step from `before` to `after` under `action`.
    fn step_reward(&self, before: &[f64], action: &[f32], after: &[f64]) -> f64;
}

/// Continuous-time control-affine dynamics `x_dot = f(x) + g(x) u` over the physical state,
/// valid inside the state limits (walls and speed clips are outside the model).
///
/// `u` is the clipped action in the environment's own units (the same numbers the policy
/// outputs), so `g` includes any actuator gain.
///
/// ```
/// use envs::{ControlAffine, pendulum::Pendulum};
/// let p = Pendulum::default();
/// let (mut f, mut g) = ([0.0; 2], [0.0; 2]);
/// p.drift(&[0.0, 1.0], &mut f);
/// p.input_matrix(&[0.0, 1.0], &mut g);
/// assert_eq!(f, [1.0, 0.0]);
/// assert_eq!(g, [0.0, 3.0]);
/// ```
pub trait ControlAffine {
    /// Writes `f(x)` (length `state_dim`).
    fn drift(&self, x: &[f64], f: &mut [f64]);
    /// Writes `g(x)` row-major, `state_dim` rows by `act_dim` columns.
    fn input_matrix(&self, x: &[f64], g: &mut [f64]);
    /// `f(x)` in f32 with a bound on its rounding error ([`bounded`]), for the safety
    /// filter's single-precision path; `false` if the model has no such form (the filter
    /// then computes in f64).
    ///
    /// ```
    /// use envs::{ControlAffine, bounded::Bounded, pendulum::Pendulum};
    /// let x = [Bounded::input(0.5), Bounded::input(1.0)];
    /// let mut f = [Bounded::input(0.0); 2];
    /// assert!(Pendulum::default().drift_bounded(&x, &mut f));
    /// assert!((f64::from(f[1].value) - 15.0 * libm::sin(0.5)).abs() <= f64::from(f[1].error));
    /// ```
    fn drift_bounded(&self, _x: &[bounded::Bounded], _f: &mut [bounded::Bounded]) -> bool {
        false
    }
    /// `g(x)` in f32 with a bound on its rounding error, as [`ControlAffine::drift_bounded`].
    fn input_matrix_bounded(&self, _x: &[bounded::Bounded], _g: &mut [bounded::Bounded]) -> bool {
        false
    }
    /// `steps` RK4 steps of `dt` seconds under the held input `u`, in plain f32 and in place,
    /// for a prediction on an MCU's single-precision FPU; `false`, and `x` unchanged, if the
    /// model has no f32 form (the prediction then computes in f64). The model's coefficients
    /// are worked out once per call, not once per evaluation: on the Cortex-M4F each f64
    /// parameter converted to f32 costs about 35 instructions.
    ///
    /// ```
    /// use envs::{ControlAffine, pendulum::Pendulum, rk4_control_affine};
    /// let (mut x, mut y) = ([0.5f32, 1.0], [0.5f64, 1.0]);
    /// assert!(Pendulum::default().rk4_f32(&mut x, &[1.0], 0.05, 1));
    /// rk4_control_affine(&Pendulum::default(), &mut y, &[1.0], 0.05);
    /// assert!((f64::from(x[0]) - y[0]).abs() < 1e-6 && (f64::from(x[1]) - y[1]).abs() < 1e-5);
    /// ```
    fn rk4_f32(&self, _x: &mut [f32], _u: &[f32], _dt: f32, _steps: u32) -> bool {
        false
    }
    /// [`ControlAffine::rk4_f32`] in Q16.16 fixed point ([`q16::Q16`]), for a prediction on a
    /// core without an FPU; `false`, and `x` unchanged, if the model has no Q16.16 form (the
    /// prediction then computes in f32). A plant has one when its states, derivatives and step
    /// keep well inside Q16.16's range and resolution (the pendulum's do; the cartpole's 10 ms
    /// step is 109 steps of 2^-16 over six, too coarse for its RK4 weights).
    ///
    /// ```
    /// use envs::{ControlAffine, pendulum::Pendulum, q16::Q16};
    /// let mut x = [Q16::from_f32(0.5), Q16::from_f32(1.0)];
    /// let mut y = [0.5f32, 1.0];
    /// assert!(Pendulum::default().rk4_q16(&mut x, &[Q16::from_f32(1.0)], Q16::from_f32(0.05), 1));
    /// assert!(Pendulum::default().rk4_f32(&mut y, &[1.0], 0.05, 1));
    /// assert!((x[0].to_f32() - y[0]).abs() < 2e-4 && (x[1].to_f32() - y[1]).abs() < 5e-4);
    /// ```
    fn rk4_q16(&self, _x: &mut [q16::Q16], _u: &[q16::Q16], _dt: q16::Q16, _steps: u32) -> bool {
        false
    }
}

/// The 2x2 mass matrix and the generalised forces of a two-degree-of-freedom system.
pub(crate) struct Manipulator {
    pub mass: [[f64; 2]; 2],
    pub force: [f64; 2],
}

impl Manipulator {
    /// Solves `mass * qddot = force` (the mass matrix is symmetric positive definite).
    pub fn accelerations(&self) -> [f64; 2] {
        let [[a, b], [c, d]] = self.mass;
        let det = a * d - b * c;
        [
            (d * self.force[0] - b * self.force[1]) / det,
            (a * self.force[1] - c * self.force[0]) / det,
        ]
    }
}

/// A hard stop at `|q_k| = limit` for a two-degree-of-freedom state `(q0, q1, q0dot, q1dot)`:
/// the coordinate is held at the limit and, if it was moving outwards, a plastic impact
/// (an impulse `p` along `k` with `M dq = e_k p`) brings its rate to rest and passes the
/// matching change to the other coordinate. `mass` gives the mass matrix at a state.
fn hard_stop(x: &mut [f64; 4], k: usize, limit: f64, mass: impl Fn(&[f64; 4]) -> [[f64; 2]; 2]) {
    if libm::fabs(x[k]) < limit {
        return;
    }
    x[k] = real::clamp(x[k], -limit, limit);
    if x[k] * x[2 + k] > 0.0 {
        let [[a, b], [c, d]] = mass(x);
        let det = a * d - b * c;
        let inv = [[d / det, -b / det], [-c / det, a / det]];
        let p = -x[2 + k] / inv[k][k];
        let other = 1 - k;
        x[2 + other] += inv[other][k] * p;
        // Exactly at rest, not a rounding residue that still points into the stop.
        x[2 + k] = 0.0;
    }
}

/// One classic fourth-order Runge-Kutta step of `x_dot = deriv(x)` over `dt` seconds, in any
/// [`Real`](real::Real) (f64 for the plants, f32 for the controller's prediction on an MCU).
///
/// ```
/// // x_dot = -x from 1 over 0.1 s: within 1e-7 of exp(-0.1).
/// let x = envs::rk4(&[1.0], 0.1, |x| [-x[0]]);
/// assert!((x[0] - (-0.1f64).exp()).abs() < 1e-7);
/// ```
pub fn rk4<R: real::Real, const N: usize>(
    x: &[R; N],
    dt: R,
    deriv: impl Fn(&[R; N]) -> [R; N],
) -> [R; N] {
    let add = |a: &[R; N], k: &[R; N], h: R| core::array::from_fn(|i| a[i] + h * k[i]);
    let (two, six) = (R::constant(2.0), R::constant(6.0));
    let k1 = deriv(x);
    let k2 = deriv(&add(x, &k1, dt / two));
    let k3 = deriv(&add(x, &k2, dt / two));
    let k4 = deriv(&add(x, &k3, dt));
    core::array::from_fn(|i| x[i] + dt / six * (k1[i] + two * k2[i] + two * k3[i] + k4[i]))
}

/// One RK4 step of a control-affine model, `x_dot = f(x) + g(x) u` with `u` held, over
/// `dt` seconds, in place. `x` has the model's state dimension (at most [`MAX_STATE_DIM`])
/// and `u` its action dimension (at most [`MAX_ACT_DIM`]); longer slices are cut there.
///
/// ```
/// use envs::{pendulum::Pendulum, rk4_control_affine};
/// // Upright and still, no torque: an equilibrium.
/// let mut x = [0.0, 0.0];
/// rk4_control_affine(&Pendulum::default(), &mut x, &[0.0], 0.01);
/// assert_eq!(x, [0.0, 0.0]);
/// ```
pub fn rk4_control_affine(model: &dyn ControlAffine, x: &mut [f64], u: &[f64], dt: f64) {
    rk4_affine_in(x, u, dt, |x, f, g| {
        model.drift(x, f);
        model.input_matrix(x, g);
    });
}

/// `steps` RK4 steps of a one-input model `x_dot = f(x) + g(x) u` of `N` states, with
/// `model` writing `f(x)` and `g(x)`: a plant's [`ControlAffine::rk4_f32`], the built-in
/// plants' and a user's (`examples/dc-motor`). `false`, and `x` unchanged, unless `x` has `N`
/// components and `u` one.
///
/// ```
/// // x' = -x + u, from 1 with u = 0, over 0.1 s in ten steps: e^-0.1.
/// let mut x = [1.0f32];
/// assert!(envs::rk4_steps::<f32, 1>(&mut x, &[0.0], 0.01, 10, |x, f, g| {
///     f[0] = -x[0];
///     g[0] = 1.0;
/// }));
/// assert!((x[0] - (-0.1f32).exp()).abs() < 1e-6);
/// ```
pub fn rk4_steps<R: real::Real, const N: usize>(
    x: &mut [R],
    u: &[R],
    dt: R,
    steps: u32,
    model: impl Fn(&[R], &mut [R], &mut [R]),
) -> bool {
    let (Ok(state), &[u]) = (<&mut [R; N]>::try_from(x), u) else {
        return false;
    };
    let zero = R::constant(0.0);
    for _ in 0..steps {
        *state = rk4(state, dt, |x| {
            let (mut f, mut g) = ([zero; N], [zero; N]);
            model(x, &mut f, &mut g);
            core::array::from_fn(|i| f[i] + g[i] * u)
        });
    }
    true
}

/// The RK4 step of `x_dot = f(x) + g(x) u`, with `model` writing `f(x)` and `g(x)`.
fn rk4_affine_in<R: real::Real>(
    x: &mut [R],
    u: &[R],
    dt: R,
    model: impl Fn(&[R], &mut [R], &mut [R]),
) {
    let zero = R::constant(0.0);
    let n = x.len().min(MAX_STATE_DIM);
    let m = u.len().min(MAX_ACT_DIM);
    let mut padded = [zero; MAX_STATE_DIM];
    padded[..n].copy_from_slice(&x[..n]);
    let next = rk4(&padded, dt, |x| {
        let (mut f, mut g) = ([zero; MAX_STATE_DIM], [zero; MAX_STATE_DIM * MAX_ACT_DIM]);
        model(&x[..n], &mut f[..n], &mut g[..n * m]);
        for (i, fi) in f.iter_mut().enumerate().take(n) {
            // Summed from -0 first, as f64's `Sum` does: the plants' bits are unchanged.
            let gu = (0..m).fold(R::constant(-0.0), |acc, j| acc + g[i * m + j] * u[j]);
            *fi = *fi + gu;
        }
        f
    });
    x[..n].copy_from_slice(&next[..n]);
}

/// Wraps `v` into `[low, high)`, as an angle sensor or an angle state wraps: in f64 (the
/// simulated sensors) or f32 (the controller's estimator).
///
/// ```
/// use core::f64::consts::PI;
/// assert!((envs::wrap(3.0 * PI, -PI, PI) + PI).abs() < 1e-12);
/// assert_eq!(envs::wrap(-0.5, 0.0, 2.0), 1.5);
/// assert_eq!(envs::wrap(7.0f32, -4.0, 4.0), -1.0);
/// ```
pub fn wrap<T>(v: T, low: T, high: T) -> T
where
    T: Copy + Default + PartialOrd + core::ops::Add<Output = T> + core::ops::Sub<Output = T>,
    T: core::ops::Rem<Output = T> + core::ops::Neg<Output = T>,
{
    // Already inside: as it is (and a tenth of the cost in software f64 on an MCU).
    if low <= v && v < high {
        return v;
    }
    // `rem_euclid` is std-only; this is its definition.
    let zero = T::default();
    let span = high - low;
    let r = (v - low) % span;
    let magnitude = if span < zero { -span } else { span };
    low + if r < zero { r + magnitude } else { r }
}

/// DeepMind Control Suite's `rewards.tolerance` with `bounds = (0, 0)`: 1 at zero, falling to
/// `value_at_margin` at distance `margin`.
fn tolerance(x: f64, margin: f64, value_at_margin: f64, sigmoid: Sigmoid) -> f64 {
    if x == 0.0 {
        return 1.0;
    }
    let d = libm::fabs(x) / margin;
    match sigmoid {
        Sigmoid::Gaussian => {
            let scale = libm::sqrt(-2.0 * libm::log(value_at_margin));
            libm::exp(-0.5 * (d * scale) * (d * scale))
        }
        Sigmoid::Quadratic => {
            let scale = libm::sqrt(1.0 - value_at_margin);
            let s = d * scale;
            if libm::fabs(s) < 1.0 {
                1.0 - s * s
            } else {
                0.0
            }
        }
    }
}

#[derive(Clone, Copy)]
enum Sigmoid {
    Gaussian,
    Quadratic,
}
