//! The `firmware-sim` command: files written, exit codes that mean something, one-line errors.

use std::process::Command;

const POLICY: &str = "../tests/fixtures/policies/pendulum-td3-tiny.policy";

fn firmware_sim(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_firmware-sim"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn filtered_run_passes_and_writes_its_report() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let o = firmware_sim(&[
        "run",
        "--policy",
        POLICY,
        "--scenario",
        "pendulum",
        "--episodes",
        "10",
        "--report",
        out.to_str().unwrap(),
    ]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["violations"], 0);
    assert_eq!(report["passed"], true);
    assert!(report["qp_p99_us"].as_f64().unwrap() > 0.0);
    assert!(out.join("trajectory.png").exists());
    assert!(String::from_utf8_lossy(&o.stdout).contains("passed"));
}

#[test]
fn unfiltered_violation_exits_1() {
    let dir = tempfile::tempdir().unwrap();
    let o = firmware_sim(&[
        "run",
        "--policy",
        POLICY,
        "--scenario",
        "pendulum",
        "--episodes",
        "100",
        "--filter",
        "none",
        "--report",
        dir.path().to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stdout).contains("FAILED"));
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("report.json")).unwrap()).unwrap();
    assert!(report["violations"].as_u64().unwrap() > 0);
}

#[test]
fn bad_input_exits_2_with_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().to_str().unwrap();
    let garbage = dir.path().join("garbage.policy");
    std::fs::write(&garbage, b"not a policy").unwrap();
    let cases: [(&[&str], &str); 10] = [
        (
            &[
                "run",
                "--policy",
                "/no/such.policy",
                "--scenario",
                "pendulum",
                "--report",
                d,
            ],
            "no/such.policy",
        ),
        (
            &[
                "run",
                "--policy",
                POLICY,
                "--scenario",
                "nope",
                "--report",
                d,
            ],
            "no scenario named",
        ),
        (
            &[
                "run",
                "--policy",
                POLICY,
                "--scenario",
                "cartpole-swingup",
                "--report",
                d,
            ],
            "trained on `pendulum`",
        ),
        (
            &[
                "run",
                "--policy",
                garbage.to_str().unwrap(),
                "--scenario",
                "pendulum",
                "--report",
                d,
            ],
            "policy file rejected",
        ),
        (
            &[
                "run",
                "--policy",
                POLICY,
                "--scenario",
                "pendulum",
                "--episodes",
                "0",
                "--report",
                d,
            ],
            "--episodes must be at least 1",
        ),
        (
            &[
                "run",
                "--policy",
                "/dev/zero",
                "--scenario",
                "pendulum",
                "--report",
                d,
            ],
            "not a regular file",
        ),
        (
            &[
                "run",
                "--policy",
                POLICY,
                "--scenario",
                "pendulum",
                "--report",
                "/dev/null/out",
            ],
            "/dev/null/out",
        ),
        (
            &[
                "run",
                "--policy",
                POLICY,
                "--scenario",
                "pendulum",
                "--filter",
                "qp",
                "--report",
                d,
            ],
            "invalid value 'qp'",
        ),
        (
            &[
                "run",
                "--policy",
                POLICY,
                "--scenario",
                "pendulum",
                "--target",
                "jlink:stm32",
                "--report",
                d,
            ],
            "unknown target `jlink:stm32`",
        ),
        (
            &[
                "run",
                "--policy",
                POLICY,
                "--scenario",
                "pendulum",
                "--target",
                "qemu:netduinoplus2",
                "--firmware",
                "/nonexistent/pil",
                "--report",
                d,
            ],
            "no PIL firmware there",
        ),
    ];
    for (args, needle) in cases {
        let o = firmware_sim(args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(
            err.contains(needle) && err.trim().lines().count() == 1,
            "{err}"
        );
    }
}

#[test]
fn a_stale_trajectory_does_not_survive_beside_a_new_report() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().to_str().unwrap();
    let png = dir.path().join("trajectory.png");
    let o = firmware_sim(&[
        "run",
        "--policy",
        POLICY,
        "--scenario",
        "pendulum",
        "--episodes",
        "2",
        "--report",
        d,
    ]);
    assert_eq!(o.status.code(), Some(0));
    assert!(png.exists());
    let o = firmware_sim(&[
        "run",
        "--policy",
        POLICY,
        "--scenario",
        "pendulum-corrupt-policy",
        "--report",
        d,
    ]);
    assert_eq!(o.status.code(), Some(0));
    assert!(
        !png.exists(),
        "a trajectory of the earlier run sits beside a report without episodes"
    );
    use std::os::unix::fs::PermissionsExt;
    let mode = std::fs::metadata(dir.path().join("report.json"))
        .unwrap()
        .permissions()
        .mode();
    assert_ne!(
        mode & 0o044,
        0,
        "report.json is not readable by others: {mode:o}"
    );
}

#[test]
fn corrupted_policy_is_refused_at_boot() {
    let dir = tempfile::tempdir().unwrap();
    let o = firmware_sim(&[
        "run",
        "--policy",
        POLICY,
        "--scenario",
        "pendulum-corrupt-policy",
        "--report",
        dir.path().to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("boot refused") && stdout.contains("CRC"),
        "{stdout}"
    );
}

#[test]
fn fit_names_the_cores_that_host_a_deployment_and_exits_1_when_none_does() {
    let o = firmware_sim(&[
        "fit",
        "--policy",
        POLICY,
        "--scenario",
        "pendulum",
        "--json",
    ]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let rows: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), 6);
    for r in rows {
        assert_eq!(r["fits"], true, "{r}");
        assert_eq!(r["measured_for_plant"], true, "{r}");
        assert!(r["tick_us"].as_f64().unwrap() < r["budget_us"].as_f64().unwrap());
        assert!(r["flash_bytes"].as_u64().unwrap() <= r["board_flash_bytes"].as_u64().unwrap());
    }
    // The micro:bit's 16 KiB of RAM and 256 KiB of flash, from its memory map.
    assert_eq!(rows[0]["board_ram_bytes"], 16 * 1024);
    assert_eq!(rows[0]["board_flash_bytes"], 256 * 1024);

    // At 10 kHz the tick's 50 us budget is shorter than the pendulum's tick on any core.
    let dir = tempfile::tempdir().unwrap();
    let fast = dir.path().join("fast.toml");
    let text = firmware_sim::scenario::BUILT_IN[0]
        .1
        .replace("control_period_s = 0.05", "control_period_s = 0.0001")
        .replace("plant_dt_s = 0.001", "plant_dt_s = 0.0001");
    std::fs::write(&fast, text).unwrap();
    let o = firmware_sim(&[
        "fit",
        "--policy",
        POLICY,
        "--scenario",
        fast.to_str().unwrap(),
    ]);
    assert_eq!(
        o.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let table = String::from_utf8_lossy(&o.stdout);
    assert!(
        table.contains("0 of 6 cores host this pendulum deployment"),
        "{table}"
    );
    assert_eq!(table.matches("does not fit").count(), 6, "{table}");
}

#[test]
fn fit_takes_a_core_measured_in_the_loop_over_its_model() {
    let dir = tempfile::tempdir().unwrap();
    let fit = |extra: &[&str]| {
        let mut args = vec!["fit", "--policy", POLICY, "--scenario", "pendulum"];
        args.extend_from_slice(extra);
        firmware_sim(&args)
    };
    // A run in the loop on the M4F whose worst tick was 5 million instructions (30 ms at
    // 168 MHz, beyond the 25 ms budget): that core no longer fits, the others still do.
    let report = dir.path().join("report.json");
    let slow = r#"{"plant": "pendulum", "tick_instructions": 5000000.0, "tick_instructions_from": "qemu:netduinoplus2"}"#;
    std::fs::write(&report, slow).unwrap();
    let o = fit(&["--measured", report.to_str().unwrap()]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let table = String::from_utf8_lossy(&o.stdout);
    let m4f = table.lines().find(|l| l.starts_with("Cortex-M4F")).unwrap();
    assert!(
        m4f.contains("5000000")
            && m4f.contains("does not fit (tick measured on qemu:netduinoplus2)"),
        "{table}"
    );
    assert!(
        table.contains("5 of 6 cores host this pendulum deployment\n"),
        "{table}"
    );
    // A modelled run, or another plant's, is not a measurement of this deployment: exit 2.
    for (text, why) in [
        (
            r#"{"plant": "pendulum", "tick_instructions": 1.0, "tick_instructions_from": "model:netduinoplus2"}"#,
            "not measured in the loop",
        ),
        (
            r#"{"plant": "cartpole-swingup", "tick_instructions": 1.0, "tick_instructions_from": "qemu:netduinoplus2"}"#,
            "a run of cartpole-swingup",
        ),
        ("not json", "measured report"),
    ] {
        std::fs::write(&report, text).unwrap();
        let o = fit(&["--measured", report.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(2));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(why) && err.lines().count() == 1, "{err}");
    }
}

#[test]
fn a_scenario_whose_deployment_the_firmware_would_refuse_is_refused_first() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("zero-steps.toml");
    let text =
        firmware_sim::scenario::BUILT_IN[0].1.to_string() + "\n[estimator]\nprediction_steps = 0\n";
    std::fs::write(&path, text).unwrap();
    let o = firmware_sim(&[
        "bundle",
        "--scenario",
        path.to_str().unwrap(),
        "--out",
        dir.path().join("c").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("deployment") && err.contains("prediction steps out of range"),
        "{err}"
    );
}

#[test]
fn a_baseline_fails_the_run_when_a_figure_grows_beyond_the_tolerance() {
    let dir = tempfile::tempdir().unwrap();
    let (old, new) = (dir.path().join("old"), dir.path().join("new"));
    let run = |report: &std::path::Path, extra: &[&str]| {
        let mut args = vec![
            "run",
            "--policy",
            POLICY,
            "--scenario",
            "pendulum",
            "--episodes",
            "2",
            "--filter",
            "embedded",
            "--report",
        ];
        args.push(report.to_str().unwrap());
        args.extend_from_slice(extra);
        firmware_sim(&args)
    };
    assert_eq!(run(&old, &[]).status.code(), Some(0));
    // The baseline's tick was 5% cheaper than this build's.
    let path = old.join("report.json");
    let mut report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
    let tick = report["tick_instructions"].as_f64().unwrap();
    assert!(tick > 1000.0, "{tick}");
    report["tick_instructions"] = (tick / 1.05).into();
    std::fs::write(&path, serde_json::to_vec(&report).unwrap()).unwrap();

    let junit = dir.path().join("checks.xml");
    let baseline = path.to_str().unwrap();
    let o = run(
        &new,
        &[
            "--baseline",
            baseline,
            "--tolerance",
            "2",
            "--junit",
            junit.to_str().unwrap(),
        ],
    );
    assert_eq!(o.status.code(), Some(1));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("FAILED: instructions per tick") && out.contains("+5.0%"),
        "{out}"
    );
    let xml = std::fs::read_to_string(&junit).unwrap();
    assert!(
        xml.contains("failures=\"1\"") && xml.contains("beyond the 2% tolerance"),
        "{xml}"
    );
    assert!(
        xml.contains("<testcase name=\"flash bytes within 2% of the baseline\"/>"),
        "{xml}"
    );

    // Within a wider tolerance it passes.
    let o = run(&new, &["--baseline", baseline, "--tolerance", "10"]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );

    // A baseline timed on another core is bad input, not a pass.
    report["tick_instructions_from"] = "model:microbit".into();
    std::fs::write(&path, serde_json::to_vec(&report).unwrap()).unwrap();
    let o = run(&new, &["--baseline", baseline]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("model:microbit") && err.lines().count() == 1,
        "{err}"
    );
}

#[test]
fn bundle_writes_the_config_as_a_c_array_beside_it() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("pendulum.config");
    let o = firmware_sim(&[
        "bundle",
        "--scenario",
        "pendulum",
        "--out",
        out.to_str().unwrap(),
        "--c-array",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let config = std::fs::read(&out).unwrap();
    let [h, c] = artifacts::c_array::paths(&out);
    let header = std::fs::read_to_string(&h).unwrap();
    let source = std::fs::read_to_string(&c).unwrap();
    assert!(
        header.contains(&format!("#define PENDULUM_CONFIG_LEN {}u", config.len()))
            && header.contains("extern const uint8_t pendulum_config[PENDULUM_CONFIG_LEN];"),
        "{header}"
    );
    let listed: Vec<u8> = source
        .split(|ch: char| !ch.is_ascii_alphanumeric())
        .filter_map(|t| t.strip_prefix("0x"))
        .map(|t| u8::from_str_radix(t, 16).unwrap())
        .collect();
    assert_eq!(listed, config, "the array holds the config's bytes");
}

#[test]
fn mismatch_sweeps_the_true_plant_and_groups_the_policies_by_label() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("mm");
    let tiny = "../tests/fixtures/policies/pendulum-td3-tiny-int8.policy";
    let o = firmware_sim(&[
        "mismatch",
        "--scenario",
        "pendulum",
        "--parameter",
        "m",
        "--factors",
        "0.7,1,1.3",
        "--policy",
        &format!("a={POLICY}"),
        "--policy",
        &format!("a={tiny}"),
        "--policy",
        &format!("b={POLICY}"),
        "--episodes",
        "4",
        "--out",
        out.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let rows: Vec<serde_json::Value> =
        serde_json::from_slice(&std::fs::read(out.join("mismatch.json")).unwrap()).unwrap();
    assert_eq!(rows.len(), 6, "two groups at three factors");
    assert_eq!(rows[0]["label"], "a");
    assert_eq!(rows[0]["policies"], 2);
    assert_eq!(rows[3]["policies"], 1);
    let ret = |i: usize| rows[i]["return_mean"].as_f64().unwrap();
    // The same policy in both groups: group b's rows are its own; group a averages two.
    assert_ne!(ret(3), ret(4), "the factor changes the world");
    assert!(
        stdout.contains("vs factor 1") && stdout.contains("b (1)"),
        "{stdout}"
    );
    assert!(out.join("mismatch.png").exists());

    for (args, needle) in [
        (vec!["--parameter", "mass"], "not a parameter of pendulum"),
        (
            vec!["--parameter", "m", "--factors", "0"],
            "0 < low <= high",
        ),
    ] {
        let mut all = vec![
            "mismatch",
            "--scenario",
            "pendulum",
            "--policy",
            POLICY,
            "--out",
            out.to_str().unwrap(),
        ];
        all.extend(args);
        let o = firmware_sim(&all);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(err.contains(needle) && err.lines().count() == 1, "{err}");
    }
}
