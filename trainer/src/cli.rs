//! The `trainer` command line, as a library: the `trainer` binary is `cli::main`, and a
//! program that [registers](crate::environment::register) its own plant calls it to give
//! that plant the whole command (`train`, `eval`, `export`, `compare`, `rollout`).
//!
//! ```no_run
//! // A user's own trainer binary registers their plant first (examples/dc-motor):
//! // trainer::environment::register::<dc_motor::DcMotor>().unwrap();
//! fn main() -> std::process::ExitCode {
//!     trainer::cli::main()
//! }
//! ```

use crate::agent::Agent;
use crate::baseline::{Controller, ScoreTable, evaluate_baseline};
use crate::compare::{self, CompareError, Comparison, CurvePoint};
use crate::config::{Config, ConfigError, Overrides};
use crate::environment::EnvName;
use crate::eval::{EVAL_SEED_BASE, EvalResult, evaluate_agent_in};
use crate::export::{ExportError, ExportOptions, HostPolicy, evaluate_policy, export_run};
use crate::report::{Report, ReportError};
use crate::rollout::{Reset, RolloutError, parse_actions, parse_state, rollout, rollout_rendered};
use crate::sweep::{self, Sweep, SweepError, Tally, local, slurm};
use crate::train::{Run, RunOptions, TrainError, load_checkpoint};
use crate::{plot, q_estimates};
use artifacts::exit;
use clap::{Args, Parser, Subcommand};
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

/// Train, evaluate, export and replay continuous-control policies.
///
/// Exit status, the same for every subcommand and for firmware-sim: 0 ok; 1 the work ran and
/// a check failed (training diverged); 2 bad input (arguments, files, values) or an I/O error.
#[derive(Parser)]
#[command(version, about, long_about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

// Parsed once at start-up: the size of the `train` variant's flags costs nothing.
#[allow(clippy::large_enum_variant)]
/// The most evaluation episodes a command runs: more is a typo (100,000 pendulum episodes
/// are 20 million steps), and buffers are sized from the count.
const MAX_EVAL_EPISODES: usize = 100_000;

/// `--episodes`: 1 to [`MAX_EVAL_EPISODES`].
fn episodes_in_range(text: &str) -> Result<usize, String> {
    match text.parse::<usize>() {
        Ok(n) if (1..=MAX_EVAL_EPISODES).contains(&n) => Ok(n),
        _ => Err(format!("must be 1 to {MAX_EVAL_EPISODES}")),
    }
}

/// A plot's path: PNG is the one format written, and the encoder picks it by the extension.
fn png_path(text: &str) -> Result<PathBuf, String> {
    let path = PathBuf::from(text);
    match path.extension().and_then(|e| e.to_str()) {
        Some(e) if e.eq_ignore_ascii_case("png") => Ok(path),
        _ => Err("must name a .png file (the plots are PNG)".into()),
    }
}

/// The evaluation episodes of `trainer eval` and `trainer baseline`, and how they print.
#[derive(Args)]
pub struct EvalEpisodes {
    /// Episodes to run (1 to 100,000).
    #[arg(long, default_value_t = 10, value_parser = episodes_in_range)]
    episodes: usize,
    /// Seed of the first episode.
    #[arg(long, default_value_t = EVAL_SEED_BASE)]
    seed: u64,
    /// Print one JSON object (eval_return_mean, eval_return_std, episodes, returns, seed;
    /// `eval --q-vs-return` adds q_vs_return: gamma, and for all states and for those with a
    /// full horizon, states, correlation and mean_bias).
    #[arg(long)]
    json: bool,
}

impl EvalEpisodes {
    /// `(episodes, seed, json)`.
    fn parts(&self) -> (usize, u64, bool) {
        (self.episodes, self.seed, self.json)
    }
}

#[derive(Subcommand)]
// One value per process, parsed once: `train`'s many flags cost nothing worth boxing.
#[allow(clippy::large_enum_variant)]
enum Command {
    /// Train a policy with DDPG or TD3 and write a run folder.
    ///
    /// Every setting has a default from the preset (--preset, or `preset` in the --config
    /// file; zoo if neither), which the TOML file (--config) overrides, which flags override;
    /// `--print-config` prints the result and exits. The resolved configuration is saved as
    /// OUT/config.toml. The run folder also gets metrics.csv, checkpoint.bin (atomic, at step
    /// 0 and every --checkpoint-freq steps), summary.json and learning_curve.png. A folder is
    /// locked while a run trains in it. Examples:
    ///
    ///   trainer train --env pendulum --preset zoo --steps 20000 --seed 0 --out runs/pendulum
    ///   trainer train --preset tiny --algo td3 --out runs/td3-tiny
    ///   trainer train --preset paper --env cartpole-swingup --print-config
    ///   trainer train --resume runs/pendulum      # continue after a crash or kill -9
    #[command(verbatim_doc_comment, allow_negative_numbers = true)]
    Train {
        /// TOML file with any configuration fields (applied over the preset).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Run folder to create.
        #[arg(long, required_unless_present_any = ["resume", "print_config"])]
        out: Option<PathBuf>,
        /// Print the resolved configuration (preset, then --config, then flags) as TOML and
        /// exit.
        #[arg(long, conflicts_with = "resume")]
        print_config: bool,
        /// Continue the run in this folder from its last checkpoint (other settings are the run's).
        #[arg(long, conflicts_with_all = ["out", "config"])]
        resume: Option<PathBuf>,
        /// No progress bar or log lines.
        #[arg(long)]
        quiet: bool,
        /// Threads for the update step. 2 splits each minibatch between two threads (with
        /// batch norm: runs independent products side by side), worth it for 400-300 nets at
        /// batch 256, not for 64-64 or the paper's batch of 64. Results are deterministic for a given count; with batch norm they
        /// are bit-identical for any count, without it equal up to rounding.
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u16).range(1..=2))]
        threads: u16,
        #[command(flatten)]
        overrides: Overrides,
    },
    /// Evaluate a deterministic policy (no exploration noise): a run's float actor, or a
    /// policy file through policy-core exactly as the firmware runs it.
    ///
    /// Episodes start from reset(seed), reset(seed+1), ...; the default seed keeps them apart
    /// from every training seed. Examples:
    ///
    ///   trainer eval --run runs/pendulum --episodes 10 --json
    ///   trainer eval --policy pendulum.policy --episodes 10
    #[command(verbatim_doc_comment)]
    Eval {
        /// The run folder (its checkpoint's float actor).
        #[arg(long, required_unless_present = "policy", conflicts_with = "policy")]
        run: Option<PathBuf>,
        /// A policy file from `trainer export` (its environment is recorded in the file).
        #[arg(long)]
        policy: Option<PathBuf>,
        /// With --policy: use the f32 reference path instead of int8.
        #[arg(long)]
        f32: bool,
        #[command(flatten)]
        episodes: EvalEpisodes,
        /// With --run: also plot the critic's estimate Q(s, mu(s)) against the discounted
        /// return observed from each state of the episodes (the paper's Figure 3) into this
        /// PNG, and report their correlation and mean bias (estimate minus return), over all
        /// states and over those whose observed return is complete (the episode terminated,
        /// or 1/(1-gamma) steps followed).
        #[arg(long, value_name = "PNG", value_parser = png_path)]
        q_vs_return: Option<PathBuf>,
        /// Replace the --q-vs-return PNG if it exists.
        #[arg(long)]
        force: bool,
    },
    /// Export a run's actor as a policy-core int8 policy file.
    ///
    /// Folds batch norm and observation normalisation into the layers (and convolutions, for a
    /// run on pixels), calibrates activation ranges on rollouts of the float actor, quantises
    /// per output channel (per filter), and writes OUT (atomically), OUT.golden (observations
    /// or images, and exact int8 actions, for bit-exactness checks on the target) and
    /// OUT.parity.json (int8 against float: action errors, the mean return's change
    /// (int8 - float) / |float|, "better" or "worse", and the firmware's policy and scratch
    /// types), whose figures it also prints. A run on pixels is calibrated on 1024 images and
    /// its file has no f32 weights. OUT may not be one of the run's own files. Examples:
    ///
    ///   trainer export --run runs/pendulum --out pendulum.policy
    ///   trainer export --run runs/pixels-pendulum --out camera.policy --golden 8 --episodes 50
    ///   trainer export --run runs/pendulum --out pendulum.policy --c-array   # + .h and .c
    #[command(verbatim_doc_comment)]
    Export {
        /// The run folder.
        #[arg(long)]
        run: PathBuf,
        /// The policy file to write.
        #[arg(long)]
        out: PathBuf,
        /// Leave out the f32 weights of the reference path (a smaller file).
        #[arg(long)]
        int8_only: bool,
        /// Evaluation episodes for the parity report (1 to 100,000).
        #[arg(long, default_value_t = 10, value_parser = episodes_in_range)]
        episodes: usize,
        /// Golden vectors in OUT.golden (an image's record is 36,868 bytes in the `pixels`
        /// preset), at most the run's held-out states.
        #[arg(long, default_value_t = 64)]
        golden: usize,
        /// Also write OUT.h and OUT.c: the policy as an aligned `const uint8_t` array that a
        /// C build compiles in (its name is OUT's file name with `_` for other characters).
        #[arg(long)]
        c_array: bool,
        /// Replace OUT, OUT.golden, OUT.parity.json (and OUT.h, OUT.c) if they exist.
        #[arg(long)]
        force: bool,
    },
    /// Compare runs on one environment: each run's final and best evaluation, grouped by
    /// settings, and the groups' evaluation curves in one PNG.
    ///
    /// Runs that differ only in seed and budget (steps, stop threshold, checkpoints) are one
    /// group, reported with the mean and standard deviation across its seeds and labelled by
    /// preset, algorithm and the settings that depart from them. Final is a run's last
    /// evaluation, best its highest. Steps are plant steps: a run on pixels counts its agent
    /// steps times its action repeat, so runs of one plant from its state and from its pixels
    /// compare on one axis (their labels then start with the environment). Only the run
    /// folders are read. Examples:
    ///
    ///   trainer compare runs/cheetah-td3-* runs/cheetah-ddpg-* --plot cheetah.png
    ///   trainer compare runs/cp-* --up-to 500000 --json
    ///   trainer compare runs/pendulum-drq-* runs/pendulum-paper-* --up-to 60000 --plot pendulum.png
    #[command(verbatim_doc_comment)]
    Compare {
        /// Run folders.
        #[arg(required = true)]
        runs: Vec<PathBuf>,
        /// Count only evaluations at or before this plant step, to compare runs at one budget.
        #[arg(long)]
        up_to: Option<u64>,
        /// Draw each group's curve (mean over seeds, band: their range) into this PNG.
        #[arg(long, value_name = "PNG", value_parser = png_path)]
        plot: Option<PathBuf>,
        /// Replace the --plot PNG if it exists.
        #[arg(long)]
        force: bool,
        /// Print one JSON object: env, up_to, and groups, each with label, final_mean,
        /// final_std, best_mean, best_std and runs (dir, seed, final_eval, best, evals).
        #[arg(long)]
        json: bool,
    },
    /// Run many trainings from one spec: seeds x a grid x random draws of any config fields.
    ///
    /// The spec (TOML) gives `seeds` ("0..10" or a list), `threads` per run, optional `cases`
    /// (settings side by side: `[{}, { batch_norm = false }]`), `[base]` config fields, an
    /// optional `[grid]` of values to combine and an optional `[random]` block of `samples`
    /// draws (`{ uniform = [lo, hi] }`, `{ log_uniform = [lo, hi] }`, `{ choice = [...] }`). Each run is an ordinary run folder, OUT/<setting>/seed-<n>.
    /// Calling it again resumes: finished runs are skipped, interrupted ones resume from their
    /// checkpoint, failed ones (error.txt in their folder) are tried again; a spec may gain
    /// runs, but a started run's settings may not change. Ctrl-C stops cleanly.
    ///
    /// Exit status: 0 when every run has finished, 1 when some failed, diverged or were
    /// interrupted, 2 for a bad spec or folder. Examples:
    ///
    ///   trainer sweep --spec bench/sweeps/pendulum-td3-tiny.toml --out runs/pendulum-td3
    ///   trainer sweep --spec sweep.toml --out /shared/runs/s1 --backend slurm --jobs 8
    ///   trainer sweep --status --out /shared/runs/s1
    ///   trainer report runs/pendulum-td3
    #[command(verbatim_doc_comment)]
    Sweep {
        /// The sweep spec (TOML).
        #[arg(long, required_unless_present_any = ["status", "task"])]
        spec: Option<PathBuf>,
        /// The sweep folder (created; an existing one must hold this sweep).
        #[arg(long)]
        out: PathBuf,
        /// Where the runs run: local (this machine) or slurm (one sbatch job array).
        #[arg(long, value_enum, default_value_t = Backend::Local)]
        backend: Backend,
        /// The most runs at once (local default: cores / threads per run; slurm: the
        /// array's %K throttle, none by default).
        #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
        jobs: Option<u32>,
        /// slurm: wait for the job array to finish (sbatch --wait), then report as local does.
        #[arg(long, requires = "spec")]
        wait: bool,
        /// Print how the runs of OUT stand (exit 0 when all have finished, 1 otherwise).
        #[arg(long, conflicts_with_all = ["spec", "task"])]
        status: bool,
        /// Train run I of OUT's plan in this process (what each local process and Slurm
        /// array task runs).
        #[arg(long, value_name = "I", hide = true, conflicts_with = "spec")]
        task: Option<usize>,
        /// No progress display or per-run lines.
        #[arg(long)]
        quiet: bool,
    },
    /// Tables of a sweep's (or any folder of runs') results with statistics across seeds.
    ///
    /// One table per environment, one row per setting (runs that differ only in seed and
    /// budget): seeds, interquartile mean of the final evaluation returns with its 95%
    /// stratified-bootstrap interval (rliable's definitions), median, mean ± standard error,
    /// worst seed, wall and CPU seconds per run. Writes DIR/report/ (or --out):
    /// report.json, and per environment <env>-curves.png (IQM over seeds with its interval)
    /// and <env>-profile.png (performance profiles). Unfinished or diverged runs are listed,
    /// not counted. Examples:
    ///
    ///   trainer report runs/pendulum-td3
    ///   trainer report runs/mujoco --out docs/figures/mujoco --json
    #[command(verbatim_doc_comment)]
    Report {
        /// The folder of runs (searched four levels deep).
        dir: PathBuf,
        /// Where the JSON and PNGs go (default DIR/report).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print report.json instead of the tables.
        #[arg(long)]
        json: bool,
    },
    /// Run a reference controller on the evaluation episodes `trainer eval` runs.
    ///
    /// ilqg plans with the plant's own model (iLQG, Tassa et al. 2012, as model-predictive
    /// control; built-in plants only); random draws every action uniformly within the bounds.
    /// They are the 1 and the 0 of the paper's normalised scores (`trainer scores`). Prints
    /// what `trainer eval` prints. Examples:
    ///
    ///   trainer baseline --controller ilqg --env pendulum --episodes 10
    ///   trainer baseline --controller random --env cartpole-swingup --json
    #[command(verbatim_doc_comment)]
    Baseline {
        /// The controller.
        #[arg(long, value_enum)]
        controller: Controller,
        /// Environment (iLQG: pendulum, mountain-car, cartpole-swingup or reacher).
        #[arg(long)]
        env: String,
        #[command(flatten)]
        episodes: EvalEpisodes,
    },
    /// Score finished runs as the paper's Table 1: 0 for a random policy, 1 for iLQG.
    ///
    /// Reads every finished run under each DIR as `trainer report` does, runs both baselines
    /// (`trainer baseline`) on every built-in plant the runs trained on, and prints, per plant
    /// and setting, from the plant's state or its pixels (scored against the same planner on
    /// the state): the IQM of the final returns, its normalised score (return - random) /
    /// (iLQG - random), and the best run's. Example:
    ///
    ///   trainer scores runs/sweeps/pixels-pendulum runs/sweeps/pixels-cartpole
    #[command(verbatim_doc_comment)]
    Scores {
        /// Folders of runs.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Evaluation episodes of each baseline (1 to 100,000).
        #[arg(long, default_value_t = 10, value_parser = episodes_in_range)]
        episodes: usize,
        /// Print the table as one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Replay an action sequence through an environment and print the trajectory as CSV.
    ///
    /// Prints `t,action0..,obs0..,reward,terminated,truncated`: a first row `t=-1` with the
    /// reset observation, then one row per action until the episode terminates or is
    /// truncated. Floats round-trip exactly. Example:
    ///
    ///   trainer rollout --env pendulum --init-state 0.86,-0.46 --actions actions.csv
    ///   trainer rollout --env cartpole-swingup --seed 0 --actions actions.csv --render frames
    #[command(verbatim_doc_comment)]
    Rollout {
        /// Environment: pendulum, mountain-car, cartpole-swingup, reacher, or gym:<id>.
        #[arg(long)]
        env: String,
        /// Initial physical state, comma-separated, each within ±1e6 (pendulum: theta,thetadot;
        /// mountain car: position,velocity; cartpole-swingup: x,theta,xdot,thetadot;
        /// reacher: q1,q2,q1dot,q2dot,target_x,target_y).
        #[arg(long, allow_hyphen_values = true, conflicts_with = "seed")]
        init_state: Option<String>,
        /// Seed of the reset distribution (NumPy's stream, so Gymnasium's initial state).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// File with one action per line, components separated by commas.
        #[arg(long)]
        actions: PathBuf,
        /// Also draw every state as a 64x64 PNG into this new or empty folder
        /// (frame-0000.png after the reset, then one per step; built-in plants only).
        #[arg(long, value_name = "DIR")]
        render: Option<PathBuf>,
    },
}

/// Where a sweep's runs run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum Backend {
    /// This machine.
    Local,
    /// A Slurm cluster: one sbatch job array.
    Slurm,
}

/// Every way a command can fail, mapped to its exit status in one place.
#[derive(Debug, thiserror::Error)]
enum Failure {
    #[error(transparent)]
    Train(#[from] TrainError),
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Export(#[from] ExportError),
    #[error(transparent)]
    Read(#[from] artifacts::ReadError),
    #[error(transparent)]
    Compare(#[from] CompareError),
    #[error(transparent)]
    Sweep(#[from] SweepError),
    #[error(transparent)]
    Report(#[from] ReportError),
    /// The work ran and not all of it succeeded (a sweep with failed or unfinished runs).
    #[error("{0}")]
    Incomplete(String),
    #[error("{0}")]
    Rollout(String),
    #[error("{0}")]
    Usage(String),
}

impl Failure {
    /// 1 when the work ran and a check failed (a training that diverged), 2 for bad input or
    /// I/O: the same meanings as firmware-sim's.
    fn exit_code(&self) -> u8 {
        match self {
            Failure::Train(TrainError::Diverged { .. })
            | Failure::Sweep(SweepError::Run {
                source: TrainError::Diverged { .. },
                ..
            })
            | Failure::Incomplete(_) => exit::CHECK_FAILED,
            _ => exit::BAD_INPUT,
        }
    }
}

/// Parses the process's arguments, runs the command and gives its exit status (0 ok, 1 a
/// check failed, 2 bad input or I/O), a one-line message on stderr for any failure.
pub fn main() -> ExitCode {
    let cli: Cli = artifacts::parse_args("trainer");
    match run(cli) {
        Ok(()) => ExitCode::from(exit::OK),
        Err(failure) => {
            eprintln!("trainer: {}", artifacts::printable(&failure.to_string()));
            ExitCode::from(failure.exit_code())
        }
    }
}

/// Prints an evaluation as `trainer eval` does: one JSON object, or one line.
fn print_evaluation(name: &str, result: &EvalResult, json: bool) {
    if json {
        artifacts::outln!("{}", serde_json::to_string(result).expect("serialisable"));
    } else {
        artifacts::outln!(
            "{name}: eval return {:.2} ± {:.2} over {} episodes (seeds {}..{})",
            result.eval_return_mean,
            result.eval_return_std,
            result.episodes,
            result.seed,
            result.seed + result.episodes as u64 - 1
        );
    }
}

/// The largest policy file read: 16 MiB holds a 1024-wide, 8-layer actor with f32 weights.
const MAX_POLICY_BYTES: u64 = 16 << 20;
/// The largest actions file read.
const MAX_ACTIONS_BYTES: u64 = 64 << 20;

fn run(cli: Cli) -> Result<(), Failure> {
    let bad = Failure::Usage;
    match cli.command {
        Command::Train {
            config,
            out,
            print_config,
            resume,
            quiet,
            threads,
            overrides,
        } => {
            if print_config {
                artifacts::out!(
                    "{}",
                    Config::resolve(config.as_deref(), &overrides)?.to_toml()
                );
                return Ok(());
            }
            let options = RunOptions {
                quiet,
                threads: usize::from(threads),
            };
            let run = match (resume, out) {
                (Some(dir), _) => {
                    let given = overrides.given();
                    if !given.is_empty() {
                        return Err(bad(format!(
                            "--resume continues a run with its saved settings; drop --{}",
                            given.join(" --").replace('_', "-")
                        )));
                    }
                    Run::resume(&dir)?
                }
                (None, Some(out)) => {
                    Run::create(&out, Config::resolve(config.as_deref(), &overrides)?)?
                }
                (None, None) => unreachable!("clap requires --out without --resume"),
            };
            let summary = run.train(&options)?;
            artifacts::outln!(
                "eval return {:.2} ± {:.2} after {} steps and {} updates ({:.1} s wall, {:.1} s CPU)",
                summary.eval_return_mean,
                summary.eval_return_std,
                summary.env_steps,
                summary.updates,
                summary.wall_s,
                summary.cpu_s
            );
            Ok(())
        }
        Command::Export {
            run,
            out,
            int8_only,
            episodes,
            golden,
            c_array,
            force,
        } => {
            let options = ExportOptions {
                int8_only,
                episodes,
                golden,
                force,
                ..ExportOptions::default()
            };
            let c_paths = artifacts::c_array::paths(&out);
            if c_array {
                for p in &c_paths {
                    artifacts::check_output(p, force).map_err(|e| bad(e.to_string()))?;
                }
            }
            let r = export_run(&run, &out, &options)?;
            if c_array {
                let bytes = artifacts::read_bounded(&out, MAX_POLICY_BYTES)?;
                for (path, text) in artifacts::c_array::render(&out, &bytes, "trainer export") {
                    artifacts::write_atomic(&path, text.as_bytes())
                        .map_err(|source| TrainError::Io { path, source })?;
                }
            }
            for w in &r.warnings {
                eprintln!("trainer: warning: {w}");
            }
            artifacts::outln!(
                "{}: {} bytes ({} MACs); held-out |int8 - float| max {:.4} mean {:.4}; return float {:.2}, int8 {:.2} ({}){}",
                out.display(),
                r.file_bytes,
                r.macs,
                r.max_abs_error,
                r.mean_abs_error,
                r.float_actor.eval_return_mean,
                r.int8_path.eval_return_mean,
                r.int8_return_change,
                r.f32_path
                    .as_ref()
                    .map(|f| format!(", f32 path {:.2}", f.eval_return_mean))
                    .unwrap_or_default()
            );
            Ok(())
        }
        Command::Eval {
            run,
            policy,
            f32,
            episodes,
            q_vs_return,
            force,
        } => {
            let (episodes, seed, json) = episodes.parts();
            // Checked here: clap's `requires` did not refuse these combinations (clap 4.6).
            if f32 && policy.is_none() {
                return Err(bad(
                    "--f32 needs --policy (a run's actor is float already)".into()
                ));
            }
            if q_vs_return.is_some() && run.is_none() {
                return Err(bad(
                    "--q-vs-return needs --run (a policy file has no critic)".into(),
                ));
            }
            if let Some(png) = &q_vs_return {
                artifacts::check_output(png, force).map_err(|e| bad(e.to_string()))?;
            }
            let _ftz = crate::nn::flush_denormals();
            let mut estimates = None;
            let (name, result) = match (run, policy) {
                (Some(run), _) => {
                    let state = load_checkpoint(&run)?;
                    let name = &state.config.env;
                    let gamma = state.config.gamma;
                    let mut agent = Agent::from_state(state.agent, 1);
                    let rms = state.obs_rms.as_ref();
                    let r = match &q_vs_return {
                        Some(png) => {
                            let (r, report) = q_estimates::q_vs_return(
                                name, &mut agent, rms, episodes, seed, gamma,
                            )
                            .map_err(TrainError::from)?;
                            let title = format!("{name}: critic against observed returns");
                            artifacts::replace_with(png, |tmp| {
                                plot::q_vs_return(tmp, &title, &report.points)
                                    .map_err(std::io::Error::other)
                            })
                            .map_err(|source| TrainError::Io {
                                path: png.clone(),
                                source,
                            })?;
                            estimates = Some(report);
                            r
                        }
                        // Through the run's deployment, if it trained through one.
                        None => evaluate_agent_in(
                            &mut *state.config.make_env().map_err(TrainError::from)?,
                            &mut agent,
                            rms,
                            episodes,
                            seed,
                        )
                        .map_err(TrainError::from)?,
                    };
                    (name.to_string(), r)
                }
                (None, Some(path)) => {
                    let bytes = artifacts::read_bounded(&path, MAX_POLICY_BYTES)?;
                    let policy = HostPolicy::load(&bytes)
                        .map_err(|e| bad(format!("{}: {e}", path.display())))?;
                    if f32 && !policy.header().has_f32 {
                        return Err(bad(format!(
                            "{}: --f32 needs the f32 weights, which this file leaves out (an --int8-only export, or a policy on pixels); its int8 path is what runs without --f32",
                            path.display()
                        )));
                    }
                    let r = evaluate_policy(&policy, episodes, seed, f32)?;
                    (policy.env().to_string(), r)
                }
                (None, None) => unreachable!("clap requires --run or --policy"),
            };
            if json {
                let mut value = serde_json::to_value(&result).expect("serialisable");
                if let (Some(report), Some(object)) = (&estimates, value.as_object_mut()) {
                    let report = serde_json::to_value(report).expect("serialisable");
                    object.insert("q_vs_return".into(), report);
                }
                artifacts::outln!("{value}");
            } else {
                print_evaluation(&name, &result, false);
                if let (Some(r), Some(png)) = (&estimates, &q_vs_return) {
                    let full = match r.full_horizon.states {
                        0 => format!(
                            "none has a full horizon of {:.0} steps",
                            (1.0 / (1.0 - r.gamma)).ceil()
                        ),
                        n => format!(
                            "{:.3}, {:+.2} over the {n} with a full horizon",
                            r.full_horizon.correlation, r.full_horizon.mean_bias
                        ),
                    };
                    artifacts::outln!(
                        "Q(s, mu(s)) against the observed discounted return (gamma {}): correlation {:.3}, mean bias {:+.2} over {} states; {full} -> {}",
                        r.gamma,
                        r.all.correlation,
                        r.all.mean_bias,
                        r.all.states,
                        png.display()
                    );
                }
            }
            Ok(())
        }
        Command::Compare {
            runs,
            up_to,
            plot,
            force,
            json,
        } => {
            if let Some(png) = &plot {
                artifacts::check_output(png, force).map_err(|e| bad(e.to_string()))?;
            }
            let comparison = Comparison::read(&runs, up_to)?;
            if let Some(png) = &plot {
                let curves: Vec<(&str, Vec<CurvePoint>)> = comparison
                    .groups
                    .iter()
                    .map(|g| (g.label.as_str(), g.curve()))
                    .collect();
                let title = format!("{}: evaluation returns", comparison.env);
                artifacts::replace_with(png, |tmp| {
                    plot::compare_curves(
                        tmp,
                        &title,
                        (compare::CURVE_STEPS, compare::CURVE_BAND),
                        &curves,
                    )
                    .map_err(std::io::Error::other)
                })
                .map_err(|source| TrainError::Io {
                    path: png.clone(),
                    source,
                })?;
            }
            if json {
                artifacts::outln!(
                    "{}",
                    serde_json::to_string(&comparison).expect("serialisable")
                );
                return Ok(());
            }
            let budget = up_to.map_or("all evaluations".to_string(), |s| {
                format!("evaluations up to plant step {s}")
            });
            artifacts::outln!("{} ({budget})", comparison.env);
            for g in &comparison.groups {
                artifacts::outln!(
                    "{}: final {:.2} ± {:.2}, best {:.2} ± {:.2} over {} seed{}",
                    g.label,
                    g.final_mean,
                    g.final_std,
                    g.best_mean,
                    g.best_std,
                    g.runs.len(),
                    if g.runs.len() == 1 { "" } else { "s" }
                );
                for r in &g.runs {
                    artifacts::outln!(
                        "  seed {}: final {:.2} (step {}), best {:.2} (step {})  {}",
                        r.seed,
                        r.final_eval.mean,
                        r.final_eval.step,
                        r.best.mean,
                        r.best.step,
                        r.dir.display()
                    );
                }
            }
            if let Some(png) = plot {
                artifacts::outln!("-> {}", png.display());
            }
            Ok(())
        }
        Command::Sweep {
            spec,
            out,
            backend,
            jobs,
            wait,
            status,
            task,
            quiet,
        } => {
            if let Some(i) = task {
                return Ok(Sweep::open(&out)?.run_task(i)?);
            }
            if backend == Backend::Slurm && !status {
                // Before anything is written: a plan nobody can submit is of no use.
                slurm::sbatch()?;
            }
            let sweep = match &spec {
                Some(spec) => Sweep::plan(spec, &out)?,
                None => Sweep::open(&out)?,
            };
            if !status {
                let exe = std::env::current_exe().map_err(|source| TrainError::Io {
                    path: "trainer".into(),
                    source,
                })?;
                let jobs = jobs.map(|j| j as usize);
                match backend {
                    Backend::Local => {
                        let jobs = jobs.unwrap_or_else(|| local::default_jobs(sweep.threads));
                        if local::run(&sweep, &exe, jobs, quiet)? == local::Ending::Interrupted {
                            return Err(Failure::Incomplete(format!(
                                "interrupted: {}; the same command resumes",
                                Tally::of(&sweep.statuses())
                            )));
                        }
                    }
                    Backend::Slurm => {
                        let options = slurm::Submit { jobs, wait };
                        match slurm::submit(&sweep, &exe, &options)? {
                            Some(job) if !wait => {
                                artifacts::outln!(
                                    "submitted job array {job} for {}; trainer sweep --status --out {} shows progress",
                                    Tally::of(&sweep.statuses()),
                                    out.display()
                                );
                                return Ok(());
                            }
                            Some(_) | None => {}
                        }
                    }
                }
            }
            let statuses = sweep.statuses();
            for (planned, s) in sweep.runs.iter().zip(&statuses) {
                match s {
                    sweep::RunStatus::Failed(why) => {
                        artifacts::outln!("{}: failed: {why}", planned.dir)
                    }
                    sweep::RunStatus::Diverged { step } => {
                        artifacts::outln!("{}: diverged at step {step}", planned.dir)
                    }
                    _ => {}
                }
            }
            let tally = Tally::of(&statuses);
            artifacts::outln!("{}: {tally}", out.display());
            if tally.complete() {
                Ok(())
            } else {
                Err(Failure::Incomplete(format!(
                    "{} of {} runs have not finished well",
                    tally.failed + tally.diverged + tally.running + tally.waiting,
                    statuses.len()
                )))
            }
        }
        Command::Baseline {
            controller,
            env,
            episodes,
        } => {
            let (episodes, seed, json) = episodes.parts();
            let name: EnvName = env.parse().map_err(|e| bad(format!("--env {env}: {e}")))?;
            let result = evaluate_baseline(controller, &name, episodes, seed)
                .map_err(|e| bad(format!("--env {env}: {e}")))?;
            print_evaluation(&name.to_string(), &result, json);
            Ok(())
        }
        Command::Scores {
            dirs,
            episodes,
            json,
        } => {
            let reports = dirs
                .iter()
                .map(|d| Report::read(d))
                .collect::<Result<Vec<_>, _>>()?;
            let table =
                ScoreTable::new(&reports, episodes, EVAL_SEED_BASE).map_err(TrainError::from)?;
            if json {
                artifacts::outln!("{}", serde_json::to_string(&table).expect("serialisable"));
            } else {
                artifacts::out!("{}", table.markdown());
            }
            Ok(())
        }
        Command::Report { dir, out, json } => {
            let report = Report::read(&dir)?;
            let out = out.unwrap_or_else(|| dir.join("report"));
            let written = report.write(&out)?;
            if json {
                artifacts::outln!("{}", serde_json::to_string(&report).expect("serialisable"));
            } else {
                artifacts::out!("{}", report.markdown());
                for path in written {
                    artifacts::outln!("wrote {}", path.display());
                }
            }
            Ok(())
        }
        Command::Rollout {
            env,
            init_state,
            seed,
            actions,
            render,
        } => {
            let name: EnvName = env.parse().map_err(|e| bad(format!("--env {env}: {e}")))?;
            let render = match (render, &name) {
                (None, _) => None,
                (Some(dir), EnvName::Native(id)) => Some((*id, dir)),
                (Some(_), _) => {
                    return Err(bad(format!(
                        "--render draws the built-in plants only ({}); {env} is not one",
                        envs::EnvId::ALL.map(|id| id.name()).join(", ")
                    )));
                }
            };
            let reset = match init_state {
                Some(text) => {
                    Reset::State(parse_state(&text).map_err(|e| bad(format!("--init-state: {e}")))?)
                }
                None => Reset::Seed(seed),
            };
            let bytes = artifacts::read_bounded(&actions, MAX_ACTIONS_BYTES)?;
            let text = String::from_utf8(bytes)
                .map_err(|_| bad(format!("{}: not UTF-8 text", actions.display())))?;
            let act_dim = name
                .spec()
                .map_err(|e| Failure::Rollout(e.to_string()))?
                .act_dim;
            let actions_list = parse_actions(&text, act_dim)
                .map_err(|e| bad(format!("{}: {e}", actions.display())))?;
            let stdout = std::io::stdout();
            let mut out = std::io::BufWriter::new(stdout.lock());
            let result = match &render {
                Some((id, dir)) => rollout_rendered(*id, reset, &actions_list, &mut out, dir),
                None => rollout(&name, reset, &actions_list, &mut out),
            }
            .and_then(|_| {
                out.flush()?;
                Ok(())
            });
            match result {
                Ok(()) => Ok(()),
                Err(RolloutError::Write(e)) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
                Err(
                    e @ (RolloutError::Write(_)
                    | RolloutError::InitialState(_)
                    | RolloutError::Frames(..)
                    | RolloutError::FramesNotEmpty(_)),
                ) => Err(Failure::Rollout(e.to_string())),
                Err(e) => Err(Failure::Rollout(format!("{}: {e}", actions.display()))),
            }
        }
    }
}
