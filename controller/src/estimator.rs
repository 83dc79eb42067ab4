//! The state estimate: each sample is checked channel by channel (missing, non-finite, out of
//! the ADC's range, implausible against the model's prediction from the previous estimate and
//! the command applied since); a rejected channel is replaced by its prediction for up to
//! `max_predicted_ticks` ticks in a row.

use envs::{AnyEnv, MAX_STATE_DIM, Model};

use crate::Status;
use crate::deployment::Deployment;

/// Where this tick's estimate came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Source {
    /// Every channel as measured.
    Measured,
    /// Some channels predicted (missing or rejected samples).
    Predicted,
    /// No usable estimate: nothing measured yet, or predicted too long.
    Lost,
}

/// A state vector of the plant's length, in a fixed-size buffer.
pub type State = [f64; MAX_STATE_DIM];

/// Sample checking and one-period prediction with the plant's control-affine model.
/// `QUEUE` is the capacity of the command history: the sensor latency plus one.
#[derive(Clone, Debug)]
pub struct Estimator<const QUEUE: usize, M = AnyEnv> {
    model: M,
    n: usize,
    /// Commands applied between consecutive samples, oldest first (the sample lags by the
    /// sensor latency, so the one that moved the plant since the last sample is older).
    commands: heapless::Deque<f64, QUEUE>,
    estimate: Option<State>,
    predicted_run: u32,
}

impl<const QUEUE: usize, M: Model> Estimator<QUEUE, M> {
    /// An estimator for a deployment (already checked, with `latency_ticks + 1 <= QUEUE`).
    pub fn new(model: M) -> Self {
        let n = model.spec().state_dim;
        Estimator {
            model,
            n,
            commands: heapless::Deque::new(),
            estimate: None,
            predicted_run: 0,
        }
    }

    /// Forgets the estimate; the actuator holds the safe action at power-up.
    pub fn reset(&mut self, config: &Deployment) {
        self.estimate = None;
        self.predicted_run = 0;
        self.commands.clear();
        for _ in 0..(config.latency_ticks as usize + 1).min(QUEUE) {
            let _ = self.commands.push_back(config.safe_action);
        }
    }

    /// Records the command sent this tick.
    pub fn commanded(&mut self, config: &Deployment, u: f64) {
        let keep = config.latency_ticks as usize + 1;
        while self.commands.len() >= keep.min(QUEUE) {
            self.commands.pop_front();
        }
        let _ = self.commands.push_back(u);
    }

    /// The state one control period after `x` under the command `u` (RK4 at the plant step).
    pub fn predict(&self, config: &Deployment, x: &State, u: f64) -> State {
        let mut x = *x;
        if let Some(model) = self.model.control_affine() {
            for _ in 0..config.substeps {
                envs::rk4_control_affine(model, &mut x[..self.n], &[u], config.plant_dt_s);
            }
        }
        x
    }

    /// Folds in this tick's sample (`None` if none arrived; a NaN channel is a missing one)
    /// and returns where the estimate came from and the estimate to act on. Sets the sample
    /// flags of `status`.
    pub fn update(
        &mut self,
        config: &Deployment,
        sample: Option<&[f64]>,
        status: &mut Status,
    ) -> (Source, Option<&[f64]>) {
        let n = self.n;
        let sample = sample.filter(|s| s.len() == n);
        if sample.is_none() {
            status.set(Status::SAMPLE_MISSING);
        }
        let u = self.commands.front().copied().unwrap_or(config.safe_action);
        let prediction = self.estimate.as_ref().map(|e| self.predict(config, e, u));
        // A channel's reading, if it is there, finite and within the ADC's range.
        let reading = |k: usize, status: &mut Status| -> Option<f64> {
            let v = sample?.get(k).copied()?;
            let c = config.channels.get(k)?;
            if v.is_finite() && (c.low..=c.high).contains(&v) {
                Some(v)
            } else {
                status.set(Status::CHANNEL_REJECTED);
                None
            }
        };
        let mut predicted_any = false;
        let mut next: State = [0.0; MAX_STATE_DIM];
        let have_next = match prediction {
            None => {
                let mut all = sample.is_some();
                for (k, x) in next.iter_mut().enumerate().take(n) {
                    match reading(k, status) {
                        Some(v) => *x = v,
                        None => all = false,
                    }
                }
                all
            }
            Some(p) => {
                for (k, x) in next.iter_mut().enumerate().take(n) {
                    let Some(c) = config.channels.get(k) else {
                        continue;
                    };
                    let pk = if c.wrap {
                        envs::wrap(p[k], c.low, c.high)
                    } else {
                        p[k]
                    };
                    *x = match reading(k, status) {
                        Some(m) => {
                            let r = if c.wrap {
                                let half = (c.high - c.low) / 2.0;
                                envs::wrap(m - pk, -half, half)
                            } else {
                                m - pk
                            };
                            if c.max_residual.is_none_or(|limit| libm::fabs(r) <= limit) {
                                m
                            } else {
                                status.set(Status::CHANNEL_REJECTED);
                                predicted_any = true;
                                pk
                            }
                        }
                        None => {
                            predicted_any = true;
                            pk
                        }
                    };
                }
                true
            }
        };
        self.predicted_run = if predicted_any {
            self.predicted_run.saturating_add(1)
        } else {
            0
        };
        if self.predicted_run > config.max_predicted_ticks {
            // Predicted too long to trust: start again from the next fully valid sample.
            self.estimate = None;
            self.predicted_run = 0;
            return (Source::Lost, None);
        }
        self.estimate = (have_next && next[..n].iter().all(|v| v.is_finite())).then_some(next);
        let source = match (&self.estimate, predicted_any) {
            (None, _) => Source::Lost,
            (Some(_), true) => Source::Predicted,
            (Some(_), false) => Source::Measured,
        };
        (source, self.estimate.as_ref().map(|e| &e[..n]))
    }
}
