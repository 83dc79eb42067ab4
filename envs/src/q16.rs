//! Q16.16 fixed point, the arithmetic of the controller's prediction on the cores without an
//! FPU (the Cortex-M0 and M3), where f32 runs in software: one pendulum RK4 step over its 50 ms
//! period took 11,067 instructions in software f32 on the M0 and 8,066 on the M3, against
//! 2,191 and 494 in Q16.16 (the worst of a grid over its state box,
//! `firmware/src/bin/estimator.rs`, printed by the firmware test, 2026-12-21; on the M4F 350
//! in its FPU's f32 and 516 in Q16.16).
//!
//! [`Q16`] is a [`Real`], so a plant's one definition of its dynamics serves it: the plants
//! with a Q16.16 form implement [`crate::ControlAffine::rk4_q16`] with it. Its arithmetic
//! never panics: sums and products wrap (a plant's states and gains stay far inside the range
//! of +-32,768), a quotient by zero saturates, a NaN converts to zero.
//!
//! ```
//! use envs::q16::Q16;
//! use envs::real::Real;
//! let x = Q16::from_f32(0.5);
//! assert!((Real::sin(x).to_f32() - 0.5f32.sin()).abs() < 4e-5);
//! assert_eq!((x * Q16::constant(4.0)).to_f32(), 2.0);
//! ```

use core::ops::{Add, Div, Mul, Neg, Sub};

use crate::real::Real;

// Written here rather than taken from `fixed` (its `I16F16` served first): with the `half` and
// `zerocopy` it brings, it added about 60 s of compile to each of the 18 firmware builds the
// tests make, and CI went from 37 to 49 minutes (2026-12-21); these few operations are all the
// prediction needs.

/// A number in Q16.16: 16 integer bits and 16 fractional ones (a step of 2^-16, 1.5e-5), as
/// its `i32` bits.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord)]
pub struct Q16(pub i32);

/// One in Q16.16.
const ONE: f64 = 65_536.0;

impl Q16 {
    /// The nearest Q16.16 to `v`, saturated at the range's ends; NaN gives zero.
    ///
    /// ```
    /// use envs::q16::Q16;
    /// assert_eq!(Q16::from_f32(1.25).to_f32(), 1.25);
    /// assert_eq!(Q16::from_f32(f32::NAN), Q16::default());
    /// assert_eq!(Q16::from_f32(1e9).to_f32(), 32768.0);
    /// ```
    pub fn from_f32(v: f32) -> Q16 {
        let bits = v.to_bits();
        Q16(scaled(
            u64::from(bits & 0x7F_FFFF),
            (bits >> 23 & 0xFF) as i32,
            bits >> 31 == 1,
            FloatFormat {
                fraction_bits: 23,
                bias: 127,
                max_exponent: 0xFF,
            },
        ))
    }

    /// The value in f32 (exact below 256; rounded to f32's 24 bits above).
    ///
    /// ```
    /// assert_eq!(envs::q16::Q16::from_f32(-3.5).to_f32(), -3.5);
    /// ```
    pub fn to_f32(self) -> f32 {
        self.0 as f32 * (1.0 / ONE as f32)
    }
}

/// An IEEE 754 binary format's layout.
struct FloatFormat {
    fraction_bits: i32,
    bias: i32,
    max_exponent: i32,
}

/// A float given by its fields, times 2^16, rounded to the nearest integer (ties away from
/// zero) and saturated to `i32`; NaN gives zero. From the bits alone: no float arithmetic, which
/// the M0 and M3 would run in software (the M0's tick took 7,000 instructions more with
/// `libm::round`). Inlined, so that a literal's conversion folds away (out of line, the
/// pendulum's step took 2,396 instructions on the M4F instead of its FPU's few hundred).
fn scaled(fraction: u64, exponent: i32, negative: bool, format: FloatFormat) -> i32 {
    let saturated = if negative { i32::MIN } else { i32::MAX };
    if exponent == format.max_exponent {
        return if fraction == 0 { saturated } else { 0 };
    }
    if exponent == 0 {
        return 0; // subnormal: far below 2^-16
    }
    // value = m * 2^(exponent - bias - fraction_bits); times 2^16.
    let m = fraction | 1 << format.fraction_bits;
    let shift = exponent - format.bias - format.fraction_bits + 16;
    let magnitude: i64 = if exponent - format.bias >= 15 {
        return saturated; // |value| >= 2^15: beyond Q16.16
    } else if shift >= 0 {
        (m << shift) as i64
    } else if -shift >= 63 {
        0
    } else {
        ((m + (1 << (-shift - 1))) >> -shift) as i64
    };
    let signed = if negative { -magnitude } else { magnitude };
    signed.clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32
}

impl Add for Q16 {
    type Output = Q16;
    fn add(self, o: Q16) -> Q16 {
        Q16(self.0.wrapping_add(o.0))
    }
}

impl Sub for Q16 {
    type Output = Q16;
    fn sub(self, o: Q16) -> Q16 {
        Q16(self.0.wrapping_sub(o.0))
    }
}

impl Mul for Q16 {
    type Output = Q16;
    /// The product, rounded to the nearest step, wrapped.
    fn mul(self, o: Q16) -> Q16 {
        Q16(((i64::from(self.0) * i64::from(o.0) + (1 << 15)) >> 16) as i32)
    }
}

impl Div for Q16 {
    type Output = Q16;
    /// The quotient, truncated, saturated (a zero divisor gives the end of the dividend's sign).
    fn div(self, o: Q16) -> Q16 {
        let q = if o.0 == 0 {
            if self.0 < 0 { i64::MIN } else { i64::MAX }
        } else {
            (i64::from(self.0) << 16) / i64::from(o.0)
        };
        Q16(q.clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32)
    }
}

impl Neg for Q16 {
    type Output = Q16;
    fn neg(self) -> Q16 {
        Q16(self.0.wrapping_neg())
    }
}

impl Real for Q16 {
    fn constant(c: f64) -> Q16 {
        let bits = c.to_bits();
        Q16(scaled(
            bits & 0xF_FFFF_FFFF_FFFF,
            (bits >> 52 & 0x7FF) as i32,
            bits >> 63 == 1,
            FloatFormat {
                fraction_bits: 52,
                bias: 1023,
                max_exponent: 0x7FF,
            },
        ))
    }
    fn sin(self) -> Q16 {
        let (q, r) = quadrant(self);
        Q16(to_q16(match q {
            0 => sin_poly(r),
            1 => cos_poly(r),
            2 => -sin_poly(r),
            _ => -cos_poly(r),
        }))
    }
    fn cos(self) -> Q16 {
        let (q, r) = quadrant(self);
        Q16(to_q16(match q {
            0 => cos_poly(r),
            1 => -sin_poly(r),
            2 => -cos_poly(r),
            _ => sin_poly(r),
        }))
    }
}

// Sine and cosine by reduction to [-pi/4, pi/4] and Cephes' minimax polynomials (those of
// `crate::bounded`), in Q2.30 integers: a bounded number of integer operations for any input.
// `cordic`'s (the crate for fixed-point trigonometry) took the pendulum's step to 5,741
// instructions on the M0 against 2,279 with these, in the same build (it recomputes its gain
// and divides per call).

/// pi/2 in Q2.30.
const FRAC_PI_2_Q30: i64 = 1_686_629_713;
/// 2/pi in Q1.31.
const FRAC_2_PI_Q31: i64 = 1_367_130_551;
/// One in Q2.30.
const ONE_Q30: i64 = 1 << 30;
/// Cephes' `sinf` and `cosf` coefficients in Q2.30.
const S: [i64; 3] = [-209_544, 8_946_590, -178_956_841];
const C: [i64; 3] = [26_235, -1_491_139, 44_739_220];

/// The quadrant `k mod 4` of `x = k pi/2 + r` and `r` in Q2.30, `|r| <= pi/4` (a little more
/// at the quadrants' edges, where the polynomials are still accurate).
fn quadrant(x: Q16) -> (u8, i64) {
    let a = i64::from(x.0);
    // Q16 times Q1.31 is Q17.47: round to the nearest whole quadrant.
    let k = (a * FRAC_2_PI_Q31 + (1 << 46)) >> 47;
    let r = (a << 14) - k * FRAC_PI_2_Q30;
    ((k & 3) as u8, r)
}

/// The product of two Q2.30 values, rounded.
fn mul_q30(a: i64, b: i64) -> i64 {
    (a * b + (1 << 29)) >> 30
}

fn sin_poly(r: i64) -> i64 {
    let z = mul_q30(r, r);
    let p = mul_q30(mul_q30(S[0], z) + S[1], z) + S[2];
    r + mul_q30(mul_q30(p, z), r)
}

fn cos_poly(r: i64) -> i64 {
    let z = mul_q30(r, r);
    let p = mul_q30(mul_q30(C[0], z) + C[1], z) + C[2];
    mul_q30(mul_q30(p, z), z) - z / 2 + ONE_Q30
}

/// Q2.30 to Q16.16, rounded.
fn to_q16(v: i64) -> i32 {
    ((v + (1 << 13)) >> 14) as i32
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sine_and_cosine_are_within_three_steps_over_many_turns() {
        let mut worst = 0.0f64;
        for i in -200_000..=200_000 {
            let x = Q16(i * 17);
            let v = f64::from(x.0) / ONE;
            worst = worst
                .max((f64::from(Real::sin(x).0) / ONE - libm::sin(v)).abs())
                .max((f64::from(Real::cos(x).0) / ONE - libm::cos(v)).abs());
        }
        assert!(worst <= 3.0 / 65536.0, "{worst}");
    }

    #[test]
    fn the_range_ends_and_zero_divisors_do_not_panic() {
        for bits in [i32::MIN, i32::MIN + 1, -1, 0, 1, i32::MAX] {
            let x = Q16(bits);
            let s = f64::from(Real::sin(x).0) / ONE;
            assert!(s.abs() <= 1.0 + 1e-4 && (s - libm::sin(f64::from(bits) / ONE)).abs() < 1e-4);
            let _ = x / Q16::default();
            let _ = x / Q16(-1);
            let _ = x * x + x - (-x);
        }
        assert_eq!((Q16::constant(1.0) / Q16::default()).0, i32::MAX);
        assert_eq!((Q16::constant(-1.0) / Q16::default()).0, i32::MIN);
        assert_eq!(
            (Q16::constant(3.0) / Q16::constant(2.0)),
            Q16::constant(1.5)
        );
        assert_eq!(
            (Q16::constant(-1.5) * Q16::constant(2.0)),
            Q16::constant(-3.0)
        );
        assert_eq!(Q16::constant(f64::NAN), Q16::default());
        assert_eq!(Q16::constant(f64::INFINITY).0, i32::MAX);
        assert_eq!(Q16::from_f32(f32::NEG_INFINITY).0, i32::MIN);
    }

    #[test]
    fn conversions_round_to_the_nearest_step_as_float_arithmetic_would() {
        let mut v = 1e-9f64;
        while v < 40_000.0 {
            for x in [v, -v, v * 1.37, -v * 0.73] {
                let want = libm::round(x * ONE).clamp(f64::from(i32::MIN), f64::from(i32::MAX));
                assert_eq!(f64::from(Q16::constant(x).0), want, "{x}");
                let y = x as f32;
                let want =
                    libm::round(f64::from(y) * ONE).clamp(f64::from(i32::MIN), f64::from(i32::MAX));
                assert_eq!(f64::from(Q16::from_f32(y).0), want, "{y}");
            }
            v *= 1.01;
        }
    }
}
