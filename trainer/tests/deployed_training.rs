//! Training through a deployment (`trainer train --deployment S`): its world is firmware-sim's
//! and its control task the controller's, by the same code (a recorded episode gives the
//! same bits both ways), a snapshot mid-episode continues exactly, a killed run resumes
//! exactly, and a bad deployment is refused with exit code 2.

mod common;
use common::TempPath;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use firmware_sim::firmware::FilterKind;
use firmware_sim::scenario::Scenario;
use firmware_sim::sim::{RunOptions, run};
use policy_core::{Policy, Scratch};
use trainer::deployed::{DeployedEnv, DeployedTraining};
use trainer::environment::TrainEnv;

fn fixture(name: &str) -> Vec<u8> {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/fixtures/policies")
        .join(name);
    std::fs::read(path).unwrap()
}

/// The pendulum deployment with the filter in the loop and no penalty: the plant's reward.
fn pendulum() -> DeployedTraining {
    DeployedTraining {
        correction_penalty: 0.0,
        ..DeployedTraining::load("pendulum").unwrap()
    }
}

#[test]
fn an_episode_through_the_deployment_is_firmware_sims_bit_for_bit() {
    // firmware-sim's episode 0 of seed 7 with the int8 policy and the embedded filter...
    let bytes = fixture("pendulum-td3-tiny.policy");
    let scenario = Scenario::load("pendulum").unwrap().resolve().unwrap();
    let options = RunOptions {
        episodes: 1,
        filter: FilterKind::Embedded,
        seed: 7,
        progress: false,
        target: None,
    };
    let report = run(&scenario, &bytes, &options).unwrap();
    let trace = report.worst.expect("the one episode's trace");

    // ...and the same episode through the training environment, the same policy acting on
    // what the environment shows the agent.
    let policy = Policy::<4, 64>::load(&bytes).unwrap();
    let mut scratch = Scratch::new();
    let mut env = DeployedEnv::new(&pendulum()).unwrap();
    let mut obs = vec![0.0f32; env.spec().obs_dim];
    env.reset(Some(7), &mut obs).unwrap();
    // One tick of sensor latency: tick 0 runs before any sample arrives, on the safe action,
    // without the agent; each step is then one tick.
    let first = scenario.scenario.sensor.latency_ticks as usize;
    let mut ticks = 0;
    loop {
        let mut action = [0.0f32];
        policy.act(&obs, &mut scratch, &mut action).unwrap();
        let step = env.step(&action, &mut obs).unwrap();
        let tick = first + ticks;
        ticks += 1;
        let state = env.state().unwrap();
        for (k, x) in state.iter().enumerate() {
            assert_eq!(
                x.to_bits(),
                trace.states[k][tick].to_bits(),
                "state {k} after tick {tick}"
            );
        }
        if step.done() {
            break;
        }
    }
    assert_eq!(first + ticks, trace.states[0].len(), "every tick compared");
}

#[test]
fn a_snapshot_mid_episode_continues_exactly() {
    let task = pendulum();
    let mut env = DeployedEnv::new(&task).unwrap();
    let mut obs = vec![0.0f32; env.spec().obs_dim];
    env.reset(Some(3), &mut obs).unwrap();
    let actions = |t: usize| [((t as f32) * 0.37).sin() * 2.0];
    for t in 0..57 {
        env.step(&actions(t), &mut obs).unwrap();
    }
    let mut copy = DeployedEnv::restore(&task, &env.snapshot()).unwrap();
    let mut obs_copy = vec![0.0f32; obs.len()];
    for t in 57..300 {
        let (a, b) = (
            env.step(&actions(t), &mut obs).unwrap(),
            copy.step(&actions(t), &mut obs_copy).unwrap(),
        );
        assert_eq!(a, b, "step {t}");
        assert_eq!(obs, obs_copy, "observation after step {t}");
        if a.done() {
            env.reset(None, &mut obs).unwrap();
            copy.reset(None, &mut obs_copy).unwrap();
            assert_eq!(obs, obs_copy, "the next episode's start");
        }
    }
}

#[test]
fn the_filter_in_the_loop_and_its_penalty_change_what_training_sees() {
    // A policy that always pushes at full torque: the filter corrects it near the rate bound.
    let run_with = |filter: bool, correction_penalty: f64| {
        let task = DeployedTraining {
            filter,
            correction_penalty,
            ..DeployedTraining::load("pendulum").unwrap()
        };
        let mut env = DeployedEnv::new(&task).unwrap();
        let mut obs = vec![0.0f32; env.spec().obs_dim];
        env.reset(Some(1), &mut obs).unwrap();
        let (mut total, mut fastest) = (0.0, 0.0f64);
        loop {
            let step = env.step(&[2.0], &mut obs).unwrap();
            total += step.reward;
            fastest = fastest.max(env.state().unwrap()[1].abs());
            if step.done() {
                return (total, fastest);
            }
        }
    };
    let (unfiltered, fast_unfiltered) = run_with(false, 0.0);
    let (filtered, fast_filtered) = run_with(true, 0.0);
    let (penalised, _) = run_with(true, 10.0);
    assert!(
        fast_unfiltered > 7.9 && fast_filtered <= 7.9,
        "speeds {fast_unfiltered} unfiltered, {fast_filtered} filtered"
    );
    assert_ne!(unfiltered, filtered);
    assert!(penalised < filtered, "{penalised} against {filtered}");
}

fn trainer(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_trainer"))
        .args(args)
        .output()
        .unwrap()
}

const SMALL: &[&str] = &[
    "--env",
    "pendulum",
    "--deployment",
    "pendulum",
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
    "--seed",
    "4",
    "--quiet",
];

fn metrics_without_wall_clock(dir: &std::path::Path) -> String {
    std::fs::read_to_string(dir.join("metrics.csv"))
        .unwrap()
        .lines()
        .map(|l| l.rsplitn(4, ',').nth(3).unwrap().to_string())
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn a_run_through_a_deployment_resumes_exactly_after_kill_9() {
    let whole = TempPath::new("whole");
    let mut args = vec!["train", "--out", whole.to_str().unwrap()];
    args.extend_from_slice(SMALL);
    let out = trainer(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let again = TempPath::new("again");
    let mut args = vec!["train", "--out", again.to_str().unwrap()];
    args.extend_from_slice(SMALL);
    assert!(trainer(&args).status.success());
    assert_eq!(
        metrics_without_wall_clock(&whole),
        metrics_without_wall_clock(&again),
        "the same seed gives the same run"
    );

    let killed = TempPath::new("killed");
    let mut args = vec!["train", "--out", killed.to_str().unwrap()];
    args.extend_from_slice(SMALL);
    let mut child = Command::new(env!("CARGO_BIN_EXE_trainer"))
        .args(&args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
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
    assert!(
        was_interrupted,
        "the run finished before it could be killed; the test proved nothing"
    );
}

#[test]
fn a_bad_deployment_is_refused_with_exit_code_2_in_one_line() {
    let out_dir = TempPath::new("refused");
    let out = out_dir.to_str().unwrap();
    for (extra, needle) in [
        (
            &["--deployment", "no-such-scenario"][..],
            "no-such-scenario",
        ),
        (
            &["--deployment", "cartpole-swingup"][..],
            "the scenario flies cartpole-swingup, the run trains on pendulum",
        ),
        (
            &["--deployment", "pendulum", "--correction-penalty", "-1"][..],
            "correction-penalty",
        ),
    ] {
        let mut args = vec!["train", "--out", out, "--env", "pendulum", "--steps", "10"];
        args.extend_from_slice(extra);
        let o = trainer(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{extra:?}: {err}");
        assert!(err.contains(needle), "{extra:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{extra:?}: {err}");
    }
}
