//! `trainer sweep` on this machine and `trainer report`: runs come back as ordinary run
//! folders, a sweep resumes after SIGKILL with the same results as one never interrupted, a
//! failed run is recorded without stopping the others, and bad specs are one-line errors
//! with exit code 2 that write nothing. The Slurm backend submits a job array to a real
//! Slurm: `.ci/run` starts a one-node cluster (`.ci/slurm`); on a developer's machine without
//! one the test is ignored, under `CI=true` it fails.

mod common;

use common::TempPath;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn trainer(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_trainer"))
        .args(args)
        .output()
        .unwrap()
}

/// Four 2,000-step `tiny` TD3 runs on pendulum: two seeds x two values of tau, checkpoints
/// every 500 steps.
const SPEC: &str = r#"
seeds = [0, 1]
[base]
preset = "tiny"
algo = "td3"
steps = 2000
learning_starts = 300
eval_freq = 1000
eval_episodes = 2
checkpoint_freq = 500
[grid]
tau = [0.005, 0.02]
"#;

const RUNS: [&str; 4] = [
    "tau=0.005/seed-0",
    "tau=0.005/seed-1",
    "tau=0.02/seed-0",
    "tau=0.02/seed-1",
];

fn write_spec(dir: &Path, text: &str) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let path = dir.join("spec.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn sweep(spec: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "sweep",
        "--spec",
        spec.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    trainer(&args)
}

/// What a run's results are: metrics.csv without its wall-clock columns, and summary.json
/// without its timings.
fn results(run: &Path) -> (String, serde_json::Value) {
    let metrics = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    let metrics = metrics
        .lines()
        .map(|l| l.rsplitn(4, ',').nth(3).unwrap().to_string())
        .collect::<Vec<_>>()
        .join("\n");
    let mut summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(run.join("summary.json")).unwrap()).unwrap();
    for timing in ["wall_s", "cpu_s", "steps_per_s"] {
        summary.as_object_mut().unwrap().remove(timing);
    }
    (metrics, summary)
}

/// Starts a two-job sweep and returns once its first run has logged two episodes (past its
/// step-0 checkpoint, before its end); `output` is where its stdout and stderr go.
fn sweep_under_way(spec: &Path, out: &Path, output: fn() -> Stdio) -> std::process::Child {
    let child = Command::new(env!("CARGO_BIN_EXE_trainer"))
        .args(["sweep", "--spec", spec.to_str().unwrap(), "--out"])
        .arg(out)
        .args(["--jobs", "2", "--quiet"])
        .stdout(output())
        .stderr(output())
        .spawn()
        .unwrap();
    let first = out.join(RUNS[0]).join("metrics.csv");
    let start = Instant::now();
    while std::fs::read_to_string(&first).map_or(0, |m| m.lines().count()) < 3
        && start.elapsed() < Duration::from_secs(120)
    {
        std::thread::sleep(Duration::from_millis(2));
    }
    child
}

#[test]
fn a_sweep_runs_every_setting_and_seed_and_a_second_call_changes_nothing() {
    let root = TempPath::new("sweep");
    let spec = write_spec(&root, SPEC);
    let out = root.join("out");
    let first = sweep(&spec, &out, &["--jobs", "2"]);
    assert!(
        first.status.success(),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    let stdout = String::from_utf8_lossy(&first.stdout);
    assert!(stdout.contains("4 runs: 4 done"), "{stdout}");
    let before: Vec<_> = RUNS.iter().map(|r| results(&out.join(r))).collect();
    for (run, (_, summary)) in RUNS.iter().zip(&before) {
        let config = std::fs::read_to_string(out.join(run).join("config.toml")).unwrap();
        let tau = if run.starts_with("tau=0.02") {
            "0.02"
        } else {
            "0.005"
        };
        assert!(
            config.contains(&format!("tau = {tau}\n")),
            "{run}: {config}"
        );
        assert_eq!(summary["seed"], u64::from(run.ends_with('1')));
        assert_eq!(summary["env_steps"], 2000);
    }
    // Seeds and settings differ, so the results do.
    assert_ne!(before[0].0, before[1].0);
    assert_ne!(before[0].0, before[2].0);

    let metrics = std::fs::read(out.join(RUNS[0]).join("metrics.csv")).unwrap();
    let second = sweep(&spec, &out, &[]);
    assert!(second.status.success());
    assert_eq!(
        std::fs::read(out.join(RUNS[0]).join("metrics.csv")).unwrap(),
        metrics,
        "a finished run was run again"
    );
    let status = trainer(&["sweep", "--status", "--out", out.to_str().unwrap()]);
    assert!(status.status.success());
    assert!(String::from_utf8_lossy(&status.stdout).contains("4 done"));

    // The report: one table, two rows of two seeds, told apart by tau.
    let report = trainer(&["report", out.to_str().unwrap(), "--json"]);
    assert!(
        report.status.success(),
        "{}",
        String::from_utf8_lossy(&report.stderr)
    );
    let json: serde_json::Value = serde_json::from_slice(&report.stdout).unwrap();
    let table = &json["tables"][0];
    assert_eq!(table["env"], "pendulum");
    assert_eq!(table["rows"].as_array().unwrap().len(), 2);
    let row = &table["rows"][1];
    assert_eq!(row["setting"], "tau=0.02");
    assert_eq!(row["seeds"], 2);
    let finals: Vec<f64> = [2, 3]
        .iter()
        .map(|&k| before[k].1["eval_return_mean"].as_f64().unwrap())
        .collect();
    let mean = (finals[0] + finals[1]) / 2.0;
    // Two seeds: nothing is trimmed, the IQM is the mean; the interval spans the two runs.
    assert_eq!(row["iqm"].as_f64().unwrap(), mean);
    assert_eq!(row["worst"].as_f64().unwrap(), finals[0].min(finals[1]));
    assert_eq!(
        row["iqm_interval"]["low"].as_f64().unwrap(),
        finals[0].min(finals[1])
    );
    assert_eq!(
        row["iqm_interval"]["high"].as_f64().unwrap(),
        finals[0].max(finals[1])
    );
    for file in ["report.json", "pendulum-curves.png", "pendulum-profile.png"] {
        assert!(out.join("report").join(file).is_file(), "{file}");
    }
}

#[test]
fn a_sweep_killed_with_sigkill_resumes_to_the_same_results_as_one_never_interrupted() {
    let root = TempPath::new("kill");
    let spec = write_spec(&root, SPEC);
    let whole = root.join("whole");
    assert!(
        sweep(&spec, &whole, &["--jobs", "2", "--quiet"])
            .status
            .success()
    );

    let killed = root.join("killed");
    // Kill the sweep once its first run is under way past its step-0 checkpoint.
    let mut child = sweep_under_way(&spec, &killed, Stdio::null);
    child.kill().unwrap(); // SIGKILL: no chance to stop its runs itself
    child.wait().unwrap();
    let unfinished = RUNS
        .iter()
        .filter(|r| !killed.join(r).join("summary.json").exists())
        .count();

    let resumed = sweep(&spec, &killed, &["--quiet"]);
    assert!(
        resumed.status.success(),
        "{}",
        String::from_utf8_lossy(&resumed.stderr)
    );
    for run in RUNS {
        assert_eq!(
            results(&killed.join(run)),
            results(&whole.join(run)),
            "{run}"
        );
    }
    assert!(
        unfinished > 0,
        "every run finished before the kill; the test proved nothing"
    );
}

#[test]
fn ctrl_c_stops_a_sweep_cleanly_and_the_next_call_finishes_it() {
    let root = TempPath::new("sigint");
    let spec = write_spec(&root, SPEC);
    let out = root.join("out");
    let child = sweep_under_way(&spec, &out, Stdio::piped);
    // SIGINT to the sweep alone (a terminal's Ctrl-C reaches its runs too): it passes it on.
    assert!(
        Command::new("kill")
            .args(["-INT", &child.id().to_string()])
            .status()
            .unwrap()
            .success()
    );
    let stopped = child.wait_with_output().unwrap();
    assert_eq!(stopped.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&stopped.stderr);
    assert!(stderr.contains("interrupted:"), "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    for run in RUNS {
        assert!(
            !out.join(run).join("error.txt").exists(),
            "{run} was marked failed"
        );
    }
    let unfinished = RUNS
        .iter()
        .filter(|r| !out.join(r).join("summary.json").exists())
        .count();
    assert!(unfinished > 0, "every run finished before the signal");
    let resumed = sweep(&spec, &out, &["--quiet"]);
    assert!(resumed.status.success());
    let whole = root.join("whole");
    assert!(sweep(&spec, &whole, &["--quiet"]).status.success());
    for run in RUNS {
        assert_eq!(results(&out.join(run)), results(&whole.join(run)), "{run}");
    }
}

#[test]
fn a_failed_run_is_recorded_and_the_others_still_run() {
    let root = TempPath::new("failed");
    let spec = write_spec(&root, SPEC);
    let out = root.join("out");
    assert!(sweep(&spec, &out, &["--quiet"]).status.success());
    // Damage one finished run so that it must resume from a corrupt checkpoint, and add a
    // seed to the spec: the damaged run fails, the new ones still train.
    let broken = out.join(RUNS[1]);
    std::fs::remove_file(broken.join("summary.json")).unwrap();
    let mut ckpt = std::fs::read(broken.join("checkpoint.bin")).unwrap();
    ckpt[100] ^= 0xff;
    std::fs::write(broken.join("checkpoint.bin"), ckpt).unwrap();
    let spec = write_spec(&root, &SPEC.replace("seeds = [0, 1]", "seeds = [0, 1, 2]"));

    let run = sweep(&spec, &out, &["--quiet"]);
    assert_eq!(run.status.code(), Some(1));
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        stdout.contains("6 runs: 5 done, 0 running, 1 failed"),
        "{stdout}"
    );
    assert!(stdout.contains("tau=0.005/seed-1: failed:"), "{stdout}");
    let error = std::fs::read_to_string(broken.join("error.txt")).unwrap();
    assert!(error.contains("CRC mismatch"), "{error}");
    assert_eq!(error.lines().count(), 1);
    for new in ["tau=0.005/seed-2", "tau=0.02/seed-2"] {
        assert!(out.join(new).join("summary.json").is_file(), "{new}");
    }
    let status = trainer(&["sweep", "--status", "--out", out.to_str().unwrap()]);
    assert_eq!(status.status.code(), Some(1));
    // The report counts the finished runs and lists the failed one.
    let report = trainer(&["report", out.to_str().unwrap()]);
    assert!(report.status.success());
    let text = String::from_utf8_lossy(&report.stdout);
    assert!(
        text.contains("left out:") && text.contains("seed-1: not finished"),
        "{text}"
    );
}

#[test]
fn a_started_run_cannot_change_its_settings() {
    let root = TempPath::new("changed");
    let spec = write_spec(&root, SPEC);
    let out = root.join("out");
    assert!(sweep(&spec, &out, &["--quiet"]).status.success());
    let spec = write_spec(&root, &SPEC.replace("steps = 2000", "steps = 3000"));
    let plan = std::fs::read(out.join("plan.bin")).unwrap();
    let run = sweep(&spec, &out, &["--quiet"]);
    assert_eq!(run.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(
        stderr.contains("was started with other settings"),
        "{stderr}"
    );
    assert_eq!(std::fs::read(out.join("plan.bin")).unwrap(), plan);
}

#[test]
fn bad_specs_and_folders_are_one_line_errors_with_exit_code_2_and_write_nothing() {
    let root = TempPath::new("bad");
    let base = "[base]\npreset = \"tiny\"\nsteps = 300\n";
    let cases: &[(&str, String, &str)] = &[
        (
            "unknown key",
            format!("seeds = [0]\nsed = 1\n{base}"),
            "unknown field `sed`",
        ),
        (
            "unknown config field",
            "seeds = [0]\n[base]\ntaus = 0.1\n".into(),
            "unknown field `taus`",
        ),
        (
            "empty grid",
            format!("seeds = [0]\n{base}[grid]\n"),
            "[grid] names no field",
        ),
        (
            "grid field without values",
            format!("seeds = [0]\n{base}[grid]\ntau = []\n"),
            "`tau` has no values",
        ),
        (
            "not a range",
            format!("seeds = \"0-10\"\n{base}"),
            "is not a range",
        ),
        (
            "empty range",
            format!("seeds = \"5..2\"\n{base}"),
            "is empty",
        ),
        (
            "bad value",
            format!("seeds = [0]\n{base}[grid]\ntau = [0.1, -1.0]\n"),
            "`tau`",
        ),
        (
            "seed as a field",
            format!("seeds = [0]\n{base}[grid]\nseed = [1, 2]\n"),
            "`seed`",
        ),
        (
            "bad distribution",
            format!("seeds = [0]\n{base}[random]\nsamples = 2\ntau = {{ normal = [0, 1] }}\n"),
            "random.tau",
        ),
    ];
    for (name, text, message) in cases {
        let spec = write_spec(&root, text);
        let out = root.join(name.replace(' ', "-"));
        let run = sweep(&spec, &out, &[]);
        assert_eq!(run.status.code(), Some(2), "{name}");
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert_eq!(stderr.lines().count(), 1, "{name}: {stderr}");
        assert!(stderr.contains(message), "{name}: {stderr}");
        assert!(!out.exists(), "{name}: the output folder was created");
    }

    let spec = write_spec(&root, &format!("seeds = [0]\n{base}"));
    // An output folder that cannot be made: its parent is a file.
    let file = root.join("a-file");
    std::fs::write(&file, "").unwrap();
    let run = sweep(&spec, &file.join("out"), &[]);
    assert_eq!(run.status.code(), Some(2));
    assert_eq!(String::from_utf8_lossy(&run.stderr).lines().count(), 1);
    // A folder that holds something else is not taken over.
    let other = root.join("other");
    std::fs::create_dir_all(&other).unwrap();
    std::fs::write(other.join("notes.txt"), "mine").unwrap();
    let run = sweep(&spec, &other, &[]);
    assert_eq!(run.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&run.stderr).contains("is not a sweep folder"));
    assert_eq!(std::fs::read_dir(&other).unwrap().count(), 1);
    // The slurm backend without sbatch on PATH.
    let out = root.join("slurm");
    let run = Command::new(env!("CARGO_BIN_EXE_trainer"))
        .args(["sweep", "--spec", spec.to_str().unwrap(), "--out"])
        .arg(&out)
        .args(["--backend", "slurm"])
        .env("PATH", root.to_str().unwrap())
        .output()
        .unwrap();
    assert_eq!(run.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(stderr.contains("sbatch not found"), "{stderr}");
    assert_eq!(stderr.lines().count(), 1);
    assert!(!out.exists());
}

#[test]
#[cfg_attr(
    no_slurm,
    ignore = "no Slurm cluster answers sinfo: .ci/run starts a one-node cluster with .ci/slurm start DIR and SLURM_CONF=DIR/slurm.conf"
)]
fn a_sweep_submitted_to_slurm_as_a_job_array_brings_every_result_back() {
    let sinfo = Command::new("sinfo").arg("-h").output();
    assert!(
        sinfo.is_ok_and(|o| o.status.success()),
        "no Slurm cluster answers sinfo: .ci/run starts one (.ci/slurm start DIR, SLURM_CONF=DIR/slurm.conf)"
    );
    let root = TempPath::new("slurm");
    let spec = write_spec(&root, SPEC);
    let out = root.join("out");
    let run = sweep(
        &spec,
        &out,
        &["--backend", "slurm", "--jobs", "2", "--wait"],
    );
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(stdout.contains("4 runs: 4 done"), "{stdout}");
    let script = std::fs::read_to_string(out.join("slurm/array.sh")).unwrap();
    assert!(script.contains("#SBATCH --array=0-3%2\n"), "{script}");
    // Every task ran in Slurm (its log is there) and its run came back whole.
    let logs = std::fs::read_dir(out.join("slurm"))
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .path()
                .extension()
                .is_some_and(|x| x == "log")
        })
        .count();
    assert_eq!(logs, 4);
    let local = root.join("local");
    assert!(sweep(&spec, &local, &["--quiet"]).status.success());
    for r in RUNS {
        assert_eq!(results(&out.join(r)), results(&local.join(r)), "{r}");
    }
    let status = trainer(&["sweep", "--status", "--out", out.to_str().unwrap()]);
    assert!(status.status.success());
    // Nothing is left to submit.
    let again = sweep(&spec, &out, &["--backend", "slurm"]);
    assert!(again.status.success());
    assert!(!String::from_utf8_lossy(&again.stdout).contains("submitted"));
}

#[test]
fn random_draws_are_within_their_distributions_and_the_same_for_a_seed() {
    use trainer::sweep::spec::Spec;
    let text = r#"
seeds = "0..2"
[base]
preset = "tiny"
[grid]
algo = ["ddpg", "td3"]
[random]
samples = 3
seed = 5
actor_lr = { log_uniform = [1e-4, 1e-2] }
tau = { uniform = [0.001, 0.02] }
batch_size = { choice = [32, 64] }
"#;
    let runs = Spec::parse(text).unwrap().expand().unwrap();
    assert_eq!(runs.len(), 2 * 3 * 2);
    assert_eq!(runs[0].dir, "algo=ddpg,sample-0/seed-0");
    assert_eq!(runs[11].dir, "algo=td3,sample-2/seed-1");
    for r in &runs {
        let c = &r.config;
        assert!((1e-4..1e-2).contains(&c.actor_lr), "{}", c.actor_lr);
        assert!((0.001..0.02).contains(&c.tau), "{}", c.tau);
        assert!([32, 64].contains(&c.batch_size));
    }
    // Both seeds of a setting share its draw, and each grid point gets the same draws.
    assert_eq!(runs[0].config.actor_lr, runs[1].config.actor_lr);
    assert_eq!(runs[0].config.actor_lr, runs[6].config.actor_lr);
    assert_ne!(runs[0].config.actor_lr, runs[2].config.actor_lr);
    assert_eq!(runs[6].config.policy_delay, 2);
    let again = Spec::parse(text).unwrap().expand().unwrap();
    assert_eq!(runs, again);
    let other = Spec::parse(&text.replace("seed = 5", "seed = 6")).unwrap();
    assert_ne!(
        other.expand().unwrap()[0].config.actor_lr,
        runs[0].config.actor_lr
    );
}

#[test]
fn the_benchmark_specs_in_the_repository_plan_their_runs() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../bench/sweeps");
    let mut specs = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let text = std::fs::read_to_string(&path).unwrap();
        let runs = trainer::sweep::spec::Spec::parse(&text)
            .and_then(|s| s.expand())
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(runs.len() >= 3, "{}", path.display());
        specs += 1;
    }
    assert!(specs >= 5, "{specs} specs in {}", dir.display());
}

#[test]
fn cases_sit_side_by_side_and_each_takes_the_grid() {
    use trainer::sweep::spec::Spec;
    let text = r#"
seeds = [0]
cases = [{}, { target_networks = false }, { batch_norm = false }]
[base]
preset = "paper"
[grid]
env = ["pendulum", "reacher"]
"#;
    let runs = Spec::parse(text).unwrap().expand().unwrap();
    let dirs: Vec<&str> = runs.iter().map(|r| r.dir.as_str()).collect();
    assert_eq!(
        dirs,
        [
            "env=pendulum/seed-0",
            "env=reacher/seed-0",
            "target_networks=false,env=pendulum/seed-0",
            "target_networks=false,env=reacher/seed-0",
            "batch_norm=false,env=pendulum/seed-0",
            "batch_norm=false,env=reacher/seed-0",
        ]
    );
    assert!(runs[0].config.target_networks && runs[0].config.batch_norm);
    assert!(!runs[2].config.target_networks && runs[2].config.batch_norm);
    assert!(runs[4].config.target_networks && !runs[4].config.batch_norm);
    let empty = Spec::parse("seeds = [0]\ncases = []\n").unwrap_err();
    assert!(
        empty.to_string().contains("cases is an empty list"),
        "{empty}"
    );
    let twice = Spec::parse("seeds = [0]\ncases = [{}, {}]\n")
        .unwrap()
        .expand();
    assert!(twice.unwrap_err().to_string().contains("same folder name"));
}
