//! Where a plant's transcendental functions come from, for the plants that reproduce a
//! Python reference's arithmetic (pendulum, mountain car).
//!
//! NumPy and Python's `math` call the C library, whose results differ from `libm`'s in the
//! last bit for some arguments: `sin` for about 3% of them (glibc 2.36 against libm 0.2.16,
//! 10^7 uniform draws on [-10, 10]), and NumPy's scalar `x**2` is the C library's
//! `pow(x, 2)`, which differs from `x * x` for about 0.09%. So an environment that must give
//! Gymnasium's bits on this machine uses [`Math::Host`], and one that must give the same
//! bits on the host and the MCU uses [`Math::Portable`].
//!
//! ```
//! use envs::math::Math;
//! assert_eq!(Math::Portable.sin(0.0), 0.0);
//! assert_eq!(Math::Portable.square(3.0), 9.0);
//! assert_eq!(Math::default(), Math::Portable);
//! ```

/// A source of `sin`, `cos` and NumPy's scalar `x**2`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum Math {
    /// `libm`, and `x * x` for a square: the same bits on every target, the Cortex-M ones
    /// included.
    #[default]
    Portable,
    /// The host's C library, as NumPy and Python's `math` call it: Gymnasium's own bits on
    /// this machine (the `std` feature).
    #[cfg(feature = "std")]
    Host,
}

impl Math {
    /// `sin(x)`.
    ///
    /// ```
    /// assert_eq!(envs::math::Math::Portable.sin(1.0), libm::sin(1.0));
    /// ```
    pub fn sin(self, x: f64) -> f64 {
        match self {
            Math::Portable => libm::sin(x),
            #[cfg(feature = "std")]
            Math::Host => std::primitive::f64::sin(x),
        }
    }

    /// `cos(x)`.
    ///
    /// ```
    /// assert_eq!(envs::math::Math::Portable.cos(0.0), 1.0);
    /// ```
    pub fn cos(self, x: f64) -> f64 {
        match self {
            Math::Portable => libm::cos(x),
            #[cfg(feature = "std")]
            Math::Host => std::primitive::f64::cos(x),
        }
    }

    /// A float64 `x**2` as NumPy's scalar power computes it.
    ///
    /// ```
    /// assert_eq!(envs::math::Math::Portable.square(-1.5), 2.25);
    /// ```
    pub fn square(self, x: f64) -> f64 {
        match self {
            Math::Portable => x * x,
            // `black_box`: LLVM rewrites `pow(x, 2.0)` as `x * x`, which is not the C
            // library's `pow`.
            #[cfg(feature = "std")]
            Math::Host => x.powf(core::hint::black_box(2.0)),
        }
    }

    /// A float32 `x**2` as NumPy's scalar power computes it.
    ///
    /// ```
    /// assert_eq!(envs::math::Math::Portable.square_f32(0.5), 0.25);
    /// ```
    pub fn square_f32(self, x: f32) -> f32 {
        match self {
            Math::Portable => x * x,
            #[cfg(feature = "std")]
            Math::Host => x.powf(core::hint::black_box(2.0)),
        }
    }
}
