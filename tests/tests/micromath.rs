//! policy-core's `micromath` feature, whose tanh is checked against libm's documented bound
//! only when the feature is on: its tests run here with the feature, in a build of their own
//! (the workspace's build must keep libm's bit-exact tanh).

use std::path::Path;
use std::process::Command;

#[test]
fn policy_core_tests_pass_with_the_micromath_feature() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let out = Command::new(env!("CARGO"))
        .current_dir(&root)
        .args([
            "test",
            "--release",
            "-p",
            "policy-core",
            "--features",
            "micromath",
            "--test",
            "fast_math",
            "--",
            "--nocapture",
        ])
        // Its own target folder: the outer build's is locked while its tests run.
        .env("CARGO_TARGET_DIR", root.join("target/micromath"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    // The feature was on: the bound, not bit-equality, was checked.
    assert!(
        stdout.contains("micromath tanh within the documented bound"),
        "{stdout}"
    );
}
