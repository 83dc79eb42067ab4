//! The Cortex-M cores the firmware is built for: each a QEMU machine, with the Rust target
//! and CPU its build uses and the `-icount` setting that makes its SysTick count instructions.
//!
//! Under `-icount shift=N` every instruction takes `2^N` ns of virtual time, and SysTick runs
//! at the board's core clock, so a SysTick tick is `clock / 1e9 * 2^N` ticks per instruction.
//! Each shift is the smallest that makes a tick shorter than one instruction (the counts
//! resolve to one instruction), while the 24-bit counter still spans the slowest tick (the
//! Cortex-M0's, about 3 million instructions, against 16 million).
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

/// One core, as a QEMU machine and a firmware build.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TargetSpec {
    /// QEMU machine, and the firmware's board feature of the same name.
    pub machine: &'static str,
    /// The core, as users name it.
    pub core: &'static str,
    /// QEMU's `-cpu`.
    pub qemu_cpu: &'static str,
    /// Rust target triple.
    pub triple: &'static str,
    /// rustc's `-C target-cpu`.
    pub rustc_cpu: &'static str,
    /// `-icount shift`.
    pub icount_shift: u8,
    /// The board's core clock in QEMU (and SysTick's), Hz.
    pub clock_hz: u32,
    /// Whether the core has the DSP extension (SXTB16, SMLAD), which the int8 kernel uses.
    pub dsp: bool,
    /// Its floating-point unit: `none`, `f32` or `f32+f64`.
    pub fpu: &'static str,
}

/// Every target, smallest core first.
pub const TARGETS: [TargetSpec; 6] = [
    TargetSpec {
        machine: "microbit",
        core: "Cortex-M0",
        qemu_cpu: "cortex-m0",
        triple: "thumbv6m-none-eabi",
        rustc_cpu: "cortex-m0",
        icount_shift: 6,
        clock_hz: 16_000_000,
        dsp: false,
        fpu: "none",
    },
    TargetSpec {
        machine: "mps2-an385",
        core: "Cortex-M3",
        qemu_cpu: "cortex-m3",
        triple: "thumbv7m-none-eabi",
        rustc_cpu: "cortex-m3",
        icount_shift: 6,
        clock_hz: 25_000_000,
        dsp: false,
        fpu: "none",
    },
    TargetSpec {
        machine: "netduinoplus2",
        core: "Cortex-M4F",
        qemu_cpu: "cortex-m4",
        triple: "thumbv7em-none-eabihf",
        rustc_cpu: "cortex-m4",
        icount_shift: 3,
        clock_hz: 168_000_000,
        dsp: true,
        fpu: "f32",
    },
    TargetSpec {
        machine: "mps2-an500",
        core: "Cortex-M7",
        qemu_cpu: "cortex-m7",
        triple: "thumbv7em-none-eabihf",
        rustc_cpu: "cortex-m7",
        icount_shift: 6,
        clock_hz: 25_000_000,
        dsp: true,
        fpu: "f32+f64",
    },
    TargetSpec {
        machine: "mps2-an505",
        core: "Cortex-M33",
        qemu_cpu: "cortex-m33",
        triple: "thumbv8m.main-none-eabihf",
        rustc_cpu: "cortex-m33",
        icount_shift: 6,
        clock_hz: 20_000_000,
        dsp: true,
        fpu: "f32",
    },
    TargetSpec {
        machine: "mps3-an547",
        core: "Cortex-M55",
        qemu_cpu: "cortex-m55",
        triple: "thumbv8m.main-none-eabihf",
        rustc_cpu: "cortex-m55",
        icount_shift: 6,
        clock_hz: 32_000_000,
        dsp: true,
        fpu: "f32+f64",
    },
];

impl TargetSpec {
    /// How long `instructions` take at this core's clock, microseconds (one instruction per
    /// cycle: no flash wait states or pipeline effects).
    ///
    /// ```
    /// let m0 = firmware_sim::targets::find("microbit").unwrap();
    /// assert_eq!(m0.tick_us(16_000), 1000.0);
    /// ```
    pub fn tick_us(&self, instructions: u64) -> f64 {
        instructions as f64 / f64::from(self.clock_hz) * 1e6
    }
}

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
        let plant = controller::deployment::plant_of(config).map_err(|e| e.to_string())?;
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
            .arg("--features")
            .arg(match feature {
                Some(f) => format!("{},{f}", self.machine),
                None => self.machine.to_string(),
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

/// A target's measured cost model, from `firmware/timing.toml`: instructions, counted under
/// QEMU, at one per cycle (no flash wait states or pipeline effects).
#[derive(Clone, Debug, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct TimingModel {
    /// The int8 kernel's inner loop, per multiply-accumulate.
    pub per_mac: f64,
    /// Per output neuron beyond its MACs (row overhead, requantisation).
    pub per_output: f64,
    /// The rest of one inference.
    pub per_inference: f64,
    /// One call of the embedded safety filter.
    pub per_filter_call: f64,
    /// The rest of a control tick (sample checks, the estimator's prediction, actuator
    /// limits) for each plant's built-in deployment, by plant name: measured per plant, since
    /// each plant's model costs differently.
    pub per_tick: std::collections::BTreeMap<String, f64>,
}

/// The plant whose rest-of-tick figure costs a plant measured on no core.
pub const FALLBACK_PLANT: &str = "pendulum";

impl TimingModel {
    /// The rest of a tick for `plant`, and whether it was measured for that plant (else it is
    /// the [`FALLBACK_PLANT`]'s).
    ///
    /// ```
    /// let m4f = firmware_sim::targets::find("netduinoplus2").unwrap().timing().unwrap();
    /// assert!(m4f.rest_of_tick("cartpole-swingup").1);
    /// assert!(!m4f.rest_of_tick("dc-motor").1);
    /// ```
    pub fn rest_of_tick(&self, plant: &str) -> (f64, bool) {
        match self.per_tick.get(plant) {
            Some(c) => (*c, true),
            None => (
                self.per_tick
                    .get(FALLBACK_PLANT)
                    .copied()
                    .unwrap_or(f64::NAN),
                false,
            ),
        }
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
