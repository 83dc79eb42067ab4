//! Integer requantisation of a hidden layer's accumulators into its int8 outputs, and the
//! quantisation of the observation.
//!
//! Each output `j` has a real multiplier `M_j` (input scale times weight scale over output
//! scale). The file holds it as an integer `m_j` in `[0, 2^31)` over a power of two shared by
//! the layer, `M_j = m_j / 2^shift`, and an output is
//!
//! ```text
//! y = clamp(floor((acc * m_j + 2^(shift - 1)) / 2^shift) + zero_point, floor, 127)
//! ```
//!
//! one rounding (half up) of the exact product, in 64-bit integers that never overflow
//! (`|acc * m| < 2^62`, `shift <= 54`). The zero point is folded into the rounding constant,
//! so at the export's usual shift of 32 ([`layer_shift`]) an output on a Cortex-M4 is one
//! SMMLAR and one SSAT. TFLite's scheme (a Q31 doubling high multiply, then a rounding divide
//! by a per-output power of two) rounds twice and cost 30 instructions per output there.
//!
//! ```
//! use policy_core::quant::{layer_shift, multiplier, requantize};
//! let shift = layer_shift(0.25);
//! let m = multiplier(0.25, shift);
//! assert_eq!(requantize(400, m, shift, -128, -128), -28); // 400 / 4 - 128
//! assert_eq!(requantize(-400, m, shift, -128, -128), -128); // clamped at the floor
//! ```

/// The smallest and largest `shift` a file may give.
pub const SHIFTS: core::ops::RangeInclusive<u8> = 1..=54;

/// The 64-bit constant added to `acc * m` before the shift: half an output step, plus the
/// zero point in output steps. `shift` is clamped into [`SHIFTS`].
///
/// ```
/// assert_eq!(policy_core::quant::rounding(33, -128), (1 << 32) - (128 << 33));
/// ```
pub fn rounding(shift: u8, zero_point: i8) -> i64 {
    let shift = shift.clamp(*SHIFTS.start(), *SHIFTS.end());
    (1i64 << (shift - 1)) + (i64::from(zero_point) << shift)
}

/// One hidden output from its accumulator: see the module's formula. `shift` is clamped into
/// [`SHIFTS`].
///
/// ```
/// use policy_core::quant::requantize;
/// // A multiplier of 3/8: 10 * 3/8 = 3.75 rounds to 4, -10 * 3/8 to -4 (-3.75), and a
/// // tie, 4 * 3/8 = 1.5, rounds up to 2.
/// assert_eq!(requantize(10, 3 << 29, 32, 0, -128), 4);
/// assert_eq!(requantize(-10, 3 << 29, 32, 0, -128), -4);
/// assert_eq!(requantize(4, 3 << 29, 32, 0, -128), 2);
/// ```
pub fn requantize(acc: i32, multiplier: i32, shift: u8, zero_point: i8, floor: i8) -> i8 {
    let shift = shift.clamp(*SHIFTS.start(), *SHIFTS.end());
    let y = (i64::from(acc) * i64::from(multiplier) + rounding(shift, zero_point)) >> shift;
    y.clamp(i64::from(floor), 127) as i8
}

/// The layer's `shift` for its largest real multiplier: 32 when that multiplier is below 1/2
/// (then an output is one SMMLAR and one SSAT on the DSP cores, and every multiplier is within
/// `2^-33` of its real value: under `2^-13` of an output step for accumulators below `2^20`),
/// else the largest in [`SHIFTS`] that keeps its integer below `2^31`.
///
/// ```
/// use policy_core::quant::layer_shift;
/// assert_eq!(layer_shift(0.004), 32);
/// assert_eq!(layer_shift(3.0), 29); // 3 * 2^29 < 2^31
/// assert_eq!(layer_shift(0.0), 32);
/// ```
pub fn layer_shift(max_real: f64) -> u8 {
    if !(max_real.is_finite() && max_real > 0.0) {
        return FAST_SHIFT;
    }
    (*SHIFTS.start()..=FAST_SHIFT)
        .rev()
        .find(|s| libm::round(max_real * libm::exp2(f64::from(*s))) < 2_147_483_648.0)
        .unwrap_or(*SHIFTS.start())
}

/// The shift of the DSP cores' one-instruction requantisation: `acc * m + 2^31 + zp * 2^32`
/// over `2^32` is SMMLAR's rounded high word.
pub const FAST_SHIFT: u8 = 32;

/// The integer multiplier of `real` at `shift`: `round(real * 2^shift)` within `[0, 2^31)`.
///
/// ```
/// assert_eq!(policy_core::quant::multiplier(0.25, 32), 1 << 30);
/// assert_eq!(policy_core::quant::multiplier(-1.0, 32), 0);
/// ```
pub fn multiplier(real: f64, shift: u8) -> i32 {
    let m = libm::round(real * libm::exp2(f64::from(shift)));
    if m.is_nan() {
        0
    } else {
        m.clamp(0.0, f64::from(i32::MAX)) as i32
    }
}

/// Quantises a real value to int8: `clamp(round(x), -128, 127)` with ties away from zero
/// (NaN gives 0). In comparisons and one conversion rather than `roundf`, which the
/// Cortex-M4 runs in software: 47 instructions a call there, against about 15.
///
/// ```
/// use policy_core::quant::saturate_round_i8;
/// assert_eq!(saturate_round_i8(126.5), 127);
/// assert_eq!(saturate_round_i8(-2.5), -3);
/// assert_eq!(saturate_round_i8(0.49999997), 0);
/// assert_eq!(saturate_round_i8(-1e9), -128);
/// ```
pub fn saturate_round_i8(x: f32) -> i8 {
    // Within [-128.5, 127.5] the truncation and the fraction are exact in f32.
    let x = x.clamp(-128.5, 127.5);
    let whole = x as i32;
    let fraction = x - whole as f32;
    let rounded = if fraction >= 0.5 {
        whole + 1
    } else if fraction <= -0.5 {
        whole - 1
    } else {
        whole
    };
    rounded.clamp(-128, 127) as i8
}
