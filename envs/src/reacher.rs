//! A planar two-link arm reaching a random target: the arm of Gymnasium `Reacher-v5`
//! (MuJoCo `reacher.xml`) as a rigid-body ODE, integrated with RK4.
//!
//! State `(q1, q2, q1dot, q2dot, target_x, target_y)`. Parameters from `reacher.xml`: links
//! of length `L = 0.1` m, capsules of radius 0.01 m and density 1000 kg/m³
//! ([`ROD_MASS`] each, treated as thin rods), a fingertip sphere of [`TIP_MASS`] at 0.11 m on
//! the second link, joint armature 1 kg·m² and damping 1 N·m·s/rad, motor gear 200 N·m per
//! unit action, action clipped to `[-1, 1]^2`, elbow limit `|q2| <= 3` rad (a plastic stop),
//! two RK4 substeps of 0.01 s per 0.02 s step, no gravity in the plane. The manipulator
//! equation `M(q) qddot + c(q, qdot) + D qdot = 200 u` has
//!
//! ```text
//! M11 = I1 + I2 + m2 L^2 + 2 L s2 cos q2 + armature    M12 = I2 + L s2 cos q2    M22 = I2 + armature
//! c   = L s2 sin q2 [-(2 q1dot q2dot + q2dot^2), q1dot^2]
//! ```
//!
//! with `I1`, `I2` the links' inertias about their joints, `m2` and `s2` the second link's mass
//! and first moment. Reward `-|fingertip - target| - |a|^2` on the state after the step (as in
//! v5), 50 steps, never terminates. Reset as v5: joint angles `U(-0.1, 0.1)`, target uniform
//! in the disc of radius 0.2, joint rates `U(-0.005, 0.005)`, drawn in v5's order from NumPy's
//! stream. Observation as v5: `cos q (2), sin q (2), target (2), qdot (2), fingertip - target (2)`.
//!
//! ```
//! use envs::{Plant, reacher::Reacher};
//! let mut arm = Reacher::default();
//! arm.set_state(&[0.0, 0.0, 0.0, 0.0, 0.21, 0.0]);
//! let (reward, _) = arm.advance(&[0.0, 0.0]);
//! assert!((reward - -0.0).abs() < 1e-12); // the fingertip is on the target
//! ```

use crate::rng::NumpyRng;
use crate::{ControlAffine, Manipulator, Plant, Spec, hard_stop, rk4};
use core::f64::consts::PI;

/// Link length, m (`reacher.xml`: body1 at 0.1 on link0).
pub const LINK: f64 = 0.1;
/// Fingertip distance from the elbow, m.
pub const TIP: f64 = 0.11;
const RADIUS: f64 = 0.01;
const DENSITY: f64 = 1000.0;
/// Mass of one capsule link, kg (MuJoCo's default density times its volume).
pub const ROD_MASS: f64 =
    DENSITY * (PI * RADIUS * RADIUS * LINK + 4.0 / 3.0 * PI * RADIUS * RADIUS * RADIUS);
/// Mass of the fingertip sphere, kg.
pub const TIP_MASS: f64 = DENSITY * 4.0 / 3.0 * PI * RADIUS * RADIUS * RADIUS;
/// Rotor inertia added at each joint, kg·m² (`armature="1"`).
pub const ARMATURE: f64 = 1.0;
/// Joint viscous damping, N·m·s/rad (`damping="1"`).
pub const DAMPING: f64 = 1.0;
/// Torque per unit action, N·m (`gear="200"`).
pub const GEAR: f64 = 200.0;
/// Elbow joint limit, rad.
pub const ELBOW_LIMIT: f64 = 3.0;
/// Physics substep, s; a control step is two of them (frame skip 2).
pub const SUBSTEP: f64 = 0.01;
/// Radius of the disc that targets are drawn from, m.
pub const TARGET_RADIUS: f64 = 0.2;
/// The largest cost of one step with the action in its bounds: the fingertip at its farthest
/// from a target (`LINK + TIP + TARGET_RADIUS`, 0.41 m) and both actions at `+-1`: 2.41.
///
/// ```
/// use envs::{Plant, reacher::{MAX_STEP_COST, Reacher}};
/// let mut arm = Reacher::default();
/// // Stretched out along +x, the target at the far side of its disc.
/// arm.set_state(&[0.0, 0.0, 0.0, 0.0, -0.2, 0.0]);
/// let (reward, _) = arm.advance(&[1.0, -1.0]);
/// assert!(reward >= -MAX_STEP_COST && reward < -0.99 * MAX_STEP_COST);
/// ```
pub const MAX_STEP_COST: f64 = LINK + TIP + TARGET_RADIUS + 2.0;
// The rejection sampler accepts with probability pi/4; 64 draws all fail with probability
// below 1e-42, and a bounded loop keeps the plant free of unbounded work.
const MAX_TARGET_DRAWS: usize = 64;

const I1: f64 = ROD_MASS * LINK * LINK / 3.0;
const I2: f64 =
    ROD_MASS * LINK * LINK / 3.0 + TIP_MASS * TIP * TIP + 0.4 * TIP_MASS * RADIUS * RADIUS;
const M2: f64 = ROD_MASS + TIP_MASS;
const S2: f64 = ROD_MASS * LINK / 2.0 + TIP_MASS * TIP;

/// The arm's state and target.
///
/// ```
/// use envs::{Plant, reacher::Reacher};
/// let mut arm = Reacher::default();
/// arm.set_state(&[0.0, 0.0, 0.0, 0.0, 0.1, 0.1]);
/// let [x, y] = arm.fingertip();
/// assert!((x - 0.21).abs() < 1e-15 && y == 0.0);
/// ```
#[derive(Clone, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Reacher {
    state: [f64; 6],
}

impl Reacher {
    /// Fingertip position in the plane, m.
    ///
    /// ```
    /// let arm = envs::reacher::Reacher::default();
    /// let [x, y] = arm.fingertip(); // stretched out along +x
    /// assert!((x - 0.21).abs() < 1e-15 && y == 0.0);
    /// ```
    pub fn fingertip(&self) -> [f64; 2] {
        let [q1, q2, ..] = self.state;
        [
            LINK * libm::cos(q1) + TIP * libm::cos(q1 + q2),
            LINK * libm::sin(q1) + TIP * libm::sin(q1 + q2),
        ]
    }

    fn manipulator(x: &[f64], torque: [f64; 2]) -> Manipulator {
        let (s2, c2) = (libm::sin(x[1]), libm::cos(x[1]));
        let coupling = LINK * S2 * c2;
        let h = LINK * S2 * s2;
        Manipulator {
            mass: [
                [
                    I1 + I2 + M2 * LINK * LINK + 2.0 * coupling + ARMATURE,
                    I2 + coupling,
                ],
                [I2 + coupling, I2 + ARMATURE],
            ],
            force: [
                torque[0] - DAMPING * x[2] + h * (2.0 * x[2] * x[3] + x[3] * x[3]),
                torque[1] - DAMPING * x[3] - h * x[2] * x[2],
            ],
        }
    }

    /// The simulator's derivative of the arm state `(q1, q2, q1dot, q2dot)` under `action`
    /// (already clipped).
    ///
    /// ```
    /// let d = envs::reacher::Reacher::derivative(&[0.0, 0.0, 1.0, 0.0], [0.0, 0.0]);
    /// assert_eq!(d[0], 1.0);
    /// ```
    pub fn derivative(x: &[f64; 4], action: [f64; 2]) -> [f64; 4] {
        let [a1, a2] = Self::manipulator(x, [GEAR * action[0], GEAR * action[1]]).accelerations();
        [x[2], x[3], a1, a2]
    }

    fn apply_elbow_limit(arm: &mut [f64; 4]) {
        hard_stop(arm, 1, ELBOW_LIMIT, |x| {
            Self::manipulator(x, [0.0, 0.0]).mass
        });
    }
}

impl Plant for Reacher {
    const SPEC: &'static Spec = &Spec {
        name: "reacher",
        reference: "Gymnasium Reacher-v5 arm (rigid two-link, RK4)",
        obs_dim: 10,
        act_dim: 2,
        state_dim: 6,
        state_names: &["q1", "q2", "q1dot", "q2dot", "target_x", "target_y"],
        obs_low: &[
            -1.0,
            -1.0,
            -1.0,
            -1.0,
            f32::NEG_INFINITY,
            f32::NEG_INFINITY,
            f32::NEG_INFINITY,
            f32::NEG_INFINITY,
            f32::NEG_INFINITY,
            f32::NEG_INFINITY,
        ],
        obs_high: &[
            1.0,
            1.0,
            1.0,
            1.0,
            f32::INFINITY,
            f32::INFINITY,
            f32::INFINITY,
            f32::INFINITY,
            f32::INFINITY,
            f32::INFINITY,
        ],
        action_low: &[-1.0, -1.0],
        action_high: &[1.0, 1.0],
        max_episode_steps: 50,
        dt: 2.0 * SUBSTEP,
    };

    fn sample_state(&mut self, rng: &mut NumpyRng) {
        // v5 draws all four qpos entries (two joints, two target slides), then the target.
        let q1 = rng.uniform(-0.1, 0.1);
        let q2 = rng.uniform(-0.1, 0.1);
        rng.uniform(-0.1, 0.1);
        rng.uniform(-0.1, 0.1);
        let mut target = [0.0, 0.0];
        for _ in 0..MAX_TARGET_DRAWS {
            target = [
                rng.uniform(-TARGET_RADIUS, TARGET_RADIUS),
                rng.uniform(-TARGET_RADIUS, TARGET_RADIUS),
            ];
            if libm::hypot(target[0], target[1]) < TARGET_RADIUS {
                break;
            }
        }
        let w1 = rng.uniform(-0.005, 0.005);
        let w2 = rng.uniform(-0.005, 0.005);
        rng.uniform(-0.005, 0.005);
        rng.uniform(-0.005, 0.005);
        self.state = [q1, q2, w1, w2, target[0], target[1]];
    }

    fn set_state(&mut self, state: &[f64]) {
        let mut arm = [state[0], state[1], state[2], state[3]];
        Self::apply_elbow_limit(&mut arm);
        self.state = [arm[0], arm[1], arm[2], arm[3], state[4], state[5]];
    }

    fn state(&self) -> &[f64] {
        &self.state
    }

    fn observe(&self, obs: &mut [f32]) {
        let [q1, q2, w1, w2, tx, ty] = self.state;
        let tip = self.fingertip();
        let values = [
            libm::cos(q1),
            libm::cos(q2),
            libm::sin(q1),
            libm::sin(q2),
            tx,
            ty,
            w1,
            w2,
            tip[0] - tx,
            tip[1] - ty,
        ];
        for (o, v) in obs.iter_mut().zip(values) {
            *o = v as f32;
        }
    }

    fn advance(&mut self, action: &[f32]) -> (f64, bool) {
        let u = [
            f64::from(action[0].clamp(-1.0, 1.0)),
            f64::from(action[1].clamp(-1.0, 1.0)),
        ];
        let mut arm = [self.state[0], self.state[1], self.state[2], self.state[3]];
        for _ in 0..2 {
            arm = rk4(&arm, SUBSTEP, |x| Self::derivative(x, u));
            Self::apply_elbow_limit(&mut arm);
        }
        self.state[..4].copy_from_slice(&arm);
        let tip = self.fingertip();
        let distance = libm::hypot(tip[0] - self.state[4], tip[1] - self.state[5]);
        let (a0, a1) = (f64::from(action[0]), f64::from(action[1]));
        (-distance - (a0 * a0 + a1 * a1), false)
    }
}

impl ControlAffine for Reacher {
    fn drift(&self, x: &[f64], f: &mut [f64]) {
        let m = Self::manipulator(x, [0.0, 0.0]);
        let [[a, b], [c, d]] = m.mass;
        let det = a * d - b * c;
        f[0] = x[2];
        f[1] = x[3];
        f[2] = (d * m.force[0] - b * m.force[1]) / det;
        f[3] = (a * m.force[1] - c * m.force[0]) / det;
        f[4] = 0.0;
        f[5] = 0.0;
    }

    fn input_matrix(&self, x: &[f64], g: &mut [f64]) {
        let [[a, b], [c, d]] = Self::manipulator(x, [0.0, 0.0]).mass;
        let det = a * d - b * c;
        g.fill(0.0);
        // Rows 2 and 3 (the accelerations) are GEAR * M^-1.
        g[4] = GEAR * d / det;
        g[5] = -GEAR * b / det;
        g[6] = -GEAR * c / det;
        g[7] = GEAR * a / det;
    }
}
