//! Stage 4, **parity**: the int8 and f32 paths against the trainer's float actor, in action
//! error and in return.

use super::{ExportError, HostPolicy, HostScratch};
use crate::eval::{EvalResult, evaluate};
use serde::Serialize;

/// What `export` measured and wrote.
#[derive(Clone, Debug, Serialize)]
pub struct ParityReport {
    /// The environment.
    pub env: String,
    /// Layer widths, input to output.
    pub widths: Vec<usize>,
    /// Multiply-accumulates per inference.
    pub macs: usize,
    /// File size, bytes.
    pub file_bytes: usize,
    /// Of which int8 weights, int32 biases and requantisation parameters, bytes.
    pub int8_bytes: usize,
    /// The smallest firmware build's policy and scratch types (`policy-core`).
    pub scratch: String,
    /// Held-out states compared.
    pub held_out_states: usize,
    /// Largest |int8 action - float actor action| over the held-out states, action units.
    pub max_abs_error: f64,
    /// Mean of the same.
    pub mean_abs_error: f64,
    /// Largest |f32 path - float actor|, action units (0 when exported without f32).
    pub f32_max_abs_error: f64,
    /// Evaluation of the float actor (the trainer's own network).
    pub float_actor: EvalResult,
    /// Evaluation of policy-core's f32 path (absent without f32 weights).
    pub f32_path: Option<EvalResult>,
    /// Evaluation of policy-core's int8 path, as the firmware runs it.
    pub int8_path: EvalResult,
    /// The int8 path's mean return against the float actor's.
    pub int8_return_change: ReturnChange,
    /// What the figures cannot show, e.g. too few held-out states.
    pub warnings: Vec<String>,
}

/// A change of mean return, relative to the reference's magnitude, so that it reads the right
/// way for negative returns too: `(new - reference) / |reference|`, positive when better.
///
/// ```
/// use trainer::export::ReturnChange;
/// // Pendulum: -418.47 -> -418.06 is an improvement.
/// let c = ReturnChange::of(-418.47, -418.06);
/// assert!(c.relative > 0.0 && c.verdict == "better");
/// assert_eq!(c.to_string(), "0.10% better");
/// let c = ReturnChange::of(-158.96, -158.99);
/// assert_eq!(c.to_string(), "0.02% worse");
/// assert_eq!(ReturnChange::of(-157.8204, -157.8217).to_string(), "8.2e-4% worse");
/// ```
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ReturnChange {
    /// `(new - reference) / |reference|` (0 when both are 0).
    pub relative: f64,
    /// `better`, `worse` or `same`.
    pub verdict: &'static str,
}

impl ReturnChange {
    /// The change from `reference` to `new`.
    pub fn of(reference: f64, new: f64) -> Self {
        let diff = new - reference;
        let relative = if diff == 0.0 {
            0.0
        } else {
            diff / reference.abs()
        };
        let verdict = match diff.partial_cmp(&0.0) {
            Some(std::cmp::Ordering::Greater) => "better",
            Some(std::cmp::Ordering::Less) => "worse",
            _ => "same",
        };
        ReturnChange { relative, verdict }
    }
}

impl std::fmt::Display for ReturnChange {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.verdict {
            "same" => f.write_str("the same"),
            // Two decimals, or two significant digits below 0.01%, so a tiny change still
            // shows its size.
            v => match 100.0 * self.relative.abs() {
                pct if pct >= 0.01 => write!(f, "{pct:.2}% {v}"),
                pct => write!(f, "{pct:.1e}% {v}"),
            },
        }
    }
}

/// Action errors of the int8 path (and of the f32 path, if the file has it) against the
/// float actor's actions, over the same observations.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ActionErrors {
    /// Largest |int8 - float|, action units.
    pub max: f64,
    /// Mean |int8 - float|.
    pub mean: f64,
    /// Largest |f32 path - float| (0 without f32 weights).
    pub f32_max: f64,
}

/// Compares the policy's paths with `float_action` (the float actor, in the environment's
/// units) on every observation.
pub fn action_errors(
    policy: &HostPolicy<'_>,
    observations: &[Vec<f32>],
    with_f32: bool,
    mut float_action: impl FnMut(&[f32], &mut [f32]),
) -> ActionErrors {
    let act_dim = usize::from(policy.header().act_dim);
    let mut scratch = HostScratch::new();
    let (mut float, mut int8, mut f32_path) = (
        vec![0.0f32; act_dim],
        vec![0.0f32; act_dim],
        vec![0.0f32; act_dim],
    );
    let (mut e, mut sum, mut count) = (ActionErrors::default(), 0.0f64, 0usize);
    for obs in observations {
        float_action(obs, &mut float);
        if policy.act(obs, &mut scratch, &mut int8).is_err() {
            continue;
        }
        for (f, q) in float.iter().zip(&int8) {
            let d = f64::from((f - q).abs());
            e.max = e.max.max(d);
            sum += d;
            count += 1;
        }
        if with_f32 && policy.act_f32(obs, &mut scratch, &mut f32_path).is_ok() {
            for (f, q) in float.iter().zip(&f32_path) {
                e.f32_max = e.f32_max.max(f64::from((f - q).abs()));
            }
        }
    }
    e.mean = sum / count.max(1) as f64;
    e
}

/// Evaluates a policy file's int8 path (or f32 path) the way the firmware runs it.
pub fn evaluate_policy(
    policy: &HostPolicy<'_>,
    episodes: usize,
    seed: u64,
    f32_path: bool,
) -> Result<EvalResult, ExportError> {
    let name: crate::environment::EnvName = policy
        .env()
        .parse()
        .map_err(|_| ExportError::UnknownEnv(policy.env().to_string()))?;
    let spec = name.spec()?;
    let mut scratch = HostScratch::new();
    Ok(evaluate(&name, episodes, seed, |obs, act| {
        // The policy writes the environment's units, which go to the plant unchanged.
        let r = if f32_path {
            policy.act_f32(obs, &mut scratch, act)
        } else {
            policy.act(obs, &mut scratch, act)
        };
        if r.is_err() {
            // A refused observation gets the safe action: the middle of the bounds.
            for ((a, lo), hi) in act.iter_mut().zip(spec.action_low).zip(spec.action_high) {
                *a = 0.5 * (lo + hi);
            }
        }
    })?)
}
