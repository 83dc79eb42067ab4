//! The user's own plant end to end, through the workspace's commands as libraries: train it,
//! export its int8 policy, run that through the simulated firmware with its own scenario
//! file, with and without the safety filter, and in the loop on QEMU's Cortex-M4F with the
//! firmware crate of its own (`firmware/`, the workspace's `firmware` crate as a library,
//! unedited). Needs `qemu-system-arm` and the `thumbv7em-none-eabihf` target (`.ci/run`
//! installs both); without them the test fails.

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
    let export = run(trainer, &["export", "--run", r, "--out", p]);
    ok(&export);
    // The README's figures of this run (seed 0 gives the same policy on the same machine).
    let readme = include_str!("../../../README.md");
    let quoted = "return float -17.64, int8 -17.71 (0.39% worse)";
    assert!(
        String::from_utf8_lossy(&export.stdout).contains(quoted)
            && readme.contains("eval return -17.64 (int8 -17.71, 0.39% worse)"),
        "{}",
        String::from_utf8_lossy(&export.stdout)
    );
    let eval = run(trainer, &["eval", "--policy", p, "--episodes", "5"]);
    ok(&eval);
    assert!(String::from_utf8_lossy(&eval.stdout).starts_with("dc-motor: eval return"));

    // Behind the filter no tick exceeds the gearbox's 15 rad/s, and the run passes.
    let filtered = dir.path().join("filtered");
    let f = filtered.to_str().unwrap();
    let out = run(
        sim,
        &["run", "--policy", p, "--scenario", scenario, "--report", f],
    );
    ok(&out);
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("0 violating ticks in 0 episodes")
            && readme.contains("behind the filter 0\nof 7,500 ticks exceed 15 rad/s")
    );
    let text = report(&filtered);
    assert!(
        text.contains("\"plant\": \"dc-motor\"") && text.contains("\"violations\": 0"),
        "{text}"
    );

    // In the loop on the Cortex-M4F: its own firmware crate, built for the scenario, gives
    // the simulated firmware's commands bit for bit, and its measured ticks meet the deadline.
    let firmware = concat!(env!("CARGO_MANIFEST_DIR"), "/firmware");
    let built = run(
        sim,
        &[
            "build-firmware",
            "--target",
            "qemu:netduinoplus2",
            "--scenario",
            scenario,
            "--firmware-dir",
            firmware,
        ],
    );
    ok(&built);
    let elf = Path::new(String::from_utf8_lossy(&built.stdout).trim()).join("dc-motor-firmware");
    let pil = dir.path().join("pil");
    let out = run(
        sim,
        &[
            "run",
            "--policy",
            p,
            "--scenario",
            scenario,
            "--episodes",
            "5",
            "--target",
            "qemu:netduinoplus2",
            "--firmware",
            elf.to_str().unwrap(),
            "--report",
            pil.to_str().unwrap(),
        ],
    );
    ok(&out);
    let stdout = String::from_utf8_lossy(&out.stdout);
    // The README and BENCHMARKS.md quote this run: 750 of 750 ticks, at most 14,527
    // instructions (the seed and the instruction count are deterministic).
    assert!(
        stdout.contains("in the loop on qemu:netduinoplus2: 750 of 750 ticks bit-identical")
            && stdout.contains(" max 14527 ")
            && stdout.contains(", 0 deadline misses"),
        "{stdout}"
    );

    // The plant's f32 forms (observation, prediction, the filter's model) keep the whole
    // tick within 2.5 times the policy and the filter, as the firmware test gates the
    // built-in plants.
    let report_json = pil.join("report.json");
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report_json).unwrap()).unwrap();
    let tick = r["pil"]["instructions"]["max"].as_f64().unwrap();
    let core = r["timing"]["policy_cycles"].as_f64().unwrap()
        + r["timing"]["filter_cycles"].as_f64().unwrap();
    assert!(
        tick <= 2.5 * core,
        "tick {tick} against policy and filter {core}"
    );

    // `fit` judges the M4F by that measured tick, not by the pendulum's figures.
    let out = run(
        sim,
        &[
            "fit",
            "--policy",
            p,
            "--scenario",
            scenario,
            "--measured",
            report_json.to_str().unwrap(),
        ],
    );
    ok(&out);
    let table = String::from_utf8_lossy(&out.stdout);
    let m4f = table.lines().find(|l| l.starts_with("Cortex-M4F")).unwrap();
    assert!(
        m4f.contains("fits (tick measured on qemu:netduinoplus2"),
        "{table}"
    );

    // Without the filter the same policy over-speeds from some starts: exit 1, violations
    // reported.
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
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("8 violating ticks in 2 episodes")
            && readme.contains("(`--filter none`) 8 ticks in 2 of 50 episodes do"),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );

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
