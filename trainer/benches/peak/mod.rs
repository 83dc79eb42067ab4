//! The single-core sgemm peak of the GEMM crate the networks use, measured beside the update
//! and convolution benchmarks so that their GFLOP/s read as a share of it.

use criterion::{BenchmarkId, Criterion, Throughput};
use trainer::nn::gemm::{Op, matmul};

/// 512 x 512 x 512, one thread: `sgemm/512`, its `thrpt` in GFLOP/s.
pub fn sgemm_peak(c: &mut Criterion) {
    let mut group = c.benchmark_group("sgemm");
    let n = 512usize;
    let a = vec![0.5f32; n * n];
    let b = vec![0.25f32; n * n];
    let mut out = vec![0.0f32; n * n];
    group.throughput(Throughput::Elements((2 * n * n * n) as u64));
    group.bench_function(BenchmarkId::from_parameter(n), |bench| {
        bench.iter(|| matmul(&mut out, 0.0, Op::N(&a), Op::N(&b), (n, n, n)))
    });
    group.finish();
}
