//! A camera-fed policy on the MCU: boots the embedded image policy (`FIRMWARE_PIXEL_POLICY`,
//! by default the `drq` preset's pendulum actor: 64x64x9 frames, three convolutions, then
//! 1568-50 with layer norm and tanh, 50-200-200-1), replays every golden image
//! (`FIRMWARE_PIXEL_GOLDEN`) through policy-core's int8 path, compares the action's bits with
//! the host's and times each inference in SysTick ticks (its wraps counted: an inference is
//! millions of instructions).
//! The scratch is a static of the sizes the policy's export reports
//! (`PixelScratch<1568, 37952, 288>`), so its RAM is known before flashing.
//!
//! The report is one `key=value ...` line per record on semihosting stdout; the exit status is
//! 0 only if the policy booted and every golden action matched. Built for the boards with the
//! flash for it (`--features mps2-an500,pixels --bin pixels`, or `mps3-an547`); checked by
//! `tests/tests/firmware.rs`.
#![no_std]
#![no_main]

use core::sync::atomic::{AtomicU32, Ordering};
use cortex_m::peripheral::SYST;
use cortex_m_rt::{entry, exception};
use cortex_m_semihosting::hprintln;
use firmware::{Timer, exit, paint_stack, stack_high_water};
use policy_core::format::Aligned;
use policy_core::golden::GoldenVectors;
use policy_core::{PixelPolicy, PixelScratch};

/// Aligned, so that the DSP kernel reads the weights with LDRD.
static POLICY: &Aligned<[u8]> = &Aligned(*include_bytes!(concat!(
    env!("OUT_DIR"),
    "/pixel-policy.bin"
)));
/// The golden images are read in place, from flash.
static GOLDEN: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/pixel-golden.bin"));

/// Capacities: the `drq` preset's actor exactly (its export's parity report names them); the
/// `pixels` preset's actor, one dense layer fewer, fits them too.
use deployment::mcu::{
    PIXEL_LAYERS as LAYERS, PIXEL_MAPS as MAPS, PIXEL_PATCH as PATCH, PIXEL_WIDTH as WIDTH,
};
/// The widest action the check reads.
const MAX_ACT: usize = 4;

type Camera = PixelPolicy<'static, LAYERS, WIDTH, MAPS, PATCH>;
type CameraScratch = PixelScratch<WIDTH, MAPS, PATCH>;

/// In .bss, not on the stack: 47,920 bytes, zeroed by the runtime as `new` would.
static mut SCRATCH: CameraScratch = CameraScratch::new();

/// SysTick wraps (every 2^24 ticks) since boot.
static WRAPS: AtomicU32 = AtomicU32::new(0);

#[exception]
fn SysTick() {
    WRAPS.fetch_add(1, Ordering::Relaxed);
}

/// Ticks spent in `f`, across any number of the counter's wraps.
fn time_long<R>(f: impl FnOnce() -> R) -> (R, u64) {
    let (w0, start) = (WRAPS.load(Ordering::Relaxed), SYST::get_current());
    let r = f();
    let (end, w1) = (SYST::get_current(), WRAPS.load(Ordering::Relaxed));
    let wraps = i64::from(w1.wrapping_sub(w0));
    let ticks = (wraps << 24) + i64::from(start) - i64::from(end);
    (r, ticks.max(0) as u64)
}

#[entry]
fn main() -> ! {
    paint_stack();
    let Some(peripherals) = cortex_m::Peripherals::take() else {
        exit(false)
    };
    let mut timer = Timer::new(peripherals.SYST);
    let (instructions, calib_ticks) = firmware::calibrate(&mut timer);
    hprintln!(
        "calibration instructions={} ticks={}",
        instructions,
        calib_ticks
    );
    timer.interrupt_on_wrap();

    let (loaded, load_ticks) = time_long(|| Camera::load(&POLICY.0));
    let policy = match loaded {
        Ok(p) => p,
        Err(e) => {
            hprintln!("boot ok=0 error=\"{}\"", e);
            exit(false);
        }
    };
    let h = policy.header();
    hprintln!(
        "boot ok=1 env={} convs={} layers={} macs={} policy_bytes={} load_ticks={}",
        policy.env(),
        h.convs.len(),
        h.layers.len(),
        policy.macs(),
        POLICY.0.len(),
        load_ticks
    );
    let act_dim = usize::from(h.act_dim);
    let golden = match GoldenVectors::parse(GOLDEN) {
        Ok(g) if g.is_images() && g.obs_dim() == usize::from(h.obs_dim) && act_dim <= MAX_ACT => g,
        _ => {
            hprintln!("golden ok=0 error=\"not golden images of this policy\"");
            exit(false);
        }
    };
    // SAFETY: the only reference to SCRATCH, taken once; no interrupt handler touches it.
    let scratch = unsafe { &mut *core::ptr::addr_of_mut!(SCRATCH) };
    let (mut mismatches, mut tmin, mut tmax) = (0u32, u64::MAX, 0u64);
    for i in 0..golden.len() {
        let (mut expected, mut action) = ([0u32; MAX_ACT], [0.0f32; MAX_ACT]);
        let Ok(image) = golden.image(i, &mut expected[..act_dim]) else {
            exit(false)
        };
        let (acted, ticks) = time_long(|| policy.act(image, scratch, &mut action[..act_dim]));
        let ok = acted.is_ok()
            && action[..act_dim]
                .iter()
                .zip(&expected[..act_dim])
                .all(|(a, e)| a.to_bits() == *e);
        mismatches += u32::from(!ok);
        (tmin, tmax) = (tmin.min(ticks), tmax.max(ticks));
        hprintln!(
            "golden index={} match={} action_bits={:#010x} ticks={}",
            i,
            u8::from(ok),
            action[0].to_bits(),
            ticks
        );
    }
    hprintln!(
        "golden_summary count={} mismatches={} ticks_min={} ticks_max={}",
        golden.len(),
        mismatches,
        tmin,
        tmax
    );
    hprintln!("memory stack_bytes={}", stack_high_water());
    let ok = mismatches == 0 && !golden.is_empty();
    hprintln!("done ok={}", u8::from(ok));
    exit(ok)
}
