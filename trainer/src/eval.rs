//! Evaluating a deterministic policy: whole episodes on seeds kept apart from training's,
//! as Stable-Baselines3's `evaluate_policy` does (10 episodes by default, no noise).

use crate::agent::Agent;
use crate::environment::{EnvFailure, EnvName, TrainEnv};
use crate::obs_norm::RunningMeanStd;
use crate::stats::mean_std;
use envs::Step;
use serde::Serialize;

/// Evaluation episode `i` starts from `reset(seed = EVAL_SEED_BASE + i)` unless a seed is
/// given: far from the small seeds training runs use.
pub const EVAL_SEED_BASE: u64 = 1_000_000_000;

/// Returns of an evaluation.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EvalResult {
    /// Mean episode return.
    pub eval_return_mean: f64,
    /// Population standard deviation of the returns.
    pub eval_return_std: f64,
    /// Episodes run.
    pub episodes: usize,
    /// Each episode's return.
    pub returns: Vec<f64>,
    /// Seed of the first episode.
    pub seed: u64,
}

/// Scales an action from `[-1, 1]` to the environment's bounds.
///
/// ```
/// let mut a = [0.5f32];
/// trainer::eval::scale_action(&mut a, &[-2.0], &[2.0]);
/// assert_eq!(a, [1.0]);
/// ```
pub fn scale_action(action: &mut [f32], low: &[f32], high: &[f32]) {
    for ((a, lo), hi) in action.iter_mut().zip(low).zip(high) {
        *a = lo + (*a + 1.0) * 0.5 * (hi - lo);
    }
}

/// Runs `episodes` episodes with `policy(observation, action)`; the policy writes actions in
/// the environment's own units, and they reach the plant unchanged.
///
/// ```
/// use trainer::eval::evaluate;
/// let r = evaluate(&"pendulum".parse().unwrap(), 2, 7, |_obs, a| a.fill(0.0)).unwrap();
/// assert_eq!(r.episodes, 2);
/// assert!(r.eval_return_mean < 0.0);
/// ```
pub fn evaluate(
    name: &EnvName,
    episodes: usize,
    seed: u64,
    policy: impl FnMut(&[f32], &mut [f32]),
) -> Result<EvalResult, EnvFailure> {
    run_episodes(name, episodes, seed, policy, |_| {})
}

/// [`evaluate`], showing `on_step` what every step returned.
pub fn run_episodes(
    name: &EnvName,
    episodes: usize,
    seed: u64,
    mut policy: impl FnMut(&[f32], &mut [f32]),
    on_step: impl FnMut(&Step),
) -> Result<EvalResult, EnvFailure> {
    episodes_of(
        name,
        episodes,
        seed,
        |_, obs, _, act| policy(obs, act),
        on_step,
    )
}

/// [`evaluate`] for a controller that reads the plant's physical state instead of the
/// observation (a planner with the true model): `policy(state, step of the episode, action)`.
/// The same episodes as [`evaluate`]'s for the same seed.
///
/// ```
/// use trainer::eval::evaluate_on_state;
/// let r = evaluate_on_state(&"pendulum".parse().unwrap(), 1, 7, |x, _, a| a[0] = -x[0] as f32);
/// assert_eq!(r.unwrap().episodes, 1);
/// let gym = evaluate_on_state(&"gym:Pendulum-v1".parse().unwrap(), 1, 7, |_, _, a| a.fill(0.0));
/// assert!(gym.is_err());
/// ```
pub fn evaluate_on_state(
    name: &EnvName,
    episodes: usize,
    seed: u64,
    mut policy: impl FnMut(&[f64], usize, &mut [f32]),
) -> Result<EvalResult, EnvFailure> {
    let mut missing = false;
    let result = episodes_of(
        name,
        episodes,
        seed,
        |env, _, t, act| match env.state() {
            Some(state) => policy(state, t, act),
            None => {
                missing = true;
                act.fill(0.0);
            }
        },
        |_| {},
    )?;
    if missing {
        return Err(EnvFailure::NoState(name.to_string()));
    }
    Ok(result)
}

/// The episode loop: `policy(environment, observation, step of the episode, action)`.
fn episodes_of(
    name: &EnvName,
    episodes: usize,
    seed: u64,
    policy: impl FnMut(&dyn TrainEnv, &[f32], usize, &mut [f32]),
    on_step: impl FnMut(&Step),
) -> Result<EvalResult, EnvFailure> {
    episodes_in(&mut *name.make()?, episodes, seed, policy, on_step)
}

/// [`episodes_of`] on an environment already made (a run's, through its deployment).
fn episodes_in(
    env: &mut dyn TrainEnv,
    episodes: usize,
    seed: u64,
    mut policy: impl FnMut(&dyn TrainEnv, &[f32], usize, &mut [f32]),
    mut on_step: impl FnMut(&Step),
) -> Result<EvalResult, EnvFailure> {
    let spec = env.spec();
    let obs = &mut vec![0.0f32; spec.obs_dim][..];
    let act = &mut vec![0.0f32; spec.act_dim][..];
    let mut returns = Vec::with_capacity(episodes);
    for i in 0..episodes as u64 {
        env.reset(Some(seed + i), obs)?;
        let mut total = 0.0;
        for t in 0.. {
            policy(&*env, obs, t, act);
            let step = env.step(act, obs)?;
            on_step(&step);
            total += step.reward;
            if step.done() {
                break;
            }
        }
        returns.push(total);
    }
    let (mean, std) = mean_std(&returns);
    Ok(EvalResult {
        eval_return_mean: mean,
        eval_return_std: std,
        episodes: returns.len(),
        returns,
        seed,
    })
}

/// Evaluates an agent's deterministic policy `mu(s)`, normalising observations with the
/// run's statistics when it kept them: what the training loop's evaluations and
/// `trainer eval --run` both do.
pub fn evaluate_agent(
    name: &EnvName,
    agent: &mut Agent,
    obs_rms: Option<&RunningMeanStd>,
    episodes: usize,
    seed: u64,
) -> Result<EvalResult, EnvFailure> {
    evaluate_agent_observing(name, agent, obs_rms, episodes, seed, |_| {})
}

/// [`evaluate_agent`] on an environment already made: a run's own, through its deployment
/// ([`crate::config::Config::make_env`]).
pub fn evaluate_agent_in(
    env: &mut dyn TrainEnv,
    agent: &mut Agent,
    obs_rms: Option<&RunningMeanStd>,
    episodes: usize,
    seed: u64,
) -> Result<EvalResult, EnvFailure> {
    let spec = env.spec();
    let mut scratch = vec![0.0f32; spec.obs_dim];
    episodes_in(
        env,
        episodes,
        seed,
        |_, obs, _, act| {
            agent_act(agent, obs_rms, obs, &mut scratch, act);
            scale_action(act, spec.action_low, spec.action_high);
        },
        |_| {},
    )
}

/// [`evaluate_agent`], showing `observe` every raw observation the policy acts on.
pub fn evaluate_agent_observing(
    name: &EnvName,
    agent: &mut Agent,
    obs_rms: Option<&RunningMeanStd>,
    episodes: usize,
    seed: u64,
    mut observe: impl FnMut(&[f32]),
) -> Result<EvalResult, EnvFailure> {
    let spec = name.spec()?;
    let mut scratch = vec![0.0f32; spec.obs_dim];
    evaluate(name, episodes, seed, |obs, act| {
        observe(obs);
        agent_act(agent, obs_rms, obs, &mut scratch, act);
        scale_action(act, spec.action_low, spec.action_high);
    })
}

/// The agent's `mu(s)` in `[-1, 1]` for a raw observation, which goes into `x` normalised
/// with the run's statistics when it kept them (the input the agent's networks see).
pub(crate) fn agent_act(
    agent: &mut Agent,
    obs_rms: Option<&RunningMeanStd>,
    obs: &[f32],
    x: &mut [f32],
    act: &mut [f32],
) {
    x.copy_from_slice(obs);
    if let Some(rms) = obs_rms {
        rms.normalize(x);
    }
    agent.act(x, act);
}
