//! What the estimator's prediction costs on this core in each arithmetic it could ship in: the
//! pendulum's RK4 step over one 50 ms control period (the controller's prediction, one step per
//! period) in f32 (hardware on the cores with a single-precision FPU, software on the M0 and M3)
//! and in Q16.16 fixed point (`envs::q16`, what it ships in on the M0 and M3), on a grid of
//! states and torques over the pendulum's box (|theta| <= pi, |theta_dot| <= 8 rad/s,
//! |u| <= 2 N·m). Each step is timed in SysTick ticks (instructions under `-icount`) and
//! compared with the same step in f64.
//!
//! The report is one `estimator key=value ...` line on semihosting stdout, instructions as
//! the worst step of the grid and errors as the largest of it; checked by
//! `tests/tests/firmware.rs`.
#![no_std]
#![no_main]

use cortex_m_rt::entry;
use cortex_m_semihosting::hprintln;
use envs::pendulum::Pendulum;
use envs::q16::Q16;
use envs::real::Real;
use firmware::{Timer, calibrate, exit};

/// The control period, seconds (the pendulum scenario's 20 Hz).
const PERIOD_S: f64 = 0.05;
/// Grid points per axis of the state and action box.
const POINTS: usize = 5;

/// `POINTS` values evenly over `[-r, r]`.
fn grid(r: f64, i: usize) -> f64 {
    -r + 2.0 * r * i as f64 / (POINTS - 1) as f64
}

#[entry]
fn main() -> ! {
    let Some(peripherals) = cortex_m::Peripherals::take() else {
        exit(false)
    };
    let mut timer = Timer::new(peripherals.SYST);
    let (cal_instructions, cal_ticks) = calibrate(&mut timer);
    let instructions =
        |ticks: u32| u64::from(ticks) * u64::from(cal_instructions) / u64::from(cal_ticks.max(1));
    let plant = Pendulum::default();
    let (mut f32_worst, mut q16_worst) = (0u64, 0u64);
    let (mut f32_error, mut q16_error) = ([0.0f64; 2], [0.0f64; 2]);
    let mut ok = true;
    for i in 0..POINTS {
        for j in 0..POINTS {
            for k in 0..POINTS {
                let (theta, rate, u) = (grid(core::f64::consts::PI, i), grid(8.0, j), grid(2.0, k));
                let mut exact = [theta, rate];
                ok &= plant.rk4_in(&mut exact, &[u], PERIOD_S, 1);
                let mut single = [theta as f32, rate as f32];
                let (done, ticks) =
                    timer.time(|| plant.rk4_in(&mut single, &[u as f32], PERIOD_S as f32, 1));
                ok &= done;
                f32_worst = f32_worst.max(instructions(ticks));
                let q = |v: f64| Q16::constant(v);
                let mut fixed = [q(theta), q(rate)];
                let (done, ticks) =
                    timer.time(|| plant.rk4_in(&mut fixed, &[q(u)], q(PERIOD_S), 1));
                ok &= done;
                q16_worst = q16_worst.max(instructions(ticks));
                for n in 0..2 {
                    f32_error[n] = f32_error[n].max(libm::fabs(f64::from(single[n]) - exact[n]));
                    q16_error[n] =
                        q16_error[n].max(libm::fabs(f64::from(fixed[n].to_f32()) - exact[n]));
                }
            }
        }
    }
    hprintln!(
        "estimator f32_instructions={} q16_instructions={} f32_error_theta={:e} f32_error_rate={:e} q16_error_theta={:e} q16_error_rate={:e}",
        f32_worst,
        q16_worst,
        f32_error[0],
        f32_error[1],
        q16_error[0],
        q16_error[1]
    );
    exit(ok)
}
