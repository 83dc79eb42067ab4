//! `bounded::sin` and `bounded::cos` against f64's on every f32 they compute with their
//! polynomials, from 2^-12 to 8192 (both functions work on |x| and restore the sign, so the
//! negative half is the same numbers); below 2^-12 on a stride. The largest error must stay
//! within `TRIG_ERROR`, the bound the safety filter's f32 path relies on.

use envs::bounded::{TRIG_ERROR, cos, sin};

/// Every f32 in `[lo, hi)`, visited by bit pattern.
fn each_f32(lo: f32, hi: f32, mut f: impl FnMut(f32)) {
    let (mut bits, end) = (lo.to_bits(), hi.to_bits());
    while bits < end {
        f(f32::from_bits(bits));
        bits += 1;
    }
}

fn worst(g: fn(f32) -> f32, exact: fn(f64) -> f64, lo: f32, hi: f32) -> (f64, f32) {
    let mut worst = (0.0f64, 0.0f32);
    each_f32(lo, hi, |x| {
        let e = (f64::from(g(x)) - exact(f64::from(x))).abs();
        if e > worst.0 {
            worst = (e, x);
        }
    });
    worst
}

#[test]
fn sine_is_within_its_bound_everywhere() {
    let (e, at) = worst(sin, libm::sin, 1.0 / 4096.0, 8192.0);
    println!("sin: worst {e:.3e} at {at}");
    assert!(e <= f64::from(TRIG_ERROR), "sin off by {e:.3e} at {at}");
}

#[test]
fn cosine_is_within_its_bound_everywhere() {
    let (e, at) = worst(cos, libm::cos, 1.0 / 4096.0, 8192.0);
    println!("cos: worst {e:.3e} at {at}");
    assert!(e <= f64::from(TRIG_ERROR), "cos off by {e:.3e} at {at}");
}

#[test]
fn odd_and_even() {
    for x in [0.3f32, 1.0, 2.5, 100.0, 8000.0] {
        assert_eq!(sin(-x), -sin(x));
        assert_eq!(cos(-x), cos(x));
    }
}

#[test]
fn tiny_and_huge_angles() {
    let mut bits = 0u32;
    while bits < (1.0f32 / 4096.0).to_bits() {
        let x = f32::from_bits(bits);
        assert!((f64::from(cos(x)) - libm::cos(f64::from(x))).abs() <= f64::from(TRIG_ERROR));
        assert!((f64::from(sin(x)) - libm::sin(f64::from(x))).abs() <= f64::from(TRIG_ERROR));
        bits += 997;
    }
    // Below 2^-12 sine returns its argument; beyond 8192 libm answers.
    for x in [0.0f32, 1e-30, -1e-6, 2.4e-4] {
        assert!((f64::from(sin(x)) - libm::sin(f64::from(x))).abs() <= f64::from(TRIG_ERROR));
    }
    for x in [8193.0f32, -1e6, 3.0e38] {
        assert_eq!(sin(x), libm::sinf(x));
        assert_eq!(cos(x), libm::cosf(x));
    }
    assert!(sin(f32::NAN).is_nan() && cos(f32::INFINITY).is_nan());
}
