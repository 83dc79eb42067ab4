//! The policy on a real Cortex-M4F: boots the embedded policy file (checking its CRC), replays
//! every golden observation through policy-core's int8 path and compares the action's bits
//! with the host's, times each inference with SysTick, runs the embedded safety filter on the
//! same states, then flies the pendulum in closed loop on the MCU and prints its return.
//!
//! The report is one `key=value ...` line per record on semihosting stdout; the exit status is
//! 0 only if the policy booted and every golden action matched. Under QEMU with
//! `-icount shift=0` (the runner in `.cargo/config.toml`) SysTick counts are deterministic and
//! proportional to instructions.
//!
//! Not here: the checks against host figures and budgets (`tests/tests/firmware.rs`).
#![no_std]
#![no_main]

use cortex_m::peripheral::{SYST, syst::SystClkSource};
use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hprintln};
use envs::{Env, Episode, pendulum::Pendulum};
use panic_semihosting as _;
use policy_core::golden::GoldenVectors;
use policy_core::{Policy, Scratch};
use safety_filter::{Barrier, BarrierFilter};

static POLICY: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/policy.bin"));
static GOLDEN: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/golden.bin"));

/// Capacities compiled in: layers and the widest layer (a 64-64 actor fits).
const LAYERS: usize = 4;
const WIDTH: usize = 64;
/// Closed-loop episode: seed and length (Gymnasium's pendulum episode is 200 steps).
const EPISODE_SEED: u64 = 0;
const EPISODE_STEPS: u32 = 200;
/// The pendulum scenario's filter (firmware-sim/scenarios/pendulum.toml): the swing-rate
/// barrier on 5.9 rad/s with G = 15 1/s^2, alpha 5 1/s, torque within ±2 N·m.
const FILTER_MAX_RATE: f64 = 5.9;
const FILTER_GRAVITY_GAIN: f64 = 15.0;
const FILTER_ALPHA: f64 = 5.0;
const TORQUE: [f64; 2] = [-2.0, 2.0];
/// Iterations of the two-instruction calibration loop.
const CALIBRATION_ITERATIONS: u32 = 100_000;
/// Stack paint pattern, for the high-water mark.
const PAINT: u32 = 0xA5A5_A5A5;

unsafe extern "C" {
    static mut __sheap: u32;
    static _stack_start: u32;
}

/// Fills the unused stack (from the end of static data up to just below the current stack
/// pointer) with `PAINT`.
fn paint_stack() {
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
fn stack_high_water() -> usize {
    let start = &raw const __sheap;
    let top = &raw const _stack_start as usize;
    let mut p = start;
    // SAFETY: reads within RAM between static data and the stack top.
    while (p as usize) < top && unsafe { p.read_volatile() } == PAINT {
        p = p.wrapping_add(1);
    }
    top - p as usize
}

/// SysTick as a free-running down-counter over its full 24 bits.
struct Timer(SYST);

impl Timer {
    fn new(mut syst: SYST) -> Self {
        syst.set_clock_source(SystClkSource::Core);
        syst.set_reload(0x00FF_FFFF);
        syst.clear_current();
        syst.enable_counter();
        Timer(syst)
    }

    /// Ticks spent in `f` (the counter counts down and wraps at 2^24).
    fn time<R>(&mut self, f: impl FnOnce() -> R) -> (R, u32) {
        let start = SYST::get_current();
        let r = f();
        let end = SYST::get_current();
        (r, start.wrapping_sub(end) & 0x00FF_FFFF)
    }
}

fn exit(ok: bool) -> ! {
    debug::exit(if ok {
        debug::EXIT_SUCCESS
    } else {
        debug::EXIT_FAILURE
    });
    loop {
        cortex_m::asm::bkpt();
    }
}

#[entry]
fn main() -> ! {
    paint_stack();
    let peripherals = cortex_m::Peripherals::take();
    let Some(peripherals) = peripherals else {
        exit(false)
    };
    let mut timer = Timer::new(peripherals.SYST);

    // Calibration: a loop of exactly 2 instructions per iteration (subs, bne).
    let (_, calib_ticks) = timer.time(|| {
        let mut n = CALIBRATION_ITERATIONS;
        // SAFETY: a register-only countdown loop.
        unsafe {
            core::arch::asm!("1:", "subs {0}, {0}, #1", "bne 1b", inout(reg) n, options(nomem, nostack));
        }
        n
    });
    hprintln!(
        "calibration instructions={} ticks={}",
        2 * CALIBRATION_ITERATIONS,
        calib_ticks
    );

    let (loaded, load_ticks) = timer.time(|| Policy::<LAYERS, WIDTH>::load(POLICY));
    let policy = match loaded {
        Ok(p) => p,
        Err(e) => {
            hprintln!("boot ok=0 error=\"{}\"", e);
            exit(false);
        }
    };
    hprintln!(
        "boot ok=1 env={} layers={} macs={} policy_bytes={} load_ticks={}",
        policy.env(),
        policy.header().layers.len(),
        policy.macs(),
        POLICY.len(),
        load_ticks
    );
    let golden = match GoldenVectors::parse(GOLDEN) {
        Ok(g) if g.obs_dim() == 3 && g.act_dim() == 1 => g,
        _ => {
            hprintln!("golden ok=0 error=\"not a pendulum golden-vector file\"");
            exit(false);
        }
    };
    let barrier = Barrier::SwingRate {
        angle: 0,
        rate: 1,
        max_rate: FILTER_MAX_RATE,
        gravity_gain: FILTER_GRAVITY_GAIN,
    };
    let Ok(filter) = BarrierFilter::new(&[barrier], 2, FILTER_ALPHA, TORQUE) else {
        exit(false)
    };
    let plant = Pendulum::default();

    let mut scratch = Scratch::<WIDTH>::new();
    let (mut mismatches, mut tmin, mut tmax, mut tsum) = (0u32, u32::MAX, 0u32, 0u64);
    let (mut fmin, mut fmax) = (u32::MAX, 0u32);
    for i in 0..golden.len() {
        let (mut obs, mut expected, mut action) = ([0.0f32; 3], [0u32; 1], [0.0f32; 1]);
        if golden.get(i, &mut obs, &mut expected).is_err() {
            exit(false);
        }
        let (acted, ticks) = timer.time(|| policy.act(&obs, &mut scratch, &mut action));
        let ok = acted.is_ok() && action[0].to_bits() == expected[0];
        mismatches += u32::from(!ok);
        (tmin, tmax, tsum) = (tmin.min(ticks), tmax.max(ticks), tsum + u64::from(ticks));
        // The filter acts on the state behind the observation (cos, sin, omega).
        let state = [
            libm::atan2(f64::from(obs[1]), f64::from(obs[0])),
            f64::from(obs[2]),
        ];
        let (filtered, fticks) = timer.time(|| filter.filter(&plant, &state, f64::from(action[0])));
        (fmin, fmax) = (fmin.min(fticks), fmax.max(fticks));
        let u_bits = filtered.map_or(u64::MAX, |f| f.u.to_bits());
        hprintln!(
            "golden index={} match={} action_bits={:#010x} ticks={} filter_bits={:#018x} filter_ticks={}",
            i,
            u8::from(ok),
            action[0].to_bits(),
            ticks,
            u_bits,
            fticks
        );
    }
    hprintln!(
        "golden_summary count={} mismatches={} ticks_min={} ticks_max={} ticks_mean={} filter_ticks_min={} filter_ticks_max={}",
        golden.len(),
        mismatches,
        tmin,
        tmax,
        tsum / golden.len().max(1) as u64,
        fmin,
        fmax
    );

    // Closed loop on the MCU: the pendulum model, the int8 policy and the filter.
    let mut env = Episode::new(Pendulum::default());
    let mut obs = [0.0f32; 3];
    if env.reset(Some(EPISODE_SEED), &mut obs).is_err() {
        exit(false);
    }
    let (mut ret, mut step_max) = (0.0f64, 0u32);
    for _ in 0..EPISODE_STEPS {
        let mut action = [0.0f32];
        let (u, ticks) = timer.time(|| {
            policy.act(&obs, &mut scratch, &mut action).ok()?;
            let f = filter
                .filter(&plant, env.state(), f64::from(action[0]))
                .ok()?;
            Some(f.u as f32)
        });
        step_max = step_max.max(ticks);
        let Some(u) = u else { exit(false) };
        match env.step(&[u], &mut obs) {
            Ok(s) => ret += s.reward,
            Err(_) => exit(false),
        }
    }
    hprintln!(
        "closed_loop seed={} steps={} return_bits={:#018x} return={} tick_ticks_max={}",
        EPISODE_SEED,
        EPISODE_STEPS,
        ret.to_bits(),
        ret,
        step_max
    );
    hprintln!("memory stack_bytes={}", stack_high_water());
    hprintln!("done ok={}", u8::from(mismatches == 0));
    exit(mismatches == 0)
}
