//! DeepMind Control Suite `cartpole/swingup` as an ODE: a cart on a rail with a rigid
//! uniform rod hinged on it, integrated with RK4.
//!
//! State `(x, theta, xdot, thetadot)`, `theta = 0` upright, positive tilting towards `+x`.
//! Cart mass `M = 1` kg, rod mass `m = 0.1` kg, rod length `L = 1` m (centre of mass at
//! `lc = L/2`, inertia about the hinge `J = m L^2 / 3`), `g = 9.81` m/s², force `F = 10 u` N
//! with `u` clipped to `[-1, 1]`, viscous damping `b_x = 5e-4` (slider) and `b_t = 2e-6`
//! (hinge) as in DMC's `cartpole.xml`, `dt = 0.01` s, 1000 steps. From the Lagrangian
//! `T = (M+m) xdot^2 / 2 + m lc cos(theta) xdot thetadot + J thetadot^2 / 2`,
//! `V = m g lc cos(theta)`:
//!
//! ```text
//! [ M+m            m lc cos(theta) ] [ xddot     ]   [ F + m lc sin(theta) thetadot^2 - b_x xdot ]
//! [ m lc cos(theta) J              ] [ thetaddot ] = [ m g lc sin(theta) - b_t thetadot           ]
//! ```
//!
//! The rail ends at `|x| = 1.8` m: reaching it is a plastic impact (the cart stops, the rod's
//! angular velocity changes by `m lc cos(theta) xdot / J`, which conserves the momentum the
//! wall does not absorb), where MuJoCo uses a soft joint limit. The reward is DMC's smooth one,
//! `upright * centered * small_control * small_velocity` in `[0, 1]`; the start is hanging,
//! `x, xdot, thetadot ~ 0.01 N(0, 1)`, `theta ~ pi + 0.01 N(0, 1)`. Observation
//! `(x, cos theta, sin theta, xdot, thetadot)`.
//!
//! ```
//! use envs::{Plant, cartpole_swingup::CartpoleSwingup};
//! let mut cp = CartpoleSwingup::default();
//! cp.set_state(&[0.0, 0.0, 0.0, 0.0]);
//! let (reward, _) = cp.advance(&[0.0]);
//! assert!(reward > 0.99); // upright, centred, still
//! ```

use crate::bounded::Bounded;
use crate::real::Real;
use crate::rng::NumpyRng;
use crate::{
    ControlAffine, Manipulator, Plant, Sigmoid, Spec, StepReward, hard_stop, rk4, tolerance,
};

/// Half-length of the rail, m (DMC slider range).
pub const RAIL: f64 = 1.8;
/// Force per unit action, N (DMC motor gear).
pub const FORCE_GAIN: f64 = 10.0;
/// Time step, s (DMC physics and control timestep).
pub const DT: f64 = 0.01;

/// Physical parameters and state of the cart-pole.
///
/// ```
/// let cp = envs::cartpole_swingup::CartpoleSwingup::frictionless();
/// assert_eq!(cp.slider_damping, 0.0);
/// ```
#[derive(Clone, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct CartpoleSwingup {
    /// Cart mass, kg.
    pub cart_mass: f64,
    /// Rod mass, kg.
    pub pole_mass: f64,
    /// Rod length, m.
    pub pole_length: f64,
    /// Gravity, m/s².
    pub gravity: f64,
    /// Slider viscous damping, N·s/m.
    pub slider_damping: f64,
    /// Hinge viscous damping, N·m·s/rad.
    pub hinge_damping: f64,
    state: [f64; 4],
}

impl Default for CartpoleSwingup {
    fn default() -> Self {
        CartpoleSwingup {
            cart_mass: 1.0,
            pole_mass: 0.1,
            pole_length: 1.0,
            gravity: 9.81,
            slider_damping: 5e-4,
            hinge_damping: 2e-6,
            state: [0.0; 4],
        }
    }
}

impl CartpoleSwingup {
    /// The cart-pole without damping, for energy checks.
    ///
    /// ```
    /// let cp = envs::cartpole_swingup::CartpoleSwingup::frictionless();
    /// assert_eq!(cp.hinge_damping, 0.0);
    /// ```
    pub fn frictionless() -> Self {
        CartpoleSwingup {
            slider_damping: 0.0,
            hinge_damping: 0.0,
            ..Self::default()
        }
    }

    fn lc(&self) -> f64 {
        self.pole_length / 2.0
    }

    fn hinge_inertia(&self) -> f64 {
        self.pole_mass * self.pole_length * self.pole_length / 3.0
    }

    fn manipulator(&self, x: &[f64; 4], force: f64) -> Manipulator {
        let (s, c) = (libm::sin(x[1]), libm::cos(x[1]));
        let ml = self.pole_mass * self.lc();
        Manipulator {
            mass: [
                [self.cart_mass + self.pole_mass, ml * c],
                [ml * c, self.hinge_inertia()],
            ],
            force: [
                force + ml * s * x[3] * x[3] - self.slider_damping * x[2],
                ml * self.gravity * s - self.hinge_damping * x[3],
            ],
        }
    }

    /// The simulator's derivative: state rates under a force of `force` newtons.
    ///
    /// ```
    /// let cp = envs::cartpole_swingup::CartpoleSwingup::default();
    /// let d = cp.derivative(&[0.0, 0.0, 1.0, 0.0], 0.0);
    /// assert_eq!(d[0], 1.0);
    /// ```
    pub fn derivative(&self, x: &[f64; 4], force: f64) -> [f64; 4] {
        let [xddot, thddot] = self.manipulator(x, force).accelerations();
        [x[2], x[3], xddot, thddot]
    }

    /// Total mechanical energy, J (conserved without force and damping).
    ///
    /// ```
    /// let cp = envs::cartpole_swingup::CartpoleSwingup::default();
    /// // Upright and still: only potential energy m g lc.
    /// assert!((cp.energy(&[0.0, 0.0, 0.0, 0.0]) - 0.1 * 9.81 * 0.5).abs() < 1e-12);
    /// ```
    pub fn energy(&self, x: &[f64; 4]) -> f64 {
        let ml = self.pole_mass * self.lc();
        let c = libm::cos(x[1]);
        0.5 * (self.cart_mass + self.pole_mass) * x[2] * x[2]
            + ml * c * x[2] * x[3]
            + 0.5 * self.hinge_inertia() * x[3] * x[3]
            + ml * self.gravity * c
    }

    /// Stops the cart at the rail's end, if it got there moving outwards.
    fn apply_rail(&self, x: &mut [f64; 4]) {
        hard_stop(x, 0, RAIL, |x| self.manipulator(x, 0.0).mass);
    }
}

impl Plant for CartpoleSwingup {
    const SPEC: &'static Spec = &Spec {
        name: "cartpole-swingup",
        reference: "DeepMind Control Suite cartpole/swingup (rigid rod, RK4)",
        obs_dim: 5,
        act_dim: 1,
        state_dim: 4,
        state_names: &["x", "theta", "xdot", "thetadot"],
        obs_low: &[
            -RAIL as f32,
            -1.0,
            -1.0,
            f32::NEG_INFINITY,
            f32::NEG_INFINITY,
        ],
        obs_high: &[RAIL as f32, 1.0, 1.0, f32::INFINITY, f32::INFINITY],
        action_low: &[-1.0],
        action_high: &[1.0],
        max_episode_steps: 1000,
        dt: DT,
    };

    fn sample_state(&mut self, rng: &mut NumpyRng) {
        let x = 0.01 * rng.standard_normal();
        let theta = core::f64::consts::PI + 0.01 * rng.standard_normal();
        let xdot = 0.01 * rng.standard_normal();
        let thetadot = 0.01 * rng.standard_normal();
        self.state = [x, theta, xdot, thetadot];
    }

    fn set_state(&mut self, state: &[f64]) {
        let mut x = [state[0], state[1], state[2], state[3]];
        self.apply_rail(&mut x);
        self.state = x;
    }

    fn state(&self) -> &[f64] {
        &self.state
    }

    fn observe(&self, obs: &mut [f32]) {
        let [x, th, xdot, thdot] = self.state;
        obs[0] = x as f32;
        obs[1] = libm::cos(th) as f32;
        obs[2] = libm::sin(th) as f32;
        obs[3] = xdot as f32;
        obs[4] = thdot as f32;
    }

    fn observe_f32(&self, state: &[f32], obs: &mut [f32]) -> bool {
        obs[0] = state[0];
        obs[1] = crate::bounded::cos(state[1]);
        obs[2] = crate::bounded::sin(state[1]);
        obs[3] = state[2];
        obs[4] = state[3];
        true
    }

    fn advance(&mut self, action: &[f32]) -> (f64, bool) {
        let u = f64::from(action[0].clamp(-1.0, 1.0));
        let mut next = rk4(&self.state, DT, |x| self.derivative(x, FORCE_GAIN * u));
        self.apply_rail(&mut next);
        self.state = next;
        (self.step_reward(&[], action, &self.state), false)
    }

    const PARAMETERS: &'static [&'static str] = &[
        "cart_mass",
        "pole_mass",
        "pole_length",
        "slider_damping",
        "hinge_damping",
    ];

    fn parameter_mut(&mut self, name: &str) -> Option<&mut f64> {
        match name {
            "cart_mass" => Some(&mut self.cart_mass),
            "pole_mass" => Some(&mut self.pole_mass),
            "pole_length" => Some(&mut self.pole_length),
            "slider_damping" => Some(&mut self.slider_damping),
            "hinge_damping" => Some(&mut self.hinge_damping),
            _ => None,
        }
    }
}

impl StepReward for CartpoleSwingup {
    /// DMC's reward on the state the step ends in; the control term sees the action as given.
    fn step_reward(&self, _before: &[f64], action: &[f32], after: &[f64]) -> f64 {
        let (x, th, thdot) = (after[0], after[1], after[3]);
        let upright = (libm::cos(th) + 1.0) / 2.0;
        let centered = (1.0 + tolerance(x, 2.0, 0.1, Sigmoid::Gaussian)) / 2.0;
        let small_control =
            (4.0 + tolerance(f64::from(action[0]), 1.0, 0.0, Sigmoid::Quadratic)) / 5.0;
        let small_velocity = (1.0 + tolerance(thdot, 5.0, 0.1, Sigmoid::Gaussian)) / 2.0;
        upright * small_control * small_velocity * centered
    }
}

/// The cartpole's model coefficients in one arithmetic.
#[derive(Clone, Copy)]
struct Coefficients<R> {
    /// Total mass, kg.
    mt: R,
    /// Pole mass times its centre's distance from the hinge, kg m.
    ml: R,
    /// The pole's inertia about the hinge, kg m^2.
    j: R,
    gravity: R,
    slider_damping: R,
    hinge_damping: R,
    force_gain: R,
}

impl CartpoleSwingup {
    fn coefficients<R: Real>(&self) -> Coefficients<R> {
        Coefficients {
            mt: R::constant(self.cart_mass + self.pole_mass),
            ml: R::constant(self.pole_mass * self.lc()),
            j: R::constant(self.hinge_inertia()),
            gravity: R::constant(self.gravity),
            slider_damping: R::constant(self.slider_damping),
            hinge_damping: R::constant(self.hinge_damping),
            force_gain: R::constant(FORCE_GAIN),
        }
    }
}

/// `f(x)`, in any [`Real`].
fn drift_in<R: Real>(k: &Coefficients<R>, x: &[R], f: &mut [R]) {
    let (s, c) = (x[1].sin(), x[1].cos());
    let (mt, ml, j) = (k.mt, k.ml, k.j);
    let det = mt * j - ml * ml * c * c;
    let r1 = ml * s * x[3] * x[3] - k.slider_damping * x[2];
    let r2 = ml * k.gravity * s - k.hinge_damping * x[3];
    f[0] = x[2];
    f[1] = x[3];
    f[2] = (j * r1 - ml * c * r2) / det;
    f[3] = (mt * r2 - ml * c * r1) / det;
}

/// `g(x)`, in any [`Real`].
fn input_matrix_in<R: Real>(k: &Coefficients<R>, x: &[R], g: &mut [R]) {
    let c = x[1].cos();
    let (mt, ml, j) = (k.mt, k.ml, k.j);
    let det = mt * j - ml * ml * c * c;
    g[0] = R::constant(0.0);
    g[1] = R::constant(0.0);
    g[2] = k.force_gain * j / det;
    g[3] = -k.force_gain * ml * c / det;
}

impl ControlAffine for CartpoleSwingup {
    fn drift(&self, x: &[f64], f: &mut [f64]) {
        drift_in(&self.coefficients(), x, f);
    }

    fn input_matrix(&self, x: &[f64], g: &mut [f64]) {
        input_matrix_in(&self.coefficients(), x, g);
    }

    fn drift_bounded(&self, x: &[Bounded], f: &mut [Bounded]) -> bool {
        drift_in(&self.coefficients(), x, f);
        true
    }

    fn input_matrix_bounded(&self, x: &[Bounded], g: &mut [Bounded]) -> bool {
        input_matrix_in(&self.coefficients(), x, g);
        true
    }

    fn rk4_f32(&self, x: &mut [f32], u: &[f32], dt: f32, steps: u32) -> bool {
        let k = self.coefficients();
        crate::rk4_steps::<_, 4>(x, u, dt, steps, |x, f, g| {
            drift_in(&k, x, f);
            input_matrix_in(&k, x, g);
        })
    }
}
