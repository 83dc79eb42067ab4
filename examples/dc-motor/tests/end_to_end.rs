//! The user's own plant end to end, through the workspace's commands as libraries: train it,
//! export its int8 policy, and run that through the simulated firmware with its own scenario
//! file, with and without the safety filter.

use std::path::Path;
use std::process::{Command, Output};

fn run(bin: &str, args: &[&str]) -> Output {
    Command::new(bin)
        .args(args)
        .output()
        .expect("the binary runs")
}

fn ok(out: &Output) {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn report(dir: &Path) -> String {
    std::fs::read_to_string(dir.join("report.json")).unwrap()
}

#[test]
fn the_dc_motor_trains_exports_and_runs_through_the_firmware_behind_its_filter() {
    let trainer = env!("CARGO_BIN_EXE_dc-motor-trainer");
    let sim = env!("CARGO_BIN_EXE_dc-motor-sim");
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    let policy = dir.path().join("dc-motor.policy");
    let (r, p) = (run_dir.to_str().unwrap(), policy.to_str().unwrap());
    let scenario = concat!(env!("CARGO_MANIFEST_DIR"), "/dc-motor.toml");

    ok(&run(
        trainer,
        &[
            "train", "--env", "dc-motor", "--preset", "tiny", "--algo", "td3", "--steps", "10000",
            "--seed", "0", "--out", r, "--quiet",
        ],
    ));
    ok(&run(trainer, &["export", "--run", r, "--out", p]));
    let eval = run(trainer, &["eval", "--policy", p, "--episodes", "5"]);
    ok(&eval);
    assert!(String::from_utf8_lossy(&eval.stdout).starts_with("dc-motor: eval return"));

    // Behind the filter no tick exceeds the gearbox's 15 rad/s, and the run passes.
    let filtered = dir.path().join("filtered");
    let f = filtered.to_str().unwrap();
    ok(&run(
        sim,
        &["run", "--policy", p, "--scenario", scenario, "--report", f],
    ));
    let text = report(&filtered);
    assert!(
        text.contains("\"plant\": \"dc-motor\"") && text.contains("\"violations\": 0"),
        "{text}"
    );

    // Without it the same policy over-speeds from some starts: exit 1, violations reported.
    let bare = dir.path().join("unfiltered");
    let b = bare.to_str().unwrap();
    let out = run(
        sim,
        &[
            "run",
            "--policy",
            p,
            "--scenario",
            scenario,
            "--filter",
            "none",
            "--report",
            b,
        ],
    );
    assert_eq!(
        out.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    assert!(!report(&bare).contains("\"violations\": 0"));

    // The workspace's own commands do not know the plant: a one-line refusal, exit 2.
    let out = run(
        sim,
        &[
            "run",
            "--policy",
            p,
            "--scenario",
            "pendulum",
            "--report",
            b,
        ],
    );
    assert_eq!(out.status.code(), Some(2));
}
