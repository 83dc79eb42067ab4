//! The control task on a Cortex-M core (one build per board, `src/board.rs`): boots the
//! `controller` crate from the embedded policy file and deployment config (each checked, CRC
//! included; on any error it refuses to run), replays every golden observation through policy-core's int8 path and compares the
//! action's bits with the host's, times each inference and each filter call with SysTick,
//! checks the build's int8 kernel against the portable one on random layers and times it,
//! then flies the deployment's plant (the one model the build links, [`firmware::Plant`]) in
//! closed loop on the MCU through the controller's ticks and prints its return. Every
//! scenario constant comes from the deployment config. The golden and kernel checks are for
//! pendulum deployments; for another plant the binary runs the closed loop alone.
//!
//! The report is one `key=value ...` line per record on semihosting stdout (numbers as
//! integers, floats as their bits: float formatting alone is 24 KB of flash); the exit status is
//! 0 only if the policy booted, every golden action matched and the kernels agreed. Under
//! QEMU with `-icount` (`firmware_sim::targets` has each board's shift) SysTick counts are
//! deterministic and proportional to instructions.
//!
//! Not here: the checks against host figures and budgets (`tests/tests/firmware.rs`).
#![no_std]
#![no_main]

use cortex_m_rt::entry;
use cortex_m_semihosting::hprintln;
use deployment::mcu;
use envs::{Env, MAX_OBS_DIM, MAX_STATE_DIM, Model};
use firmware::{Mcu, Plant, Timer, exit, paint_stack, stack_high_water};
use policy_core::format::Aligned;
use policy_core::golden::GoldenVectors;
use policy_core::kernel::{self, Requant};
use policy_core::layout::{self, padded};
use policy_core::{Scratch, quant};

/// Aligned, so that the DSP kernel reads the weights with LDRD.
static POLICY: &Aligned<[u8]> = &Aligned(*include_bytes!(concat!(env!("OUT_DIR"), "/policy.bin")));
static CONFIG: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/config.bin"));
static GOLDEN: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/golden.bin"));

/// Closed-loop episode: seed and length (Gymnasium's pendulum episode is 200 steps; longer
/// episodes are cut there).
const EPISODE_SEED: u64 = 0;
const EPISODE_STEPS: u32 = 200;
/// Random cases of the kernel check, and the largest layer they draw.
const KERNEL_CASES: u32 = 3000;
const KERNEL_MAX_INPUTS: usize = 64;
const KERNEL_MAX_ROWS: usize = 9;

/// xorshift32 (Marsaglia 2003): the check's random layers, the same on every run.
fn xorshift(state: &mut u32) -> u32 {
    *state ^= *state << 13;
    *state ^= *state >> 17;
    *state ^= *state << 5;
    *state
}

/// The build's kernel against the portable one on random packed layers (1 to 64 inputs, 1 to
/// 9 rows, so every tail and padding is met; every byte over all of int8, padding too;
/// activations over int8), and the build's requantisation loop against `quant::requantize`
/// on random accumulators, multipliers, shifts and zero points: every integer must be the
/// same. Returns the mismatched cases.
fn check_kernel() -> u32 {
    let mut rng = 0x2545_F491u32;
    let mut weights = Aligned([0u8; padded(KERNEL_MAX_INPUTS) * padded(KERNEL_MAX_ROWS)]);
    let mut bias = [0u8; 4 * padded(KERNEL_MAX_ROWS)];
    let mut input = Aligned([0i16; KERNEL_MAX_INPUTS]);
    let mut mismatches = 0;
    for _ in 0..KERNEL_CASES {
        let n_in = 1 + xorshift(&mut rng) as usize % KERNEL_MAX_INPUTS;
        let rows = 1 + xorshift(&mut rng) as usize % KERNEL_MAX_ROWS;
        weights
            .0
            .iter_mut()
            .for_each(|w| *w = xorshift(&mut rng) as u8);
        bias.iter_mut().for_each(|b| *b = xorshift(&mut rng) as u8);
        input
            .0
            .iter_mut()
            .for_each(|x| *x = i16::from(xorshift(&mut rng) as i8));
        input.0[n_in..].fill(0);
        let (w, b) = (
            &weights.0[..layout::weights_len(n_in, rows)],
            &bias[..4 * padded(rows)],
        );
        let x = &input.0[..padded(n_in)];
        let (mut fast, mut reference) = ([0i32; 12], [0i32; 12]);
        // Every row of the layer: whole blocks, then a last block of 1 to 4 rows.
        kernel::accumulate(w, b, x, &mut fast[..rows]);
        kernel::portable(w, b, x, &mut reference[..rows]);
        let mut requant_ok = true;
        for a in fast {
            let m = (xorshift(&mut rng) >> 1) as i32;
            let shift = 1 + (xorshift(&mut rng) % 54) as u8;
            let zero_point = xorshift(&mut rng) as i8;
            let mut out = [0i16; 1];
            let rq = Requant {
                shift,
                zero_point,
                floor: zero_point.min(0),
            };
            kernel::requantize(&[a], &m.to_le_bytes(), rq, &mut out);
            let expected = quant::requantize(a, m, shift, zero_point, rq.floor);
            requant_ok &= out[0] == i16::from(expected);
        }
        mismatches += u32::from(fast != reference || !requant_ok);
    }
    hprintln!(
        "kernel name={} cases={} mismatches={}",
        kernel::KERNEL,
        KERNEL_CASES,
        mismatches
    );
    mismatches
}

/// The timed layer's weights, in flash (the micro:bit's 16 KiB of RAM has no room for them):
/// packed, 64 rows of 64 inputs.
static TIMING_WEIGHTS: Aligned<[u8; 64 * 64]> = {
    let mut w = [0u8; 64 * 64];
    let mut state = 0x1234_5678u32;
    let mut i = 0;
    while i < w.len() {
        state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        w[i] = (state >> 24) as u8;
        i += 1;
    }
    Aligned(w)
};

/// Times the kernel on two layer shapes (64 and 32 inputs, 64 rows each) and the hidden
/// layers' requantisation of 64 accumulators: the figures firmware-sim's timing model is
/// fitted to.
fn time_kernel(timer: &mut Timer) {
    const ROWS: usize = 64;
    let mut rng = 0x1234_5678u32;
    let weights = &TIMING_WEIGHTS.0;
    let mut bias = [0u8; 4 * ROWS];
    let mut input = Aligned([0i16; 64]);
    bias.iter_mut()
        .for_each(|b| *b = xorshift(&mut rng) as u8 & 0x0F);
    input
        .0
        .iter_mut()
        .for_each(|x| *x = i16::from(xorshift(&mut rng) as i8));
    let mut acc = [0i32; ROWS];
    for n_in in [64usize, 32] {
        let (_, ticks) = timer.time(|| {
            kernel::accumulate(&weights[..n_in * ROWS], &bias, &input.0[..n_in], &mut acc);
        });
        let sum = acc.iter().fold(0i32, |s, a| s.wrapping_add(*a));
        hprintln!(
            "kernel_timing inputs={} rows={} ticks={} sum={}",
            n_in,
            ROWS,
            ticks,
            sum
        );
    }
    let mut multipliers = [0u8; 4 * ROWS];
    for (i, m) in multipliers.chunks_exact_mut(4).enumerate() {
        m.copy_from_slice(&(1_518_500_250 - 1000 * i as i32).to_le_bytes());
    }
    for (i, a) in acc.iter_mut().enumerate() {
        *a = (i as i32 - 32) * 1_000_003;
    }
    let rq = core::hint::black_box(Requant {
        shift: quant::FAST_SHIFT,
        zero_point: -128,
        floor: -128,
    });
    let mut out = Aligned([0i16; ROWS]);
    let (_, ticks) = timer.time(|| {
        kernel::requantize(&acc, &multipliers, rq, &mut out.0);
        core::hint::black_box(&out);
    });
    hprintln!("requant_timing count={} ticks={}", ROWS, ticks);
}

#[entry]
fn main() -> ! {
    paint_stack();
    let peripherals = cortex_m::Peripherals::take();
    let Some(peripherals) = peripherals else {
        exit(false)
    };
    let mut timer = Timer::new(peripherals.SYST);

    let (instructions, calib_ticks) = firmware::calibrate(&mut timer);
    hprintln!(
        "calibration instructions={} ticks={}",
        instructions,
        calib_ticks
    );

    let (booted, load_ticks) = timer.time(|| Mcu::<Plant>::boot(&POLICY.0, CONFIG));
    let mut controller = match booted {
        Ok(c) => c,
        Err(e) => {
            hprintln!("boot ok=0 error=\"{}\"", e);
            exit(false);
        }
    };
    let policy = controller.policy();
    hprintln!(
        "boot ok=1 env={} layers={} macs={} policy_bytes={} config_bytes={} load_ticks={}",
        policy.env(),
        policy.header().layers.len(),
        policy.macs(),
        POLICY.0.len(),
        CONFIG.len(),
        load_ticks
    );
    let golden_ok = match controller.model().control_affine() {
        Some(model) if controller.config().plant.as_str() == "pendulum" => {
            check_golden(&controller, model, &mut timer)
        }
        _ => {
            hprintln!("golden skipped=1 reason=\"the golden check is for pendulum deployments\"");
            true
        }
    };
    let checked = golden_ok && check_kernel() == 0;
    time_kernel(&mut timer);

    // Closed loop on the MCU: the plant's model sampled exactly, through the controller's
    // ticks (sample checks, estimate, int8 policy, filter, actuator range and slew).
    let Some(mut env) = Plant::named(controller.config().plant.as_str()) else {
        exit(false);
    };
    let spec = env.spec();
    let mut obs = [0.0f32; MAX_OBS_DIM];
    let obs = &mut obs[..spec.obs_dim];
    if env.reset(Some(EPISODE_SEED), obs).is_err() {
        exit(false);
    }
    controller.reset();
    let steps = EPISODE_STEPS.min(spec.max_episode_steps);
    let (mut ret, mut step_max) = (0.0f64, 0u32);
    for _ in 0..steps {
        let mut state = [0.0f64; MAX_STATE_DIM];
        let state = &mut state[..spec.state_dim];
        state.copy_from_slice(env.state());
        let (tick, ticks) = timer.time(|| controller.tick(Some(state)));
        step_max = step_max.max(ticks);
        match env.step(&[tick.command as f32], obs) {
            Ok(s) => ret += s.reward,
            Err(_) => exit(false),
        }
    }
    hprintln!(
        "closed_loop plant={} seed={} steps={} return_bits={:#018x} tick_ticks_max={}",
        spec.name,
        EPISODE_SEED,
        steps,
        ret.to_bits(),
        step_max
    );
    hprintln!("memory stack_bytes={}", stack_high_water());
    hprintln!("done ok={}", u8::from(checked));
    exit(checked)
}

/// Replays every golden observation through the int8 path and the filter, timing each;
/// whether every action's bits matched.
fn check_golden(controller: &Mcu<'_>, model: &dyn envs::ControlAffine, timer: &mut Timer) -> bool {
    let policy = controller.policy();
    let golden = match GoldenVectors::parse(GOLDEN) {
        Ok(g) if g.obs_dim() == 3 && g.act_dim() == 1 => g,
        _ => {
            hprintln!("golden ok=0 error=\"not a pendulum golden-vector file\"");
            return false;
        }
    };
    // The golden states are the pendulum's (cos, sin, thetadot) observations.
    let Some(filter) = controller.filter() else {
        hprintln!("golden ok=0 error=\"the deployment has no filter to check\"");
        return false;
    };

    let mut scratch = Scratch::<{ mcu::WIDTH }>::new();
    let (mut mismatches, mut tmin, mut tmax, mut tsum) = (0u32, u32::MAX, 0u32, 0u64);
    let (mut fmin, mut fmax) = (u32::MAX, 0u32);
    for i in 0..golden.len() {
        let (mut obs, mut expected, mut action) = ([0.0f32; 3], [0u32; 1], [0.0f32; 1]);
        if golden.get(i, &mut obs, &mut expected).is_err() {
            return false;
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
        let (filtered, fticks) =
            timer.time(|| filter.filter_f32(model, &state, f64::from(action[0])));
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
    mismatches == 0
}
