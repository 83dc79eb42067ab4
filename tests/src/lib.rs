//! End-to-end tests across crates: they drive the workspace the way a user does (train a
//! policy, export it, run it in the firmware simulator; later the firmware under QEMU) and
//! check what comes out.
//!
//! Not here: unit and property tests, which live beside the code they test. The tests are in
//! `tests/tests/`; `tests/fixtures/` holds the Gymnasium reference trajectories and, in
//! `policies/`, what the simulator's and firmware's tests run:
//! - `pendulum-td3-tiny*.policy` and `.golden`: `trainer train --preset tiny --algo td3
//!   --steps 10000 --seed 0`, exported with and without `--int8-only`;
//! - `cartpole-td3-tiny-int8.policy`: `trainer train --env cartpole-swingup --preset tiny
//!   --algo td3 --steps 30000 --seed 0`, exported `--int8-only` (return 252.8; the PIL test
//!   needs a cartpole policy, not a good one);
//! - `pendulum-drq-int8.policy` and its `.golden` (8 images) and `.parity.json`: `trainer
//!   train --preset drq --steps 20000 --eval-episodes 5 --threads 1 --seed 1`, exported with
//!   `--golden 8` (policy file format 5: its trunk has a layer norm);
//! - `pendulum.config`: `firmware-sim bundle --scenario pendulum`.
//!
//! The state policies were exported at policy file format 4 (2026-12-18), the camera policy at
//! format 5 (2026-12-21), from runs of the trainer of those days by the commands above.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;

use firmware_sim::targets::TargetSpec;

/// The repository's root.
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .canonicalize()
        .expect("the repository exists")
}

/// `firmware/`.
pub fn firmware_dir() -> PathBuf {
    repo_root().join("firmware")
}

/// A file of `tests/fixtures/policies/`.
pub fn fixture(name: &str) -> Vec<u8> {
    let path = repo_root().join("tests/fixtures/policies").join(name);
    std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Fails with how to install QEMU if `qemu-system-arm` is missing (the tests that need it are
/// `ignore`d on a developer's machine without it, and run, and fail, under `CI=true`).
pub fn require_qemu() {
    let qemu = Command::new("qemu-system-arm").arg("--version").output();
    assert!(
        qemu.is_ok_and(|o| o.status.success()),
        "qemu-system-arm not found: install it (apt-get install -y qemu-system-arm, as .ci/run does)"
    );
}

/// The Python whose Gymnasium the `gym` tests use: `GYM_PYTHON`, else `.venv/bin/python` at
/// the repository's root (README: the Gymnasium setup; `.ci/run` makes it).
pub fn gym_python() -> PathBuf {
    std::env::var_os("GYM_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| repo_root().join(".venv/bin/python"))
}

/// Builds the trainer with the `gym` feature against [`gym_python`] (once per test process,
/// in `target/gym` so the workspace's own build is untouched) and returns the binary.
pub fn gym_trainer() -> PathBuf {
    static BUILT: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    BUILT
        .get_or_init(|| {
            let python = gym_python();
            let ok = Command::new(&python)
                .args(["-c", "import gymnasium, mujoco"])
                .output()
                .is_ok_and(|o| o.status.success());
            assert!(
                ok,
                "{}: no Python with gymnasium and mujoco; make it with `python3 -m venv .venv && .venv/bin/pip install -r trainer/gym-requirements.txt` (as .ci/run does)",
                python.display()
            );
            let target = repo_root().join("target/gym");
            let status = Command::new(env!("CARGO"))
                .current_dir(repo_root())
                .args(["build", "--release", "--quiet", "-p", "trainer", "--features", "gym"])
                .arg("--target-dir")
                .arg(&target)
                .env("PYO3_PYTHON", &python)
                .status()
                .expect("cargo runs");
            assert!(status.success(), "building the trainer with --features gym failed");
            target.join("release/trainer")
        })
        .clone()
}

/// The `pendulum` scenario's deployment config with its `[mcu] target` set to this machine:
/// the deployment that ships on that core (the prediction's arithmetic is the core's cheaper;
/// on the cores with an FPU it is `tests/fixtures/policies/pendulum.config` exactly).
pub fn pendulum_deployment_for(machine: &str) -> Vec<u8> {
    let mut scenario = firmware_sim::scenario::Scenario::load("pendulum").unwrap();
    scenario.mcu.target = machine.to_string();
    scenario.resolve().unwrap().deployment_bytes(true)
}

/// Builds `firmware/` (every binary) for the target with this QEMU machine name (once per
/// test process) and returns the folder of the ELFs: for the pendulum fixture policy and the
/// pendulum deployment for that machine ([`pendulum_deployment_for`]; `scenario` `None`), or
/// for a built-in scenario's deployment, linking that scenario's plant, with the fixture
/// policy [`policy_for`] gives for it.
pub fn build_firmware(machine: &str, scenario: Option<&str>) -> PathBuf {
    static BUILT: Mutex<Vec<(String, Option<String>, PathBuf)>> = Mutex::new(Vec::new());
    let mut built = BUILT.lock().unwrap_or_else(|e| e.into_inner());
    let key = scenario.map(str::to_string);
    if let Some((_, _, dir)) = built.iter().find(|(m, s, _)| m == machine && *s == key) {
        return dir.clone();
    }
    let spec = target(machine);
    let dir = match scenario {
        None => spec.build_firmware_for(&firmware_dir(), &pendulum_deployment_for(machine), None),
        Some(name) => {
            let scenario = firmware_sim::scenario::Scenario::load(name)
                .and_then(firmware_sim::scenario::Scenario::resolve)
                .unwrap_or_else(|e| panic!("{name}: {e}"));
            let policy = repo_root()
                .join("tests/fixtures/policies")
                .join(policy_for(&scenario.scenario.plant));
            spec.build_firmware_for(
                &firmware_dir(),
                &scenario.deployment_bytes(true),
                Some(&policy),
            )
        }
    }
    .unwrap_or_else(|e| panic!("{e}"));
    built.push((machine.to_string(), key, dir.clone()));
    dir
}

/// The fixture policy (in `tests/fixtures/policies/`) trained on this plant.
pub fn policy_for(plant: &str) -> &'static str {
    match plant {
        "cartpole-swingup" => "cartpole-td3-tiny-int8.policy",
        _ => "pendulum-td3-tiny-int8.policy",
    }
}

/// The target with this QEMU machine name.
pub fn target(machine: &str) -> &'static TargetSpec {
    firmware_sim::targets::find(machine).unwrap_or_else(|| panic!("no target {machine}"))
}
