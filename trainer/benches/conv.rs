//! The pixel encoder's convolutions, layer by layer and pass by pass (forward, weights'
//! gradient, input's gradient), at one thread and two, beside the single-core sgemm peak of
//! the GEMM crate measured in the same run: criterion's `thrpt` reads as GFLOP/s
//! (`Gelem/s`, one element per floating-point operation).
//!
//! ```sh
//! cargo bench -p trainer --bench conv
//! ```

mod peak;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;
use trainer::nn::conv::ConvScratch;
use trainer::nn::encoder::Encoder;

/// The minibatch of the `drq` preset (DrQ-v2's batch size, Yarats et al. 2021).
const BATCH: usize = 256;

fn convolutions(c: &mut Criterion) {
    let _ftz = trainer::nn::flush_denormals();
    let encoder = Encoder::paper([64, 64, 9], true).expect("the paper's encoder");
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .expect("a pool of two threads");
    for (i, conv) in encoder.layers.iter().enumerate() {
        let mut group = c.benchmark_group(format!("conv_layer{}", i + 1));
        group.sample_size(20);
        let params: Vec<f32> = conv.init_params(&mut rng);
        let x: Vec<f32> = (0..BATCH * conv.input_len())
            .map(|_| rng.random_range(0.0..1.0))
            .collect();
        let dy: Vec<f32> = (0..BATCH * conv.output_len())
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let mut y = vec![0.0f32; BATCH * conv.output_len()];
        let mut d_params = vec![0.0f32; conv.n_params()];
        let mut dx = vec![0.0f32; BATCH * conv.input_len()];
        let flops = (2 * BATCH * conv.positions() * conv.patch_len() * conv.filters) as u64;
        group.throughput(Throughput::Elements(flops));
        for threads in [1, 2] {
            let mut scratch = ConvScratch::new(conv, BATCH);
            scratch.set_parallel(threads == 2);
            let id = |pass: &str| {
                BenchmarkId::from_parameter(format!("{pass}_batch{BATCH}_threads{threads}"))
            };
            group.bench_function(id("forward"), |b| {
                b.iter(|| {
                    pool.install(|| conv.forward(&params, black_box(&x), &mut scratch, &mut y))
                })
            });
            group.bench_function(id("weight_grad"), |b| {
                b.iter(|| {
                    pool.install(|| {
                        conv.backward(
                            &params,
                            &x,
                            &mut scratch,
                            black_box(&dy),
                            Some(&mut d_params),
                            None,
                        )
                    })
                })
            });
            if i > 0 {
                group.bench_function(id("input_grad"), |b| {
                    b.iter(|| {
                        pool.install(|| {
                            conv.backward(
                                &params,
                                &x,
                                &mut scratch,
                                black_box(&dy),
                                None,
                                Some(&mut dx),
                            )
                        })
                    })
                });
            }
        }
        group.finish();
    }
}

criterion_group!(benches, peak::sgemm_peak, convolutions);
criterion_main!(benches);
