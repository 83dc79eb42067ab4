//! The safety filter that runs on the microcontroller: control barrier functions (CBFs) over
//! an [`envs`] plant's control-affine model `x_dot = f(x) + g(x) u`, and a closed-form filter
//! for plants with one input. `#![no_std]`, no heap, bounded loops, no panics.
//!
//! Each [`Barrier`] is a function `h(x)` whose safe set is `h >= 0`: linear, `h = c·x + d`, for
//! rates and (through their rates) positions, or the energy form of a swinging body's rate cap. The filter keeps
//! the action closest to the policy's that satisfies, for every barrier,
//! `Lf h(x) + Lg h(x) u >= -alpha h(x)` (the continuous-time CBF condition with a linear
//! class-K function, as in safe-control-gym), and the input bounds. With one input each
//! condition is a half-line `a u >= b`, so the hard problem is a clamp to an interval. When the
//! interval is empty, a slack `s >= 0` relaxes every condition to `a u + s >= b` at a cost of
//! `slack_weight * s^2`, and the filter says so ([`Filtered::feasible`] is false).
//!
//! Not here: the clarabel QP form of the same filter (`firmware-sim`, std), the plants
//! (`envs`), the policy (`policy-core`).
//!
//! ```
//! use envs::pendulum::Pendulum;
//! use safety_filter::{BarrierFilter, LinearBarrier};
//! // Pendulum state (theta, omega): keep |omega| <= 6 rad/s.
//! let filter = BarrierFilter::new(
//!     &[LinearBarrier::upper(1, 6.0, 2), LinearBarrier::lower(1, -6.0, 2)],
//!     2,
//!     5.0,
//!     [-2.0, 2.0],
//! )
//! .unwrap();
//! let plant = Pendulum::default();
//! // Spinning at 5.9 rad/s, at the bottom: a full +2 N·m push would break the bound.
//! let out = filter.filter(&plant, &[core::f64::consts::PI, 5.9], 2.0).unwrap();
//! assert!(out.feasible && out.u < 2.0);
//! ```
#![no_std]
#![forbid(unsafe_code)]
#![warn(missing_docs)]

mod barrier;
mod filter;

pub use barrier::{Barrier, Constraint, LinearBarrier, MAX_BARRIERS};
pub use filter::{BarrierFilter, FilterError, Filtered, solve};
