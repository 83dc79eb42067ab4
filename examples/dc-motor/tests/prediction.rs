//! The DC motor's f32 prediction (`ControlAffine::rk4_f32`, what the firmware's estimator
//! integrates on a single-precision FPU) against the f64 RK4 at the simulator's 1 kHz, over
//! the scenario's state and action box (the ADC ranges of `dc-motor.toml`: |theta| <= pi,
//! |omega| <= 40 rad/s; |V| <= 12 V): one step over the 20 ms control period stays within
//! 2e-4 rad and 2e-3 rad/s, 1,000 times below the residual checks' 0.2 rad and 2 rad/s.

use dc_motor::{DT, DcMotor, MAX_VOLTAGE};
use envs::ControlAffine;
use proptest::prelude::*;
use std::f64::consts::PI;

/// The simulator's integration step (`dc-motor.toml`'s `plant_dt_s`), s.
const SIMULATOR_DT: f64 = 0.001;
/// The bound per state component: rad, rad/s.
const BOUND: [f64; 2] = [2e-4, 2e-3];

/// `|one f32 RK4 step - the f64 RK4 at 1 kHz|` per state component, from `x` under `v`.
fn error(x: [f64; 2], v: f64) -> [f64; 2] {
    let m = DcMotor::default();
    let mut single = [x[0] as f32, x[1] as f32];
    assert!(m.rk4_f32(&mut single, &[v as f32], DT as f32, 1));
    let mut exact = x;
    for _ in 0..(DT / SIMULATOR_DT).round() as u32 {
        envs::rk4_control_affine(&m, &mut exact, &[v], SIMULATOR_DT);
    }
    [
        (f64::from(single[0]) - exact[0]).abs(),
        (f64::from(single[1]) - exact[1]).abs(),
    ]
}

#[test]
fn worst_errors_on_a_grid() {
    let mut worst = [0.0f64; 2];
    for i in 0..=40 {
        for j in 0..=40 {
            for k in 0..=8 {
                let x = [
                    -PI + 2.0 * PI * f64::from(i) / 40.0,
                    -40.0 + 2.0 * f64::from(j),
                ];
                let v = -f64::from(MAX_VOLTAGE) + 3.0 * f64::from(k);
                let e = error(x, v);
                worst = [worst[0].max(e[0]), worst[1].max(e[1])];
            }
        }
    }
    println!(
        "dc-motor: worst |f32 RK4 - f64 RK4 at 1 kHz| over 20 ms: {:.3e} rad, {:.3e} rad/s",
        worst[0], worst[1]
    );
    assert!(worst[0] <= BOUND[0] && worst[1] <= BOUND[1], "{worst:?}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn one_f32_step_stays_within_the_bound(
        theta in -PI..PI,
        omega in -40.0f64..40.0,
        v in -f64::from(MAX_VOLTAGE)..f64::from(MAX_VOLTAGE),
    ) {
        let e = error([theta, omega], v);
        prop_assert!(e[0] <= BOUND[0] && e[1] <= BOUND[1], "{:?}", e);
    }
}

#[test]
fn the_f32_observation_is_the_f64_one_to_within_a_few_ulps() {
    use envs::Plant;
    let mut m = DcMotor::default();
    for i in 0..=400 {
        let x = [
            -PI + 2.0 * PI * f64::from(i) / 400.0,
            -40.0 + 0.2 * f64::from(i),
        ];
        m.set_state(&x);
        let (mut wide, mut single) = ([0.0f32; 3], [0.0f32; 3]);
        m.observe(&mut wide);
        assert!(m.observe_f32(&[x[0] as f32, x[1] as f32], &mut single));
        for (a, b) in wide.iter().zip(&single) {
            assert!((a - b).abs() <= 2e-6, "{x:?}: {wide:?} against {single:?}");
        }
    }
}
