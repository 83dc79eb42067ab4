//! What the firmware's binaries share: SysTick timing calibrated in instructions, the stack's
//! high-water mark, the exit through semihosting, and the processor-in-the-loop server.
//!
//! One build is for one board, chosen by a cargo feature named after its QEMU machine
//! (`netduinoplus2`, the default, `microbit`, `mps2-an385`, `mps2-an500`, `mps2-an505`,
//! `mps3-an547`); `build.rs` writes the board's memory map from `deployment::boards`, and the target
//! triple and `-C target-cpu` come with it (`firmware_sim::targets` lists them).
//!
//! The processor-in-the-loop server is [`pil::run`], generic over the plant: the `pil` binary
//! runs it for the deployment's built-in plant, and a user's firmware crate for its own
//! (`examples/dc-motor/firmware`), without editing this crate.
//!
//! Not here: the control task (`controller`), the golden and closed-loop report
//! (`src/main.rs`).
#![no_std]

mod board;
pub mod pil;

pub use board::{BOARD, BOOT_BUFFER};
#[doc(hidden)]
pub use cortex_m as __cortex_m;
/// The reset handler's entry point (`cortex-m-rt`), for a firmware crate's `main`.
pub use cortex_m_rt::entry;
// Every binary of this crate, and of a firmware crate built on it, panics through
// semihosting: the message on QEMU's stderr, then exit.
use panic_semihosting as _;

include!(concat!(env!("OUT_DIR"), "/plant.rs"));

/// The control task this build ships: the MCU's capacities ([`deployment::mcu`]) and a plant
/// model, by default the one its deployment config names ([`Plant`]).
pub type Mcu<'a, M = Plant> = controller::Controller<
    'a,
    { deployment::mcu::LAYERS },
    { deployment::mcu::WIDTH },
    { deployment::mcu::QUEUE },
    M,
>;

use cortex_m::peripheral::{SYST, syst::SystClkSource};
use cortex_m_semihosting::debug;

/// Iterations of the two-instruction calibration loop.
const CALIBRATION_ITERATIONS: u32 = 100_000;

/// SysTick as a free-running down-counter over its full 24 bits.
pub struct Timer(SYST);

impl Timer {
    /// Starts SysTick at the core clock.
    pub fn new(mut syst: SYST) -> Self {
        syst.set_clock_source(SystClkSource::Core);
        syst.set_reload(0x00FF_FFFF);
        syst.clear_current();
        syst.enable_counter();
        Timer(syst)
    }

    /// Raises the SysTick exception at every wrap of the counter, for a binary whose handler
    /// counts them (spans longer than 2^24 ticks).
    pub fn interrupt_on_wrap(&mut self) {
        self.0.enable_interrupt();
    }

    /// Ticks spent in `f` (the counter counts down and wraps at 2^24).
    pub fn time<R>(&mut self, f: impl FnOnce() -> R) -> (R, u32) {
        let start = SYST::get_current();
        let r = f();
        let end = SYST::get_current();
        (r, start.wrapping_sub(end) & 0x00FF_FFFF)
    }
}

/// Ends the program under QEMU with success or failure.
pub fn exit(ok: bool) -> ! {
    debug::exit(if ok {
        debug::EXIT_SUCCESS
    } else {
        debug::EXIT_FAILURE
    });
    loop {
        cortex_m::asm::bkpt();
    }
}

/// Runs a loop of exactly 2 instructions per iteration (subs, bne) and returns its
/// instructions and the SysTick ticks it took: under `-icount` their ratio converts ticks to
/// instructions.
pub fn calibrate(timer: &mut Timer) -> (u32, u32) {
    let (_, ticks) = timer.time(|| {
        let mut n = CALIBRATION_ITERATIONS;
        // SAFETY: a register-only countdown loop.
        unsafe {
            core::arch::asm!("1:", "subs {0}, {0}, #1", "bne 1b", inout(reg) n, options(nomem, nostack));
        }
        n
    });
    (2 * CALIBRATION_ITERATIONS, ticks)
}

/// Stack paint pattern, for the high-water mark.
const PAINT: u32 = 0xA5A5_A5A5;

unsafe extern "C" {
    static mut __sheap: u32;
    static _stack_start: u32;
}

/// Fills the unused stack (from the end of static data up to just below the current stack
/// pointer) with `PAINT`.
pub fn paint_stack() {
    let start = &raw mut __sheap;
    let sp = cortex_m::register::msp::read() as *mut u32;
    let mut p = start;
    // Leave 64 bytes below the live frame untouched.
    while (p as usize) < (sp as usize).saturating_sub(64) {
        // SAFETY: between the end of .bss/.data and the live stack nothing is in use.
        unsafe { p.write_volatile(PAINT) };
        p = p.wrapping_add(1);
    }
}

/// Bytes of stack ever used: from the stack's top down to the lowest overwritten paint.
pub fn stack_high_water() -> usize {
    let start = &raw const __sheap;
    let top = &raw const _stack_start as usize;
    let mut p = start;
    // SAFETY: reads within RAM between static data and the stack top.
    while (p as usize) < top && unsafe { p.read_volatile() } == PAINT {
        p = p.wrapping_add(1);
    }
    top - p as usize
}
