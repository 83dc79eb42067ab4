//! The C firmware (`examples/c-firmware`, built by its Makefile with gcc-arm-none-eabi and
//! newlib-nano against the C API's staticlib) on QEMU's netduinoplus2 (Cortex-M4F) and
//! microbit (Cortex-M0): its golden replay gives the host's action bits for every record, and
//! in the loop (`firmware-sim run --target qemu:<machine> --firmware <the C ELF>`) its control
//! task is bit-identical to the simulated firmware on 100 pendulum episodes, at instructions
//! per tick beside the Rust `pil` firmware's, measured in the same test.
//!
//! A missing `arm-none-eabi-gcc`, `make` or QEMU fails the test: nothing here is skipped
//! (`.ci/run` installs them).

use std::path::{Path, PathBuf};
use std::process::Command;

use e2e_tests::{build_firmware, fixture, repo_root, require_qemu, target};
use firmware_sim::firmware::FilterKind;
use firmware_sim::pil::Target;
use firmware_sim::scenario::Scenario;
use firmware_sim::sim::{RunOptions, run};

/// The policy whose golden vectors golden.elf embeds (in flash on either board).
const GOLDEN_POLICY: &str = "pendulum-td3-tiny.policy";

/// Builds the C firmware for `machine` with its Makefile into a folder of its own; returns it.
fn make_c_firmware(machine: &str) -> PathBuf {
    for tool in ["arm-none-eabi-gcc", "make"] {
        let found = Command::new(tool).arg("--version").output();
        assert!(
            found.is_ok_and(|o| o.status.success()),
            "{tool} not found: install make, gcc-arm-none-eabi and libnewlib-arm-none-eabi (as \
             .ci/run does)"
        );
    }
    let build = repo_root().join("target/c-firmware").join(machine);
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new("make")
        .arg("-C")
        .arg(repo_root().join("examples/c-firmware"))
        .arg(format!("BOARD={machine}"))
        // The plant the Rust `pil` firmware beside it links (the default deployment's).
        .arg("PLANT=pendulum")
        .arg(format!("BUILD={}", build.display()))
        .arg(format!("CARGO={cargo}"))
        .arg(format!(
            "POLICY={}",
            repo_root()
                .join("tests/fixtures/policies")
                .join(GOLDEN_POLICY)
                .display()
        ))
        .env_remove("RUSTFLAGS")
        .env_remove("CARGO_TARGET_DIR")
        .output()
        .expect("run make");
    assert!(
        out.status.success(),
        "make failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    build
}

/// The ELF's flash (text and data) and static RAM (data and bss), bytes.
fn footprint(elf: &Path) -> (u64, u64) {
    let out = Command::new("arm-none-eabi-size")
        .arg(elf)
        .output()
        .expect("arm-none-eabi-size");
    let text = String::from_utf8_lossy(&out.stdout);
    let row: Vec<u64> = text
        .lines()
        .nth(1)
        .unwrap_or_default()
        .split_whitespace()
        .take(3)
        .filter_map(|v| v.parse().ok())
        .collect();
    assert_eq!(row.len(), 3, "arm-none-eabi-size: {text}");
    (row[0] + row[1], row[1] + row[2])
}

/// The pendulum in the loop on `elf` on `machine` with `policy` for 100 episodes (the
/// deployment that core's own: its prediction in Q16.16 on the M0): the median instructions
/// per tick.
fn in_the_loop(machine: &str, policy: &str, elf: &Path) -> u64 {
    let mut scenario = Scenario::load("pendulum").unwrap();
    scenario.mcu.target = machine.to_string();
    let scenario = scenario.resolve().unwrap();
    let options = RunOptions {
        episodes: 100,
        filter: FilterKind::CbfQp,
        seed: 0,
        progress: false,
        target: Some(Target::parse(&format!("qemu:{machine}"), elf).unwrap()),
    };
    let report = run(&scenario, &fixture(policy), &options).unwrap();
    let pil = report.pil.as_ref().expect("ran in the loop");
    assert_eq!(pil.ticks, 100 * u64::from(scenario.scenario.ticks));
    assert_eq!(pil.mismatched_ticks, 0, "{:?}", pil.first_mismatch);
    assert!(report.passed, "{:?}", report.failures);
    assert_eq!(pil.deadline_misses, 0);
    pil.instructions.expect("instructions measured").median
}

/// The C firmware's library, built for the pendulum (`PLANT=pendulum`), refuses a cartpole
/// deployment at boot, as the Rust firmware built for one plant does.
fn refuses_another_plant(machine: &str, elf: &Path) {
    let mut scenario = Scenario::load("cartpole-swingup").unwrap();
    scenario.mcu.target = machine.to_string();
    let scenario = scenario.resolve().unwrap();
    let options = RunOptions {
        episodes: 1,
        filter: FilterKind::CbfQp,
        seed: 0,
        progress: false,
        target: Some(Target::parse(&format!("qemu:{machine}"), elf).unwrap()),
    };
    let refused = run(
        &scenario,
        &fixture("cartpole-td3-tiny-int8.policy"),
        &options,
    )
    .err()
    .map(|e| e.to_string());
    assert!(
        refused
            .as_deref()
            .is_some_and(|e| e.contains("disagree at boot")),
        "a cartpole deployment on the pendulum library: {refused:?}"
    );
}

/// The golden replay and the pendulum in the loop of the C firmware on `machine`, `policy`
/// the one its boot frame carries (the micro:bit's 6.25 KiB boot buffer holds the file
/// without f32 weights), and `slack` the most its instructions per tick may exceed the Rust
/// firmware's, as a fraction: its own build of the same Rust code, so a C side that grew
/// around the tick (or a staticlib built without the firmware's settings) fails.
fn c_firmware(machine: &str, policy: &str, slack: f64) {
    require_qemu();
    let build = make_c_firmware(machine);

    let out = target(machine)
        .qemu(&build.join("golden.elf"))
        .output()
        .expect("run QEMU");
    let line = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(out.status.success(), "golden.elf failed: {line}");
    let field = |key: &str| -> Vec<u64> {
        line.split_whitespace()
            .find_map(|kv| kv.strip_prefix(key))
            .map(|v| v.split('/').filter_map(|n| n.parse().ok()).collect())
            .unwrap_or_default()
    };
    let (golden, calibration) = (field("golden="), field("calibration="));
    assert!(
        golden.len() == 2 && golden[0] == golden[1] && golden[1] == 64,
        "golden: {line}"
    );
    let inference = field("ticks_max=")[0] * calibration[0] / calibration[1];

    let c = in_the_loop(machine, policy, &build.join("pil.elf"));
    refuses_another_plant(machine, &build.join("pil.elf"));
    let rust = in_the_loop(machine, policy, &build_firmware(machine, None).join("pil"));
    let (flash, ram) = footprint(&build.join("pil.elf"));
    let ratio = c as f64 / rust as f64;
    println!(
        "C firmware on {machine}: {} of 64 golden actions bit-exact, at most {inference} \
         instructions per inference; pil.elf {flash} B flash, {ram} B static RAM; \
         instructions per tick (median of 100 pendulum episodes) C {c}, Rust {rust} ({:+.1}%)",
        golden[0],
        100.0 * (ratio - 1.0),
    );
    assert!(
        ratio <= 1.0 + slack,
        "C {c} against Rust {rust} instructions per tick"
    );
}

#[test]
fn c_firmware_on_the_cortex_m4f_is_bit_exact_and_bit_identical_in_the_loop() {
    c_firmware("netduinoplus2", "pendulum-td3-tiny.policy", 0.025);
}

#[test]
fn c_firmware_on_the_cortex_m0_is_bit_exact_and_bit_identical_in_the_loop() {
    c_firmware("microbit", "pendulum-td3-tiny-int8.policy", 0.025);
}
