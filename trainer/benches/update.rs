//! The DDPG update step (critic + actor + soft updates) at reference shapes of state
//! networks and at the `pixels` and `drq` presets' (bench/torch_pixels_update.py and
//! bench/torch_drq_update.py time PyTorch on the same), and the single-core sgemm peak of the same GEMM crate, so that the update's share of
//! the peak can be read off.

mod peak;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;
use trainer::agent::Agent;
use trainer::config::{Config, Preset};
use trainer::replay::Batch;

/// Floating-point operations of one DDPG update: nine products of the batch with a layer's
/// weights for the big layers (target actor and critic, critic forward and two backward
/// products, actor forward, critic forward, actor two backward products), counted per layer.
pub fn update_flops(obs: usize, act: usize, hidden: &[usize], batch: usize) -> f64 {
    let (h1, h2) = (hidden[0] as f64, hidden[1] as f64);
    let (o, a, b) = (obs as f64, act as f64, batch as f64);
    let actor_fwd = o * h1 + h1 * h2 + h2 * a;
    let critic_fwd = o * h1 + (h1 + a) * h2 + h2;
    // Backward with parameter gradients: dW and dX per layer (no dX for the first layer).
    let actor_bwd = actor_fwd + h1 * h2 + h2 * a;
    let critic_bwd = critic_fwd + h1 * h2 + h2;
    // The actor step's pass through the critic: output layer and the action rows only.
    let critic_to_action = h2 + h2 * a;
    2.0 * b * (2.0 * actor_fwd + 3.0 * critic_fwd + critic_bwd + actor_bwd + critic_to_action)
}

fn filled_batch(batch: usize, obs: usize, act: usize) -> Batch {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut b = Batch::new(batch, obs, act);
    for v in b.obs.iter_mut().chain(&mut b.next_obs) {
        *v = rng.random_range(-1.0..1.0);
    }
    for v in b.actions.iter_mut() {
        *v = rng.random_range(-1.0..1.0);
    }
    for v in b.rewards.iter_mut() {
        *v = rng.random_range(-10.0..0.0);
    }
    b
}

fn update_step(c: &mut Criterion) {
    let _ftz = trainer::nn::flush_denormals();
    let mut group = c.benchmark_group("ddpg_update");
    for (obs, act, hidden, batch) in [
        (17, 6, [400, 300], 64),
        (17, 6, [256, 256], 256),
        (17, 6, [64, 64], 64),
        (17, 6, [400, 300], 256),
        (3, 1, [400, 300], 256),
        (3, 1, [64, 64], 100),
    ] {
        let mut cfg = Config::preset(Preset::Zoo);
        cfg.actor_hidden = hidden.to_vec();
        cfg.critic_hidden = hidden.to_vec();
        cfg.batch_size = batch;
        let b = filled_batch(batch, obs, act);
        group.throughput(Throughput::Elements(
            update_flops(obs, act, &hidden, batch) as u64
        ));
        for threads in [1, 2] {
            let mut agent = Agent::new(&cfg, obs, act);
            agent.set_threads(threads);
            let id = format!(
                "obs{obs}_act{act}_{}-{}_batch{batch}_threads{threads}",
                hidden[0], hidden[1]
            );
            group.bench_function(BenchmarkId::from_parameter(id), |bench| {
                bench.iter(|| black_box(agent.update(black_box(&b))))
            });
        }
    }
    group.finish();
}

/// The pixel presets' updates, one action (pendulum): `pixels` (actor and critic each behind
/// their own encoder of three 3x3 stride-2 convolutions of 32 filters, batch norm throughout,
/// 200-200 heads, batch 16) and `drq` (one encoder of the same convolutions shared by the actor
/// and two critics, random shifts of 4 pixels, DrQ-v2's 50-wide trunk in front of 200-200
/// heads, batch 256).
fn pixel_update_step(c: &mut Criterion) {
    let _ftz = trainer::nn::flush_denormals();
    let mut group = c.benchmark_group("ddpg_update");
    let (obs, act) = (trainer::pixels::STACKED_LEN, 1);
    for preset in [Preset::Pixels, Preset::Drq] {
        let cfg = Config::preset(preset);
        // An update at batch 256 takes 0.1-0.2 s: ten samples of it, criterion's 100 of the rest.
        group.sample_size(if cfg.batch_size > 64 { 10 } else { 100 });
        let mut b = filled_batch(cfg.batch_size, obs, act);
        for v in b.obs.iter_mut().chain(&mut b.next_obs) {
            *v = (*v + 1.0) / 2.0;
        }
        for threads in [1, 2] {
            let mut agent = Agent::new(&cfg, obs, act);
            agent.set_threads(threads);
            let id = format!(
                "{}_64x64x9_batch{}_threads{threads}",
                preset.name(),
                cfg.batch_size
            );
            group.bench_function(BenchmarkId::from_parameter(id), |bench| {
                bench.iter(|| black_box(agent.update(black_box(&b))))
            });
        }
    }
    group.finish();
}

criterion_group!(benches, update_step, pixel_update_step, peak::sgemm_peak);
criterion_main!(benches);
