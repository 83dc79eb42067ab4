//! `trainer compare`: runs on one environment side by side, as a results table reports them.
//!
//! Runs on one built-in plant compare whether they see its state or its camera: their steps
//! are plant steps (a pixel run's agent steps times its action repeat), so the paper's claim
//! that pixel policies learn as fast as state ones is one plot, and `up_to` one budget.
//!
//! Runs whose settings differ only in their seed and budget (`seed`, `steps`,
//! `stop_reward_threshold`, `checkpoint_freq`) form one group, labelled by its preset, its
//! algorithm and the settings where it departs from them (what its command line gave). A
//! run's *final* return is its last evaluation, its *best* the highest; a group reports both
//! for each seed and their mean and standard deviation across seeds. With an `up_to` step,
//! only evaluations at or before it count, so runs of different lengths compare at one
//! budget. The curves (one per group: the mean over seeds at each evaluation step, the seeds'
//! range as a band) are drawn by [`crate::plot::compare_curves`].
//!
//! Not here: evaluating anything. Every number is read from the run folders' `config.toml`
//! and `metrics.csv`.
//!
//! ```
//! use trainer::compare::{Comparison, RunResult};
//! use trainer::plot::EvalPoint;
//! let evals = vec![
//!     EvalPoint { step: 5_000, mean: 120.0, std: 3.0 },
//!     EvalPoint { step: 10_000, mean: 90.0, std: 4.0 },
//! ];
//! let run = RunResult::new("runs/a".into(), 0, evals, None).unwrap();
//! assert_eq!((run.final_eval.mean, run.best.step), (90.0, 5_000));
//! let c = Comparison::from_runs(vec![("paper ddpg".into(), vec![run])], "pendulum".into(), None);
//! assert_eq!(c.groups[0].final_mean, 90.0);
//! ```

use crate::config::{Config, ConfigError, MAX_CONFIG_BYTES, Overrides};
use crate::plot::EvalPoint;
use crate::stats::mean_std;
use crate::train::metrics_rows;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// The largest `metrics.csv` read: a 10M-step run of 200-step episodes writes about 5 MB.
pub const MAX_METRICS_BYTES: u64 = 1 << 30;

/// What the curves of [`Group::curve`] show, as their plot's axis says.
pub const CURVE_BAND: &str = "evaluation return (mean over seeds; band: their range)";

/// What the steps of [`Group::curve`] count, as their plot's axis says.
pub const CURVE_STEPS: &str = "plant steps";

/// The fields that do not split runs into groups: a seed and a budget are not settings.
const NOT_SETTINGS: [&str; 4] = ["seed", "steps", "stop_reward_threshold", "checkpoint_freq"];

/// Why runs could not be compared.
#[derive(Debug, thiserror::Error)]
pub enum CompareError {
    /// A file of a run folder could not be read.
    #[error("{0}")]
    Read(#[from] artifacts::ReadError),
    /// A run's `config.toml` was refused.
    #[error("{path}: {source}")]
    Config {
        /// The file.
        path: PathBuf,
        /// Why.
        source: ConfigError,
    },
    /// A run's `metrics.csv` has a row that was edited, is corrupt or is not finite.
    #[error("{path}: {source}")]
    Metrics {
        /// The file.
        path: PathBuf,
        /// The row and what is wrong with it.
        source: crate::train::MetricsError,
    },
    /// A run has no evaluation (at or before the `up_to` step, if one was given).
    #[error("{0}: no evaluation in metrics.csv{1}")]
    NoEvaluations(PathBuf, String),
    /// The runs are on different environments (other than one plant's state and pixels).
    #[error(
        "{0} is on {1}, {2} on {3}: compare runs on one environment (or one plant, from its state and its pixels)"
    )]
    MixedEnvironments(PathBuf, String, PathBuf, String),
}

/// One run's evaluations and the two figures a table takes from them.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunResult {
    /// The run folder.
    pub dir: PathBuf,
    /// Its seed.
    pub seed: u64,
    /// Its evaluations, in step order.
    pub evals: Vec<EvalPoint>,
    /// The last evaluation.
    pub final_eval: EvalPoint,
    /// The evaluation with the highest mean return (the first of equals).
    pub best: EvalPoint,
}

impl RunResult {
    /// A run's figures from its evaluations, those after `up_to` left out; `None` when none
    /// is left.
    ///
    /// ```
    /// use trainer::compare::RunResult;
    /// use trainer::plot::EvalPoint;
    /// let evals = vec![EvalPoint { step: 100, mean: -5.0, std: 1.0 }, EvalPoint { step: 200, mean: -2.0, std: 1.0 }];
    /// let run = RunResult::new("r".into(), 1, evals.clone(), Some(150)).unwrap();
    /// assert_eq!(run.final_eval, evals[0]);
    /// assert!(RunResult::new("r".into(), 1, evals, Some(50)).is_none());
    /// ```
    pub fn new(
        dir: PathBuf,
        seed: u64,
        mut evals: Vec<EvalPoint>,
        up_to: Option<u64>,
    ) -> Option<RunResult> {
        evals.retain(|e| up_to.is_none_or(|s| e.step <= s));
        let final_eval = *evals.last()?;
        let best = evals
            .iter()
            .copied()
            .reduce(|best, e| if e.mean > best.mean { e } else { best })?;
        Some(RunResult {
            dir,
            seed,
            evals,
            final_eval,
            best,
        })
    }
}

/// A group of runs with the same settings.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Group {
    /// Preset, algorithm and the settings that depart from them, e.g.
    /// `paper ddpg target_networks=false`.
    pub label: String,
    /// Its runs, by seed.
    pub runs: Vec<RunResult>,
    /// Mean of the runs' final returns.
    pub final_mean: f64,
    /// Standard deviation of the runs' final returns (population, 0 for one run).
    pub final_std: f64,
    /// Mean of the runs' best returns.
    pub best_mean: f64,
    /// Standard deviation of the runs' best returns.
    pub best_std: f64,
}

/// One point of a group's curve: a centre line and a band over the runs evaluated at that
/// step (here their mean and range; `trainer report`'s are the IQM and its interval).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct CurvePoint {
    /// Plant steps (environment steps, for a run that is not on pixels).
    pub step: u64,
    /// The line: the mean over the runs of their mean evaluation return.
    pub centre: f64,
    /// The band's lower edge: the lowest run's.
    pub low: f64,
    /// The band's upper edge: the highest run's.
    pub high: f64,
    /// How many runs were evaluated at this step.
    pub runs: usize,
}

impl Group {
    /// The group's curve: at each step where any of its runs was evaluated.
    ///
    /// ```
    /// use trainer::compare::{Comparison, RunResult};
    /// use trainer::plot::EvalPoint;
    /// let run = |seed, m| RunResult::new("r".into(), seed, vec![EvalPoint { step: 10, mean: m, std: 0.0 }], None).unwrap();
    /// let c = Comparison::from_runs(vec![("g".into(), vec![run(0, 1.0), run(1, 3.0)])], "pendulum".into(), None);
    /// let curve = c.groups[0].curve();
    /// assert_eq!((curve[0].centre, curve[0].low, curve[0].high, curve[0].runs), (2.0, 1.0, 3.0, 2));
    /// ```
    pub fn curve(&self) -> Vec<CurvePoint> {
        let mut steps: Vec<u64> = self
            .runs
            .iter()
            .flat_map(|r| r.evals.iter().map(|e| e.step))
            .collect();
        steps.sort_unstable();
        steps.dedup();
        steps
            .into_iter()
            .map(|step| {
                let values: Vec<f64> = self
                    .runs
                    .iter()
                    .filter_map(|r| r.evals.iter().find(|e| e.step == step).map(|e| e.mean))
                    .collect();
                CurvePoint {
                    step,
                    centre: values.iter().sum::<f64>() / values.len() as f64,
                    low: values.iter().copied().fold(f64::INFINITY, f64::min),
                    high: values.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                    runs: values.len(),
                }
            })
            .collect()
    }
}

/// Runs grouped by their settings, on one environment.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Comparison {
    /// The environment's name, or the plant's when its runs see it from its state and its
    /// pixels.
    pub env: String,
    /// The last step whose evaluations count (`None`: all of them).
    pub up_to: Option<u64>,
    /// The groups, in the order their first run was given.
    pub groups: Vec<Group>,
}

impl Comparison {
    /// A comparison of labelled groups of runs (each group non-empty), runs sorted by seed.
    pub fn from_runs(
        groups: Vec<(String, Vec<RunResult>)>,
        env: String,
        up_to: Option<u64>,
    ) -> Comparison {
        let groups = groups
            .into_iter()
            .map(|(label, mut runs)| {
                runs.sort_by_key(|r| r.seed);
                let (final_mean, final_std) =
                    mean_std(&runs.iter().map(|r| r.final_eval.mean).collect::<Vec<_>>());
                let (best_mean, best_std) =
                    mean_std(&runs.iter().map(|r| r.best.mean).collect::<Vec<_>>());
                Group {
                    label,
                    runs,
                    final_mean,
                    final_std,
                    best_mean,
                    best_std,
                }
            })
            .collect();
        Comparison { env, up_to, groups }
    }

    /// Reads the run folders and groups them. Evaluation steps become plant steps; when the
    /// runs are on one plant from its state and its pixels, each group's label starts with its
    /// environment's name.
    pub fn read(dirs: &[PathBuf], up_to: Option<u64>) -> Result<Comparison, CompareError> {
        // (settings, environment, label, runs) of each group, in the order of its first run.
        let mut keyed: Vec<(String, String, String, Vec<RunResult>)> = Vec::new();
        let mut first: Option<(PathBuf, String, String)> = None;
        for dir in dirs {
            let config = read_config(dir)?;
            let env = config.env.to_string();
            let task = config
                .env
                .plant()
                .map_or(env.clone(), |p| p.name().to_string());
            match &first {
                Some((other, other_env, other_task)) if *other_task != task => {
                    return Err(CompareError::MixedEnvironments(
                        other.clone(),
                        other_env.clone(),
                        dir.clone(),
                        env,
                    ));
                }
                Some(_) => {}
                None => first = Some((dir.clone(), env.clone(), task)),
            }
            let repeat = u64::from(config.env.action_repeat());
            let evals = read_evaluations(&dir.join("metrics.csv"))?
                .into_iter()
                .map(|e| EvalPoint {
                    step: e.step.saturating_mul(repeat),
                    ..e
                })
                .collect();
            let run = RunResult::new(dir.clone(), config.seed, evals, up_to).ok_or_else(|| {
                let when = up_to.map(|s| format!(" at or before plant step {s}"));
                CompareError::NoEvaluations(dir.clone(), when.unwrap_or_default())
            })?;
            let key = settings(&config).to_string();
            match keyed.iter_mut().find(|(k, ..)| *k == key) {
                Some((.., runs)) => runs.push(run),
                None => keyed.push((key, env, label(&config), vec![run])),
            }
        }
        let mixed = keyed.iter().any(|(_, e, ..)| *e != keyed[0].1);
        let env = first.map_or_else(String::new, |(_, env, task)| if mixed { task } else { env });
        let groups = keyed
            .into_iter()
            .map(|(_, e, l, runs)| (if mixed { format!("{e} {l}") } else { l }, runs))
            .collect();
        Ok(Comparison::from_runs(groups, env, up_to))
    }
}

/// A run folder's `config.toml`.
pub fn read_config(dir: &Path) -> Result<Config, CompareError> {
    let path = dir.join("config.toml");
    let bytes = artifacts::read_bounded(&path, MAX_CONFIG_BYTES)?;
    Config::from_toml(&String::from_utf8_lossy(&bytes))
        .map_err(|source| CompareError::Config { path, source })
}

/// A configuration without the fields that do not make a group.
fn settings(config: &Config) -> toml::Table {
    let mut table = toml::Table::try_from(config).expect("a Config always serialises");
    for field in NOT_SETTINGS {
        table.remove(field);
    }
    table
}

/// `preset algo` and each setting that differs from what that preset and algorithm give on
/// this environment.
fn label(config: &Config) -> String {
    label_parts(config).join(" ")
}

/// The words of a group's label: `preset`, `algo`, then `field=value` for each setting that
/// differs from what that preset and algorithm give on this environment.
///
/// ```
/// let mut c = trainer::config::Config::preset(trainer::config::Preset::Tiny);
/// c.tau = 0.01;
/// assert_eq!(trainer::compare::label_parts(&c), ["tiny", "ddpg", "tau=0.01"]);
/// ```
pub fn label_parts(config: &Config) -> Vec<String> {
    let flags = Overrides {
        preset: Some(config.preset),
        algo: Some(config.algo),
        env: Some(config.env.clone()),
        ..Default::default()
    };
    let mut parts = vec![
        config.preset.name().to_string(),
        config.algo.name().to_string(),
    ];
    let Ok(base) = Config::resolve(None, &flags) else {
        return parts;
    };
    let base = settings(&base);
    for (field, value) in settings(config) {
        if base.get(&field) != Some(&value) {
            // A deployment by the name it was given (the config keeps its whole text).
            match config.deployment.source().filter(|_| field == "deployment") {
                Some(source) => parts.push(format!("deployment={source}")),
                None => parts.push(format!("{field}={value}")),
            }
        }
    }
    parts
}

/// The evaluation rows of a `metrics.csv`.
fn read_evaluations(path: &Path) -> Result<Vec<EvalPoint>, CompareError> {
    let bytes = artifacts::read_bounded(path, MAX_METRICS_BYTES)?;
    let text = String::from_utf8_lossy(&bytes);
    let rows = metrics_rows(&text, "eval").map_err(|source| CompareError::Metrics {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(rows
        .into_iter()
        .filter_map(|(step, mean, std)| {
            Some(EvalPoint {
                step,
                mean,
                std: std?,
            })
        })
        .collect())
}
