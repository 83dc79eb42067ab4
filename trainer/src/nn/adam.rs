//! Adam (Kingma and Ba 2014) over a flat parameter vector, and Polyak averaging.

use super::gemm::Real;
use serde::{Deserialize, Serialize};

/// Adam's state for one parameter vector: first and second moments and the step count.
///
/// ```
/// use trainer::nn::Adam;
/// let mut opt = Adam::new(1, 0.1);
/// let mut p = vec![1.0f32];
/// opt.step(&mut p, &[1.0]);
/// assert!((p[0] - 0.9).abs() < 1e-6); // the first step moves by lr
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Adam<T> {
    /// Learning rate.
    pub lr: f64,
    /// First-moment decay (0.9).
    pub beta1: f64,
    /// Second-moment decay (0.999).
    pub beta2: f64,
    /// Denominator floor (1e-8, PyTorch's default).
    pub eps: f64,
    m: Vec<T>,
    v: Vec<T>,
    t: u64,
}

impl<T: Real> Adam<T> {
    /// Adam with the usual betas (0.9, 0.999) and eps 1e-8 for `n` parameters.
    pub fn new(n: usize, lr: f64) -> Self {
        Adam {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            m: vec![T::zero(); n],
            v: vec![T::zero(); n],
            t: 0,
        }
    }

    /// One update of `params` along `grads` (PyTorch's bias-corrected form).
    pub fn step(&mut self, params: &mut [T], grads: &[T]) {
        self.step_on(params, grads, false);
    }

    /// The first moment: after the first step, `(1 - beta1)` times that step's gradient.
    ///
    /// ```
    /// let mut opt = trainer::nn::Adam::new(1, 0.1);
    /// opt.step(&mut [1.0f64], &[2.0]);
    /// assert!((opt.first_moment()[0] - 0.1 * 2.0).abs() < 1e-12);
    /// ```
    pub fn first_moment(&self) -> &[T] {
        &self.m
    }

    /// [`Adam::step`], with each half of the parameters on its own thread of the current
    /// rayon pool when `parallel`. Every parameter's update is the same either way.
    pub fn step_on(&mut self, params: &mut [T], grads: &[T], parallel: bool) {
        assert_eq!(params.len(), self.m.len());
        assert_eq!(grads.len(), self.m.len());
        self.t += 1;
        let (b1, b2) = (T::of(self.beta1), T::of(self.beta2));
        let t = self.t as i32;
        let step = T::of(self.lr / (1.0 - self.beta1.powi(t)));
        let bc2_sqrt = T::of((1.0 - self.beta2.powi(t)).sqrt());
        let eps = T::of(self.eps);
        let (one_b1, one_b2) = (T::one() - b1, T::one() - b2);
        let update = |params: &mut [T], grads: &[T], m: &mut [T], v: &mut [T]| {
            for (((p, g), m), v) in params.iter_mut().zip(grads).zip(m).zip(v) {
                *m = b1 * *m + one_b1 * *g;
                *v = b2 * *v + one_b2 * *g * *g;
                *p -= step * *m / (v.sqrt() / bc2_sqrt + eps);
            }
        };
        if parallel {
            let mid = params.len() / 2;
            let (p0, p1) = params.split_at_mut(mid);
            let (g0, g1) = grads.split_at(mid);
            let (m0, m1) = self.m.split_at_mut(mid);
            let (v0, v1) = self.v.split_at_mut(mid);
            rayon::join(|| update(p0, g0, m0, v0), || update(p1, g1, m1, v1));
        } else {
            update(params, grads, &mut self.m, &mut self.v);
        }
    }

    /// Steps taken.
    pub fn steps(&self) -> u64 {
        self.t
    }
}

/// Polyak averaging of a target network: `target <- tau * online + (1 - tau) * target`.
///
/// ```
/// let mut target = vec![0.0f32, 10.0];
/// trainer::nn::soft_update(&mut target, &[1.0, 0.0], 0.1);
/// assert_eq!(target, vec![0.1, 9.0]);
/// ```
pub fn soft_update<T: Real>(target: &mut [T], online: &[T], tau: f64) {
    assert_eq!(target.len(), online.len());
    let (tau, keep) = (T::of(tau), T::of(1.0 - tau));
    for (t, o) in target.iter_mut().zip(online) {
        *t = keep * *t + tau * *o;
    }
}
