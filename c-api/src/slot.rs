//! Objects in storage the C side owns, and the checked views of its pointers.
//!
//! A slot is a tag word, the address it was written at, then the object. A function given
//! storage checks the pointer, the alignment and the tag before it uses the object, so
//! storage that was never loaded, failed to load, or was copied elsewhere is an error code.
//! The tag and address are read as the words the C side's memory holds, whatever wrote them
//! (a static is zeroed; a stack buffer holds its last contents, which match both words only
//! if they are a slot written there).

use crate::error::ddpg_error;
use core::ffi::c_void;
use core::mem::{MaybeUninit, align_of, size_of};

/// The storage's layout: `align(16)` (the x86-64 controller's) so that one alignment constant holds on every target.
#[repr(C, align(16))]
pub(crate) struct Slot<T> {
    tag: u32,
    this: usize,
    value: MaybeUninit<T>,
}

/// A kind of object a slot holds, with the tag that marks it loaded.
pub(crate) trait Kind {
    /// Distinct per kind, so that one kind's storage is refused by another's functions.
    const TAG: u32;
}

impl Kind for crate::StatePolicy {
    const TAG: u32 = u32::from_le_bytes(*b"DPst");
}

#[cfg(feature = "camera")]
impl Kind for crate::camera::CameraPolicy {
    const TAG: u32 = u32::from_le_bytes(*b"DPpx");
}

impl Kind for crate::ControlTask {
    const TAG: u32 = u32::from_le_bytes(*b"DPct");
}

/// Builds an object of kind `T` in `storage` with `build`, which initialises it or fails.
/// The slot is marked loaded only when `build` succeeds.
///
/// # Safety
/// `storage` points at `len` writable bytes (or is null).
pub(crate) unsafe fn write_slot<T: Kind>(
    storage: *mut c_void,
    len: usize,
    build: impl FnOnce(&mut MaybeUninit<T>) -> Result<(), ddpg_error>,
) -> ddpg_error {
    if storage.is_null() {
        return ddpg_error::DDPG_ERR_NULL_POINTER;
    }
    if len < size_of::<Slot<T>>() {
        return ddpg_error::DDPG_ERR_STORAGE_TOO_SMALL;
    }
    if !(storage as usize).is_multiple_of(align_of::<Slot<T>>()) {
        return ddpg_error::DDPG_ERR_MISALIGNED;
    }
    let slot = storage.cast::<Slot<T>>();
    // SAFETY: `storage` holds a whole, aligned `Slot<T>` (checked above); its objects own no
    // resources, so overwriting an earlier one leaks nothing.
    unsafe {
        (&raw mut (*slot).tag).write_volatile(0);
        let result = build(&mut (*slot).value);
        if let Err(e) = result {
            return e;
        }
        (&raw mut (*slot).this).write_volatile(storage as usize);
        (&raw mut (*slot).tag).write_volatile(T::TAG);
    }
    ddpg_error::DDPG_OK
}

/// The object of kind `T` in `storage`, if [`write_slot`] built one there.
///
/// # Safety
/// `storage` points at memory the caller owns, at least a `Slot<T>` long if it holds one (or
/// is null), that no other call uses meanwhile.
pub(crate) unsafe fn slot_at<'s, T: Kind>(storage: *mut c_void) -> Result<&'s mut T, ddpg_error> {
    if storage.is_null() {
        return Err(ddpg_error::DDPG_ERR_NULL_POINTER);
    }
    if !(storage as usize).is_multiple_of(align_of::<Slot<T>>()) {
        return Err(ddpg_error::DDPG_ERR_MISALIGNED);
    }
    let slot = storage.cast::<Slot<T>>();
    // SAFETY: aligned (checked) and owned by the caller; the value is used only when both
    // words say write_slot initialised it at this address.
    unsafe {
        let tag = (&raw const (*slot).tag).read_volatile();
        let this = (&raw const (*slot).this).read_volatile();
        if tag != T::TAG || this != storage as usize {
            return Err(ddpg_error::DDPG_ERR_NOT_LOADED);
        }
        Ok((*slot).value.assume_init_mut())
    }
}

/// `len` values of `T` at `ptr`, checked for null, alignment and size.
///
/// # Safety
/// `ptr` points at `len` readable values of `T` that outlive `'s` (or is null).
pub(crate) unsafe fn bytes<'s, T>(ptr: *const T, len: usize) -> Result<&'s [T], ddpg_error> {
    check(ptr, len)?;
    // SAFETY: non-null, aligned and at most isize::MAX bytes (checked); readable by the
    // caller's contract.
    Ok(unsafe { core::slice::from_raw_parts(ptr, len) })
}

/// `len` writable values of `T` at `ptr`, checked as [`bytes`] checks.
///
/// # Safety
/// `ptr` points at `len` writable values of `T` that outlive `'s` and nothing else reads
/// meanwhile (or is null).
pub(crate) unsafe fn bytes_mut<'s, T>(ptr: *mut T, len: usize) -> Result<&'s mut [T], ddpg_error> {
    check(ptr, len)?;
    // SAFETY: as in `bytes`, writable and unaliased by the caller's contract.
    Ok(unsafe { core::slice::from_raw_parts_mut(ptr, len) })
}

fn check<T>(ptr: *const T, len: usize) -> Result<(), ddpg_error> {
    if ptr.is_null() {
        return Err(ddpg_error::DDPG_ERR_NULL_POINTER);
    }
    if !(ptr as usize).is_multiple_of(align_of::<T>()) {
        return Err(ddpg_error::DDPG_ERR_MISALIGNED);
    }
    match len.checked_mul(size_of::<T>()) {
        Some(n) if n <= isize::MAX as usize => Ok(()),
        _ => Err(ddpg_error::DDPG_ERR_LENGTH),
    }
}

/// Writes two sizes through the caller's pointers.
///
/// # Safety
/// `a` and `b` point at writable `usize`s (or are null).
pub(crate) unsafe fn write_dims(a: *mut usize, b: *mut usize, x: usize, y: usize) -> ddpg_error {
    // SAFETY: the caller's contract; null is checked by as_mut.
    match unsafe { (a.as_mut(), b.as_mut()) } {
        (Some(a), Some(b)) => {
            (*a, *b) = (x, y);
            ddpg_error::DDPG_OK
        }
        _ => ddpg_error::DDPG_ERR_NULL_POINTER,
    }
}

/// Zeroes the camera scratch in place: `PixelScratch::new` is all zeros (its documentation),
/// and building it on the stack first would need 48 KB of it.
///
/// # Safety
/// `p` points at a writable `CameraScratch`.
#[cfg(feature = "camera")]
pub(crate) unsafe fn zero(p: *mut crate::camera::CameraScratch) {
    // SAFETY: the caller's contract; the scratch is integer arrays, valid as zeros.
    unsafe { p.write_bytes(0, 1) }
}
