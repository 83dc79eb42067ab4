//! The arithmetic a control-affine model is written in, so that one definition of a plant's
//! dynamics serves the f64 model, the plain f32 one (the controller's prediction on an MCU's
//! single-precision FPU) and the error-bounded f32 one ([`crate::bounded`]).
//!
//! ```
//! use envs::real::Real;
//! fn swing<R: Real>(theta: R) -> R {
//!     R::constant(15.0) * theta.sin()
//! }
//! assert_eq!(swing(0.5f64), 15.0 * libm::sin(0.5));
//! ```

use core::ops::{Add, Div, Mul, Neg, Sub};

/// A number type the models compute in.
pub trait Real:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
{
    /// A model constant (given in f64).
    fn constant(c: f64) -> Self;
    /// Sine.
    fn sin(self) -> Self;
    /// Cosine.
    fn cos(self) -> Self;
}

impl Real for f64 {
    fn constant(c: f64) -> Self {
        c
    }
    fn sin(self) -> Self {
        libm::sin(self)
    }
    fn cos(self) -> Self {
        libm::cos(self)
    }
}

/// Plain single precision, with the f32-only sine and cosine of [`crate::bounded`] (libm's
/// `sinf` evaluates in f64, which an f32-only FPU runs in software).
///
/// ```
/// use envs::real::Real;
/// assert_eq!(<f32 as Real>::constant(0.1), 0.1f32);
/// assert_eq!(Real::sin(0.5f32), envs::bounded::sin(0.5));
/// ```
impl Real for f32 {
    fn constant(c: f64) -> Self {
        c as f32
    }
    fn sin(self) -> Self {
        crate::bounded::sin(self)
    }
    fn cos(self) -> Self {
        crate::bounded::cos(self)
    }
}

/// `x` limited to `[low, high]`, as `f64::clamp` for `low <= high`, but without its assertion:
/// for `low > high` it gives `low`, and NaN stays NaN. The control task clamps to bounds it
/// computes, and core's `clamp` panics with a message that formats both as f64, which links
/// 24 KB of float formatting into the firmware (on the Cortex-M4F, 127.6 KB of flash with it
/// against 103.7 KB without).
///
/// ```
/// use envs::real::clamp;
/// assert_eq!(clamp(3.0, -2.0, 2.0), 2.0);
/// assert_eq!(clamp(-0.5, -2.0, 2.0), -0.5);
/// assert!(clamp(f64::NAN, -2.0, 2.0).is_nan());
/// ```
pub fn clamp<T: PartialOrd>(x: T, low: T, high: T) -> T {
    if x < low {
        low
    } else if x > high {
        high
    } else {
        x
    }
}
