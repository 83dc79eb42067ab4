//! The single-precision filter's margin property: over random states, policy actions and
//! input bounds, `filter_f32` never returns an action that breaks an exact (f64) CBF
//! condition or the bounds, and it stays within its reported margin (plus f32 rounding) of
//! the exact filter's answer.

use envs::ControlAffine;
use envs::cartpole_swingup::CartpoleSwingup;
use envs::pendulum::Pendulum;
use proptest::prelude::*;
use safety_filter::{Barrier, BarrierFilter, LinearBarrier};

/// The f32 answer's rounding beyond the margin: a few ulps of actions up to 10.
const ULPS: f64 = 4.0 * 10.0 * f32::EPSILON as f64;

fn check(
    filter: &BarrierFilter,
    model: &dyn ControlAffine,
    x: &[f64],
    u: f64,
    bounds: [f64; 2],
) -> Result<(), TestCaseError> {
    let fast = filter.filter_f32_within(model, x, u, bounds).unwrap();
    let conditions = filter.conditions(model, x).unwrap();
    let exact = safety_filter::solve(&conditions, u, bounds, filter.slack_weight);
    prop_assert!(
        bounds[0] <= fast.u && fast.u <= bounds[1],
        "{fast:?} outside {bounds:?}"
    );
    if fast.in_f32 {
        // The f32 path answered: every exact condition holds at its action.
        for k in &conditions {
            prop_assert!(k.a * fast.u >= k.b, "x={x:?} u={u}: {fast:?} breaks {k:?}");
        }
        prop_assert!(
            exact.feasible,
            "f32 found room the exact filter does not: {fast:?} {exact:?}"
        );
        prop_assert!(
            (fast.u - exact.u).abs() <= fast.margin + ULPS,
            "{fast:?} vs {exact:?}"
        );
    } else {
        // The exact path answered (or nothing bound): the same action as the exact filter's,
        // up to the f32 rounding of an unbound action.
        prop_assert!((fast.u - exact.u).abs() <= ULPS, "{fast:?} vs {exact:?}");
    }
    Ok(())
}

fn pendulum_filter(max_rate: f64) -> BarrierFilter {
    let barriers = [
        Barrier::SwingRate {
            angle: 0,
            rate: 1,
            max_rate,
            gravity_gain: 15.0,
        },
        LinearBarrier::upper(1, max_rate + 0.5, 2).into(),
        LinearBarrier::lower(1, -max_rate - 0.5, 2).into(),
    ];
    BarrierFilter::new(&barriers, 2, 5.0, [-2.0, 2.0]).unwrap()
}

fn cartpole_filter() -> BarrierFilter {
    let barriers = [
        LinearBarrier::position_upper(0, 2, 1.2, 2.0, 4),
        LinearBarrier::position_lower(0, 2, -1.2, 2.0, 4),
        LinearBarrier::upper(3, 12.0, 4),
        LinearBarrier::lower(3, -12.0, 4),
    ];
    BarrierFilter::new(&barriers, 4, 5.0, [-1.0, 1.0]).unwrap()
}

/// Slew-narrowed bounds inside `[-limit, limit]`.
fn bounds(limit: f64) -> impl Strategy<Value = [f64; 2]> {
    (-limit..limit, -limit..limit).prop_map(|(a, b)| if a <= b { [a, b] } else { [b, a] })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(20_000))]

    #[test]
    fn pendulum_f32_filter_never_admits_what_the_exact_refuses(
        theta in -40.0f64..40.0, omega in -12.0f64..12.0, u in -3.0f64..3.0,
        max_rate in 5.0f64..9.0, b in bounds(2.0),
    ) {
        check(&pendulum_filter(max_rate), &Pendulum::default(), &[theta, omega], f64::from(u as f32), b)?;
    }

    #[test]
    fn pendulum_f32_filter_near_the_bound(
        theta in 2.0f64..4.3, omega in 6.5f64..8.5, u in -3.0f64..3.0, b in bounds(2.0),
    ) {
        check(&pendulum_filter(7.8), &Pendulum::default(), &[theta, omega], f64::from(u as f32), b)?;
    }

    #[test]
    fn cartpole_f32_filter_never_admits_what_the_exact_refuses(
        x in -1.5f64..1.5, theta in -10.0f64..10.0, xdot in -5.0f64..5.0, w in -15.0f64..15.0,
        u in -1.5f64..1.5, b in bounds(1.0),
    ) {
        check(&cartpole_filter(), &CartpoleSwingup::default(), &[x, theta, xdot, w], f64::from(u as f32), b)?;
    }
}

#[test]
fn the_f32_path_answers_most_ticks_near_the_bound() {
    // A filter whose f32 path always fell back would pass the properties above: count it.
    let filter = pendulum_filter(7.8);
    let plant = Pendulum::default();
    let (mut fast, mut feasible) = (0, 0);
    for i in 0..1000 {
        let theta = 2.0 + 2.3 * f64::from(i) / 1000.0;
        let x = [theta, 7.6];
        if !filter.filter(&plant, &x, 2.0).unwrap().feasible {
            continue;
        }
        feasible += 1;
        fast += usize::from(filter.filter_f32(&plant, &x, 2.0).unwrap().in_f32);
    }
    assert!(feasible > 500, "{feasible} feasible states");
    assert!(
        fast * 100 >= feasible * 99,
        "{fast} of {feasible} on the f32 path"
    );
}
