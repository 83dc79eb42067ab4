//! Robustness to a plant that is not the model (`firmware-sim mismatch`): policies run on the
//! scenario's world with one parameter of the true plant scaled by each of a list of factors,
//! the firmware keeping the nominal model; per policy group (e.g. plain against
//! deployment-aware training, several seeds each) and factor, the task return, the filter's
//! interventions and the bound violations, as a table and a figure of return against factor.
//!
//! ```
//! use firmware_sim::{firmware::FilterKind, mismatch::sweep, scenario::Scenario, sim::RunOptions};
//! let scenario = Scenario::load("pendulum").unwrap();
//! let policy = policy_core::testing::tiny_policy_bytes();
//! let options = RunOptions { episodes: 2, filter: FilterKind::Embedded, seed: 0, progress: false, target: None };
//! let rows = sweep::<envs::AnyEnv>(&scenario, "m", &[0.7, 1.0], &[("tiny".into(), policy.to_vec())], &options).unwrap();
//! assert_eq!(rows.len(), 2);
//! assert!(rows[0].return_mean.is_finite() && rows[0].factor == 0.7);
//! ```

use std::path::Path;

use plotters::prelude::*;
use serde::Serialize;

use crate::scenario::{Scenario, ScenarioError};
use crate::sim::{RunError, RunOptions, run};

/// One policy group at one factor.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Row {
    /// The group's label.
    pub label: String,
    /// The factor on the parameter's model value.
    pub factor: f64,
    /// Policies in the group.
    pub policies: usize,
    /// The mean over the group's policies of each one's mean episode return.
    pub return_mean: f64,
    /// The lowest of those per-policy means.
    pub return_min: f64,
    /// The highest.
    pub return_max: f64,
    /// The filter's interventions per episode, over the group.
    pub interventions_per_episode: f64,
    /// Ticks with the true state beyond a bound, per episode, over the group.
    pub violations_per_episode: f64,
}

/// Why a sweep could not run.
#[derive(Debug, thiserror::Error)]
pub enum MismatchError {
    /// The scenario with a factor does not resolve (an unknown parameter, a factor at or
    /// below 0).
    #[error("{0}")]
    Scenario(#[from] ScenarioError),
    /// A run could not start.
    #[error("policy `{label}`: {source}")]
    Run {
        /// The group.
        label: String,
        /// Why.
        source: RunError,
    },
    /// The plant has no reward to compare returns by.
    #[error("the plant has no task return to compare")]
    NoReturn,
    /// Nothing to sweep.
    #[error("--factors and --policy each need at least one value")]
    Empty,
}

/// Runs every `(label, policy file bytes)` at every factor of `parameter` (each run the
/// scenario's episodes of `options`, the factor fixed); rows by label (in first-seen order),
/// then factor.
pub fn sweep<M: envs::Model>(
    scenario: &Scenario,
    parameter: &str,
    factors: &[f64],
    policies: &[(String, Vec<u8>)],
    options: &RunOptions,
) -> Result<Vec<Row>, MismatchError> {
    if factors.is_empty() || policies.is_empty() {
        return Err(MismatchError::Empty);
    }
    let mut labels: Vec<&str> = Vec::new();
    for (label, _) in policies {
        if !labels.contains(&label.as_str()) {
            labels.push(label);
        }
    }
    let mut rows = Vec::new();
    for label in labels {
        for &factor in factors {
            let mut scaled = scenario.clone();
            scaled
                .mismatch
                .insert(parameter.to_string(), [factor, factor]);
            let resolved = scaled.resolve_for::<M>()?;
            let (mut means, mut interventions, mut violations) = (Vec::new(), 0u64, 0u64);
            for (_, bytes) in policies.iter().filter(|(l, _)| l == label) {
                let report =
                    run(&resolved, bytes, options).map_err(|source| MismatchError::Run {
                        label: label.to_string(),
                        source,
                    })?;
                means.push(report.task_return.ok_or(MismatchError::NoReturn)?.mean);
                interventions += report.interventions;
                violations += report.violations;
            }
            let episodes = (means.len() as f64) * f64::from(options.episodes);
            rows.push(Row {
                label: label.to_string(),
                factor,
                policies: means.len(),
                return_mean: means.iter().sum::<f64>() / means.len() as f64,
                return_min: means.iter().copied().fold(f64::INFINITY, f64::min),
                return_max: means.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                interventions_per_episode: interventions as f64 / episodes,
                violations_per_episode: violations as f64 / episodes,
            });
        }
    }
    Ok(rows)
}

/// The rows as a table: each group's return at each factor, and its change from the factor
/// 1 row where there is one ("better" or "worse", for negative returns too).
pub fn table(rows: &[Row], parameter: &str) -> String {
    let mut out = format!(
        "{:<16} {:>8} {:>10} {:>22} {:>16} {:>14} {:>16}\n",
        "policies", parameter, "return", "(min, max)", "vs factor 1", "interventions", "violations"
    );
    for r in rows {
        let nominal = rows
            .iter()
            .find(|n| n.label == r.label && n.factor == 1.0)
            .map(|n| n.return_mean);
        let change = match nominal {
            Some(n) if r.factor != 1.0 && n != 0.0 => {
                let pct = 100.0 * (r.return_mean - n) / n.abs();
                format!(
                    "{:.1}% {}",
                    pct.abs(),
                    if pct >= 0.0 { "better" } else { "worse" }
                )
            }
            _ => String::new(),
        };
        out += &format!(
            "{:<16} {:>8.2} {:>10.2} {:>22} {:>16} {:>14.2} {:>16.2}\n",
            format!("{} ({})", r.label, r.policies),
            r.factor,
            r.return_mean,
            format!("({:.2}, {:.2})", r.return_min, r.return_max),
            change,
            r.interventions_per_episode,
            r.violations_per_episode,
        );
    }
    out
}

/// The figure: return against factor, a line per group with its per-policy range.
pub fn plot(rows: &[Row], parameter: &str, scenario: &str, path: &Path) -> Result<(), String> {
    artifacts::register_font();
    let err = |e: &dyn std::fmt::Display| e.to_string();
    let root = BitMapBackend::new(path, (900, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let (x0, x1) = rows
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), r| {
            (a.min(r.factor), b.max(r.factor))
        });
    let (y0, y1) = rows
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), r| {
            (a.min(r.return_min), b.max(r.return_max))
        });
    let (xpad, ypad) = (0.05 * (x1 - x0).max(1e-3), 0.08 * (y1 - y0).max(1e-3));
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("{scenario}: task return against the true plant's {parameter}"),
            ("sans-serif", 20),
        )
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d((x0 - xpad)..(x1 + xpad), (y0 - ypad)..(y1 + ypad))
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc(format!("{parameter} / model's {parameter}"))
        .y_desc("task return (mean over the group's policies)")
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| err(&e))?;
    let mut labels: Vec<&str> = Vec::new();
    for r in rows {
        if !labels.contains(&r.label.as_str()) {
            labels.push(&r.label);
        }
    }
    for (i, label) in labels.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        let group: Vec<&Row> = rows.iter().filter(|r| r.label == *label).collect();
        chart
            .draw_series(group.iter().map(|r| {
                PathElement::new(
                    vec![(r.factor, r.return_min), (r.factor, r.return_max)],
                    color.stroke_width(1),
                )
            }))
            .map_err(|e| err(&e))?;
        chart
            .draw_series(LineSeries::new(
                group.iter().map(|r| (r.factor, r.return_mean)),
                color.stroke_width(3),
            ))
            .map_err(|e| err(&e))?
            .label(format!("{label} ({} policies)", group[0].policies))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(3))
            });
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))
}
