//! A plant of the user's own, outside the `envs` crate: a DC gearmotor driven by a voltage,
//! swinging an unbalanced arm to a set angle. It implements `envs`' traits ([`Plant`],
//! [`ControlAffine`], [`StepReward`], with the f32 forms the MCU computes in) and nothing
//! else; the two binaries give it the whole `trainer` command
//! (`trainer::environment::register`) and the whole `firmware-sim` command
//! (`firmware_sim::cli::main::<Episode<DcMotor>>`), `firmware/` its control task on a Cortex-M
//! core (`firmware::pil::run::<Episode<DcMotor>>`), and `dc-motor.toml` is its scenario. No
//! enum of the workspace names it. Without its `host` feature (the binaries' trainer and
//! firmware-sim) the crate is `no_std`.
//!
//! Not here: anything the workspace's crates do already.
//!
//! The motor's electrical time constant is far below the 20 ms step, so the current follows
//! the voltage: `i = (V - K w) / R`, and `J w' = K i - b w - m g l sin(theta)`, which is
//! control-affine in `V`:
//!
//! ```text
//! theta' = w
//! w'     = -(K^2 / (J R) + b / J) w - (m g l / J) sin(theta) + K / (J R) V
//! ```
//!
//! ```
//! use dc_motor::DcMotor;
//! use envs::{ControlAffine, Plant};
//! let m = DcMotor::default();
//! let (mut f, mut g) = ([0.0; 2], [0.0; 2]);
//! m.drift(&[0.0, 1.0], &mut f);
//! m.input_matrix(&[0.0, 1.0], &mut g);
//! // Back-EMF and friction brake a turning arm; the voltage drives it.
//! assert!(f[1] < 0.0 && g[1] > 0.0);
//! assert_eq!(DcMotor::SPEC.name, "dc-motor");
//! ```
#![cfg_attr(not(feature = "host"), no_std)]
#![forbid(unsafe_code)]

use envs::bounded::Bounded;
use envs::real::Real;
use envs::rng::NumpyRng;
use envs::{ControlAffine, Plant, Spec, StepReward};
use serde::{Deserialize, Serialize};

/// Supply voltage limit, V (a 12 V gearmotor driven by an H-bridge).
pub const MAX_VOLTAGE: f32 = 12.0;
/// Time step, s (a 50 Hz control loop).
pub const DT: f64 = 0.02;
/// The set angle the arm is held at, rad from hanging (0.9 rad: gravity pulls back hard).
pub const TARGET: f64 = 0.9;

/// The motor, its load and its state `(theta, omega)`, `theta = 0` hanging down.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DcMotor {
    /// Winding resistance, ohm.
    pub resistance: f64,
    /// Torque (and back-EMF) constant at the gearbox output, N·m/A.
    pub torque_constant: f64,
    /// Inertia of rotor (reflected) and arm, kg·m².
    pub inertia: f64,
    /// Viscous friction, N·m·s/rad.
    pub friction: f64,
    /// The arm's gravity torque at horizontal, `m g l`, N·m (0.1 kg at 0.2 m).
    pub gravity_torque: f64,
    state: [f64; 2],
}

impl Default for DcMotor {
    fn default() -> Self {
        DcMotor {
            resistance: 2.0,
            torque_constant: 0.5,
            inertia: 0.01,
            friction: 0.005,
            gravity_torque: 0.196,
            state: [0.0; 2],
        }
    }
}

impl DcMotor {
    /// `K / (J R)`: angular acceleration per volt, rad/s² per V.
    fn voltage_gain(&self) -> f64 {
        self.torque_constant / (self.inertia * self.resistance)
    }

    /// `K² / (J R) + b / J`: the damping of back-EMF and friction, 1/s.
    fn damping(&self) -> f64 {
        self.torque_constant * self.torque_constant / (self.inertia * self.resistance)
            + self.friction / self.inertia
    }
}

/// The model's coefficients in one arithmetic (f64 on the host, f32 for the MCU's prediction),
/// worked out once per use.
#[derive(Clone, Copy)]
struct Gains<R> {
    /// `K² / (J R) + b / J`, 1/s.
    damping: R,
    /// `m g l / J`, rad/s².
    gravity: R,
    /// `K / (J R)`, rad/s² per V.
    voltage: R,
}

impl DcMotor {
    fn gains<R: Real>(&self) -> Gains<R> {
        Gains {
            damping: R::constant(self.damping()),
            gravity: R::constant(self.gravity_torque / self.inertia),
            voltage: R::constant(self.voltage_gain()),
        }
    }
}

/// `f(x)`, in any [`Real`].
fn drift_in<R: Real>(k: Gains<R>, x: &[R], f: &mut [R]) {
    f[0] = x[1];
    f[1] = -k.damping * x[1] - k.gravity * x[0].sin();
}

/// The arm's angle error from [`TARGET`], wrapped into `[-pi, pi)`.
fn angle_error(theta: f64) -> f64 {
    envs::wrap(
        theta - TARGET,
        -core::f64::consts::PI,
        core::f64::consts::PI,
    )
}

impl Plant for DcMotor {
    const SPEC: &'static Spec = &Spec {
        name: "dc-motor",
        reference: "a DC gearmotor swinging an unbalanced arm (examples/dc-motor)",
        obs_dim: 3,
        act_dim: 1,
        state_dim: 2,
        state_names: &["theta", "omega"],
        obs_low: &[-1.0, -1.0, -40.0],
        obs_high: &[1.0, 1.0, 40.0],
        action_low: &[-MAX_VOLTAGE],
        action_high: &[MAX_VOLTAGE],
        max_episode_steps: 150,
        dt: DT,
    };

    fn sample_state(&mut self, rng: &mut NumpyRng) {
        let theta = rng.uniform(-core::f64::consts::PI, core::f64::consts::PI);
        let omega = rng.uniform(-2.0, 2.0);
        self.state = [theta, omega];
    }

    fn set_state(&mut self, state: &[f64]) {
        self.state = [state[0], state[1]];
    }

    fn state(&self) -> &[f64] {
        &self.state
    }

    fn observe(&self, obs: &mut [f32]) {
        let e = angle_error(self.state[0]);
        obs[0] = libm::cos(e) as f32;
        obs[1] = libm::sin(e) as f32;
        obs[2] = self.state[1] as f32;
    }

    /// The observation in f32 alone, for the MCU's single-precision FPU (the f64 form's libm
    /// sine and cosine run in software there).
    fn observe_f32(&self, state: &[f32], obs: &mut [f32]) -> bool {
        let pi = core::f32::consts::PI;
        let e = envs::wrap(state[0] - TARGET as f32, -pi, pi);
        obs[0] = envs::bounded::cos(e);
        obs[1] = envs::bounded::sin(e);
        obs[2] = state[1];
        true
    }

    fn advance(&mut self, action: &[f32]) -> (f64, bool) {
        let before = self.state;
        let v = f64::from(action[0].clamp(-MAX_VOLTAGE, MAX_VOLTAGE));
        let mut x = self.state;
        envs::rk4_control_affine(self, &mut x, &[v], DT);
        self.state = x;
        (self.step_reward(&before, action, &x), false)
    }
}

impl StepReward for DcMotor {
    /// `-(error² + 0.01 omega² + 0.001 V²)` at the state the step starts from.
    fn step_reward(&self, before: &[f64], action: &[f32], _after: &[f64]) -> f64 {
        let v = f64::from(action[0].clamp(-MAX_VOLTAGE, MAX_VOLTAGE));
        let e = angle_error(before[0]);
        -(e * e + 0.01 * before[1] * before[1] + 0.001 * v * v)
    }
}

impl ControlAffine for DcMotor {
    fn drift(&self, x: &[f64], f: &mut [f64]) {
        drift_in(self.gains(), x, f);
    }

    fn input_matrix(&self, _x: &[f64], g: &mut [f64]) {
        g[0] = 0.0;
        g[1] = self.voltage_gain();
    }

    /// `f(x)` in f32 with its rounding error bounded, for the safety filter's f32 path on the
    /// MCU (without it the filter computes in f64).
    fn drift_bounded(&self, x: &[Bounded], f: &mut [Bounded]) -> bool {
        drift_in(self.gains(), x, f);
        true
    }

    fn input_matrix_bounded(&self, _x: &[Bounded], g: &mut [Bounded]) -> bool {
        let k = self.gains::<Bounded>();
        g[0] = Bounded::constant(0.0);
        g[1] = k.voltage;
        true
    }

    /// The model in f32, for the prediction on an MCU's single-precision FPU (without it the
    /// firmware predicts in software f64: 77,247 instructions a tick on the Cortex-M4F).
    /// Its error against the f64 integration is bounded by `tests/prediction.rs`.
    fn rk4_f32(&self, x: &mut [f32], u: &[f32], dt: f32, steps: u32) -> bool {
        let k = self.gains::<f32>();
        envs::rk4_steps::<f32, 2>(x, u, dt, steps, |x, f, g| {
            drift_in(k, x, f);
            g[0] = 0.0;
            g[1] = k.voltage;
        })
    }
}

#[cfg(all(test, feature = "host"))]
mod tests {
    use super::*;
    use envs::{Env, Episode};

    #[test]
    fn holding_the_set_angle_takes_the_voltage_that_balances_gravity() {
        let m = DcMotor::default();
        // w' = 0 at theta = TARGET, w = 0: V = m g l sin(TARGET) / K * R.
        let v = m.gravity_torque / m.inertia * libm::sin(TARGET) / m.voltage_gain();
        let mut env = Episode::new(m);
        let mut obs = [0.0f32; 3];
        env.reset_to_state(&[TARGET, 0.0], &mut obs).unwrap();
        for _ in 0..100 {
            env.step(&[v as f32], &mut obs).unwrap();
        }
        assert!((env.state()[0] - TARGET).abs() < 1e-5, "{:?}", env.state());
        assert!(obs[0] > 0.999_999, "{obs:?}");
    }

    #[test]
    fn registered_it_trains_like_a_built_in_plant_and_its_snapshot_restores() {
        use trainer::environment::{EnvName, register};
        register::<DcMotor>().unwrap();
        assert!(register::<DcMotor>().is_err(), "registered twice");
        let name: EnvName = "dc-motor".parse().unwrap();
        let mut env = name.make().unwrap();
        let mut obs = vec![0.0f32; 3];
        env.reset(Some(2), &mut obs).unwrap();
        env.step(&[3.0], &mut obs).unwrap();
        let mut copy = name.restore(&env.snapshot()).unwrap();
        let (mut a, mut b) = (obs.clone(), obs);
        assert_eq!(
            env.step(&[-5.0], &mut a).unwrap(),
            copy.step(&[-5.0], &mut b).unwrap()
        );
        assert_eq!(a, b);
    }
}
