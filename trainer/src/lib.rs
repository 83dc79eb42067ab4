//! The host side: DDPG (with TD3's fixes as switches) trained on the `envs` plants, and the
//! `trainer` command that trains, evaluates, exports and replays policies.
//!
//! Not here: anything that runs on the microcontroller (`policy-core`, `firmware`), or the
//! firmware simulator (`firmware-sim`).
//!
//! ```
//! use trainer::rollout::{Reset, rollout};
//! let mut csv = Vec::new();
//! rollout("pendulum".parse().unwrap(), Reset::Seed(0), &[vec![0.0]], &mut csv).unwrap();
//! let text = String::from_utf8(csv).unwrap();
//! assert!(text.starts_with("t,action0,obs0,obs1,obs2,reward,terminated,truncated\n-1,"));
//! ```

pub mod agent;
pub mod atomic;
pub mod config;
pub mod eval;
pub mod nn;
pub mod noise;
pub mod obs_norm;
pub mod plot;
pub mod replay;
pub mod rollout;
pub mod train;
