//! Stage 2, **calibrate**: rollouts of the deterministic float actor give the states the
//! deployed policy visits, which set the activation ranges and the bias correction.

use crate::agent::Agent;
use crate::environment::{EnvFailure, EnvName};
use crate::eval::evaluate_agent_observing;
use crate::obs_norm::RunningMeanStd;

/// Seeds of the calibration rollouts, apart from training's and evaluation's
/// ([`EVAL_SEED_BASE`]), so the parity report's episodes are never calibrated on.
pub const CALIBRATION_SEED_BASE: u64 = 3_000_000_000;

/// At least `count` observations from whole episodes of the deterministic actor, seeded from
/// [`CALIBRATION_SEED_BASE`], truncated to `count`.
pub fn rollout_states(
    name: &EnvName,
    agent: &mut Agent,
    obs_rms: Option<&RunningMeanStd>,
    count: usize,
) -> Result<Vec<Vec<f32>>, EnvFailure> {
    let mut states: Vec<Vec<f32>> = Vec::with_capacity(count);
    let per_episode = name.spec()?.max_episode_steps.max(1) as usize;
    let episodes = count.div_ceil(per_episode).max(1);
    evaluate_agent_observing(
        name,
        agent,
        obs_rms,
        episodes,
        CALIBRATION_SEED_BASE,
        |obs| states.push(obs.to_vec()),
    )?;
    states.truncate(count);
    Ok(states)
}
