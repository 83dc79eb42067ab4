//! The firmware's control task, as it would run on the MCU: it owns the policy (loaded from
//! the file's bytes at boot), turns each sensor sample into an observation, runs `policy-core`,
//! applies the safety filter and commands the actuator. It sees only what the MCU would:
//! samples, never the true state.

use envs::{AnyEnv, Env, EnvId};
use policy_core::{LoadError, Policy, Scratch};
use safety_filter::{Barrier, BarrierFilter, FilterError, LinearBarrier};

use crate::estimator::{Source, StateEstimator};
use crate::qp::{QpError, QpFilter, QpSolve};
use crate::scenario::Resolved;

/// Layer capacity of the simulated firmware's policy.
pub const LAYERS: usize = 8;
/// Width capacity of the simulated firmware's policy (the scratch is `2 * WIDTH` bytes).
pub const WIDTH: usize = 1024;

/// Which safety filter the firmware runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum FilterKind {
    /// No filter: the policy's action goes to the actuator.
    None,
    /// The CBF-QP solved by clarabel (the embedded closed form runs beside it for comparison).
    CbfQp,
    /// The closed-form filter of `safety-filter`, as on the MCU.
    Embedded,
}

/// Why the firmware refused to start.
#[derive(Debug, thiserror::Error)]
pub enum BootError {
    /// The policy file failed its checks (magic, version, capacity, CRC, ...).
    #[error("policy file rejected: {0}")]
    Policy(LoadError),
    /// The policy was trained on another plant.
    #[error("policy was trained on `{policy}`, the scenario's plant is `{plant}`")]
    WrongPlant {
        /// The policy's environment.
        policy: String,
        /// The scenario's plant.
        plant: &'static str,
    },
    /// The filter could not be built from the scenario's bounds.
    #[error("safety filter: {0}")]
    Filter(FilterError),
    /// clarabel could not be set up.
    #[error("{0}")]
    Qp(QpError),
    /// The plant has no control-affine model, or more than one input, which the filter needs.
    #[error("plant `{0}` has no one-input control-affine model for the safety filter")]
    NoModel(&'static str),
}

/// Why a tick fell back to the safe action.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Fallback {
    /// No usable state estimate: no valid sample yet, or channels predicted for too long.
    NoEstimate,
    /// The policy refused the observation.
    Policy,
    /// The filter could not compute a safe action.
    Filter,
}

/// What the firmware did in one tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TickOutput {
    /// The policy's action (NaN if it did not run).
    pub u_policy: f64,
    /// The commanded action.
    pub u_command: f64,
    /// Whether the filter changed the (clipped) policy action.
    pub intervened: bool,
    /// Whether the hard filter problem was infeasible.
    pub infeasible: bool,
    /// The safe action was applied, and why.
    pub fallback: Option<Fallback>,
    /// The clarabel solve, with `--filter cbf-qp`.
    pub qp: Option<QpSolve>,
    /// |clarabel - closed form|, with `--filter cbf-qp`.
    pub embedded_diff: Option<f64>,
    /// Some channels of the state acted on were predicted, not measured.
    pub predicted: bool,
}

/// The control task.
pub struct Firmware<'a> {
    policy: Policy<'a, LAYERS, WIDTH>,
    scratch: Scratch<WIDTH>,
    model: AnyEnv,
    kind: FilterKind,
    filter: Option<BarrierFilter>,
    qp: Option<QpFilter>,
    safe_action: f64,
    estimator: StateEstimator,
    obs: Vec<f32>,
}

/// The filter's barriers for a scenario, on each bound tightened by the margin: two per rate or
/// position bound, one (the energy form) per swing-rate bound.
pub fn barriers(scenario: &Resolved) -> Vec<Barrier> {
    let n = scenario.env.spec().state_dim;
    let margin = scenario.scenario.safety.margin;
    let mut out = Vec::new();
    for b in &scenario.bounds {
        let (lo, hi) = (b.low + margin, b.high - margin);
        match (b.rate, b.swing) {
            (_, Some((angle, gravity_gain))) => out.push(Barrier::SwingRate {
                angle,
                rate: b.index,
                max_rate: hi,
                gravity_gain,
            }),
            (Some(rate), None) => {
                out.push(
                    LinearBarrier::position_upper(b.index, rate, hi, b.position_gain, n).into(),
                );
                out.push(
                    LinearBarrier::position_lower(b.index, rate, lo, b.position_gain, n).into(),
                );
            }
            (None, None) => {
                out.push(LinearBarrier::upper(b.index, hi, n).into());
                out.push(LinearBarrier::lower(b.index, lo, n).into());
            }
        }
    }
    out
}

impl<'a> Firmware<'a> {
    /// Boots: checks the policy file completely and builds the filter.
    pub fn boot(bytes: &'a [u8], scenario: &Resolved, kind: FilterKind) -> Result<Self, BootError> {
        let policy = Policy::<LAYERS, WIDTH>::load(bytes).map_err(BootError::Policy)?;
        let env: EnvId = scenario.env;
        if policy.env() != env.name() {
            return Err(BootError::WrongPlant {
                policy: policy.env().to_string(),
                plant: env.name(),
            });
        }
        let spec = env.spec();
        let model = env.make();
        let (mut filter, mut qp) = (None, None);
        if kind != FilterKind::None {
            if spec.act_dim != 1 || model.control_affine().is_none() {
                return Err(BootError::NoModel(env.name()));
            }
            let bounds = [scenario.actuator_low[0], scenario.actuator_high[0]];
            let bf = BarrierFilter::new(
                &barriers(scenario),
                spec.state_dim,
                scenario.scenario.safety.alpha,
                bounds,
            )
            .and_then(|f| f.with_slack_weight(scenario.scenario.safety.slack_weight))
            .map_err(BootError::Filter)?;
            if kind == FilterKind::CbfQp {
                qp = Some(
                    QpFilter::new(bf.barriers().len(), bounds, bf.slack_weight)
                        .map_err(BootError::Qp)?,
                );
            }
            filter = Some(bf);
        }
        Ok(Firmware {
            policy,
            scratch: Scratch::new(),
            model,
            kind,
            filter,
            qp,
            safe_action: scenario.scenario.safe_action[0],
            estimator: StateEstimator::new(scenario, scenario.scenario.safe_action[0]),
            obs: vec![0.0; spec.obs_dim],
        })
    }

    /// The loaded policy.
    pub fn policy(&self) -> &Policy<'a, LAYERS, WIDTH> {
        &self.policy
    }

    /// Forgets its estimate (a new episode).
    pub fn reset(&mut self) {
        self.estimator.reset(self.safe_action);
    }

    fn fallback(&self, why: Fallback, u_policy: f64, predicted: bool) -> TickOutput {
        TickOutput {
            u_policy,
            u_command: self.safe_action,
            intervened: true,
            infeasible: false,
            fallback: Some(why),
            qp: None,
            embedded_diff: None,
            predicted,
        }
    }

    /// One tick: `sample` is the newest sensor sample (`None` if none arrived), `bounds` the
    /// actuator's reachable range this tick (its limits narrowed by its rate limit).
    pub fn tick(&mut self, sample: Option<&[f64]>, bounds: [f64; 2]) -> TickOutput {
        let out = self.decide(sample, bounds);
        self.estimator.commanded(out.u_command);
        out
    }

    fn decide(&mut self, sample: Option<&[f64]>, bounds: [f64; 2]) -> TickOutput {
        let (source, estimate) = self.estimator.update(sample);
        let predicted = source == Source::Predicted;
        let Some(x) = estimate.map(<[f64]>::to_vec) else {
            return self.fallback(Fallback::NoEstimate, f64::NAN, predicted);
        };
        if self.model.reset_to_state(&x, &mut self.obs).is_err() {
            return self.fallback(Fallback::NoEstimate, f64::NAN, predicted);
        }
        let mut action = [0.0f32];
        if self
            .policy
            .act(&self.obs, &mut self.scratch, &mut action)
            .is_err()
        {
            return self.fallback(Fallback::Policy, f64::NAN, predicted);
        }
        let u_policy = f64::from(action[0]);
        let clipped = u_policy.clamp(bounds[0], bounds[1]);
        let (Some(filter), Some(model)) = (&self.filter, self.model.control_affine()) else {
            return TickOutput {
                u_policy,
                u_command: clipped,
                intervened: false,
                infeasible: false,
                fallback: None,
                qp: None,
                embedded_diff: None,
                predicted,
            };
        };
        let Ok(conditions) = filter.conditions(model, &x) else {
            return self.fallback(Fallback::Filter, u_policy, predicted);
        };
        let embedded = safety_filter::solve(&conditions, u_policy, bounds, filter.slack_weight);
        let (filtered, qp, diff) = match (self.kind, self.qp.as_mut()) {
            (FilterKind::CbfQp, Some(qp)) => match qp.solve(&conditions, u_policy, bounds) {
                Ok(s) => (s.filtered, Some(s), Some((s.filtered.u - embedded.u).abs())),
                Err(_) => return self.fallback(Fallback::Filter, u_policy, predicted),
            },
            _ => (embedded, None, None),
        };
        TickOutput {
            u_policy,
            u_command: filtered.u,
            intervened: filtered.intervened,
            infeasible: !filtered.feasible,
            fallback: None,
            qp,
            embedded_diff: diff,
            predicted,
        }
    }
}
