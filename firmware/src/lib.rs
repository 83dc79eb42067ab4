//! What the firmware's binaries share: SysTick timing calibrated in instructions, the exit
//! through semihosting, and a polled USART for the processor-in-the-loop link.
//!
//! Not here: the control task (`controller`), the binaries' reports (`src/main.rs`,
//! `src/bin/pil.rs`).
#![no_std]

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

/// USART1 of the STM32F405 (QEMU's `netduinoplus2` connects it to its first serial port),
/// polled: no interrupts, no DMA.
pub struct Usart1;

/// USART1's registers (RM0090, section 30.6).
const USART1: usize = 0x4001_1000;
const SR: usize = USART1;
const DR: usize = USART1 + 0x04;
const CR1: usize = USART1 + 0x0C;
/// SR: a byte was received; the transmit register is empty.
const SR_RXNE: u32 = 1 << 5;
const SR_TXE: u32 = 1 << 7;
/// CR1: USART, transmitter and receiver enabled.
const CR1_UE_TE_RE: u32 = (1 << 13) | (1 << 3) | (1 << 2);

impl Usart1 {
    /// Enables the USART.
    pub fn new() -> Self {
        // SAFETY: CR1 is USART1's control register; nothing else drives USART1.
        unsafe { core::ptr::write_volatile(CR1 as *mut u32, CR1_UE_TE_RE) };
        Usart1
    }

    /// Sends every byte, waiting for room for each.
    pub fn write(&mut self, bytes: &[u8]) {
        for b in bytes {
            // SAFETY: reads of SR and writes of DR are the USART's polled transmit protocol.
            unsafe {
                while core::ptr::read_volatile(SR as *const u32) & SR_TXE == 0 {}
                core::ptr::write_volatile(DR as *mut u32, u32::from(*b));
            }
        }
    }

    /// Waits for one byte.
    pub fn read(&mut self) -> u8 {
        // SAFETY: reading DR after RXNE is the USART's polled receive protocol (it clears RXNE).
        unsafe {
            while core::ptr::read_volatile(SR as *const u32) & SR_RXNE == 0 {}
            core::ptr::read_volatile(DR as *const u32) as u8
        }
    }

    /// Reads one COBS frame (through its zero delimiter) into `buf`; returns its length, or
    /// `None` if it did not fit (the rest of that frame is skipped).
    pub fn read_frame(&mut self, buf: &mut [u8]) -> Option<usize> {
        let mut n = 0;
        let mut overflow = false;
        loop {
            let b = self.read();
            match buf.get_mut(n) {
                Some(slot) if !overflow => {
                    *slot = b;
                    n += 1;
                }
                _ => overflow = true,
            }
            if b == 0 {
                return (!overflow).then_some(n);
            }
        }
    }
}

impl Default for Usart1 {
    fn default() -> Self {
        Self::new()
    }
}
