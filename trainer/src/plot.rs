//! `learning_curve.png`: every training episode's return (with exploration noise) as faint
//! points, and over them the evaluations' mean return (deterministic policy) with the spread
//! of the evaluation episodes, against environment steps; and `trainer eval --q-vs-return`'s
//! plot of the critic's estimates against observed returns; the curves and performance
//! profiles of `trainer compare` and `trainer report`. Text uses the embedded DejaVu
//! Sans, so no system fonts are needed.

use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use std::path::Path;

/// One evaluation: steps so far, mean and standard deviation of the return.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EvalPoint {
    /// Environment steps at the evaluation.
    pub step: u64,
    /// Mean return.
    pub mean: f64,
    /// Standard deviation of the returns.
    pub std: f64,
}

/// One finished training episode: steps at its end and its return.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpisodePoint {
    /// Environment steps when it ended.
    pub step: u64,
    /// Its return.
    pub ret: f64,
}

/// The step axis of a run's own curves: its agent steps.
pub const ENVIRONMENT_STEPS: &str = "environment steps";

/// An environment-step axis label: `250k` rather than `250000.0`.
fn steps_label(steps: &f64) -> String {
    match *steps {
        s if s >= 1e6 => format!("{}M", s / 1e6),
        s if s >= 1e3 => format!("{}k", s / 1e3),
        s => format!("{s}"),
    }
}

/// A return against environment steps chart.
type StepsChart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Every plot's legend: the series' labels in a framed box at `position`.
fn legend<'a, 'b: 'a>(
    chart: &mut StepsChart<'a, 'b>,
    position: SeriesLabelPosition,
) -> Result<(), String> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .position(position)
        .draw()
        .map_err(|e| e.to_string())
}

/// The frame of both step-axis plots: a 900 x 500 PNG at `path` with steps `0..max_step`
/// across (counted as `x_desc` says) and the returns in `lo..hi` (widened by
/// [`axis_range`]) up, the series that `draw` adds, and their legend in the lower right.
fn steps_chart(
    path: &Path,
    title: &str,
    (x_desc, y_desc): (&str, &str),
    max_step: f64,
    (lo, hi): (f64, f64),
    draw: impl FnOnce(&mut StepsChart<'_, '_>) -> Result<(), String>,
) -> Result<(), String> {
    artifacts::register_font();
    let root = BitMapBackend::new(path, (900, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let (lo, hi) = axis_range(lo, hi);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..max_step, lo..hi)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .x_label_formatter(&steps_label)
        .y_desc(y_desc)
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| e.to_string())?;
    draw(&mut chart)?;
    legend(&mut chart, SeriesLabelPosition::LowerRight)?;
    root.present().map_err(|e| e.to_string())
}

/// The data's range `[lo, hi]` with 5% to spare each side, or `[-1, 1]` without finite data.
fn axis_range(lo: f64, hi: f64) -> (f64, f64) {
    if lo.is_finite() && hi.is_finite() && hi > lo {
        let pad = 0.05 * (hi - lo);
        (lo - pad, hi + pad)
    } else {
        (-1.0, 1.0)
    }
}

/// Draws the learning curve to `path` (PNG, 900 x 500).
///
/// ```
/// use trainer::plot::{EpisodePoint, EvalPoint, learning_curve};
/// let dir = tempfile::tempdir().unwrap();
/// let path = dir.path().join("curve.png");
/// let episodes = [EpisodePoint { step: 200, ret: -1400.0 }, EpisodePoint { step: 400, ret: -900.0 }];
/// let evals = [EvalPoint { step: 400, mean: -800.0, std: 90.0 }];
/// learning_curve(&path, "pendulum", &episodes, &evals).unwrap();
/// assert!(std::fs::metadata(&path).unwrap().len() > 1000);
/// ```
pub fn learning_curve(
    path: &Path,
    title: &str,
    episodes: &[EpisodePoint],
    points: &[EvalPoint],
) -> Result<(), String> {
    let max_step = points
        .iter()
        .map(|p| p.step)
        .chain(episodes.iter().map(|e| e.step))
        .max()
        .unwrap_or(1)
        .max(1) as f64;
    let finite = |v: &f64| v.is_finite();
    let lo = points
        .iter()
        .map(|p| p.mean - p.std)
        .chain(episodes.iter().map(|e| e.ret))
        .filter(finite)
        .fold(f64::INFINITY, f64::min);
    let hi = points
        .iter()
        .map(|p| p.mean + p.std)
        .chain(episodes.iter().map(|e| e.ret))
        .filter(finite)
        .fold(f64::NEG_INFINITY, f64::max);
    steps_chart(
        path,
        title,
        (ENVIRONMENT_STEPS, "episode return"),
        max_step,
        (lo, hi),
        |chart| {
            let grey = RGBColor(120, 120, 120);
            chart
                .draw_series(
                    episodes
                        .iter()
                        .map(|e| Circle::new((e.step as f64, e.ret), 2, grey.mix(0.5).filled())),
                )
                .map_err(|e| e.to_string())?
                .label("training episodes (with exploration noise)")
                .legend(move |(x, y)| Circle::new((x + 10, y), 3, grey.filled()));
            let band: Vec<(f64, f64)> = points
                .iter()
                .map(|p| (p.step as f64, p.mean + p.std))
                .chain(points.iter().rev().map(|p| (p.step as f64, p.mean - p.std)))
                .collect();
            chart
                .draw_series(std::iter::once(Polygon::new(band, BLUE.mix(0.15))))
                .map_err(|e| e.to_string())?;
            chart
                .draw_series(LineSeries::new(
                    points.iter().map(|p| (p.step as f64, p.mean)),
                    BLUE.stroke_width(2),
                ))
                .map_err(|e| e.to_string())?
                .label("evaluation: mean ± std, deterministic policy")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE.stroke_width(2)));
            chart
                .draw_series(
                    points
                        .iter()
                        .map(|p| Circle::new((p.step as f64, p.mean), 3, BLUE.filled())),
                )
                .map_err(|e| e.to_string())?;
            Ok(())
        },
    )
}

/// Draws the critic's estimates against the observed discounted returns to `path` (PNG,
/// 700 x 700): the paper's Figure 3, one point per state, states with a full horizon in blue,
/// the rest in orange, and the line where estimate and return agree.
///
/// ```
/// use trainer::plot::q_vs_return;
/// use trainer::q_estimates::QPoint;
/// let dir = tempfile::tempdir().unwrap();
/// let path = dir.path().join("q.png");
/// let points = [QPoint { q: -10.0, observed: -12.0, full_horizon: true },
///               QPoint { q: -3.0, observed: -1.0, full_horizon: false }];
/// q_vs_return(&path, "pendulum", &points).unwrap();
/// assert!(std::fs::metadata(&path).unwrap().len() > 1000);
/// ```
pub fn q_vs_return(
    path: &Path,
    title: &str,
    points: &[crate::q_estimates::QPoint],
) -> Result<(), String> {
    artifacts::register_font();
    let root = BitMapBackend::new(path, (700, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let values = points
        .iter()
        .flat_map(|p| [p.q, p.observed])
        .filter(|v| v.is_finite());
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    let (lo, hi) = axis_range(lo, hi);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(lo..hi, lo..hi)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("observed discounted return")
        .y_desc("critic's estimate Q(s, mu(s))")
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| e.to_string())?;
    let orange = RGBColor(230, 120, 0);
    for (full, colour, label) in [
        (true, BLUE.mix(0.4), "states with a full horizon"),
        (false, orange.mix(0.5), "states near a time limit"),
    ] {
        chart
            .draw_series(
                points
                    .iter()
                    .filter(|p| p.full_horizon == full)
                    .map(|p| Circle::new((p.observed, p.q), 2, colour.filled())),
            )
            .map_err(|e| e.to_string())?
            .label(label)
            .legend(move |(x, y)| Circle::new((x + 10, y), 3, colour.filled()));
    }
    chart
        .draw_series(LineSeries::new([(lo, lo), (hi, hi)], BLACK.stroke_width(1)))
        .map_err(|e| e.to_string())?
        .label("estimate = return")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
    legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
    root.present().map_err(|e| e.to_string())
}

/// Draws groups of runs' evaluation curves to `path` (PNG, 900 x 500): `trainer compare`'s
/// and `trainer report`'s plots. Each group is a line through its points' centres, with
/// their bands; `x_desc` says what the steps count and `y_desc` what the values are.
///
/// ```
/// use trainer::compare::CurvePoint;
/// use trainer::plot::compare_curves;
/// let dir = tempfile::tempdir().unwrap();
/// let path = dir.path().join("curves.png");
/// let p = |step, centre| CurvePoint { step, centre, low: centre - 5.0, high: centre + 5.0, runs: 3 };
/// let groups = [("paper ddpg", vec![p(5_000, 100.0), p(10_000, 300.0)])];
/// compare_curves(&path, "cartpole-swingup", ("plant steps", "evaluation return"), &groups).unwrap();
/// assert!(std::fs::metadata(&path).unwrap().len() > 1000);
/// ```
pub fn compare_curves(
    path: &Path,
    title: &str,
    (x_desc, y_desc): (&str, &str),
    groups: &[(&str, Vec<crate::compare::CurvePoint>)],
) -> Result<(), String> {
    let points = || groups.iter().flat_map(|(_, curve)| curve.iter());
    let max_step = points().map(|p| p.step).max().unwrap_or(1).max(1) as f64;
    let (lo, hi) = points()
        .flat_map(|p| [p.low, p.high])
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    steps_chart(path, title, (x_desc, y_desc), max_step, (lo, hi), |chart| {
        for (i, (label, curve)) in groups.iter().enumerate() {
            let colour = Palette99::pick(i).to_rgba();
            let band: Vec<(f64, f64)> = curve
                .iter()
                .map(|p| (p.step as f64, p.high))
                .chain(curve.iter().rev().map(|p| (p.step as f64, p.low)))
                .collect();
            chart
                .draw_series(std::iter::once(Polygon::new(band, colour.mix(0.15))))
                .map_err(|e| e.to_string())?;
            chart
                .draw_series(LineSeries::new(
                    curve.iter().map(|p| (p.step as f64, p.centre)),
                    colour.stroke_width(2),
                ))
                .map_err(|e| e.to_string())?
                .label(match curve.iter().map(|p| p.runs).max().unwrap_or(0) {
                    1 => format!("{label} (1 seed)"),
                    n => format!("{label} ({n} seeds)"),
                })
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                });
        }
        Ok(())
    })
}

/// Draws performance profiles to `path` (PNG, 900 x 500): for each setting, the fraction of
/// its runs whose final return is above each threshold (`trainer report`'s plot; a curve
/// that lies higher is better everywhere). Each profile is `(threshold, fraction)` pairs in
/// threshold order.
///
/// ```
/// use trainer::plot::performance_profiles;
/// let dir = tempfile::tempdir().unwrap();
/// let path = dir.path().join("profile.png");
/// let a = vec![(-200.0, 1.0), (-150.0, 0.5), (-100.0, 0.0)];
/// performance_profiles(&path, "pendulum", &[("tiny td3", a)]).unwrap();
/// assert!(std::fs::metadata(&path).unwrap().len() > 1000);
/// ```
pub fn performance_profiles(
    path: &Path,
    title: &str,
    profiles: &[(&str, Vec<(f64, f64)>)],
) -> Result<(), String> {
    artifacts::register_font();
    let root = BitMapBackend::new(path, (900, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let (lo, hi) = profiles
        .iter()
        .flat_map(|(_, p)| p.iter().map(|(t, _)| *t))
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    let (lo, hi) = axis_range(lo, hi);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(lo..hi, 0.0..1.05)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("final evaluation return threshold")
        .y_desc("fraction of runs above it")
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| e.to_string())?;
    for (i, (label, profile)) in profiles.iter().enumerate() {
        let colour = Palette99::pick(i).to_rgba();
        chart
            .draw_series(LineSeries::new(
                profile.iter().copied(),
                colour.stroke_width(2),
            ))
            .map_err(|e| e.to_string())?
            .label(*label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
            });
    }
    legend(&mut chart, SeriesLabelPosition::UpperRight)?;
    root.present().map_err(|e| e.to_string())
}
