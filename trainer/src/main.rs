//! The `trainer` command.

use clap::{Parser, Subcommand};
use envs::EnvId;
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use trainer::rollout::{Reset, RolloutError, parse_actions, parse_state, rollout};

/// Train, evaluate, export and replay continuous-control policies.
#[derive(Parser)]
#[command(version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Replay an action sequence through an environment and print the trajectory as CSV.
    ///
    /// Prints `t,action0..,obs0..,reward,terminated,truncated`: a first row `t=-1` with the
    /// reset observation, then one row per action until the episode terminates or is
    /// truncated. Floats round-trip exactly. Example:
    ///
    ///   trainer rollout --env pendulum --init-state 0.86,-0.46 --actions actions.csv
    #[command(verbatim_doc_comment)]
    Rollout {
        /// Environment: pendulum, mountain-car, cartpole-swingup or reacher.
        #[arg(long)]
        env: String,
        /// Initial physical state, comma-separated (pendulum: theta,thetadot;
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
    },
}

/// Exit code for bad input: unknown environment, unreadable or malformed files, bad values.
const EXIT_BAD_INPUT: u8 = 2;
/// Exit code for failing to write output (e.g. a full disk).
const EXIT_IO: u8 = 1;

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err((code, message)) => {
            eprintln!("trainer: {message}");
            ExitCode::from(code)
        }
    }
}

fn run(cli: Cli) -> Result<(), (u8, String)> {
    let bad = |m: String| (EXIT_BAD_INPUT, m);
    match cli.command {
        Command::Rollout {
            env,
            init_state,
            seed,
            actions,
        } => {
            let id: EnvId = env.parse().map_err(|e| bad(format!("--env {env}: {e}")))?;
            let reset = match init_state {
                Some(text) => {
                    Reset::State(parse_state(&text).map_err(|e| bad(format!("--init-state: {e}")))?)
                }
                None => Reset::Seed(seed),
            };
            let text = std::fs::read_to_string(&actions)
                .map_err(|e| bad(format!("{}: {e}", actions.display())))?;
            let actions_list = parse_actions(&text, id.spec().act_dim)
                .map_err(|e| bad(format!("{}: {e}", actions.display())))?;
            let stdout = std::io::stdout();
            let mut out = std::io::BufWriter::new(stdout.lock());
            let result = rollout(id, reset, &actions_list, &mut out).and_then(|_| {
                out.flush()?;
                Ok(())
            });
            match result {
                Ok(()) => Ok(()),
                Err(RolloutError::Write(e)) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
                Err(e @ RolloutError::Write(_)) => Err((EXIT_IO, e.to_string())),
                Err(e @ RolloutError::InitialState(_)) => Err(bad(e.to_string())),
                Err(e) => Err(bad(format!("{}: {e}", actions.display()))),
            }
        }
    }
}
