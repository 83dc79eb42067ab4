//! Host inference time per action: policy-core's int8 and f32 paths against the trainer's
//! float actor, for 64-64 and 400-300 actors on pendulum-sized inputs.

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use policy_core::{Policy, Scratch, ScratchF32};
use std::hint::black_box;
use trainer::agent::Agent;
use trainer::config::{Config, Preset};
use trainer::export::{FoldedActor, quantize};

fn inference(c: &mut Criterion) {
    let _ftz = trainer::nn::flush_denormals();
    let mut group = c.benchmark_group("act");
    for hidden in [[64usize, 64], [400, 300]] {
        let mut cfg = Config::preset(Preset::Zoo);
        cfg.actor_hidden = hidden.to_vec();
        let mut agent = Agent::new(&cfg, 3, 1);
        let folded = FoldedActor::from_agent(agent.state(), None);
        let calibration: Vec<Vec<f32>> = (0..256)
            .map(|i| {
                let t = i as f32 * 0.1;
                vec![t.cos(), t.sin(), (i % 17) as f32 - 8.0]
            })
            .collect();
        let bytes = quantize(&folded, &calibration, "pendulum", &[-2.0], &[2.0], true);
        let policy = Policy::<4, 512>::load(&bytes).unwrap();
        let obs = [0.6f32, -0.8, 1.5];
        let name = format!("{}-{}", hidden[0], hidden[1]);
        let mut scratch = Scratch::<512>::new();
        let mut scratch_f32 = ScratchF32::<512>::new();
        let mut action = [0.0f32];
        group.bench_function(BenchmarkId::new("policy_core_int8", &name), |b| {
            b.iter(|| policy.act(black_box(&obs), &mut scratch, &mut action))
        });
        group.bench_function(BenchmarkId::new("policy_core_f32", &name), |b| {
            b.iter(|| policy.act_f32(black_box(&obs), &mut scratch_f32, &mut action))
        });
        group.bench_function(BenchmarkId::new("trainer_float_actor", &name), |b| {
            b.iter(|| agent.act(black_box(&obs), &mut action))
        });
    }
    group.finish();
}

criterion_group!(benches, inference);
criterion_main!(benches);
