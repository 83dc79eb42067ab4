//! Batch norm over the rows of a matrix (Ioffe and Szegedy 2015): per column, the mean and
//! variance of the batch (training) or running statistics (acting). A dense layer's columns
//! are its features; a convolution's are its filters, its rows every image's positions.

use super::gemm::Real;
use super::mlp::{BN_EPS, Norm, join};
use multiversion::multiversion;

/// One batch norm's buffers: normalised values, per-feature statistics and the sums its
/// backward pass needs, so that no pass allocates.
#[derive(Clone, Debug)]
pub(super) struct BnBuffers<T> {
    xhat: Vec<T>,
    inv_std: Vec<T>,
    mean: Vec<T>,
    sum_d: Vec<T>,
    sum_dx: Vec<T>,
    /// Per-half sums of the two-half passes ([`batch_norm_relu_forward`]), four rows of n.
    halves: Vec<T>,
}

impl<T: Real> BnBuffers<T> {
    pub(super) fn new(batch: usize, n: usize) -> Self {
        BnBuffers {
            xhat: vec![T::zero(); batch * n],
            inv_std: vec![T::zero(); n],
            mean: vec![T::zero(); n],
            sum_d: vec![T::zero(); n],
            sum_dx: vec![T::zero(); n],
            halves: vec![T::zero(); 4 * n],
        }
    }

    /// Takes the mean and the inverse standard deviation from running statistics `s`
    /// (`[means | variances]`).
    fn use_running(&mut self, s: &[T]) {
        let n = self.mean.len();
        let eps = T::of(BN_EPS);
        self.mean.copy_from_slice(&s[..n]);
        for (inv, var) in self.inv_std.iter_mut().zip(&s[n..2 * n]) {
            *inv = T::one() / (*var + eps).sqrt();
        }
    }

    /// From the batch's mean and its centred sums of squares over `rows` rows (held in
    /// `inv_std` until now): moves the running statistics towards them if `stats` asks, then
    /// turns the sums into the inverse standard deviation.
    fn settle(&mut self, stats: StatsUse<'_, T>, rows: usize) {
        let n = self.mean.len();
        let eps = T::of(BN_EPS);
        let inv_b = T::one() / T::of(rows as f64);
        if let StatsUse::Update(s, momentum) = stats {
            // The running variance is unbiased, as PyTorch keeps it.
            let unbias = if rows > 1 {
                T::of(rows as f64 / (rows as f64 - 1.0))
            } else {
                T::one()
            };
            let keep = T::one() - momentum;
            let (rm, rv) = s.split_at_mut(n);
            for j in 0..n {
                rm[j] = keep * rm[j] + momentum * self.mean[j];
                rv[j] = keep * rv[j] + momentum * self.inv_std[j] * inv_b * unbias;
            }
        }
        for v in self.inv_std.iter_mut() {
            *v = T::one() / (*v * inv_b + eps).sqrt();
        }
    }
}

/// The running statistics a batch norm layer uses or updates, for the given norm mode.
pub(super) enum StatsUse<'a, T> {
    Update(&'a mut [T], T),
    Ignore,
    Use(&'a [T]),
}

pub(super) fn norm_stats<'a, T: Real>(
    norm: &'a mut Norm<'_, T>,
    at: usize,
    n: usize,
) -> StatsUse<'a, T> {
    match norm {
        Norm::Batch {
            running: Some((stats, momentum)),
        } => StatsUse::Update(&mut stats[at..at + 2 * n], *momentum),
        Norm::Batch { running: None } => StatsUse::Ignore,
        Norm::Running(stats) => StatsUse::Use(&stats[at..at + 2 * n]),
    }
}

/// Normalises `z` (batch x n, in place) per feature into `bn.xhat`, then applies `gamma`
/// and `beta`: `z <- gamma xhat + beta`.
pub(super) fn batch_norm_forward<T: Real>(
    z: &mut [T],
    bn: &mut BnBuffers<T>,
    gamma: &[T],
    beta: &[T],
    stats: StatsUse<'_, T>,
    batch: usize,
) {
    let n = gamma.len();
    let inv_b = T::one() / T::of(batch as f64);
    match stats {
        StatsUse::Use(s) => bn.use_running(s),
        _ => {
            // Two passes (mean, then centred variance) for accuracy; the variance sums
            // accumulate in inv_std until they are inverted.
            bn.mean.fill(T::zero());
            for row in z.chunks_exact(n) {
                for (m, v) in bn.mean.iter_mut().zip(row) {
                    *m += *v;
                }
            }
            bn.mean.iter_mut().for_each(|m| *m *= inv_b);
            centred_squares(z, &bn.mean, &mut bn.inv_std);
            bn.settle(stats, batch);
        }
    }
    for (zr, xr) in z.chunks_exact_mut(n).zip(bn.xhat.chunks_exact_mut(n)) {
        for j in 0..n {
            let xh = (zr[j] - bn.mean[j]) * bn.inv_std[j];
            xr[j] = xh;
            zr[j] = gamma[j] * xh + beta[j];
        }
    }
}

/// Turns `d` = dLoss/dy (batch x n, in place) into dLoss/dz for `y = gamma xhat + beta`,
/// and writes dLoss/dgamma and dLoss/dbeta if asked. With batch statistics the mean and
/// variance depend on z too (Ioffe and Szegedy 2015); with running statistics they do not.
#[allow(clippy::too_many_arguments)]
pub(super) fn batch_norm_backward<T: Real>(
    d: &mut [T],
    bn: &mut BnBuffers<T>,
    gamma: &[T],
    d_gamma: Option<&mut [T]>,
    d_beta: Option<&mut [T]>,
    batch: usize,
    batch_stats: bool,
) {
    let n = gamma.len();
    bn.sum_d.fill(T::zero());
    bn.sum_dx.fill(T::zero());
    for (dr, xr) in d.chunks_exact(n).zip(bn.xhat.chunks_exact(n)) {
        for j in 0..n {
            bn.sum_d[j] += dr[j];
            bn.sum_dx[j] += dr[j] * xr[j];
        }
    }
    if let Some(g) = d_gamma {
        g.copy_from_slice(&bn.sum_dx);
    }
    if let Some(b) = d_beta {
        b.copy_from_slice(&bn.sum_d);
    }
    let inv_b = T::one() / T::of(batch as f64);
    let sums = batch_stats.then_some((&bn.sum_d[..], &bn.sum_dx[..], inv_b));
    normalisation_grad(d, &bn.xhat, gamma, &bn.inv_std, sums);
}

/// Splits `rows` rows of `n` values into the two fixed halves the two-half passes work on.
fn halves_of<T>(v: &mut [T], rows: usize, n: usize) -> (&mut [T], &mut [T]) {
    v[..rows * n].split_at_mut(rows.div_ceil(2) * n)
}

/// Batch norm then ReLU over `rows` rows of `z` (in place): [`batch_norm_forward`] followed by
/// `max(0, .)`, in two passes over the values (the centred variance, then the output) where
/// the separate steps take four, since the column sums come from the layer before (the
/// convolution's, [`super::conv::ConvScratch::column_sums`]). Each pass works on two fixed
/// halves of the rows, side by side if `parallel`, so its bits do not depend on it.
#[allow(clippy::too_many_arguments)]
pub(super) fn batch_norm_relu_forward<T: Real>(
    z: &mut [T],
    bn: &mut BnBuffers<T>,
    gamma: &[T],
    beta: &[T],
    stats: StatsUse<'_, T>,
    rows: usize,
    sums: &[T],
    parallel: bool,
) {
    let n = gamma.len();
    let inv_b = T::one() / T::of(rows as f64);
    match stats {
        StatsUse::Use(s) => bn.use_running(s),
        _ => {
            for (m, s) in bn.mean.iter_mut().zip(sums) {
                *m = *s * inv_b;
            }
            let (v0, v1) = bn.halves[..2 * n].split_at_mut(n);
            let (z0, z1) = halves_of(z, rows, n);
            let mean = &bn.mean[..];
            join(
                parallel,
                || centred_squares(z0, mean, v0),
                || centred_squares(z1, mean, v1),
            );
            for ((t, a), b) in bn.inv_std.iter_mut().zip(&*v0).zip(&*v1) {
                *t = *a + *b;
            }
            bn.settle(stats, rows);
        }
    }
    let (mean, inv_std) = (&bn.mean[..], &bn.inv_std[..]);
    let (x0, x1) = halves_of(&mut bn.xhat, rows, n);
    let (z0, z1) = halves_of(z, rows, n);
    let norm = (mean, inv_std, gamma, beta);
    join(
        parallel,
        || normalise_relu(z0, x0, norm),
        || normalise_relu(z1, x1, norm),
    );
}

/// Back through [`batch_norm_relu_forward`]: turns `d` = dLoss/dy (in place, `rows` rows)
/// into dLoss/dz, given the layer's output `y`, and writes dLoss/dgamma and dLoss/dbeta. Two
/// passes (ReLU's mask with the sums, then the normalisation's gradient) on two fixed halves
/// of the rows, as the forward pass.
#[allow(clippy::too_many_arguments)]
pub(super) fn relu_batch_norm_backward<T: Real>(
    d: &mut [T],
    y: &[T],
    bn: &mut BnBuffers<T>,
    gamma: &[T],
    d_gamma: &mut [T],
    d_beta: &mut [T],
    rows: usize,
    batch_stats: bool,
    parallel: bool,
) {
    let n = gamma.len();
    let half = rows.div_ceil(2) * n;
    let (d0, d1) = halves_of(d, rows, n);
    let (y0, y1) = y[..rows * n].split_at(half);
    let (x0, x1) = bn.xhat[..rows * n].split_at(half);
    let (sums0, sums1) = bn.halves.split_at_mut(2 * n);
    join(
        parallel,
        || masked_sums(d0, y0, x0, sums0),
        || masked_sums(d1, y1, x1, sums1),
    );
    for j in 0..n {
        bn.sum_d[j] = sums0[j] + sums1[j];
        bn.sum_dx[j] = sums0[n + j] + sums1[n + j];
    }
    d_gamma.copy_from_slice(&bn.sum_dx);
    d_beta.copy_from_slice(&bn.sum_d);
    let inv_b = T::one() / T::of(rows as f64);
    let (sum_d, sum_dx, inv_std) = (&bn.sum_d[..], &bn.sum_dx[..], &bn.inv_std[..]);
    let sums = batch_stats.then_some((sum_d, sum_dx, inv_b));
    join(
        parallel,
        || normalisation_grad(d0, x0, gamma, inv_std, sums),
        || normalisation_grad(d1, x1, gamma, inv_std, sums),
    );
}

// The passes of the two-half functions, each over its half's rows of n values: element-wise
// over memory, so built for AVX-512 and AVX2 where the machine has them (at SSE2, the encoder's
// batch norm took 30% of a `pixels` update at batch 16).

/// `acc[j] = sum over rows of (z[j] - mean[j])^2`.
#[multiversion(targets("x86_64+avx512f+avx512vl+fma", "x86_64+avx2+fma"))]
fn centred_squares<T: Real>(z: &[T], mean: &[T], acc: &mut [T]) {
    acc.fill(T::zero());
    for row in z.chunks_exact(mean.len()) {
        for ((a, v), m) in acc.iter_mut().zip(row).zip(mean) {
            let d = *v - *m;
            *a += d * d;
        }
    }
}

/// `xhat = (z - mean) inv_std`, then `z <- max(0, gamma xhat + beta)`.
#[multiversion(targets("x86_64+avx512f+avx512vl+fma", "x86_64+avx2+fma"))]
fn normalise_relu<T: Real>(
    z: &mut [T],
    xhat: &mut [T],
    (mean, inv_std, gamma, beta): (&[T], &[T], &[T], &[T]),
) {
    let n = mean.len();
    for (zr, xr) in z.chunks_exact_mut(n).zip(xhat.chunks_exact_mut(n)) {
        let norm = mean.iter().zip(inv_std).zip(gamma.iter().zip(beta));
        for ((z, x), ((m, inv), (g, b))) in zr.iter_mut().zip(xr.iter_mut()).zip(norm) {
            let xh = (*z - *m) * *inv;
            *x = xh;
            *z = (*g * xh + *b).max(T::zero());
        }
    }
}

/// ReLU's mask on `d` (zero where the output `y` is), and the sums of `d` and `d xhat` into
/// `sums` (`[sum_d | sum_dx]`).
#[multiversion(targets("x86_64+avx512f+avx512vl+fma", "x86_64+avx2+fma"))]
fn masked_sums<T: Real>(d: &mut [T], y: &[T], xhat: &[T], sums: &mut [T]) {
    let n = sums.len() / 2;
    let (sum_d, sum_dx) = sums.split_at_mut(n);
    sum_d.fill(T::zero());
    sum_dx.fill(T::zero());
    let rows = d
        .chunks_exact_mut(n)
        .zip(y.chunks_exact(n))
        .zip(xhat.chunks_exact(n));
    for ((dr, yr), xr) in rows {
        // Zipped rather than indexed, and a select rather than a branch, so that the loop
        // vectorises: indexed, it ran one value at a time (20% of a `pixels` update).
        let values = dr.iter_mut().zip(yr).zip(xr);
        for (((d, y), x), (sd, sdx)) in values.zip(sum_d.iter_mut().zip(sum_dx.iter_mut())) {
            let g = if *y > T::zero() { *d } else { T::zero() };
            *d = g;
            *sd += g;
            *sdx += g * *x;
        }
    }
}

/// dLoss/dz from dLoss/dy for `y = gamma xhat + beta`: through batch statistics if their
/// sums (`sum_d`, `sum_dx`, `1 / rows`) are given, else through fixed statistics.
#[multiversion(targets("x86_64+avx512f+avx512vl+fma", "x86_64+avx2+fma"))]
fn normalisation_grad<T: Real>(
    d: &mut [T],
    xhat: &[T],
    gamma: &[T],
    inv_std: &[T],
    sums: Option<(&[T], &[T], T)>,
) {
    let n = gamma.len();
    for (dr, xr) in d.chunks_exact_mut(n).zip(xhat.chunks_exact(n)) {
        let scales = gamma.iter().zip(inv_std);
        match sums {
            Some((sum_d, sum_dx, inv_b)) => {
                let sums = sum_d.iter().zip(sum_dx);
                for ((d, x), ((g, inv), (sd, sdx))) in dr.iter_mut().zip(xr).zip(scales.zip(sums)) {
                    *d = *g * *inv * (*d - inv_b * *sd - *x * inv_b * *sdx);
                }
            }
            None => {
                for (d, (g, inv)) in dr.iter_mut().zip(scales) {
                    *d *= *g * *inv;
                }
            }
        }
    }
}
