//! Environment steps per second: raw plant stepping for every environment, one acting step
//! (actor forward for one observation + environment step) as training does it, and drawing a
//! plant's 64x64 frame.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use envs::{Env, EnvId, MAX_ACT_DIM, MAX_OBS_DIM};
use std::hint::black_box;
use trainer::agent::Agent;
use trainer::config::{Config, Preset};

fn env_steps(c: &mut Criterion) {
    let mut group = c.benchmark_group("env_step");
    group.throughput(Throughput::Elements(1));
    for id in EnvId::ALL {
        let mut env = id.make();
        let spec = env.spec();
        let mut obs = [0.0f32; MAX_OBS_DIM];
        let action = [0.3f32; MAX_ACT_DIM];
        env.reset(Some(0), &mut obs[..spec.obs_dim]).unwrap();
        group.bench_function(BenchmarkId::from_parameter(id.name()), |b| {
            b.iter(|| {
                let step = env
                    .step(black_box(&action[..spec.act_dim]), &mut obs[..spec.obs_dim])
                    .unwrap();
                if step.done() {
                    env.reset(None, &mut obs[..spec.obs_dim]).unwrap();
                }
                black_box(step.reward)
            })
        });
    }
    group.finish();
}

fn acting_steps(c: &mut Criterion) {
    let _ftz = trainer::nn::flush_denormals();
    let mut group = c.benchmark_group("act_and_step");
    group.throughput(Throughput::Elements(1));
    for preset in [Preset::Tiny, Preset::Zoo] {
        let cfg = Config::preset(preset);
        let mut agent = Agent::new(&cfg, 3, 1);
        let mut env = EnvId::Pendulum.make();
        let mut obs = [0.0f32; 3];
        let mut action = [0.0f32; 1];
        env.reset(Some(0), &mut obs).unwrap();
        group.bench_function(BenchmarkId::new("pendulum", preset.name()), |b| {
            b.iter(|| {
                agent.act(&obs, &mut action);
                let scaled = [2.0 * action[0]];
                let step = env.step(&scaled, &mut obs).unwrap();
                if step.done() {
                    env.reset(None, &mut obs).unwrap();
                }
                black_box(step.reward)
            })
        });
    }
    group.finish();
}

fn frames(c: &mut Criterion) {
    use envs::render::{Frame, Render};
    let mut group = c.benchmark_group("render");
    group.throughput(Throughput::Elements(1));
    for id in EnvId::ALL {
        let mut env = id.make();
        let mut obs = [0.0f32; MAX_OBS_DIM];
        env.reset(Some(0), &mut obs[..id.spec().obs_dim]).unwrap();
        let mut frame = Frame::new();
        group.bench_function(BenchmarkId::from_parameter(id.name()), |b| {
            b.iter(|| {
                black_box(&env).render(&mut frame);
                black_box(frame.pixel(0, 0))
            })
        });
    }
    group.finish();
}

criterion_group!(benches, env_steps, acting_steps, frames);
criterion_main!(benches);
