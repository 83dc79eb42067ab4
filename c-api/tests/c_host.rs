//! The C API from C on the host: `tests/c/host_test.c`, compiled by the machine's gcc with
//! AddressSanitizer and UndefinedBehaviorSanitizer against the host staticlib, replays the
//! fixtures' golden vectors bit for bit, boots and ticks the control task, and makes every
//! hostile call of the API's contract (each must return its error code). A missing gcc fails
//! the test: nothing here is skipped.

use std::path::{Path, PathBuf};
use std::process::Command;

/// Builds `libddpg_mcu.a` for the host (release, as it ships) and returns its path.
fn host_staticlib() -> PathBuf {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .args([
            "build",
            "--release",
            "-p",
            "ddpg-mcu-c",
            "--lib",
            "--message-format=json",
        ])
        .output()
        .expect("run cargo");
    assert!(
        out.status.success(),
        "cargo build of the staticlib failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter(|l| l.contains("\"compiler-artifact\"") && l.contains("ddpg_mcu"))
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .flat_map(|v| {
            v["filenames"]
                .as_array()
                .cloned()
                .unwrap_or_default()
                .into_iter()
                .filter_map(|f| f.as_str().map(PathBuf::from))
        })
        .find(|f| f.extension().is_some_and(|e| e == "a"))
        .expect("cargo reports the staticlib")
}

/// Compiles `sources` with the host staticlib, ASan and UBSan, into `exe`.
fn compile(sources: &[PathBuf], include: &[&Path], exe: &Path) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut gcc = Command::new("gcc");
    gcc.args([
        "-std=c11",
        "-O1",
        "-g",
        "-Wall",
        "-Wextra",
        "-Werror",
        "-fsanitize=address,undefined",
        "-fno-sanitize-recover=all",
        "-fno-omit-frame-pointer",
        // The library's default `camera` feature: its functions for image policies.
        "-DDDPG_CAMERA",
    ]);
    for i in std::iter::once(&dir.join("include").as_path()).chain(include) {
        gcc.arg("-I").arg(i);
    }
    let out = gcc
        .args(sources)
        .arg(host_staticlib())
        .args(["-lpthread", "-ldl", "-lm", "-o"])
        .arg(exe)
        .output()
        .expect("gcc not found: install it (apt-get install -y gcc, as .ci/run does)");
    assert!(
        out.status.success(),
        "gcc failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn c_program_replays_golden_vectors_and_every_hostile_call_is_an_error_code() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let fixtures = dir.join("../tests/fixtures/policies");
    let exe = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("c_host_test");
    compile(&[dir.join("tests/c/host_test.c")], &[], &exe);
    let run = Command::new(&exe)
        .arg(fixtures.join("pendulum-td3-tiny.policy"))
        .arg(fixtures.join("pendulum-td3-tiny.policy.golden"))
        .arg(fixtures.join("pendulum.config"))
        .arg(fixtures.join("pendulum-drq-int8.policy"))
        .arg(fixtures.join("pendulum-drq-int8.policy.golden"))
        .output()
        .expect("run the C test");
    let stdout = String::from_utf8_lossy(&run.stdout);
    println!("{stdout}");
    assert!(
        run.status.success(),
        "the C test failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(!stderr.contains("runtime error"), "UBSan:\n{stderr}");
    for line in [
        "golden actions bit-exact",
        "camera policy: 8 of 8 golden actions bit-exact",
        "every one refused with its code",
    ] {
        assert!(stdout.contains(line), "missing `{line}` in:\n{stdout}");
    }
}

#[test]
fn a_policy_and_a_config_compiled_in_as_c_arrays_boot_the_control_task() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let fixtures = dir.join("../tests/fixtures/policies");
    let tmp = tempfile::tempdir().expect("a temporary folder");
    let mut sources = vec![dir.join("tests/c/embedded_test.c")];
    for (fixture, name) in [
        ("pendulum-td3-tiny.policy", "pendulum.policy"),
        ("pendulum.config", "pendulum.config"),
    ] {
        let bytes = std::fs::read(fixtures.join(fixture)).expect("the fixture");
        let out = tmp.path().join(name);
        for (path, text) in artifacts::c_array::render(&out, &bytes, "c_host.rs") {
            std::fs::write(&path, text).expect("write the C array");
            if path.extension().is_some_and(|e| e == "c") {
                sources.push(path);
            }
        }
    }
    let exe = tmp.path().join("embedded_test");
    compile(&sources, &[tmp.path()], &exe);
    let run = Command::new(&exe).output().expect("run the C test");
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        run.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(stdout.contains("embedded: booted from"), "{stdout}");
}

#[test]
fn the_staticlib_builds_for_every_cortex_m_target() {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    // Armv6-M (M0, M0+), Armv7-M (M3), Armv7E-M with its FPU (M4F, M7), Armv8-M Mainline
    // (M33, M55): the cores the firmware runs on.
    for target in [
        "thumbv6m-none-eabi",
        "thumbv7m-none-eabi",
        "thumbv7em-none-eabihf",
        "thumbv8m.main-none-eabihf",
    ] {
        let out = Command::new(&cargo)
            .args([
                "build",
                "--release",
                "-p",
                "ddpg-mcu-c",
                "--lib",
                "--target",
                target,
            ])
            .output()
            .expect("run cargo");
        assert!(
            out.status.success(),
            "the staticlib for {target} failed to build (rustup target add {target}, as .ci/run \
             does):\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let lib = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../target")
            .join(target)
            .join("release/libddpg_mcu.a");
        let bytes = std::fs::read(&lib).expect("the staticlib");
        for symbol in [
            "ddpg_policy_act",
            "ddpg_controller_tick",
            "ddpg_pixel_policy_act",
        ] {
            assert!(
                bytes.windows(symbol.len()).any(|w| w == symbol.as_bytes()),
                "{target}: {symbol} missing from {}",
                lib.display()
            );
        }
    }
}
