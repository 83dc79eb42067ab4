//! The C API of the int8 policy (`policy-core`) and the control task (`controller`): what C
//! firmware (a vendor HAL, Zephyr, FreeRTOS) links to run a trained policy with no Python, no
//! heap and no guessed arena. Built as a staticlib (`libddpg_mcu.a`) for each Cortex-M target
//! and for the host; its header, `include/ddpg_mcu.h`, is generated from this file by cbindgen
//! and committed (`tests/header.rs` fails when they disagree).
//!
//! Every object lives in storage the caller declares: `DDPG_POLICY_SIZE` bytes aligned to
//! `DDPG_POLICY_ALIGN` for a state policy, `DDPG_PIXEL_POLICY_*` for a camera policy,
//! `DDPG_CONTROLLER_*` for the control task, exact for the pointer width the header is
//! compiled for. Every function returns a [`ddpg_error`]; [`ddpg_error_message`] gives its
//! one-line message. Nothing the C side can pass is undefined behaviour here when the
//! pointers it passes point at as many bytes as it says: a null pointer, a short or misaligned
//! storage, storage that was never loaded, wrong lengths and corrupted files are error codes.
//! The one promise C must keep is the lifetime: the policy and config bytes stay in place and
//! unchanged while the object built from them is used (flash, or a static buffer).
//!
//! For a core, build it with the Rust firmware's settings, as `examples/c-firmware`'s Makefile
//! does: `cargo rustc --profile mcu -p ddpg-mcu-c --lib --crate-type staticlib --target
//! <triple>` with `-C target-cpu=<core>` (`deployment::boards`). The default feature `camera`
//! adds the image policies (`ddpg_pixel_policy_*`, `DDPG_CAMERA` in the header); a state-policy
//! firmware leaves it out (`--no-default-features`) and runs the Rust firmware's code. A
//! firmware that flies one plant builds its control task for it (feature `pendulum` or
//! `cartpole-swingup`), as the Rust firmware links its deployment's plant.
//!
//! Not here: the policy file format and the inference (`policy-core`), the control task
//! (`controller`), the deployment config (`deployment`): this crate only carries them across.
//!
//! ```c
//! static _Alignas(DDPG_POLICY_ALIGN) uint8_t storage[DDPG_POLICY_SIZE];
//! ddpg_error e = ddpg_policy_load(storage, sizeof storage, policy_bytes, policy_len);
//! if (e != DDPG_OK) { puts(ddpg_error_message(e)); return; }
//! float obs[3] = {1.0f, 0.0f, 0.5f}, torque[1];
//! e = ddpg_policy_act(storage, obs, 3, torque, 1);
//! ```
//!
//! The same calls from Rust (the C side's view, through the `extern "C"` functions):
//!
//! ```
//! use ddpg_mcu::*;
//! # let bytes = policy_core::testing::tiny_policy_bytes();
//! #[repr(C, align(16))]
//! struct Storage([u8; DDPG_POLICY_SIZE]);
//! let mut storage = Storage([0; DDPG_POLICY_SIZE]);
//! let s = storage.0.as_mut_ptr().cast();
//! let e = unsafe { ddpg_policy_load(s, DDPG_POLICY_SIZE, bytes.as_ptr(), bytes.len()) };
//! assert_eq!(e, ddpg_error::DDPG_OK);
//! let (obs, mut action) = ([1.0f32, 0.0, 0.5], [0.0f32; 1]);
//! let e = unsafe { ddpg_policy_act(s, obs.as_ptr(), 3, action.as_mut_ptr(), 1) };
//! assert_eq!(e, ddpg_error::DDPG_OK);
//! assert!((-2.0..=2.0).contains(&action[0]));
//! // Too little storage is an error code, not a crash.
//! let e = unsafe { ddpg_policy_load(s, 16, bytes.as_ptr(), bytes.len()) };
//! assert_eq!(e, ddpg_error::DDPG_ERR_STORAGE_TOO_SMALL);
//! ```
#![no_std]
#![warn(missing_docs)]
// C's names, as the header spells them.
#![allow(non_camel_case_types)]

#[cfg(not(target_os = "none"))]
extern crate std;

#[cfg(feature = "camera")]
mod camera;
mod error;
mod link;
mod slot;

#[cfg(feature = "camera")]
pub use camera::*;
use error::answer;
pub use error::{ddpg_error, ddpg_error_message};
pub use link::*;

use controller::{BootError, Controller};
use core::ffi::c_void;
use deployment::mcu;
use policy_core::golden::{GoldenError, GoldenVectors};
use policy_core::{Policy, Scratch};
use slot::{Slot, bytes, bytes_mut, slot_at, write_slot};

type StatePolicy = (
    Policy<'static, { mcu::LAYERS }, { mcu::WIDTH }>,
    Scratch<{ mcu::WIDTH }>,
);
/// The plant models the control task boots with: every `envs` plant, or with a plant feature
/// the one plant the firmware flies, as the Rust firmware links the one its deployment config
/// names. Its dimensions are then known to the compiler: on the M4F the pendulum's tick takes
/// 0.7% fewer instructions than through the any-plant model, and the C firmware 12 KB less
/// flash (2026-12-22).
#[cfg(not(any(feature = "pendulum", feature = "cartpole-swingup")))]
type PlantModel = envs::AnyEnv;
#[cfg(all(feature = "pendulum", not(feature = "cartpole-swingup")))]
type PlantModel = envs::Episode<envs::pendulum::Pendulum>;
#[cfg(all(feature = "cartpole-swingup", not(feature = "pendulum")))]
type PlantModel = envs::Episode<envs::cartpole_swingup::CartpoleSwingup>;
#[cfg(all(feature = "pendulum", feature = "cartpole-swingup"))]
compile_error!(
    "enable at most one plant feature (pendulum, cartpole-swingup): none runs every plant"
);

type ControlTask =
    Option<Controller<'static, { mcu::LAYERS }, { mcu::WIDTH }, { mcu::QUEUE }, PlantModel>>;

/// Bytes of storage for a state policy ([`ddpg_policy_load`]) on a 32-bit target.
#[cfg(target_pointer_width = "32")]
pub const DDPG_POLICY_SIZE: usize = 1024;
/// Bytes of storage for a state policy ([`ddpg_policy_load`]) on a 64-bit target.
#[cfg(target_pointer_width = "64")]
pub const DDPG_POLICY_SIZE: usize = 1536;
/// Alignment of a state policy's storage, bytes.
pub const DDPG_POLICY_ALIGN: usize = 16;

/// Bytes of storage for the control task ([`ddpg_controller_boot`]) on a 32-bit target (a
/// library built for one plant needs at most this).
#[cfg(target_pointer_width = "32")]
pub const DDPG_CONTROLLER_SIZE: usize = 2624;
/// Bytes of storage for the control task ([`ddpg_controller_boot`]) on a 64-bit target (a
/// library built for one plant needs at most this).
#[cfg(target_pointer_width = "64")]
pub const DDPG_CONTROLLER_SIZE: usize = 3200;
/// Alignment of the control task's storage, bytes.
pub const DDPG_CONTROLLER_ALIGN: usize = 16;

// The header's sizes are the types' own, on every target this crate is built for.
const _: () = {
    assert!(DDPG_POLICY_SIZE == core::mem::size_of::<Slot<StatePolicy>>());
    assert!(DDPG_POLICY_ALIGN == core::mem::align_of::<Slot<StatePolicy>>());
    if cfg!(any(feature = "pendulum", feature = "cartpole-swingup")) {
        assert!(DDPG_CONTROLLER_SIZE >= core::mem::size_of::<Slot<ControlTask>>());
    } else {
        assert!(DDPG_CONTROLLER_SIZE == core::mem::size_of::<Slot<ControlTask>>());
    }
    assert!(DDPG_CONTROLLER_ALIGN == core::mem::align_of::<Slot<ControlTask>>());
};

/// The tick's status flags ([`ddpg_tick::status`]), the control task's `Status` bits: no
/// sample arrived this tick.
pub const DDPG_TICK_SAMPLE_MISSING: u16 = 1 << 0;
/// A channel was rejected: non-finite, outside its range, or implausible.
pub const DDPG_TICK_CHANNEL_REJECTED: u16 = 1 << 1;
/// Some channels of the estimate acted on were predicted, not measured.
pub const DDPG_TICK_PREDICTED: u16 = 1 << 2;
/// No usable estimate: the safe action was applied.
pub const DDPG_TICK_NO_ESTIMATE: u16 = 1 << 3;
/// The policy refused the observation: the safe action was applied.
pub const DDPG_TICK_POLICY_REFUSED: u16 = 1 << 4;
/// The filter could not compute a safe action: the safe action was applied.
pub const DDPG_TICK_FILTER_FAILED: u16 = 1 << 5;
/// The safety filter changed the policy's (range- and slew-limited) action.
pub const DDPG_TICK_INTERVENED: u16 = 1 << 6;
/// The hard filter problem was infeasible; the slack was used.
pub const DDPG_TICK_INFEASIBLE: u16 = 1 << 7;

const _: () = {
    use controller::Status;
    assert!(DDPG_TICK_SAMPLE_MISSING == Status::SAMPLE_MISSING);
    assert!(DDPG_TICK_CHANNEL_REJECTED == Status::CHANNEL_REJECTED);
    assert!(DDPG_TICK_PREDICTED == Status::PREDICTED);
    assert!(DDPG_TICK_NO_ESTIMATE == Status::NO_ESTIMATE);
    assert!(DDPG_TICK_POLICY_REFUSED == Status::POLICY_REFUSED);
    assert!(DDPG_TICK_FILTER_FAILED == Status::FILTER_FAILED);
    assert!(DDPG_TICK_INTERVENED == Status::INTERVENED);
    assert!(DDPG_TICK_INFEASIBLE == Status::INFEASIBLE);
};

/// One tick of the control task ([`ddpg_controller_tick`]).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ddpg_tick {
    /// The command for the actuator, within `bounds`.
    pub command: f64,
    /// The policy's action before the filter (NaN when the policy did not run).
    pub policy_action: f64,
    /// The actuator's reachable range this tick: its limits narrowed by its slew.
    pub bounds: [f64; 2],
    /// How far inside the exact barrier constraints the filter's answer may sit.
    pub margin: f64,
    /// What happened: `DDPG_TICK_*` flags.
    pub status: u16,
}

/// Checks a policy file completely (magic, version, CRC, shapes, this build's capacities)
/// without loading it: [`ddpg_error::DDPG_OK`] if [`ddpg_policy_load`] (a state policy) or
/// [`ddpg_pixel_policy_load`] (a camera policy) would accept it.
///
/// # Safety
/// `policy` points at `policy_len` readable bytes (or is null).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ddpg_policy_check(policy: *const u8, policy_len: usize) -> ddpg_error {
    // SAFETY: the caller's contract.
    let policy = match unsafe { bytes(policy, policy_len) } {
        Ok(b) => b,
        Err(e) => return e,
    };
    match Policy::<{ mcu::LAYERS }, { mcu::WIDTH }>::load(policy) {
        Ok(_) => ddpg_error::DDPG_OK,
        #[cfg(feature = "camera")]
        Err(policy_core::LoadError::Images) => match camera::Camera::load(policy) {
            Ok(_) => ddpg_error::DDPG_OK,
            Err(e) => e.into(),
        },
        Err(e) => e.into(),
    }
}

/// Loads a state policy into `storage` (`DDPG_POLICY_SIZE` bytes aligned to
/// `DDPG_POLICY_ALIGN`) after checking it completely. On an error the storage holds no policy.
///
/// # Safety
/// `storage` points at `storage_len` writable bytes and `policy` at `policy_len` readable
/// bytes (or either is null). The policy's bytes stay in place and unchanged while the
/// storage is used.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ddpg_policy_load(
    storage: *mut c_void,
    storage_len: usize,
    policy: *const u8,
    policy_len: usize,
) -> ddpg_error {
    // SAFETY: the caller's contract.
    unsafe {
        write_slot::<StatePolicy>(storage, storage_len, |slot| {
            let policy = bytes(policy, policy_len)?;
            let loaded = Policy::load(policy)?;
            slot.write((loaded, Scratch::new()));
            Ok(())
        })
    }
}

/// The observation and action sizes of the policy in `storage`, into `obs_dim` and `act_dim`.
///
/// # Safety
/// `storage` was passed to [`ddpg_policy_load`] (or is anything the caller owns: it is
/// checked); `obs_dim` and `act_dim` point at writable `size_t`s (or are null).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ddpg_policy_dims(
    storage: *mut c_void,
    obs_dim: *mut usize,
    act_dim: *mut usize,
) -> ddpg_error {
    // SAFETY: the caller's contract.
    unsafe {
        let (policy, _) = match slot_at::<StatePolicy>(storage) {
            Ok(s) => s,
            Err(e) => return e,
        };
        let h = policy.header();
        slot::write_dims(obs_dim, act_dim, h.obs_dim.into(), h.act_dim.into())
    }
}

/// One action of the state policy in `storage`, through its int8 path: `obs` holds the
/// policy's `obs_dim` finite values, `action` receives its `act_dim` values (within the
/// action bounds), bit-identical to the host's and every core's.
///
/// # Safety
/// `storage` as for [`ddpg_policy_dims`]; `obs` points at `obs_len` readable floats and
/// `action` at `action_len` writable floats (or either is null).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ddpg_policy_act(
    storage: *mut c_void,
    obs: *const f32,
    obs_len: usize,
    action: *mut f32,
    action_len: usize,
) -> ddpg_error {
    // SAFETY: the caller's contract.
    unsafe {
        answer(|| {
            let (policy, scratch) = slot_at::<StatePolicy>(storage)?;
            let obs = bytes(obs, obs_len)?;
            let action = bytes_mut(action, action_len)?;
            Ok(policy.act(obs, scratch, action)?)
        })
    }
}

/// Boots the control task into `storage` (`DDPG_CONTROLLER_SIZE` bytes aligned to
/// `DDPG_CONTROLLER_ALIGN`) from a policy file and a deployment config (`firmware-sim
/// bundle` writes both), checking each completely and that they belong together, then resets
/// it. On an error the storage holds no controller.
///
/// # Safety
/// `storage` points at `storage_len` writable bytes, `policy` at `policy_len` and `config`
/// at `config_len` readable bytes (or any is null). The policy's bytes stay in place and
/// unchanged while the controller is used; the config is copied.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ddpg_controller_boot(
    storage: *mut c_void,
    storage_len: usize,
    policy: *const u8,
    policy_len: usize,
    config: *const u8,
    config_len: usize,
) -> ddpg_error {
    // SAFETY: the caller's contract; the controller is built in place (the micro:bit's stack
    // cannot hold its moves).
    unsafe {
        write_slot::<ControlTask>(storage, storage_len, |slot| {
            let policy = bytes(policy, policy_len)?;
            let config = bytes(config, config_len)?;
            let slot = slot.write(None);
            Controller::boot_into(slot, policy, config).map_err(ddpg_error::from)?;
            if slot.is_some() {
                Ok(())
            } else {
                Err(BootError::Dimensions.into())
            }
        })
    }
}

/// A new episode: the estimator forgets its history and the last command is the safe action.
///
/// # Safety
/// `storage` was passed to [`ddpg_controller_boot`] (or is anything the caller owns: it is
/// checked).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ddpg_controller_reset(storage: *mut c_void) -> ddpg_error {
    // SAFETY: the caller's contract.
    match unsafe { slot_at::<ControlTask>(storage) } {
        Ok(Some(c)) => {
            c.reset();
            ddpg_error::DDPG_OK
        }
        Ok(None) => ddpg_error::DDPG_ERR_NOT_LOADED,
        Err(e) => e,
    }
}

/// One tick: `sample` is the newest sensor sample in the plant's state order (`sample_len`
/// values; null when none arrived this tick; a NaN value is a missing channel). Writes the
/// command and what happened into `tick`. A sample of another length is refused and the
/// tick not taken.
///
/// # Safety
/// `storage` as for [`ddpg_controller_reset`]; `sample` points at `sample_len` readable
/// doubles (or is null), `tick` at a writable [`ddpg_tick`] (or is null).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ddpg_controller_tick(
    storage: *mut c_void,
    sample: *const f64,
    sample_len: usize,
    tick: *mut ddpg_tick,
) -> ddpg_error {
    // SAFETY: the caller's contract.
    unsafe {
        let c = match slot_at::<ControlTask>(storage) {
            Ok(Some(c)) => c,
            Ok(None) => return ddpg_error::DDPG_ERR_NOT_LOADED,
            Err(e) => return e,
        };
        let Some(out) = tick.as_mut() else {
            return ddpg_error::DDPG_ERR_NULL_POINTER;
        };
        let sample = if sample.is_null() {
            None
        } else {
            let s = match bytes(sample, sample_len) {
                Ok(s) => s,
                Err(e) => return e,
            };
            if s.len() != envs::Env::spec(c.model()).state_dim {
                return ddpg_error::DDPG_ERR_SAMPLE_LENGTH;
            }
            Some(s)
        };
        let t = c.tick(sample);
        *out = ddpg_tick {
            command: t.command,
            policy_action: t.policy_action,
            bounds: t.bounds,
            margin: t.margin,
            status: t.status.0,
        };
        ddpg_error::DDPG_OK
    }
}

/// The number of records in a golden-vector file (the export's `.golden`: observations or
/// images with the int8 path's exact action bits) and their sizes: `obs_dim` observation
/// values (or image bytes) and `act_dim` action values each. Checks the whole file (CRC).
///
/// # Safety
/// `golden` points at `golden_len` readable bytes; `count`, `obs_dim` and `act_dim` at
/// writable `size_t`s (or any is null).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ddpg_golden_info(
    golden: *const u8,
    golden_len: usize,
    count: *mut usize,
    obs_dim: *mut usize,
    act_dim: *mut usize,
) -> ddpg_error {
    // SAFETY: the caller's contract.
    unsafe {
        let g = match golden_at(golden, golden_len) {
            Ok(g) => g,
            Err(e) => return e,
        };
        let Some(count) = count.as_mut() else {
            return ddpg_error::DDPG_ERR_NULL_POINTER;
        };
        *count = g.len();
        slot::write_dims(obs_dim, act_dim, g.obs_dim(), g.act_dim())
    }
}

/// Record `index` of a state policy's golden-vector file: its observation into `obs`
/// (`obs_len` = the file's `obs_dim`) and the expected action bits into `action_bits`
/// (`act_len` = its `act_dim`).
///
/// # Safety
/// `golden` as for [`ddpg_golden_info`]; `obs` points at `obs_len` writable floats and
/// `action_bits` at `act_len` writable `uint32_t`s (or either is null).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ddpg_golden_record(
    golden: *const u8,
    golden_len: usize,
    index: usize,
    obs: *mut f32,
    obs_len: usize,
    action_bits: *mut u32,
    act_len: usize,
) -> ddpg_error {
    // SAFETY: the caller's contract.
    unsafe {
        answer(|| {
            let g = golden_at(golden, golden_len)?;
            let obs = bytes_mut(obs, obs_len)?;
            let bits = bytes_mut(action_bits, act_len)?;
            Ok(g.get(index, obs, bits)?)
        })
    }
}

/// Record `index` of a camera policy's golden-vector file: `image` is set to its image's
/// `obs_dim` bytes, in place in the file, and the expected action bits go into
/// `action_bits` (`act_len` = its `act_dim`).
///
/// # Safety
/// `golden` as for [`ddpg_golden_info`]; `image` points at a writable pointer and
/// `action_bits` at `act_len` writable `uint32_t`s (or either is null).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ddpg_golden_image(
    golden: *const u8,
    golden_len: usize,
    index: usize,
    image: *mut *const u8,
    action_bits: *mut u32,
    act_len: usize,
) -> ddpg_error {
    // SAFETY: the caller's contract.
    unsafe {
        answer(|| {
            let g = golden_at(golden, golden_len)?;
            let out = image.as_mut().ok_or(ddpg_error::DDPG_ERR_NULL_POINTER)?;
            let bits = bytes_mut(action_bits, act_len)?;
            *out = g.image(index, bits)?.as_ptr();
            Ok(())
        })
    }
}

/// The golden-vector file at `golden`, parsed and checked.
///
/// # Safety
/// `golden` points at `len` readable bytes that outlive the returned view (or is null).
unsafe fn golden_at(golden: *const u8, len: usize) -> Result<GoldenVectors<'static>, ddpg_error> {
    // SAFETY: the caller's contract.
    let g = unsafe { bytes(golden, len)? };
    GoldenVectors::parse(g).map_err(|e: GoldenError| e.into())
}

#[cfg(target_os = "none")]
#[panic_handler]
fn panic(_: &core::panic::PanicInfo) -> ! {
    // Unreachable: no function here panics on any input (the crates below are fuzzed and
    // property-tested for it). Should one ever, the core stops here, where a debugger sees it.
    loop {
        core::hint::spin_loop();
    }
}
