//! Which MCU can host a deployment: for each core of [`crate::targets::TARGETS`], a policy's
//! tick through that core's measured timing model at its board's clock against the
//! scenario's budget, and the firmware's flash and RAM against the board's memory map.
//!
//! The figures are the firmware test's measurements (`firmware/timing.toml`,
//! `firmware/budgets.toml`, the boards' memory in `deployment::boards`): flash is the `firmware` binary built for the
//! plant less its policy file (its golden-vector and kernel checks stay in: an upper bound of
//! a build that ships the control task alone) plus this policy's bytes; RAM is that binary's
//! static data and stack high-water mark. A plant measured on no core is costed with the
//! pendulum's figures, and the row says so.
//!
//! ```
//! use firmware_sim::{fit::fit, scenario::Scenario};
//! let scenario = Scenario::load("pendulum").unwrap().resolve().unwrap();
//! # let policy = policy_core::testing::tiny_policy_bytes();
//! let rows = fit(&scenario, &policy, true, &[]).unwrap();
//! assert_eq!(rows.len(), 6);
//! assert!(rows.iter().all(|r| r.fits));
//! ```

use envs::Model;
use policy_core::Policy;
use serde::Serialize;

use crate::scenario::{Mcu, Resolved};
use crate::targets::{TARGETS, TargetSpec};
use crate::timing::TickCost;
use deployment::cost::{FALLBACK_PLANT, OpCount};

/// `firmware/budgets.toml`, as built into this binary.
pub const BUDGETS_TOML: &str = include_str!("../../firmware/budgets.toml");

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
    /// Where the tick's instructions come from: `model`, or `qemu:<machine>` when a run in
    /// the loop measured them ([`InTheLoop`]).
    pub tick_from: String,
    /// Whether the tick meets its deadline and the firmware fits the memory.
    pub fits: bool,
}

/// A core's worst tick measured in the loop for the deployment's plant: the figures of a
/// `firmware-sim run --target qemu:<machine>` report, which [`fit`] takes over its model.
///
/// ```
/// use firmware_sim::fit::InTheLoop;
/// let json = r#"{"plant": "dc-motor", "tick_instructions": 77247.0, "tick_instructions_from": "qemu:netduinoplus2"}"#;
/// let m = InTheLoop::parse(json, "dc-motor").unwrap();
/// assert_eq!((m.machine, m.tick_instructions), ("netduinoplus2", 77247.0));
/// assert!(InTheLoop::parse(json, "pendulum").is_err());
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct InTheLoop {
    /// The core it ran on.
    pub machine: &'static str,
    /// Instructions of its worst tick.
    pub tick_instructions: f64,
}

impl InTheLoop {
    /// The measurement in a `report.json`'s text, for a deployment of `plant`.
    pub fn parse(json: &str, plant: &str) -> Result<InTheLoop, FitError> {
        #[derive(serde::Deserialize)]
        struct Figures {
            plant: String,
            tick_instructions: Option<f64>,
            tick_instructions_from: Option<String>,
        }
        let bad = |why: String| FitError::Measured(why);
        let f: Figures = serde_json::from_str(json).map_err(|e| bad(e.to_string()))?;
        if f.plant != plant {
            return Err(bad(format!(
                "it is a run of {}, this deployment's plant is {plant}",
                f.plant
            )));
        }
        let from = f.tick_instructions_from.unwrap_or_default();
        let machine = from
            .strip_prefix("qemu:")
            .and_then(crate::targets::find)
            .ok_or_else(|| bad(format!("its ticks were not measured in the loop ({from})")))?;
        let tick_instructions = f
            .tick_instructions
            .filter(|v| v.is_finite() && *v >= 0.0)
            .ok_or_else(|| bad("it has no instructions per tick".into()))?;
        Ok(InTheLoop {
            machine: machine.machine,
            tick_instructions,
        })
    }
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
    /// A report given as measured in the loop is not one for this deployment.
    #[error("measured report: {0}")]
    Measured(String),
}

/// A measured figure of `firmware/budgets.toml` (parsed) for a core and plant (its table
/// `[<machine>.<plant>]`, else the [`FALLBACK_PLANT`]'s), and whether it is that plant's.
fn budget(budgets: &toml::Table, machine: &str, plant: &str, key: &str) -> Option<(u64, bool)> {
    let core = budgets.get(machine)?;
    let figure = |plant: &str| core.get(plant)?.get(key)?.as_integer().map(|v| v as u64);
    match figure(plant) {
        Some(v) => Some((v, true)),
        None => figure(FALLBACK_PLANT).map(|v| (v, false)),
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
/// its safety filter), smallest core first; a core `measured` in the loop is judged by its
/// measured tick instead of its model.
pub fn fit<M: Model>(
    scenario: &Resolved<M>,
    policy: &[u8],
    filtered: bool,
    measured: &[InTheLoop],
) -> Result<Vec<Fit>, FitError> {
    let loaded = Policy::<{ deployment::mcu::LAYERS }, { deployment::mcu::WIDTH }>::load(policy)
        .map_err(FitError::Policy)?;
    let ops = OpCount::of(loaded.header());
    TARGETS
        .iter()
        .map(|t| {
            let measured = measured.iter().find(|m| m.machine == t.machine);
            fit_on(t, scenario, ops, policy.len() as u64, filtered, measured)
        })
        .collect()
}

/// One core's verdict, as [`fit`] gives it.
fn fit_on<M: Model>(
    t: &'static TargetSpec,
    scenario: &Resolved<M>,
    ops: OpCount,
    policy_bytes: u64,
    filtered: bool,
    measured: Option<&InTheLoop>,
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
    if !cost.cycles.tick_cycles.is_finite() {
        return Err(unmeasured("timing model", "timing.toml"));
    }
    let (tick_instructions, tick_us, tick_measured, tick_from) = match measured {
        Some(m) => (
            m.tick_instructions,
            m.tick_instructions / f64::from(t.clock_hz) * 1e6,
            true,
            format!("qemu:{}", t.machine),
        ),
        None => (
            cost.cycles.tick_cycles,
            cost.tick_us,
            cost.cycles.io_measured,
            "model".to_string(),
        ),
    };
    let memory_use = footprint(t, plant, policy_bytes)?;
    let (flash, ram) = (memory_use.flash_bytes, memory_use.ram_bytes);
    let (board_flash, board_ram) = (u64::from(t.flash.bytes), u64::from(t.ram.bytes));
    Ok(Fit {
        machine: t.machine,
        core: t.core,
        clock_hz: t.clock_hz,
        tick_instructions,
        tick_us,
        budget_us: cost.budget_us,
        flash_bytes: flash,
        board_flash_bytes: board_flash,
        ram_bytes: ram,
        board_ram_bytes: board_ram,
        measured_for_plant: tick_measured && memory_use.measured_for_plant,
        tick_from,
        fits: tick_us <= cost.budget_us && flash <= board_flash && ram <= board_ram,
    })
}
