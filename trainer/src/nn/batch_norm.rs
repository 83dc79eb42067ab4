//! Batch norm over the rows of a matrix (Ioffe and Szegedy 2015): per column, the mean and
//! variance of the batch (training) or running statistics (acting). A dense layer's columns
//! are its features; a convolution's are its filters, its rows every image's positions.

use super::gemm::Real;
use super::mlp::{BN_EPS, Norm};

/// One batch norm's buffers: normalised values, per-feature statistics and the sums its
/// backward pass needs, so that no pass allocates.
#[derive(Clone, Debug)]
pub(super) struct BnBuffers<T> {
    xhat: Vec<T>,
    inv_std: Vec<T>,
    mean: Vec<T>,
    sum_d: Vec<T>,
    sum_dx: Vec<T>,
}

impl<T: Real> BnBuffers<T> {
    pub(super) fn new(batch: usize, n: usize) -> Self {
        BnBuffers {
            xhat: vec![T::zero(); batch * n],
            inv_std: vec![T::zero(); n],
            mean: vec![T::zero(); n],
            sum_d: vec![T::zero(); n],
            sum_dx: vec![T::zero(); n],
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
    let eps = T::of(BN_EPS);
    let inv_b = T::one() / T::of(batch as f64);
    match stats {
        StatsUse::Use(s) => {
            bn.mean.copy_from_slice(&s[..n]);
            for (inv, var) in bn.inv_std.iter_mut().zip(&s[n..2 * n]) {
                *inv = T::one() / (*var + eps).sqrt();
            }
        }
        StatsUse::Update(..) | StatsUse::Ignore => {
            // Two passes (mean, then centred variance) for accuracy; the variance sums
            // accumulate in inv_std until they are inverted.
            bn.mean.fill(T::zero());
            for row in z.chunks_exact(n) {
                for (m, v) in bn.mean.iter_mut().zip(row) {
                    *m += *v;
                }
            }
            bn.mean.iter_mut().for_each(|m| *m *= inv_b);
            bn.inv_std.fill(T::zero());
            for row in z.chunks_exact(n) {
                for ((acc, v), m) in bn.inv_std.iter_mut().zip(row).zip(&bn.mean) {
                    let d = *v - *m;
                    *acc += d * d;
                }
            }
            if let StatsUse::Update(s, momentum) = stats {
                // The running variance is unbiased, as PyTorch keeps it.
                let unbias = if batch > 1 {
                    T::of(batch as f64 / (batch as f64 - 1.0))
                } else {
                    T::one()
                };
                let keep = T::one() - momentum;
                let (rm, rv) = s.split_at_mut(n);
                for j in 0..n {
                    rm[j] = keep * rm[j] + momentum * bn.mean[j];
                    rv[j] = keep * rv[j] + momentum * bn.inv_std[j] * inv_b * unbias;
                }
            }
            for v in bn.inv_std.iter_mut() {
                *v = T::one() / (*v * inv_b + eps).sqrt();
            }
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
    for (dr, xr) in d.chunks_exact_mut(n).zip(bn.xhat.chunks_exact(n)) {
        for j in 0..n {
            let scale = gamma[j] * bn.inv_std[j];
            dr[j] = if batch_stats {
                scale * (dr[j] - inv_b * bn.sum_d[j] - xr[j] * inv_b * bn.sum_dx[j])
            } else {
                scale * dr[j]
            };
        }
    }
}
