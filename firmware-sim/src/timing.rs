//! The policy's cost per control tick: operation counts from its architecture, and the
//! target's measured timing model (`firmware/timing.toml`: instructions counted under QEMU,
//! at one per cycle, without flash wait states or pipeline effects) turned into microseconds
//! at the MCU's clock against the tick's budget.

use policy_core::format::Header;
use serde::Serialize;

use crate::scenario::Mcu;

/// Operations of one int8 inference, counted from the architecture.
///
/// ```
/// use policy_core::format::{Activation, Header, LayerShape};
/// let mut h = Header { obs_dim: 3, act_dim: 1, ..Header::default() };
/// for (i, o, a) in [(3, 64, Activation::Relu), (64, 64, Activation::Relu), (64, 1, Activation::Tanh)] {
///     h.layers.push(LayerShape { inputs: i, outputs: o, activation: a }).unwrap();
/// }
/// let ops = firmware_sim::timing::OpCount::of(&h);
/// assert_eq!((ops.macs, ops.outputs, ops.layers), (4352, 129, 3));
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct OpCount {
    /// int8 multiply-accumulates.
    pub macs: u64,
    /// Output neurons: a bias add and a requantisation (or dequantisation) each.
    pub outputs: u64,
    /// Layers.
    pub layers: u64,
    /// Observation components quantised.
    pub inputs: u64,
    /// tanh evaluations (one per action component).
    pub tanh: u64,
}

impl OpCount {
    /// Counts the operations of a policy with this header.
    pub fn of(header: &Header) -> OpCount {
        OpCount {
            macs: header.layers.iter().map(|l| l.macs() as u64).sum(),
            outputs: header.layers.iter().map(|l| u64::from(l.outputs)).sum(),
            layers: header.layers.len() as u64,
            inputs: u64::from(header.obs_dim),
            tanh: u64::from(header.act_dim),
        }
    }
}

/// One tick's modelled cost on the MCU.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct TickCost {
    /// The policy's operations.
    pub ops: OpCount,
    /// The target the model is for.
    pub target: &'static str,
    /// Policy inference, cycles (= instructions).
    pub policy_cycles: f64,
    /// Safety filter, cycles.
    pub filter_cycles: f64,
    /// The rest of the tick (sample checks, estimator, actuator limits), cycles.
    pub io_cycles: f64,
    /// Whether `io_cycles` was measured for this plant on the target; else it is the
    /// pendulum's (`targets::FALLBACK_PLANT`), and a run in the loop gives the real figure.
    pub io_measured: bool,
    /// The whole tick, cycles.
    pub tick_cycles: f64,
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
    /// use firmware_sim::{scenario::Scenario, timing::{OpCount, TickCost}};
    /// let s = Scenario::load("pendulum").unwrap();
    /// let ops = OpCount { macs: 4352, outputs: 129, layers: 3, inputs: 3, tanh: 1 };
    /// let c = TickCost::model(ops, &s.mcu, true, s.control_period_s, "pendulum");
    /// assert!(c.tick_us < c.budget_us && c.filter_cycles > 0.0 && c.io_measured);
    /// ```
    pub fn model(ops: OpCount, mcu: &Mcu, filter: bool, period_s: f64, plant: &str) -> TickCost {
        let model = mcu.spec().map(|(_, m)| m);
        let model = model.as_ref();
        let nan = f64::NAN;
        let policy_cycles = model.map_or(nan, |m| {
            ops.macs as f64 * m.per_mac + ops.outputs as f64 * m.per_output + m.per_inference
        });
        let filter_cycles = match (filter, model) {
            (false, _) => 0.0,
            (true, m) => m.map_or(nan, |m| m.per_filter_call),
        };
        let (io_cycles, io_measured) = model.map_or((nan, false), |m| m.rest_of_tick(plant));
        let tick_cycles = policy_cycles + filter_cycles + io_cycles;
        let tick_us = tick_cycles / mcu.clock() * 1e6;
        let budget_us = period_s * mcu.budget_fraction * 1e6;
        TickCost {
            ops,
            target: mcu.spec().map_or("?", |(t, _)| t.machine),
            policy_cycles,
            filter_cycles,
            io_cycles,
            io_measured,
            tick_cycles,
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
