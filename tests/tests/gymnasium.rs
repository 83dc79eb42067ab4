//! `--env gym:<id>`: the trainer built with the `gym` feature steps real Gymnasium
//! environments. The native pendulum and mountain car give Gymnasium's own bits; MuJoCo's
//! HalfCheetah trains, exports, evaluates and resumes; Ctrl-C stops a run as it stops a native
//! one; Python's failures are one-line errors with exit code 2.
//!
//! The tests build the trainer with `--features gym` against the Python of
//! `e2e_tests::gym_python` (README: the Gymnasium setup). They are ignored without it on a
//! developer's machine; under `CI=true` a missing Python environment fails them.

use e2e_tests::{gym_trainer, repo_root};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn run(args: &[&str]) -> Output {
    command(args).output().expect("the trainer runs")
}

/// The gym trainer with a clean environment: no activated virtual environment overrides the
/// build's.
fn command(args: &[&str]) -> Command {
    let mut c = Command::new(gym_trainer());
    // MuJoCo writes its warnings to MUJOCO_LOG.TXT in the working folder.
    c.args(args)
        .env_remove("VIRTUAL_ENV")
        .env_remove("PYTHONPATH")
        .current_dir(std::env::temp_dir());
    c
}

fn stdout(out: &Output) -> String {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout.clone()).unwrap()
}

/// A deterministic action file: bang-bang, zero and uniform draws over `[-reach, reach]`
/// (beyond the bounds, so clipping is exercised).
fn actions(dir: &Path, seed: u64, steps: usize, reach: f32) -> PathBuf {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut text = String::new();
    for _ in 0..steps {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        let u = (s >> 40) as f32 / (1u64 << 24) as f32;
        let a = match s % 4 {
            0 => reach,
            1 => -reach,
            2 => 0.0,
            _ => (2.0 * u - 1.0) * reach,
        };
        text.push_str(&format!("{a}\n"));
    }
    let path = dir.join(format!("actions-{seed}.csv"));
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
#[cfg_attr(
    no_gym,
    ignore = "no Python with gymnasium: python3 -m venv .venv && .venv/bin/pip install -r trainer/gym-requirements.txt (as .ci/run does)"
)]
fn native_pendulum_and_mountain_car_give_gymnasiums_bits() {
    let dir = tempfile::tempdir().unwrap();
    for (native, gym, steps, reach, rows) in [
        ("pendulum", "gym:Pendulum-v1", 210, 2.5, 202),
        ("mountain-car", "gym:MountainCarContinuous-v0", 1000, 1.5, 0),
    ] {
        for seed in 0..12u64 {
            let a = actions(dir.path(), seed, steps, reach);
            let a = a.to_str().unwrap();
            let s = seed.to_string();
            let ours = stdout(&run(&[
                "rollout",
                "--env",
                native,
                "--seed",
                &s,
                "--actions",
                a,
            ]));
            let theirs = stdout(&run(&[
                "rollout",
                "--env",
                gym,
                "--seed",
                &s,
                "--actions",
                a,
            ]));
            assert_eq!(ours, theirs, "{native} against {gym}, seed {seed}");
            if rows > 0 {
                assert_eq!(
                    ours.lines().count(),
                    rows,
                    "{native}: truncated at 200 steps"
                );
            }
        }
    }
    // Energy pumping that reaches the goal (the reference fixture's actions, seed 3):
    // termination and the goal reward are compared too.
    let fixture = std::fs::read_to_string(
        repo_root().join("tests/fixtures/gymnasium/mountain_car_overdrive_goal.csv"),
    )
    .unwrap();
    let pumping: String = fixture
        .lines()
        .skip(2)
        .map(|l| format!("{}\n", l.split(',').nth(1).unwrap()))
        .collect();
    let a = dir.path().join("pumping.csv");
    std::fs::write(&a, pumping).unwrap();
    let a = a.to_str().unwrap();
    let ours = stdout(&run(&[
        "rollout",
        "--env",
        "mountain-car",
        "--seed",
        "3",
        "--actions",
        a,
    ]));
    let theirs = stdout(&run(&[
        "rollout",
        "--env",
        "gym:MountainCarContinuous-v0",
        "--seed",
        "3",
        "--actions",
        a,
    ]));
    assert_eq!(ours, theirs);
    assert!(
        ours.lines().last().unwrap().ends_with(",true,false"),
        "{ours}"
    );
}

#[test]
#[cfg_attr(
    no_gym,
    ignore = "no Python with gymnasium: python3 -m venv .venv && .venv/bin/pip install -r trainer/gym-requirements.txt (as .ci/run does)"
)]
fn python_failures_are_one_line_errors_with_exit_code_2() {
    let dir = tempfile::tempdir().unwrap();
    let a = actions(dir.path(), 1, 10, 1.0);
    let a = a.to_str().unwrap();
    let out_dir = dir.path().join("run");
    let out = out_dir.to_str().unwrap();
    let empty_venv = dir.path().join("empty-venv");
    std::fs::create_dir(&empty_venv).unwrap();
    let fixtures = repo_root().join("tests/fixtures/gymnasium");
    // (arguments, an environment variable to set, what stderr says)
    type Case<'a> = (Vec<&'a str>, Option<(&'a str, &'a Path)>, &'a str);
    let cases: [Case; 5] = [
        (
            vec!["rollout", "--env", "gym:NoSuchEnv-v0", "--actions", a],
            None,
            "gym:NoSuchEnv-v0: NameNotFound",
        ),
        (
            vec!["train", "--env", "gym:CartPole-v1", "--out", out],
            None,
            "its action space is Discrete, not Box",
        ),
        (
            vec![
                "rollout",
                "--env",
                "gym:raising_env:Raising-v0",
                "--actions",
                a,
            ],
            Some(("PYTHONPATH", &fixtures)),
            "actions line 3: gym:raising_env:Raising-v0: step raised RuntimeError: the plant's driver timed out",
        ),
        (
            vec!["train", "--env", "gym:Pendulum-v1", "--out", out],
            Some(("VIRTUAL_ENV", &empty_venv)),
            "No module named 'gymnasium'",
        ),
        (
            vec![
                "rollout",
                "--env",
                "gym:Pendulum-v1",
                "--init-state",
                "0,0",
                "--actions",
                a,
            ],
            None,
            "cannot be reset to a given state",
        ),
    ];
    for (args, env, needle) in cases {
        let mut c = command(&args);
        if let Some((key, value)) = env {
            c.env(key, value);
        }
        let out = c.output().unwrap();
        let stderr = String::from_utf8(out.stderr).unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert_eq!(stderr.lines().count(), 1, "{args:?}: {stderr}");
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
    }
    assert!(
        !out_dir.join("config.toml").exists(),
        "a refused run left a configuration behind"
    );
}

fn metrics_without_wall_clock(dir: &Path) -> Vec<String> {
    std::fs::read_to_string(dir.join("metrics.csv"))
        .unwrap()
        .lines()
        .map(|l| l.rsplitn(4, ',').nth(3).unwrap().to_string())
        .collect()
}

#[test]
#[cfg_attr(
    no_gym,
    ignore = "no Python with gymnasium: python3 -m venv .venv && .venv/bin/pip install -r trainer/gym-requirements.txt (as .ci/run does)"
)]
fn half_cheetah_trains_exports_and_evaluates() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("cheetah");
    let r = run_dir.to_str().unwrap();
    // TD3's settings at a smoke test's length: learning is not required here.
    let out = run(&[
        "train",
        "--env",
        "gym:HalfCheetah-v5",
        "--preset",
        "fujimoto",
        "--algo",
        "td3",
        "--steps",
        "3000",
        "--learning-starts",
        "1000",
        "--actor-hidden",
        "64,64",
        "--critic-hidden",
        "64,64",
        "--eval-episodes",
        "1",
        "--out",
        r,
        "--quiet",
    ]);
    stdout(&out);
    let summary = std::fs::read_to_string(run_dir.join("summary.json")).unwrap();
    assert!(
        summary.contains("\"env\": \"gym:HalfCheetah-v5\""),
        "{summary}"
    );
    assert!(summary.contains("\"updates\": 2000"), "{summary}");
    let policy = dir.path().join("cheetah.policy");
    let p = policy.to_str().unwrap();
    stdout(&run(&["export", "--run", r, "--out", p, "--episodes", "1"]));
    let eval = stdout(&run(&["eval", "--policy", p, "--episodes", "1", "--json"]));
    assert!(eval.contains("\"episodes\":1"), "{eval}");
    let eval = stdout(&run(&["eval", "--run", r, "--episodes", "1"]));
    assert!(
        eval.starts_with("gym:HalfCheetah-v5: eval return"),
        "{eval}"
    );
}

#[test]
#[cfg_attr(
    no_gym,
    ignore = "no Python with gymnasium: python3 -m venv .venv && .venv/bin/pip install -r trainer/gym-requirements.txt (as .ci/run does)"
)]
fn a_gym_run_stopped_by_ctrl_c_mid_episode_resumes_exactly() {
    let dir = tempfile::tempdir().unwrap();
    // Checkpoints every 250 steps fall inside Pendulum's 200-step episodes, so resuming
    // replays part of an episode.
    let args = |out: &Path| -> Vec<String> {
        [
            "train",
            "--env",
            "gym:Pendulum-v1",
            "--preset",
            "tiny",
            "--steps",
            "6000",
            "--checkpoint-freq",
            "250",
            "--eval-freq",
            "2000",
            "--eval-episodes",
            "2",
            "--seed",
            "3",
            "--quiet",
            "--out",
        ]
        .iter()
        .map(|s| s.to_string())
        .chain([out.display().to_string()])
        .collect()
    };
    let whole = dir.path().join("whole");
    let a = args(&whole);
    stdout(&run(&a.iter().map(String::as_str).collect::<Vec<_>>()));

    let killed = dir.path().join("killed");
    let a = args(&killed);
    let child = command(&a.iter().map(String::as_str).collect::<Vec<_>>())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Stop it once five episodes are logged: its last checkpoint is then at least step 1000.
    let start = Instant::now();
    let episodes = |d: &Path| {
        std::fs::read_to_string(d.join("metrics.csv"))
            .map(|t| t.lines().filter(|l| l.starts_with("episode,")).count())
            .unwrap_or(0)
    };
    while episodes(&killed) < 5 && start.elapsed() < Duration::from_secs(120) {
        std::thread::sleep(Duration::from_millis(1));
    }
    // Ctrl-C, as a terminal or a sweep sends it: the run must end by the signal, as a native
    // one does, and not as a Python KeyboardInterrupt (an error a sweep records as a failure).
    assert!(
        Command::new("kill")
            .args(["-INT", &child.id().to_string()])
            .status()
            .unwrap()
            .success()
    );
    let stopped = child.wait_with_output().unwrap();
    let was_interrupted = !killed.join("summary.json").exists();
    if was_interrupted {
        use std::os::unix::process::ExitStatusExt;
        assert_eq!(
            stopped.status.signal(),
            Some(2), // SIGINT
            "{}",
            String::from_utf8_lossy(&stopped.stderr)
        );
    }
    stdout(&run(&[
        "train",
        "--resume",
        killed.to_str().unwrap(),
        "--quiet",
    ]));
    assert_eq!(
        metrics_without_wall_clock(&killed),
        metrics_without_wall_clock(&whole)
    );
    assert!(
        was_interrupted,
        "the run finished before it could be killed; the test proved nothing"
    );
}
