//! What stepping a Gymnasium environment from Rust costs on top of the environment's own
//! step (the `gym` feature): per id, `rust` is `GymEnv::step` (action to Python, step,
//! observation back) and `python` the same steps driven from a Python loop. The overhead
//! is their difference.
//!
//! PYO3_PYTHON=$PWD/.venv/bin/python cargo bench -p trainer --features gym --bench gym_step

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use std::hint::black_box;
use std::time::Duration;
use trainer::environment::TrainEnv;
use trainer::environment::gym::GymEnv;

fn gym_steps(c: &mut Criterion) {
    let mut group = c.benchmark_group("gym_step");
    group.throughput(Throughput::Elements(1));
    for id in ["Pendulum-v1", "HalfCheetah-v5"] {
        let mut env = GymEnv::make(id).expect("the Gymnasium setup of the README");
        let spec = env.spec();
        let mut obs = vec![0.0f32; spec.obs_dim];
        let action = vec![0.0f32; spec.act_dim];
        env.reset(Some(0), &mut obs).unwrap();
        group.bench_function(BenchmarkId::new("rust", id), |b| {
            b.iter(|| {
                let step = env.step(black_box(&action), &mut obs).unwrap();
                if step.done() {
                    env.reset(None, &mut obs).unwrap();
                }
                black_box(step.reward)
            })
        });
        group.bench_function(BenchmarkId::new("python", id), |b| {
            b.iter_custom(|n| Duration::from_secs_f64(GymEnv::python_loop_seconds(id, n).unwrap()))
        });
    }
    group.finish();
}

criterion_group!(benches, gym_steps);
criterion_main!(benches);
