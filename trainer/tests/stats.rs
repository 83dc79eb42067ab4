//! The report's statistics against hand-computed cases and rliable's definitions (Agarwal
//! et al. 2021): the IQM is `scipy.stats.trim_mean(x, 0.25)`, the interval a percentile
//! interval over a stratified bootstrap, a performance profile the fraction of runs above
//! each threshold.

use trainer::stats::{bootstrap_interval, iqm, mean_standard_error, median, performance_profile};

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

#[test]
fn iqm_is_the_mean_of_what_is_left_after_cutting_a_quarter_from_each_end() {
    // n = 10: floor(10 / 4) = 2 cut from each end, the mean of the middle six.
    let ten: Vec<f64> = (1..=10).map(f64::from).collect();
    assert_eq!(iqm(&ten), 5.5);
    // Outliers at both ends do not move it.
    let wild = [-1000.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 1000.0];
    assert_eq!(iqm(&wild), (2.0 + 3.0 + 4.0 + 5.0 + 6.0 + 7.0) / 6.0);
    // n = 5 cuts one from each end, whatever the order.
    assert_eq!(iqm(&[100.0, 2.0, 1.0, 4.0, 3.0]), 3.0);
    // n = 4 cuts one; n = 3 cuts none (scipy's int(0.25 * n)).
    assert_eq!(iqm(&[1.0, 2.0, 4.0, 100.0]), 3.0);
    assert_eq!(iqm(&[1.0, 2.0, 6.0]), 3.0);
    // RLtools' five Pendulum TD3 seeds: cut the best and the worst, average the rest.
    let rltools = [-144.3, -194.4, -208.7, -168.8, -182.6];
    assert!((iqm(&rltools) - (-194.4 - 168.8 - 182.6) / 3.0).abs() < 1e-12);
}

#[test]
fn median_and_standard_error_match_hand_computation() {
    let v = [2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0];
    assert_eq!(median(&v), 4.5);
    let (mean, se) = mean_standard_error(&v);
    assert_eq!(mean, 5.0);
    // Sample variance 32 / 7; the standard error is its root over sqrt(8).
    assert!((se - (32.0f64 / 7.0).sqrt() / 8f64.sqrt()).abs() < 1e-14);
    assert_eq!(mean_standard_error(&[3.0]), (3.0, 0.0));
}

#[test]
fn bootstrap_intervals_match_the_exact_resampling_distribution() {
    // One run: every resample is that run.
    let one = bootstrap_interval(&[&[-160.0]], iqm, 1_000, 0);
    assert_eq!((one.low, one.high), (-160.0, -160.0));
    // Three runs 0, 1, 2: the resample mean is 0 or 2 with probability 1/27 each (> 2.5%), so
    // the 95% percentile interval is exactly [0, 2].
    let three = bootstrap_interval(&[&[0.0, 1.0, 2.0]], iqm, 20_000, 1);
    assert_eq!((three.low, three.high), (0.0, 2.0));
    // Ten runs 0..9: the resample mean has standard deviation sigma / sqrt(10) with the
    // population sigma = sqrt(8.25); the interval is about 4.5 +- 1.96 * 0.908.
    let ten: Vec<f64> = (0..10).map(f64::from).collect();
    let ci = bootstrap_interval(&[&ten], mean, 50_000, 2);
    let half = 1.96 * (8.25f64 / 10.0).sqrt();
    assert!((ci.low - (4.5 - half)).abs() < 0.15, "{ci:?}");
    assert!((ci.high - (4.5 + half)).abs() < 0.15, "{ci:?}");
    // Stratified: runs are drawn within each task, so two tasks of one run each always give
    // both runs (a plain bootstrap over the pair would give [1, 3]).
    let strata = bootstrap_interval(&[&[1.0], &[3.0]], iqm, 1_000, 3);
    assert_eq!((strata.low, strata.high), (2.0, 2.0));
    let pooled = bootstrap_interval(&[&[1.0, 3.0]], iqm, 10_000, 3);
    assert_eq!((pooled.low, pooled.high), (1.0, 3.0));
    // Deterministic for a seed.
    assert_eq!(
        bootstrap_interval(&[&ten], iqm, 5_000, 9),
        bootstrap_interval(&[&ten], iqm, 5_000, 9)
    );
}

#[test]
fn a_performance_profile_counts_runs_strictly_above_each_threshold() {
    let scores = [-200.0, -150.0, -150.0, -100.0];
    assert_eq!(
        performance_profile(&scores, &[-250.0, -200.0, -150.0, -120.0, -100.0]),
        vec![1.0, 0.75, 0.25, 0.25, 0.0]
    );
}
