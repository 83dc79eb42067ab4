//! Camera policies from C (the library's `camera` feature, on by default; `DDPG_CAMERA` in the
//! header): a `PixelPolicy` at `deployment::mcu`'s capacities (the `drq` preset's actor) with
//! its feature maps, in storage the caller declares. Without the feature the library holds
//! no image path and no layer norm: the code the Rust state-policy firmware runs.

use crate::error::ddpg_error;
use crate::slot::{Slot, bytes, bytes_mut, slot_at, write_slot};
use core::ffi::c_void;
use deployment::mcu;
use policy_core::{PixelPolicy, PixelScratch};

pub(crate) type CameraScratch =
    PixelScratch<{ mcu::PIXEL_WIDTH }, { mcu::PIXEL_MAPS }, { mcu::PIXEL_PATCH }>;
pub(crate) type Camera = PixelPolicy<
    'static,
    { mcu::PIXEL_LAYERS },
    { mcu::PIXEL_WIDTH },
    { mcu::PIXEL_MAPS },
    { mcu::PIXEL_PATCH },
>;
pub(crate) type CameraPolicy = (Camera, CameraScratch);

/// Bytes of storage for a camera policy ([`ddpg_pixel_policy_load`]) on a 32-bit target:
/// mostly its feature maps (`deployment::mcu`'s capacities: the `drq` preset's actor).
#[cfg(target_pointer_width = "32")]
pub const DDPG_PIXEL_POLICY_SIZE: usize = 48672;
/// Bytes of storage for a camera policy ([`ddpg_pixel_policy_load`]) on a 64-bit target.
#[cfg(target_pointer_width = "64")]
pub const DDPG_PIXEL_POLICY_SIZE: usize = 49264;
/// Alignment of a camera policy's storage, bytes.
pub const DDPG_PIXEL_POLICY_ALIGN: usize = 16;

// The header's sizes are the types' own, on every target this crate is built for.
const _: () = {
    assert!(DDPG_PIXEL_POLICY_SIZE == core::mem::size_of::<Slot<CameraPolicy>>());
    assert!(DDPG_PIXEL_POLICY_ALIGN == core::mem::align_of::<Slot<CameraPolicy>>());
};

/// Loads a camera policy into `storage` (`DDPG_PIXEL_POLICY_SIZE` bytes aligned to
/// `DDPG_PIXEL_POLICY_ALIGN`: its feature maps are there too) after checking it completely.
///
/// # Safety
/// As for [`ddpg_policy_load`](crate::ddpg_policy_load).
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ddpg_pixel_policy_load(
    storage: *mut c_void,
    storage_len: usize,
    policy: *const u8,
    policy_len: usize,
) -> ddpg_error {
    // SAFETY: the caller's contract; the scratch is written in place, never on the stack
    // (48 KB).
    unsafe {
        write_slot::<CameraPolicy>(storage, storage_len, |slot| {
            let policy = bytes(policy, policy_len)?;
            let loaded = Camera::load(policy)?;
            let p = slot.as_mut_ptr();
            core::ptr::addr_of_mut!((*p).0).write(loaded);
            crate::slot::zero(core::ptr::addr_of_mut!((*p).1));
            Ok(())
        })
    }
}

/// The image size in bytes (`height * width * channels`, channels last) and the action size
/// of the camera policy in `storage`.
///
/// # Safety
/// As for [`ddpg_policy_dims`](crate::ddpg_policy_dims), with storage from
/// [`ddpg_pixel_policy_load`].
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ddpg_pixel_policy_dims(
    storage: *mut c_void,
    image_len: *mut usize,
    act_dim: *mut usize,
) -> ddpg_error {
    // SAFETY: the caller's contract.
    unsafe {
        let (policy, _) = match slot_at::<CameraPolicy>(storage) {
            Ok(s) => s,
            Err(e) => return e,
        };
        let h = policy.header();
        crate::slot::write_dims(image_len, act_dim, h.obs_dim.into(), h.act_dim.into())
    }
}

/// One action of the camera policy in `storage` from one image (`image_len` bytes as
/// [`ddpg_pixel_policy_dims`] gives them), bit-identical to the host's and every core's.
///
/// # Safety
/// As for [`ddpg_policy_act`](crate::ddpg_policy_act), with storage from
/// [`ddpg_pixel_policy_load`] and `image`
/// pointing at `image_len` readable bytes.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn ddpg_pixel_policy_act(
    storage: *mut c_void,
    image: *const u8,
    image_len: usize,
    action: *mut f32,
    action_len: usize,
) -> ddpg_error {
    // SAFETY: the caller's contract.
    unsafe {
        crate::error::answer(|| {
            let (policy, scratch) = slot_at::<CameraPolicy>(storage)?;
            let image = bytes(image, image_len)?;
            let action = bytes_mut(action, action_len)?;
            Ok(policy.act(image, scratch, action)?)
        })
    }
}
