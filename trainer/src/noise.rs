//! Exploration noise: Ornstein-Uhlenbeck (the paper's) and Gaussian (RL-Zoo's, TD3's).

use crate::config::NoiseKind;
use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

/// A temporally correlated Ornstein-Uhlenbeck process around 0, one per action component:
/// `x <- x + theta (0 - x) dt + sigma sqrt(dt) N(0, 1)`. Its stationary variance is
/// `sigma^2 dt / (1 - (1 - theta dt)^2)`.
///
/// ```
/// use trainer::noise::OrnsteinUhlenbeck;
/// use rand::SeedableRng;
/// let mut ou = OrnsteinUhlenbeck::new(1, 0.15, 0.2, 1.0);
/// let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
/// let mut x = [0.0];
/// ou.sample(&mut rng, &mut x);
/// ou.reset();
/// assert_eq!(ou.state(), &[0.0]);
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OrnsteinUhlenbeck {
    theta: f64,
    sigma: f64,
    dt: f64,
    x: Vec<f64>,
}

impl OrnsteinUhlenbeck {
    /// A process of `dim` components at rest.
    pub fn new(dim: usize, theta: f64, sigma: f64, dt: f64) -> Self {
        OrnsteinUhlenbeck {
            theta,
            sigma,
            dt,
            x: vec![0.0; dim],
        }
    }

    /// Advances one step and writes the new value.
    pub fn sample(&mut self, rng: &mut impl Rng, out: &mut [f64]) {
        let scale = self.sigma * self.dt.sqrt();
        for (x, o) in self.x.iter_mut().zip(out) {
            let n: f64 = rng.sample(StandardNormal);
            *x += self.theta * (0.0 - *x) * self.dt + scale * n;
            *o = *x;
        }
    }

    /// Back to rest (at every episode start).
    pub fn reset(&mut self) {
        self.x.fill(0.0);
    }

    /// The current value.
    pub fn state(&self) -> &[f64] {
        &self.x
    }

    /// The stationary variance of the discrete process.
    pub fn stationary_variance(&self) -> f64 {
        let a = 1.0 - self.theta * self.dt;
        self.sigma * self.sigma * self.dt / (1.0 - a * a)
    }
}

/// The noise added to the actor's action while collecting experience.
///
/// ```
/// use trainer::{config::NoiseKind, noise::ExplorationNoise};
/// use rand::SeedableRng;
/// let mut noise = ExplorationNoise::new(NoiseKind::None, 2, 0.1, 0.15, 0.01);
/// let mut out = [1.0, 1.0];
/// noise.sample(&mut rand_chacha::ChaCha8Rng::seed_from_u64(0), &mut out);
/// assert_eq!(out, [0.0, 0.0]);
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum ExplorationNoise {
    /// None.
    None,
    /// `N(0, sigma^2)` per component and step.
    Gaussian {
        /// Standard deviation.
        sigma: f64,
    },
    /// Ornstein-Uhlenbeck.
    OrnsteinUhlenbeck(OrnsteinUhlenbeck),
}

impl ExplorationNoise {
    /// The noise a configuration asks for.
    pub fn new(kind: NoiseKind, dim: usize, sigma: f64, theta: f64, dt: f64) -> Self {
        match kind {
            NoiseKind::None => ExplorationNoise::None,
            NoiseKind::Gaussian => ExplorationNoise::Gaussian { sigma },
            NoiseKind::Ou => {
                ExplorationNoise::OrnsteinUhlenbeck(OrnsteinUhlenbeck::new(dim, theta, sigma, dt))
            }
        }
    }

    /// Writes one noise sample per action component.
    pub fn sample(&mut self, rng: &mut impl Rng, out: &mut [f64]) {
        match self {
            ExplorationNoise::None => out.fill(0.0),
            ExplorationNoise::Gaussian { sigma } => {
                for o in out.iter_mut() {
                    let n: f64 = rng.sample(StandardNormal);
                    *o = *sigma * n;
                }
            }
            ExplorationNoise::OrnsteinUhlenbeck(ou) => ou.sample(rng, out),
        }
    }

    /// Resets any temporal state (at every episode start).
    pub fn reset(&mut self) {
        if let ExplorationNoise::OrnsteinUhlenbeck(ou) = self {
            ou.reset();
        }
    }
}

/// The exploration noise's scale at environment step `step`: `start` falling linearly to `end`
/// over the first `steps` steps, then `end` (DrQ-v2's `linear(init, final, duration)`
/// schedule, Yarats et al. 2021, utils.py); `start` throughout if `steps` is 0.
///
/// ```
/// use trainer::noise::linear_schedule;
/// assert_eq!(linear_schedule(1.0, 0.1, 100, 0), 1.0);
/// assert!((linear_schedule(1.0, 0.1, 100, 50) - 0.55).abs() < 1e-12);
/// assert_eq!(linear_schedule(1.0, 0.1, 100, 250), 0.1);
/// assert_eq!(linear_schedule(1.0, 0.1, 0, 250), 1.0);
/// ```
pub fn linear_schedule(start: f64, end: f64, steps: u64, step: u64) -> f64 {
    match steps {
        0 => start,
        _ if step >= steps => end,
        _ => start + (end - start) * (step as f64 / steps as f64),
    }
}
