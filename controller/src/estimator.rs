//! The state estimate: each sample is checked channel by channel (missing, non-finite, out of
//! the ADC's range, implausible against the model's prediction from the previous estimate and
//! the command applied since); a rejected channel is replaced by its prediction for up to
//! `max_predicted_ticks` ticks in a row. With `compensate_latency`, the estimate acted on is
//! predicted on from the sample's time to the tick's over the commands still in flight.
//!
//! The estimator computes in single precision, the FPU's of every Cortex-M core that has one:
//! a sample's channels are rounded to f32 as they arrive (a 12-bit ADC's step is 2^11 times
//! f32's at full scale). The prediction integrates the plant's model with `prediction_steps`
//! RK4 steps per control period (one by default), in the deployment's arithmetic: f32, or on
//! the cores without an FPU (the M0 and M3) Q16.16 fixed point (`envs::q16`: one pendulum
//! step 2,191 instructions on the M0 against 11,067 in software f32, 494 on the M3 against
//! 8,066), for the plants with
//! that form (the pendulum); else in f32 where the model has an f32 form (every built-in
//! plant but the reacher), else in f64. Its distance from the f64 integration at the
//! simulator's 1 kHz (`tests/prediction.rs` checks it over each plant's state and action
//! box), against the sample checks' thresholds:
//!
//! | plant, period, arithmetic | state box | one step's error, at most (measured on a grid) | residual threshold (built-in scenario) |
//! | --- | --- | --- | --- |
//! | pendulum, 50 ms, f32 | \|theta\| <= pi, \|thetadot\| <= 16, \|u\| <= 2 | 5e-5 rad (3.6e-5), 3e-4 rad/s (2.0e-4) | 0.05 rad, 0.5 rad/s |
//! | pendulum, 50 ms, Q16.16 | the same | 3e-4 rad (2.4e-4), 5e-4 rad/s (3.1e-4) | 0.05 rad, 0.5 rad/s |
//! | cartpole-swingup, 10 ms, f32 | \|x\| <= 2, \|xdot\| <= 10, \|thetadot\| <= 30, \|u\| <= 1 | 1e-6 m, 3e-6 rad, 1e-5 m/s, 5e-5 rad/s (5.5e-7, 1.7e-6, 3.6e-6, 2.4e-5) | none (channels are not checked for plausibility) |
//!
//! The pendulum's thresholds are 1,000 and 1,700 times the f32 bound and 167 and 1,000 times
//! the Q16.16 one: a reading is rejected for what the sensor got wrong, never for what the
//! prediction did. (Q16.16's error is mostly its step of 2^-16 in the RK4 weights `dt/2`
//! and `dt/6`: 2.4e-4 of `dt/6` at 50 ms.)

use envs::q16::Q16;
use envs::real::Real;
use envs::{AnyEnv, MAX_STATE_DIM, Model};

use crate::Status;
use deployment::{Arithmetic, Deployment};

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

/// A state vector of the plant's length, in a fixed-size buffer, in single precision.
pub type State = [f32; MAX_STATE_DIM];

/// One channel's checks in f32, worked out from the deployment once, at reset.
#[derive(Clone, Copy, Debug, Default)]
struct Check {
    low: f32,
    high: f32,
    /// Half the channel's span: a wrapped residual lies within it.
    half: f32,
    wrap: bool,
    /// Infinite when the channel is never rejected for implausibility.
    max_residual: f32,
}

/// Sample checking and one-period prediction with the plant's control-affine model.
/// `QUEUE` is the capacity of the command history: the sensor latency plus one.
#[derive(Clone, Debug)]
pub struct Estimator<const QUEUE: usize, M = AnyEnv> {
    model: M,
    n: usize,
    /// Commands applied between consecutive samples, oldest first (the sample lags by the
    /// sensor latency, so the one that moved the plant since the last sample is older).
    commands: heapless::Deque<f32, QUEUE>,
    estimate: Option<State>,
    /// The estimate acted on: the sample's, or with latency compensation, predicted to now.
    acted: State,
    predicted_run: u32,
    /// The prediction's RK4 step, s, in f32 and in Q16.16.
    step_s: f32,
    step_q16: Q16,
    checks: [Check; MAX_STATE_DIM],
}

impl<const QUEUE: usize, M: Model> Estimator<QUEUE, M> {
    /// An estimator for a deployment (already checked, with `latency_ticks + 1 <= QUEUE`).
    pub fn new(model: M) -> Self {
        let n = model.spec().state_dim.min(MAX_STATE_DIM);
        Estimator {
            model,
            n,
            commands: heapless::Deque::new(),
            estimate: None,
            acted: [0.0; MAX_STATE_DIM],
            predicted_run: 0,
            step_s: 0.0,
            step_q16: Q16::default(),
            checks: [Check::default(); MAX_STATE_DIM],
        }
    }

    /// Forgets the estimate; the actuator holds the safe action at power-up.
    pub fn reset(&mut self, config: &Deployment) {
        self.step_s = config.prediction_step_s() as f32;
        self.step_q16 = Q16::constant(config.prediction_step_s());
        for (check, c) in self.checks.iter_mut().zip(&config.channels) {
            *check = Check {
                low: c.low as f32,
                high: c.high as f32,
                half: ((c.high - c.low) / 2.0) as f32,
                wrap: c.wrap,
                max_residual: c.max_residual.map_or(f32::INFINITY, |r| r as f32),
            };
        }
        self.estimate = None;
        self.predicted_run = 0;
        self.commands.clear();
        for _ in 0..(config.latency_ticks as usize + 1).min(QUEUE) {
            let _ = self.commands.push_back(config.safe_action as f32);
        }
    }

    /// Records the command sent this tick.
    pub fn commanded(&mut self, config: &Deployment, u: f64) {
        let keep = config.latency_ticks as usize + 1;
        while self.commands.len() >= keep.min(QUEUE) {
            self.commands.pop_front();
        }
        let _ = self.commands.push_back(u as f32);
    }

    /// The state one control period after `x` under the command `u`: `prediction_steps` RK4
    /// steps, in the deployment's arithmetic where the model has that form, else in f32 where
    /// it has an f32 form, else in f64.
    pub fn predict(&self, config: &Deployment, x: &State, u: f32) -> State {
        let mut x = *x;
        let Some(model) = self.model.control_affine() else {
            return x;
        };
        let (n, steps) = (self.n, config.prediction_steps);
        if config.prediction_arithmetic == Arithmetic::Q16 {
            let mut fixed = [Q16::default(); MAX_STATE_DIM];
            for (q, v) in fixed.iter_mut().zip(&x) {
                *q = Q16::from_f32(*v);
            }
            if model.rk4_q16(&mut fixed[..n], &[Q16::from_f32(u)], self.step_q16, steps) {
                for (v, q) in x.iter_mut().zip(&fixed) {
                    *v = q.to_f32();
                }
                return x;
            }
        }
        if model.rk4_f32(&mut x[..n], &[u], self.step_s, steps) {
            return x;
        }
        let mut double = [0.0f64; MAX_STATE_DIM];
        for (d, v) in double.iter_mut().zip(&x) {
            *d = f64::from(*v);
        }
        let dt = config.control_period_s / f64::from(steps.max(1));
        for _ in 0..steps {
            envs::rk4_control_affine(model, &mut double[..n], &[f64::from(u)], dt);
        }
        for (v, d) in x.iter_mut().zip(&double) {
            *v = *d as f32;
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
    ) -> (Source, Option<&[f32]>) {
        let n = self.n;
        let sample = sample.filter(|s| s.len() == n);
        if sample.is_none() {
            status.set(Status::SAMPLE_MISSING);
        }
        let safe = config.safe_action as f32;
        let u = self.commands.front().copied().unwrap_or(safe);
        let prediction = self.estimate.as_ref().map(|e| self.predict(config, e, u));
        let checks = &self.checks;
        // A channel's reading, if it is there, finite and within the ADC's range.
        let reading = |k: usize, status: &mut Status| -> Option<f32> {
            let v = *sample?.get(k)? as f32;
            let c = checks.get(k)?;
            if v.is_finite() && c.low <= v && v <= c.high {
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
                for (k, (x, c)) in next.iter_mut().zip(checks).enumerate().take(n) {
                    let pk = if c.wrap {
                        envs::wrap(p[k], c.low, c.high)
                    } else {
                        p[k]
                    };
                    *x = match reading(k, status) {
                        Some(m) => {
                            let r = if c.wrap {
                                envs::wrap(m - pk, -c.half, c.half)
                            } else {
                                m - pk
                            };
                            if r.abs() <= c.max_residual {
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
        let Some(estimate) = self.estimate else {
            return (source, None);
        };
        self.acted = estimate;
        if config.compensate_latency {
            // The sample is `latency_ticks` periods old: on to now through the commands sent
            // since it was taken (all but the oldest of the history).
            for k in 1..self.commands.len() {
                let u = self.commands.iter().nth(k).copied().unwrap_or(safe);
                self.acted = self.predict(config, &self.acted, u);
            }
            if !self.acted[..n].iter().all(|v| v.is_finite()) {
                return (Source::Lost, None);
            }
        }
        (source, Some(&self.acted[..n]))
    }
}
