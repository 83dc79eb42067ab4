//! `trainer report`: every finished run under a folder (a sweep's, or any tree of run
//! folders) with honest statistics across seeds. One table per environment, a row per
//! setting (runs grouped as [`crate::compare`] groups them): the number of seeds, the
//! interquartile mean of the final evaluation returns with its 95% stratified-bootstrap
//! interval, the median, the mean with its standard error, the worst seed, and the wall and
//! CPU seconds per run. Beside each table: learning curves (the IQM over seeds at each
//! evaluation step, its interval as the band) and performance profiles (the fraction of runs
//! above each return), as PNGs, and everything in `report.json`.
//!
//! Runs that have not finished, or diverged, are left out of the statistics and listed.
//!
//! ```
//! use trainer::report::Row;
//! let row = Row::new("tiny td3".into(), &[-150.0, -160.0, -170.0, -420.0]);
//! assert_eq!((row.seeds, row.iqm, row.median, row.worst), (4, -165.0, -165.0, -420.0));
//! assert!(row.iqm_interval.low <= row.iqm && row.iqm <= row.iqm_interval.high);
//! ```

use crate::compare::{CompareError, Comparison, CurvePoint, label_parts, read_config};
use crate::stats::{self, Interval};
use crate::train::{DivergedSummary, Summary};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// How deep under the folder runs are looked for (a sweep's are two levels down).
const MAX_DEPTH: usize = 4;
/// Thresholds of a performance profile, evenly spaced from the lowest final return to the
/// highest.
const PROFILE_POINTS: usize = 101;
/// The bootstrap's seed: the same runs always give the same intervals.
const BOOTSTRAP_SEED: u64 = 0;

/// Why a report could not be made.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// A run could not be read.
    #[error("{0}")]
    Compare(#[from] CompareError),
    /// A file could not be read.
    #[error("{0}")]
    Read(#[from] artifacts::ReadError),
    /// A folder could not be listed, or an output written.
    #[error("{path}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// No finished run under the folder.
    #[error("{0}: no finished run (a folder with config.toml and summary.json) under it")]
    NoRuns(PathBuf),
}

/// One run's figures.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunScore {
    /// The run folder.
    pub dir: PathBuf,
    /// Its seed.
    pub seed: u64,
    /// Its last evaluation's mean return.
    pub final_return: f64,
    /// Its highest evaluation's mean return.
    pub best_return: f64,
    /// Wall-clock seconds of training.
    pub wall_s: f64,
    /// CPU seconds of training.
    pub cpu_s: f64,
}

/// A setting's statistics over its seeds' final returns.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Row {
    /// Preset, algorithm and the settings that depart from them (in a table of several
    /// rows, only the words that differ between rows).
    pub setting: String,
    /// Number of seeds (finished runs).
    pub seeds: usize,
    /// Interquartile mean.
    pub iqm: f64,
    /// Its 95% stratified-bootstrap percentile interval.
    pub iqm_interval: Interval,
    /// Median.
    pub median: f64,
    /// Mean.
    pub mean: f64,
    /// Standard error of the mean.
    pub standard_error: f64,
    /// The lowest final return.
    pub worst: f64,
    /// Mean wall-clock seconds per run.
    pub wall_s: f64,
    /// Mean CPU seconds per run.
    pub cpu_s: f64,
    /// The runs.
    pub runs: Vec<RunScore>,
    /// IQM over seeds at each step where every run was evaluated, with its interval as the
    /// band.
    pub curve: Vec<CurvePoint>,
}

impl Row {
    /// The statistics of final returns (no runs, times or curve attached).
    pub fn new(setting: String, finals: &[f64]) -> Row {
        let (mean, standard_error) = stats::mean_standard_error(finals);
        Row {
            setting,
            seeds: finals.len(),
            iqm: stats::iqm(finals),
            iqm_interval: stats::bootstrap_interval(
                &[finals],
                stats::iqm,
                stats::TABLE_REPS,
                BOOTSTRAP_SEED,
            ),
            median: stats::median(finals),
            mean,
            standard_error,
            worst: finals.iter().copied().fold(f64::INFINITY, f64::min),
            wall_s: 0.0,
            cpu_s: 0.0,
            runs: Vec::new(),
            curve: Vec::new(),
        }
    }
}

/// One environment's table.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Table {
    /// The environment.
    pub env: String,
    /// The label words every row shares (preset, algorithm, settings); a row's `setting`
    /// names only what sets it apart when the table has more than one.
    pub common: String,
    /// A row per setting, in the order their first run was found.
    pub rows: Vec<Row>,
    /// The performance profiles' thresholds.
    pub thresholds: Vec<f64>,
    /// Each row's profile: the fraction of its runs above each threshold.
    pub profiles: Vec<Vec<f64>>,
}

/// A run left out of the statistics.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LeftOut {
    /// The run folder.
    pub dir: PathBuf,
    /// Why: not finished, or diverged.
    pub why: String,
}

/// The report of a folder.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Report {
    /// The folder.
    pub dir: PathBuf,
    /// A table per environment, in name order.
    pub tables: Vec<Table>,
    /// Runs not in the tables.
    pub left_out: Vec<LeftOut>,
}

/// Run folders (with a config.toml) under `dir`, in path order, each once: a folder reached
/// twice (through a symbolic link, or a loop of them) is counted at its first path only.
fn find_runs(
    dir: &Path,
    depth: usize,
    seen: &mut std::collections::HashSet<PathBuf>,
    found: &mut Vec<PathBuf>,
) -> Result<(), ReportError> {
    let io = |source| ReportError::Io {
        path: dir.to_path_buf(),
        source,
    };
    if !seen.insert(dir.canonicalize().map_err(io)?) {
        return Ok(());
    }
    if dir.join("config.toml").is_file() {
        found.push(dir.to_path_buf());
        return Ok(());
    }
    if depth == MAX_DEPTH {
        return Ok(());
    }
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(io)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    entries.sort();
    for entry in entries {
        find_runs(&entry, depth + 1, seen, found)?;
    }
    Ok(())
}

impl Report {
    /// Reads every run under `dir`.
    pub fn read(dir: &Path) -> Result<Report, ReportError> {
        let mut dirs = Vec::new();
        find_runs(dir, 0, &mut Default::default(), &mut dirs)?;
        let mut by_env: Vec<(String, Vec<PathBuf>)> = Vec::new();
        let mut summaries: Vec<(PathBuf, Summary)> = Vec::new();
        let mut left_out = Vec::new();
        for run in dirs {
            let bytes = artifacts::read_bounded(&run.join("summary.json"), 1 << 16).ok();
            match bytes.as_deref().map(serde_json::from_slice::<Summary>) {
                Some(Ok(s)) => {
                    let env = read_config(&run)?.env.to_string();
                    match by_env.iter_mut().find(|(e, _)| *e == env) {
                        Some((_, runs)) => runs.push(run.clone()),
                        None => by_env.push((env, vec![run.clone()])),
                    }
                    summaries.push((run, s));
                }
                found => {
                    let diverged = bytes
                        .as_deref()
                        .and_then(|b| serde_json::from_slice::<DivergedSummary>(b).ok());
                    let why = match (diverged, found) {
                        (Some(d), _) => format!("diverged at step {}: {}", d.step, d.what),
                        (None, None) => "not finished".into(),
                        (None, Some(_)) => {
                            "summary.json is corrupt (not a finished run's summary)".into()
                        }
                    };
                    left_out.push(LeftOut { dir: run, why });
                }
            }
        }
        if by_env.is_empty() {
            return Err(ReportError::NoRuns(dir.to_path_buf()));
        }
        by_env.sort_by(|a, b| a.0.cmp(&b.0));
        let mut tables = Vec::with_capacity(by_env.len());
        for (env, runs) in by_env {
            let comparison = Comparison::read(&runs, None)?;
            let summary_of = |dir: &Path| summaries.iter().find(|(d, _)| d == dir).map(|(_, s)| s);
            let parts = comparison
                .groups
                .iter()
                .map(|g| read_config(&g.runs[0].dir).map(|c| label_parts(&c)))
                .collect::<Result<Vec<_>, _>>()?;
            let common: Vec<String> = parts[0]
                .iter()
                .filter(|p| parts.iter().all(|q| q.contains(p)))
                .cloned()
                .collect();
            let mut rows: Vec<Row> = comparison
                .groups
                .iter()
                .map(|group| {
                    let finals: Vec<f64> = group.runs.iter().map(|r| r.final_eval.mean).collect();
                    let mut row = Row::new(group.label.clone(), &finals);
                    row.runs = group
                        .runs
                        .iter()
                        .map(|r| {
                            let s = summary_of(&r.dir);
                            RunScore {
                                dir: r.dir.clone(),
                                seed: r.seed,
                                final_return: r.final_eval.mean,
                                best_return: r.best.mean,
                                wall_s: s.map_or(0.0, |s| s.wall_s),
                                cpu_s: s.map_or(0.0, |s| s.cpu_s),
                            }
                        })
                        .collect();
                    let n = row.runs.len() as f64;
                    row.wall_s = row.runs.iter().map(|r| r.wall_s).sum::<f64>() / n;
                    row.cpu_s = row.runs.iter().map(|r| r.cpu_s).sum::<f64>() / n;
                    row.curve = iqm_curve(group);
                    row
                })
                .collect();
            if rows.len() > 1 {
                for (row, parts) in rows.iter_mut().zip(&parts) {
                    let own: Vec<&str> = parts
                        .iter()
                        .filter(|p| !common.contains(p))
                        .map(String::as_str)
                        .collect();
                    row.setting = match own.is_empty() {
                        true => common.join(" "),
                        false => own.join(" "),
                    };
                }
            }
            let all: Vec<f64> = rows
                .iter()
                .flat_map(|r| r.runs.iter().map(|s| s.final_return))
                .collect();
            let (lo, hi) = all
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
                    (lo.min(v), hi.max(v))
                });
            let thresholds: Vec<f64> = (0..PROFILE_POINTS)
                .map(|k| lo + (hi - lo) * k as f64 / (PROFILE_POINTS - 1) as f64)
                .collect();
            let profiles = rows
                .iter()
                .map(|r| {
                    let finals: Vec<f64> = r.runs.iter().map(|s| s.final_return).collect();
                    stats::performance_profile(&finals, &thresholds)
                })
                .collect();
            tables.push(Table {
                env,
                common: common.join(" "),
                rows,
                thresholds,
                profiles,
            });
        }
        Ok(Report {
            dir: dir.to_path_buf(),
            tables,
            left_out,
        })
    }

    /// The tables as Markdown, with the runs left out under them.
    pub fn markdown(&self) -> String {
        let mut text = String::new();
        for table in &self.tables {
            text.push_str(&format!(
                "{}: final evaluation return over seeds (IQM with its 95% stratified-bootstrap interval)\n",
                table.env
            ));
            if table.rows.len() > 1 {
                text.push_str(&format!("every row: {}\n", table.common));
            }
            text.push('\n');
            text.push_str(
                "| setting | seeds | IQM [95% CI] | median | mean ± s.e. | worst | wall s | CPU s |\n",
            );
            text.push_str("| --- | --- | --- | --- | --- | --- | --- | --- |\n");
            for r in &table.rows {
                text.push_str(&format!(
                    "| {} | {} | {:.1} [{:.1}, {:.1}] | {:.1} | {:.1} ± {:.1} | {:.1} | {:.1} | {:.1} |\n",
                    r.setting,
                    r.seeds,
                    r.iqm,
                    r.iqm_interval.low,
                    r.iqm_interval.high,
                    r.median,
                    r.mean,
                    r.standard_error,
                    r.worst,
                    r.wall_s,
                    r.cpu_s
                ));
            }
            text.push('\n');
        }
        for l in &self.left_out {
            text.push_str(&format!("left out: {}: {}\n", l.dir.display(), l.why));
        }
        text
    }

    /// Writes `report.json`, `<env>-curves.png` and `<env>-profile.png` into `out` (created if
    /// missing), each atomically; returns the paths written.
    pub fn write(&self, out: &Path) -> Result<Vec<PathBuf>, ReportError> {
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| ReportError::Io { path, source }
        };
        std::fs::create_dir_all(out).map_err(io(out))?;
        let mut written = Vec::new();
        for table in &self.tables {
            let stem: String = table
                .env
                .chars()
                .map(|c| {
                    if c.is_ascii_alphanumeric() || c == '-' {
                        c
                    } else {
                        '_'
                    }
                })
                .collect();
            let curves: Vec<(&str, Vec<CurvePoint>)> = table
                .rows
                .iter()
                .map(|r| (r.setting.as_str(), r.curve.clone()))
                .collect();
            let path = out.join(format!("{stem}-curves.png"));
            let title = format!("{}: evaluation returns", table.env);
            artifacts::replace_with(&path, |tmp| {
                crate::plot::compare_curves(
                    tmp,
                    &title,
                    (crate::plot::ENVIRONMENT_STEPS, CURVE_BAND),
                    &curves,
                )
                .map_err(std::io::Error::other)
            })
            .map_err(io(&path))?;
            written.push(path);
            let profiles: Vec<(&str, Vec<(f64, f64)>)> = table
                .rows
                .iter()
                .zip(&table.profiles)
                .map(|(r, p)| {
                    let points = table.thresholds.iter().copied().zip(p.iter().copied());
                    (r.setting.as_str(), points.collect())
                })
                .collect();
            let path = out.join(format!("{stem}-profile.png"));
            let title = format!("{}: performance profile of final returns", table.env);
            artifacts::replace_with(&path, |tmp| {
                crate::plot::performance_profiles(tmp, &title, &profiles)
                    .map_err(std::io::Error::other)
            })
            .map_err(io(&path))?;
            written.push(path);
        }
        let path = out.join("report.json");
        let json = serde_json::to_string_pretty(self).expect("a Report always serialises");
        artifacts::write_atomic(&path, format!("{json}\n").as_bytes()).map_err(io(&path))?;
        written.push(path);
        Ok(written)
    }
}

/// What the report's curves show.
pub const CURVE_BAND: &str = "evaluation return (IQM over seeds; band: its 95% interval)";

/// The group's IQM at each step where every run was evaluated, with its bootstrap interval.
fn iqm_curve(group: &crate::compare::Group) -> Vec<CurvePoint> {
    group
        .curve()
        .into_iter()
        .filter(|p| p.runs == group.runs.len())
        .map(|p| {
            let values: Vec<f64> = group
                .runs
                .iter()
                .filter_map(|r| r.evals.iter().find(|e| e.step == p.step).map(|e| e.mean))
                .collect();
            let interval = stats::bootstrap_interval(
                &[&values],
                stats::iqm,
                stats::CURVE_REPS,
                BOOTSTRAP_SEED,
            );
            CurvePoint {
                step: p.step,
                centre: stats::iqm(&values),
                low: interval.low,
                high: interval.high,
                runs: p.runs,
            }
        })
        .collect()
}
