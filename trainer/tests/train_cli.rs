//! `trainer train` and `trainer eval` as a user runs them: the run folder, determinism,
//! resuming after `kill -9`, and refusals of bad input.

mod common;
use common::TempPath;
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn trainer(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_trainer"))
        .args(args)
        .output()
        .unwrap()
}

/// A small but real configuration: 64-64 nets, a short warm-up, frequent checkpoints.
const SMALL: &[&str] = &[
    "--preset",
    "tiny",
    "--steps",
    "3000",
    "--learning-starts",
    "300",
    "--eval-freq",
    "1000",
    "--eval-episodes",
    "3",
    "--checkpoint-freq",
    "500",
    "--quiet",
];

fn train(out: &Path, extra: &[&str]) -> Output {
    let mut args = vec!["train", "--out", out.to_str().unwrap()];
    args.extend_from_slice(SMALL);
    args.extend_from_slice(extra);
    trainer(&args)
}

/// metrics.csv without its two wall-clock columns and the checksum over them.
fn metrics_without_wall_clock(dir: &Path) -> String {
    std::fs::read_to_string(dir.join("metrics.csv"))
        .unwrap()
        .lines()
        .map(|l| l.rsplitn(4, ',').nth(3).unwrap().to_string())
        .collect::<Vec<_>>()
        .join("\n")
}

fn summary(dir: &Path) -> serde_json::Value {
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    for k in ["wall_s", "cpu_s", "steps_per_s"] {
        v.as_object_mut().unwrap().remove(k);
    }
    v
}

#[test]
fn a_run_folder_has_everything_and_the_same_seed_gives_the_same_metrics() {
    let (a, b) = (TempPath::new("det-a"), TempPath::new("det-b"));
    for dir in [&a, &b] {
        let out = train(dir, &["--seed", "4"]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    for f in [
        "config.toml",
        "metrics.csv",
        "summary.json",
        "checkpoint.bin",
        "learning_curve.png",
    ] {
        assert!(a.join(f).exists(), "missing {f}");
    }
    let png = std::fs::read(a.join("learning_curve.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    let metrics = metrics_without_wall_clock(&a);
    assert_eq!(metrics, metrics_without_wall_clock(&b));
    assert!(
        metrics.starts_with("kind,step,episode,return,return_std,length,critic_loss,actor_loss")
    );
    assert_eq!(
        metrics.lines().filter(|l| l.starts_with("eval,")).count(),
        3
    );
    assert_eq!(
        metrics
            .lines()
            .filter(|l| l.starts_with("episode,"))
            .count(),
        15
    );
    let s = summary(&a);
    assert_eq!(s, summary(&b));
    for key in [
        "eval_return_mean",
        "eval_return_std",
        "env_steps",
        "updates",
        "seed",
        "preset",
        "env",
    ] {
        assert!(s.get(key).is_some(), "summary lacks {key}");
    }
    assert_eq!(s["env_steps"], 3000);
    assert_eq!(s["updates"], 2700);
    // The saved configuration is the resolved one.
    let cfg = std::fs::read_to_string(a.join("config.toml")).unwrap();
    assert!(cfg.contains("learning_starts = 300") && cfg.contains("seed = 4"));
    // A different seed gives a different run.
    let c = TempPath::new("det-c");
    train(&c, &["--seed", "5"]);
    assert_ne!(metrics_without_wall_clock(&c), metrics);
}

#[test]
fn resume_after_kill_9_ends_exactly_as_an_uninterrupted_run() {
    let whole = TempPath::new("whole");
    assert!(train(&whole, &["--seed", "2"]).status.success());

    let killed = TempPath::new("killed");
    let mut args = vec![
        "train".to_string(),
        "--out".into(),
        killed.to_str().unwrap().into(),
    ];
    args.extend(SMALL.iter().map(|s| s.to_string()));
    args.extend(["--seed".into(), "2".into()]);
    let mut child = Command::new(env!("CARGO_BIN_EXE_trainer"))
        .args(&args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Kill the process as soon as its first checkpoint exists, mid-run.
    let start = Instant::now();
    while !killed.join("checkpoint.bin").exists() && start.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(1));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let was_interrupted = !killed.join("summary.json").exists();

    let out = trainer(&["train", "--resume", killed.to_str().unwrap(), "--quiet"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(
        metrics_without_wall_clock(&killed),
        metrics_without_wall_clock(&whole)
    );
    assert_eq!(summary(&killed), summary(&whole));
    assert!(
        was_interrupted,
        "the run finished before it could be killed; the test proved nothing"
    );
}

#[test]
fn eval_prints_one_json_object_and_is_deterministic() {
    let dir = TempPath::new("eval");
    assert!(train(&dir, &["--seed", "1"]).status.success());
    let run = dir.to_str().unwrap();
    let out = trainer(&["eval", "--run", run, "--episodes", "4", "--json"]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert_eq!(text.lines().count(), 1);
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["episodes"], 4);
    assert!(v["eval_return_mean"].as_f64().unwrap() < 0.0);
    assert!(v["eval_return_std"].as_f64().unwrap() >= 0.0);
    let again = trainer(&["eval", "--run", run, "--episodes", "4", "--json"]);
    assert_eq!(String::from_utf8(again.stdout).unwrap(), text);
    // Evaluating at the training loop's own seeds reproduces its final evaluation.
    let last = trainer(&["eval", "--run", run, "--episodes", "3", "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&last.stdout).unwrap();
    assert_eq!(v["eval_return_mean"], summary(&dir)["eval_return_mean"]);
    let other = trainer(&[
        "eval",
        "--run",
        run,
        "--episodes",
        "4",
        "--seed",
        "7",
        "--json",
    ]);
    assert_ne!(String::from_utf8(other.stdout).unwrap(), text);
}

#[test]
fn q_vs_return_plots_the_critic_over_the_same_episodes_as_the_evaluation() {
    let dir = TempPath::new("q-vs-return");
    assert!(train(&dir, &["--seed", "1"]).status.success());
    let run = dir.to_str().unwrap();
    let png = dir.join("q.png");
    let args = ["eval", "--run", run, "--episodes", "3", "--json"];
    let plain: serde_json::Value = serde_json::from_slice(&trainer(&args).stdout).unwrap();
    let mut with_q = args.to_vec();
    with_q.extend(["--q-vs-return", png.to_str().unwrap()]);
    let out = trainer(&with_q);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    // The same episodes: the same returns.
    assert_eq!(v["returns"], plain["returns"]);
    let q = &v["q_vs_return"];
    assert_eq!(q["gamma"], 0.99);
    // Pendulum's episodes end at their 200-step limit: every state is counted, and those
    // followed by at least 1 / (1 - gamma) = 100 steps (t = 0..=100) have a full horizon.
    assert_eq!(q["all"]["states"], 3 * 200);
    assert_eq!(q["full_horizon"]["states"], 3 * 101);
    for part in ["all", "full_horizon"] {
        let r = q[part]["correlation"].as_f64().unwrap();
        assert!((-1.0..=1.0).contains(&r), "{part}: {r}");
        assert!(q[part]["mean_bias"].as_f64().unwrap().is_finite());
    }
    assert!(std::fs::metadata(&png).unwrap().len() > 1000);
    // A policy file has no critic; a run's actor has no f32 path apart from itself.
    let policy = dir.join("p.policy");
    let p = policy.to_str().unwrap();
    assert!(
        trainer(&["export", "--run", run, "--out", p])
            .status
            .success()
    );
    refused(
        &[
            "eval",
            "--policy",
            p,
            "--q-vs-return",
            png.to_str().unwrap(),
        ],
        "--q-vs-return needs --run",
    );
    refused(&["eval", "--run", run, "--f32"], "--f32 needs --policy");
}

#[test]
fn bad_input_is_refused_with_exit_code_2_and_the_field_named() {
    let dir = TempPath::new("bad");
    let d = dir.to_str().unwrap();
    for (args, needle) in [
        (
            vec!["train", "--out", d, "--actor-lr", "-0.001"],
            "`actor_lr`",
        ),
        (
            vec!["train", "--out", d, "--env", "walker"],
            "'walker' for '--env",
        ),
        (
            vec!["train", "--out", d, "--env", "gym:Pendulum-v1"],
            "built without Gymnasium support",
        ),
        (
            vec![
                "train",
                "--out",
                d,
                "--batch-size",
                "500",
                "--buffer-size",
                "100",
            ],
            "`batch_size`",
        ),
        (vec!["train", "--out", d, "--preset", "fast"], "'fast'"),
        (vec!["eval", "--run", "/nonexistent/run"], "no such folder"),
        (
            vec!["train", "--resume", "/nonexistent/run"],
            "no such folder",
        ),
    ] {
        let out = trainer(&args);
        let stderr = String::from_utf8(out.stderr).unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert_eq!(stderr.lines().count(), 1, "{args:?}: {stderr}");
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
    }
    assert!(
        !dir.join("config.toml").exists(),
        "a refused run left files behind"
    );
    // An existing run is never overwritten.
    let quick = [
        "train",
        "--out",
        d,
        "--preset",
        "tiny",
        "--steps",
        "400",
        "--learning-starts",
        "100",
        "--quiet",
    ];
    assert!(trainer(&quick).status.success());
    let out = trainer(&quick);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--resume"));
}

#[test]
fn a_reward_threshold_stops_training_at_the_evaluation_that_reaches_it() {
    let dir = TempPath::new("stop");
    let out = train(&dir, &["--stop-reward-threshold", "-100000"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = summary(&dir);
    assert_eq!(s["stopped_early"], true);
    assert_eq!(s["env_steps"], 1000, "the first evaluation is at step 1000");
}

#[test]
fn observation_normalisation_travels_with_the_run() {
    let dir = TempPath::new("obsnorm");
    let out = train(&dir, &["--obs-norm", "true", "--seed", "3"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // eval reads the statistics from the checkpoint and reproduces the run's last evaluation.
    let r = trainer(&[
        "eval",
        "--run",
        dir.to_str().unwrap(),
        "--episodes",
        "3",
        "--json",
    ]);
    let v: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    assert_eq!(v["eval_return_mean"], summary(&dir)["eval_return_mean"]);
    let state = trainer::train::load_checkpoint(&dir).unwrap();
    let rms = state.obs_rms.expect("statistics saved");
    // Pendulum's cos/sin observations have means inside [-1, 1] and positive variances.
    assert!(rms.mean().iter().take(2).all(|m| m.abs() <= 1.0));
    assert!(rms.var().iter().all(|v| *v > 0.0));
}

/// A tiny run of `steps` steps.
fn short_run(out: &Path, steps: &str) -> Output {
    let d = out.to_str().unwrap();
    trainer(&[
        "train", "--out", d, "--preset", "tiny", "--steps", steps, "--quiet",
    ])
}

/// One line on stderr and exit code 2.
fn refused(args: &[&str], needle: &str) {
    let out = trainer(args);
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
    assert_eq!(stderr.lines().count(), 1, "{args:?}: {stderr}");
    assert!(stderr.contains(needle), "{args:?}: {stderr}");
}

#[test]
fn a_run_folder_is_locked_while_a_run_trains_in_it() {
    let dir = TempPath::new("locked");
    let d = dir.to_str().unwrap();
    let mut first = Command::new(env!("CARGO_BIN_EXE_trainer"))
        .args([
            "train", "--out", d, "--preset", "tiny", "--steps", "200000", "--quiet",
        ])
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // The step-0 checkpoint exists once the run owns the folder.
    let start = Instant::now();
    while !dir.join("checkpoint.bin").exists() {
        assert!(start.elapsed() < Duration::from_secs(60), "no checkpoint");
        std::thread::sleep(Duration::from_millis(20));
    }
    refused(&["train", "--resume", d], "another process is training");
    refused(
        &["train", "--out", d, "--preset", "tiny"],
        "another process is training",
    );
    first.kill().unwrap();
    first.wait().unwrap();
    // A killed run's lock is gone with its process, and its checkpoint resumes: the resumed
    // run is still training two seconds later (a refusal would have exited at once).
    let mut resumed = Command::new(env!("CARGO_BIN_EXE_trainer"))
        .args(["train", "--resume", d, "--quiet"])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(2));
    let exited = resumed.try_wait().unwrap();
    resumed.kill().unwrap();
    let out = resumed.wait_with_output().unwrap();
    assert!(
        exited.is_none(),
        "resume exited: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn a_corrupted_checkpoint_is_refused_and_so_is_a_run_folder_that_is_a_file() {
    let dir = TempPath::new("corrupt-ckpt");
    let d = dir.to_str().unwrap();
    assert!(short_run(&dir, "600").status.success());
    let ckpt = dir.join("checkpoint.bin");
    let mut bytes = std::fs::read(&ckpt).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x01;
    std::fs::write(&ckpt, &bytes).unwrap();
    refused(&["train", "--resume", d], "CRC mismatch");
    refused(&["eval", "--run", d], "CRC mismatch");
    refused(
        &["export", "--run", d, "--out", "/tmp/never.policy"],
        "CRC mismatch",
    );
    // An older trainer's checkpoint, its CRC intact, is refused by its version (the first
    // byte: postcard's varint of it) before its layout is read.
    bytes[mid] ^= 0x01;
    bytes[0] -= 1;
    let end = bytes.len() - policy_core::format::CRC_LEN;
    policy_core::format::seal(&mut bytes, end).unwrap();
    std::fs::write(&ckpt, &bytes).unwrap();
    refused(
        &["train", "--resume", d],
        "version 5 (this trainer reads 6)",
    );
    let file = dir.join("config.toml");
    let f = file.to_str().unwrap();
    refused(&["train", "--resume", f], "not a run folder");
    refused(&["eval", "--run", f], "not a run folder");
    refused(&["train", "--out", f, "--preset", "tiny"], "it is a file");
    refused(
        &["train", "--out", "/dev/null", "--preset", "tiny"],
        "it is a file",
    );
}

#[test]
fn export_refuses_to_overwrite_the_runs_own_files_and_a_flipped_header_bit_is_refused() {
    let dir = TempPath::new("export-guard");
    let d = dir.to_str().unwrap();
    assert!(short_run(&dir, "1200").status.success());
    let ckpt = dir.join("checkpoint.bin");
    let before = std::fs::read(&ckpt).unwrap();
    refused(
        &["export", "--run", d, "--out", ckpt.to_str().unwrap()],
        "the run's own file",
    );
    assert_eq!(std::fs::read(&ckpt).unwrap(), before);
    let policy = dir.join("p.policy");
    let p = policy.to_str().unwrap();
    let out = trainer(&["export", "--run", d, "--out", p]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout).unwrap();
    assert!(
        stdout.contains("better") || stdout.contains("worse") || stdout.contains("the same"),
        "{stdout}"
    );
    // A flipped bit in the header (an activation, a width, the env name) no longer loads:
    // byte 12 is the first layer's activation (after magic, version, the two dimensions, the
    // empty list of convolutions, the layer count and the first layer's widths), and ReLU
    // flipped to Identity still decodes, so the CRC is what refuses it.
    let mut bytes = std::fs::read(&policy).unwrap();
    bytes[12] ^= 0x02;
    std::fs::write(&policy, &bytes).unwrap();
    refused(&["eval", "--policy", p, "--f32"], "CRC mismatch");
    refused(&["eval", "--policy", "/dev/zero"], "not a regular file");
    refused(&["eval", "--run", p], "not a run folder");
}

#[test]
fn print_config_shows_the_resolved_settings_and_a_preset_in_a_file_is_used() {
    let dir = TempPath::new("print-config");
    std::fs::create_dir_all(&*dir).unwrap();
    let file = dir.join("run.toml");
    std::fs::write(&file, "preset = \"paper\"\nseed = 9\n").unwrap();
    let out = trainer(&[
        "train",
        "--config",
        file.to_str().unwrap(),
        "--steps",
        "77",
        "--print-config",
    ]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    for line in [
        "preset = \"paper\"",
        "seed = 9",
        "steps = 77",
        "batch_size = 64",
        "tau = 0.001",
    ] {
        assert!(
            text.lines().any(|l| l == line),
            "{line} missing in:\n{text}"
        );
    }
    refused(
        &["train", "--config", "/dev/zero", "--print-config"],
        "not a regular file",
    );
}

#[test]
fn a_diverged_run_exits_1_saying_where_and_a_fresh_start_takes_over_its_folder() {
    let dir = TempPath::new("diverged");
    let d = dir.to_str().unwrap();
    let out = trainer(&[
        "train",
        "--out",
        d,
        "--preset",
        "tiny",
        "--steps",
        "3000",
        "--actor-lr",
        "1e30",
        "--critic-lr",
        "1e30",
        "--quiet",
    ]);
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("diverged at step") && stderr.contains("not finite"),
        "{stderr}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["status"], "diverged");
    // A run that diverged is not one to protect: a fresh start with other settings takes over.
    assert!(short_run(&dir, "300").status.success());
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["env_steps"], 300);
    // A finished run is protected.
    refused(
        &["train", "--out", d, "--preset", "tiny"],
        "already holds a run",
    );
}

#[test]
fn a_folder_left_without_a_checkpoint_is_taken_over_by_a_fresh_start() {
    let dir = TempPath::new("no-checkpoint");
    std::fs::create_dir_all(&*dir).unwrap();
    std::fs::write(
        dir.join("config.toml"),
        "left by a run killed before its first checkpoint",
    )
    .unwrap();
    std::fs::write(dir.join("metrics.csv"), "kind\n").unwrap();
    assert!(short_run(&dir, "300").status.success());
    assert!(dir.join("checkpoint.bin").exists());
}

#[test]
fn compare_groups_runs_by_settings_and_reports_final_and_best_from_their_metrics() {
    let root = TempPath::new("compare");
    std::fs::create_dir_all(&*root).unwrap();
    let dirs: Vec<_> = ["s0", "s1", "tau"].iter().map(|n| root.join(n)).collect();
    for (dir, extra) in dirs.iter().zip([
        &["--seed", "0"][..],
        &["--seed", "1"],
        &["--seed", "0", "--tau", "0.01"],
    ]) {
        let out = train(dir, extra);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let evals = |dir: &Path| -> Vec<(u64, f64)> {
        std::fs::read_to_string(dir.join("metrics.csv"))
            .unwrap()
            .lines()
            .filter(|l| l.starts_with("eval,"))
            .map(|l| {
                let c: Vec<&str> = l.split(',').collect();
                (c[1].parse().unwrap(), c[3].parse().unwrap())
            })
            .collect()
    };
    let path = |d: &Path| d.to_str().unwrap().to_string();
    let png = root.join("curves.png");
    let mut args = vec![
        "compare".to_string(),
        "--json".into(),
        "--plot".into(),
        path(&png),
    ];
    args.extend(dirs.iter().map(|d| path(d)));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = trainer(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(std::fs::metadata(&png).unwrap().len() > 1000);
    let c: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(c["env"], "pendulum");
    let groups = c["groups"].as_array().unwrap();
    assert_eq!(
        groups.len(),
        2,
        "seeds 0 and 1 are one group, tau 0.01 another"
    );
    let label = |g: usize| groups[g]["label"].as_str().unwrap().to_string();
    assert!(
        label(0).starts_with("tiny ddpg") && !label(0).contains("tau"),
        "{}",
        label(0)
    );
    assert!(label(1).contains("tau=0.01"), "{}", label(1));
    let runs = groups[0]["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 2);
    let mut finals = Vec::new();
    for (run, dir) in runs.iter().zip(&dirs) {
        let rows = evals(dir);
        let last = summary(dir)["eval_return_mean"].as_f64().unwrap();
        let best = rows.iter().map(|r| r.1).fold(f64::NEG_INFINITY, f64::max);
        assert_eq!(run["final_eval"]["mean"].as_f64().unwrap(), last);
        assert_eq!(run["best"]["mean"].as_f64().unwrap(), best);
        finals.push(last);
    }
    let mean = (finals[0] + finals[1]) / 2.0;
    assert!((groups[0]["final_mean"].as_f64().unwrap() - mean).abs() < 1e-9);

    // At a budget of 2000 steps the final evaluation is the one at step 2000 (the plot is
    // redrawn over the first: --force).
    let mut at = args.clone();
    at.extend(["--force", "--up-to", "2000"]);
    let c: serde_json::Value = serde_json::from_slice(&trainer(&at).stdout).unwrap();
    let first = &c["groups"][0]["runs"][0];
    assert_eq!(first["final_eval"]["step"], 2000);
    assert_eq!(
        first["final_eval"]["mean"].as_f64().unwrap(),
        evals(&dirs[0])[1].1
    );

    // Bad input: a budget before any evaluation, runs on two environments, a missing folder.
    at.truncate(at.len() - 1);
    at.push("10");
    let out = trainer(&at);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no evaluation"));
    // Seed 0's run folder again, its config naming another environment.
    let twin_on = |name: &str, env: &str| {
        let twin = root.join(name);
        std::fs::create_dir(&twin).unwrap();
        let config = std::fs::read_to_string(dirs[0].join("config.toml")).unwrap();
        let config = config.replace("env = \"pendulum\"", &format!("env = \"{env}\""));
        std::fs::write(twin.join("config.toml"), config).unwrap();
        std::fs::copy(dirs[0].join("metrics.csv"), twin.join("metrics.csv")).unwrap();
        twin
    };
    let other = twin_on("other", "reacher");
    let out = trainer(&["compare", &path(&dirs[0]), &path(&other)]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("pendulum") && err.contains("reacher"), "{err}");
    // The same plant through its camera compares, in plant steps (4 per agent step here).
    let camera = twin_on("camera", "pixels:pendulum@4");
    let out = trainer(&["compare", "--json", &path(&dirs[0]), &path(&camera)]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let c: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(c["env"], "pendulum");
    let (state, pixels) = (&c["groups"][0], &c["groups"][1]);
    assert!(
        state["label"]
            .as_str()
            .unwrap()
            .starts_with("pendulum tiny"),
        "{state}"
    );
    assert!(
        pixels["label"]
            .as_str()
            .unwrap()
            .starts_with("pixels:pendulum@4 tiny"),
        "{pixels}"
    );
    let last = |g: &serde_json::Value| g["runs"][0]["final_eval"]["step"].as_u64().unwrap();
    assert_eq!(last(pixels), 4 * last(state));
    assert_eq!(pixels["final_mean"], state["final_mean"]);
    let out = trainer(&["compare", &path(&root.join("missing"))]);
    assert_eq!(out.status.code(), Some(2));
    assert_eq!(String::from_utf8_lossy(&out.stderr).lines().count(), 1);
}
