//! Sets `cfg(arm_dsp)` when the build's core has the Arm DSP extension (SXTB16, SMLAD), for
//! the int8 kernel in `src/kernel/dsp.rs`. On stable Rust `cfg(target_feature = "dsp")` is
//! never set on Arm (the Arm target features are unstable, `arm_target_feature`), so this
//! decides from the same facts LLVM does: the target triple, `-C target-cpu` and
//! `-C target-feature`.

/// Armv8-M Mainline cores that include the DSP extension (Arm's TRMs for each).
const V8M_DSP_CPUS: [&str; 4] = ["cortex-m33", "cortex-m35p", "cortex-m55", "cortex-m85"];

fn main() {
    println!("cargo::rustc-check-cfg=cfg(arm_dsp)");
    println!("cargo::rerun-if-env-changed=CARGO_ENCODED_RUSTFLAGS");
    let target = std::env::var("TARGET").unwrap_or_default();
    let flags = std::env::var("CARGO_ENCODED_RUSTFLAGS").unwrap_or_default();
    let flags: Vec<&str> = flags.split('\x1f').collect();
    // `-Ctarget-cpu=X` or `-C target-cpu=X` (two arguments).
    let value_of = |key: &str| -> Vec<String> {
        let mut out = Vec::new();
        for (i, f) in flags.iter().enumerate() {
            let f = f.strip_prefix("-C").unwrap_or(f);
            let f = if f.is_empty() {
                flags.get(i + 1).copied().unwrap_or("")
            } else {
                f
            };
            if let Some(v) = f.strip_prefix(key).and_then(|r| r.strip_prefix('=')) {
                out.push(v.to_string());
            }
        }
        out
    };
    let cpu = value_of("target-cpu").pop().unwrap_or_default();
    let features = value_of("target-feature").join(",");
    let by_core = target.starts_with("thumbv7em")
        || (target.starts_with("thumbv8m.main") || target.starts_with("thumbv8.1m.main"))
            && V8M_DSP_CPUS.contains(&cpu.as_str());
    let dsp = target.starts_with("thumb")
        && !features.split(',').any(|f| f == "-dsp")
        && (by_core || features.split(',').any(|f| f == "+dsp"));
    if dsp {
        println!("cargo::rustc-cfg=arm_dsp");
    }
}
