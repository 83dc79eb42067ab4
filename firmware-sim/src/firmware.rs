//! The firmware as firmware-sim runs it: the `controller` crate, the very control task that
//! ships on the MCU, at the MCU's capacities ([`deployment::mcu`]), booted from the policy file
//! and the deployment config built from the scenario. With `--filter cbf-qp`, clarabel solves
//! the same CBF-QP on every tick as the reference that checks the embedded filter's answer.

use controller::{Controller, Status, mcu};
use envs::{AnyEnv, Model};
use policy_core::Policy;

use crate::qp::{QpError, QpFilter, QpSolve};

/// Which safety filter the firmware runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum FilterKind {
    /// No filter: the policy's action, range- and slew-limited, goes to the actuator.
    None,
    /// The embedded closed form, checked on every tick against the CBF-QP solved by clarabel.
    CbfQp,
    /// The embedded closed form only, as on the MCU.
    Embedded,
}

/// Why the firmware refused to start.
#[derive(Debug, thiserror::Error)]
pub enum BootError {
    /// The controller refused the policy file or the deployment config.
    #[error("{0}")]
    Controller(controller::BootError),
    /// clarabel could not be set up.
    #[error("{0}")]
    Qp(QpError),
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
    /// The actuator's reachable range the controller used.
    pub bounds: [f64; 2],
    /// The controller's status word.
    pub status: Status,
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
    /// The embedded filter's rounding margin ([`controller::Tick::margin`]).
    pub margin: f64,
    /// Some channels of the state acted on were predicted, not measured.
    pub predicted: bool,
}

/// The MCU's controller, for the plants of `M`.
pub type McuController<'a, M = AnyEnv> =
    Controller<'a, { mcu::LAYERS }, { mcu::WIDTH }, { mcu::QUEUE }, M>;

/// The control task, with clarabel beside it as the filter's reference.
pub struct Firmware<'a, M: Model = AnyEnv> {
    controller: McuController<'a, M>,
    qp: Option<QpFilter>,
}

impl<'a, M: Model> Firmware<'a, M> {
    /// Boots from the policy file's bytes and the deployment config's, as the MCU does.
    pub fn boot(policy: &'a [u8], config: &[u8], kind: FilterKind) -> Result<Self, BootError> {
        let controller = McuController::boot(policy, config).map_err(BootError::Controller)?;
        let qp = match (kind, &controller.config().filter) {
            (FilterKind::CbfQp, Some(f)) => Some(
                QpFilter::new(
                    f.barriers.len(),
                    controller.config().actuator,
                    f.slack_weight,
                )
                .map_err(BootError::Qp)?,
            ),
            _ => None,
        };
        Ok(Firmware { controller, qp })
    }

    /// The loaded policy.
    pub fn policy(&self) -> &Policy<'a, { mcu::LAYERS }, { mcu::WIDTH }> {
        self.controller.policy()
    }

    /// Power-up state (a new episode).
    pub fn reset(&mut self) {
        self.controller.reset();
    }

    /// One tick: `sample` is the newest sensor sample (`None` if none arrived).
    pub fn tick(&mut self, sample: Option<&[f64]>) -> TickOutput {
        let t = self.controller.tick(sample);
        let s = t.status;
        let fallback = if s.has(Status::NO_ESTIMATE) {
            Some(Fallback::NoEstimate)
        } else if s.has(Status::POLICY_REFUSED) {
            Some(Fallback::Policy)
        } else if s.has(Status::FILTER_FAILED) {
            Some(Fallback::Filter)
        } else {
            None
        };
        // The reference: clarabel on the exact (f64) conditions at the state the embedded
        // filter acted on.
        let model = self.controller.model().control_affine();
        let exact = match (self.controller.filter(), model) {
            (Some(filter), Some(model)) if !t.state.is_empty() => {
                Some(filter.conditions(model, &t.state))
            }
            _ => None,
        };
        let (qp, embedded_diff) = match (self.qp.as_mut(), exact) {
            (Some(qp), Some(Ok(conditions))) => {
                match qp.solve(&conditions, t.policy_action, t.bounds) {
                    Ok(solve) => (Some(solve), Some((solve.filtered.u - t.command).abs())),
                    // The reference failed where the embedded filter did not: report the
                    // largest possible disagreement rather than none.
                    Err(_) => (None, Some(f64::INFINITY)),
                }
            }
            (Some(_), Some(Err(_))) => (None, Some(f64::INFINITY)),
            _ => (None, None),
        };
        TickOutput {
            u_policy: t.policy_action,
            u_command: t.command,
            bounds: t.bounds,
            status: s,
            intervened: s.has(Status::INTERVENED),
            infeasible: s.has(Status::INFEASIBLE),
            fallback,
            qp,
            embedded_diff,
            margin: t.margin,
            predicted: s.has(Status::PREDICTED),
        }
    }
}
