//! Flushing subnormal floats to zero while training.
//!
//! Late in training, Adam's second moments and many gradients fall into the subnormal range,
//! where x86 arithmetic takes a slow microcode path: measured here, a zoo-preset update went
//! from 6 ms to 10 ms (Adam alone from 0.2 to 2.7 ms) without this. TensorFlow flushes
//! subnormals on CPU by default for the same reason. Results stay deterministic.

/// Restores the previous floating-point control state when dropped.
///
/// ```
/// let guard = trainer::nn::flush_denormals();
/// let tiny = std::hint::black_box(1e-39f32);
/// assert_eq!(tiny * 1.0, if cfg!(target_arch = "x86_64") { 0.0 } else { tiny });
/// drop(guard);
/// ```
pub struct DenormalGuard {
    #[cfg(target_arch = "x86_64")]
    saved: u32,
}

#[cfg(target_arch = "x86_64")]
const FTZ_DAZ: u32 = (1 << 15) | (1 << 6);

/// Sets flush-to-zero and denormals-are-zero on this thread until the guard drops.
pub fn flush_denormals() -> DenormalGuard {
    #[cfg(target_arch = "x86_64")]
    {
        let saved = read_mxcsr();
        write_mxcsr(saved | FTZ_DAZ);
        DenormalGuard { saved }
    }
    #[cfg(not(target_arch = "x86_64"))]
    DenormalGuard {}
}

impl Drop for DenormalGuard {
    fn drop(&mut self) {
        #[cfg(target_arch = "x86_64")]
        write_mxcsr(self.saved);
    }
}

#[cfg(target_arch = "x86_64")]
fn read_mxcsr() -> u32 {
    let mut csr = 0u32;
    // SAFETY: stmxcsr stores the 32-bit control register into the local we point it at.
    unsafe { std::arch::asm!("stmxcsr [{}]", in(reg) &mut csr, options(nostack)) };
    csr
}

#[cfg(target_arch = "x86_64")]
fn write_mxcsr(csr: u32) {
    // SAFETY: ldmxcsr loads a control word read from this register with only the FTZ and DAZ
    // bits changed; no exception masks are cleared, so no floating-point traps appear.
    unsafe { std::arch::asm!("ldmxcsr [{}]", in(reg) &csr, options(nostack, readonly)) };
}
