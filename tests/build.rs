//! Marks the QEMU tests ignored, with the reason shown in the test counts, when
//! `qemu-system-arm` is missing on a developer's machine. Under `CI=true` they are never
//! ignored: they run, and fail on the missing tool.

fn main() {
    println!("cargo::rustc-check-cfg=cfg(no_qemu)");
    println!("cargo::rerun-if-env-changed=CI");
    println!("cargo::rerun-if-env-changed=PATH");
    let ci = std::env::var("CI").is_ok_and(|v| v == "true");
    let qemu = std::process::Command::new("qemu-system-arm")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !qemu && !ci {
        println!("cargo::rustc-cfg=no_qemu");
    }
}
