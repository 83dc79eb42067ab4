//! The firmware's state estimate: each sample is checked against the model's prediction from
//! the previous estimate and the command applied since; a missing, non-finite or implausible
//! channel is replaced by its prediction for up to `max_predicted_ticks` ticks in a row.

use std::collections::VecDeque;

use envs::{AnyEnv, EnvId};

use crate::scenario::Resolved;

/// Where this tick's estimate came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Source {
    /// Every channel as measured.
    Measured,
    /// Some channels predicted (missing, non-finite or rejected samples).
    Predicted,
    /// No usable estimate: nothing measured yet, or predicted too long.
    Lost,
}

/// Sample checking and one-period prediction with the plant's control-affine model.
pub struct StateEstimator {
    model: AnyEnv,
    n: usize,
    dt: f64,
    substeps: u32,
    wrap: Vec<Option<(f64, f64)>>,
    max_residual: Vec<f64>,
    max_predicted: u32,
    /// Commands applied between consecutive samples, oldest first (the sample lags by the
    /// sensor latency, so the one that moved the plant since the last sample is older).
    commands: VecDeque<f64>,
    latency: usize,
    estimate: Option<Vec<f64>>,
    predicted_run: u32,
}

impl StateEstimator {
    /// An estimator for a scenario; `initial_command` is the actuator's state at power-up.
    pub fn new(scenario: &Resolved, initial_command: f64) -> Self {
        let env: EnvId = scenario.env;
        let latency = scenario.scenario.sensor.latency_ticks as usize;
        StateEstimator {
            model: env.make(),
            n: env.spec().state_dim,
            dt: scenario.scenario.plant_dt_s,
            substeps: scenario.substeps,
            wrap: scenario
                .channels
                .iter()
                .map(|c| c.wrap.then_some((c.low, c.high)))
                .collect(),
            max_residual: scenario
                .channels
                .iter()
                .map(|c| c.max_residual.unwrap_or(f64::INFINITY))
                .collect(),
            max_predicted: scenario.scenario.sensor.max_predicted_ticks,
            commands: std::iter::repeat_n(initial_command, latency + 1).collect(),
            latency,
            estimate: None,
            predicted_run: 0,
        }
    }

    /// Forgets everything (a new episode).
    pub fn reset(&mut self, initial_command: f64) {
        self.commands = std::iter::repeat_n(initial_command, self.latency + 1).collect();
        self.estimate = None;
        self.predicted_run = 0;
    }

    /// Records the command sent this tick.
    pub fn commanded(&mut self, u: f64) {
        self.commands.push_back(u);
        while self.commands.len() > self.latency + 1 {
            self.commands.pop_front();
        }
    }

    /// The state one control period after `x` under the command `u` (RK4 at the plant step).
    pub fn predict(&self, x: &[f64], u: f64) -> Vec<f64> {
        let Some(model) = self.model.control_affine() else {
            return x.to_vec();
        };
        let mut x = x.to_vec();
        for _ in 0..self.substeps {
            envs::rk4_control_affine(model, &mut x, &[u], self.dt);
        }
        x
    }

    /// Folds in this tick's sample (`None` if none arrived) and returns the estimate to act on.
    pub fn update(&mut self, sample: Option<&[f64]>) -> (Source, Option<&[f64]>) {
        let u = self.commands.front().copied().unwrap_or(0.0);
        let prediction = self.estimate.as_ref().map(|e| self.predict(e, u));
        let mut predicted_any = false;
        let next: Option<Vec<f64>> = match (sample, prediction) {
            (Some(s), None) if s.iter().all(|v| v.is_finite()) => Some(s.to_vec()),
            (_, None) => None,
            (s, Some(p)) => Some(
                (0..self.n)
                    .map(|k| {
                        let measured = s.map(|s| s[k]).filter(|v| v.is_finite());
                        let pk = match self.wrap[k] {
                            Some((lo, hi)) => envs::wrap(p[k], lo, hi),
                            None => p[k],
                        };
                        match measured {
                            Some(m) => {
                                let r = match self.wrap[k] {
                                    Some((lo, hi)) => {
                                        let half = (hi - lo) / 2.0;
                                        envs::wrap(m - pk, -half, half)
                                    }
                                    None => m - pk,
                                };
                                if r.abs() <= self.max_residual[k] {
                                    m
                                } else {
                                    predicted_any = true;
                                    pk
                                }
                            }
                            None => {
                                predicted_any = true;
                                pk
                            }
                        }
                    })
                    .collect(),
            ),
        };
        self.predicted_run = if predicted_any {
            self.predicted_run + 1
        } else {
            0
        };
        if self.predicted_run > self.max_predicted {
            // Predicted too long to trust: start again from the next fully valid sample.
            self.estimate = None;
            self.predicted_run = 0;
            return (Source::Lost, None);
        }
        self.estimate = next.filter(|x| x.iter().all(|v| v.is_finite()));
        let source = match (&self.estimate, predicted_any) {
            (None, _) => Source::Lost,
            (Some(_), true) => Source::Predicted,
            (Some(_), false) => Source::Measured,
        };
        (source, self.estimate.as_deref())
    }
}
