//! The arithmetic a control-affine model is written in, so that one definition of a plant's
//! dynamics serves the f64 model and the error-bounded f32 one ([`crate::bounded`]).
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
