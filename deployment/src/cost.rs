//! The cost model of a control tick on a core: operation counts from the policy's
//! architecture, times the core's measured coefficients (`firmware/timing.toml`: instructions
//! counted under QEMU's `-icount` by the firmware, at one per cycle, without flash wait states
//! or pipeline effects), plus the rest of the tick measured per plant.
//!
//! ```
//! use deployment::cost::{OpCount, TimingModel};
//! let mut m = TimingModel { per_mac: 1.86, per_output: 20.0, per_inference: 700.0,
//!     per_filter_call: 1440.0, per_tick: Default::default() };
//! m.per_tick.insert("pendulum".try_into().unwrap(), 1800.0).unwrap();
//! let ops = OpCount { macs: 4352, outputs: 129, layers: 3, inputs: 3, tanh: 1 };
//! let c = m.tick(ops, true, "pendulum");
//! assert!(c.io_measured && c.tick_cycles == c.policy_cycles + 1440.0 + 1800.0);
//! // A plant measured on no core is costed with the pendulum's figure, and says so.
//! assert!(!m.tick(ops, true, "dc-motor").io_measured);
//! ```

use policy_core::format::{Activation, Header};
use serde::{Deserialize, Serialize};

use crate::MAX_PLANT_NAME;

/// The most plants one core's timing model holds a rest-of-tick figure for.
pub const MAX_MEASURED_PLANTS: usize = 8;

/// The plant whose rest-of-tick figure costs a plant measured on no core.
pub const FALLBACK_PLANT: &str = "pendulum";

/// A figure per plant, by plant name.
pub type PerPlant = heapless::LinearMap<heapless::String<MAX_PLANT_NAME>, f64, MAX_MEASURED_PLANTS>;

/// Operations of one int8 inference, counted from the architecture.
///
/// ```
/// use policy_core::format::{Activation, Header, LayerShape};
/// let mut h = Header { obs_dim: 3, act_dim: 1, ..Header::default() };
/// for (i, o, a) in [(3, 64, Activation::Relu), (64, 64, Activation::Relu), (64, 1, Activation::Tanh)] {
///     h.layers.push(LayerShape { inputs: i, outputs: o, activation: a }).unwrap();
/// }
/// let ops = deployment::cost::OpCount::of(&h);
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
    /// tanh evaluations: one per action component and per output of a layer-normalised
    /// layer (`Activation::LayerNormTanh`).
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
            tanh: u64::from(header.act_dim)
                + header
                    .layers
                    .iter()
                    .filter(|l| l.activation == Activation::LayerNormTanh)
                    .map(|l| u64::from(l.outputs))
                    .sum::<u64>(),
        }
    }
}

/// A core's measured cost model (one table of `firmware/timing.toml`).
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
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
    /// limits) for each plant's deployment, by plant name: measured per plant, since each
    /// plant's model costs differently.
    pub per_tick: PerPlant,
}

/// One tick's modelled instructions on a core, by part.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct TickCycles {
    /// Policy inference, cycles (= instructions).
    pub policy_cycles: f64,
    /// Safety filter, cycles.
    pub filter_cycles: f64,
    /// The rest of the tick (sample checks, estimator, actuator limits), cycles.
    pub io_cycles: f64,
    /// Whether `io_cycles` was measured for this plant on the core; else it is the
    /// [`FALLBACK_PLANT`]'s, and a run in the loop gives the real figure.
    pub io_measured: bool,
    /// The whole tick, cycles.
    pub tick_cycles: f64,
}

impl TickCycles {
    /// A tick nothing is known of (no model for the core): every figure NaN.
    pub const UNKNOWN: TickCycles = TickCycles {
        policy_cycles: f64::NAN,
        filter_cycles: f64::NAN,
        io_cycles: f64::NAN,
        io_measured: false,
        tick_cycles: f64::NAN,
    };
}

impl TimingModel {
    /// The rest of a tick for `plant`, and whether it was measured for that plant (else it is
    /// the [`FALLBACK_PLANT`]'s; NaN if neither is measured).
    pub fn rest_of_tick(&self, plant: &str) -> (f64, bool) {
        let find = |name: &str| {
            self.per_tick
                .iter()
                .find(|(k, _)| k.as_str() == name)
                .map(|(_, c)| *c)
        };
        match find(plant) {
            Some(c) => (c, true),
            None => (find(FALLBACK_PLANT).unwrap_or(f64::NAN), false),
        }
    }

    /// One inference of a policy with these operations, cycles.
    pub fn inference(&self, ops: OpCount) -> f64 {
        ops.macs as f64 * self.per_mac + ops.outputs as f64 * self.per_output + self.per_inference
    }

    /// A tick of `plant`'s control task that runs the policy and, with `filter`, the safety
    /// filter.
    pub fn tick(&self, ops: OpCount, filter: bool, plant: &str) -> TickCycles {
        let policy_cycles = self.inference(ops);
        let filter_cycles = if filter { self.per_filter_call } else { 0.0 };
        let (io_cycles, io_measured) = self.rest_of_tick(plant);
        TickCycles {
            policy_cycles,
            filter_cycles,
            io_cycles,
            io_measured,
            tick_cycles: policy_cycles + filter_cycles + io_cycles,
        }
    }
}
