//! With the `gym` feature: lets the binaries find the build's libpython at run time, and
//! records the build interpreter's virtual environment, whose packages the embedded Python
//! then uses (`environment::gym`). Marks the Slurm test ignored, with the reason shown in the
//! test counts, when no Slurm cluster answers `sinfo` on a developer's machine; under
//! `CI=true` it is never ignored: it runs, and fails without Slurm.

fn main() {
    println!("cargo::rerun-if-env-changed=PYO3_PYTHON");
    println!("cargo::rustc-check-cfg=cfg(no_slurm)");
    println!("cargo::rerun-if-env-changed=CI");
    println!("cargo::rerun-if-env-changed=SLURM_CONF");
    let ci = std::env::var("CI").is_ok_and(|v| v == "true");
    let slurm = std::process::Command::new("sinfo")
        .arg("-h")
        .output()
        .is_ok_and(|o| o.status.success());
    if !slurm && !ci {
        println!("cargo::rustc-cfg=no_slurm");
    }
    #[cfg(feature = "gym")]
    gym();
}

#[cfg(feature = "gym")]
fn gym() {
    let config = pyo3_build_config::get();
    if let Some(lib_dir) = &config.lib_dir {
        println!("cargo::rustc-link-arg=-Wl,-rpath,{lib_dir}");
    }
    let venv = config
        .executable
        .as_deref()
        .map(std::path::Path::new)
        .and_then(|exe| exe.parent()?.parent())
        .filter(|dir| dir.join("pyvenv.cfg").is_file());
    if let Some(venv) = venv {
        println!("cargo::rustc-env=TRAINER_GYM_VENV={}", venv.display());
    }
}
