//! Requantisation against a straightforward 128-bit reference of the same arithmetic:
//! `x * 2^left * m / 2^31` rounded to nearest with ties up (gemmlowp's doubling high
//! multiply), then divided by `2^right` rounded with ties away from zero. Random inputs and
//! every rounding tie.

use policy_core::quant::{
    multiply_by_quantized_multiplier, quantize_multiplier, rounding_divide_by_pot,
};
use proptest::prelude::*;

/// `n / d` rounded half away from zero, for d > 0.
fn round_div(n: i128, d: i128) -> i128 {
    let q = n / d;
    let r = n % d;
    if 2 * r.abs() >= d { q + n.signum() } else { q }
}

fn reference(x: i32, m: i32, shift: i32) -> i32 {
    let left = shift.clamp(0, 30);
    let right = (-shift).clamp(0, 31);
    let scaled = (i128::from(x) << left).clamp(i128::from(i32::MIN), i128::from(i32::MAX));
    let high = if scaled == i128::from(i32::MIN) && m == i32::MIN {
        i128::from(i32::MAX)
    } else {
        (scaled * i128::from(m) + (1 << 30)).div_euclid(1 << 31)
    };
    round_div(high, 1i128 << right) as i32
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(20_000))]

    #[test]
    fn matches_the_reference(x in any::<i32>(), m in (1i32 << 30)..=i32::MAX, shift in -31i32..=30) {
        prop_assert_eq!(multiply_by_quantized_multiplier(x, m, shift), reference(x, m, shift));
    }

    #[test]
    fn matches_the_reference_for_accumulator_sized_inputs(x in -(1i32 << 20)..(1 << 20), m in any::<i32>(), shift in -31i32..=30) {
        prop_assert_eq!(multiply_by_quantized_multiplier(x, m, shift), reference(x, m, shift));
    }

    #[test]
    fn quantized_multipliers_represent_the_real_value(real in 1e-9f64..1e9) {
        let (m, shift) = quantize_multiplier(real);
        prop_assert!((1 << 30..=i32::MAX).contains(&m));
        let back = f64::from(m) / 2f64.powi(31) * 2f64.powi(shift);
        prop_assert!(((back - real) / real).abs() <= 2f64.powi(-30));
    }

    #[test]
    fn the_result_is_within_one_of_the_exact_product(x in -(1i32 << 20)..(1 << 20), real in 1e-6f64..0.999) {
        let (m, shift) = quantize_multiplier(real);
        let exact = f64::from(x) * f64::from(m) / 2f64.powi(31) * 2f64.powi(shift);
        let got = multiply_by_quantized_multiplier(x, m, shift);
        prop_assert!((f64::from(got) - exact).abs() <= 1.0, "{got} vs {exact}");
    }
}

#[test]
fn every_tie_rounds_away_from_zero() {
    // x / 2^e with remainder exactly half: ties away from zero, both signs, every exponent.
    for e in 1..=30u32 {
        let half = 1i32 << (e - 1);
        for q in [0i64, 1, 5, 1000] {
            // |x| / 2^e = q + 1/2 exactly: away from zero is q + 1 in magnitude.
            let Ok(x) = i32::try_from((q << e) + i64::from(half)) else {
                continue;
            };
            let q = q as i32;
            assert_eq!(rounding_divide_by_pot(x, e), q + 1, "x {x} e {e}");
            assert_eq!(rounding_divide_by_pot(-x, e), -(q + 1), "x {} e {e}", -x);
            assert_eq!(
                i128::from(rounding_divide_by_pot(-x, e)),
                round_div(-i128::from(x), 1 << e)
            );
        }
    }
    // The doubling high multiply's ties, a b = 2^30 (mod 2^31): they round up.
    for (x, expected) in [(1, 1), (-1, 0), (3, 2), (-3, -1), (5, 3), (-5, -2)] {
        assert_eq!(
            multiply_by_quantized_multiplier(x, 1 << 30, 0),
            expected,
            "x {x}"
        );
        assert_eq!(reference(x, 1 << 30, 0), expected, "reference, x {x}");
    }
    assert_eq!(
        multiply_by_quantized_multiplier(i32::MIN, i32::MIN, 0),
        i32::MAX
    );
    assert_eq!(
        multiply_by_quantized_multiplier(i32::MAX, i32::MAX, 30),
        reference(i32::MAX, i32::MAX, 30)
    );
    assert_eq!(quantize_multiplier(0.0), (0, 0));
    assert_eq!(quantize_multiplier(f64::NAN), (0, 0));
}

/// gemmlowp's `SaturatingRoundingDoublingHighMul` as written there: nudge, then a division
/// that truncates towards zero.
fn gemmlowp_srdhm(a: i32, b: i32) -> i32 {
    if a == i32::MIN && b == i32::MIN {
        return i32::MAX;
    }
    let ab = i64::from(a) * i64::from(b);
    let nudge: i64 = if ab >= 0 { 1 << 30 } else { 1 - (1 << 30) };
    ((ab + nudge) / (1i64 << 31)) as i32
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(50_000))]

    #[test]
    fn doubling_high_mul_is_gemmlowps(a in any::<i32>(), b in any::<i32>()) {
        use policy_core::quant::saturating_rounding_doubling_high_mul as srdhm;
        prop_assert_eq!(srdhm(a, b), gemmlowp_srdhm(a, b));
    }
}

#[test]
fn doubling_high_mul_is_gemmlowps_at_the_ties() {
    use policy_core::quant::saturating_rounding_doubling_high_mul as srdhm;
    // Products at and around every half: a * 2^k with b = 2^(30 - k), signs both ways.
    for k in 0..31 {
        for a in [-3i32, -2, -1, 0, 1, 2, 3, i32::MIN, i32::MAX] {
            for b in [1i32 << (30 - k), -(1i32 << (30 - k)), (1 << (30 - k)) + 1] {
                assert_eq!(srdhm(a, b), gemmlowp_srdhm(a, b), "a={a} b={b}");
            }
        }
    }
}
