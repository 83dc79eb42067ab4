//! The boards of [`deployment::boards`] as the host drives them: QEMU set up to run a
//! firmware ELF with instruction counting, the firmware built for a board and a deployment,
//! and each core's measured timing model (`firmware/timing.toml`).
//!
//! ```
//! use firmware_sim::targets::{TARGETS, find};
//! let m4f = find("netduinoplus2").unwrap();
//! assert_eq!((m4f.core, m4f.triple), ("Cortex-M4F", "thumbv7em-none-eabihf"));
//! assert_eq!(TARGETS.len(), 6);
//! assert!(find("esp32").is_none());
//! ```

use std::path::Path;
use std::process::Command;

use deployment::boards::{BOARDS, Board};
use deployment::cost::TimingModel;

/// One board, as the host runs and builds for it: its facts are the [`Board`]'s.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TargetSpec(pub &'static Board);

impl std::ops::Deref for TargetSpec {
    type Target = Board;
    fn deref(&self) -> &Board {
        self.0
    }
}

/// Every target, smallest core first: [`BOARDS`].
pub const TARGETS: [TargetSpec; BOARDS.len()] = {
    let mut out = [TargetSpec(&BOARDS[0]); BOARDS.len()];
    let mut i = 0;
    while i < BOARDS.len() {
        out[i] = TargetSpec(&BOARDS[i]);
        i += 1;
    }
    out
};

/// The target with this QEMU machine name.
pub fn find(machine: &str) -> Option<&'static TargetSpec> {
    TARGETS.iter().find(|t| t.machine == machine)
}

/// The machine names, comma-separated (for messages).
///
/// ```
/// assert!(firmware_sim::targets::machine_list().starts_with("microbit, mps2-an385"));
/// ```
pub fn machine_list() -> String {
    TARGETS
        .iter()
        .map(|t| t.machine)
        .collect::<Vec<_>>()
        .join(", ")
}

impl TargetSpec {
    /// `qemu-system-arm` set up to run `elf` on this machine with instruction counting and
    /// semihosting; the caller adds the serial port and the standard streams.
    ///
    /// ```
    /// let t = firmware_sim::targets::find("microbit").unwrap();
    /// let cmd = t.qemu(std::path::Path::new("fw.elf"));
    /// let args: Vec<_> = cmd.get_args().map(|a| a.to_str().unwrap()).collect();
    /// assert!(args.windows(2).any(|w| w == ["-icount", "shift=6,align=off,sleep=off"]));
    /// ```
    pub fn qemu(&self, elf: &Path) -> Command {
        let mut cmd = Command::new("qemu-system-arm");
        cmd.args(["-cpu", self.qemu_cpu, "-machine", self.machine])
            .args(["-nographic", "-monitor", "none"])
            .args(["-semihosting-config", "enable=on,target=native"])
            .arg("-icount")
            .arg(format!("shift={},align=off,sleep=off", self.icount_shift))
            .arg("-kernel")
            .arg(elf);
        cmd
    }

    /// Builds this target's firmware (every binary) with `cargo` in `firmware_dir` for the
    /// repository's pendulum fixtures (the policy, `pendulum.config` and golden vectors
    /// `firmware/build.rs` embeds by default): its board feature, triple and CPU, into
    /// `target/<machine>-pendulum/`. Returns the folder of the ELFs.
    ///
    /// Panic locations embed source paths, so the checkout's path is mapped to a fixed one:
    /// the flash size is the same in every clone.
    pub fn build_firmware(&self, firmware_dir: &Path) -> Result<std::path::PathBuf, String> {
        self.build(firmware_dir, "pendulum", None, None)
    }

    /// [`TargetSpec::build_firmware`] for a deployment config (`firmware-sim bundle`'s bytes)
    /// and, for the `firmware` binary's closed loop, a policy file of its plant (default: the
    /// pendulum fixture's): the firmware embeds them and links the one plant model the config
    /// names, into `target/<machine>-<plant>/`. The processor-in-the-loop binary of that build
    /// runs any bundle for the same plant.
    pub fn build_firmware_for(
        &self,
        firmware_dir: &Path,
        config: &[u8],
        policy: Option<&Path>,
    ) -> Result<std::path::PathBuf, String> {
        let plant = deployment::plant_of(config).map_err(|e| e.to_string())?;
        let folder = firmware_dir.join(self.target_dir(&plant));
        std::fs::create_dir_all(&folder).map_err(|e| format!("{}: {e}", folder.display()))?;
        let path = folder.join("deployment.config");
        artifacts::write_atomic(&path, config).map_err(|e| format!("{}: {e}", path.display()))?;
        let path = path
            .canonicalize()
            .map_err(|e| format!("{}: {e}", path.display()))?;
        let policy = policy
            .map(|p| {
                p.canonicalize()
                    .map_err(|e| format!("{}: {e}", p.display()))
            })
            .transpose()?;
        self.build(firmware_dir, &plant, Some((&path, policy.as_deref())), None)
    }

    /// [`TargetSpec::build_firmware`] with the firmware's cargo feature `feature` too (the
    /// `pixels` binary's), into a target folder of its own, `target/<machine>-<feature>`, so
    /// that neither build invalidates the other; returns the folder of its ELFs
    /// (`target/<machine>-<feature>/<triple>/release`).
    pub fn build_firmware_with(
        &self,
        firmware_dir: &Path,
        feature: &str,
    ) -> Result<std::path::PathBuf, String> {
        self.build(firmware_dir, feature, None, Some(feature))
    }

    fn build(
        &self,
        firmware_dir: &Path,
        folder: &str,
        embed: Option<(&Path, Option<&Path>)>,
        feature: Option<&str>,
    ) -> Result<std::path::PathBuf, String> {
        let dir = firmware_dir
            .canonicalize()
            .map_err(|e| format!("{}: {e}", firmware_dir.display()))?;
        let repo = dir.parent().unwrap_or(&dir);
        let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
        let mut cmd = Command::new(cargo);
        cmd.current_dir(&dir)
            .args(["build", "--release", "--quiet", "--no-default-features"])
            // `firmware/<feature>`: the firmware crate's own features, or those of the
            // `firmware` dependency of a user's firmware crate (`examples/dc-motor/firmware`).
            .arg("--features")
            .arg(match feature {
                Some(f) => format!("firmware/{},firmware/{f}", self.machine),
                None => format!("firmware/{}", self.machine),
            })
            .args(["--target", self.triple])
            .arg("--target-dir")
            .arg(self.target_dir(folder))
            // An outer build's settings are for the host.
            .env_remove("CARGO_TARGET_DIR")
            .env_remove("CARGO_BUILD_TARGET")
            .env_remove("RUSTFLAGS")
            .env_remove("FIRMWARE_CONFIG")
            .env_remove("FIRMWARE_POLICY")
            .env(
                "CARGO_ENCODED_RUSTFLAGS",
                format!(
                    "-Ctarget-cpu={}\x1f--remap-path-prefix={}=/ddpg-mcu",
                    self.rustc_cpu,
                    repo.display()
                ),
            );
        if let Some((config, policy)) = embed {
            cmd.env("FIRMWARE_CONFIG", config);
            if let Some(policy) = policy {
                cmd.env("FIRMWARE_POLICY", policy);
            }
        }
        let status = cmd.status().map_err(|e| format!("cargo: {e}"))?;
        if status.success() {
            Ok(dir.join(self.elf_dir(folder)))
        } else {
            Err(format!("building the {} firmware failed", self.machine))
        }
    }

    /// The folder of this target's firmware ELFs for a plant (or the `pixels` build),
    /// relative to `firmware/`.
    ///
    /// ```
    /// let t = firmware_sim::targets::find("microbit").unwrap();
    /// assert_eq!(t.elf_dir("pendulum"), std::path::Path::new("target/microbit-pendulum/thumbv6m-none-eabi/release"));
    /// ```
    pub fn elf_dir(&self, plant: &str) -> std::path::PathBuf {
        self.target_dir(plant).join(self.triple).join("release")
    }

    /// The cargo target folder of a build, relative to `firmware/`.
    fn target_dir(&self, folder: &str) -> std::path::PathBuf {
        Path::new("target").join(format!("{}-{folder}", self.machine))
    }
}

/// `firmware/timing.toml`, as built into this binary.
pub const TIMING_TOML: &str = include_str!("../../firmware/timing.toml");

impl TargetSpec {
    /// The target's measured timing model (`None` if `firmware/timing.toml` has none).
    ///
    /// ```
    /// let m4f = firmware_sim::targets::find("netduinoplus2").unwrap();
    /// let model = m4f.timing().unwrap();
    /// assert!(model.per_mac > 1.0 && model.per_mac < 3.0);
    /// ```
    pub fn timing(&self) -> Option<TimingModel> {
        let table: std::collections::BTreeMap<String, TimingModel> =
            toml::from_str(TIMING_TOML).ok()?;
        table.get(self.machine).cloned()
    }
}
