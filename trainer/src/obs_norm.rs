//! Running observation normalisation (Stable-Baselines3's `VecNormalize` for observations):
//! `clip((o - mean) / sqrt(var + 1e-8), -10, 10)` with statistics updated on every collected
//! observation. The statistics are saved with the run and folded into the exported policy.

use serde::{Deserialize, Serialize};

/// Variance floor inside the square root (VecNormalize's epsilon).
pub const EPSILON: f64 = 1e-8;
/// Normalised observations are clipped to this magnitude (VecNormalize's clip_obs).
pub const CLIP: f64 = 10.0;

/// Running mean and variance per component (Chan et al.'s parallel update, one sample at a time).
///
/// ```
/// use trainer::obs_norm::RunningMeanStd;
/// let mut rms = RunningMeanStd::new(1);
/// for x in [1.0f32, 2.0, 3.0] { rms.update(&[x]); }
/// assert!((rms.mean()[0] - 2.0).abs() < 1e-3);
/// let mut o = [4.0f32];
/// rms.normalize(&mut o);
/// assert!(o[0] > 1.0);
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunningMeanStd {
    mean: Vec<f64>,
    var: Vec<f64>,
    count: f64,
}

impl RunningMeanStd {
    /// Fresh statistics (mean 0, variance 1, a tiny prior count as in SB3).
    pub fn new(dim: usize) -> Self {
        RunningMeanStd {
            mean: vec![0.0; dim],
            var: vec![1.0; dim],
            count: 1e-4,
        }
    }

    /// Folds in one observation.
    pub fn update(&mut self, x: &[f32]) {
        let total = self.count + 1.0;
        for ((m, v), x) in self.mean.iter_mut().zip(&mut self.var).zip(x) {
            let delta = f64::from(*x) - *m;
            let new_mean = *m + delta / total;
            let m2 = *v * self.count + delta * delta * self.count / total;
            *m = new_mean;
            *v = m2 / total;
        }
        self.count = total;
    }

    /// Normalises in place.
    pub fn normalize(&self, x: &mut [f32]) {
        for ((x, m), v) in x.iter_mut().zip(&self.mean).zip(&self.var) {
            *x = ((f64::from(*x) - m) / (v + EPSILON).sqrt()).clamp(-CLIP, CLIP) as f32;
        }
    }

    /// Means.
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }

    /// Variances.
    pub fn var(&self) -> &[f64] {
        &self.var
    }
}
