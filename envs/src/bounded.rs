//! Single-precision arithmetic that carries a bound on its own rounding error, for models
//! evaluated on an MCU's f32 FPU instead of in software double precision.
//!
//! A [`Bounded`] is a computed f32 value `v` and a bound `e` with `|v - exact| <= e`, where
//! `exact` is the real-number result of the same expression on the exact (f64) inputs. Each
//! operation adds the rounding of its result (at most `EPS * |v|`, with `EPS = 2^-23`, twice
//! f32's unit roundoff so that the bound's own rounding is covered too) to the propagated input
//! errors, to first order plus the product of errors (the bounds are rigorous for the four
//! operations). `sin` and `cos` add one `2^-23` (libm's `sinf` and `cosf` are within one ulp
//! of the true value on `[-1, 1]`, and both are 1-Lipschitz).
//!
//! ```
//! use envs::bounded::Bounded;
//! let x = Bounded::input(0.1); // 0.1 is not an f32: the input's rounding is in the bound
//! let y = x * x + Bounded::input(1.0);
//! assert!((f64::from(y.value) - 1.01).abs() <= f64::from(y.error));
//! assert!(y.error < 1e-6);
//! ```

use core::ops::{Add, Div, Mul, Neg, Sub};

use crate::real::Real;

/// Relative rounding per operation: twice f32's unit roundoff (2^-24).
pub const EPS: f32 = 1.0 / 8_388_608.0;
/// Absolute rounding floor, for results in f32's subnormal range (its smallest step, 2^-149,
/// rounded up to a normal number).
const TINY: f32 = f32::MIN_POSITIVE;

/// An f32 value and a bound on its distance from the exact result.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bounded {
    /// The computed value.
    pub value: f32,
    /// `|value - exact| <= error`; infinite when nothing is known.
    pub error: f32,
}

impl Bounded {
    /// An exact input rounded to f32.
    ///
    /// ```
    /// let x = envs::bounded::Bounded::input(1.0);
    /// assert_eq!(x.value, 1.0);
    /// ```
    pub fn input(x: f64) -> Bounded {
        let value = x as f32;
        Bounded {
            value,
            error: rounding(value),
        }
    }

    /// Whether the value and its bound are finite.
    ///
    /// ```
    /// assert!(!envs::bounded::Bounded::input(f64::NAN).is_finite());
    /// ```
    pub fn is_finite(&self) -> bool {
        self.value.is_finite() && self.error.is_finite()
    }
}

/// The rounding of a result of magnitude `|v|`.
fn rounding(v: f32) -> f32 {
    EPS * v.abs() + TINY
}

impl Add for Bounded {
    type Output = Bounded;
    fn add(self, o: Bounded) -> Bounded {
        let value = self.value + o.value;
        Bounded {
            value,
            error: self.error + o.error + rounding(value),
        }
    }
}

impl Sub for Bounded {
    type Output = Bounded;
    /// `a - b` is `a + (-b)` in IEEE arithmetic (negation is exact), bound included.
    fn sub(self, o: Bounded) -> Bounded {
        self + -o
    }
}

impl Mul for Bounded {
    type Output = Bounded;
    fn mul(self, o: Bounded) -> Bounded {
        let value = self.value * o.value;
        // |ab - a'b'| <= |a'| e_b + |b'| e_a + e_a e_b.
        let propagated =
            self.value.abs() * o.error + o.value.abs() * self.error + self.error * o.error;
        Bounded {
            value,
            error: propagated + rounding(value),
        }
    }
}

impl Div for Bounded {
    type Output = Bounded;
    fn div(self, o: Bounded) -> Bounded {
        let value = self.value / o.value;
        // |a/b - a'/b'| <= (e_a + |a'/b'| e_b) / |b|, and |b| >= |b'| - e_b; unknown when the
        // divisor's bound reaches zero.
        let floor = o.value.abs() - o.error;
        let error = if floor > 0.0 {
            (self.error + value.abs() * o.error) / floor + rounding(value)
        } else {
            f32::INFINITY
        };
        Bounded { value, error }
    }
}

impl Neg for Bounded {
    type Output = Bounded;
    fn neg(self) -> Bounded {
        Bounded {
            value: -self.value,
            error: self.error,
        }
    }
}

impl Real for Bounded {
    fn constant(c: f64) -> Self {
        Bounded::input(c)
    }
    fn sin(self) -> Self {
        Bounded {
            value: sin(self.value),
            error: self.error + TRIG_ERROR,
        }
    }
    fn cos(self) -> Self {
        Bounded {
            value: cos(self.value),
            error: self.error + TRIG_ERROR,
        }
    }
}

/// The largest distance of [`sin`] and [`cos`] from the true sine and cosine, 2^-22 (the
/// measured worst is below it: `tests/f32_trig.rs` checks every f32 in the polynomial's range).
pub const TRIG_ERROR: f32 = 1.0 / 4_194_304.0;

/// Beyond this the argument reduction loses bits: libm answers.
const REDUCED_RANGE: f32 = 8192.0;
/// Below this `sin(x) = x` to within 2^-37 |x|.
const TINY_ANGLE: f32 = 1.0 / 4096.0;
/// `pi / 4` in three parts whose products with the quadrant count are exact (Cephes' `DP1`,
/// `DP2`, `DP3`).
const PI_4: [f32; 3] = [0.785_156_25, 2.418_756_5e-4, 3.774_895e-8];
/// `4 / pi`.
const FOUR_OVER_PI: f32 = 1.273_239_5;

/// `x` reduced to `[-pi/4, pi/4]` and its octant, for `0 <= x <= REDUCED_RANGE`.
fn reduce(x: f32) -> (f32, u32) {
    let mut j = (x * FOUR_OVER_PI) as u32;
    let mut y = j as f32;
    if j & 1 == 1 {
        j += 1;
        y += 1.0;
    }
    (((x - y * PI_4[0]) - y * PI_4[1]) - y * PI_4[2], j & 7)
}

/// Cephes' single-precision minimax polynomials on `[-pi/4, pi/4]`.
fn sin_poly(r: f32) -> f32 {
    let z = r * r;
    ((-1.951_529_6e-4 * z + 8.332_161e-3) * z - 1.666_665_5e-1) * z * r + r
}

fn cos_poly(r: f32) -> f32 {
    let z = r * r;
    ((2.443_315_7e-5 * z - 1.388_731_6e-3) * z + 4.166_664_6e-2) * z * z - 0.5 * z + 1.0
}

/// Sine in f32 arithmetic only (Cephes' `sinf`). libm's `sinf` evaluates in f64, which an
/// f32-only FPU runs in software: on the Cortex-M4F it took about 1,000 instructions a call,
/// this about 40.
///
/// ```
/// assert!((envs::bounded::sin(1.0) - 0.841_470_96).abs() < 1e-7);
/// ```
pub fn sin(x: f32) -> f32 {
    let a = x.abs();
    // NaN and infinities too.
    if a.is_nan() || a > REDUCED_RANGE {
        return libm::sinf(x);
    }
    if a < TINY_ANGLE {
        return x;
    }
    let (r, octant) = reduce(a);
    let (value, negate) = match octant {
        0 => (sin_poly(r), false),
        2 => (cos_poly(r), false),
        4 => (sin_poly(r), true),
        _ => (cos_poly(r), true),
    };
    // sin is odd: the sign of x, flipped in the lower half-turn.
    if negate != (x < 0.0) { -value } else { value }
}

/// Cosine in f32 arithmetic only, as [`sin`].
///
/// ```
/// assert!((envs::bounded::cos(1.0) - 0.540_302_3).abs() < 1e-7);
/// ```
pub fn cos(x: f32) -> f32 {
    let a = x.abs();
    // NaN and infinities too.
    if a.is_nan() || a > REDUCED_RANGE {
        return libm::cosf(x);
    }
    let (r, octant) = reduce(a);
    match octant {
        0 => cos_poly(r),
        2 => -sin_poly(r),
        4 => -cos_poly(r),
        _ => sin_poly(r),
    }
}
