//! With the `gym` feature: lets the binaries find the build's libpython at run time, and
//! records the build interpreter's virtual environment, whose packages the embedded Python
//! then uses (`environment::gym`).

fn main() {
    println!("cargo::rerun-if-env-changed=PYO3_PYTHON");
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
