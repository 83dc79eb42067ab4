//! Requantisation against the exact arithmetic in 128 bits: `acc * m / 2^shift` rounded to
//! nearest with ties up, plus the zero point, clamped; the kernel's requantisation loop (its
//! one-SMLAL fast path for shifts from 32) against `quant::requantize`; the multipliers the
//! export chooses; and the observation's rounding against libm's `roundf`.

use policy_core::kernel::{Requant, requantize as requantize_layer};
use policy_core::quant::{SHIFTS, layer_shift, multiplier, requantize, saturate_round_i8};
use proptest::prelude::*;

/// The exact result: `floor(acc * m / 2^shift + 1/2) + zero_point`, clamped to `[floor, 127]`.
fn reference(acc: i32, m: i32, shift: u8, zero_point: i8, floor: i8) -> i8 {
    let product = i128::from(acc) * i128::from(m);
    let rounded = (2 * product + (1i128 << shift)).div_euclid(1i128 << (shift + 1));
    (rounded + i128::from(zero_point)).clamp(i128::from(floor), 127) as i8
}

/// The kernel's loop on one accumulator.
fn layer(acc: i32, m: i32, shift: u8, zero_point: i8, floor: i8) -> i8 {
    let mut out = [0i16; 1];
    let rq = Requant {
        shift,
        zero_point,
        floor,
    };
    requantize_layer(&[acc], &m.to_le_bytes(), rq, &mut out);
    out[0] as i8
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(20_000))]

    #[test]
    fn matches_the_exact_arithmetic(
        acc in any::<i32>(), m in 0..=i32::MAX, shift in SHIFTS, zero_point in any::<i8>(), floor in any::<i8>(),
    ) {
        let expected = reference(acc, m, shift, zero_point, floor);
        prop_assert_eq!(requantize(acc, m, shift, zero_point, floor), expected);
        prop_assert_eq!(layer(acc, m, shift, zero_point, floor), expected);
    }

    #[test]
    fn matches_it_for_accumulator_sized_inputs(
        acc in -(1i32 << 20)..(1 << 20), real in 1e-6f64..4.0, zero_point in any::<i8>(),
    ) {
        let shift = layer_shift(real);
        let m = multiplier(real, shift);
        let expected = reference(acc, m, shift, zero_point, -128);
        prop_assert_eq!(requantize(acc, m, shift, zero_point, -128), expected);
        prop_assert_eq!(layer(acc, m, shift, zero_point, -128), expected);
    }

    #[test]
    fn multipliers_are_within_their_bound(real in 1e-7f64..1e3) {
        let shift = layer_shift(real);
        let m = multiplier(real, shift);
        prop_assert!(SHIFTS.contains(&shift));
        prop_assert!((0..=i32::MAX).contains(&m), "{real}: m {m} shift {shift}");
        let back = f64::from(m) / 2f64.powi(i32::from(shift));
        if real < 0.5 {
            // The fast shift: within half a unit of 2^-32.
            prop_assert_eq!(shift, 32);
            prop_assert!((back - real).abs() <= 2f64.powi(-33));
        } else {
            // The largest shift that fits: 30 bits or more of the multiplier.
            prop_assert!(m >= 1 << 30);
            prop_assert!(((back - real) / real).abs() <= 2f64.powi(-30));
        }
    }

    #[test]
    fn the_result_is_within_half_a_step_of_the_exact_product(acc in -(1i32 << 20)..(1 << 20), real in 1e-6f64..0.99) {
        let shift = layer_shift(real);
        let m = multiplier(real, shift);
        let exact = f64::from(acc) * real;
        let got = f64::from(requantize(acc, m, shift, 0, -128));
        if exact.abs() < 126.0 {
            // Half a step of rounding, plus the multiplier's error of 2^-33 times |acc|.
            let bound = 0.5 + f64::from(acc).abs() * 2f64.powi(-33);
            prop_assert!((got - exact).abs() <= bound, "{got} vs {exact}");
        }
    }

    #[test]
    fn observations_round_as_roundf_does(x in any::<f32>()) {
        prop_assert_eq!(saturate_round_i8(x), libm_round_i8(x));
    }
}

#[test]
fn ties_round_up_at_every_shift() {
    for shift in SHIFTS {
        // m = 2^(shift - 1) makes acc * m / 2^shift = acc / 2: every odd acc is a tie.
        let Ok(m) = i32::try_from(1i64 << (shift - 1)) else {
            continue;
        };
        for acc in [-5i32, -3, -1, 1, 3, 5] {
            let expected = (acc + 1).div_euclid(2) as i8;
            assert_eq!(
                requantize(acc, m, shift, 0, -128),
                expected,
                "acc {acc} shift {shift}"
            );
            assert_eq!(
                layer(acc, m, shift, 0, -128),
                expected,
                "acc {acc} shift {shift}"
            );
        }
    }
    // The extremes of every input stay exact (no 64-bit overflow).
    for shift in [*SHIFTS.start(), 32, *SHIFTS.end()] {
        for (acc, m) in [(i32::MIN, i32::MAX), (i32::MAX, i32::MAX), (i32::MIN, 0)] {
            for zp in [-128i8, 127] {
                assert_eq!(
                    requantize(acc, m, shift, zp, -128),
                    reference(acc, m, shift, zp, -128)
                );
                assert_eq!(
                    layer(acc, m, shift, zp, -128),
                    reference(acc, m, shift, zp, -128)
                );
            }
        }
    }
    assert_eq!(layer_shift(0.0), 32);
    assert_eq!(layer_shift(f64::NAN), 32);
    assert_eq!(multiplier(f64::NAN, 32), 0);
}

/// The observation's quantisation as it was written before: libm's `roundf`, clamped.
fn libm_round_i8(x: f32) -> i8 {
    libm::roundf(x).clamp(-128.0, 127.0) as i8
}

#[test]
fn observations_round_as_roundf_does_on_every_float_near_the_range() {
    // Every f32 of magnitude in [2^-2, 2^9), both signs: every tie and every clamp edge.
    for bits in 0x3E80_0000u32..0x4400_0000 {
        let x = f32::from_bits(bits);
        assert_eq!(saturate_round_i8(x), libm_round_i8(x), "{x}");
        assert_eq!(saturate_round_i8(-x), libm_round_i8(-x), "{}", -x);
    }
    for x in [0.0f32, -0.0, f32::INFINITY, f32::NEG_INFINITY, f32::NAN] {
        assert_eq!(saturate_round_i8(x), libm_round_i8(x), "{x}");
    }
}
