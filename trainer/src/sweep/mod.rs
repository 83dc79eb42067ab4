//! `trainer sweep`: many runs from one spec (seeds x a grid x random draws of any config
//! fields), each an ordinary run folder, run on this machine ([`local`]) or as a Slurm job
//! array ([`slurm`]), resumable at any point.
//!
//! A sweep folder holds `plan.bin` (every run's folder and full configuration, under a
//! CRC-32: what a Slurm task or a later call reads back), `sweep.toml` (a copy of the spec it
//! was planned from, for people) and the run folders. A run's state is read from its folder
//! alone ([`RunStatus`]): a summary.json means finished, a checkpoint without one means
//! interrupted (it resumes), `error.txt` records why it failed (it is tried again on the next
//! call), and a held lock means some process trains it now.
//!
//! Not here: training ([`crate::train`]) or statistics ([`crate::report`]).
//!
//! ```
//! use trainer::sweep::{Sweep, RunStatus};
//! let dir = tempfile::tempdir().unwrap();
//! let spec = dir.path().join("sweep.toml");
//! std::fs::write(&spec, "seeds = \"0..2\"\n[base]\npreset = \"tiny\"\nsteps = 300\n").unwrap();
//! let sweep = Sweep::plan(&spec, &dir.path().join("out")).unwrap();
//! assert_eq!(sweep.runs.len(), 2);
//! assert_eq!(sweep.status(0), RunStatus::Pending);
//! sweep.run_task(0).unwrap();
//! assert!(matches!(sweep.status(0), RunStatus::Done { .. }));
//! // Planning again finds the same runs, and keeps what is done.
//! let again = Sweep::plan(&spec, &dir.path().join("out")).unwrap();
//! assert!(matches!(again.status(0), RunStatus::Done { .. }));
//! ```

pub mod local;
pub mod slurm;
pub mod spec;

use crate::config::Config;
use crate::train::{
    DivergedSummary, Run, RunOptions, Summary, TrainError, sealed_bytes, unsealed_body,
};
use serde::{Deserialize, Serialize};
use spec::{PlannedRun, Spec, SpecError};
use std::path::{Path, PathBuf};

/// The sweep's plan, in the sweep folder.
pub const PLAN_FILE: &str = "plan.bin";
/// The copy of the spec, in the sweep folder.
pub const SPEC_COPY: &str = "sweep.toml";
/// Why a run failed, in its folder: one line.
pub const ERROR_FILE: &str = "error.txt";
/// Version 1: threads, then each run's folder and configuration (TOML text).
const PLAN_VERSION: u32 = 1;
/// The largest spec read (a spec is a few hundred bytes).
const MAX_SPEC_BYTES: u64 = 1 << 20;
/// The largest plan read: [`spec::MAX_RUNS`] configurations of about 1.5 KiB.
const MAX_PLAN_BYTES: u64 = 64 << 20;

/// Why a sweep could not be planned, read or run.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    /// A file could not be read.
    #[error("{0}")]
    Read(#[from] artifacts::ReadError),
    /// The spec was refused.
    #[error("{path}: {source}")]
    Spec {
        /// The spec file.
        path: PathBuf,
        /// Why.
        source: SpecError,
    },
    /// A file or folder could not be written.
    #[error("{path}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// The sweep folder does not exist.
    #[error(
        "{0}: no such sweep folder (plan one there with `trainer sweep --spec SPEC --out DIR`)"
    )]
    NoFolder(PathBuf),
    /// The spec no longer plans runs this folder has started.
    #[error(
        "the spec no longer plans {count} run(s) this sweep has started, {first} among them; restore the spec, or plan it into a new --out"
    )]
    Dropped {
        /// How many.
        count: usize,
        /// The first one's folder.
        first: PathBuf,
    },
    /// The folder exists and holds something other than a sweep.
    #[error("{0} exists and is not a sweep folder (no {PLAN_FILE}); choose a new --out")]
    NotASweep(PathBuf),
    /// `plan.bin` is damaged or of another version.
    #[error("{path}: {reason}")]
    BadPlan {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// A run of the folder was started with other settings than the spec now gives it.
    #[error(
        "{0} was started with other settings than the spec gives it; plan the changed spec into a new --out"
    )]
    Changed(PathBuf),
    /// `--task` names no run of the plan.
    #[error("task {0}: the sweep has runs 0 to {1}")]
    NoTask(usize, usize),
    /// A run failed (its error is also in its folder's error.txt).
    #[error("{dir}: {source}")]
    Run {
        /// The run folder.
        dir: PathBuf,
        /// Why.
        source: TrainError,
    },
    /// A run's process could not be watched, or a signal handler not installed.
    #[error("{0}")]
    Process(String),
    /// Slurm's `sbatch` is missing or refused the job.
    #[error("{0}")]
    Slurm(String),
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> SweepError + '_ {
    move |source| SweepError::Io {
        path: path.to_path_buf(),
        source,
    }
}

#[derive(Serialize, Deserialize)]
struct PlanFile {
    version: u32,
    threads: u16,
    runs: Vec<PlanEntry>,
}

#[derive(Serialize, Deserialize)]
struct PlanEntry {
    dir: String,
    #[serde(with = "crate::train::config_as_toml")]
    config: Config,
}

/// Where one run of a sweep stands, as its folder shows.
#[derive(Clone, Debug, PartialEq)]
pub enum RunStatus {
    /// Not started.
    Pending,
    /// Stopped before the end; resumes from its checkpoint.
    Interrupted,
    /// A process holds its lock.
    Running,
    /// Finished.
    Done {
        /// Its last evaluation's mean return.
        final_return: f64,
    },
    /// Training stopped on a non-finite value (not tried again: the same seed diverges
    /// the same way).
    Diverged {
        /// The environment step.
        step: u64,
    },
    /// Its last attempt failed, with this one-line error (tried again on the next call).
    Failed(String),
}

impl RunStatus {
    /// Whether nothing is left to do for the run.
    pub fn finished(&self) -> bool {
        matches!(self, RunStatus::Done { .. } | RunStatus::Diverged { .. })
    }
}

/// A planned sweep in its folder.
#[derive(Clone, Debug)]
pub struct Sweep {
    /// The sweep folder.
    pub dir: PathBuf,
    /// Threads per run.
    pub threads: u16,
    /// The runs, in plan order (a Slurm array task's index is its place here).
    pub runs: Vec<PlannedRun>,
}

impl Sweep {
    /// Plans the spec into `dir` (created if missing; an existing folder must be this
    /// sweep's, and every run already started must have the settings the spec gives it), and
    /// writes plan.bin and the spec's copy.
    pub fn plan(spec_path: &Path, dir: &Path) -> Result<Sweep, SweepError> {
        let text = artifacts::read_bounded(spec_path, MAX_SPEC_BYTES)?;
        let text = String::from_utf8_lossy(&text);
        let spec_err = |source| SweepError::Spec {
            path: spec_path.to_path_buf(),
            source,
        };
        let spec = Spec::parse(&text).map_err(spec_err)?;
        let runs = spec.expand().map_err(spec_err)?;
        match std::fs::read_dir(dir) {
            Ok(mut entries) => {
                if !dir.join(PLAN_FILE).exists() && entries.next().is_some() {
                    return Err(SweepError::NotASweep(dir.to_path_buf()));
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(io_err(dir)(e)),
        }
        if dir.join(PLAN_FILE).exists() {
            // A damaged plan is refused here as `--status` refuses it, and a spec that drops
            // started runs would hide them.
            let old = Sweep::open(dir)?;
            let dropped: Vec<PathBuf> = (0..old.runs.len())
                .filter(|&i| !runs.iter().any(|r| r.dir == old.runs[i].dir))
                .map(|i| old.run_dir(i))
                .filter(|d| d.join("checkpoint.bin").exists())
                .collect();
            if let Some(first) = dropped.first() {
                return Err(SweepError::Dropped {
                    count: dropped.len(),
                    first: first.clone(),
                });
            }
        }
        let sweep = Sweep {
            dir: dir.to_path_buf(),
            threads: spec.threads,
            runs,
        };
        for i in 0..sweep.runs.len() {
            sweep.check_started(i)?;
        }
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
        let plan = PlanFile {
            version: PLAN_VERSION,
            threads: sweep.threads,
            runs: sweep
                .runs
                .iter()
                .map(|r| PlanEntry {
                    dir: r.dir.clone(),
                    config: r.config.clone(),
                })
                .collect(),
        };
        let path = dir.join(PLAN_FILE);
        artifacts::write_atomic(&path, &sealed_bytes(&plan)).map_err(io_err(&path))?;
        let copy = dir.join(SPEC_COPY);
        artifacts::write_atomic(&copy, text.as_bytes()).map_err(io_err(&copy))?;
        Ok(sweep)
    }

    /// Reads a planned sweep back from its folder.
    pub fn open(dir: &Path) -> Result<Sweep, SweepError> {
        let path = dir.join(PLAN_FILE);
        if !dir.exists() {
            return Err(SweepError::NoFolder(dir.to_path_buf()));
        }
        if !path.exists() {
            return Err(SweepError::NotASweep(dir.to_path_buf()));
        }
        let bad = |reason: String| SweepError::BadPlan {
            path: path.clone(),
            reason,
        };
        let bytes = artifacts::read_bounded(&path, MAX_PLAN_BYTES)?;
        let body = unsealed_body(&bytes).map_err(|e| bad(e.into()))?;
        let plan: PlanFile = postcard::from_bytes(body).map_err(|e| bad(e.to_string()))?;
        if plan.version != PLAN_VERSION {
            return Err(bad(format!(
                "version {} (this trainer reads {PLAN_VERSION})",
                plan.version
            )));
        }
        Ok(Sweep {
            dir: dir.to_path_buf(),
            threads: plan.threads,
            runs: plan
                .runs
                .into_iter()
                .map(|e| PlannedRun {
                    dir: e.dir,
                    config: e.config,
                })
                .collect(),
        })
    }

    /// Run `i`'s folder.
    pub fn run_dir(&self, i: usize) -> PathBuf {
        self.dir.join(&self.runs[i].dir)
    }

    /// Refuses run `i` if its folder holds a run (a checkpoint) with other settings.
    fn check_started(&self, i: usize) -> Result<(), SweepError> {
        let dir = self.run_dir(i);
        if !dir.join("checkpoint.bin").exists() {
            return Ok(());
        }
        let path = dir.join("config.toml");
        let text = artifacts::read_bounded(&path, crate::config::MAX_CONFIG_BYTES)?;
        match Config::from_toml(&String::from_utf8_lossy(&text)) {
            Ok(c) if c == self.runs[i].config => Ok(()),
            _ => Err(SweepError::Changed(dir)),
        }
    }

    /// Where run `i` stands.
    pub fn status(&self, i: usize) -> RunStatus {
        let dir = self.run_dir(i);
        if locked_elsewhere(&dir) {
            return RunStatus::Running;
        }
        if let Ok(bytes) = artifacts::read_bounded(&dir.join("summary.json"), 1 << 16) {
            if let Ok(s) = serde_json::from_slice::<Summary>(&bytes) {
                return RunStatus::Done {
                    final_return: s.eval_return_mean,
                };
            }
            if let Ok(d) = serde_json::from_slice::<DivergedSummary>(&bytes) {
                return RunStatus::Diverged { step: d.step };
            }
        }
        if let Ok(bytes) = artifacts::read_bounded(&dir.join(ERROR_FILE), 1 << 16) {
            return RunStatus::Failed(String::from_utf8_lossy(&bytes).trim().to_string());
        }
        if dir.join("checkpoint.bin").exists() {
            RunStatus::Interrupted
        } else {
            RunStatus::Pending
        }
    }

    /// Trains run `i` to its end in this process: nothing if it has finished, a resume if it
    /// has a checkpoint, a fresh start otherwise. A failure is also written to the run's
    /// error.txt (except when another process holds the run).
    pub fn run_task(&self, i: usize) -> Result<(), SweepError> {
        let planned = self
            .runs
            .get(i)
            .ok_or(SweepError::NoTask(i, self.runs.len().saturating_sub(1)))?;
        if self.status(i).finished() {
            return Ok(());
        }
        let dir = self.run_dir(i);
        let options = RunOptions {
            quiet: true,
            threads: usize::from(self.threads),
        };
        let result = if dir.join("checkpoint.bin").exists() {
            Run::resume(&dir)
        } else {
            Run::create(&dir, planned.config.clone())
        }
        .and_then(|run| run.train(&options));
        let error = dir.join(ERROR_FILE);
        match result {
            Ok(_) => match std::fs::remove_file(&error) {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(io_err(&error)(e)),
                _ => Ok(()),
            },
            Err(source @ TrainError::Locked(_)) => Err(SweepError::Run { dir, source }),
            Err(source) => {
                if !matches!(source, TrainError::Diverged { .. }) {
                    // Best effort: the error is also returned (and printed by the caller).
                    let _ = record_failure(&dir, &source.to_string());
                }
                Err(SweepError::Run { dir, source })
            }
        }
    }

    /// Every run's status, in plan order.
    pub fn statuses(&self) -> Vec<RunStatus> {
        (0..self.runs.len()).map(|i| self.status(i)).collect()
    }
}

/// Writes a run's error.txt (one line), creating the folder if the run never started.
fn record_failure(dir: &Path, message: &str) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    let line = message.lines().next().unwrap_or("failed");
    artifacts::write_atomic(&dir.join(ERROR_FILE), format!("{line}\n").as_bytes())
}

/// Whether another process holds the run folder's lock (without creating a lock file).
fn locked_elsewhere(dir: &Path) -> bool {
    let Ok(file) = std::fs::OpenOptions::new()
        .write(true)
        .open(dir.join(".lock"))
    else {
        return false;
    };
    matches!(file.try_lock(), Err(std::fs::TryLockError::WouldBlock))
}

/// Counts of run statuses, for progress lines and `--status`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Tally {
    /// Finished runs.
    pub done: usize,
    /// Diverged runs.
    pub diverged: usize,
    /// Failed runs.
    pub failed: usize,
    /// Runs a process holds.
    pub running: usize,
    /// Runs interrupted or not started.
    pub waiting: usize,
}

impl Tally {
    /// The counts of `statuses`.
    ///
    /// ```
    /// use trainer::sweep::{RunStatus, Tally};
    /// let t = Tally::of(&[RunStatus::Pending, RunStatus::Done { final_return: 1.0 }]);
    /// assert_eq!((t.done, t.waiting), (1, 1));
    /// assert_eq!(t.to_string(), "2 runs: 1 done, 0 running, 0 failed, 0 diverged, 1 to run");
    /// ```
    pub fn of(statuses: &[RunStatus]) -> Tally {
        let mut t = Tally::default();
        for s in statuses {
            match s {
                RunStatus::Done { .. } => t.done += 1,
                RunStatus::Diverged { .. } => t.diverged += 1,
                RunStatus::Failed(_) => t.failed += 1,
                RunStatus::Running => t.running += 1,
                RunStatus::Pending | RunStatus::Interrupted => t.waiting += 1,
            }
        }
        t
    }

    /// Whether every run finished and none diverged.
    pub fn complete(&self) -> bool {
        self.diverged + self.failed + self.running + self.waiting == 0
    }
}

impl std::fmt::Display for Tally {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let total = self.done + self.diverged + self.failed + self.running + self.waiting;
        write!(
            f,
            "{total} runs: {} done, {} running, {} failed, {} diverged, {} to run",
            self.done, self.running, self.failed, self.diverged, self.waiting
        )
    }
}
