//! The controllers DDPG's returns are scored against, as in the paper's Table 1: a uniformly
//! random policy (score 0) and iLQG planning with the true model ([`crate::ilqg`], score 1),
//! run on the same evaluation episodes as `trainer eval`; the normalised score; and the
//! table of `trainer scores` ([`ScoreTable`]), which scores the runs of `trainer report`s,
//! from a plant's state and from its pixels alike (both against the planner on the state).
//!
//! ```
//! use trainer::baseline::{Controller, evaluate_baseline, normalised_score};
//! let pendulum = "pendulum".parse().unwrap();
//! let random = evaluate_baseline(Controller::Random, &pendulum, 2, 1_000_000_000).unwrap();
//! assert!(random.eval_return_mean < -500.0);
//! assert_eq!(normalised_score(-150.0, random.eval_return_mean, -150.0), 1.0);
//! ```

use crate::environment::{EnvFailure, EnvName};
use crate::eval::{EvalResult, evaluate, evaluate_on_state};
use crate::ilqg::{Ilqg, Settings};
use crate::report::Report;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

/// A reference controller.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Controller {
    /// iLQG model-predictive control on the plant's own model (built-in plants only).
    Ilqg,
    /// Actions drawn uniformly within the bounds, independently at every step.
    Random,
}

/// Runs `controller` on `episodes` evaluation episodes of `env` from `seed` (the random
/// policy's stream starts from `seed` too).
pub fn evaluate_baseline(
    controller: Controller,
    env: &EnvName,
    episodes: usize,
    seed: u64,
) -> Result<EvalResult, EnvFailure> {
    match controller {
        Controller::Random => {
            let spec = env.spec()?;
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            evaluate(env, episodes, seed, |_, act| {
                for ((a, lo), hi) in act.iter_mut().zip(spec.action_low).zip(spec.action_high) {
                    *a = rng.random_range(*lo..=*hi);
                }
            })
        }
        Controller::Ilqg => {
            let EnvName::Native(id) = env else {
                return Err(EnvFailure::NoState(env.to_string()));
            };
            let mut planner = Ilqg::new(*id, Settings::for_plant(*id));
            evaluate_on_state(env, episodes, seed, |state, t, act| {
                if t == 0 {
                    planner.reset();
                }
                planner.act(state, act);
            })
        }
    }
}

/// The paper's normalised score: 0 at the random policy's mean return, 1 at the planner's.
///
/// ```
/// assert_eq!(trainer::baseline::normalised_score(50.0, 0.0, 100.0), 0.5);
/// ```
pub fn normalised_score(ret: f64, random: f64, planner: f64) -> f64 {
    (ret - random) / (planner - random)
}

/// One line of the normalised-score table: a setting's runs on one plant, from its state
/// or its pixels.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ScoreRow {
    /// The plant.
    pub plant: String,
    /// `state` or `pixels`.
    pub observation: &'static str,
    /// The setting, as `trainer report` labels it.
    pub setting: String,
    /// Finished runs.
    pub seeds: usize,
    /// Interquartile mean of the runs' final evaluation returns.
    pub final_iqm: f64,
    /// Its normalised score.
    pub score: f64,
    /// The normalised score of the best run's final return.
    pub best_score: f64,
}

/// A plant's reference returns.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Anchors {
    /// The plant.
    pub plant: String,
    /// The random policy's evaluation.
    pub random: EvalResult,
    /// iLQG's evaluation.
    pub ilqg: EvalResult,
}

/// The paper's Table 1 for the runs of some reports.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ScoreTable {
    /// Every plant's reference returns.
    pub anchors: Vec<Anchors>,
    /// A row per setting and plant.
    pub rows: Vec<ScoreRow>,
    /// Environments of the reports that are not built-in plants (no planner to score by).
    pub unscored: Vec<String>,
    /// Runs the reports left out (not finished, diverged, a corrupt summary), with why.
    pub left_out: Vec<crate::report::LeftOut>,
}

impl ScoreTable {
    /// Scores every table of `reports` whose environment is a built-in plant or its camera,
    /// running both baselines once per plant on `episodes` evaluation episodes from `seed`.
    pub fn new(reports: &[Report], episodes: usize, seed: u64) -> Result<ScoreTable, EnvFailure> {
        let mut table = ScoreTable {
            anchors: vec![],
            rows: vec![],
            unscored: vec![],
            left_out: reports.iter().flat_map(|r| r.left_out.clone()).collect(),
        };
        for t in reports.iter().flat_map(|r| &r.tables) {
            let (id, observation) = match t.env.parse::<EnvName>() {
                Ok(EnvName::Native(id)) => (id, "state"),
                Ok(EnvName::Pixels(task)) => (task.plant, "pixels"),
                _ => {
                    table.unscored.push(t.env.clone());
                    continue;
                }
            };
            let plant = id.name().to_string();
            if !table.anchors.iter().any(|a| a.plant == plant) {
                let native = EnvName::Native(id);
                table.anchors.push(Anchors {
                    random: evaluate_baseline(Controller::Random, &native, episodes, seed)?,
                    ilqg: evaluate_baseline(Controller::Ilqg, &native, episodes, seed)?,
                    plant: plant.clone(),
                });
            }
            let a = table
                .anchors
                .iter()
                .find(|a| a.plant == plant)
                .expect("pushed above");
            let score = |r| normalised_score(r, a.random.eval_return_mean, a.ilqg.eval_return_mean);
            for row in &t.rows {
                let best = row
                    .runs
                    .iter()
                    .map(|r| r.final_return)
                    .fold(f64::MIN, f64::max);
                table.rows.push(ScoreRow {
                    plant: plant.clone(),
                    observation,
                    setting: row.setting.clone(),
                    seeds: row.seeds,
                    final_iqm: row.iqm,
                    score: score(row.iqm),
                    best_score: score(best),
                });
            }
        }
        table
            .rows
            .sort_by(|a, b| (&a.plant, a.observation).cmp(&(&b.plant, b.observation)));
        Ok(table)
    }

    /// The table as Markdown: the anchors, then a row per setting.
    pub fn markdown(&self) -> String {
        let mut s = String::from("| plant | random | iLQG |\n| --- | --- | --- |\n");
        for a in &self.anchors {
            s += &format!(
                "| {} | {:.1} ± {:.1} | {:.1} ± {:.1} |\n",
                a.plant,
                a.random.eval_return_mean,
                a.random.eval_return_std,
                a.ilqg.eval_return_mean,
                a.ilqg.eval_return_std
            );
        }
        s += "\n| plant | observation | setting | seeds | final return (IQM) | score | best run's score |\n";
        s += "| --- | --- | --- | --- | --- | --- | --- |\n";
        for r in &self.rows {
            s += &format!(
                "| {} | {} | {} | {} | {:.1} | {:.2} | {:.2} |\n",
                r.plant, r.observation, r.setting, r.seeds, r.final_iqm, r.score, r.best_score
            );
        }
        for env in &self.unscored {
            s += &format!("\n{env}: not a built-in plant, no planner to score it by\n");
        }
        for l in &self.left_out {
            s += &format!("\nleft out: {}: {}\n", l.dir.display(), l.why);
        }
        s
    }
}
