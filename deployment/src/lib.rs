//! The facts of a deployment, in one `no_std` place: the deployment config (the controller's
//! part of a scenario as data, written by `firmware-sim bundle`, embedded in the firmware
//! next to the policy file) and its one validation, the capacities the control task is built
//! with ([`mcu`]), the boards a deployment can fly on ([`boards`]: core, clock, flash, RAM,
//! FPU) and the measured cost model of a tick on each ([`cost`]).
//!
//! `#![no_std]`, no heap, `forbid(unsafe_code)`: the firmware's build script, the control
//! task, firmware-sim and the trainer read the same definitions.
//!
//! Not here: the control task itself (`controller`), the scenario's TOML and the world around
//! the firmware (`firmware-sim`), the measured figures (`firmware/timing.toml`,
//! `firmware/budgets.toml`).
//!
//! The config's layout:
//!
//! ```text
//! "DCFG"  u16 version (LE)  postcard(Deployment)  u32 CRC-32 (LE) over every byte before it
//! ```
//!
//! ```
//! use deployment::{decode, encode};
//! let config = deployment::testing::pendulum_deployment();
//! let mut buf = [0u8; 1024];
//! let n = encode(&config, &mut buf).unwrap();
//! assert_eq!(decode(&buf[..n]).unwrap(), config);
//! buf[n / 2] ^= 1;
//! assert!(decode(&buf[..n]).is_err());
//! // Where it can fly: the board table.
//! assert!(deployment::boards::find("microbit").is_some());
//! ```
#![no_std]
#![forbid(unsafe_code)]
#![warn(missing_docs)]

pub mod boards;
mod config;
pub mod cost;
#[doc(hidden)]
pub mod testing;

pub use config::*;

/// The capacities the firmware is built with, and `firmware-sim` runs the same controller at.
///
/// ```
/// // A 64-64 actor fits; the scratch is 2 x 64 bytes.
/// assert_eq!((deployment::mcu::LAYERS, deployment::mcu::WIDTH), (4, 64));
/// ```
pub mod mcu {
    /// Layers of the policy.
    pub const LAYERS: usize = 4;
    /// Widest layer (and observation) of the policy.
    pub const WIDTH: usize = 64;
    /// Command history: the most sensor latency, in ticks, plus one.
    pub const QUEUE: usize = 16;

    /// Layers of a camera policy: the `drq` preset's actor exactly (1568-50 trunk, 50-200,
    /// 200-200, 200-1); the `pixels` preset's, one layer fewer, fits too.
    pub const PIXEL_LAYERS: usize = 4;
    /// Widest layer of a camera policy: the 7x7x32 features of the paper's encoder.
    pub const PIXEL_WIDTH: usize = 7 * 7 * 32;
    /// Feature-map bytes of a camera policy: the encoder's 31x31x32 and 15x15x32 maps.
    pub const PIXEL_MAPS: usize = 31 * 31 * 32 + 15 * 15 * 32;
    /// Patch values of a camera policy's widest convolution: 3x3 over 32 channels.
    pub const PIXEL_PATCH: usize = 3 * 3 * 32;
}
