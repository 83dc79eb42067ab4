//! Physics checks: conservation laws of the cart-pole, the control-affine models against each
//! simulator's own derivative, and the hard stops.

use envs::cartpole_swingup::{CartpoleSwingup, FORCE_GAIN, RAIL};
use envs::pendulum::Pendulum;
use envs::reacher::{ELBOW_LIMIT, Reacher};
use envs::{ControlAffine, Env, Episode, Plant};
use proptest::prelude::*;

#[test]
fn unforced_frictionless_cartpole_conserves_energy_and_momentum() {
    let mut cp = CartpoleSwingup::frictionless();
    // A large swing through the bottom and over the top, well away from the rail ends.
    for start in [
        [0.0, 1.0, 0.0, 0.0],
        [0.2, 3.0, 0.1, 2.0],
        [-0.3, -2.0, -0.1, -6.0],
    ] {
        cp.set_state(&start);
        let x0: [f64; 4] = start;
        let e0 = cp.energy(&x0);
        let momentum = |x: &[f64]| 1.1 * x[2] + 0.1 * 0.5 * x[1].cos() * x[3];
        let p0 = momentum(&x0);
        let (mut worst_e, mut worst_p) = (0.0f64, 0.0f64);
        for _ in 0..1000 {
            cp.advance(&[0.0]);
            let x: [f64; 4] = cp.state().try_into().unwrap();
            assert!(x[0].abs() < RAIL, "reached the rail: {x:?}");
            worst_e = worst_e.max((cp.energy(&x) - e0).abs());
            worst_p = worst_p.max((momentum(&x) - p0).abs());
        }
        println!(
            "start {start:?}: energy drift {worst_e:e} J of {e0:.4} J, momentum drift {worst_p:e}"
        );
        // RK4's local error at dt = 0.01 is ~1e-10 per step here; 1000 steps stay far below.
        assert!(
            worst_e < 1e-6 * e0.abs().max(1.0),
            "energy drift {worst_e:e} from {e0}"
        );
        // Momentum is not linear in the state (cos theta thetadot), so RK4 keeps it only approximately.
        assert!(worst_p < 1e-6, "momentum drift {worst_p:e}");
    }
}

#[test]
fn damping_only_removes_energy() {
    let mut cp = CartpoleSwingup::default();
    cp.set_state(&[0.0, 2.5, 0.0, 3.0]);
    let mut e = cp.energy(&[0.0, 2.5, 0.0, 3.0]);
    for _ in 0..1000 {
        cp.advance(&[0.0]);
        let x: [f64; 4] = cp.state().try_into().unwrap();
        let e_new = cp.energy(&x);
        assert!(e_new <= e + 1e-9, "energy rose from {e} to {e_new}");
        e = e_new;
    }
}

#[test]
fn the_rail_stops_the_cart_without_adding_energy() {
    let mut cp = CartpoleSwingup::frictionless();
    cp.set_state(&[1.7, 0.3, 2.0, 0.0]);
    let mut hit = false;
    for _ in 0..300 {
        cp.advance(&[1.0]);
        let x: [f64; 4] = cp.state().try_into().unwrap();
        assert!(x[0].abs() <= RAIL);
        if x[0] == RAIL {
            hit = true;
            assert!(x[2] <= 0.0, "still moving into the rail: {x:?}");
        }
    }
    assert!(hit, "the cart never reached the rail");
    // A plastic impact from the start: energy right after is below the energy before.
    let mut cp = CartpoleSwingup::frictionless();
    let before = [RAIL + 0.01, 0.4, 3.0, 1.0];
    let e_before = cp.energy(&before);
    cp.set_state(&before);
    let after: [f64; 4] = cp.state().try_into().unwrap();
    assert_eq!((after[0], after[2]), (RAIL, 0.0));
    assert!(cp.energy(&after) < e_before);
}

proptest! {
    #[test]
    fn cartpole_f_plus_g_u_is_the_simulators_derivative(
        x in -1.7..1.7f64, th in -10.0..10.0f64, xd in -5.0..5.0f64, thd in -20.0..20.0f64,
        u in -1.0..1.0f64,
    ) {
        let cp = CartpoleSwingup::default();
        let state = [x, th, xd, thd];
        let (mut f, mut g) = ([0.0; 4], [0.0; 4]);
        cp.drift(&state, &mut f);
        cp.input_matrix(&state, &mut g);
        let d = cp.derivative(&state, FORCE_GAIN * u);
        for i in 0..4 {
            prop_assert!((f[i] + g[i] * u - d[i]).abs() <= 1e-12 * (1.0 + d[i].abs()), "row {i}");
        }
    }

    #[test]
    fn reacher_f_plus_g_u_is_the_simulators_derivative(
        q1 in -10.0..10.0f64, q2 in -3.0..3.0f64, w1 in -20.0..20.0f64, w2 in -20.0..20.0f64,
        u1 in -1.0..1.0f64, u2 in -1.0..1.0f64,
    ) {
        let arm = Reacher::default();
        let state = [q1, q2, w1, w2, 0.1, -0.1];
        let (mut f, mut g) = ([0.0; 6], [0.0; 12]);
        arm.drift(&state, &mut f);
        arm.input_matrix(&state, &mut g);
        let d = Reacher::derivative(&[q1, q2, w1, w2], [u1, u2]);
        for i in 0..4 {
            let affine = f[i] + g[2 * i] * u1 + g[2 * i + 1] * u2;
            prop_assert!((affine - d[i]).abs() <= 1e-9 * (1.0 + d[i].abs()), "row {i}: {affine} vs {}", d[i]);
        }
        // The target does not move.
        prop_assert_eq!(&f[4..], &[0.0, 0.0]);
        prop_assert!(g[8..].iter().all(|v| *v == 0.0));
    }

    #[test]
    fn pendulum_models_match_its_step(th in -10.0..10.0f64, thd in -7.0..7.0f64, u in -2.0..2.0f32) {
        let mut p = Pendulum::default();
        // Stay where the speed clip is inactive.
        let (fd, gd) = p.discrete_affine(&[th, thd]);
        prop_assume!((fd[1] + gd[1] * f64::from(u)).abs() < 8.0);
        p.set_state(&[th, thd]);
        p.advance(&[u]);
        let next = p.state();
        let (mut f, mut g) = ([0.0; 2], [0.0; 2]);
        p.drift(&[th, thd], &mut f);
        p.input_matrix(&[th, thd], &mut g);
        // The step is semi-implicit Euler of the continuous model (the action rounded to
        // float32 products as Gymnasium does): thetadot' = thetadot + dt (f1 + g1 u).
        let euler = thd + envs::pendulum::DT * (f[1] + f64::from(g[1] as f32 * u));
        prop_assert!((next[1] - euler).abs() < 1e-12);
        // The discrete model is affine in u in float64; the step rounds 3 u to float32 first
        // (half an ulp of |3 u| < 8 is 2^-22, so the difference is below dt * 2^-22).
        let bound = envs::pendulum::DT * 2f64.powi(-22) + 1e-13;
        prop_assert!((next[0] - (fd[0] + gd[0] * f64::from(u))).abs() < bound);
        prop_assert!((next[1] - (fd[1] + gd[1] * f64::from(u))).abs() < bound);
    }

    #[test]
    fn the_elbow_never_passes_its_limit(seed in any::<u64>(), u1 in -1.0..1.0f32, u2 in -1.0..1.0f32) {
        let mut env = Episode::new(Reacher::default());
        let mut obs = [0.0f32; 10];
        env.reset(Some(seed), &mut obs).unwrap();
        for _ in 0..50 {
            env.step(&[u1, u2], &mut obs).unwrap();
            prop_assert!(env.state()[1].abs() <= ELBOW_LIMIT);
        }
    }
}

#[test]
fn full_torque_drives_the_elbow_into_its_stop() {
    let mut arm = Reacher::default();
    arm.set_state(&[0.0, 2.9, 0.0, 5.0, 0.1, 0.1]);
    let mut stopped = false;
    for _ in 0..50 {
        arm.advance(&[0.0, 1.0]);
        if arm.state()[1] == ELBOW_LIMIT {
            stopped = true;
            assert!(arm.state()[3] <= 0.0);
        }
    }
    assert!(stopped);
}
