//! Which MCU can host a deployment: for each core of [`crate::targets::TARGETS`], a policy's
//! tick through that core's measured timing model at its board's clock against the
//! scenario's budget, and the firmware's flash and RAM against the board's memory map.
//!
//! The figures are the firmware test's measurements (`firmware/timing.toml`,
//! `firmware/budgets.toml`, `firmware/memory/`): flash is the `firmware` binary built for the
//! plant less its policy file (its golden-vector and kernel checks stay in: an upper bound of
//! a build that ships the control task alone) plus this policy's bytes; RAM is that binary's
//! static data and stack high-water mark. A plant measured on no core is costed with the
//! pendulum's figures, and the row says so.
//!
//! ```
//! use firmware_sim::{fit::fit, scenario::Scenario};
//! let scenario = Scenario::load("pendulum").unwrap().resolve().unwrap();
//! # let policy = policy_core::testing::tiny_policy_bytes();
//! let rows = fit(&scenario, &policy, true).unwrap();
//! assert_eq!(rows.len(), 6);
//! assert!(rows.iter().all(|r| r.fits));
//! ```

use envs::Model;
use policy_core::Policy;
use serde::Serialize;

use crate::scenario::{Mcu, Resolved};
use crate::targets::{FALLBACK_PLANT, TARGETS, TargetSpec};
use crate::timing::{OpCount, TickCost};

/// `firmware/budgets.toml`, as built into this binary.
pub const BUDGETS_TOML: &str = include_str!("../../firmware/budgets.toml");

/// The boards' memory maps (`firmware/memory/<machine>.x`), as built into this binary.
const MEMORY_MAPS: [(&str, &str); 6] = [
    ("microbit", include_str!("../../firmware/memory/microbit.x")),
    (
        "mps2-an385",
        include_str!("../../firmware/memory/mps2-an385.x"),
    ),
    (
        "netduinoplus2",
        include_str!("../../firmware/memory/netduinoplus2.x"),
    ),
    (
        "mps2-an500",
        include_str!("../../firmware/memory/mps2-an500.x"),
    ),
    (
        "mps2-an505",
        include_str!("../../firmware/memory/mps2-an505.x"),
    ),
    (
        "mps3-an547",
        include_str!("../../firmware/memory/mps3-an547.x"),
    ),
];

/// One core's verdict.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Fit {
    /// QEMU machine.
    pub machine: &'static str,
    /// The core.
    pub core: &'static str,
    /// Board clock, Hz.
    pub clock_hz: u32,
    /// Modelled instructions of the worst tick.
    pub tick_instructions: f64,
    /// That tick at the clock, microseconds.
    pub tick_us: f64,
    /// The tick's budget, microseconds.
    pub budget_us: f64,
    /// Flash the firmware needs, bytes.
    pub flash_bytes: u64,
    /// The board's flash, bytes.
    pub board_flash_bytes: u64,
    /// RAM the firmware needs, bytes.
    pub ram_bytes: u64,
    /// The board's RAM, bytes.
    pub board_ram_bytes: u64,
    /// Whether the figures were measured for this plant (else the pendulum's stand in).
    pub measured_for_plant: bool,
    /// Whether the tick meets its deadline and the firmware fits the memory.
    pub fits: bool,
}

/// Why no verdict could be given.
#[derive(Debug, thiserror::Error)]
pub enum FitError {
    /// The policy file was refused as the MCU would refuse it.
    #[error("policy file rejected: {0}")]
    Policy(policy_core::LoadError),
    /// A core has no measured figures (a firmware file is missing an entry).
    #[error("no measured {what} for {machine} in firmware/{file}")]
    Unmeasured {
        /// The machine.
        machine: &'static str,
        /// The figure.
        what: String,
        /// The file.
        file: &'static str,
    },
}

/// A board's flash and RAM lengths from its linker script's `MEMORY` block.
///
/// ```
/// let m0 = firmware_sim::targets::find("microbit").unwrap();
/// assert_eq!(firmware_sim::fit::memory(m0), Some((256 * 1024, 16 * 1024)));
/// ```
pub fn memory(target: &TargetSpec) -> Option<(u64, u64)> {
    let (_, map) = MEMORY_MAPS.iter().find(|(m, _)| *m == target.machine)?;
    let length = |region: &str| -> Option<u64> {
        let line = map.lines().find(|l| l.trim_start().starts_with(region))?;
        let value = line
            .split("LENGTH")
            .nth(1)?
            .trim_start_matches([' ', '='])
            .trim();
        let (digits, unit) = value.split_at(value.find(|c: char| !c.is_ascii_digit())?);
        let n: u64 = digits.parse().ok()?;
        Some(match unit.trim() {
            "K" => n * 1024,
            "M" => n * 1024 * 1024,
            _ => n,
        })
    };
    Some((length("FLASH")?, length("RAM")?))
}

/// A measured figure of `firmware/budgets.toml` (parsed) for a core and plant
/// (`<plant>_<key>` for a plant other than the pendulum), and whether it is that plant's.
fn budget(budgets: &toml::Table, machine: &str, plant: &str, key: &str) -> Option<(u64, bool)> {
    let core = budgets.get(machine)?;
    let prefix = plant.split('-').next().unwrap_or(plant);
    let own = if plant == FALLBACK_PLANT {
        core.get(key)
    } else {
        core.get(format!("{prefix}_{key}"))
    };
    match own.and_then(toml::Value::as_integer) {
        Some(v) => Some((v as u64, true)),
        None => core
            .get(key)
            .and_then(toml::Value::as_integer)
            .map(|v| (v as u64, false)),
    }
}

/// The firmware's flash and RAM on a core for a policy file of a plant.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Footprint {
    /// Flash, bytes: the measured build for the plant less its policy, plus this one.
    pub flash_bytes: u64,
    /// RAM, bytes: that build's static data and stack.
    pub ram_bytes: u64,
    /// Whether both were measured for this plant (else the pendulum's stand in).
    pub measured_for_plant: bool,
}

/// The [`Footprint`] of a `policy_bytes`-byte policy file of `plant` on `t`.
///
/// ```
/// let m4f = firmware_sim::targets::find("netduinoplus2").unwrap();
/// let f = firmware_sim::fit::footprint(m4f, "pendulum", 5_784).unwrap();
/// assert!(f.measured_for_plant && f.flash_bytes > 5_784 && f.ram_bytes < 128 * 1024);
/// ```
pub fn footprint(
    t: &'static TargetSpec,
    plant: &str,
    policy_bytes: u64,
) -> Result<Footprint, FitError> {
    let unmeasured = |what: &str| FitError::Unmeasured {
        machine: t.machine,
        what: what.to_string(),
        file: "budgets.toml",
    };
    let budgets: toml::Table =
        toml::from_str(BUDGETS_TOML).map_err(|_| unmeasured("figures (unreadable)"))?;
    let (task_flash, flash_measured) = budget(&budgets, t.machine, plant, "task_flash_bytes")
        .ok_or_else(|| unmeasured("task_flash_bytes"))?;
    let (ram, ram_measured) =
        budget(&budgets, t.machine, plant, "ram_bytes").ok_or_else(|| unmeasured("ram_bytes"))?;
    Ok(Footprint {
        flash_bytes: task_flash + policy_bytes,
        ram_bytes: ram,
        measured_for_plant: flash_measured && ram_measured,
    })
}

/// Every core's verdict for the policy file in the scenario's deployment (`filtered`: with
/// its safety filter), smallest core first.
pub fn fit<M: Model>(
    scenario: &Resolved<M>,
    policy: &[u8],
    filtered: bool,
) -> Result<Vec<Fit>, FitError> {
    let loaded = Policy::<{ controller::mcu::LAYERS }, { controller::mcu::WIDTH }>::load(policy)
        .map_err(FitError::Policy)?;
    let ops = OpCount::of(loaded.header());
    TARGETS
        .iter()
        .map(|t| fit_on(t, scenario, ops, policy.len() as u64, filtered))
        .collect()
}

/// One core's verdict, as [`fit`] gives it.
fn fit_on<M: Model>(
    t: &'static TargetSpec,
    scenario: &Resolved<M>,
    ops: OpCount,
    policy_bytes: u64,
    filtered: bool,
) -> Result<Fit, FitError> {
    let sc = &scenario.scenario;
    let plant = scenario.env.spec().name;
    let filtered = filtered && !scenario.barriers().is_empty();
    let unmeasured = |what: &str, file| FitError::Unmeasured {
        machine: t.machine,
        what: what.to_string(),
        file,
    };
    let mcu = Mcu {
        target: t.machine.to_string(),
        clock_hz: None,
        budget_fraction: sc.mcu.budget_fraction,
    };
    let cost = TickCost::model(ops, &mcu, filtered, sc.control_period_s, plant);
    if !cost.tick_cycles.is_finite() {
        return Err(unmeasured("timing model", "timing.toml"));
    }
    let memory_use = footprint(t, plant, policy_bytes)?;
    let (flash, ram) = (memory_use.flash_bytes, memory_use.ram_bytes);
    let (board_flash, board_ram) = memory(t).ok_or_else(|| unmeasured("memory map", "memory/"))?;
    Ok(Fit {
        machine: t.machine,
        core: t.core,
        clock_hz: t.clock_hz,
        tick_instructions: cost.tick_cycles,
        tick_us: cost.tick_us,
        budget_us: cost.budget_us,
        flash_bytes: flash,
        board_flash_bytes: board_flash,
        ram_bytes: ram,
        board_ram_bytes: board_ram,
        measured_for_plant: cost.io_measured && memory_use.measured_for_plant,
        fits: !cost.misses() && flash <= board_flash && ram <= board_ram,
    })
}
