//! The Slurm backend: one `sbatch` job array, a task per unfinished run, each task this
//! same trainer binary running `trainer sweep --out DIR --task $SLURM_ARRAY_TASK_ID` on the
//! shared sweep folder. Tasks are requeue-safe (a requeued task resumes its run from the
//! checkpoint), and `trainer sweep --status` and `trainer report` read the results back from
//! the folder, which every node must see at the same path.
//!
//! The job script is written to `DIR/slurm/array.sh` and each task's output to
//! `DIR/slurm/<job>_<task>.log`.

use super::{Sweep, SweepError};
use std::path::{Path, PathBuf};
use std::process::Command;

/// The options of a submission.
#[derive(Clone, Debug, Default)]
pub struct Submit {
    /// The most tasks running at once (`--array=...%K`); `None` leaves it to Slurm.
    pub jobs: Option<usize>,
    /// Block until the array has finished (`sbatch --wait`).
    pub wait: bool,
}

/// `0-3,7,9-10` for `[0, 1, 2, 3, 7, 9, 10]` (sorted indices): Slurm's `--array` list.
///
/// ```
/// assert_eq!(trainer::sweep::slurm::index_list(&[0, 1, 2, 3, 7, 9, 10]), "0-3,7,9-10");
/// ```
pub fn index_list(indices: &[usize]) -> String {
    let mut parts: Vec<String> = Vec::new();
    let mut k = 0;
    while k < indices.len() {
        let start = indices[k];
        let mut end = start;
        while k + 1 < indices.len() && indices[k + 1] == end + 1 {
            k += 1;
            end = indices[k];
        }
        parts.push(if start == end {
            start.to_string()
        } else {
            format!("{start}-{end}")
        });
        k += 1;
    }
    parts.join(",")
}

/// A path as one word for `sh`.
fn quoted(path: &Path) -> String {
    format!("'{}'", path.display().to_string().replace('\'', r"'\''"))
}

/// The job script for the runs at `indices`.
fn script(
    sweep_dir: &Path,
    exe: &Path,
    threads: u16,
    indices: &[usize],
    jobs: Option<usize>,
) -> String {
    let name = sweep_dir
        .file_name()
        .map_or("sweep".into(), |n| n.to_string_lossy().into_owned());
    let throttle = jobs.map(|k| format!("%{k}")).unwrap_or_default();
    let log = sweep_dir.join("slurm").join("%A_%a.log");
    format!(
        "#!/bin/sh\n\
         # Written by trainer sweep --backend slurm: one task per run of {dir}.\n\
         #SBATCH --job-name=sweep-{name}\n\
         #SBATCH --array={list}{throttle}\n\
         #SBATCH --cpus-per-task={threads}\n\
         #SBATCH --ntasks=1\n\
         #SBATCH --output={log}\n\
         #SBATCH --open-mode=append\n\
         #SBATCH --requeue\n\
         exec {exe} sweep --out {dir_q} --task \"$SLURM_ARRAY_TASK_ID\"\n",
        dir = sweep_dir.display(),
        list = index_list(indices),
        log = log.display(),
        exe = quoted(exe),
        dir_q = quoted(sweep_dir),
    )
}

/// Finds a program on `PATH`.
fn on_path(program: &str) -> Option<PathBuf> {
    std::env::var_os("PATH").and_then(|paths| {
        std::env::split_paths(&paths)
            .map(|p| p.join(program))
            .find(|p| p.is_file())
    })
}

/// Slurm's `sbatch`, found on `PATH`, or the one-line error that it is missing.
pub fn sbatch() -> Result<PathBuf, SweepError> {
    on_path("sbatch").ok_or_else(|| {
        SweepError::Slurm(
            "sbatch not found on PATH: the slurm backend needs Slurm's client commands".into(),
        )
    })
}

/// Submits the sweep's unfinished runs as one job array and returns its job id (`None` when
/// every run has finished already). `exe` is this trainer, which every node must reach at
/// the same path.
pub fn submit(sweep: &Sweep, exe: &Path, options: &Submit) -> Result<Option<String>, SweepError> {
    let sbatch = sbatch()?;
    let indices: Vec<usize> = (0..sweep.runs.len())
        .filter(|&i| !sweep.status(i).finished())
        .collect();
    if indices.is_empty() {
        return Ok(None);
    }
    let dir = std::path::absolute(&sweep.dir).map_err(|e| SweepError::Io {
        path: sweep.dir.clone(),
        source: e,
    })?;
    let folder = dir.join("slurm");
    std::fs::create_dir_all(&folder).map_err(|e| SweepError::Io {
        path: folder.clone(),
        source: e,
    })?;
    let path = folder.join("array.sh");
    let text = script(&dir, exe, sweep.threads, &indices, options.jobs);
    artifacts::write_atomic(&path, text.as_bytes()).map_err(|e| SweepError::Io {
        path: path.clone(),
        source: e,
    })?;
    let mut command = Command::new(sbatch);
    command.arg("--parsable");
    if options.wait {
        command.arg("--wait");
    }
    let out = command
        .arg(&path)
        .output()
        .map_err(|e| SweepError::Slurm(format!("sbatch: {e}")))?;
    let stdout = String::from_utf8_lossy(&out.stdout);
    // --parsable prints `jobid` or `jobid;cluster` first; with --wait a failed task makes the
    // exit status non-zero, which the run folders then tell about, so only a missing job id
    // is sbatch's own failure.
    let job = stdout
        .lines()
        .next()
        .and_then(|l| l.split(';').next())
        .map(str::trim);
    match job {
        Some(id) if !id.is_empty() && id.bytes().all(|b| b.is_ascii_digit()) => {
            Ok(Some(id.to_string()))
        }
        _ => {
            let stderr = String::from_utf8_lossy(&out.stderr);
            let why = stderr
                .lines()
                .find(|l| !l.trim().is_empty())
                .unwrap_or("no job id printed");
            Err(SweepError::Slurm(format!(
                "sbatch refused the job: {}",
                why.trim()
            )))
        }
    }
}
