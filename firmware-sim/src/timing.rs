//! The policy's cost per control tick: operation counts from its architecture, and the
//! target's measured timing model (`firmware/timing.toml`: instructions counted under QEMU,
//! at one per cycle, without flash wait states or pipeline effects) turned into microseconds
//! at the MCU's clock against the tick's budget.

use deployment::cost::{OpCount, TickCycles};
use serde::Serialize;

use crate::scenario::Mcu;

/// One tick's modelled cost on the MCU.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct TickCost {
    /// The policy's operations.
    pub ops: OpCount,
    /// The target the model is for.
    pub target: &'static str,
    /// The tick's instructions, by part (the target's cost model).
    #[serde(flatten)]
    pub cycles: TickCycles,
    /// The whole tick, microseconds at the MCU's clock.
    pub tick_us: f64,
    /// The tick's budget, microseconds (`budget_fraction` of the control period).
    pub budget_us: f64,
    /// Share of the budget used.
    pub budget_used: f64,
}

impl TickCost {
    /// The cost of a tick that runs the policy and, with `filter`, the safety filter.
    ///
    /// ```
    /// use firmware_sim::{scenario::Scenario, timing::TickCost};
    /// use deployment::cost::OpCount;
    /// let s = Scenario::load("pendulum").unwrap();
    /// let ops = OpCount { macs: 4352, outputs: 129, layers: 3, inputs: 3, tanh: 1 };
    /// let c = TickCost::model(ops, &s.mcu, true, s.control_period_s, "pendulum");
    /// assert!(c.tick_us < c.budget_us && c.cycles.filter_cycles > 0.0 && c.cycles.io_measured);
    /// ```
    pub fn model(ops: OpCount, mcu: &Mcu, filter: bool, period_s: f64, plant: &str) -> TickCost {
        let cycles = mcu
            .spec()
            .map_or(TickCycles::UNKNOWN, |(_, m)| m.tick(ops, filter, plant));
        let tick_us = cycles.tick_cycles / mcu.clock() * 1e6;
        let budget_us = period_s * mcu.budget_fraction * 1e6;
        TickCost {
            ops,
            target: mcu.spec().map_or("?", |(t, _)| t.machine),
            cycles,
            tick_us,
            budget_us,
            budget_used: tick_us / budget_us,
        }
    }

    /// Whether the tick misses its deadline.
    pub fn misses(&self) -> bool {
        self.tick_us > self.budget_us
    }
}
