//! The estimator's prediction against the plant's integration at the simulator's step: one
//! RK4 step over the control period (the deployments' default), in f32 and in Q16.16 fixed
//! point, stays within the bound `controller::estimator`'s table states, for each plant, over
//! its state and action box (the scenario's ADC ranges and the actuator's range).

use controller::estimator::Estimator;
use deployment::testing::pendulum_deployment;
use deployment::{Arithmetic, Channel, Deployment};
use envs::cartpole_swingup::CartpoleSwingup;
use envs::pendulum::Pendulum;
use envs::{Episode, MAX_STATE_DIM, Model};
use proptest::prelude::*;
use std::f64::consts::PI;

/// The simulator's integration step (`firmware-sim`'s scenarios: 1 kHz), s.
const SIMULATOR_DT: f64 = 0.001;

/// `|one f32 RK4 step - the f64 RK4 at 1 kHz|` per state component, from `x` under `u`.
fn error<M: Model>(model: M, config: &Deployment, x: &[f64], u: f64) -> [f64; MAX_STATE_DIM] {
    let n = x.len();
    let mut estimator = Estimator::<4, M>::new(model.clone());
    estimator.reset(config);
    let mut single = [0.0f32; MAX_STATE_DIM];
    for (s, v) in single.iter_mut().zip(x) {
        *s = *v as f32;
    }
    let predicted = estimator.predict(config, &single, u as f32);
    let mut exact = x.to_vec();
    let steps = (config.control_period_s / SIMULATOR_DT).round() as u32;
    let dynamics = model.control_affine().expect("a control-affine plant");
    for _ in 0..steps {
        envs::rk4_control_affine(dynamics, &mut exact, &[u], SIMULATOR_DT);
    }
    let mut e = [0.0; MAX_STATE_DIM];
    for k in 0..n {
        e[k] = (f64::from(predicted[k]) - exact[k]).abs();
    }
    e
}

/// The cartpole swing-up's deployment as `firmware-sim`'s built-in scenario gives it, as far
/// as the prediction is concerned: 100 Hz, four channels.
fn cartpole_deployment() -> Deployment {
    let mut config = pendulum_deployment();
    config.plant = heapless::String::try_from("cartpole-swingup").unwrap();
    config.control_period_s = 0.01;
    config.actuator = [-1.0, 1.0];
    config.filter = None;
    config.channels.clear();
    for (low, high, wrap) in [
        (-2.0, 2.0, false),
        (-3.2, 3.2, true),
        (-10.0, 10.0, false),
        (-30.0, 30.0, false),
    ] {
        let _ = config.channels.push(Channel {
            low,
            high,
            wrap,
            max_residual: None,
        });
    }
    config
}

/// Pendulum, 50 ms: the bound `controller::estimator` states, rad and rad/s.
const PENDULUM_BOUND: [f64; 2] = [5e-5, 3e-4];
/// The same in Q16.16, rad and rad/s.
const PENDULUM_Q16_BOUND: [f64; 2] = [3e-4, 5e-4];

/// The pendulum's deployment predicting in Q16.16 (a micro:bit's).
fn pendulum_q16_deployment() -> Deployment {
    let mut config = pendulum_deployment();
    config.prediction_arithmetic = Arithmetic::Q16;
    config
}
/// Cartpole, 10 ms: m, rad, m/s, rad/s.
const CARTPOLE_BOUND: [f64; 4] = [1e-6, 3e-6, 1e-5, 5e-5];

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn the_pendulum_prediction_is_within_its_bound(
        theta in -PI..PI,
        thetadot in -16.0f64..16.0,
        u in -2.0f64..2.0,
    ) {
        let e = error(Episode::<Pendulum>::named("pendulum").unwrap(), &pendulum_deployment(), &[theta, thetadot], u);
        for k in 0..2 {
            prop_assert!(e[k] <= PENDULUM_BOUND[k], "component {k}: {:e} at {theta}, {thetadot}, {u}", e[k]);
        }
    }

    #[test]
    fn the_pendulum_prediction_in_fixed_point_is_within_its_bound(
        theta in -PI..PI,
        thetadot in -16.0f64..16.0,
        u in -2.0f64..2.0,
    ) {
        let e = error(Episode::<Pendulum>::named("pendulum").unwrap(), &pendulum_q16_deployment(), &[theta, thetadot], u);
        for k in 0..2 {
            prop_assert!(e[k] <= PENDULUM_Q16_BOUND[k], "component {k}: {:e} at {theta}, {thetadot}, {u}", e[k]);
        }
    }

    /// The cartpole has no Q16.16 form: a Q16.16 deployment predicts it in f32.
    #[test]
    fn a_plant_without_a_fixed_point_form_predicts_in_f32(
        x in -2.0f64..2.0,
        theta in -PI..PI,
        u in -1.0f64..1.0,
    ) {
        let model = Episode::<CartpoleSwingup>::named("cartpole-swingup").unwrap();
        let mut q16 = cartpole_deployment();
        q16.prediction_arithmetic = Arithmetic::Q16;
        let state = [x, theta, 0.5, -1.0];
        prop_assert_eq!(error(model.clone(), &q16, &state, u), error(model, &cartpole_deployment(), &state, u));
    }

    #[test]
    fn the_cartpole_prediction_is_within_its_bound(
        x in -2.0f64..2.0,
        theta in -PI..PI,
        xdot in -10.0f64..10.0,
        thetadot in -30.0f64..30.0,
        u in -1.0f64..1.0,
    ) {
        let model = Episode::<CartpoleSwingup>::named("cartpole-swingup").unwrap();
        let e = error(model, &cartpole_deployment(), &[x, theta, xdot, thetadot], u);
        for k in 0..4 {
            prop_assert!(e[k] <= CARTPOLE_BOUND[k], "component {k}: {:e} at {x}, {theta}, {xdot}, {thetadot}, {u}", e[k]);
        }
    }
}

/// The worst error over a grid of each box, printed for the table in `controller::estimator`
/// (`cargo test -p controller --test prediction -- --nocapture`); the bounds hold there too.
#[test]
fn worst_errors_on_a_grid() {
    let grid =
        |lo: f64, hi: f64, n: usize| (0..=n).map(move |i| lo + (hi - lo) * i as f64 / n as f64);
    let pendulum = |config: &Deployment| {
        let model = Episode::<Pendulum>::named("pendulum").unwrap();
        let mut worst = [0.0f64; 2];
        for theta in grid(-PI, PI, 40) {
            for thetadot in grid(-16.0, 16.0, 40) {
                for u in grid(-2.0, 2.0, 4) {
                    let e = error(model.clone(), config, &[theta, thetadot], u);
                    for k in 0..2 {
                        worst[k] = worst[k].max(e[k]);
                    }
                }
            }
        }
        worst
    };
    for (arithmetic, config, bound) in [
        ("f32", pendulum_deployment(), PENDULUM_BOUND),
        ("Q16.16", pendulum_q16_deployment(), PENDULUM_Q16_BOUND),
    ] {
        let worst = pendulum(&config);
        println!(
            "pendulum in {arithmetic} worst: {:.2e} rad, {:.2e} rad/s",
            worst[0], worst[1]
        );
        assert!(worst.iter().zip(bound).all(|(w, b)| *w <= b));
    }
    let cartpole = Episode::<CartpoleSwingup>::named("cartpole-swingup").unwrap();
    let mut worst = [0.0f64; 4];
    for x in grid(-2.0, 2.0, 4) {
        for theta in grid(-PI, PI, 16) {
            for xdot in grid(-10.0, 10.0, 8) {
                for thetadot in grid(-30.0, 30.0, 16) {
                    for u in grid(-1.0, 1.0, 2) {
                        let e = error(
                            cartpole.clone(),
                            &cartpole_deployment(),
                            &[x, theta, xdot, thetadot],
                            u,
                        );
                        for k in 0..4 {
                            worst[k] = worst[k].max(e[k]);
                        }
                    }
                }
            }
        }
    }
    println!(
        "cartpole worst: {:.2e} m, {:.2e} rad, {:.2e} m/s, {:.2e} rad/s",
        worst[0], worst[1], worst[2], worst[3]
    );
    assert!(worst.iter().zip(CARTPOLE_BOUND).all(|(w, b)| *w <= b));
}
