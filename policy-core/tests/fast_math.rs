//! The `micromath` feature's tanh against libm's: its worst error over the range policies
//! use. With `--features micromath` (as `tests/tests/micromath.rs` runs it) the bound is
//! checked; without it `tanh` must be libm's own, bit for bit.

#[test]
fn micromath_tanh_error_against_libm() {
    let mut worst = 0.0f32;
    let mut at = 0.0f32;
    let n = 200_000;
    for i in 0..=n {
        let x = -10.0 + 20.0 * i as f32 / n as f32;
        let e = (policy_core::tanh(x) - libm::tanhf(x)).abs();
        if e > worst {
            worst = e;
            at = x;
        }
    }
    println!("max |tanh - libm::tanhf| over [-10, 10]: {worst:e} at x = {at}");
    if cfg!(feature = "micromath") {
        // Measured: 1.06e-3 at x = -0.35 (see the crate docs).
        assert!(worst < 1.2e-3, "micromath tanh error {worst}");
        // tests/tests/micromath.rs reads this line to know the feature was on.
        println!("micromath tanh within the documented bound");
    } else {
        assert_eq!(worst, 0.0);
    }
}
