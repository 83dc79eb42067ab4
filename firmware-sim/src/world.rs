//! One episode of the world around the firmware, tick by tick: the sensors (noise, wrap, ADC
//! quantisation, faults, latency), the actuator (its range, slew and saturation faults) and
//! the plant integrated between ticks with its bounds checked at every step. [`crate::sim::run`]
//! drives it around the simulated firmware; the trainer drives it around the network it
//! trains (`trainer train --deployment`), so both see the same world, by the same code.
//!
//! ```
//! use firmware_sim::{scenario::Scenario, world::World};
//! use rand::SeedableRng;
//! let scenario = Scenario::load("pendulum").unwrap().resolve().unwrap();
//! let rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
//! let mut world = World::start(&scenario, scenario.env.clone(), rng).unwrap();
//! let sensed = world.sense();
//! assert!(sensed.sample.is_none()); // the sensor's latency: nothing has arrived yet
//! world.actuate(0.5);
//! let step = world.advance().unwrap();
//! assert!(step.reward.unwrap() <= 0.0 && step.violation <= 0.0);
//! ```

use std::collections::VecDeque;

use envs::Model;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::scenario::{Fault, Resolved};
use crate::sim::{ContinuousPlant, RunError, adc};

/// The world of one episode: the true plant and everything between it and the firmware.
pub struct World<'s, M: Model> {
    scenario: &'s Resolved<M>,
    plant: ContinuousPlant<M>,
    rng: ChaCha8Rng,
    /// Readings taken, not yet delivered (the sensor's latency).
    pending: VecDeque<Vec<f64>>,
    /// A stuck sensor's frozen reading, per state component.
    stuck: Vec<Option<f64>>,
    /// The input the plant is under (the last command after the actuator).
    applied: Vec<f64>,
    /// The actuator's gain on the command (1 for the nominal plant).
    gain: f64,
    /// The mismatch factors drawn for this episode.
    drawn: Vec<(String, f64)>,
    tick: u32,
}

/// What the sensors delivered this tick.
#[derive(Clone, Debug, PartialEq)]
pub struct Sensed {
    /// The sample reaching the firmware this tick (None: none arrived, or it was dropped).
    pub sample: Option<Vec<f64>>,
    /// Per scenario fault, whether it acts this tick.
    pub active: Vec<bool>,
}

/// The plant over one tick.
#[derive(Clone, Debug, PartialEq)]
pub struct Advance {
    /// The largest excess over any bound during the tick (0 or less: within every bound).
    pub violation: f64,
    /// The bound of that excess, if any was exceeded.
    pub violated: Option<String>,
    /// The plant's reward over the tick, where it has one.
    pub reward: Option<f64>,
}

impl<'s, M: Model> World<'s, M> {
    /// An episode of `scenario` on the true plant `plant` (the scenario's model, which the
    /// scenario's `[mismatch]` then changes), its initial state and mismatch drawn from `rng`,
    /// which then draws the sensor noise.
    pub fn start(
        scenario: &'s Resolved<M>,
        plant: M,
        mut rng: ChaCha8Rng,
    ) -> Result<Self, RunError> {
        let sc = &scenario.scenario;
        let x0: Vec<f64> = sc
            .initial
            .low
            .iter()
            .zip(&sc.initial.high)
            .map(|(&lo, &hi)| {
                if hi > lo {
                    rng.random_range(lo..hi)
                } else {
                    lo
                }
            })
            .collect();
        // The episode's mismatch, drawn after the initial state (a scenario without one
        // draws the same numbers as before it existed).
        let (mut plant, mut gain, mut drawn) = (plant, 1.0, Vec::new());
        for (name, low, high) in &scenario.mismatch {
            let factor = if high > low {
                rng.random_range(*low..*high)
            } else {
                *low
            };
            match plant.parameter_mut(name) {
                Some(p) => *p *= factor,
                None => gain *= factor,
            }
            drawn.push((name.clone(), factor));
        }
        let n = scenario.env.spec().state_dim;
        Ok(World {
            scenario,
            plant: ContinuousPlant::new(plant, &x0)?,
            rng,
            pending: VecDeque::new(),
            stuck: vec![None; n],
            applied: sc.safe_action.clone(),
            gain,
            drawn,
            tick: 0,
        })
    }

    /// This episode's mismatch: each `[mismatch]` entry's drawn factor, by name.
    pub fn mismatch(&self) -> &[(String, f64)] {
        &self.drawn
    }

    /// The tick this world is at (0 at the start).
    pub fn tick(&self) -> u32 {
        self.tick
    }

    /// The true state.
    pub fn state(&self) -> &[f64] {
        self.plant.state()
    }

    /// The sensors this tick: the true state measured now, with noise, wrapped and quantised,
    /// then the faults; what arrives is the reading of `latency_ticks` ago.
    pub fn sense(&mut self) -> Sensed {
        let (scenario, tick) = (self.scenario, self.tick);
        let truth = self.plant.state();
        let mut reading: Vec<f64> = truth
            .iter()
            .zip(&scenario.channels)
            .map(|(&x, c)| {
                let noise: f64 = self.rng.sample(StandardNormal);
                let v = x + c.noise_std * noise;
                let v = if c.wrap {
                    envs::wrap(v, c.low, c.high)
                } else {
                    v
                };
                adc(v, c.bits, c.low, c.high)
            })
            .collect();
        let mut dropped = false;
        let mut active = Vec::with_capacity(scenario.faults.len());
        for f in &scenario.faults {
            let on = f.active(tick);
            match (&f.fault, f.state) {
                (Fault::NonFiniteSensor { .. }, Some(k)) if on => reading[k] = f64::NAN,
                (Fault::StuckSensor { .. }, Some(k)) => {
                    if on {
                        reading[k] = *self.stuck[k].get_or_insert(reading[k]);
                    } else {
                        self.stuck[k] = None;
                    }
                }
                (Fault::DroppedSamples { .. }, _) if on => dropped = true,
                _ => {}
            }
            active.push(on);
        }
        self.pending.push_back(reading);
        let latency = scenario.scenario.sensor.latency_ticks as usize;
        let sample = if self.pending.len() > latency {
            self.pending.pop_front()
        } else {
            None
        };
        Sensed {
            sample: if dropped { None } else { sample },
            active,
        }
    }

    /// The actuator's reachable range this tick: its limits, narrowed by its slew rate from
    /// the input the plant is under.
    pub fn reachable(&self) -> [f64; 2] {
        let sc = &self.scenario.scenario;
        let mut bounds = [
            self.scenario.actuator_low[0],
            self.scenario.actuator_high[0],
        ];
        if let Some(r) = &sc.actuator.rate_limit {
            let step = r[0] * sc.control_period_s;
            bounds = [
                (self.applied[0] - step).max(bounds[0]).min(bounds[1]),
                (self.applied[0] + step).min(bounds[1]).max(bounds[0]),
            ];
        }
        bounds
    }

    /// The firmware's command through the actuator: within its reachable range, then any
    /// saturation fault; the input the plant is under until the next command, returned.
    pub fn actuate(&mut self, command: f64) -> f64 {
        let bounds = self.reachable();
        let mut u = command.clamp(bounds[0], bounds[1]);
        for f in &self.scenario.faults {
            if let Fault::SaturatedActuator { limit, .. } = &f.fault
                && f.active(self.tick)
            {
                u = u.clamp(-limit, *limit);
            }
        }
        self.applied = vec![u; self.applied.len()];
        u
    }

    /// The plant from this tick to the next under the actuated input (times the actuator's
    /// gain), its bounds checked at every integration step.
    pub fn advance(&mut self) -> Result<Advance, RunError> {
        let dt = self.scenario.scenario.plant_dt_s;
        let before = self.plant.state().to_vec();
        let input: Vec<f64> = self.applied.iter().map(|u| u * self.gain).collect();
        let mut out = Advance {
            violation: 0.0,
            violated: None,
            reward: None,
        };
        for _ in 0..self.scenario.substeps {
            self.plant.step(&input, dt)?;
            let x = self.plant.state();
            for b in &self.scenario.bounds {
                let v = (b.low - x[b.index]).max(x[b.index] - b.high);
                if v > out.violation {
                    out.violation = v;
                    out.violated = Some(b.name.clone());
                }
            }
        }
        out.reward = self.plant.reward(&before, self.applied[0]);
        self.tick += 1;
        Ok(out)
    }
}
