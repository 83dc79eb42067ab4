//! Layer norm over each row of a matrix (Ba, Kiros and Hinton 2016): every sample's features
//! normalised by their own mean and variance, then scaled and shifted per feature. Unlike
//! batch norm it has no running statistics: acting and training normalise alike, which is
//! what lets DrQ-v2's trunk bound the heads' inputs from pixels whatever the batch.

use super::gemm::Real;

/// Layer norm's variance floor: the policy file's, which the microcontroller uses too.
pub const LN_EPS: f64 = policy_core::format::LAYER_NORM_EPS as f64;

/// One layer norm's buffers for a fixed batch: the normalised values and each row's inverse
/// standard deviation, kept for the backward pass.
#[derive(Clone, Debug)]
pub(super) struct LnBuffers<T> {
    xhat: Vec<T>,
    inv_std: Vec<T>,
}

impl<T: Real> LnBuffers<T> {
    pub(super) fn new(batch: usize, n: usize) -> Self {
        LnBuffers {
            xhat: vec![T::zero(); batch * n],
            inv_std: vec![T::zero(); batch],
        }
    }
}

/// `z = gamma (z - mean) / sqrt(var + eps) + beta` per row of `z` (rows of `gamma.len()`),
/// with the biased variance, as PyTorch has it.
pub(super) fn layer_norm_forward<T: Real>(
    z: &mut [T],
    buf: &mut LnBuffers<T>,
    gamma: &[T],
    beta: &[T],
) {
    let n = gamma.len();
    let width = T::of(n as f64);
    let eps = T::of(LN_EPS);
    for ((row, xhat), inv_std) in z
        .chunks_exact_mut(n)
        .zip(buf.xhat.chunks_exact_mut(n))
        .zip(&mut buf.inv_std)
    {
        let mean = row.iter().copied().sum::<T>() / width;
        let var = row.iter().map(|v| (*v - mean) * (*v - mean)).sum::<T>() / width;
        *inv_std = (var + eps).sqrt().recip();
        for (((v, x), g), b) in row.iter_mut().zip(xhat.iter_mut()).zip(gamma).zip(beta) {
            *x = (*v - mean) * *inv_std;
            *v = *g * *x + *b;
        }
    }
}

/// Turns `d` (dLoss/dOutput of the last [`layer_norm_forward`]) into dLoss/dInput in place,
/// writing the gradients of `gamma` and `beta` (overwriting) where given:
/// `dz = inv_std (dx - mean(dx) - xhat mean(dx xhat))` with `dx = gamma d`.
pub(super) fn layer_norm_backward<T: Real>(
    d: &mut [T],
    buf: &LnBuffers<T>,
    gamma: &[T],
    grads: Option<(&mut [T], &mut [T])>,
) {
    let n = gamma.len();
    if let Some((dg, db)) = grads {
        dg.fill(T::zero());
        db.fill(T::zero());
        for (row, xhat) in d.chunks_exact(n).zip(buf.xhat.chunks_exact(n)) {
            for (((g, b), dv), x) in dg.iter_mut().zip(db.iter_mut()).zip(row).zip(xhat) {
                *g += *dv * *x;
                *b += *dv;
            }
        }
    }
    let width = T::of(n as f64);
    for ((row, xhat), inv_std) in d
        .chunks_exact_mut(n)
        .zip(buf.xhat.chunks_exact(n))
        .zip(&buf.inv_std)
    {
        let (mut sum, mut sum_x) = (T::zero(), T::zero());
        for ((dv, x), g) in row.iter().zip(xhat).zip(gamma) {
            sum += *g * *dv;
            sum_x += *g * *dv * *x;
        }
        let (mean, mean_x) = (sum / width, sum_x / width);
        for ((dv, x), g) in row.iter_mut().zip(xhat).zip(gamma) {
            *dv = *inv_std * (*g * *dv - mean - *x * mean_x);
        }
    }
}
