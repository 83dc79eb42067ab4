//! Integer requantisation, gemmlowp / TensorFlow Lite style: a real multiplier `M` is a Q31
//! fixed-point `m` in `[2^30, 2^31)` and a power-of-two `shift`, `M = m / 2^31 * 2^shift`,
//! applied with a saturating rounding doubling high multiply and a rounding right shift.
//! All integer, so the same bits come out on every target.
//!
//! ```
//! use policy_core::quant::{multiply_by_quantized_multiplier, quantize_multiplier};
//! let (m, shift) = quantize_multiplier(0.25);
//! assert_eq!(multiply_by_quantized_multiplier(1000, m, shift), 250);
//! ```

/// `round(a * b / 2^31)` with ties towards +infinity, `floor((a b + 2^30) / 2^31)`,
/// saturating the one overflowing case (`i32::MIN * i32::MIN`): gemmlowp's
/// `SaturatingRoundingDoublingHighMul`. (Its nudge makes negative ties round towards zero,
/// so this is not ties-away-from-zero; TFLite and CMSIS-NN share the behaviour.)
///
/// ```
/// use policy_core::quant::saturating_rounding_doubling_high_mul as srdhm;
/// assert_eq!(srdhm(i32::MIN, i32::MIN), i32::MAX);
/// assert_eq!(srdhm(1 << 30, 1 << 30), 1 << 29);
/// assert_eq!((srdhm(1, 1 << 30), srdhm(-1, 1 << 30)), (1, 0)); // +0.5 -> 1, -0.5 -> 0
/// ```
pub fn saturating_rounding_doubling_high_mul(a: i32, b: i32) -> i32 {
    if a == i32::MIN && b == i32::MIN {
        return i32::MAX;
    }
    // gemmlowp adds a nudge of 2^30 (ab >= 0) or 1 - 2^30 (ab < 0) and divides by 2^31
    // truncating towards zero. For ab < 0 that quotient is ceil((ab + 1 - 2^30) / 2^31) =
    // floor((ab + 2^30) / 2^31), the same floor as for ab >= 0: one multiply-accumulate and a
    // shift (SMLAL on the Cortex-M4; the division's sign fix-up took 15 more instructions per
    // neuron). `tests/requant.rs` checks it against gemmlowp's form. The result fits in i32 since
    // |ab| <= 2^62 and only (MIN, MIN) could reach 2^31.
    ((i64::from(a) * i64::from(b) + (1 << 30)) >> 31) as i32
}

/// `round(x / 2^exponent)` with ties away from zero, for `exponent` in `0..=31`:
/// gemmlowp's `RoundingDivideByPOT`. Larger exponents are treated as 31.
///
/// ```
/// use policy_core::quant::rounding_divide_by_pot;
/// assert_eq!(rounding_divide_by_pot(5, 1), 3);
/// assert_eq!(rounding_divide_by_pot(-5, 1), -3);
/// assert_eq!(rounding_divide_by_pot(-6, 2), -2);
/// ```
pub fn rounding_divide_by_pot(x: i32, exponent: u32) -> i32 {
    let exponent = exponent.min(31);
    // In 32 bits (an i64 shift by a variable costs a Cortex-M several instructions):
    // 2^31 - 1 for an exponent of 31, 0 for 0.
    let mask = (1u32 << exponent).wrapping_sub(1) as i32;
    let remainder = x & mask;
    let threshold = (mask >> 1) + i32::from(x < 0);
    (x >> exponent) + i32::from(remainder > threshold)
}

/// `x * M` rounded, for `M = multiplier / 2^31 * 2^shift` (TFLite's
/// `MultiplyByQuantizedMultiplier`). A left shift saturates instead of overflowing, where
/// TFLite's reference code would be undefined; valid policy files never get there.
///
/// ```
/// use policy_core::quant::{multiply_by_quantized_multiplier, quantize_multiplier};
/// let (m, s) = quantize_multiplier(3.0);
/// assert_eq!(multiply_by_quantized_multiplier(-7, m, s), -21);
/// ```
pub fn multiply_by_quantized_multiplier(x: i32, multiplier: i32, shift: i32) -> i32 {
    // quantize_multiplier never makes shifts above 30 or below -31; clamping keeps any
    // other input defined.
    let left = shift.clamp(0, 30) as u32;
    let right = (-shift).clamp(0, 31) as u32;
    // Hidden layers' multipliers are below one (a right shift): skip the saturating multiply.
    let scaled = if left == 0 {
        x
    } else {
        x.saturating_mul(1 << left)
    };
    rounding_divide_by_pot(
        saturating_rounding_doubling_high_mul(scaled, multiplier),
        right,
    )
}

/// The Q31 multiplier and shift closest to `real` (TFLite's `QuantizeMultiplier`), for
/// `real >= 0`; `(0, 0)` for zero, non-finite or negative input.
///
/// ```
/// use policy_core::quant::quantize_multiplier;
/// assert_eq!(quantize_multiplier(0.5), (1 << 30, 0));
/// assert_eq!(quantize_multiplier(1.0), (1 << 30, 1));
/// ```
pub fn quantize_multiplier(real: f64) -> (i32, i32) {
    if !(real.is_finite() && real > 0.0) {
        return (0, 0);
    }
    let (q, mut shift) = libm::frexp(real);
    let mut q_fixed = libm::round(q * (1u64 << 31) as f64) as i64;
    if q_fixed == 1i64 << 31 {
        q_fixed /= 2;
        shift += 1;
    }
    if shift < -31 {
        return (0, 0);
    }
    if shift > 30 {
        return (i32::MAX, 30);
    }
    (q_fixed as i32, shift)
}

/// Quantises a real value to int8: `clamp(round(x), -128, 127)` with ties away from zero.
///
/// ```
/// assert_eq!(policy_core::quant::saturate_round_i8(126.5), 127);
/// assert_eq!(policy_core::quant::saturate_round_i8(-1e9), -128);
/// ```
pub fn saturate_round_i8(x: f32) -> i8 {
    libm::roundf(x).clamp(-128.0, 127.0) as i8
}
