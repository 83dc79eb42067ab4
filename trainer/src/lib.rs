//! The host side: DDPG (Lillicrap et al. 2015) with TD3's fixes as switches, trained on the
//! `envs` plants, and the `trainer` command that trains, evaluates and replays policies.
//!
//! Not here: anything that runs on the microcontroller (`policy-core`, `firmware`), or the
//! firmware simulator (`firmware-sim`).
//!
//! The pieces, in the order a run uses them: [`config`] (presets, TOML, flags),
//! [`environment`] (what a run steps: `envs` plants, their cameras ([`pixels`]), Gymnasium,
//! registered plants), [`train`]
//! (the loop, run folder, checkpoints), [`agent`] (the update, Algorithm 1), [`nn`] (layers
//! with explicit backward passes, Adam, soft updates), [`threads`] (how an update uses two
//! cores), [`replay`], [`noise`], [`obs_norm`],
//! [`eval`], [`plot`], [`q_estimates`] (the critic against observed returns), [`compare`] (runs
//! side by side), [`sweep`] (many runs, locally or on Slurm), [`stats`] and [`report`]
//! (results across seeds), [`rollout`] for replaying actions through an environment, and
//! [`ilqg`] and [`baseline`], the planner and random policy DDPG's scores are normalised by.
//!
//! ```
//! use trainer::{agent::Agent, config::Config, replay::Batch};
//! let cfg = Config::preset(trainer::config::Preset::Tiny);
//! let mut agent = Agent::new(&cfg, 3, 1);
//! let stats = agent.update(&Batch::new(cfg.batch_size, 3, 1));
//! assert!(stats.critic_loss.is_finite());
//! let mut action = [0.0f32];
//! agent.act(&[1.0, 0.0, 0.0], &mut action);
//! assert!(action[0].abs() <= 1.0);
//! ```

pub mod agent;
pub mod augment;
pub mod baseline;
pub mod cli;
pub mod compare;
pub mod config;
pub mod deployed;
pub mod environment;
pub mod eval;
pub mod export;
pub mod ilqg;
pub mod nn;
pub mod noise;
pub mod obs_norm;
pub mod pixels;
pub mod plot;
pub mod q_estimates;
pub mod replay;
pub mod report;
pub mod rollout;
pub mod stats;
pub mod sweep;
pub mod threads;
pub mod train;
