//! The critic's estimates against the returns they predict, the paper's Figure 3: over
//! deterministic evaluation episodes, at every state, `Q(s, mu(s))` beside the discounted
//! return observed from that state to the episode's end (`trainer eval --q-vs-return`).
//!
//! The critic estimates the return past a time limit too (training bootstraps through
//! truncation), while an episode cut by its limit shows only the rewards before it. So the
//! figures are given twice: over every state, and over the states whose observed return is
//! complete enough to compare: the episode terminated, or at least `1 / (1 - gamma)` steps
//! (the discount's horizon) followed them.
//!
//! ```
//! use trainer::q_estimates::{discounted_returns, pearson};
//! assert_eq!(discounted_returns(&[1.0, 1.0, 1.0], 0.5), [1.75, 1.5, 1.0]);
//! assert!((pearson(&[1.0, 2.0, 3.0], &[2.0, 4.0, 6.0]) - 1.0).abs() < 1e-12);
//! ```

use crate::agent::Agent;
use crate::environment::{EnvFailure, EnvName};
use crate::eval::{EvalResult, agent_act, run_episodes, scale_action};
use crate::obs_norm::RunningMeanStd;
use serde::Serialize;

/// One state of an evaluation episode.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QPoint {
    /// The critic's `Q(s, mu(s))`.
    pub q: f64,
    /// The discounted return observed from the state to the episode's end.
    pub observed: f64,
    /// Whether that return is complete enough to compare (see the module's doc).
    pub full_horizon: bool,
}

/// Agreement of estimates and observed returns over a set of states.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Agreement {
    /// States counted.
    pub states: usize,
    /// Pearson correlation of `Q` and the observed return (NaN, `null` in JSON, with fewer
    /// than two states or no spread).
    pub correlation: f64,
    /// Mean of `Q - observed`: positive when the critic overestimates (NaN, `null` in JSON,
    /// over no states).
    pub mean_bias: f64,
}

/// What `trainer eval --q-vs-return` reports.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct QVsReturn {
    /// The run's discount factor.
    pub gamma: f64,
    /// Every state.
    pub all: Agreement,
    /// The states with a complete enough observed return.
    pub full_horizon: Agreement,
    /// Each state, in episode order (not serialised; the plot shows them).
    #[serde(skip)]
    pub points: Vec<QPoint>,
}

/// `G_t = r_t + gamma G_{t+1}` over one episode's rewards, `G` after the last being 0.
pub fn discounted_returns(rewards: &[f64], gamma: f64) -> Vec<f64> {
    let mut out = vec![0.0; rewards.len()];
    let mut next = 0.0;
    for (g, r) in out.iter_mut().zip(rewards).rev() {
        next = r + gamma * next;
        *g = next;
    }
    out
}

/// Pearson's correlation of two equally long samples (NaN if degenerate).
pub fn pearson(xs: &[f64], ys: &[f64]) -> f64 {
    let n = xs.len().min(ys.len());
    if n < 2 {
        return f64::NAN;
    }
    let (mx, my) = (
        xs[..n].iter().sum::<f64>() / n as f64,
        ys[..n].iter().sum::<f64>() / n as f64,
    );
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (x, y) in xs.iter().zip(ys) {
        sxy += (x - mx) * (y - my);
        sxx += (x - mx) * (x - mx);
        syy += (y - my) * (y - my);
    }
    sxy / (sxx * syy).sqrt()
}

fn agreement<'p>(points: impl Iterator<Item = &'p QPoint>) -> Agreement {
    let (q, observed): (Vec<f64>, Vec<f64>) = points.map(|p| (p.q, p.observed)).unzip();
    let states = q.len();
    let mean_bias = q.iter().zip(&observed).map(|(q, g)| q - g).sum::<f64>() / states as f64;
    Agreement {
        states,
        correlation: pearson(&q, &observed),
        mean_bias,
    }
}

/// Runs the agent's deterministic policy for `episodes` episodes from `seed` (as
/// [`crate::eval::evaluate_agent`] does) and gives its evaluation with every state's
/// estimate and observed return, discounted by `gamma`.
pub fn q_vs_return(
    name: &EnvName,
    agent: &mut Agent,
    obs_rms: Option<&RunningMeanStd>,
    episodes: usize,
    seed: u64,
    gamma: f64,
) -> Result<(EvalResult, QVsReturn), EnvFailure> {
    let spec = name.spec()?;
    let horizon = (1.0 / (1.0 - gamma)).ceil() as usize;
    let mut scratch = vec![0.0f32; spec.obs_dim];
    let (mut q, mut steps) = (Vec::new(), Vec::new());
    let result = run_episodes(
        name,
        episodes,
        seed,
        |obs, act| {
            agent_act(agent, obs_rms, obs, &mut scratch, act);
            q.push(f64::from(agent.q_value(&scratch, act)));
            scale_action(act, spec.action_low, spec.action_high);
        },
        |step| steps.push(*step),
    )?;
    let mut points = Vec::with_capacity(q.len());
    let mut q = q.into_iter();
    for episode in steps.split_inclusive(|s| s.done()) {
        let rewards: Vec<f64> = episode.iter().map(|s| s.reward).collect();
        let terminated = episode.last().is_some_and(|s| s.terminated);
        let len = rewards.len();
        // The returns first: a zip stops at its first iterator's end without taking from
        // the second, which must keep the next episode's estimates.
        let observed = discounted_returns(&rewards, gamma);
        for (t, (observed, q)) in observed.into_iter().zip(q.by_ref()).enumerate() {
            points.push(QPoint {
                q,
                observed,
                full_horizon: terminated || len - t >= horizon,
            });
        }
    }
    let report = QVsReturn {
        gamma,
        all: agreement(points.iter()),
        full_horizon: agreement(points.iter().filter(|p| p.full_horizon)),
        points,
    };
    Ok((result, report))
}
