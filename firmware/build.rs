//! Writes the board's `memory.x` (from `deployment::boards`) where the linker finds it, and copies
//! the files to embed: `FIRMWARE_POLICY`, `FIRMWARE_CONFIG` (a deployment config from `firmware-sim bundle`) and
//! `FIRMWARE_GOLDEN` (paths), by default the repository's 64-64 pendulum fixtures, and with
//! the `pixels` feature `FIRMWARE_PIXEL_POLICY` and `FIRMWARE_PIXEL_GOLDEN`.
//!
//! The build links the one plant model the deployment config names: it writes `plant.rs`,
//! the `Plant` type the control task is built with (an `envs::Episode` of that plant, or
//! `envs::AnyEnv` for a plant that has no model of its own here).

use std::path::PathBuf;

/// What the `pixels` binary embeds (with the `pixels` feature): an image policy and its
/// golden images, by default the repository's `drq` pendulum fixtures.
const PIXEL_FILES: [(&str, &str, &str); 2] = [
    (
        "FIRMWARE_PIXEL_POLICY",
        "../tests/fixtures/policies/pendulum-drq-int8.policy",
        "pixel-policy.bin",
    ),
    (
        "FIRMWARE_PIXEL_GOLDEN",
        "../tests/fixtures/policies/pendulum-drq-int8.policy.golden",
        "pixel-golden.bin",
    ),
];

/// The built-in plants with a model of their own (`envs::Model` for their `Episode`), by the
/// name a deployment config gives.
const PLANTS: [(&str, &str); 2] = [
    ("pendulum", "envs::Episode<envs::pendulum::Pendulum>"),
    (
        "cartpole-swingup",
        "envs::Episode<envs::cartpole_swingup::CartpoleSwingup>",
    ),
];

/// Writes `plant.rs`: the `Plant` type for the deployment config at `config`.
fn write_plant(config: &std::path::Path, out: &std::path::Path) {
    let bytes = std::fs::read(config).unwrap_or_else(|e| panic!("{}: {e}", config.display()));
    let plant = deployment::plant_of(&bytes)
        .unwrap_or_else(|e| panic!("FIRMWARE_CONFIG={}: {e}", config.display()));
    let ty = PLANTS
        .iter()
        .find(|(name, _)| *name == plant.as_str())
        .map_or("envs::AnyEnv", |(_, ty)| ty);
    let text = format!(
        "/// The plant the deployment config names (`{plant}`): the one model this build links.\npub type Plant = {ty};\n"
    );
    std::fs::write(out.join("plant.rs"), text).unwrap_or_else(|e| panic!("plant.rs: {e}"));
}

fn main() {
    let out = PathBuf::from(std::env::var_os("OUT_DIR").expect("cargo sets OUT_DIR"));
    // The board's memory map, for the one board feature enabled (cargo passes features as
    // CARGO_FEATURE_<NAME>, upper case with `-` as `_`).
    let boards: Vec<&deployment::boards::Board> = std::env::vars()
        .filter_map(|(k, _)| k.strip_prefix("CARGO_FEATURE_").map(str::to_string))
        .filter_map(|f| deployment::boards::find(&f.to_lowercase().replace('_', "-")))
        .collect();
    let [board] = boards.as_slice() else {
        panic!("enable exactly one board feature, got {boards:?}");
    };
    std::fs::write(out.join("memory.x"), board.memory_x().to_string())
        .unwrap_or_else(|e| panic!("memory.x: {e}"));
    println!("cargo:rustc-link-search={}", out.display());
    // cortex-m-rt's linker script (here rather than in rustflags, so that a build can pass
    // its own RUSTFLAGS, as the firmware test does).
    println!("cargo:rustc-link-arg-bins=-Tlink.x");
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
    ]
    .into_iter()
    .chain(
        std::env::var_os("CARGO_FEATURE_PIXELS")
            .map(|_| PIXEL_FILES)
            .into_iter()
            .flatten(),
    ) {
        println!("cargo:rerun-if-env-changed={var}");
        let path = std::env::var(var).unwrap_or_else(|_| default.to_string());
        println!("cargo:rerun-if-changed={path}");
        std::fs::copy(&path, out.join(name)).unwrap_or_else(|e| panic!("{var}={path}: {e}"));
    }
    write_plant(&out.join("config.bin"), &out);
}
