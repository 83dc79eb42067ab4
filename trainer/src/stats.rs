//! Statistics across seeds, as rliable (Agarwal et al. 2021, "Deep RL at the edge of the
//! statistical precipice") defines them: the interquartile mean (IQM) as the headline figure,
//! with a 95% percentile interval from a stratified bootstrap over runs; the median, the
//! mean with its standard error and the worst run beside it; and score distributions
//! (performance profiles).
//!
//! Not here: reading runs ([`crate::report`] does) or drawing anything ([`crate::plot`]).
//!
//! ```
//! use trainer::stats::{iqm, bootstrap_interval};
//! let returns = [-150.0, -160.0, -170.0, -420.0];
//! assert_eq!(iqm(&returns), -165.0); // the middle two of four
//! let ci = bootstrap_interval(&[&returns], iqm, 2_000, 0);
//! assert!(ci.low <= -165.0 && -165.0 <= ci.high);
//! ```

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

/// Bootstrap resamples for a table's intervals: rliable's default (`reps=50000`).
pub const TABLE_REPS: usize = 50_000;
/// Bootstrap resamples at each point of a learning curve's band: a curve has hundreds of
/// points, and 2,000 resamples move a 95% bound by well under its width.
pub const CURVE_REPS: usize = 2_000;
/// The interval's coverage.
pub const CONFIDENCE: f64 = 0.95;

/// The mean and population standard deviation (both 0 for no values): an evaluation's over
/// its episodes, `trainer compare`'s over seeds.
///
/// ```
/// assert_eq!(trainer::stats::mean_std(&[1.0, 3.0]), (2.0, 1.0));
/// assert_eq!(trainer::stats::mean_std(&[]), (0.0, 0.0));
/// ```
pub fn mean_std(values: &[f64]) -> (f64, f64) {
    let n = values.len().max(1) as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
    (mean, var.sqrt())
}

/// The mean and its standard error, `s / sqrt(n)` with the sample standard deviation `s`
/// (n - 1 in its denominator; the error is 0 for fewer than two values).
///
/// ```
/// let (mean, se) = trainer::stats::mean_standard_error(&[1.0, 2.0, 3.0]);
/// assert_eq!(mean, 2.0);
/// assert!((se - 1.0 / 3f64.sqrt()).abs() < 1e-15);
/// ```
pub fn mean_standard_error(values: &[f64]) -> (f64, f64) {
    let (mean, _) = mean_std(values);
    let n = values.len();
    if n < 2 {
        return (mean, 0.0);
    }
    let var = values.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / (n - 1) as f64;
    (mean, (var / n as f64).sqrt())
}

fn sorted(values: &[f64]) -> Vec<f64> {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    v
}

/// The median (the mean of the middle two for an even count; NaN for none).
///
/// ```
/// assert_eq!(trainer::stats::median(&[3.0, 1.0, 2.0]), 2.0);
/// assert_eq!(trainer::stats::median(&[4.0, 1.0, 2.0, 3.0]), 2.5);
/// ```
pub fn median(values: &[f64]) -> f64 {
    quantile(&sorted(values), 0.5)
}

/// The interquartile mean: the mean of the values left after the lowest and the highest
/// `floor(n / 4)` are cut, which is rliable's `scipy.stats.trim_mean(x, 0.25)` (for fewer
/// than four values nothing is cut, and it is the mean; NaN for none).
///
/// ```
/// use trainer::stats::iqm;
/// assert_eq!(iqm(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]), 4.5); // mean of 3, 4, 5, 6
/// assert_eq!(iqm(&[10.0, 0.0, 2.0]), 4.0);
/// ```
pub fn iqm(values: &[f64]) -> f64 {
    let v = sorted(values);
    let cut = v.len() / 4;
    let middle = &v[cut..v.len() - cut];
    middle.iter().sum::<f64>() / middle.len() as f64
}

/// The `q` quantile of sorted values with linear interpolation between order statistics
/// (numpy's default, which rliable's percentile intervals use); NaN for none.
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let Some(last) = sorted.len().checked_sub(1) else {
        return f64::NAN;
    };
    let pos = q * last as f64;
    let below = pos.floor() as usize;
    let above = (below + 1).min(last);
    sorted[below] + (pos - below as f64) * (sorted[above] - sorted[below])
}

/// A confidence interval.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Interval {
    /// Lower bound.
    pub low: f64,
    /// Upper bound.
    pub high: f64,
}

/// The [`CONFIDENCE`] percentile interval of `statistic` over `reps` stratified bootstrap
/// resamples: each resample draws, within every stratum (a task), as many runs as it has,
/// with replacement, and applies `statistic` to all the drawn runs together (rliable's
/// `StratifiedBootstrap`). One stratum is the plain bootstrap. Deterministic for a `seed`.
///
/// ```
/// use trainer::stats::{bootstrap_interval, iqm};
/// // Two runs: a resample is (a, a), (a, b), (b, a) or (b, b), so the 2.5% and 97.5%
/// // points are the runs themselves.
/// let ci = bootstrap_interval(&[&[1.0, 3.0]], iqm, 10_000, 7);
/// assert_eq!((ci.low, ci.high), (1.0, 3.0));
/// ```
pub fn bootstrap_interval(
    strata: &[&[f64]],
    statistic: fn(&[f64]) -> f64,
    reps: usize,
    seed: u64,
) -> Interval {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let total: usize = strata.iter().map(|s| s.len()).sum();
    let mut sample = Vec::with_capacity(total);
    let mut estimates: Vec<f64> = (0..reps)
        .map(|_| {
            sample.clear();
            for stratum in strata {
                for _ in 0..stratum.len() {
                    sample.push(stratum[rng.random_range(0..stratum.len())]);
                }
            }
            statistic(&sample)
        })
        .collect();
    estimates.sort_by(f64::total_cmp);
    let tail = (1.0 - CONFIDENCE) / 2.0;
    Interval {
        low: quantile(&estimates, tail),
        high: quantile(&estimates, 1.0 - tail),
    }
}

/// A performance profile (rliable's score distribution): for each threshold, the fraction of
/// runs whose score is above it.
///
/// ```
/// let p = trainer::stats::performance_profile(&[1.0, 2.0, 3.0, 4.0], &[0.0, 2.0, 4.0]);
/// assert_eq!(p, vec![1.0, 0.5, 0.0]);
/// ```
pub fn performance_profile(scores: &[f64], thresholds: &[f64]) -> Vec<f64> {
    thresholds
        .iter()
        .map(|&t| scores.iter().filter(|&&s| s > t).count() as f64 / scores.len().max(1) as f64)
        .collect()
}
