//! Puts `memory.x` where the linker finds it, and copies the files to embed:
//! `FIRMWARE_POLICY`, `FIRMWARE_CONFIG` (a deployment config from `firmware-sim bundle`) and
//! `FIRMWARE_GOLDEN` (paths), by default the repository's 64-64 pendulum fixtures.

use std::path::PathBuf;

fn main() {
    let out = PathBuf::from(std::env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    std::fs::copy("memory.x", out.join("memory.x")).expect("memory.x");
    println!("cargo:rustc-link-search={}", out.display());
    // cortex-m-rt's linker script (here rather than in rustflags, so that a build can pass
    // its own RUSTFLAGS, as the firmware test does).
    println!("cargo:rustc-link-arg-bins=-Tlink.x");
    println!("cargo:rerun-if-changed=memory.x");
    for (var, default, name) in [
        (
            "FIRMWARE_POLICY",
            "../tests/fixtures/policies/pendulum-td3-tiny-int8.policy",
            "policy.bin",
        ),
        (
            "FIRMWARE_CONFIG",
            "../tests/fixtures/policies/pendulum.config",
            "config.bin",
        ),
        (
            "FIRMWARE_GOLDEN",
            "../tests/fixtures/policies/pendulum-td3-tiny.policy.golden",
            "golden.bin",
        ),
    ] {
        println!("cargo:rerun-if-env-changed={var}");
        let path = std::env::var(var).unwrap_or_else(|_| default.to_string());
        println!("cargo:rerun-if-changed={path}");
        std::fs::copy(&path, out.join(name)).unwrap_or_else(|e| panic!("{var}={path}: {e}"));
    }
}
