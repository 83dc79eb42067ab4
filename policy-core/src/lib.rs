//! The policy that runs on the microcontroller: the policy file format and the fixed-size
//! int8 inference that turns an observation into an action, with no heap, no panics and
//! identical bits on x86-64 and Cortex-M.
//!
//! A [`PixelPolicy`] is the same with convolutions in front, over a camera's bytes
//! ([`pixels`]), its feature maps in a [`PixelScratch`] whose sizes are const generics too.
//!
//! Not here: training and quantisation (the `trainer` crate's export writes policy files),
//! the plants (`envs`) and the safety filter (`safety-filter`).
//!
//! A [`Policy`] borrows the file's bytes (in flash on the MCU) and is checked completely when
//! loaded. Its capacities are const generics, `LAYERS` and `WIDTH`, and inference needs only a
//! [`Scratch`] of `6 * WIDTH` bytes, so the RAM is known before flashing. The int8 path uses
//! integer arithmetic (per-output-channel int8 weights in the kernel's packed [`layout`], int32
//! accumulators, a 64-bit requantisation with one rounding, [`quant`]) through [`kernel`],
//! which on cores with the Arm DSP extension is an SXTB16/SMLAD loop and elsewhere portable
//! Rust, the same integers either way; the last layer is dequantised and
//! goes through `libm`'s `tanhf`, whose IEEE single-precision arithmetic gives the same bits
//! on every target. So does a trunk's layer norm and tanh
//! ([`format::Activation::LayerNormTanh`]): its accumulators dequantised, normalised in f32
//! in a fixed order with `libm`'s `sqrtf`, then int8 again.
//!
//! ```
//! use policy_core::{Policy, Scratch};
//! # let bytes = policy_core::testing::tiny_policy_bytes();
//! let policy = Policy::<4, 64>::load(&bytes).unwrap();
//! let mut scratch = Scratch::new();
//! let mut action = [0.0f32; 1];
//! policy.act(&[1.0, 0.0, 0.5], &mut scratch, &mut action).unwrap();
//! assert!((-2.0..=2.0).contains(&action[0]));
//! assert!(policy.act(&[f32::NAN, 0.0, 0.5], &mut scratch, &mut action).is_err());
//! ```
#![no_std]
// One module may use `unsafe`: the DSP kernel's inline assembly (`kernel/dsp.rs`, owner's
// decision); everything else is denied it.
#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod format;
pub mod golden;
pub mod kernel;
pub mod layout;
pub mod pixels;
mod policy;
pub mod quant;
#[doc(hidden)]
pub mod testing;

pub use pixels::{PixelPolicy, PixelScratch};
pub use policy::{ActError, Buffers, LoadError, Policy, Scratch, ScratchF32};

/// `tanh` of the output layer: libm's `tanhf` (bit-exact everywhere), or with the
/// `micromath` feature `1 - 2 / (exp(2x) + 1)` over micromath's fast `exp`. Measured over
/// `[-10, 10]` (`tests/fast_math.rs`), micromath's is within 1.06e-3 of libm's (worst near
/// x = -0.35): 2.1e-3 N·m on pendulum's ±2 N·m torque. It is not bit-exact with the host.
pub fn tanh(x: f32) -> f32 {
    #[cfg(feature = "micromath")]
    {
        use micromath::F32Ext;
        1.0 - 2.0 / ((2.0 * x).exp() + 1.0)
    }
    #[cfg(not(feature = "micromath"))]
    {
        libm::tanhf(x)
    }
}
