//! The local backend: the sweep's runs on this machine, a bounded number at a time, each in
//! its own `trainer sweep --task` process (a crash or a Python error in one run cannot take
//! the others down, and each run's memory goes back when it ends).
//!
//! Ctrl-C (SIGINT) or SIGTERM stops cleanly: no new run starts, the running ones stop where
//! they are (their last checkpoint stays), and the next call resumes them. The children die
//! with this process even when it is killed with SIGKILL (Linux's parent-death signal), so a
//! restart never races an orphan for a run folder.

use super::{RunStatus, Sweep, SweepError, Tally};
use std::collections::VecDeque;
use std::io::IsTerminal;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// How often the loop looks at its children and at runs held by another process.
const POLL: Duration = Duration::from_millis(50);

/// How a local sweep ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Ending {
    /// Every run was tried (the tally says how they stand).
    Ran,
    /// A signal stopped it; the runs left resume on the next call.
    Interrupted,
}

/// The default number of concurrent runs: the cores, divided by the threads each run uses.
///
/// ```
/// assert!(trainer::sweep::local::default_jobs(1) >= 1);
/// ```
pub fn default_jobs(threads: u16) -> usize {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    (cores / usize::from(threads.max(1))).max(1)
}

/// Runs every unfinished run of `sweep`, at most `jobs` at a time, with `exe` (this trainer)
/// as each run's process. Prints a progress bar on a terminal, a line per run otherwise (none
/// with `quiet`).
pub fn run(sweep: &Sweep, exe: &Path, jobs: usize, quiet: bool) -> Result<Ending, SweepError> {
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop))
            .map_err(|e| SweepError::Process(format!("cannot handle signal {signal}: {e}")))?;
    }
    let statuses = sweep.statuses();
    let mut queue: VecDeque<usize> = (0..sweep.runs.len())
        .filter(|&i| !statuses[i].finished())
        .collect();
    let progress = Progress::new(sweep, quiet, &statuses);
    let mut children: Vec<(usize, Child, std::fs::File)> = Vec::new();
    let mut held_elsewhere: Vec<usize> = Vec::new();
    let mut forwarded = false;
    loop {
        let stopping = stop.load(Ordering::Relaxed);
        if stopping && !forwarded {
            for (_, child, _) in &children {
                // The children may have had the terminal's SIGINT already; a second is harmless.
                signal_child(child, libc::SIGINT);
            }
            forwarded = true;
        }
        while !stopping && children.len() < jobs {
            let Some(i) = queue.pop_front() else { break };
            if sweep.status(i) == RunStatus::Running {
                held_elsewhere.push(i);
                continue;
            }
            let (child, stderr) = spawn(exe, sweep, i)?;
            children.push((i, child, stderr));
            progress.update(sweep);
        }
        let mut k = 0;
        while k < children.len() {
            let (i, child, _) = &mut children[k];
            let Some(exit) = child
                .try_wait()
                .map_err(|e| SweepError::Process(e.to_string()))?
            else {
                k += 1;
                continue;
            };
            let i = *i;
            let (_, _, stderr) = children.swap_remove(k);
            let unrecorded = record_exit(sweep, i, exit, stderr);
            progress.finished(sweep, i, unrecorded.as_deref());
        }
        if children.is_empty() && (stopping || queue.is_empty()) {
            if stopping {
                progress.done(sweep);
                return Ok(Ending::Interrupted);
            }
            if held_elsewhere.is_empty() {
                progress.done(sweep);
                return Ok(Ending::Ran);
            }
            // Runs another process holds: wait for it to let go, then take what is left.
            queue.extend(held_elsewhere.drain(..));
            std::thread::sleep(POLL * 20);
            continue;
        }
        std::thread::sleep(POLL);
    }
}

/// Starts `exe sweep --out DIR --task I`, which dies with this process; its stderr goes to
/// an unnamed temporary file, read when it exits.
fn spawn(exe: &Path, sweep: &Sweep, i: usize) -> Result<(Child, std::fs::File), SweepError> {
    let stderr = tempfile::tempfile().map_err(|e| SweepError::Process(e.to_string()))?;
    let child_stderr = stderr
        .try_clone()
        .map_err(|e| SweepError::Process(e.to_string()))?;
    let mut command = Command::new(exe);
    command
        .arg("sweep")
        .arg("--out")
        .arg(&sweep.dir)
        .arg("--task")
        .arg(i.to_string())
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::from(child_stderr));
    die_with_parent(&mut command);
    let child = command.spawn().map_err(|e| SweepError::Io {
        path: exe.to_path_buf(),
        source: e,
    })?;
    Ok((child, stderr))
}

/// The last line a child wrote to stderr (its error, when it failed), at most 4 KiB of it.
fn last_line(mut stderr: std::fs::File) -> Option<String> {
    use std::io::{Read, Seek, SeekFrom};
    let len = stderr.seek(SeekFrom::End(0)).ok()?;
    stderr
        .seek(SeekFrom::Start(len.saturating_sub(4096)))
        .ok()?;
    let mut text = String::new();
    stderr.take(4096).read_to_string(&mut text).ok()?;
    text.lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .map(str::to_string)
}

#[cfg(target_os = "linux")]
fn die_with_parent(command: &mut Command) {
    use std::os::unix::process::CommandExt;
    // SAFETY: prctl is async-signal-safe, and the closure touches no memory of the parent.
    unsafe {
        command.pre_exec(|| {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) == -1 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
}

#[cfg(not(target_os = "linux"))]
fn die_with_parent(_command: &mut Command) {}

fn signal_child(child: &Child, signal: libc::c_int) {
    // SAFETY: kill with a child's pid (not yet reaped, so not reused) and a valid signal.
    unsafe {
        libc::kill(child.id() as libc::pid_t, signal);
    }
}

/// What a child's exit leaves in its run folder: the child wrote its own error.txt when its
/// run failed; a child that died of a signal other than an interruption, or failed before it
/// could write one, gets one here (its last stderr line). Returns why the run failed when
/// not even that could be written (a read-only folder), for the caller to say.
fn record_exit(
    sweep: &Sweep,
    i: usize,
    exit: std::process::ExitStatus,
    stderr: std::fs::File,
) -> Option<String> {
    use std::os::unix::process::ExitStatusExt;
    let interrupted = matches!(exit.signal(), Some(libc::SIGINT | libc::SIGTERM));
    if exit.success() || interrupted {
        return None;
    }
    let status = sweep.status(i);
    if matches!(
        status,
        RunStatus::Failed(_) | RunStatus::Diverged { .. } | RunStatus::Running
    ) {
        return None;
    }
    let why = match (exit.signal(), last_line(stderr)) {
        (Some(s), _) => format!("the run's process was killed by signal {s}"),
        (None, Some(line)) => line,
        (None, None) => format!("the run's process exited with {exit} and left no error"),
    };
    super::record_failure(&sweep.run_dir(i), &why)
        .is_err()
        .then_some(why)
}

/// A progress bar on a terminal, a line per finished run otherwise.
struct Progress {
    bar: Option<indicatif::ProgressBar>,
    quiet: bool,
}

impl Progress {
    fn new(sweep: &Sweep, quiet: bool, statuses: &[RunStatus]) -> Progress {
        let bar = (!quiet && std::io::stderr().is_terminal()).then(|| {
            let bar = indicatif::ProgressBar::new(sweep.runs.len() as u64);
            bar.set_style(
                indicatif::ProgressStyle::with_template(
                    "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} runs {msg}",
                )
                .expect("a valid template"),
            );
            bar
        });
        let progress = Progress { bar, quiet };
        progress.show(&Tally::of(statuses));
        progress
    }

    fn show(&self, tally: &Tally) {
        if let Some(bar) = &self.bar {
            bar.set_position((tally.done + tally.diverged + tally.failed) as u64);
            bar.set_message(format!(
                "{} running, {} failed, {} diverged",
                tally.running, tally.failed, tally.diverged
            ));
        }
    }

    fn update(&self, sweep: &Sweep) {
        if self.bar.is_some() {
            self.show(&Tally::of(&sweep.statuses()));
        }
    }

    fn finished(&self, sweep: &Sweep, i: usize, unrecorded: Option<&str>) {
        let line = match (unrecorded, sweep.status(i)) {
            (Some(why), _) => format!("failed: {why}"),
            (None, RunStatus::Done { final_return }) => format!("final return {final_return:.1}"),
            (None, RunStatus::Diverged { step }) => format!("diverged at step {step}"),
            (None, RunStatus::Failed(why)) => format!("failed: {why}"),
            (None, RunStatus::Interrupted | RunStatus::Pending | RunStatus::Running) => {
                "stopped; it resumes on the next call".into()
            }
        };
        let line = format!("{}: {line}", sweep.runs[i].dir);
        match &self.bar {
            Some(bar) => {
                bar.println(line);
                self.update(sweep);
            }
            None if !self.quiet => eprintln!("sweep: {line}"),
            None => {}
        }
    }

    fn done(&self, sweep: &Sweep) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
        if !self.quiet {
            eprintln!("sweep: {}", Tally::of(&sweep.statuses()));
        }
    }
}
