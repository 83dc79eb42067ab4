//! The processor-in-the-loop link from C: `controller::link`'s frames (postcard, COBS-framed)
//! decoded and encoded for a C firmware, so that it speaks to `firmware-sim run --target
//! qemu:<machine>` exactly as the Rust `pil` firmware does. The C side moves the bytes and
//! times the tick; the frames' layout stays defined once, in `controller::link`.
//!
//! ```
//! use ddpg_mcu::*;
//! let mut out = [0u8; DDPG_LINK_MAX_TICK_FRAME];
//! let mut n = 0;
//! let e = unsafe { ddpg_link_reset(out.as_mut_ptr(), out.len(), &mut n) };
//! assert_eq!(e, ddpg_error::DDPG_OK);
//! assert_eq!(out[n - 1], 0); // the COBS delimiter
//! ```

use crate::ddpg_tick;
use crate::error::ddpg_error;
use crate::slot::bytes_mut;
use controller::link::{self, HostFrame, LinkError, MAX_ERROR, TargetFrame};
use core::ffi::c_int;

/// The longest tick frame either way, bytes, its delimiter included: a C firmware's receive
/// buffer for ticks.
pub const DDPG_LINK_MAX_TICK_FRAME: usize = 128;
/// The most sensor channels a tick's sample carries.
pub const DDPG_LINK_MAX_SAMPLE: usize = 6;

const _: () = {
    assert!(DDPG_LINK_MAX_TICK_FRAME == link::MAX_TICK_FRAME);
    assert!(DDPG_LINK_MAX_SAMPLE == envs::MAX_STATE_DIM);
};

/// Which frame the host sent.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ddpg_host_kind {
    /// Boot the control task from `policy` and `config`.
    DDPG_HOST_BOOT = 0,
    /// A new episode.
    DDPG_HOST_RESET = 1,
    /// One tick, with `sample` (or none, when `has_sample` is 0).
    DDPG_HOST_TICK = 2,
}

/// A decoded host frame ([`ddpg_link_decode`]).
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct ddpg_host_frame {
    /// Which frame.
    pub kind: ddpg_host_kind,
    /// Boot: the policy file's bytes, in place in the decoded buffer.
    pub policy: *const u8,
    /// Boot: the policy file's length.
    pub policy_len: usize,
    /// Boot: the deployment config's bytes, in place in the decoded buffer (after the policy).
    pub config: *const u8,
    /// Boot: the deployment config's length.
    pub config_len: usize,
    /// Tick: 1 if a sample arrived, 0 if none did.
    pub has_sample: u8,
    /// Tick: the sample's channels in state order (NaN: a missing channel).
    pub sample: [f64; DDPG_LINK_MAX_SAMPLE],
    /// Tick: how many of `sample` are set.
    pub sample_len: usize,
}

/// Why a frame from the host was refused, for [`ddpg_link_bad_frame`].
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ddpg_link_refusal {
    /// It did not decode.
    DDPG_LINK_MALFORMED = 0,
    /// It was longer than the receive buffer.
    DDPG_LINK_TOO_LONG = 1,
    /// It came out of order (a tick before boot, a second boot).
    DDPG_LINK_OUT_OF_ORDER = 2,
}

/// Decodes one frame from the host (COBS, with or without its zero delimiter) in place in
/// `frame` into `out`. A boot frame's `policy` and `config` then point into `frame`.
///
/// # Safety
/// `frame` points at `len` writable bytes that outlive the use of `out`'s pointers, `out` at
/// a writable [`ddpg_host_frame`] (or either is null).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ddpg_link_decode(
    frame: *mut u8,
    len: usize,
    out: *mut ddpg_host_frame,
) -> ddpg_error {
    // SAFETY: the caller's contract.
    let (frame, out) = match unsafe { (bytes_mut(frame, len), out.as_mut()) } {
        (Ok(f), Some(o)) => (f, o),
        (Err(e), _) => return e,
        (_, None) => return ddpg_error::DDPG_ERR_NULL_POINTER,
    };
    let mut decoded = ddpg_host_frame {
        kind: ddpg_host_kind::DDPG_HOST_RESET,
        policy: core::ptr::null(),
        policy_len: 0,
        config: core::ptr::null(),
        config_len: 0,
        has_sample: 0,
        sample: [0.0; DDPG_LINK_MAX_SAMPLE],
        sample_len: 0,
    };
    match link::decode::<HostFrame>(frame) {
        Ok(HostFrame::Boot { policy, config }) => {
            decoded.kind = ddpg_host_kind::DDPG_HOST_BOOT;
            (decoded.policy, decoded.policy_len) = (policy.as_ptr(), policy.len());
            (decoded.config, decoded.config_len) = (config.as_ptr(), config.len());
        }
        Ok(HostFrame::Reset) => {}
        Ok(HostFrame::Tick { sample }) => {
            decoded.kind = ddpg_host_kind::DDPG_HOST_TICK;
            if let Some(s) = sample {
                decoded.has_sample = 1;
                decoded.sample_len = s.len();
                decoded.sample[..s.len()].copy_from_slice(&s);
            }
        }
        Err(_) => return ddpg_error::DDPG_ERR_LINK_MALFORMED,
    }
    *out = decoded;
    ddpg_error::DDPG_OK
}

/// Encodes `frame` into `out` (`cap` bytes), its length into `written`.
///
/// # Safety
/// `out` points at `cap` writable bytes and `written` at a writable `size_t` (or are null).
unsafe fn send(frame: &TargetFrame, out: *mut u8, cap: usize, written: *mut usize) -> ddpg_error {
    // SAFETY: the caller's contract.
    let out = match unsafe { bytes_mut(out, cap) } {
        Ok(o) => o,
        Err(e) => return e,
    };
    // SAFETY: the caller's contract.
    let Some(written) = (unsafe { written.as_mut() }) else {
        return ddpg_error::DDPG_ERR_NULL_POINTER;
    };
    match link::encode(frame, out) {
        Ok(n) => {
            *written = n;
            ddpg_error::DDPG_OK
        }
        Err(_) => ddpg_error::DDPG_ERR_BUFFER_TOO_SMALL,
    }
}

/// The target's first frame: it listens, and its SysTick calibration (`instructions` of a
/// counted loop took `ticks`).
///
/// # Safety
/// `out` points at `cap` writable bytes and `written` at a writable `size_t` (or are null).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ddpg_link_ready(
    instructions: u32,
    ticks: u32,
    out: *mut u8,
    cap: usize,
    written: *mut usize,
) -> ddpg_error {
    let frame = TargetFrame::Ready {
        calibration_instructions: instructions,
        calibration_ticks: ticks,
    };
    // SAFETY: the caller's contract.
    unsafe { send(&frame, out, cap, written) }
}

/// The boot's outcome: `error` is what [`ddpg_controller_boot`](crate::ddpg_controller_boot)
/// returned (its message goes to the host when it is not `DDPG_OK`).
///
/// # Safety
/// As for [`ddpg_link_ready`].
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ddpg_link_booted(
    error: c_int,
    out: *mut u8,
    cap: usize,
    written: *mut usize,
) -> ddpg_error {
    let text = (error != ddpg_error::DDPG_OK as c_int).then(|| {
        // SAFETY: ddpg_error_message returns a NUL-terminated static string.
        let m = unsafe { core::ffi::CStr::from_ptr(crate::ddpg_error_message(error)) };
        let mut s = heapless::String::<MAX_ERROR>::new();
        let _ = s.push_str(m.to_str().unwrap_or("boot refused"));
        s
    });
    // SAFETY: the caller's contract.
    unsafe { send(&TargetFrame::Booted { error: text }, out, cap, written) }
}

/// The answer to a reset.
///
/// # Safety
/// As for [`ddpg_link_ready`].
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ddpg_link_reset(
    out: *mut u8,
    cap: usize,
    written: *mut usize,
) -> ddpg_error {
    // SAFETY: the caller's contract.
    unsafe { send(&TargetFrame::Reset, out, cap, written) }
}

/// The answer to a tick: what [`ddpg_controller_tick`](crate::ddpg_controller_tick) wrote,
/// and the SysTick ticks the call took.
///
/// # Safety
/// `tick` points at a readable [`ddpg_tick`] (or is null); the rest as for
/// [`ddpg_link_ready`].
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ddpg_link_tick(
    tick: *const ddpg_tick,
    ticks: u32,
    out: *mut u8,
    cap: usize,
    written: *mut usize,
) -> ddpg_error {
    // SAFETY: the caller's contract.
    let Some(t) = (unsafe { tick.as_ref() }) else {
        return ddpg_error::DDPG_ERR_NULL_POINTER;
    };
    let frame = TargetFrame::Tick {
        command: t.command,
        policy_action: t.policy_action,
        status: t.status,
        ticks,
    };
    // SAFETY: the caller's contract.
    unsafe { send(&frame, out, cap, written) }
}

/// The answer to a frame that was refused, and why.
///
/// # Safety
/// As for [`ddpg_link_ready`]; `why` is one of [`ddpg_link_refusal`]'s values (another is
/// answered as malformed).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ddpg_link_bad_frame(
    why: c_int,
    out: *mut u8,
    cap: usize,
    written: *mut usize,
) -> ddpg_error {
    let e = if why == ddpg_link_refusal::DDPG_LINK_TOO_LONG as c_int {
        LinkError::TooLong
    } else if why == ddpg_link_refusal::DDPG_LINK_OUT_OF_ORDER as c_int {
        LinkError::OutOfOrder
    } else {
        LinkError::Malformed
    };
    // SAFETY: the caller's contract.
    unsafe { send(&TargetFrame::BadFrame(e), out, cap, written) }
}
