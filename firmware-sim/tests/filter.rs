//! The safety filter: analytic answers, clarabel against the closed form, invariance.

use envs::ControlAffine;
use envs::cartpole_swingup::CartpoleSwingup;
use envs::pendulum::Pendulum;
use firmware_sim::qp::QpFilter;
use proptest::prelude::*;
use safety_filter::{Barrier, BarrierFilter, Constraint, LinearBarrier, solve};

fn pendulum_filter() -> BarrierFilter {
    BarrierFilter::new(
        &[
            LinearBarrier::upper(1, 6.0, 2),
            LinearBarrier::lower(1, -6.0, 2),
        ],
        2,
        5.0,
        [-2.0, 2.0],
    )
    .unwrap()
}

fn cartpole_filter() -> BarrierFilter {
    BarrierFilter::new(
        &[
            LinearBarrier::position_upper(0, 2, 1.2, 2.0, 4),
            LinearBarrier::position_lower(0, 2, -1.2, 2.0, 4),
            LinearBarrier::upper(3, 12.0, 4),
            LinearBarrier::lower(3, -12.0, 4),
        ],
        4,
        10.0,
        [-1.0, 1.0],
    )
    .unwrap()
}

#[test]
fn pendulum_analytic_answers() {
    let f = pendulum_filter();
    let p = Pendulum::default();
    // Hanging at rest: omega_dot = 3 u; the conditions allow |u| <= alpha * 6 / 3 = 10.
    let out = f.filter(&p, &[std::f64::consts::PI, 0.0], 2.0).unwrap();
    assert_eq!((out.u, out.intervened, out.feasible), (2.0, false, true));
    // Hanging, omega = 5: omega_dot = 3 u <= 5 * (6 - 5) => u <= 5/3.
    let out = f.filter(&p, &[std::f64::consts::PI, 5.0], 2.0).unwrap();
    assert!((out.u - 5.0 / 3.0).abs() < 1e-12 && out.intervened);
    // Horizontal, falling at omega = 5: 15 + 3u <= 5 => u <= -10/3: beyond -2, infeasible;
    // the slack problem pushes as hard as the bounds allow.
    let out = f
        .filter(&p, &[std::f64::consts::FRAC_PI_2, 5.0], 0.0)
        .unwrap();
    assert!(!out.feasible && out.u == -2.0);
    // Normalised by its b = 10, the condition reads -0.3 u >= 1 - s: s = 1 - 0.6.
    assert!((out.slack - 0.4).abs() < 1e-12, "{}", out.slack);
}

#[test]
fn slack_solution_matches_formula() {
    // One condition a u >= b with every u in the box short of it: normalised to
    // (a/n) u + s >= b/n, u* = clamp((u_p + w a b / n^2) / (1 + w a^2 / n^2)).
    let k = [Constraint { a: 1.0, b: 3.0 }];
    let out = solve(&k, 0.0, [-1.0, 1.0], 1e4);
    assert_eq!(out.u, 1.0);
    assert!((out.slack - 2.0 / 3.0).abs() < 1e-12);
    let k = [Constraint { a: 1e-3, b: 1.0 }];
    let out = solve(&k, 0.0, [-5.0, 5.0], 1.0);
    let expect = (0.0 + 1e-3) / (1.0 + 1e-6);
    assert!((out.u - expect).abs() < 1e-12);
}

fn agree(
    filter: &BarrierFilter,
    model: &dyn ControlAffine,
    x: &[f64],
    u: f64,
    qp: &mut QpFilter,
) -> f64 {
    let k = filter.conditions(model, x).unwrap();
    let closed = solve(&k, u, filter.bounds, filter.slack_weight);
    let q = qp.solve(&k, u, filter.bounds).unwrap().filtered;
    assert_eq!(
        closed.feasible, q.feasible,
        "feasibility at {x:?} u={u}: {k:?}"
    );
    (closed.u - q.u).abs()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn clarabel_agrees_with_closed_form_pendulum(
        th in -4.0f64..4.0, w in -7.0f64..7.0, u in -3.0f64..3.0,
    ) {
        let f = pendulum_filter();
        let mut qp = QpFilter::new(2, f.bounds, f.slack_weight).unwrap();
        let d = agree(&f, &Pendulum::default(), &[th, w], u, &mut qp);
        prop_assert!(d < 1e-6, "diff {d}");
    }

    #[test]
    fn clarabel_agrees_with_closed_form_cartpole(
        x in -1.5f64..1.5, th in -4.0f64..4.0, v in -3.0f64..3.0, w in -14.0f64..14.0, u in -1.5f64..1.5,
    ) {
        let f = cartpole_filter();
        let mut qp = QpFilter::new(4, f.bounds, f.slack_weight).unwrap();
        let d = agree(&f, &CartpoleSwingup::default(), &[x, th, v, w], u, &mut qp);
        prop_assert!(d < 1e-6, "diff {d}");
    }
}

/// Runs `episodes` random policies (a fresh uniform action every tick, or a constant extreme)
/// through the embedded filter on the continuous plant with exact state feedback, and returns
/// the worst bound excess seen at any integration step and the number of infeasible ticks.
fn invariance(
    env: envs::EnvId,
    filter: &BarrierFilter,
    bounds: &[(usize, f64)],
    period: f64,
    initial: impl Fn(&mut rand_chacha::ChaCha8Rng) -> Vec<f64>,
    episodes: u64,
) -> (f64, u64) {
    use rand::{Rng, SeedableRng};
    let (mut worst, mut infeasible) = (f64::NEG_INFINITY, 0);
    let substeps = 20;
    for e in 0..episodes {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(e);
        let x0 = initial(&mut rng);
        let mut plant = firmware_sim::sim::ContinuousPlant::new(env.make(), &x0).unwrap();
        let model = env.make();
        let [lo, hi] = filter.bounds;
        let style = e % 3;
        for _ in 0..200 {
            let u_policy = match style {
                0 => rng.random_range(lo..=hi),
                1 => hi,
                _ => lo,
            };
            let x = plant.state().to_vec();
            let out = filter
                .filter(model.control_affine().unwrap(), &x, u_policy)
                .unwrap();
            infeasible += u64::from(!out.feasible);
            for _ in 0..substeps {
                plant.step(&[out.u], period / substeps as f64).unwrap();
                let x = plant.state();
                for &(k, limit) in bounds {
                    worst = worst.max(x[k].abs() - limit);
                }
            }
        }
    }
    (worst, infeasible)
}

#[test]
fn pendulum_safe_set_is_invariant_under_random_policies() {
    use rand::Rng;
    // The scenario's filter: the swing-rate barrier on 5.9 rad/s, checked at 6 rad/s.
    let barrier = Barrier::SwingRate {
        angle: 0,
        rate: 1,
        max_rate: 5.9,
        gravity_gain: 15.0,
    };
    let f = BarrierFilter::new(&[barrier], 2, 5.0, [-2.0, 2.0]).unwrap();
    let (worst, infeasible) = invariance(
        envs::EnvId::Pendulum,
        &f,
        &[(1, 6.0)],
        0.05,
        // Initial states inside the safe set h >= 0.
        |rng| loop {
            let x = vec![rng.random_range(-3.2..3.2), rng.random_range(-5.9..5.9)];
            if barrier.value(&x) >= 0.0 {
                break x;
            }
        },
        300,
    );
    assert!(worst <= 0.0, "left the safe set by {worst}");
    assert_eq!(
        infeasible, 0,
        "u = 0 always satisfies the swing-rate condition"
    );
    println!("pendulum: closest approach {:.4} rad/s inside", -worst);
}

#[test]
fn a_linear_rate_bound_is_not_invariant_with_bounded_torque() {
    use rand::Rng;
    // Why the pendulum uses the energy form: with |u| <= 2, gravity (15 sin theta) outruns
    // braking (3 u) near the horizontal, so a linear bar on omega is broken from inside.
    let f = BarrierFilter::new(
        &[
            LinearBarrier::upper(1, 5.9, 2),
            LinearBarrier::lower(1, -5.9, 2),
        ],
        2,
        5.0,
        [-2.0, 2.0],
    )
    .unwrap();
    let (worst, infeasible) = invariance(
        envs::EnvId::Pendulum,
        &f,
        &[(1, 6.0)],
        0.05,
        |rng| vec![rng.random_range(-3.2..3.2), rng.random_range(-5.9..5.9)],
        30,
    );
    assert!(
        worst > 0.5 && infeasible > 0,
        "worst {worst}, infeasible {infeasible}"
    );
}

#[test]
fn cartpole_safe_set_is_invariant_under_random_policies() {
    use rand::Rng;
    // The scenario's filter: cart position through its rate, bounds tightened by 0.05 m.
    let f = BarrierFilter::new(
        &[
            LinearBarrier::position_upper(0, 2, 1.15, 2.0, 4),
            LinearBarrier::position_lower(0, 2, -1.15, 2.0, 4),
        ],
        4,
        10.0,
        [-1.0, 1.0],
    )
    .unwrap();
    let (worst, infeasible) = invariance(
        envs::EnvId::CartpoleSwingup,
        &f,
        &[(0, 1.2)],
        0.01,
        |rng| {
            vec![
                rng.random_range(-1.0..1.0),
                rng.random_range(-3.2..3.2),
                rng.random_range(-0.2..0.2),
                rng.random_range(-8.0..8.0),
            ]
        },
        300,
    );
    assert!(worst <= 0.0, "left the safe set by {worst}");
    println!(
        "cartpole: closest approach {:.4} m inside, {infeasible} infeasible ticks",
        -worst
    );
}
