//! Training configuration: presets, a TOML file and command-line flags, layered in that order
//! (later wins), validated with errors that name the field, and saved with every run.
//!
//! | preset | source | nets | batch | noise | lr (actor / critic) | tau | gamma |
//! | --- | --- | --- | --- | --- | --- | --- | --- |
//! | `paper` | Lillicrap et al. 2015, supplement 7 | 400-300, batch norm | 64 | OU 0.15 / 0.2 | 1e-4 / 1e-3, L2 1e-2 | 0.001 | 0.99 |
//! | `zoo` | RL-Zoo `Pendulum-v1` DDPG | 400-300 | 256 | Gaussian 0.1 | 1e-3 / 1e-3 | 0.005 | 0.98 |
//! | `tiny` | MCU-sized actors (RLtools' Pendulum setting; action at the critic's input) | 64-64 | 100 | Gaussian 0.1 | 1e-3 / 1e-3 | 0.005 | 0.99 |
//!
//! ```
//! use trainer::config::{Config, Overrides};
//! let cfg = Config::resolve("zoo", None, &Overrides { steps: Some(500), ..Default::default() }).unwrap();
//! assert_eq!((cfg.batch_size, cfg.steps, cfg.gamma), (256, 500, 0.98));
//! ```

use serde::{Deserialize, Serialize};
use std::path::Path;

/// The learning algorithm: DDPG, or TD3 (DDPG with its three fixes switched on).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Algo {
    /// Lillicrap et al. 2015.
    Ddpg,
    /// Fujimoto et al. 2018: twin critics, delayed actor and target updates, target smoothing.
    Td3,
}

/// Exploration noise added to the actor's action while collecting experience.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum NoiseKind {
    /// Ornstein-Uhlenbeck: `x += theta (0 - x) dt + sigma sqrt(dt) N(0, 1)`.
    Ou,
    /// Independent Gaussian `N(0, sigma^2)` per step.
    Gaussian,
    /// No noise.
    None,
}

/// Every setting of a training run. Field docs say the unit; presets give the values.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Environment name (`pendulum`, `mountain-car`, `cartpole-swingup`, `reacher`).
    pub env: String,
    /// The preset this configuration started from.
    pub preset: String,
    /// `ddpg` or `td3`.
    pub algo: Algo,
    /// Seed of everything random in the run.
    pub seed: u64,
    /// Environment steps to train for.
    pub steps: u64,
    /// Actor hidden layer widths.
    pub actor_hidden: Vec<usize>,
    /// Critic hidden layer widths.
    pub critic_hidden: Vec<usize>,
    /// Hidden layer the action enters the critic at: 1 (the second, as in the paper) or 0.
    pub critic_action_layer: usize,
    /// Batch norm on the state input, the actor's layers and the critic's layers before the action.
    pub batch_norm: bool,
    /// Batch norm running-statistics momentum (PyTorch's convention).
    pub bn_momentum: f64,
    /// Slow target networks (off: the paper's ablation, targets are the online networks).
    pub target_networks: bool,
    /// Actor learning rate (Adam).
    pub actor_lr: f64,
    /// Critic learning rate (Adam).
    pub critic_lr: f64,
    /// Critic L2 penalty `critic_l2 / 2 * |W|^2` on weights, added to the loss.
    pub critic_l2: f64,
    /// Whether the L2 penalty also covers the critic's output layer (the paper does not say;
    /// rllab's DDPG penalises every weight, OpenAI Baselines' leaves the output layer out).
    #[serde(default = "penalise_output")]
    pub critic_l2_output: bool,
    /// Polyak averaging rate of the target networks.
    pub tau: f64,
    /// Discount factor.
    pub gamma: f64,
    /// Minibatch size.
    pub batch_size: usize,
    /// Replay buffer capacity, transitions.
    pub buffer_size: usize,
    /// Steps of uniform random actions before learning starts.
    pub learning_starts: u64,
    /// Environment steps between rounds of updates.
    pub train_freq: u64,
    /// Gradient updates per round.
    pub gradient_steps: u64,
    /// Exploration noise kind.
    pub noise: NoiseKind,
    /// Exploration noise scale, in units of the action half-range.
    pub noise_sigma: f64,
    /// Ornstein-Uhlenbeck mean reversion rate.
    pub ou_theta: f64,
    /// Ornstein-Uhlenbeck time step.
    pub ou_dt: f64,
    /// TD3: two critics, the target takes their minimum.
    pub twin_critics: bool,
    /// TD3: critic updates per actor and target update (1 = DDPG).
    pub policy_delay: u64,
    /// TD3: std of the noise on the target action (0 = off), in action half-ranges.
    pub target_policy_noise: f64,
    /// TD3: clip of that noise.
    pub target_noise_clip: f64,
    /// Normalise observations with running statistics (they travel with the policy).
    pub obs_norm: bool,
    /// Environment steps between evaluations (0 = only at the end).
    pub eval_freq: u64,
    /// Episodes per evaluation.
    pub eval_episodes: u32,
    /// Environment steps between checkpoints (0 = only at the end).
    pub checkpoint_freq: u64,
    /// Stop once an evaluation's mean return reaches this.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stop_reward_threshold: Option<f64>,
}

/// Runs saved before `critic_l2_output` existed penalised every weight.
fn penalise_output() -> bool {
    true
}

/// One flag per [`Config`] field; set ones override the preset and the TOML file.
#[derive(Clone, Debug, Default, Serialize, clap::Args)]
pub struct Overrides {
    /// Environment: pendulum, mountain-car, cartpole-swingup, reacher.
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub env: Option<String>,
    /// ddpg or td3 (td3 switches on twin critics, policy delay 2 and target smoothing).
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub algo: Option<Algo>,
    /// Seed of everything random in the run.
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// Environment steps to train for.
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub steps: Option<u64>,
    /// Actor hidden widths, e.g. 64,64.
    #[arg(long, value_delimiter = ',')]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub actor_hidden: Option<Vec<usize>>,
    /// Critic hidden widths, e.g. 400,300.
    #[arg(long, value_delimiter = ',')]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub critic_hidden: Option<Vec<usize>>,
    /// Hidden layer the action enters the critic at (1: the paper's; 0: with the state).
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub critic_action_layer: Option<usize>,
    /// Batch norm (true/false).
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub batch_norm: Option<bool>,
    /// Batch norm running-statistics momentum.
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bn_momentum: Option<f64>,
    /// Slow target networks (false: the paper's ablation).
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub target_networks: Option<bool>,
    /// Actor learning rate.
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub actor_lr: Option<f64>,
    /// Critic learning rate.
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub critic_lr: Option<f64>,
    /// Critic L2 penalty on weights.
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub critic_l2: Option<f64>,
    /// Whether the L2 penalty covers the critic's output layer too (true/false).
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub critic_l2_output: Option<bool>,
    /// Target network averaging rate.
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tau: Option<f64>,
    /// Discount factor.
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gamma: Option<f64>,
    /// Minibatch size.
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub batch_size: Option<usize>,
    /// Replay buffer capacity.
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub buffer_size: Option<usize>,
    /// Random-action steps before learning.
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub learning_starts: Option<u64>,
    /// Environment steps between update rounds.
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub train_freq: Option<u64>,
    /// Updates per round.
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gradient_steps: Option<u64>,
    /// Exploration noise: ou, gaussian or none.
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub noise: Option<NoiseKind>,
    /// Exploration noise scale (action half-ranges).
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub noise_sigma: Option<f64>,
    /// Ornstein-Uhlenbeck theta.
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ou_theta: Option<f64>,
    /// Ornstein-Uhlenbeck dt.
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ou_dt: Option<f64>,
    /// TD3 twin critics.
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub twin_critics: Option<bool>,
    /// TD3 policy delay.
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub policy_delay: Option<u64>,
    /// TD3 target policy noise (0 = off).
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub target_policy_noise: Option<f64>,
    /// TD3 target noise clip.
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub target_noise_clip: Option<f64>,
    /// Running observation normalisation.
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub obs_norm: Option<bool>,
    /// Steps between evaluations (0 = only at the end).
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub eval_freq: Option<u64>,
    /// Episodes per evaluation.
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub eval_episodes: Option<u32>,
    /// Steps between checkpoints (0 = only at the end).
    #[arg(long)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub checkpoint_freq: Option<u64>,
    /// Stop when an evaluation's mean return reaches this.
    #[arg(long, allow_hyphen_values = true)]
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stop_reward_threshold: Option<f64>,
}

impl Overrides {
    /// The flags that were given, by field name.
    ///
    /// ```
    /// let o = trainer::config::Overrides { seed: Some(3), ..Default::default() };
    /// assert_eq!(o.given(), vec!["seed".to_string()]);
    /// ```
    pub fn given(&self) -> Vec<String> {
        toml::Table::try_from(self)
            .map(|t| t.keys().cloned().collect())
            .unwrap_or_default()
    }
}

/// Why a configuration was refused.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// No preset of that name.
    #[error("unknown preset '{0}'; expected one of paper, zoo, tiny")]
    UnknownPreset(String),
    /// The TOML file could not be read.
    #[error("{path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// The reason.
        source: std::io::Error,
    },
    /// The TOML is malformed, or names an unknown field, or a value has the wrong type.
    #[error("{0}")]
    Toml(String),
    /// A value is out of range.
    #[error("config field `{field}`: {reason}")]
    Invalid {
        /// The field.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
}

impl Config {
    /// A preset's configuration for Pendulum.
    ///
    /// ```
    /// let paper = trainer::config::Config::preset("paper").unwrap();
    /// assert!(paper.batch_norm && paper.tau == 0.001);
    /// ```
    pub fn preset(name: &str) -> Result<Config, ConfigError> {
        let zoo = Config {
            env: "pendulum".into(),
            preset: "zoo".into(),
            algo: Algo::Ddpg,
            seed: 0,
            steps: 20_000,
            actor_hidden: vec![400, 300],
            critic_hidden: vec![400, 300],
            critic_action_layer: 1,
            batch_norm: false,
            bn_momentum: 0.1,
            target_networks: true,
            actor_lr: 1e-3,
            critic_lr: 1e-3,
            critic_l2: 0.0,
            critic_l2_output: true,
            tau: 0.005,
            gamma: 0.98,
            batch_size: 256,
            buffer_size: 200_000,
            learning_starts: 10_000,
            train_freq: 1,
            gradient_steps: 1,
            noise: NoiseKind::Gaussian,
            noise_sigma: 0.1,
            ou_theta: 0.15,
            ou_dt: 1e-2,
            twin_critics: false,
            policy_delay: 1,
            target_policy_noise: 0.0,
            target_noise_clip: 0.5,
            obs_norm: false,
            eval_freq: 5_000,
            eval_episodes: 10,
            checkpoint_freq: 5_000,
            stop_reward_threshold: None,
        };
        match name {
            "zoo" => Ok(zoo),
            "paper" => Ok(Config {
                preset: "paper".into(),
                steps: 100_000,
                batch_norm: true,
                actor_lr: 1e-4,
                critic_lr: 1e-3,
                critic_l2: 1e-2,
                tau: 1e-3,
                gamma: 0.99,
                batch_size: 64,
                buffer_size: 1_000_000,
                // Not stated in the paper; enough random steps to fill several minibatches.
                learning_starts: 1_000,
                noise: NoiseKind::Ou,
                noise_sigma: 0.2,
                ou_theta: 0.15,
                // The discrete process the paper's implementations use: x += theta (mu - x) + sigma N.
                ou_dt: 1.0,
                ..zoo
            }),
            "tiny" => Ok(Config {
                preset: "tiny".into(),
                steps: 10_000,
                actor_hidden: vec![64, 64],
                critic_hidden: vec![64, 64],
                // RLtools' Pendulum TD3 setting: the action enters with the state, and
                // learning starts after one batch of random steps.
                critic_action_layer: 0,
                gamma: 0.99,
                batch_size: 100,
                buffer_size: 500_000,
                learning_starts: 100,
                ..zoo
            }),
            other => Err(ConfigError::UnknownPreset(other.to_string())),
        }
    }

    /// Layers the preset, the TOML file (if any) and the flags, then validates.
    /// `--algo td3` (from the file or a flag) first switches on TD3's three fixes, which
    /// explicit fields may then override.
    pub fn resolve(
        preset: &str,
        file: Option<&Path>,
        overrides: &Overrides,
    ) -> Result<Config, ConfigError> {
        let base = Config::preset(preset)?;
        let mut table =
            toml::Table::try_from(&base).map_err(|e| ConfigError::Toml(e.to_string()))?;
        let file_table = match file {
            Some(path) => {
                let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
                    path: path.display().to_string(),
                    source,
                })?;
                text.parse::<toml::Table>().map_err(|e| {
                    ConfigError::Toml(format!("{}: {}", path.display(), e.message()))
                })?
            }
            None => toml::Table::new(),
        };
        let flag_table =
            toml::Table::try_from(overrides).map_err(|e| ConfigError::Toml(e.to_string()))?;
        let algo = flag_table
            .get("algo")
            .or_else(|| file_table.get("algo"))
            .and_then(|v| v.as_str());
        if algo == Some("td3") {
            table.insert("twin_critics".into(), true.into());
            table.insert("policy_delay".into(), 2.into());
            table.insert("target_policy_noise".into(), 0.2.into());
            table.insert("target_noise_clip".into(), 0.5.into());
        }
        table.extend(file_table);
        table.extend(flag_table);
        let config: Config = table.try_into().map_err(|e: toml::de::Error| {
            ConfigError::Toml(match file {
                Some(p) => format!("{}: {}", p.display(), e.message()),
                None => e.message().to_string(),
            })
        })?;
        config.validate()?;
        Ok(config)
    }

    /// Checks every value's range.
    ///
    /// ```
    /// let mut c = trainer::config::Config::preset("zoo").unwrap();
    /// c.actor_lr = -1.0;
    /// assert!(c.validate().unwrap_err().to_string().contains("`actor_lr`"));
    /// ```
    pub fn validate(&self) -> Result<(), ConfigError> {
        fn bad(field: &'static str, reason: String) -> Result<(), ConfigError> {
            Err(ConfigError::Invalid { field, reason })
        }
        if self.env.parse::<envs::EnvId>().is_err() {
            return bad("env", format!("'{}': {}", self.env, envs::UnknownEnv));
        }
        for (field, v) in [
            ("actor_lr", self.actor_lr),
            ("critic_lr", self.critic_lr),
            ("ou_dt", self.ou_dt),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, format!("must be positive and finite, got {v}"));
            }
        }
        for (field, v) in [
            ("critic_l2", self.critic_l2),
            ("noise_sigma", self.noise_sigma),
            ("ou_theta", self.ou_theta),
            ("target_policy_noise", self.target_policy_noise),
            ("target_noise_clip", self.target_noise_clip),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(
                    field,
                    format!("must be zero or positive and finite, got {v}"),
                );
            }
        }
        if !(self.tau > 0.0 && self.tau <= 1.0) {
            return bad("tau", format!("must be in (0, 1], got {}", self.tau));
        }
        if !(self.bn_momentum > 0.0 && self.bn_momentum <= 1.0) {
            return bad(
                "bn_momentum",
                format!("must be in (0, 1], got {}", self.bn_momentum),
            );
        }
        if !(self.gamma >= 0.0 && self.gamma < 1.0) {
            return bad("gamma", format!("must be in [0, 1), got {}", self.gamma));
        }
        if self.steps == 0 {
            return bad("steps", "must be at least 1".into());
        }
        let min_batch = if self.batch_norm { 2 } else { 1 };
        if self.batch_size < min_batch {
            return bad(
                "batch_size",
                format!(
                    "must be at least {min_batch} (batch norm needs two samples), got {}",
                    self.batch_size
                ),
            );
        }
        if self.batch_size > self.buffer_size {
            return bad(
                "batch_size",
                format!(
                    "{} is larger than buffer_size {}",
                    self.batch_size, self.buffer_size
                ),
            );
        }
        for (field, hidden, min_layers) in [
            ("actor_hidden", &self.actor_hidden, 1),
            (
                "critic_hidden",
                &self.critic_hidden,
                self.critic_action_layer + 1,
            ),
        ] {
            if hidden.len() < min_layers || hidden.contains(&0) {
                return bad(
                    field,
                    format!(
                        "needs at least {min_layers} layer(s) of nonzero width, got {hidden:?}"
                    ),
                );
            }
        }
        for (field, v) in [
            ("train_freq", self.train_freq),
            ("gradient_steps", self.gradient_steps),
            ("policy_delay", self.policy_delay),
        ] {
            if v == 0 {
                return bad(field, "must be at least 1".into());
            }
        }
        if self.eval_episodes == 0 {
            return bad("eval_episodes", "must be at least 1".into());
        }
        if self.stop_reward_threshold.is_some_and(|t| !t.is_finite()) {
            return bad("stop_reward_threshold", "must be finite".into());
        }
        Ok(())
    }

    /// The environment.
    pub fn env_id(&self) -> envs::EnvId {
        self.env.parse().expect("validated")
    }

    /// The configuration as TOML, as saved in a run's `config.toml`.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a Config always serialises")
    }

    /// Reads a run's `config.toml` (a complete configuration, validated).
    pub fn from_toml(text: &str) -> Result<Config, ConfigError> {
        let c: Config =
            toml::from_str(text).map_err(|e| ConfigError::Toml(e.message().to_string()))?;
        c.validate()?;
        Ok(c)
    }
}
