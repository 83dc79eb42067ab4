//! `firmware-sim` as a hostile user drives it: a closed stdout, paths that are not files,
//! outputs that exist, control bytes in a scenario, and scenarios whose own settings make a
//! failure certain. Each gives exit 0 (or 141 on a closed pipe) or 2 with one line, no panic,
//! nothing outside the named output replaced.

use std::io::Read;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

const POLICY: &str = "../tests/fixtures/policies/pendulum-td3-tiny.policy";

fn firmware_sim(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_firmware-sim"))
        .args(args)
        .output()
        .unwrap()
}

/// Exit 2 with one line on stderr that contains `needle`.
fn refused(args: &[&str], needle: &str) -> String {
    let out = firmware_sim(args);
    let stderr = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
    assert_eq!(stderr.lines().count(), 1, "{args:?}: {stderr}");
    assert!(stderr.contains(needle), "{args:?}: {stderr}");
    stderr
}

/// The pendulum scenario with `from` replaced by `to`, in a file under `dir`.
fn pendulum_with(dir: &std::path::Path, from: &str, to: &str) -> String {
    let text = firmware_sim::scenario::BUILT_IN[0].1;
    assert!(text.contains(from), "{from}");
    let path = dir.join("edited.toml");
    std::fs::write(&path, text.replace(from, to)).unwrap();
    path.to_str().unwrap().to_string()
}

#[test]
fn every_command_that_prints_ends_quietly_on_a_closed_pipe() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("c.config");
    let report = dir.path().join("r");
    for args in [
        vec![
            "bundle",
            "--scenario",
            "pendulum",
            "--out",
            config.to_str().unwrap(),
        ],
        vec!["fit", "--policy", POLICY, "--scenario", "pendulum"],
        vec![
            "fit",
            "--policy",
            POLICY,
            "--scenario",
            "pendulum",
            "--json",
        ],
        vec![
            "run",
            "--policy",
            POLICY,
            "--scenario",
            "pendulum",
            "--episodes",
            "2",
            "--report",
            report.to_str().unwrap(),
        ],
    ] {
        let mut child = Command::new(env!("CARGO_BIN_EXE_firmware-sim"))
            .args(&args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        drop(child.stdout.take());
        let mut stderr = String::new();
        child
            .stderr
            .take()
            .unwrap()
            .read_to_string(&mut stderr)
            .unwrap();
        let status = child.wait().unwrap();
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
        assert!(
            matches!(status.code(), Some(0 | 141)),
            "{args:?}: {status} {stderr}"
        );
    }
}

#[test]
fn paths_that_are_not_regular_files_are_refused_without_blocking() {
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("fifo");
    assert!(
        Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap()
            .success()
    );
    let dangling = dir.path().join("dangling");
    std::os::unix::fs::symlink(dir.path().join("nowhere"), &dangling).unwrap();
    let report = dir.path().join("r");
    let r = report.to_str().unwrap();
    for bad in [
        fifo.to_str().unwrap(),
        "/dev/zero",
        "/tmp",
        dangling.to_str().unwrap(),
    ] {
        let started = Instant::now();
        for args in [
            vec![
                "run",
                "--policy",
                bad,
                "--scenario",
                "pendulum",
                "--report",
                r,
            ],
            vec!["run", "--policy", POLICY, "--scenario", bad, "--report", r],
            vec!["fit", "--policy", bad, "--scenario", "pendulum"],
            vec![
                "fit",
                "--policy",
                POLICY,
                "--scenario",
                "pendulum",
                "--measured",
                bad,
            ],
            vec![
                "run",
                "--policy",
                POLICY,
                "--scenario",
                "pendulum",
                "--episodes",
                "1",
                "--report",
                r,
                "--baseline",
                bad,
            ],
            vec!["bundle", "--scenario", bad, "--out", r],
        ] {
            let o = firmware_sim(&args);
            let err = String::from_utf8_lossy(&o.stderr);
            assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
            assert_eq!(err.lines().count(), 1, "{args:?}: {err}");
        }
        assert!(started.elapsed() < Duration::from_secs(20), "{bad} blocked");
    }
    // Outputs that are not files: a FIFO for the JUnit file is refused, not written through.
    let o = firmware_sim(&[
        "run",
        "--policy",
        POLICY,
        "--scenario",
        "pendulum",
        "--episodes",
        "1",
        "--report",
        r,
        "--junit",
        fifo.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("not a regular file"), "{err}");
}

#[test]
fn bundle_replaces_neither_a_device_nor_a_file_it_was_not_told_to() {
    let dir = tempfile::tempdir().unwrap();
    refused(
        &["bundle", "--scenario", "pendulum", "--out", "/dev/null"],
        "/dev/null: exists and is not a regular file",
    );
    assert!(!std::fs::metadata("/dev/null").unwrap().is_file());
    let out = dir.path().join("c.config");
    let o = out.to_str().unwrap();
    std::fs::write(&out, b"mine").unwrap();
    refused(
        &["bundle", "--scenario", "pendulum", "--out", o],
        "exists; pass --force to replace it",
    );
    assert_eq!(std::fs::read(&out).unwrap(), b"mine");
    let done = firmware_sim(&["bundle", "--scenario", "pendulum", "--out", o, "--force"]);
    assert!(done.status.success());
    assert_ne!(std::fs::read(&out).unwrap(), b"mine");
}

#[test]
fn control_bytes_of_a_scenario_are_not_echoed_raw() {
    let dir = tempfile::tempdir().unwrap();
    let path = pendulum_with(
        dir.path(),
        "plant = \"pendulum\"",
        "plant = \"pend\u{1b}[2J\u{7}\"",
    );
    let err = refused(
        &["bundle", "--scenario", &path, "--out", "x"],
        "TOML parse error",
    );
    assert!(!err.contains('\u{1b}') && !err.contains('\u{7}'), "{err:?}");
    assert!(err.contains("\\u{1b}[2J"), "{err:?}");
}

#[test]
fn scenarios_that_make_their_own_failure_certain_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    // Starts up to 8.5 rad/s against a 7.9 rad/s bound.
    let path = pendulum_with(
        dir.path(),
        "[2.141592653589793, -6.8]",
        "[2.141592653589793, -8.5]",
    );
    refused(
        &["bundle", "--scenario", &path, "--out", "x"],
        "starts `thetadot` from -8.5 to 6.8, outside its safety bound -7.9 to 7.9",
    );
    // A wrapped channel that is not one turn wide (an angle wraps at 2 pi).
    let path = pendulum_with(
        dir.path(),
        "{ state = \"thetadot\", bits = 12, low = -16.0, high = 16.0,",
        "{ state = \"thetadot\", bits = 12, low = -16.0, high = 16.0, wrap = true,",
    );
    refused(
        &["bundle", "--scenario", &path, "--out", "x"],
        "sensor.channels[1].wrap",
    );
}

#[test]
fn a_mismatch_whose_ranges_are_invalid_is_refused_in_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("r");
    let report = report.to_str().unwrap();
    for (table, needle) in [
        ("[mismatch]\nm = [1.2, 0.8]\n", "0 < low <= high"),
        ("[mismatch]\nm = [-0.5, 1.0]\n", "0 < low <= high"),
        ("[mismatch]\nl = [nan, 1.0]\n", "finite"),
        (
            "[mismatch]\nmass = [0.9, 1.1]\n",
            "not a parameter of pendulum: m, l",
        ),
        ("[mismatch]\nm = 1.2\n", "expected an array of length 2"),
    ] {
        let scenario = pendulum_with(dir.path(), "[initial]", &format!("{table}\n[initial]"));
        refused(
            &[
                "run",
                "--policy",
                POLICY,
                "--scenario",
                &scenario,
                "--report",
                report,
            ],
            needle,
        );
    }
    for (flag, needle) in [
        ("m=0", "0 < low <= high"),
        ("m", "is not name=factor"),
        ("m=heavy", "is not a number"),
        ("cart_mass=1.1", "not a parameter of pendulum"),
    ] {
        refused(
            &[
                "run",
                "--policy",
                POLICY,
                "--scenario",
                "pendulum",
                "--report",
                report,
                "--plant-mismatch",
                flag,
            ],
            needle,
        );
    }
}
