//! The training loop and its run folder.
//!
//! A run folder holds `config.toml` (the resolved configuration), `metrics.csv` (a row per
//! episode and per evaluation), `checkpoint.bin` (everything needed to continue, written
//! atomically under a CRC-32), `summary.json` and `learning_curve.png`. A run stopped at any
//! point, even by `kill -9`, resumes from its last checkpoint and ends exactly as an
//! uninterrupted run: everything random is seeded, the checkpoint holds every stream's state,
//! `metrics.csv` is on disk before each checkpoint, and rows written after the checkpoint
//! are cut before they are written again. The first checkpoint is taken at step 0, so a
//! run killed at any moment can be resumed.
//!
//! While a process trains in a folder it holds an advisory lock on `.lock` there; a second
//! training into the same folder is refused. The operating system drops the lock when the
//! process dies, so a killed run's folder resumes at once. A fresh `train --out` takes over a
//! folder only if it holds no checkpoint, or a run that diverged.
//!
//! ```no_run
//! use trainer::{config::{Config, Overrides, Preset}, train::{Run, RunOptions}};
//! let flags = Overrides { preset: Some(Preset::Tiny), ..Default::default() };
//! let cfg = Config::resolve(None, &flags).unwrap();
//! let summary = Run::create("runs/pendulum".as_ref(), cfg).unwrap().train(&RunOptions::default()).unwrap();
//! println!("{}", summary.eval_return_mean);
//! ```

use crate::agent::{Agent, AgentState};
use crate::config::{Config, ConfigError};
use crate::environment::{EnvFailure, TrainEnv};
use crate::eval::{EVAL_SEED_BASE, EvalResult, evaluate_agent_in, scale_action};
use crate::noise::{ExplorationNoise, linear_schedule};
use crate::obs_norm::RunningMeanStd;
use crate::plot::{EpisodePoint, EvalPoint, learning_curve};
use crate::replay::{Batch, Memory};
use envs::EnvError;
use policy_core::format::{CRC_LEN, seal, unseal};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The header of `metrics.csv`. The `steps_per_s` and `wall_s` columns are wall-clock
/// measurements; every other column is identical between runs with the same seed on the same
/// machine. The last column is the CRC-32 (hex) of the row before it: `report`, `compare` and
/// `scores` read the file, so an edited or corrupt row is refused, not averaged.
pub const METRICS_HEADER: &str =
    "kind,step,episode,return,return_std,length,critic_loss,actor_loss,steps_per_s,wall_s,crc32";

/// The files of a run folder.
pub const RUN_FILES: [&str; 6] = [
    "checkpoint.bin",
    "config.toml",
    "metrics.csv",
    "summary.json",
    "learning_curve.png",
    ".lock",
];

/// A `metrics.csv` row with its checksum, as written.
///
/// ```
/// let row = trainer::train::sealed_row("eval,5000,5,-150.5,3.25,10,,,900.0,1.5");
/// assert_eq!(trainer::train::metrics_rows(&row, "eval").unwrap(), vec![(5000, -150.5, Some(3.25))]);
/// ```
pub fn sealed_row(row: &str) -> String {
    format!(
        "{row},{:08x}\n",
        policy_core::format::CRC32.checksum(row.as_bytes())
    )
}

/// Why a `metrics.csv` was refused: the line (1-based) and what is wrong with it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("line {line}: {why}")]
pub struct MetricsError {
    /// The line.
    pub line: usize,
    /// What is wrong.
    pub why: &'static str,
}

/// The `kind` rows (`episode` or `eval`) of a `metrics.csv`'s text as (step, return,
/// return_std if given): the one reader of [`METRICS_HEADER`]'s layout. Every row's checksum
/// is checked, and its figures must be finite; only a last line without its newline (cut by
/// a kill mid-write) is skipped.
///
/// ```
/// use trainer::train::{metrics_rows, sealed_row};
/// let text = sealed_row("eval,5000,5,-150.5,3.25,10,,,900.0,1.5") + &sealed_row("episode,5200,6,-300,,200,0.1,,900.0,1.6");
/// assert_eq!(metrics_rows(&text, "eval").unwrap(), vec![(5000, -150.5, Some(3.25))]);
/// // An edited figure, or a NaN, is refused.
/// assert!(metrics_rows(&text.replace("-150.5", "-15.5"), "eval").is_err());
/// assert!(metrics_rows(&sealed_row("eval,5000,5,NaN,3.25,10,,,900.0,1.5"), "eval").is_err());
/// ```
pub fn metrics_rows(text: &str, kind: &str) -> Result<Vec<(u64, f64, Option<f64>)>, MetricsError> {
    let complete = text.rfind('\n').map_or(0, |i| i + 1);
    let mut rows = Vec::new();
    for (i, line) in text[..complete].lines().enumerate() {
        if i == 0 && line.starts_with("kind,") {
            if line == METRICS_HEADER {
                continue;
            }
            return Err(MetricsError {
                line: 1,
                why: "the header of another version (rows without their checksums)",
            });
        }
        let bad = |why| MetricsError { line: i + 1, why };
        let (row, crc) = line
            .rsplit_once(',')
            .ok_or_else(|| bad("no checksum column"))?;
        let crc = u32::from_str_radix(crc, 16).map_err(|_| bad("no checksum column"))?;
        if crc != policy_core::format::CRC32.checksum(row.as_bytes()) {
            return Err(bad("checksum mismatch: the row was edited or is corrupt"));
        }
        let mut cols = row.split(',');
        if cols.next() != Some(kind) {
            continue;
        }
        let step = cols
            .next()
            .and_then(|c| c.parse().ok())
            .ok_or_else(|| bad("no step"))?;
        let ret: f64 = cols
            .nth(1)
            .and_then(|c| c.parse().ok())
            .ok_or_else(|| bad("no return"))?;
        let std: Option<f64> = cols.next().and_then(|c| c.parse().ok());
        if !ret.is_finite() || std.is_some_and(|s| !s.is_finite()) {
            return Err(bad("a return that is not finite"));
        }
        rows.push((step, ret, std));
    }
    Ok(rows)
}

/// What can go wrong with a run.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// The configuration was refused.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// Reading or writing the run folder failed.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The reason.
        source: std::io::Error,
    },
    /// The output folder already holds a run.
    #[error("{0} already holds a run; continue it with --resume or choose another --out")]
    RunExists(PathBuf),
    /// The path is not a run folder (a file, or a folder without a checkpoint).
    #[error("{path}: not a run folder ({why})")]
    NotARunFolder {
        /// The path given.
        path: PathBuf,
        /// What it is instead.
        why: String,
    },
    /// Another process is training in the folder.
    #[error("{0}: another process is training in this folder (its .lock is held)")]
    Locked(PathBuf),
    /// `metrics.csv` has a row that was edited, is corrupt or holds a non-finite figure.
    #[error("{path}: {source}")]
    Metrics {
        /// The file.
        path: PathBuf,
        /// The row and what is wrong with it.
        source: MetricsError,
    },
    /// The checkpoint is corrupt, truncated or from an incompatible version.
    #[error("{path}: not a usable checkpoint ({reason})")]
    BadCheckpoint {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// Training produced a non-finite action or loss.
    #[error(
        "training diverged at step {step} (episode {episode}): {what}; the last checkpoint is at step {checkpoint_step}, and a fresh `train --out` may take over the folder"
    )]
    Diverged {
        /// The environment step at which it was seen.
        step: u64,
        /// The episode it was in (counting from 1).
        episode: u64,
        /// What was not finite.
        what: String,
        /// The step of the last checkpoint.
        checkpoint_step: u64,
    },
    /// The environment could not be made or restored, refused an input, or (a Gymnasium
    /// environment) raised.
    #[error("environment: {0}")]
    Env(#[from] EnvFailure),
    /// Drawing the learning curve failed.
    #[error("learning_curve.png: {0}")]
    Plot(String),
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> TrainError + '_ {
    move |source| TrainError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Everything a checkpoint holds.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainState {
    /// Format version of the checkpoint.
    pub version: u32,
    /// The run's configuration (stored as its TOML text: postcard cannot skip fields).
    #[serde(with = "config_as_toml")]
    pub config: Config,
    /// Networks, optimisers, update count.
    pub agent: AgentState,
    /// The replay memory.
    pub replay: Memory,
    /// Exploration noise state.
    pub noise: ExplorationNoise,
    /// Observation normalisation statistics, if enabled.
    pub obs_rms: Option<RunningMeanStd>,
    /// The training environment mid-episode ([`TrainEnv::snapshot`], taken at each
    /// checkpoint).
    pub env: Vec<u8>,
    /// The stream for random actions, noise and replay sampling.
    pub rng: ChaCha8Rng,
    /// The current raw observation.
    pub obs: Vec<f32>,
    /// Environment steps taken.
    pub env_steps: u64,
    /// Episodes finished.
    pub episodes: u64,
    /// Return of the current episode so far.
    pub episode_return: f64,
    /// Length of the current episode so far.
    pub episode_len: u64,
    /// Return of the last finished episode.
    pub last_return: f64,
    /// Sum of critic losses since the last episode row, and their count.
    pub critic_loss_sum: (f64, u64),
    /// Sum of actor losses since the last episode row, and their count.
    pub actor_loss_sum: (f64, u64),
    /// Every evaluation so far.
    pub evals: Vec<EvalPoint>,
    /// Bytes of `metrics.csv` that belong to the state up to this checkpoint.
    pub metrics_len: u64,
    /// Environment step of this checkpoint.
    pub checkpoint_step: u64,
    /// Wall-clock and CPU seconds spent before this process (earlier sessions of the run).
    pub wall_s: f64,
    /// CPU seconds spent before this process.
    pub cpu_s: f64,
    /// Whether the reward threshold stopped training.
    pub stopped_early: bool,
}

/// Version 6: layer norm in the networks' layers (DrQ-v2's trunk).
/// Version 5: the shared encoder of DrQ-v2 and the random shift in the agent's state.
/// Version 4: networks with encoders and a replay [`Memory`] of frames, for pixels.
/// Version 3: the environment as its [`TrainEnv::snapshot`] (version 2 added a CRC-32
/// trailer over the postcard bytes).
const CHECKPOINT_VERSION: u32 = 6;
/// The largest checkpoint read: the replay buffer's limit and room for the largest networks.
const MAX_CHECKPOINT_BYTES: u64 = crate::config::MAX_REPLAY_BYTES + (8 << 30);

pub(crate) mod config_as_toml {
    use crate::config::Config;
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(c: &Config, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&c.to_toml())
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Config, D::Error> {
        let text = String::deserialize(d)?;
        Config::from_toml(&text).map_err(serde::de::Error::custom)
    }
}

/// The figures `summary.json` holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Mean return of the last evaluation.
    pub eval_return_mean: f64,
    /// Standard deviation of the last evaluation's returns.
    pub eval_return_std: f64,
    /// Environment steps taken.
    pub env_steps: u64,
    /// Gradient updates done.
    pub updates: u64,
    /// Wall-clock seconds of training (all sessions).
    pub wall_s: f64,
    /// CPU seconds of training (all sessions, all threads).
    pub cpu_s: f64,
    /// Environment steps per wall-clock second.
    pub steps_per_s: f64,
    /// The seed.
    pub seed: u64,
    /// The preset.
    pub preset: String,
    /// The environment.
    pub env: String,
    /// `ddpg` or `td3`.
    pub algo: String,
    /// Whether the reward threshold stopped training early.
    pub stopped_early: bool,
}

/// What `summary.json` holds for a run that diverged, so that a fresh start may take over.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DivergedSummary {
    /// Always `diverged`.
    pub status: String,
    /// The environment step at which it diverged.
    pub step: u64,
    /// What was not finite.
    pub what: String,
}

/// How the loop runs and reports: settings that never change the results.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// No progress bar or log lines.
    pub quiet: bool,
    /// Threads for the update step (see [`crate::agent::Agent::set_threads`]).
    pub threads: usize,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            quiet: false,
            threads: 1,
        }
    }
}

/// A run: its folder (locked), state and the live agent.
pub struct Run {
    dir: PathBuf,
    /// Held open for the run's lifetime: its advisory lock keeps other trainings out.
    _lock: std::fs::File,
    /// `metrics.csv`, open for appending.
    metrics: std::fs::File,
    /// Wall and CPU seconds the run had spent before this session.
    session_start: (f64, f64),
    state: TrainState,
    agent: Agent,
    /// The live environment; `state.env` holds its snapshot as of the last checkpoint.
    env: Box<dyn TrainEnv>,
    batch: Batch,
}

/// Process CPU time (user + system), seconds.
pub fn cpu_seconds() -> f64 {
    // SAFETY: getrusage only writes the struct we pass; an all-zero rusage is a valid value.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: RUSAGE_SELF with a valid pointer.
    let rc = unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut usage) };
    if rc != 0 {
        return 0.0;
    }
    let t = |tv: libc::timeval| tv.tv_sec as f64 + tv.tv_usec as f64 * 1e-6;
    t(usage.ru_utime) + t(usage.ru_stime)
}

/// Locks `dir/.lock`, refusing if another process holds it.
fn lock(dir: &Path) -> Result<std::fs::File, TrainError> {
    let path = dir.join(".lock");
    let file = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .map_err(io_err(&path))?;
    match file.try_lock() {
        Ok(()) => {
            // A write a kill cut short left its temporary file; the owner clears them.
            artifacts::remove_temporaries(dir, &RUN_FILES);
            Ok(file)
        }
        Err(std::fs::TryLockError::WouldBlock) => Err(TrainError::Locked(dir.to_path_buf())),
        Err(std::fs::TryLockError::Error(e)) => Err(io_err(&path)(e)),
    }
}

/// Checks that `dir` is a folder (or does not exist yet, with `missing_ok`).
fn require_folder(dir: &Path, missing_ok: bool) -> Result<(), TrainError> {
    match std::fs::metadata(dir) {
        Ok(m) if m.is_dir() => Ok(()),
        Ok(_) => Err(TrainError::NotARunFolder {
            path: dir.to_path_buf(),
            why: "it is a file; a run folder holds config.toml, metrics.csv and checkpoint.bin"
                .into(),
        }),
        Err(e) if missing_ok && e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(TrainError::NotARunFolder {
            path: dir.to_path_buf(),
            why: "no such folder".into(),
        }),
        Err(e) => Err(io_err(dir)(e)),
    }
}

/// Whether `dir`'s run diverged (its summary.json says so).
fn diverged(dir: &Path) -> bool {
    artifacts::read_bounded(&dir.join("summary.json"), 1 << 16)
        .ok()
        .and_then(|b| serde_json::from_slice::<DivergedSummary>(&b).ok())
        .is_some_and(|s| s.status == "diverged")
}

impl Run {
    /// Starts a new run in `dir` (created if missing). Refused if `dir` holds a run with a
    /// checkpoint that has not diverged; a folder without one (a run killed before it
    /// started, say) is taken over.
    pub fn create(dir: &Path, config: Config) -> Result<Run, TrainError> {
        config.validate()?;
        require_folder(dir, true)?;
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
        let lock = lock(dir)?;
        if dir.join("checkpoint.bin").exists() && !diverged(dir) {
            return Err(TrainError::RunExists(dir.to_path_buf()));
        }
        // What a taken-over run left behind must not pair with this one.
        for stale in ["summary.json", "learning_curve.png"] {
            match std::fs::remove_file(dir.join(stale)) {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                    return Err(io_err(&dir.join(stale))(e));
                }
                _ => {}
            }
        }
        let mut env = config.make_env()?;
        let spec = env.spec();
        config.check_replay_memory(spec)?;
        let mut obs = vec![0.0; spec.obs_dim];
        env.reset(Some(config.seed), &mut obs)?;
        let mut replay = Memory::new(&config.env, spec, config.buffer_size);
        replay.start_episode(&obs);
        let mut obs_rms = config.obs_norm.then(|| RunningMeanStd::new(spec.obs_dim));
        if let Some(rms) = obs_rms.as_mut() {
            rms.update(&obs);
        }
        let agent = Agent::new(&config, spec.obs_dim, spec.act_dim);
        let state = TrainState {
            version: CHECKPOINT_VERSION,
            agent: agent.state().clone(),
            replay,
            noise: ExplorationNoise::new(
                config.noise,
                spec.act_dim,
                config.noise_sigma,
                config.ou_theta,
                config.ou_dt,
            ),
            obs_rms,
            env: env.snapshot(),
            rng: ChaCha8Rng::seed_from_u64(config.seed),
            obs,
            env_steps: 0,
            episodes: 0,
            episode_return: 0.0,
            episode_len: 0,
            last_return: 0.0,
            critic_loss_sum: (0.0, 0),
            actor_loss_sum: (0.0, 0),
            evals: Vec::new(),
            metrics_len: 0,
            checkpoint_step: 0,
            wall_s: 0.0,
            cpu_s: 0.0,
            stopped_early: false,
            config,
        };
        let config_path = dir.join("config.toml");
        artifacts::write_atomic(&config_path, state.config.to_toml().as_bytes())
            .map_err(io_err(&config_path))?;
        let metrics = dir.join("metrics.csv");
        artifacts::write_atomic(&metrics, format!("{METRICS_HEADER}\n").as_bytes())
            .map_err(io_err(&metrics))?;
        let mut run = Run::from_state(dir, state, lock, env)?;
        // Step 0's checkpoint: from here on the folder always resumes.
        run.checkpoint(Instant::now(), cpu_seconds())?;
        Ok(run)
    }

    /// Reopens a run at its last checkpoint, cutting metrics rows written after it.
    pub fn resume(dir: &Path) -> Result<Run, TrainError> {
        require_folder(dir, false)?;
        let lock = lock(dir)?;
        let state = load_checkpoint(dir)?;
        // The checkpoint's settings are the run's; an edited config.toml would have
        // `report` and `compare` read others.
        let config_path = dir.join("config.toml");
        let written = state.config.to_toml();
        let on_disk = artifacts::read_bounded(&config_path, crate::config::MAX_CONFIG_BYTES).ok();
        if on_disk.as_deref() != Some(written.as_bytes()) {
            eprintln!(
                "trainer: warning: {} differs from the settings the run was started with; rewritten to them (the run continues with its checkpoint's)",
                config_path.display()
            );
            artifacts::write_atomic(&config_path, written.as_bytes())
                .map_err(io_err(&config_path))?;
        }
        let metrics = dir.join("metrics.csv");
        let f = std::fs::OpenOptions::new()
            .write(true)
            .open(&metrics)
            .map_err(io_err(&metrics))?;
        let len = f.metadata().map_err(io_err(&metrics))?.len();
        // The checkpoint is written only after metrics.csv is on disk, so a shorter file was
        // cut or replaced by something else: refuse rather than pad it.
        if len < state.metrics_len {
            return Err(TrainError::BadCheckpoint {
                path: metrics,
                reason: format!(
                    "{len} bytes, shorter than the {} the checkpoint accounts for",
                    state.metrics_len
                ),
            });
        }
        f.set_len(state.metrics_len).map_err(io_err(&metrics))?;
        f.sync_all().map_err(io_err(&metrics))?;
        let env = state.config.restore_env(&state.env)?;
        Run::from_state(dir, state, lock, env)
    }

    fn from_state(
        dir: &Path,
        mut state: TrainState,
        lock: std::fs::File,
        env: Box<dyn TrainEnv>,
    ) -> Result<Run, TrainError> {
        state.replay.reserve_capacity();
        let spec = env.spec();
        let agent = Agent::from_state(state.agent.clone(), state.config.batch_size);
        let path = dir.join("metrics.csv");
        let metrics = std::fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .map_err(io_err(&path))?;
        Ok(Run {
            dir: dir.to_path_buf(),
            _lock: lock,
            metrics,
            session_start: (state.wall_s, state.cpu_s),
            batch: Batch::new(state.config.batch_size, spec.obs_dim, spec.act_dim),
            agent,
            env,
            state,
        })
    }

    /// The run's state (as of the last step).
    pub fn state(&self) -> &TrainState {
        &self.state
    }

    /// Appends a row (without its newline) with its checksum.
    fn append_metrics(&mut self, row: &str) -> Result<(), TrainError> {
        self.metrics
            .write_all(sealed_row(row).as_bytes())
            .map_err(io_err(&self.dir.join("metrics.csv")))
    }

    fn normalized(&self, obs: &mut [f32]) {
        if let Some(rms) = &self.state.obs_rms {
            rms.normalize(obs);
        }
    }

    /// Evaluates the current deterministic policy.
    pub fn evaluate(&mut self, episodes: usize, seed: u64) -> Result<EvalResult, TrainError> {
        Ok(evaluate_agent_in(
            &mut *self.state.config.make_env()?,
            &mut self.agent,
            self.state.obs_rms.as_ref(),
            episodes,
            seed,
        )?)
    }

    /// Trains until the configured number of steps (or the reward threshold), evaluating and
    /// checkpointing on schedule, and writes the summary and learning curve.
    pub fn train(mut self, options: &RunOptions) -> Result<Summary, TrainError> {
        self.agent.set_threads(options.threads);
        let pool = self.agent.pool();
        let dir = self.dir.clone();
        let result = crate::threads::keep_threads_spinning(pool.as_deref(), move || {
            self.train_loop(options)
        });
        if let Err(TrainError::Diverged { step, what, .. }) = &result {
            let summary = DivergedSummary {
                status: "diverged".into(),
                step: *step,
                what: what.clone(),
            };
            let path = dir.join("summary.json");
            let json = serde_json::to_string_pretty(&summary).expect("serialisable");
            artifacts::write_atomic(&path, format!("{json}\n").as_bytes())
                .map_err(io_err(&path))?;
        }
        result
    }

    /// The error for a non-finite action or loss seen at the current step.
    fn diverged(&self, what: &str) -> TrainError {
        TrainError::Diverged {
            step: self.state.env_steps,
            episode: self.state.episodes + 1,
            what: what.into(),
            checkpoint_step: self.state.checkpoint_step,
        }
    }

    fn train_loop(mut self, options: &RunOptions) -> Result<Summary, TrainError> {
        let _ftz = crate::nn::flush_denormals();
        let cfg = self.state.config.clone();
        let spec = self.env.spec();
        let (act_dim, obs_dim) = (spec.act_dim, spec.obs_dim);
        let wall_start = Instant::now();
        let cpu_start = cpu_seconds();
        let steps_at_start = self.state.env_steps;
        let progress = Progress::new(options, &cfg, self.state.env_steps);
        let mut action = vec![0.0f32; act_dim];
        let mut noise = vec![0.0f64; act_dim];
        let mut next_obs = vec![0.0f32; obs_dim];
        let mut policy_obs = vec![0.0f32; obs_dim];
        let mut env_action = vec![0.0f32; act_dim];

        while self.state.env_steps < cfg.steps && !self.state.stopped_early {
            // Select an action: uniform at random while filling the buffer, then
            // mu(s) + exploration noise, clipped to the action bounds.
            if self.state.env_steps < cfg.learning_starts {
                for a in &mut action {
                    *a = self.state.rng.random_range(-1.0..=1.0);
                }
            } else {
                policy_obs.copy_from_slice(&self.state.obs);
                self.normalized(&mut policy_obs);
                self.agent.act(&policy_obs, &mut action);
                self.state.noise.sample(&mut self.state.rng, &mut noise);
                // The noise was drawn at noise_sigma; the schedule scales it from there.
                let scale = match cfg.noise_decay_steps {
                    0 => 1.0,
                    steps => {
                        let sigma = linear_schedule(
                            cfg.noise_sigma,
                            cfg.noise_final_sigma,
                            steps,
                            self.state.env_steps,
                        );
                        sigma / cfg.noise_sigma
                    }
                };
                for (a, e) in action.iter_mut().zip(&noise) {
                    *a = (*a + (*e * scale) as f32).clamp(-1.0, 1.0);
                }
            }
            env_action.copy_from_slice(&action);
            scale_action(&mut env_action, spec.action_low, spec.action_high);
            let step = match self.env.step(&env_action, &mut next_obs) {
                Err(EnvFailure::Refused(EnvError::NonFiniteAction)) => {
                    return Err(self.diverged("the actor's action is not finite"));
                }
                r => r?,
            };
            if let Some(rms) = self.state.obs_rms.as_mut() {
                rms.update(&next_obs);
            }
            self.state.replay.push(
                &self.state.obs,
                &action,
                step.reward * cfg.reward_scale,
                &next_obs,
                step.terminated,
            );
            self.state.episode_return += step.reward;
            self.state.episode_len += 1;
            self.state.env_steps += 1;
            let t = self.state.env_steps;

            if step.done() {
                self.finish_episode(wall_start, steps_at_start)?;
                progress.episode(t, self.state.episodes, self.state.last_return);
                self.env.reset(None, &mut next_obs)?;
                self.state.replay.start_episode(&next_obs);
                if let Some(rms) = self.state.obs_rms.as_mut() {
                    rms.update(&next_obs);
                }
                self.state.noise.reset();
            }
            self.state.obs.copy_from_slice(&next_obs);

            if t > cfg.learning_starts && t.is_multiple_of(cfg.train_freq) {
                for _ in 0..cfg.gradient_steps {
                    self.state.replay.sample_n_step(
                        &mut self.state.rng,
                        &mut self.batch,
                        cfg.n_step,
                        cfg.gamma as f32,
                    );
                    if let Some(rms) = &self.state.obs_rms {
                        rms.normalize(&mut self.batch.obs);
                        rms.normalize(&mut self.batch.next_obs);
                    }
                    let stats = self.agent.update(&self.batch);
                    if !stats.critic_loss.is_finite() {
                        return Err(self.diverged("the critic's loss is not finite"));
                    }
                    self.state.critic_loss_sum.0 += stats.critic_loss;
                    self.state.critic_loss_sum.1 += 1;
                    if let Some(a) = stats.actor_loss {
                        self.state.actor_loss_sum.0 += a;
                        self.state.actor_loss_sum.1 += 1;
                    }
                }
            }
            let last = t == cfg.steps;
            if cfg.eval_freq > 0 && t.is_multiple_of(cfg.eval_freq) && !last {
                self.evaluation(wall_start, steps_at_start, &progress)?;
            }
            if cfg.checkpoint_freq > 0
                && t.is_multiple_of(cfg.checkpoint_freq)
                && !last
                && !self.state.stopped_early
            {
                self.checkpoint(wall_start, cpu_start)?;
            }
        }
        let evaluated_now = self
            .state
            .evals
            .last()
            .is_some_and(|e| e.step == self.state.env_steps);
        if !evaluated_now {
            self.evaluation(wall_start, steps_at_start, &progress)?;
        }
        progress.finish();
        self.checkpoint(wall_start, cpu_start)?;
        let last = *self.state.evals.last().expect("evaluated above");
        let s = &self.state;
        let summary = Summary {
            eval_return_mean: last.mean,
            eval_return_std: last.std,
            env_steps: s.env_steps,
            updates: self.agent.state().updates,
            wall_s: s.wall_s,
            cpu_s: s.cpu_s,
            steps_per_s: s.env_steps as f64 / s.wall_s.max(1e-9),
            seed: cfg.seed,
            preset: cfg.preset.name().to_string(),
            env: cfg.env.to_string(),
            algo: cfg.algo.name().to_string(),
            stopped_early: s.stopped_early,
        };
        let path = self.dir.join("summary.json");
        let json = serde_json::to_string_pretty(&summary).expect("a Summary always serialises");
        artifacts::write_atomic(&path, format!("{json}\n").as_bytes()).map_err(io_err(&path))?;
        let png = self.dir.join("learning_curve.png");
        let title = format!(
            "{} {} on {} (seed {})",
            summary.preset, summary.algo, summary.env, cfg.seed
        );
        let episodes = self.episode_points()?;
        artifacts::replace_with(&png, |tmp| {
            learning_curve(tmp, &title, &episodes, &self.state.evals).map_err(std::io::Error::other)
        })
        .map_err(|e| TrainError::Plot(e.to_string()))?;
        Ok(summary)
    }

    /// Every training episode's return so far, from `metrics.csv`.
    fn episode_points(&self) -> Result<Vec<EpisodePoint>, TrainError> {
        let path = self.dir.join("metrics.csv");
        let text = std::fs::read_to_string(&path).map_err(io_err(&path))?;
        let rows = metrics_rows(&text, "episode")
            .map_err(|source| TrainError::Metrics { path, source })?;
        Ok(rows
            .into_iter()
            .map(|(step, ret, _)| EpisodePoint { step, ret })
            .collect())
    }

    fn finish_episode(
        &mut self,
        wall_start: Instant,
        steps_at_start: u64,
    ) -> Result<(), TrainError> {
        let s = &mut self.state;
        s.episodes += 1;
        let mean = |(sum, n): (f64, u64)| {
            if n > 0 {
                format!("{:?}", sum / n as f64)
            } else {
                String::new()
            }
        };
        let line = format!(
            "episode,{},{},{:?},,{},{},{},{}",
            s.env_steps,
            s.episodes,
            s.episode_return,
            s.episode_len,
            mean(s.critic_loss_sum),
            mean(s.actor_loss_sum),
            wall_columns(
                wall_start,
                s.env_steps - steps_at_start,
                self.session_start.0
            ),
        );
        s.last_return = s.episode_return;
        s.episode_return = 0.0;
        s.episode_len = 0;
        s.critic_loss_sum = (0.0, 0);
        s.actor_loss_sum = (0.0, 0);
        self.append_metrics(&line)
    }

    fn evaluation(
        &mut self,
        wall_start: Instant,
        steps_at_start: u64,
        progress: &Progress,
    ) -> Result<(), TrainError> {
        let cfg = &self.state.config;
        let (episodes, threshold) = (cfg.eval_episodes as usize, cfg.stop_reward_threshold);
        let r = self.evaluate(episodes, EVAL_SEED_BASE)?;
        let s = &mut self.state;
        s.evals.push(EvalPoint {
            step: s.env_steps,
            mean: r.eval_return_mean,
            std: r.eval_return_std,
        });
        let line = format!(
            "eval,{},{},{:?},{:?},{},,,{}",
            s.env_steps,
            s.episodes,
            r.eval_return_mean,
            r.eval_return_std,
            r.episodes,
            wall_columns(
                wall_start,
                s.env_steps - steps_at_start,
                self.session_start.0
            ),
        );
        if r.eval_return_mean >= threshold {
            s.stopped_early = true;
        }
        progress.eval(s.env_steps, &r);
        self.append_metrics(&line)
    }

    fn checkpoint(&mut self, wall_start: Instant, cpu_start: f64) -> Result<(), TrainError> {
        let path = self.dir.join("metrics.csv");
        // Every row the checkpoint accounts for is on disk before the checkpoint is.
        self.metrics.sync_data().map_err(io_err(&path))?;
        let len = self.metrics.metadata().map_err(io_err(&path))?.len();
        // The live agent is the authority; its slot in the state is refreshed only here, and
        // the state is serialised in place (no copy of the replay buffer).
        let state = &mut self.state;
        state.agent = self.agent.state().clone();
        state.env = self.env.snapshot();
        state.metrics_len = len;
        state.checkpoint_step = state.env_steps;
        state.wall_s = self.session_start.0 + wall_start.elapsed().as_secs_f64();
        state.cpu_s = self.session_start.1 + cpu_seconds() - cpu_start;
        let bytes = sealed_bytes(&*state);
        let ckpt = self.dir.join("checkpoint.bin");
        artifacts::write_atomic(&ckpt, &bytes).map_err(io_err(&ckpt))?;
        Ok(())
    }
}

/// `steps_per_s,wall_s` for a metrics row: this session's speed and the run's total time.
fn wall_columns(wall_start: Instant, steps_this_session: u64, wall_before: f64) -> String {
    let elapsed = wall_start.elapsed().as_secs_f64();
    format!(
        "{:.1},{:.3}",
        steps_this_session as f64 / elapsed.max(1e-9),
        wall_before + elapsed
    )
}

/// Reads a run's checkpoint, checking its CRC-32 before decoding any of it.
pub fn load_checkpoint(dir: &Path) -> Result<TrainState, TrainError> {
    require_folder(dir, false)?;
    let path = dir.join("checkpoint.bin");
    let bad = |reason: String| TrainError::BadCheckpoint {
        path: path.clone(),
        reason,
    };
    let bytes = match artifacts::read_bounded(&path, MAX_CHECKPOINT_BYTES) {
        Ok(b) => b,
        Err(artifacts::ReadError::Io { source, .. })
            if source.kind() == std::io::ErrorKind::NotFound =>
        {
            return Err(TrainError::NotARunFolder {
                path: dir.to_path_buf(),
                why: "it holds no checkpoint.bin".into(),
            });
        }
        Err(e) => return Err(bad(e.to_string())),
    };
    let body = unsealed_body(&bytes).map_err(|e| bad(e.into()))?;
    // The version first: another version's layout would not decode, or decode as nonsense.
    let (version, _): (u32, _) = postcard::take_from_bytes(body).map_err(|e| bad(e.to_string()))?;
    if version != CHECKPOINT_VERSION {
        return Err(bad(format!(
            "version {version} (this trainer reads {CHECKPOINT_VERSION}); train the run again"
        )));
    }
    postcard::from_bytes(body).map_err(|e| bad(e.to_string()))
}

/// `value` as postcard bytes with policy-core's CRC-32 trailer: how the trainer's own state
/// files (a run's checkpoint.bin, a sweep's plan.bin) are stored.
pub(crate) fn sealed_bytes<T: Serialize>(value: &T) -> Vec<u8> {
    let mut bytes = postcard::to_stdvec(value).expect("in-memory serialisation cannot fail");
    let end = bytes.len();
    bytes.resize(end + CRC_LEN, 0);
    seal(&mut bytes, end).expect("room for the CRC was made");
    bytes
}

/// The postcard body of [`sealed_bytes`], or why the file cannot be trusted.
pub(crate) fn unsealed_body(bytes: &[u8]) -> Result<&[u8], &'static str> {
    match unseal(bytes) {
        None => Err("shorter than its CRC"),
        Some(sealed) if !sealed.intact() => {
            Err("CRC mismatch: the file was changed or cut after it was written")
        }
        Some(sealed) => Ok(sealed.body),
    }
}

/// A progress bar on a terminal, plain log lines otherwise.
struct Progress {
    bar: Option<indicatif::ProgressBar>,
    quiet: bool,
    total: u64,
}

impl Progress {
    fn new(options: &RunOptions, cfg: &Config, done: u64) -> Progress {
        let bar = (!options.quiet && std::io::stderr().is_terminal()).then(|| {
            let bar = indicatif::ProgressBar::new(cfg.steps);
            bar.set_style(
                indicatif::ProgressStyle::with_template(
                    "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} steps {per_sec} {msg}",
                )
                .expect("a valid template"),
            );
            bar.set_position(done);
            bar
        });
        Progress {
            bar,
            quiet: options.quiet,
            total: cfg.steps,
        }
    }

    fn episode(&self, step: u64, episode: u64, ret: f64) {
        if let Some(bar) = &self.bar {
            bar.set_position(step);
            bar.set_message(format!("episode {episode} return {ret:.1}"));
        }
    }

    fn eval(&self, step: u64, r: &EvalResult) {
        let line = format!(
            "step {step}/{}: eval return {:.1} ± {:.1} over {} episodes",
            self.total, r.eval_return_mean, r.eval_return_std, r.episodes
        );
        match &self.bar {
            Some(bar) => bar.println(line),
            None if !self.quiet => eprintln!("{line}"),
            None => {}
        }
    }

    fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}
