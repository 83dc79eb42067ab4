//! The `firmware-sim` command line, as a library: the `firmware-sim` binary is
//! `main::<envs::AnyEnv>` (every `envs` plant), and a program with its own plant calls
//! `main::<envs::Episode<TheirPlant>>` to run that plant's scenario files.
//!
//! ```no_run
//! fn main() -> std::process::ExitCode {
//!     firmware_sim::cli::main::<envs::AnyEnv>()
//! }
//! ```

use std::path::PathBuf;
use std::process::ExitCode;

use crate::firmware::FilterKind;
use crate::scenario::Scenario;
use crate::sim::{RunOptions, run};
use clap::{Parser, Subcommand};

use artifacts::exit;
use envs::Model;

/// The largest policy file the firmware could hold: 1 MiB, beyond any MCU's flash.
const MAX_POLICY_BYTES: u64 = 1 << 20;
/// The largest `report.json` read back (`--baseline`, `fit --measured`), bytes.
const MAX_REPORT_BYTES: u64 = 1 << 20;

/// A `report.json`'s text.
fn read_report(path: &std::path::Path) -> Result<String, String> {
    artifacts::read_bounded(path, MAX_REPORT_BYTES)
        .map_err(|e| e.to_string())
        .and_then(|b| {
            String::from_utf8(b).map_err(|_| format!("{}: not UTF-8 text", path.display()))
        })
}

#[derive(Parser)]
#[command(
    name = "firmware-sim",
    version,
    about = "Run a policy through the simulated MCU firmware: sensors, actuator, safety filter, timing",
    long_about = "Run a policy through the simulated MCU firmware.\n\n\
        The firmware loads the policy file's bytes as the MCU would (checking its CRC), samples \
        noisy, quantised, delayed sensors, runs policy-core's int8 path, filters the action with \
        a control-barrier-function QP, and drives a rate-limited actuator; the plant is \
        integrated between ticks at a finer step and its true state is checked against the \
        scenario's bounds.\n\n\
        Exit status: 0 every check held; 1 the run failed a check (a bound violated, a deadline \
        missed, a corrupted policy booted, or the policy never commanded a tick); 2 bad input \
        (arguments, scenario, policy file) or an I/O error."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run episodes and write OUT/report.json and OUT/trajectory.png.
    ///
    /// Examples:
    ///
    ///   firmware-sim run --policy runs/pendulum.policy --scenario pendulum --report out/
    ///
    ///   firmware-sim run --policy cp.policy --scenario cartpole-swingup --filter none --report out-none/
    ///
    ///   firmware-sim run --policy p.policy --scenario my-scenario.toml --episodes 10 --report out/
    Run(RunArgs),
    /// Robustness to a plant that is not the model: every policy on the scenario's world
    /// with one parameter of the true plant scaled by each factor (the firmware keeps the
    /// model); per group and factor the task return, interventions and violations, into
    /// OUT/mismatch.json and OUT/mismatch.png.
    ///
    /// Examples:
    ///
    ///   firmware-sim mismatch --scenario pendulum --parameter m --factors 0.7,0.85,1,1.15,1.3 --policy runs/p.policy --out out/
    ///
    ///   firmware-sim mismatch --scenario pendulum --parameter m --policy plain=a.policy --policy aware=b.policy --out out/
    Mismatch {
        /// Built-in scenario or a TOML file.
        #[arg(long)]
        scenario: String,
        /// The plant parameter to scale (the pendulum's m or l; the cart-pole's cart_mass,
        /// pole_mass, pole_length, slider_damping or hinge_damping; or actuator_gain).
        #[arg(long)]
        parameter: String,
        /// Factors on the model's value.
        #[arg(long, value_delimiter = ',', default_value = "0.7,0.85,1,1.15,1.3")]
        factors: Vec<f64>,
        /// A policy file, or LABEL=FILE (a label without `/`) to group several (one curve per label; e.g. the
        /// seeds of one training setting). Repeat for each.
        #[arg(long, required = true)]
        policy: Vec<String>,
        /// Episodes per policy and factor (default: the scenario's).
        #[arg(long)]
        episodes: Option<u32>,
        /// Safety filter: cbf-qp, embedded or none.
        #[arg(long, value_enum, default_value = "embedded")]
        filter: FilterKind,
        /// Seed of initial states and sensor noise (the same episodes for every policy).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Folder for mismatch.json and mismatch.png.
        #[arg(long)]
        out: PathBuf,
    },
    /// Build the firmware (the golden-vector and closed-loop binary `firmware`, and the
    /// processor-in-the-loop binary `pil`) for one target, with its board feature, Rust target
    /// and CPU; prints the folder of the ELFs.
    ///
    /// The build embeds the scenario's deployment config and links the one plant model it
    /// names.
    ///
    /// Examples:
    ///
    ///   firmware-sim build-firmware --target qemu:mps2-an500
    ///
    ///   firmware-sim run --policy p.policy --scenario pendulum --target qemu:mps2-an500 --report out/
    ///
    ///   firmware-sim build-firmware --target qemu:netduinoplus2 --scenario cartpole-swingup
    BuildFirmware {
        /// `qemu:<machine>`, as for `run --target`.
        #[arg(long)]
        target: String,
        /// Built-in scenario or a TOML file whose deployment the firmware embeds.
        #[arg(long, default_value = "pendulum")]
        scenario: String,
        /// The policy file the `firmware` binary flies in closed loop (default: the
        /// repository's pendulum fixture; the `pil` binary takes its policy over the link).
        #[arg(long)]
        policy: Option<PathBuf>,
        /// The firmware crate's folder: `firmware/`, or a firmware crate of your own plant
        /// built on it (`examples/dc-motor/firmware`: its binary is the crate's name).
        #[arg(long, default_value = "firmware")]
        firmware_dir: PathBuf,
    },
    /// Which MCU can host this deployment: for each of the six cores, the policy's tick
    /// through the core's measured timing model at its board's clock against the scenario's
    /// budget, and the firmware's flash and RAM against the board's, with a verdict. Exit 1
    /// when no core fits. Pick a board before buying one.
    ///
    /// Examples:
    ///
    ///   firmware-sim fit --policy runs/pendulum.policy --scenario pendulum
    ///
    ///   firmware-sim fit --policy cp.policy --scenario cartpole-swingup --json
    ///
    /// A plant measured on no core (your own) is costed with the pendulum's figures, and the
    /// rows say so; give the reports of runs in the loop (`run --target qemu:<machine>`) with
    /// --measured for their cores' real ticks:
    ///
    ///   dc-motor-sim fit --policy dc.policy --scenario dc-motor.toml --measured pil/report.json
    Fit {
        /// The int8 policy file (`trainer export`).
        #[arg(long)]
        policy: PathBuf,
        /// Built-in scenario or a TOML file: the deployment (control period, budget share,
        /// filter).
        #[arg(long)]
        scenario: String,
        /// Cost the tick without the safety filter (as `run --filter none`).
        #[arg(long)]
        no_filter: bool,
        /// Print the verdicts as JSON.
        #[arg(long)]
        json: bool,
        /// A `report.json` of a run in the loop (`run --target`) of this deployment: its
        /// core is judged by the measured worst tick instead of the model. Repeatable.
        #[arg(long, value_name = "REPORT")]
        measured: Vec<PathBuf>,
    },
    /// Write a scenario's deployment config: the controller's part of it (sensor channels,
    /// latency, prediction horizon, actuator range and slew, safe action, barriers and filter
    /// gains, tick period) as postcard under a CRC-32, for the firmware to embed next to the
    /// policy file.
    ///
    /// Examples:
    ///
    ///   firmware-sim bundle --scenario pendulum --out pendulum.config
    ///
    ///   firmware-sim bundle --scenario pendulum --out pendulum.config --c-array   # + .h and .c
    ///
    ///   FIRMWARE_CONFIG=$PWD/pendulum.config cargo run --release   # in firmware/
    Bundle {
        /// Built-in scenario or a TOML file.
        #[arg(long)]
        scenario: String,
        /// Leave the safety filter out (as `run --filter none`).
        #[arg(long)]
        no_filter: bool,
        /// The file to write (atomically).
        #[arg(long)]
        out: PathBuf,
        /// Also write OUT.h and OUT.c: the config as an aligned `const uint8_t` array that a
        /// C build compiles in (its name is OUT's file name with `_` for other characters).
        #[arg(long)]
        c_array: bool,
        /// Replace OUT (and OUT.h, OUT.c) if they exist.
        #[arg(long)]
        force: bool,
    },
}

/// `firmware-sim run`'s arguments.
#[derive(clap::Args)]
struct RunArgs {
    /// Policy file written by `trainer export`.
    #[arg(long)]
    policy: PathBuf,
    /// Built-in scenario (pendulum, cartpole-swingup, pendulum-faults,
    /// pendulum-corrupt-policy, pendulum-mass-randomised) or a TOML file.
    #[arg(long)]
    scenario: String,
    /// Episodes (default: the scenario's).
    #[arg(long)]
    episodes: Option<u32>,
    /// Safety filter: cbf-qp (clarabel), embedded (the MCU's closed form) or none.
    #[arg(long, value_enum, default_value = "cbf-qp")]
    filter: FilterKind,
    /// Seed of initial states and sensor noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Run the world on a plant that is not the firmware's model: comma-separated
    /// `parameter=factor` (e.g. `m=1.3` for a pendulum 30% heavier, `actuator_gain=0.9`),
    /// each replacing the scenario's `[mismatch]` entry of that name by a fixed factor.
    #[arg(long, value_name = "NAME=FACTOR,...", value_delimiter = ',', value_parser = parse_mismatch)]
    plant_mismatch: Vec<(String, f64)>,
    /// Folder for report.json and trajectory.png.
    #[arg(long)]
    report: PathBuf,
    /// Print the report's JSON instead of a summary.
    #[arg(long)]
    json: bool,
    /// Also run the control task in the loop on this target, `qemu:<machine>`: microbit
    /// (Cortex-M0), mps2-an385 (M3), netduinoplus2 (M4F), mps2-an500 (M7), mps2-an505
    /// (M33) or mps3-an547 (M55). Every tick the sample goes to the target, and its
    /// command, status and instructions come back; any bit of difference from the
    /// simulated firmware fails the run.
    #[arg(long)]
    target: Option<String>,
    /// The PIL firmware the target runs (default: where `firmware-sim build-firmware`
    /// puts it for the target and the scenario's plant,
    /// firmware/target/<machine>-<plant>/<triple>/release/pil). The run's deadline is
    /// then judged for that core: its measured instructions per tick at its clock.
    #[arg(long)]
    firmware: Option<PathBuf>,
    /// A timing regression test: an earlier run's report.json. The run fails (exit 1)
    /// when its worst tick's instructions (measured in the loop with --target, modelled
    /// otherwise), flash or RAM exceed the baseline's by more than --tolerance, and says
    /// which and by how much.
    #[arg(long, value_name = "REPORT_JSON")]
    baseline: Option<PathBuf>,
    /// How far above the baseline a figure may go, percent.
    #[arg(long, default_value_t = 0.0, value_name = "PCT", requires = "baseline")]
    tolerance: f64,
    /// Also write the run's checks as JUnit XML (GitLab, Jenkins and GitHub's test
    /// reporters read it), atomically.
    #[arg(long, value_name = "FILE")]
    junit: Option<PathBuf>,
    /// Replace the --junit file if it exists.
    #[arg(long)]
    force: bool,
}

/// Parses the process's arguments, runs the command for the plants of `M` and gives its exit
/// status (0 every check held, 1 a check failed, 2 bad input or I/O), a one-line message on
/// stderr for any failure.
pub fn main<M: Model>() -> ExitCode {
    let cli: Cli = artifacts::parse_args("firmware-sim");
    match execute::<M>(cli) {
        Ok(code) => ExitCode::from(code),
        Err(e) => {
            eprintln!("firmware-sim: {}", artifacts::printable(&e));
            ExitCode::from(exit::BAD_INPUT)
        }
    }
}

fn execute<M: Model>(cli: Cli) -> Result<u8, String> {
    let args = match cli.command {
        Command::Run(args) => args,
        Command::BuildFirmware {
            target,
            scenario,
            policy,
            firmware_dir,
        } => {
            let spec = crate::pil::machine(&target).map_err(|e| e.to_string())?;
            let scenario = Scenario::load(&scenario)
                .and_then(Scenario::resolve_for::<M>)
                .map_err(|e| e.to_string())?;
            let config = scenario.deployment_bytes(true);
            let dir = spec.build_firmware_for(&firmware_dir, &config, policy.as_deref())?;
            artifacts::outln!("{}", dir.display());
            return Ok(exit::OK);
        }
        Command::Fit {
            policy,
            scenario,
            no_filter,
            json,
            measured,
        } => {
            let scenario = Scenario::load(&scenario)
                .and_then(Scenario::resolve_for::<M>)
                .map_err(|e| e.to_string())?;
            let bytes =
                artifacts::read_bounded(&policy, MAX_POLICY_BYTES).map_err(|e| e.to_string())?;
            let measured = measured
                .iter()
                .map(|path| {
                    crate::fit::InTheLoop::parse(&read_report(path)?, scenario.env.spec().name)
                        .map_err(|e| format!("{}: {e}", path.display()))
                })
                .collect::<Result<Vec<_>, _>>()?;
            let rows = crate::fit::fit(&scenario, &bytes, !no_filter, &measured)
                .map_err(|e| e.to_string())?;
            let text = if json {
                serde_json::to_string_pretty(&rows).expect("the verdicts serialise") + "\n"
            } else {
                fit_table(&rows, scenario.env.spec().name)
            };
            artifacts::stdout::write(&text);
            return Ok(if rows.iter().any(|r| r.fits) {
                exit::OK
            } else {
                exit::CHECK_FAILED
            });
        }
        Command::Mismatch {
            scenario,
            parameter,
            factors,
            policy,
            episodes,
            filter,
            seed,
            out,
        } => {
            let scenario = Scenario::load(&scenario).map_err(|e| e.to_string())?;
            let policies = policy
                .iter()
                .map(|p| {
                    // LABEL=FILE, or a file (whose path may hold a `=` after a `/`).
                    let (label, path) = match p.split_once('=') {
                        Some((l, f)) if !l.contains('/') => (l.to_string(), PathBuf::from(f)),
                        _ => (p.clone(), PathBuf::from(p)),
                    };
                    let bytes = artifacts::read_bounded(&path, MAX_POLICY_BYTES)
                        .map_err(|e| e.to_string())?;
                    Ok((label, bytes))
                })
                .collect::<Result<Vec<_>, String>>()?;
            std::fs::create_dir_all(&out)
                .and_then(|()| tempfile::tempfile_in(&out).map(drop))
                .map_err(|e| format!("{}: {e}", out.display()))?;
            let options = RunOptions {
                episodes: episodes.unwrap_or(scenario.episodes),
                filter,
                seed,
                progress: false,
                target: None,
            };
            let rows =
                crate::mismatch::sweep::<M>(&scenario, &parameter, &factors, &policies, &options)
                    .map_err(|e| e.to_string())?;
            artifacts::stdout::write(&crate::mismatch::table(&rows, &parameter));
            let json = out.join("mismatch.json");
            let text = serde_json::to_string_pretty(&rows).expect("the rows serialise") + "\n";
            artifacts::write_atomic(&json, text.as_bytes())
                .map_err(|e| format!("{}: {e}", json.display()))?;
            let png = out.join("mismatch.png");
            artifacts::replace_with(&png, |tmp| {
                crate::mismatch::plot(&rows, &parameter, &scenario.name, tmp)
                    .map_err(std::io::Error::other)
            })
            .map_err(|e| format!("{}: {e}", png.display()))?;
            return Ok(exit::OK);
        }
        Command::Bundle {
            scenario,
            no_filter,
            out,
            c_array,
            force,
        } => {
            let c_files = artifacts::c_array::paths(&out);
            let outputs = std::iter::once(&out).chain(c_files.iter().filter(|_| c_array));
            for p in outputs {
                artifacts::check_output(p, force).map_err(|e| e.to_string())?;
            }
            let scenario = Scenario::load(&scenario)
                .and_then(Scenario::resolve_for::<M>)
                .map_err(|e| e.to_string())?;
            let bytes = scenario.deployment_bytes(!no_filter);
            artifacts::write_atomic(&out, &bytes).map_err(|e| format!("{}: {e}", out.display()))?;
            if c_array {
                for (path, text) in artifacts::c_array::render(&out, &bytes, "firmware-sim bundle")
                {
                    artifacts::write_atomic(&path, text.as_bytes())
                        .map_err(|e| format!("{}: {e}", path.display()))?;
                }
            }
            artifacts::outln!("{}: {} bytes", out.display(), bytes.len());
            return Ok(exit::OK);
        }
    };
    let mut scenario = Scenario::load(&args.scenario).map_err(|e| e.to_string())?;
    for (name, factor) in &args.plant_mismatch {
        scenario.mismatch.insert(name.clone(), [*factor, *factor]);
    }
    let scenario = scenario.resolve_for::<M>().map_err(|e| e.to_string())?;
    let bytes =
        artifacts::read_bounded(&args.policy, MAX_POLICY_BYTES).map_err(|e| e.to_string())?;
    // A long run must not end in a folder it cannot write: find out first.
    std::fs::create_dir_all(&args.report)
        .and_then(|()| tempfile::tempfile_in(&args.report).map(drop))
        .map_err(|e| format!("{}: {e}", args.report.display()))?;
    let options = RunOptions {
        episodes: args.episodes.unwrap_or(scenario.scenario.episodes),
        filter: args.filter,
        seed: args.seed,
        progress: !args.json,
        target: args
            .target
            .clone()
            .map(|t| {
                let elf = args.firmware.clone().unwrap_or_else(|| {
                    crate::pil::machine(&t).map_or_else(
                        |_| PathBuf::new(),
                        |m| {
                            PathBuf::from("firmware")
                                .join(m.elf_dir(&scenario.scenario.plant))
                                .join("pil")
                        },
                    )
                });
                crate::pil::Target::parse(&t, &elf)
            })
            .transpose()
            .map_err(|e| e.to_string())?,
    };
    let (baseline, tolerance, junit) = (&args.baseline, args.tolerance, &args.junit);
    if let Some(path) = junit {
        artifacts::check_output(path, args.force).map_err(|e| e.to_string())?;
    }
    // A baseline that cannot be read is bad input, found before the run.
    let baseline = baseline
        .as_ref()
        .map(|path| {
            read_report(path).and_then(|t| {
                crate::baseline::Figures::parse(&t).map_err(|e| format!("{}: {e}", path.display()))
            })
        })
        .transpose()?;
    let mut result = run(&scenario, &bytes, &options).map_err(|e| e.to_string())?;
    if let Some(baseline) = &baseline {
        let checks = crate::baseline::Figures::of(&result)
            .against(baseline, tolerance)
            .map_err(|e| e.to_string())?;
        for c in checks {
            result.check(&c.name, c.failure);
        }
    }
    if let Some(path) = &junit {
        artifacts::write_atomic(path, crate::baseline::junit(&result).as_bytes())
            .map_err(|e| format!("{}: {e}", path.display()))?;
    }
    let text = if args.json {
        serde_json::to_string_pretty(&result).expect("the report serialises") + "\n"
    } else {
        summary(&result, &args.report)
    };
    // The figures reach stdout even if the report cannot be written. A closed pipe
    // (`| head`) is not an error of the run.
    artifacts::stdout::write(&text);
    result.write(&args.report).map_err(|e| e.to_string())?;
    Ok(if result.passed {
        exit::OK
    } else {
        exit::CHECK_FAILED
    })
}

fn fit_table(rows: &[crate::fit::Fit], plant: &str) -> String {
    use std::fmt::Write;
    let mut out = String::from(
        "core        machine        clock    instructions/tick  tick us / budget us   flash KiB / board   RAM KiB / board  verdict\n",
    );
    for r in rows {
        let _ = writeln!(
            out,
            "{:<11} {:<14} {:>3} MHz  {:>17.0}  {:>8.1} / {:<8.0} {:>7.1} / {:<8.0} {:>6.1} / {:<7.0} {}{}",
            r.core,
            r.machine,
            r.clock_hz / 1_000_000,
            r.tick_instructions,
            r.tick_us,
            r.budget_us,
            r.flash_bytes as f64 / 1024.0,
            r.board_flash_bytes as f64 / 1024.0,
            r.ram_bytes as f64 / 1024.0,
            r.board_ram_bytes as f64 / 1024.0,
            if r.fits { "fits" } else { "does not fit" },
            match (r.tick_from.as_str(), r.measured_for_plant) {
                ("model", true) => String::new(),
                ("model", false) => " (pendulum's figures)".to_string(),
                (from, true) => format!(" (tick measured on {from})"),
                (from, false) => {
                    format!(" (tick measured on {from}; flash and RAM the pendulum's)")
                }
            }
        );
    }
    let fitting = rows.iter().filter(|r| r.fits).count();
    let stand_in = rows
        .iter()
        .filter(|r| r.fits && r.tick_from == "model" && !r.measured_for_plant)
        .count();
    let _ = write!(
        out,
        "{fitting} of {} cores host this {plant} deployment",
        rows.len()
    );
    let _ = if stand_in > 0 {
        writeln!(
            out,
            " ({stand_in} on the pendulum's figures: {plant} is measured on no core; run it in the loop with `run --target` and pass its report with --measured)"
        )
    } else {
        writeln!(out)
    };
    out
}

fn summary(r: &crate::report::Report, dir: &std::path::Path) -> String {
    use std::fmt::Write;
    let mut out = String::new();
    if !r.boot.ok {
        let _ = writeln!(
            out,
            "boot refused: {} (the firmware never drove the actuator)",
            r.boot.error.as_deref().unwrap_or("")
        );
    } else {
        let _ = writeln!(
            out,
            "{} episodes x {} ticks of {} ({} filter): {} violating ticks in {} episodes (worst {:.4}), {} interventions (largest {:.4}), {} infeasible, {} policy ticks, {} safe-action ticks",
            r.episodes,
            r.ticks_per_episode,
            r.scenario,
            serde_json::to_string(&r.filter)
                .unwrap_or_default()
                .trim_matches('"'),
            r.violations,
            r.violation_episodes,
            r.worst_violation,
            r.interventions,
            r.largest_correction,
            r.infeasible_ticks,
            r.policy_ticks,
            r.fallback_ticks,
        );
        if let Some(t) = &r.task_return {
            let _ = writeln!(
                out,
                "task return {:.2} ± {:.2} per episode (worst {:.2})",
                t.mean, t.std, t.min
            );
        }
        if let Some(t) = &r.timing {
            // In the loop the deadline is the measured one (the line below).
            let misses = match &r.pil {
                None => format!(", {} deadline misses", r.deadline_misses),
                Some(_) => String::new(),
            };
            let unmeasured = if t.cycles.io_measured {
                String::new()
            } else {
                format!(
                    " (its estimator costed as the {}'s: {} is measured on no core; run it in the loop with --target)",
                    deployment::cost::FALLBACK_PLANT,
                    r.plant
                )
            };
            let _ = writeln!(
                out,
                "tick on {} (modelled, {}): {} MACs, {:.1} us of a {:.0} us budget ({:.1}%){misses}{unmeasured}",
                r.plant,
                t.target,
                t.ops.macs,
                t.tick_us,
                t.budget_us,
                100.0 * t.budget_used,
            );
        }
        if let Some(q) = &r.qp {
            let _ = writeln!(
                out,
                "clarabel: {} solves, median {:.1} us, p99 {:.1} us, {} iterations median; embedded f32 filter within {:.2e} of it (its rounding bound at most {:.2e}; beyond it on {} ticks)",
                q.solves,
                q.median_us,
                q.p99_us,
                q.iterations_median,
                r.embedded_max_diff,
                r.embedded_max_bound,
                r.embedded_beyond_bound
            );
        }
        if let Some(p) = &r.pil {
            let i = p
                .instructions
                .map(|i| {
                    format!(
                        "instructions per tick min {} median {} p99 {} max {} (timing model: {:.0} cycles)",
                        i.min, i.median, i.p99, i.max, p.model_tick_cycles
                    )
                })
                .unwrap_or_default();
            let _ = writeln!(
                out,
                "in the loop on {}: {} of {} ticks bit-identical to the simulated firmware in {:.1} s; {i}",
                p.target,
                p.ticks - p.mismatched_ticks,
                p.ticks,
                p.wall_s
            );
            let _ = writeln!(
                out,
                "tick on {} at {:.0} MHz: at most {:.1} us of a {:.0} us budget ({:.1}%), {} deadline misses",
                p.target,
                f64::from(p.clock_hz) / 1e6,
                p.worst_tick_us,
                p.budget_us,
                100.0 * p.worst_tick_us / p.budget_us,
                p.deadline_misses
            );
        }
        for f in &r.faults {
            let _ = writeln!(
                out,
                "fault {}: active {} ticks, acted on predicted state on {}, safe action on {}, violations {}",
                f.fault.kind(),
                f.active_ticks,
                f.predicted_ticks,
                f.safe_action_ticks,
                f.violations
            );
        }
    }
    for f in &r.failures {
        let _ = writeln!(out, "FAILED: {f}");
    }
    let _ = writeln!(
        out,
        "{} -> {}",
        if r.passed { "passed" } else { "failed" },
        dir.display()
    );
    out
}

/// One of `--plant-mismatch`'s `name=factor` (the scenario checks the name and the factor).
fn parse_mismatch(pair: &str) -> Result<(String, f64), String> {
    let (name, factor) = pair
        .split_once('=')
        .ok_or_else(|| format!("`{pair}` is not name=factor"))?;
    let factor: f64 = factor
        .trim()
        .parse()
        .map_err(|_| format!("`{factor}` in `{pair}` is not a number"))?;
    Ok((name.trim().to_string(), factor))
}
