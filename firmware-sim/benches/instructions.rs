//! Instruction counts (gungraun, under Valgrind) of what the MCU runs each tick: policy-core's
//! int8 and f32 inference on a 64-64 pendulum actor, and the embedded safety filter. Counts
//! are deterministic, so a slower change shows as a regression against the saved baseline.
//!
//! Needs valgrind and `cargo install gungraun-runner --version 0.20.0`, then
//! `cargo bench -p firmware-sim --bench instructions`.

use std::hint::black_box;

use envs::{EnvId, pendulum::Pendulum};
use gungraun::{library_benchmark, library_benchmark_group, main};
use policy_core::{Policy, Scratch, ScratchF32};
use safety_filter::{Barrier, BarrierFilter, LinearBarrier};

/// TD3 `tiny` (64-64) on pendulum, 10k steps, seed 0 (`trainer export` output).
static PENDULUM_POLICY: &[u8] =
    include_bytes!("../../tests/fixtures/policies/pendulum-td3-tiny.policy");
const OBS: [f32; 3] = [-0.6, 0.8, 1.5];

fn load() -> (Policy<'static, 4, 64>, Scratch<64>) {
    (
        Policy::load(PENDULUM_POLICY).expect("fixture loads"),
        Scratch::new(),
    )
}

fn load_f32() -> (Policy<'static, 4, 64>, ScratchF32<64>) {
    (
        Policy::load(PENDULUM_POLICY).expect("fixture loads"),
        ScratchF32::new(),
    )
}

#[library_benchmark]
#[bench::pendulum_64_64(setup = load)]
fn int8_inference((policy, mut scratch): (Policy<'static, 4, 64>, Scratch<64>)) -> f32 {
    let mut action = [0.0f32];
    let _ = policy.act(black_box(&OBS), &mut scratch, &mut action);
    action[0]
}

#[library_benchmark]
#[bench::pendulum_64_64(setup = load_f32)]
fn f32_inference((policy, mut scratch): (Policy<'static, 4, 64>, ScratchF32<64>)) -> f32 {
    let mut action = [0.0f32];
    let _ = policy.act_f32(black_box(&OBS), &mut scratch, &mut action);
    action[0]
}

fn pendulum_filter() -> BarrierFilter {
    let b = Barrier::SwingRate {
        angle: 0,
        rate: 1,
        max_rate: 5.9,
        gravity_gain: 15.0,
    };
    BarrierFilter::new(&[b], 2, 5.0, [-2.0, 2.0]).expect("valid filter")
}

fn cartpole_filter() -> (BarrierFilter, envs::AnyEnv) {
    let f = BarrierFilter::new(
        &[
            LinearBarrier::position_upper(0, 2, 1.15, 2.0, 4),
            LinearBarrier::position_lower(0, 2, -1.15, 2.0, 4),
        ],
        4,
        10.0,
        [-1.0, 1.0],
    )
    .expect("valid filter");
    (f, EnvId::CartpoleSwingup.make())
}

#[library_benchmark]
#[bench::pendulum_swing_rate(setup = pendulum_filter)]
fn embedded_filter_pendulum(filter: BarrierFilter) -> f64 {
    let plant = Pendulum::default();
    filter
        .filter(&plant, black_box(&[2.5, 4.0]), black_box(2.0))
        .map_or(f64::NAN, |f| f.u)
}

#[library_benchmark]
#[bench::cartpole_position(setup = cartpole_filter)]
fn embedded_filter_cartpole((filter, env): (BarrierFilter, envs::AnyEnv)) -> f64 {
    let model = env.control_affine().expect("cartpole is control-affine");
    filter
        .filter(model, black_box(&[1.0, 2.0, 0.5, 3.0]), black_box(1.0))
        .map_or(f64::NAN, |f| f.u)
}

library_benchmark_group!(
    name = per_tick;
    benchmarks = int8_inference, f32_inference, embedded_filter_pendulum, embedded_filter_cartpole
);

main!(library_benchmark_groups = per_tick);
