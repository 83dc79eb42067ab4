//! Marks the QEMU tests ignored, with the reason shown in the test counts, when
//! `qemu-system-arm` is missing on a developer's machine, and the Gymnasium tests when its
//! Python environment is (`GYM_PYTHON`, else `.venv/bin/python` at the repository's root,
//! with `gymnasium` and `mujoco` importable). Under `CI=true` they are never ignored: they
//! run, and fail on the missing tool.

fn main() {
    println!("cargo::rustc-check-cfg=cfg(no_qemu)");
    println!("cargo::rustc-check-cfg=cfg(no_gym)");
    println!("cargo::rerun-if-env-changed=CI");
    println!("cargo::rerun-if-env-changed=PATH");
    println!("cargo::rerun-if-env-changed=GYM_PYTHON");
    let ci = std::env::var("CI").is_ok_and(|v| v == "true");
    let python = std::env::var("GYM_PYTHON").unwrap_or_else(|_| {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        root.join(".venv/bin/python").display().to_string()
    });
    println!("cargo::rerun-if-changed={python}");
    let gym = std::process::Command::new(&python)
        .args(["-c", "import gymnasium, mujoco"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !gym && !ci {
        println!("cargo::rustc-cfg=no_gym");
    }
    let qemu = std::process::Command::new("qemu-system-arm")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !qemu && !ci {
        println!("cargo::rustc-cfg=no_qemu");
    }
}
