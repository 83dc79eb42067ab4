//! The board: its name, as QEMU's machine. Exactly one board feature is enabled per build.

#[cfg(not(any(
    feature = "netduinoplus2",
    feature = "microbit",
    feature = "mps2-an385",
    feature = "mps2-an500",
    feature = "mps2-an505",
    feature = "mps3-an547"
)))]
compile_error!("enable one board feature (see firmware/Cargo.toml)");

/// The board this firmware was built for, by its QEMU machine name.
#[cfg(feature = "netduinoplus2")]
pub const BOARD: &str = "netduinoplus2";
/// The board this firmware was built for, by its QEMU machine name.
#[cfg(feature = "microbit")]
pub const BOARD: &str = "microbit";
/// The board this firmware was built for, by its QEMU machine name.
#[cfg(feature = "mps2-an385")]
pub const BOARD: &str = "mps2-an385";
/// The board this firmware was built for, by its QEMU machine name.
#[cfg(feature = "mps2-an500")]
pub const BOARD: &str = "mps2-an500";
/// The board this firmware was built for, by its QEMU machine name.
#[cfg(feature = "mps2-an505")]
pub const BOARD: &str = "mps2-an505";
/// The board this firmware was built for, by its QEMU machine name.
#[cfg(feature = "mps3-an547")]
pub const BOARD: &str = "mps3-an547";

/// Bytes of the processor-in-the-loop boot frame's buffer: the board's, from
/// `deployment::boards` (on the micro:bit's 16 KiB of RAM, 6.25 KiB: the rest is the
/// controller, 2.5 KiB, and 7.3 KiB of stack, all of which the boot, the deepest it goes,
/// reaches (painted, 2026-12-21): it then runs into the buffer's unused end, and a frame
/// within some 300 bytes of the buffer's size could be overwritten by it).
pub const BOOT_BUFFER: usize = match deployment::boards::boot_buffer_of(BOARD) {
    Some(bytes) => bytes as usize,
    None => panic!("the board is missing from deployment::boards"),
};
