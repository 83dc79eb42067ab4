//! Gymnasium `MountainCarContinuous-v0`, reproduced operation for operation.
//!
//! State `(position, velocity)`. With `force = min(max(a, -1), 1)`
//! (gymnasium/envs/classic_control/continuous_mountain_car.py):
//!
//! ```text
//! velocity' = clip(velocity + 0.0015 force - 0.0025 cos(3 position), -0.07, 0.07)
//! position' = clip(position + velocity', -1.2, 0.6);  velocity' = 0 if at -1.2 and moving left
//! terminated = position' >= 0.45 and velocity' >= 0
//! reward = 100 [terminated] - 0.1 a^2        (a: the action as given, not clipped)
//! ```
//!
//! The state is stored as float32 after every step, while the reset state is float64, so the
//! first step computes in float64 and later ones in float32; a clipped force or velocity is a
//! Python float. NumPy 2 promotes a Python float against a float32 to float32, and this file
//! follows those rules literally with a small three-kind scalar ([`Np`]) instead of
//! special-casing them. Truncated at 999 steps; the reset draws `position ~ U(-0.6, -0.4)`,
//! `velocity = 0` from NumPy's stream.
//!
//! ```
//! use envs::{Plant, mountain_car::MountainCar};
//! let mut car = MountainCar::default();
//! car.set_state(&[0.5, 0.01]);
//! let (reward, terminated) = car.advance(&[0.0]);
//! assert!(terminated && reward == 100.0);
//! ```

use crate::math::Math;
use crate::rng::NumpyRng;
use crate::{Plant, Spec};

/// Force to velocity gain per step (MountainCarContinuous-v0 `power`).
pub const POWER: f64 = 0.0015;
/// Largest speed, position units per step.
pub const MAX_SPEED: f64 = 0.07;
/// Left wall.
pub const MIN_POSITION: f64 = -1.2;
/// Right wall.
pub const MAX_POSITION: f64 = 0.6;
/// Goal position (the flag).
pub const GOAL_POSITION: f64 = 0.45;
/// Least velocity at the goal that counts as reaching it.
pub const GOAL_VELOCITY: f64 = 0.0;

/// A NumPy 2 scalar as it flows through the reference code: a Python float (weak: it takes
/// the other operand's type), a `np.float64`, or a `np.float32`.
#[derive(Clone, Copy, Debug)]
enum Np {
    Py(f64),
    F64(f64),
    F32(f32),
}

impl Np {
    fn value(self) -> f64 {
        match self {
            Np::Py(v) | Np::F64(v) => v,
            Np::F32(v) => f64::from(v),
        }
    }

    /// Applies a binary operation in the promoted type (NEP 50).
    fn op(self, rhs: Np, f64_op: fn(f64, f64) -> f64, f32_op: fn(f32, f32) -> f32) -> Np {
        match (self, rhs) {
            (Np::F64(_), _) | (_, Np::F64(_)) => Np::F64(f64_op(self.value(), rhs.value())),
            (Np::F32(_), _) | (_, Np::F32(_)) => {
                Np::F32(f32_op(self.value() as f32, rhs.value() as f32))
            }
            (Np::Py(a), Np::Py(b)) => Np::Py(f64_op(a, b)),
        }
    }

    fn add(self, rhs: Np) -> Np {
        self.op(rhs, |a, b| a + b, |a, b| a + b)
    }

    fn sub(self, rhs: Np) -> Np {
        self.op(rhs, |a, b| a - b, |a, b| a - b)
    }

    fn mul(self, rhs: Np) -> Np {
        self.op(rhs, |a, b| a * b, |a, b| a * b)
    }

    /// Compares in the promoted type, as NumPy does.
    fn cmp(self, rhs: Np) -> Option<core::cmp::Ordering> {
        match (self, rhs) {
            (Np::F32(a), Np::Py(b)) => a.partial_cmp(&(b as f32)),
            (Np::Py(a), Np::F32(b)) => (a as f32).partial_cmp(&b),
            _ => self.value().partial_cmp(&rhs.value()),
        }
    }

    fn gt(self, rhs: Np) -> bool {
        self.cmp(rhs) == Some(core::cmp::Ordering::Greater)
    }

    fn lt(self, rhs: Np) -> bool {
        rhs.gt(self)
    }

    fn ge(self, rhs: Np) -> bool {
        matches!(
            self.cmp(rhs),
            Some(core::cmp::Ordering::Greater | core::cmp::Ordering::Equal)
        )
    }

    fn eq(self, rhs: Np) -> bool {
        self.cmp(rhs) == Some(core::cmp::Ordering::Equal)
    }
}

/// The car's state and whether it is stored as float32 (after a step) or float64 (after reset).
///
/// ```
/// use envs::{Plant, mountain_car::MountainCar};
/// let mut car = MountainCar::default();
/// car.set_state(&[-0.5, 0.0]);
/// car.advance(&[1.0]);
/// assert!(car.state()[1] > 0.0);
/// ```
#[derive(Clone, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct MountainCar {
    /// The step's `cos` and the reward's square ([`Math::Host`] for Gymnasium's bits on this
    /// machine).
    pub math: Math,
    state: [f64; 2],
    stored_as_f32: bool,
}

impl MountainCar {
    fn stored(&self, i: usize) -> Np {
        if self.stored_as_f32 {
            Np::F32(self.state[i] as f32)
        } else {
            Np::F64(self.state[i])
        }
    }
}

impl Plant for MountainCar {
    const SPEC: &'static Spec = &Spec {
        name: "mountain-car",
        reference: "Gymnasium MountainCarContinuous-v0",
        obs_dim: 2,
        act_dim: 1,
        state_dim: 2,
        state_names: &["position", "velocity"],
        obs_low: &[MIN_POSITION as f32, -MAX_SPEED as f32],
        obs_high: &[MAX_POSITION as f32, MAX_SPEED as f32],
        action_low: &[-1.0],
        action_high: &[1.0],
        max_episode_steps: 999,
        dt: 1.0,
    };

    fn sample_state(&mut self, rng: &mut NumpyRng) {
        self.state = [rng.uniform(-0.6, -0.4), 0.0];
        self.stored_as_f32 = false;
    }

    /// Sets a float64 state, as `env.unwrapped.state = np.array([position, velocity])` does.
    fn set_state(&mut self, state: &[f64]) {
        self.state = [state[0], state[1]];
        self.stored_as_f32 = false;
    }

    fn state(&self) -> &[f64] {
        &self.state
    }

    fn observe(&self, obs: &mut [f32]) {
        obs[0] = self.state[0] as f32;
        obs[1] = self.state[1] as f32;
    }

    fn advance(&mut self, action: &[f32]) -> (f64, bool) {
        let mut position = self.stored(0);
        let mut velocity = self.stored(1);
        let a = Np::F32(action[0]);
        // Python's max/min keep the first argument unless the second is strictly better.
        let lower = Np::Py(-1.0);
        let upper = Np::Py(1.0);
        let force = if lower.gt(a) { lower } else { a };
        let force = if upper.lt(force) { upper } else { force };

        let slope = Np::Py(0.0025 * self.math.cos(Np::Py(3.0).mul(position).value()));
        velocity = velocity.add(force.mul(Np::Py(POWER)).sub(slope));
        if velocity.gt(Np::Py(MAX_SPEED)) {
            velocity = Np::Py(MAX_SPEED);
        }
        if velocity.lt(Np::Py(-MAX_SPEED)) {
            velocity = Np::Py(-MAX_SPEED);
        }
        position = position.add(velocity);
        if position.gt(Np::Py(MAX_POSITION)) {
            position = Np::Py(MAX_POSITION);
        }
        if position.lt(Np::Py(MIN_POSITION)) {
            position = Np::Py(MIN_POSITION);
        }
        if position.eq(Np::Py(MIN_POSITION)) && velocity.lt(Np::Py(0.0)) {
            velocity = Np::Py(0.0);
        }
        let terminated = position.ge(Np::Py(GOAL_POSITION)) && velocity.ge(Np::Py(GOAL_VELOCITY));
        let goal_reward = if terminated { 100.0 } else { 0.0 };
        let a = f64::from(action[0]);
        // `math.pow(action[0], 2) * 0.1`.
        let reward = goal_reward - self.math.square(a) * 0.1;

        // self.state = np.array([position, velocity], dtype=np.float32)
        self.state = [
            f64::from(position.value() as f32),
            f64::from(velocity.value() as f32),
        ];
        self.stored_as_f32 = true;
        (reward, terminated)
    }
}
