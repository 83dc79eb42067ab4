//! Gymnasium `Pendulum-v1`, reproduced operation for operation.
//!
//! State `(theta, thetadot)` in float64, `theta = 0` upright. With torque `u` clipped to
//! `[-2, 2]` N·m, `dt = 0.05` s, `g = 10`, `m = 1`, `l = 1` (gymnasium/envs/classic_control/pendulum.py):
//!
//! ```text
//! thetadot' = clip(thetadot + (3 g / (2 l) sin(theta) + 3 / (m l^2) u) dt, -8, 8)
//! theta'    = theta + thetadot' dt
//! reward    = -(normalize(theta)^2 + 0.1 thetadot^2 + 0.001 u^2)      (on the state before the step)
//! obs       = [cos(theta), sin(theta), thetadot] as float32
//! ```
//!
//! Under NumPy 2's promotion rules a Python float times a float32 stays float32, so
//! `3 / (m l^2) * u` and `0.001 * u**2` are float32 products here too; everything else is
//! float64. The reset draws `theta ~ U(-pi, pi)`, `thetadot ~ U(-1, 1)` from NumPy's stream, so
//! a seed gives Gymnasium's own initial state. Episodes are truncated at 200 steps and never
//! terminate.
//!
//! ```
//! use envs::{Plant, pendulum::Pendulum};
//! let mut p = Pendulum::default();
//! p.set_state(&[0.0, 0.0]);
//! p.advance(&[2.0]);
//! // thetadot' = 3 * 2 * 0.05, theta' = thetadot' * 0.05
//! assert!((p.state()[1] - 0.3).abs() < 1e-12);
//! ```

use crate::bounded::Bounded;
use crate::math::Math;
use crate::q16::Q16;
use crate::real::Real;
use crate::rng::NumpyRng;
use crate::{ControlAffine, Plant, Spec, StepReward};
use core::f64::consts::PI;

/// Largest angular speed, rad/s (Pendulum-v1 `max_speed`).
pub const MAX_SPEED: f64 = 8.0;
/// Largest torque, N·m (Pendulum-v1 `max_torque`).
pub const MAX_TORQUE: f32 = 2.0;
/// Time step, s (Pendulum-v1 `dt`).
pub const DT: f64 = 0.05;
/// The largest cost of one step, the reward's magnitude at `|theta| = pi`, `|thetadot| =`
/// [`MAX_SPEED`] and `|u| =` [`MAX_TORQUE`]: about 16.27.
///
/// ```
/// use envs::{Plant, StepReward, pendulum::{MAX_SPEED, MAX_STEP_COST, MAX_TORQUE, Pendulum}};
/// let p = Pendulum::default();
/// let worst = [std::f64::consts::PI, -MAX_SPEED];
/// let r = p.step_reward(&worst, &[MAX_TORQUE], &worst);
/// assert!((r + MAX_STEP_COST).abs() < 1e-6);
/// ```
pub const MAX_STEP_COST: f64 =
    PI * PI + 0.1 * MAX_SPEED * MAX_SPEED + 0.001 * (MAX_TORQUE as f64) * (MAX_TORQUE as f64);

/// The pendulum's physical parameters and state.
///
/// ```
/// let p = envs::pendulum::Pendulum::default();
/// assert_eq!((p.g, p.m, p.l), (10.0, 1.0, 1.0));
/// ```
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Pendulum {
    /// Gravity, m/s² (Gymnasium's `g` argument, default 10).
    pub g: f64,
    /// Mass, kg.
    pub m: f64,
    /// Length, m.
    pub l: f64,
    /// The step's and the observation's `sin` and `cos`, the reward's squares ([`Math::Host`]
    /// for Gymnasium's bits on this machine; the control-affine model always uses `libm`).
    pub math: Math,
    state: [f64; 2],
}

impl Default for Pendulum {
    fn default() -> Self {
        Pendulum {
            g: 10.0,
            m: 1.0,
            l: 1.0,
            math: Math::Portable,
            state: [0.0; 2],
        }
    }
}

/// Gymnasium's `angle_normalize`: `((x + pi) % (2 pi)) - pi` with Python's sign-of-divisor `%`.
///
/// ```
/// use envs::pendulum::angle_normalize;
/// assert!((angle_normalize(3.0 * std::f64::consts::PI) - -std::f64::consts::PI).abs() < 1e-12);
/// ```
pub fn angle_normalize(x: f64) -> f64 {
    python_mod(x + PI, 2.0 * PI) - PI
}

/// Python's (and NumPy's) float `%`: `fmod`, shifted into the divisor's sign.
fn python_mod(a: f64, b: f64) -> f64 {
    let m = libm::fmod(a, b);
    if m != 0.0 && ((b < 0.0) != (m < 0.0)) {
        m + b
    } else if m == 0.0 {
        libm::copysign(0.0, b)
    } else {
        m
    }
}

impl Pendulum {
    /// `3 g / (2 l)`: angular acceleration per unit `sin(theta)`, 1/s².
    fn gravity_gain(&self) -> f64 {
        self.gravity_gain_in()
    }

    /// The gravity gain in any [`Real`] (on an f32 FPU, cheaper than converting the f64's).
    fn gravity_gain_in<R: Real>(&self) -> R {
        R::constant(3.0) * R::constant(self.g) / (R::constant(2.0) * R::constant(self.l))
    }

    /// `3 / (m l^2)`: angular acceleration per N·m.
    fn torque_gain(&self) -> f64 {
        self.torque_gain_in()
    }

    /// The torque gain in any [`Real`].
    fn torque_gain_in<R: Real>(&self) -> R {
        R::constant(3.0) / (R::constant(self.m) * R::constant(self.l) * R::constant(self.l))
    }

    /// The discrete-time step before the speed clip, `x' = F(x) + G u` (semi-implicit Euler
    /// is affine in `u`), for discrete-time barrier conditions. It matches [`Plant::advance`]
    /// to within the float32 rounding of `3 u` (below `dt * 2^-22`).
    ///
    /// ```
    /// use envs::{Plant, pendulum::Pendulum};
    /// let mut p = Pendulum::default();
    /// let x = [0.3, -0.5];
    /// let (f, g) = p.discrete_affine(&x);
    /// p.set_state(&x);
    /// p.advance(&[1.5]);
    /// assert!((p.state()[0] - (f[0] + g[0] * 1.5)).abs() < 1e-12);
    /// assert!((p.state()[1] - (f[1] + g[1] * 1.5)).abs() < 1e-12);
    /// ```
    pub fn discrete_affine(&self, x: &[f64; 2]) -> ([f64; 2], [f64; 2]) {
        let a = self.gravity_gain() * libm::sin(x[0]);
        let b = self.torque_gain();
        let f_thdot = x[1] + a * DT;
        ([x[0] + f_thdot * DT, f_thdot], [b * DT * DT, b * DT])
    }
}

impl Plant for Pendulum {
    const SPEC: &'static Spec = &Spec {
        name: "pendulum",
        reference: "Gymnasium Pendulum-v1",
        obs_dim: 3,
        act_dim: 1,
        state_dim: 2,
        state_names: &["theta", "thetadot"],
        obs_low: &[-1.0, -1.0, -8.0],
        obs_high: &[1.0, 1.0, 8.0],
        action_low: &[-MAX_TORQUE],
        action_high: &[MAX_TORQUE],
        max_episode_steps: 200,
        dt: DT,
    };

    fn sample_state(&mut self, rng: &mut NumpyRng) {
        // np_random.uniform(low=-[pi, 1], high=[pi, 1]), element by element.
        let theta = rng.uniform(-PI, PI);
        let thetadot = rng.uniform(-1.0, 1.0);
        self.state = [theta, thetadot];
    }

    fn set_state(&mut self, state: &[f64]) {
        self.state = [state[0], state[1]];
    }

    fn state(&self) -> &[f64] {
        &self.state
    }

    fn observe(&self, obs: &mut [f32]) {
        let [th, thdot] = self.state;
        obs[0] = self.math.cos(th) as f32;
        obs[1] = self.math.sin(th) as f32;
        obs[2] = thdot as f32;
    }

    fn observe_f32(&self, state: &[f32], obs: &mut [f32]) -> bool {
        obs[0] = crate::bounded::cos(state[0]);
        obs[1] = crate::bounded::sin(state[0]);
        obs[2] = state[1];
        true
    }

    fn advance(&mut self, action: &[f32]) -> (f64, bool) {
        let [th, thdot] = self.state;
        let u = action[0].clamp(-MAX_TORQUE, MAX_TORQUE);
        let reward = self.step_reward(&self.state, action, &self.state);
        // float32: `3.0 / (m * l**2) * u`.
        let torque_term = self.torque_gain() as f32 * u;
        let newthdot =
            thdot + (self.gravity_gain() * self.math.sin(th) + f64::from(torque_term)) * DT;
        let newthdot = newthdot.clamp(-MAX_SPEED, MAX_SPEED);
        let newth = th + newthdot * DT;
        self.state = [newth, newthdot];
        (reward, false)
    }

    const PARAMETERS: &'static [&'static str] = &["m", "l"];

    fn parameter_mut(&mut self, name: &str) -> Option<&mut f64> {
        match name {
            "m" => Some(&mut self.m),
            "l" => Some(&mut self.l),
            _ => None,
        }
    }
}

impl StepReward for Pendulum {
    /// Gymnasium's cost of the state the step starts from and the clipped torque.
    fn step_reward(&self, before: &[f64], action: &[f32], _after: &[f64]) -> f64 {
        let (th, thdot) = (before[0], before[1]);
        let u = action[0].clamp(-MAX_TORQUE, MAX_TORQUE);
        let an = angle_normalize(th);
        let m = self.math;
        // float32: `0.001 * (u**2)`.
        let control_cost = 0.001_f32 * m.square_f32(u);
        -(m.square(an) + 0.1 * m.square(thdot) + f64::from(control_cost))
    }
}

/// The pendulum's model coefficients in one arithmetic: `3 g / (2 l)` and `3 / (m l^2)`.
#[derive(Clone, Copy)]
struct Gains<R> {
    gravity: R,
    torque: R,
}

impl Pendulum {
    fn gains<R: Real>(&self) -> Gains<R> {
        Gains {
            gravity: self.gravity_gain_in(),
            torque: self.torque_gain_in(),
        }
    }

    /// `steps` RK4 steps of `dt` seconds with the torque `u` held, in place, in any [`Real`]
    /// (the controller's f32 prediction is this in f32; other arithmetics are measured
    /// against it). False if `x` is not the state `[theta, theta_dot]` or `u` not one torque.
    ///
    /// ```
    /// use envs::pendulum::Pendulum;
    /// let mut x = [0.0f32, 0.0];
    /// assert!(Pendulum::default().rk4_in(&mut x, &[0.0], 0.05, 1));
    /// assert_eq!(x, [0.0, 0.0]); // upright and still: an equilibrium
    /// ```
    pub fn rk4_in<R: Real>(&self, x: &mut [R], u: &[R], dt: R, steps: u32) -> bool {
        let k = self.gains();
        crate::rk4_steps::<_, 2>(x, u, dt, steps, |x, f, g| {
            drift_in(k, x, f);
            input_matrix_in(k, g);
        })
    }
}

/// `f(x)`, in any [`Real`].
fn drift_in<R: Real>(k: Gains<R>, x: &[R], f: &mut [R]) {
    f[0] = x[1];
    f[1] = k.gravity * x[0].sin();
}

/// `g(x)`, in any [`Real`].
fn input_matrix_in<R: Real>(k: Gains<R>, g: &mut [R]) {
    g[0] = R::constant(0.0);
    g[1] = k.torque;
}

impl ControlAffine for Pendulum {
    fn drift(&self, x: &[f64], f: &mut [f64]) {
        drift_in(self.gains(), x, f);
    }

    fn input_matrix(&self, _x: &[f64], g: &mut [f64]) {
        input_matrix_in(self.gains(), g);
    }

    fn drift_bounded(&self, x: &[Bounded], f: &mut [Bounded]) -> bool {
        drift_in(self.gains(), x, f);
        true
    }

    fn input_matrix_bounded(&self, _x: &[Bounded], g: &mut [Bounded]) -> bool {
        input_matrix_in(self.gains(), g);
        true
    }

    fn rk4_f32(&self, x: &mut [f32], u: &[f32], dt: f32, steps: u32) -> bool {
        self.rk4_in(x, u, dt, steps)
    }

    fn rk4_q16(&self, x: &mut [Q16], u: &[Q16], dt: Q16, steps: u32) -> bool {
        self.rk4_in(x, u, dt, steps)
    }
}
