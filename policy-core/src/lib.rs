//! The policy that runs on the microcontroller: the postcard policy file format and the
//! fixed-size int8 inference that turns an observation into an action, with no heap, no
//! panics and identical bits on x86-64 and Cortex-M.
//!
//! Not here: training, export and quantisation (the `trainer` crate writes policy files),
//! the plant models (`envs`) and the safety filter (`firmware-sim`).
//!
//! The format and kernels arrive with the policy-core issue; until then this crate only fixes
//! its place in the workspace and proves that it builds for `thumbv7em-none-eabihf`.
#![no_std]
#![forbid(unsafe_code)]
