//! Training configuration: presets, a TOML file and command-line flags, layered in that order
//! (later wins), validated with errors that name the field, and saved with every run.
//!
//! | preset | source | nets | batch | noise | lr (actor / critic) | tau | gamma |
//! | --- | --- | --- | --- | --- | --- | --- | --- |
//! | `paper` | Lillicrap et al. 2015, supplement 7; one deviation, a reward scale per environment ([`paper_reward_scale`]) | 400-300, batch norm | 64 | OU 0.15 / 0.2 | 1e-4 / 1e-3, L2 1e-2 | 0.001 | 0.99 |
//! | `zoo` | RL-Zoo `Pendulum-v1` DDPG | 400-300 | 256 | Gaussian 0.1 | 1e-3 / 1e-3 | 0.005 | 0.98 |
//! | `tiny` | MCU-sized actors (RLtools' Pendulum setting; action at the critic's input) | 64-64 | 100 | Gaussian 0.1 | 1e-3 / 1e-3 | 0.005 | 0.99 |
//! | `fujimoto` | Fujimoto et al. 2018 (TD3), section 6.1: "our DDPG", and with `--algo td3` TD3 itself; 10k random start steps, action at the critic's input, PyTorch's fan-in output initialisation | 400-300 | 100 | Gaussian 0.1 | 1e-3 / 1e-3 | 0.005 | 0.99 |
//! | `pixels` | Lillicrap et al. 2015, section 7: the `paper` preset on 3 stacked 64x64 frames, action repeat 3 | three 3x3 convolutions of 32 filters per network, then 200-200, batch norm | 16 | OU 0.15 / 0.2 | 1e-4 / 1e-3, L2 1e-2 | 0.001 | 0.99 |
//! | `drq` | Yarats et al. 2021 (DrQ-v2), cfgs/config.yaml and drqv2.py: shared encoder, shifts of 4 pixels, 3-step returns, twin critics, action repeat per task ([`drq_task`]), rewards in `[0, 1]` ([`drq_reward_scale`]) | the same convolutions, shared, a 50-wide layer-norm trunk, then 200-200 | 256 | Gaussian 1.0 to 0.1 | 1e-4 / 1e-4 | 0.01 | 0.99 |
//!
//! Each field is declared once, in [`config_fields!`]'s list: the same doc comment is its TOML
//! documentation and its `--help` line, and the macro makes both [`Config`] (every field)
//! and [`Overrides`] (one optional flag per field).
//!
//! ```
//! use trainer::config::{Config, Overrides, Preset};
//! let flags = Overrides { preset: Some(Preset::Tiny), steps: Some(500), ..Default::default() };
//! let cfg = Config::resolve(None, &flags).unwrap();
//! assert_eq!((cfg.batch_size, cfg.steps, cfg.actor_hidden.as_slice()), (100, 500, &[64, 64][..]));
//! ```

use crate::environment::{EnvFailure, EnvName};
use crate::pixels::PixelTask;
use envs::{EnvId, Spec};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The starting point of a configuration (see the table above).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Preset {
    /// Lillicrap et al. 2015: 400-300 with batch norm, OU noise, tau 0.001, batch 64, and a
    /// reward scale per environment ([`paper_reward_scale`]).
    Paper,
    /// RL-Zoo's Pendulum-v1 DDPG settings: 400-300, batch 256.
    Zoo,
    /// 64-64 actors small enough for the MCU (RLtools' Pendulum setting).
    Tiny,
    /// The TD3 paper's settings for its MuJoCo tasks: "our DDPG", or TD3 with `--algo td3`.
    Fujimoto,
    /// The `paper` preset's pixel networks (Lillicrap et al. 2015, section 7): on
    /// `pixels:pendulum`, 200-200 fully connected layers behind the convolutions, batch 16.
    Pixels,
    /// DDPG with DrQ-v2's changes for pixels (Yarats et al. 2021, cfgs/config.yaml and
    /// drqv2.py): one encoder shared by the actor and the twin critics and trained by the
    /// critics only, random shifts of 4 pixels, clipped double Q with clipped target noise,
    /// exploration noise falling from 1.0 to 0.1, learning rates 1e-4, batch 256, rewards
    /// scaled into DeepMind Control's range ([`drq_reward_scale`]); the paper's
    /// encoder and 200-200 heads, so that the policy still fits a Cortex-M4F.
    Drq,
}

impl Preset {
    /// The lowercase name, as in files and flags.
    ///
    /// ```
    /// assert_eq!(trainer::config::Preset::Paper.name(), "paper");
    /// ```
    pub fn name(self) -> &'static str {
        match self {
            Preset::Paper => "paper",
            Preset::Zoo => "zoo",
            Preset::Tiny => "tiny",
            Preset::Fujimoto => "fujimoto",
            Preset::Pixels => "pixels",
            Preset::Drq => "drq",
        }
    }
}

/// The `paper` preset's reward scale on cartpole swing-up, measured (BENCHMARKS.md, "The
/// `paper` preset and the paper's ablations"): at 1 the critic's L2 of 1e-2 outweighs the
/// Bellman loss of rewards in [0, 1] per step and the preset does not learn the swing-up.
pub const PAPER_CARTPOLE_REWARD_SCALE: f64 = 100.0;

/// The `paper` preset's reward scale on an environment, the one setting of that preset that is
/// not the paper's: rllab's per-task `scale_reward` (Duan et al. 2016 tuned it for DDPG). It is
/// 1, the paper's unscaled rewards, except on cartpole swing-up
/// ([`PAPER_CARTPOLE_REWARD_SCALE`]); `--reward-scale` or a file's `reward_scale` goes over it.
///
/// ```
/// use envs::EnvId;
/// use trainer::config::{paper_reward_scale, PAPER_CARTPOLE_REWARD_SCALE};
/// use trainer::environment::EnvName;
/// assert_eq!(paper_reward_scale(&EnvName::Native(EnvId::Pendulum)), 1.0);
/// let cartpole = EnvName::Native(EnvId::CartpoleSwingup);
/// assert_eq!(paper_reward_scale(&cartpole), PAPER_CARTPOLE_REWARD_SCALE);
/// ```
pub fn paper_reward_scale(env: &EnvName) -> f64 {
    match env.plant() {
        Some(EnvId::CartpoleSwingup) => PAPER_CARTPOLE_REWARD_SCALE,
        _ => 1.0,
    }
}

/// The `drq` preset's reward scale on an environment: DrQ-v2's learning rate of 1e-4 is tuned
/// for DeepMind Control's rewards, in `[0, 1]` per step, so the pendulum's cost of up to
/// [`envs::pendulum::MAX_STEP_COST`] per step and the reacher's of up to
/// [`envs::reacher::MAX_STEP_COST`] are scaled into `[-1, 0]`; cartpole's rewards are DMC's
/// already, and mountain car keeps its own (1). Unscaled, the pendulum's values reach the
/// hundreds, which the critic's steps of 1e-4 take thousands of updates to follow, and the
/// actor saturates at one end meanwhile; the reacher's actor saturates at both actions' bounds
/// (BENCHMARKS.md, "The `drq` preset"). `--reward-scale` or a file's `reward_scale` goes over
/// it.
///
/// ```
/// use trainer::config::drq_reward_scale;
/// let pendulum = drq_reward_scale(&"pixels:pendulum".parse().unwrap());
/// assert!((pendulum - 1.0 / envs::pendulum::MAX_STEP_COST).abs() < 1e-15);
/// let reacher = drq_reward_scale(&"pixels:reacher".parse().unwrap());
/// assert!((reacher - 1.0 / 2.41).abs() < 1e-15);
/// assert_eq!(drq_reward_scale(&"pixels:cartpole-swingup".parse().unwrap()), 1.0);
/// ```
pub fn drq_reward_scale(env: &EnvName) -> f64 {
    match env.plant() {
        Some(EnvId::Pendulum) => 1.0 / envs::pendulum::MAX_STEP_COST,
        Some(EnvId::Reacher) => 1.0 / envs::reacher::MAX_STEP_COST,
        _ => 1.0,
    }
}

/// The `drq` preset's action repeat on a plant where its name gives none: DrQ's and PlaNet's
/// per task (Kostrikov et al. 2020, table 3; Hafner et al. 2019): 8 on cartpole swing-up, 4 on
/// reacher; the paper's 3 elsewhere (DrQ-v2's 2 at DeepMind Control's 0.02 s pendulum step is
/// 0.04 s an action, near one of our 0.05 s steps; 3 keeps the `pixels` preset's time base).
///
/// ```
/// use trainer::config::{Config, Overrides, Preset};
/// let flags = |env: &str| Overrides {
///     preset: Some(Preset::Drq),
///     env: Some(env.parse().unwrap()),
///     ..Default::default()
/// };
/// let cfg = Config::resolve(None, &flags("pixels:cartpole-swingup")).unwrap();
/// assert_eq!(cfg.env.to_string(), "pixels:cartpole-swingup@8");
/// let cfg = Config::resolve(None, &flags("pixels:cartpole-swingup@2")).unwrap();
/// assert_eq!(cfg.env.to_string(), "pixels:cartpole-swingup@2");
/// ```
pub fn drq_task(plant: EnvId) -> PixelTask {
    let repeat = match plant {
        EnvId::CartpoleSwingup => Some(8),
        EnvId::Reacher => Some(4),
        EnvId::Pendulum | EnvId::MountainCar => None,
    };
    repeat
        .and_then(|r| PixelTask::with_repeat(plant, r))
        .unwrap_or(PixelTask::paper(plant))
}

/// One-step returns: the default of configuration files from before `n_step`.
fn one_step() -> usize {
    1
}

/// Parses `--env`: a plant's name or `gym:<id>`.
/// A deployment to train through ([`Config::deployment`]): the scenario as named and its TOML
/// text, or none.
///
/// ```
/// use trainer::config::Deployment;
/// let d: Deployment = "pendulum".parse().unwrap();
/// assert!(!d.is_none() && d.source() == Some("pendulum"));
/// assert!("none".parse::<Deployment>().unwrap().is_none());
/// assert!("no-such-scenario".parse::<Deployment>().is_err());
/// #[derive(serde::Deserialize)]
/// struct Case { deployment: Deployment }
/// let case: Case = toml::from_str("deployment = \"pendulum\"").unwrap();
/// assert_eq!(case.deployment, d);
/// ```
///
/// In a TOML file (a sweep's case, a `--config`) it is written as the name or path, as on the
/// command line; a run's own config.toml holds the scenario's text.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Deployment(Option<DeploymentScenario>);

impl Serialize for Deployment {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match &self.0 {
            Some(kept) => kept.serialize(s),
            None => s.serialize_str("none"),
        }
    }
}

impl<'de> Deserialize<'de> for Deployment {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Written {
            Named(String),
            Kept(DeploymentScenario),
        }
        match Written::deserialize(d)? {
            Written::Named(name) => name.parse().map_err(serde::de::Error::custom),
            Written::Kept(kept) => Ok(Deployment(Some(kept))),
        }
    }
}

/// A scenario as `--deployment` named it, with its text.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DeploymentScenario {
    /// What was named: a built-in scenario or a file.
    pub source: String,
    /// The scenario's TOML text.
    pub scenario: String,
}

impl Deployment {
    /// Whether the run trains on the plant itself.
    pub fn is_none(&self) -> bool {
        self.0.is_none()
    }

    /// The scenario as named, if any.
    pub fn source(&self) -> Option<&str> {
        self.0.as_ref().map(|d| d.source.as_str())
    }
}

impl std::str::FromStr for Deployment {
    type Err = crate::deployed::DeployedError;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        if text == "none" {
            return Ok(Deployment(None));
        }
        let task = crate::deployed::DeployedTraining::load(text)?;
        Ok(Deployment(Some(DeploymentScenario {
            source: task.source,
            scenario: task.scenario,
        })))
    }
}

fn parse_deployment(text: &str) -> Result<Deployment, String> {
    text.parse()
        .map_err(|e: crate::deployed::DeployedError| e.to_string())
}

fn yes() -> bool {
    true
}

fn default_correction_penalty() -> f64 {
    crate::deployed::DEFAULT_CORRECTION_PENALTY
}

fn parse_env(text: &str) -> Result<EnvName, String> {
    text.parse()
        .map_err(|e: crate::environment::EnvFailure| e.to_string())
}

/// The learning algorithm: DDPG, or TD3 (DDPG with its three fixes switched on).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Algo {
    /// Lillicrap et al. 2015.
    Ddpg,
    /// Fujimoto et al. 2018: twin critics, delayed actor and target updates, target smoothing.
    Td3,
}

impl Algo {
    /// The lowercase name, as in files and flags.
    ///
    /// ```
    /// assert_eq!(trainer::config::Algo::Td3.name(), "td3");
    /// ```
    pub fn name(self) -> &'static str {
        match self {
            Algo::Ddpg => "ddpg",
            Algo::Td3 => "td3",
        }
    }
}

/// How the actor's and critic's output layers start.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum OutputInit {
    /// Uniform in `+-3e-3` (Lillicrap et al. 2015, supplement 7).
    Paper,
    /// Uniform in `+-1/sqrt(fan_in)` like the hidden layers: PyTorch's default, which TD3's
    /// reference code and Stable-Baselines3 use.
    FanIn,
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

/// Declares every configuration field once: `Config` gets it as is, `Overrides` as an
/// optional `--flag` with the same doc comment. `#[arg(...)]` adds clap settings to the flag,
/// `#[serde(...)]` serde settings to the field.
macro_rules! config_fields {
    ($(
        $(#[doc = $doc:literal])*
        $(#[arg($($arg:tt)*)])?
        $(#[serde($($serde:tt)*)])?
        $name:ident: $ty:ty,
    )*) => {
        /// Every setting of a training run. Field docs say the unit; presets give the values.
        #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
        #[serde(deny_unknown_fields)]
        pub struct Config {
            $(
                $(#[doc = $doc])*
                $(#[serde($($serde)*)])?
                pub $name: $ty,
            )*
        }

        /// One flag per [`Config`] field; those given override the preset and the TOML file.
        #[derive(Clone, Debug, Default, Serialize, clap::Args)]
        pub struct Overrides {
            $(
                $(#[doc = $doc])*
                #[arg(long $(, $($arg)*)?)]
                #[serde(skip_serializing_if = "Option::is_none")]
                pub $name: Option<$ty>,
            )*
        }
    };
}

config_fields! {
    /// Environment to train on: pendulum, mountain-car, cartpole-swingup, reacher,
    /// pixels:<one of them> (seen through its camera: the last 3 frames of 64x64 RGB, each
    /// action held for 3 plant steps; pixels:<plant>@<n> holds it for n, 1 to 8; the drq
    /// preset holds it for 8 on cartpole-swingup and 4 on reacher unless @<n> says otherwise),
    /// a plant the program registered, or gym:<id> for a
    /// Gymnasium environment (e.g. gym:HalfCheetah-v5; needs the trainer built with the gym
    /// feature).
    #[arg(value_parser = parse_env)]
    env: EnvName,
    /// Preset the settings start from: paper (Lillicrap et al. 2015, with a reward scale per
    /// environment, which --print-config shows), zoo (RL-Zoo's
    /// Pendulum-v1 DDPG, the default), tiny (64-64 actors for the MCU), fujimoto (the TD3
    /// paper's MuJoCo settings: its "our DDPG", and TD3 with --algo td3), pixels (the paper's
    /// pixel networks and batch 16, on pixels:pendulum), drq (DDPG with DrQ-v2's changes, on
    /// pixels:pendulum, with a reward scale per environment).
    #[arg(value_enum)]
    preset: Preset,
    /// Algorithm: ddpg, or td3 (switches on twin critics, policy delay 2 and target smoothing,
    /// which explicit fields may override).
    #[arg(value_enum)]
    algo: Algo,
    /// Seed of everything random in the run (0 to 2^63 - 1: config.toml holds it as a TOML
    /// integer).
    #[arg(value_parser = clap::value_parser!(u64).range(..=i64::MAX as u64))]
    seed: u64,
    /// Environment steps to train for (on a pixels: task each is 3 plant steps).
    steps: u64,
    /// Actor hidden layer widths, e.g. 64,64.
    #[arg(value_delimiter = ',')]
    actor_hidden: Vec<usize>,
    /// Critic hidden layer widths, e.g. 400,300.
    #[arg(value_delimiter = ',')]
    critic_hidden: Vec<usize>,
    /// Hidden layer the action enters the critic at: 1 (the second, as in the paper) or 0
    /// (with the state).
    critic_action_layer: usize,
    /// DrQ-v2's trunk (Yarats et al. 2021, drqv2.py): this many features (Linear, layer norm,
    /// tanh) as the first layer of the actor and of each critic, in front of their hidden
    /// layers, so that the heads read bounded, normalised features whatever the encoder's
    /// scale (0: none, as in the paper; DrQ-v2 uses 50).
    #[serde(default)]
    trunk: usize,
    /// Batch norm on the state input, the actor's layers and the critic's layers before the
    /// action (true/false).
    batch_norm: bool,
    /// Output layers' initialisation: paper (uniform +-3e-3) or fan-in (+-1/sqrt(fan_in),
    /// PyTorch's default, as TD3's code and SB3 have it).
    #[arg(value_enum)]
    output_init: OutputInit,
    /// Batch norm running-statistics momentum (PyTorch's convention).
    bn_momentum: f64,
    /// Slow target networks (false: the paper's ablation, targets are the online networks).
    target_networks: bool,
    /// Actor learning rate (Adam).
    actor_lr: f64,
    /// Critic learning rate (Adam).
    critic_lr: f64,
    /// Critic L2 penalty `critic_l2 / 2 * |W|^2` on weights, added to the loss.
    critic_l2: f64,
    /// Whether the L2 penalty also covers the critic's output layer (true/false; the paper
    /// does not say: rllab's DDPG penalises every weight, OpenAI Baselines' leaves the output
    /// layer out).
    critic_l2_output: bool,
    /// Polyak averaging rate of the target networks.
    tau: f64,
    /// Discount factor.
    gamma: f64,
    /// Factor on each reward before it is stored for learning (rllab's `scale_reward`, tuned
    /// per task for DDPG by Duan et al. 2016); returns are logged and evaluated unscaled.
    reward_scale: f64,
    /// Minibatch size.
    batch_size: usize,
    /// Steps of reward in each learning target (n-step returns, Sutton and Barto 2018, 7.1;
    /// DrQ-v2 uses 3), fewer where an episode ends first; above 1 only on pixels, whose frame
    /// memory links the steps of an episode.
    #[serde(default = "one_step")]
    n_step: usize,
    /// Replay buffer capacity, transitions.
    buffer_size: usize,
    /// Steps of uniform random actions before learning starts.
    learning_starts: u64,
    /// Environment steps between rounds of updates.
    train_freq: u64,
    /// Gradient updates per round.
    gradient_steps: u64,
    /// Exploration noise: ou, gaussian or none.
    #[arg(value_enum)]
    noise: NoiseKind,
    /// Exploration noise scale, in units of the action half-range.
    noise_sigma: f64,
    /// Environment steps over which the noise scale falls linearly from `noise_sigma` to
    /// `noise_final_sigma`, counted from the first step (DrQ-v2's `linear(1.0, 0.1, 100000)`
    /// schedule; 0: constant).
    #[serde(default)]
    noise_decay_steps: u64,
    /// The noise scale at the end of that decay, in action half-ranges.
    #[serde(default)]
    noise_final_sigma: f64,
    /// Ornstein-Uhlenbeck mean reversion rate.
    ou_theta: f64,
    /// Ornstein-Uhlenbeck time step.
    ou_dt: f64,
    /// TD3: two critics, the target takes their minimum (true/false).
    twin_critics: bool,
    /// TD3: critic updates per actor and target update (1: every update, as DDPG).
    policy_delay: u64,
    /// TD3: std of the noise on the target action (0 = off), in action half-ranges.
    target_policy_noise: f64,
    /// TD3: clip of that noise, in action half-ranges.
    target_noise_clip: f64,
    /// Normalise observations with running statistics, which travel with the policy
    /// (true/false).
    obs_norm: bool,
    /// DrQ-v2's shared encoder (Yarats et al. 2021, drqv2.py): on pixels, one encoder in
    /// front of the actor and the critic(s), trained by the critic's loss only, the actor
    /// learning on its features as they are (true/false; false: each network has its own
    /// encoder, as in the paper).
    #[serde(default)]
    shared_encoder: bool,
    /// DrQ's random-shift augmentation (Kostrikov et al. 2020; DrQ-v2 uses 4): on pixels, each
    /// sampled observation and next observation moves by up to this many whole pixels along
    /// each axis, drawn apart, edges repeated (0: off).
    #[serde(default)]
    augment_shift: usize,
    /// Train through a deployment: a firmware-sim scenario (built-in, e.g. pendulum, or a TOML
    /// file) whose world and control task each training step runs: the sensors' noise,
    /// quantisation and latency, the estimator, the actuator's range and slew, the control
    /// period, and (--filter-in-training) the embedded safety filter; the policy proposes,
    /// the replay stores the proposal ("none": the plant itself). The scenario's text is kept
    /// in the run's config, so that a resumed run trains on the same bytes.
    #[arg(value_parser = parse_deployment)]
    #[serde(default, skip_serializing_if = "Deployment::is_none")]
    deployment: Deployment,
    /// With --deployment: the embedded safety filter (the MCU's closed form) in the training
    /// loop (true/false).
    #[serde(default = "yes")]
    filter_in_training: bool,
    /// With --deployment and the filter: the reward loses `w ((u_filtered - u_proposed) /
    /// half_range)^2` per tick, w this weight (Pizarro Bejarano et al. 2024 penalise the
    /// filter's correction; 0: no penalty).
    #[serde(default = "default_correction_penalty")]
    correction_penalty: f64,
    /// Environment steps between evaluations (0 = only at the end).
    eval_freq: u64,
    /// Episodes per evaluation.
    eval_episodes: u32,
    /// Environment steps between checkpoints (0 = only at the end; a run always checkpoints
    /// at step 0).
    checkpoint_freq: u64,
    /// Stop once an evaluation's mean return reaches this (inf: never).
    #[arg(allow_hyphen_values = true)]
    stop_reward_threshold: f64,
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
    /// The TOML file could not be read.
    #[error("{0}")]
    Read(#[from] artifacts::ReadError),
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

/// The largest configuration file read: 1 MiB (a complete one is about 1 KiB).
pub const MAX_CONFIG_BYTES: u64 = 1 << 20;
/// The widest hidden layer: ten times the paper's 400, and within a policy file's u16 widths.
pub const MAX_HIDDEN_WIDTH: usize = 4096;
/// The most hidden layers of a network (a policy file holds at most 8 layers).
pub const MAX_HIDDEN_LAYERS: usize = policy_core::format::MAX_FILE_LAYERS - 1;
/// The most memory the replay buffer may take: half of this machine's 24 GiB, room for the
/// paper's 1e6 transitions of pixels (11.5 GiB, each frame kept once).
pub const MAX_REPLAY_BYTES: u64 = 12 << 30;
/// The largest minibatch.
pub const MAX_BATCH_SIZE: usize = 1 << 16;
/// The largest random shift, pixels: a quarter of the 64-pixel frame (DrQ's is 4).
pub const MAX_AUGMENT_SHIFT: usize = 16;
/// The longest n-step return, steps (DrQ-v2 uses 3).
pub const MAX_N_STEP: usize = 100;
/// The `drq` preset's random shift, pixels: DrQ-v2's pad of 4 (Yarats et al. 2021).
pub const DRQ_SHIFT: usize = 4;

impl Config {
    /// A preset's configuration for Pendulum.
    ///
    /// ```
    /// use trainer::config::{Config, Preset};
    /// let paper = Config::preset(Preset::Paper);
    /// assert!(paper.batch_norm && paper.tau == 0.001);
    /// ```
    pub fn preset(preset: Preset) -> Config {
        let zoo = Config {
            env: EnvName::Native(EnvId::Pendulum),
            preset: Preset::Zoo,
            algo: Algo::Ddpg,
            seed: 0,
            steps: 20_000,
            actor_hidden: vec![400, 300],
            critic_hidden: vec![400, 300],
            critic_action_layer: 1,
            trunk: 0,
            batch_norm: false,
            output_init: OutputInit::Paper,
            bn_momentum: 0.1,
            target_networks: true,
            actor_lr: 1e-3,
            critic_lr: 1e-3,
            critic_l2: 0.0,
            critic_l2_output: true,
            tau: 0.005,
            gamma: 0.98,
            reward_scale: 1.0,
            batch_size: 256,
            n_step: 1,
            buffer_size: 200_000,
            learning_starts: 10_000,
            train_freq: 1,
            gradient_steps: 1,
            noise: NoiseKind::Gaussian,
            noise_sigma: 0.1,
            noise_decay_steps: 0,
            noise_final_sigma: 0.0,
            ou_theta: 0.15,
            ou_dt: 1e-2,
            twin_critics: false,
            policy_delay: 1,
            target_policy_noise: 0.0,
            target_noise_clip: 0.5,
            obs_norm: false,
            shared_encoder: false,
            augment_shift: 0,
            deployment: Deployment::default(),
            filter_in_training: true,
            correction_penalty: crate::deployed::DEFAULT_CORRECTION_PENALTY,
            eval_freq: 5_000,
            eval_episodes: 10,
            checkpoint_freq: 5_000,
            stop_reward_threshold: f64::INFINITY,
        };
        match preset {
            Preset::Zoo => zoo,
            Preset::Paper => Config {
                preset,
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
            },
            Preset::Tiny => Config {
                preset,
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
            },
            // Section 6.1 and Fujimoto's reference code: the state and action enter the
            // critic together; the paper's 10k random start steps are HalfCheetah's and
            // Ant's (1k for its other tasks: `--learning-starts 1000`).
            Preset::Fujimoto => Config {
                preset,
                steps: 1_000_000,
                critic_action_layer: 0,
                gamma: 0.99,
                batch_size: 100,
                buffer_size: 1_000_000,
                learning_starts: 10_000,
                output_init: OutputInit::FanIn,
                ..zoo
            },
            Preset::Pixels => Config {
                preset,
                env: EnvName::Pixels(PixelTask::paper(EnvId::Pendulum)),
                actor_hidden: vec![200, 200],
                critic_hidden: vec![200, 200],
                batch_size: 16,
                ..Config::preset(Preset::Paper)
            },
            Preset::Drq => Config {
                preset,
                env: EnvName::Pixels(PixelTask::paper(EnvId::Pendulum)),
                steps: 20_000,
                actor_hidden: vec![200, 200],
                critic_hidden: vec![200, 200],
                // DrQ-v2's heads: the trunk's layer norm in place of batch norm, and the action
                // entering with the trunk's features.
                batch_norm: false,
                trunk: crate::nn::DRQ_TRUNK,
                critic_action_layer: 0,
                output_init: OutputInit::FanIn,
                shared_encoder: true,
                augment_shift: DRQ_SHIFT,
                twin_critics: true,
                target_policy_noise: 0.2,
                // DrQ-v2's stddev_clip.
                target_noise_clip: 0.3,
                actor_lr: 1e-4,
                critic_lr: 1e-4,
                // DrQ-v2's critic_target_tau.
                tau: 0.01,
                gamma: 0.99,
                batch_size: 256,
                // DrQ-v2's nstep.
                n_step: 3,
                buffer_size: 100_000,
                // DrQ-v2's 4000 seed frames at its action repeat of 2 are 2000 plant steps.
                learning_starts: 1_000,
                // DrQ-v2's update_every_steps.
                train_freq: 2,
                noise: NoiseKind::Gaussian,
                noise_sigma: 1.0,
                noise_final_sigma: 0.1,
                // DrQ-v2's 100k frames of decay on easy tasks, as agent steps of 3 plant steps.
                noise_decay_steps: 33_333,
                eval_freq: 1_000,
                ..zoo
            },
        }
    }

    /// Layers the preset, the TOML file (if any) and the flags, then validates. The preset is
    /// the flag's, else the file's `preset`, else `zoo`. `algo = "td3"` (from the file or a
    /// flag) first switches on TD3's three fixes, which explicit fields may then override.
    ///
    /// ```
    /// use trainer::config::{Config, Overrides, Preset};
    /// let dir = tempfile::tempdir().unwrap();
    /// let file = dir.path().join("run.toml");
    /// std::fs::write(&file, "preset = \"paper\"\nseed = 4\n").unwrap();
    /// let cfg = Config::resolve(Some(&file), &Overrides::default()).unwrap();
    /// assert_eq!((cfg.preset, cfg.batch_size, cfg.seed), (Preset::Paper, 64, 4));
    /// ```
    pub fn resolve(file: Option<&Path>, overrides: &Overrides) -> Result<Config, ConfigError> {
        let file_table = match file {
            Some(path) => {
                let bytes = artifacts::read_bounded(path, MAX_CONFIG_BYTES)?;
                String::from_utf8_lossy(&bytes)
                    .parse::<toml::Table>()
                    .map_err(|e| {
                        ConfigError::Toml(format!("{}: {}", path.display(), e.message()))
                    })?
            }
            None => toml::Table::new(),
        };
        let context = file.map(|p| p.display().to_string());
        Config::resolve_table(file_table, overrides, context.as_deref())
    }

    /// [`Config::resolve`] with the file's fields already in a table; errors start with
    /// `context` (the file, or what else the table came from).
    ///
    /// ```
    /// use trainer::config::{Config, Overrides};
    /// let table: toml::Table = "preset = \"tiny\"\nalgo = \"td3\"".parse().unwrap();
    /// let cfg = Config::resolve_table(table, &Overrides::default(), None).unwrap();
    /// assert_eq!((cfg.actor_hidden, cfg.policy_delay), (vec![64, 64], 2));
    /// ```
    pub fn resolve_table(
        file_table: toml::Table,
        overrides: &Overrides,
        context: Option<&str>,
    ) -> Result<Config, ConfigError> {
        let in_file = |e: &dyn std::fmt::Display| match context {
            Some(c) => format!("{c}: {e}"),
            None => e.to_string(),
        };
        let preset = match (overrides.preset, file_table.get("preset")) {
            (Some(p), _) => p,
            (None, Some(v)) => v.clone().try_into().map_err(|e: toml::de::Error| {
                ConfigError::Toml(in_file(&format!("preset: {}", e.message())))
            })?,
            (None, None) => Preset::Zoo,
        };
        let base = Config::preset(preset);
        let mut table =
            toml::Table::try_from(&base).map_err(|e| ConfigError::Toml(e.to_string()))?;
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
        let scale_given =
            file_table.contains_key("reward_scale") || flag_table.contains_key("reward_scale");
        table.extend(file_table);
        table.extend(flag_table);
        table.insert("preset".into(), preset.name().into());
        let mut config: Config = table
            .try_into()
            .map_err(|e: toml::de::Error| ConfigError::Toml(in_file(&e.message())))?;
        if !scale_given {
            match preset {
                Preset::Paper | Preset::Pixels => {
                    config.reward_scale = paper_reward_scale(&config.env)
                }
                Preset::Drq => config.reward_scale = drq_reward_scale(&config.env),
                Preset::Zoo | Preset::Tiny | Preset::Fujimoto => {}
            }
        }
        if preset == Preset::Drq
            && let EnvName::Pixels(task) = &mut config.env
            && task.default_repeat()
        {
            *task = drq_task(task.plant);
        }
        config.validate()?;
        Ok(config)
    }

    /// Checks every value's range, and that the run's memory is sensible.
    ///
    /// ```
    /// let mut c = trainer::config::Config::preset(trainer::config::Preset::Zoo);
    /// c.actor_lr = -1.0;
    /// assert!(c.validate().unwrap_err().to_string().contains("`actor_lr`"));
    /// c.actor_lr = 1e-3;
    /// c.buffer_size = 10_000_000_000;
    /// assert!(c.validate().unwrap_err().to_string().contains("`buffer_size`"));
    /// ```
    pub fn validate(&self) -> Result<(), ConfigError> {
        fn bad(field: &'static str, reason: String) -> Result<(), ConfigError> {
            Err(ConfigError::Invalid { field, reason })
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
            ("noise_final_sigma", self.noise_final_sigma),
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
        if let Some(task) = self.deployed() {
            task.check().map_err(|e| ConfigError::Invalid {
                field: "deployment",
                reason: e.to_string(),
            })?;
            let plant = task.plant().map_err(|e| ConfigError::Invalid {
                field: "deployment",
                reason: e.to_string(),
            })?;
            if !plant
                .parse::<EnvId>()
                .is_ok_and(|id| self.env == EnvName::Native(id))
            {
                return bad(
                    "deployment",
                    format!("the scenario flies {plant}, the run trains on {}", self.env),
                );
            }
        }
        if !(self.reward_scale.is_finite() && self.reward_scale > 0.0) {
            return bad(
                "reward_scale",
                format!("must be positive and finite, got {}", self.reward_scale),
            );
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
        if self.obs_norm && self.env.image().is_some() {
            return bad(
                "obs_norm",
                format!(
                    "{} observes pixels, already scaled to [0, 1]; set it false",
                    self.env
                ),
            );
        }
        if !(1..=MAX_N_STEP).contains(&self.n_step) {
            return bad(
                "n_step",
                format!("must be 1 to {MAX_N_STEP}, got {}", self.n_step),
            );
        }
        if self.env.image().is_none() {
            for (field, on) in [
                ("shared_encoder", self.shared_encoder),
                ("augment_shift", self.augment_shift > 0),
                ("n_step", self.n_step > 1),
            ] {
                if on {
                    return bad(field, format!("{} does not observe pixels", self.env));
                }
            }
        }
        if self.noise_decay_steps > 0 && self.noise_sigma == 0.0 {
            return bad(
                "noise_decay_steps",
                "a decay needs a noise_sigma above 0 to fall from".into(),
            );
        }
        if self.augment_shift > MAX_AUGMENT_SHIFT {
            return bad(
                "augment_shift",
                format!(
                    "must be at most {MAX_AUGMENT_SHIFT} pixels, got {}",
                    self.augment_shift
                ),
            );
        }
        let min_batch = if self.batch_norm { 2 } else { 1 };
        if !(min_batch..=MAX_BATCH_SIZE).contains(&self.batch_size) {
            return bad(
                "batch_size",
                format!(
                    "must be {min_batch} to {MAX_BATCH_SIZE} (batch norm needs two samples), got {}",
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
        // A Gymnasium environment's dimensions are known once it is made: `Run::create`
        // checks its replay memory then.
        if !matches!(self.env, EnvName::Gym(_))
            && let Ok(spec) = self.env.spec()
        {
            self.check_replay_memory(spec)?;
        }
        if self.trunk > MAX_HIDDEN_WIDTH {
            return bad(
                "trunk",
                format!(
                    "must be 0 (none) to {MAX_HIDDEN_WIDTH} features, got {}",
                    self.trunk
                ),
            );
        }
        // The trunk is one more hidden layer of each network.
        let max_layers = MAX_HIDDEN_LAYERS - usize::from(self.trunk > 0);
        for (field, hidden, min_layers) in [
            ("actor_hidden", &self.actor_hidden, 1),
            (
                "critic_hidden",
                &self.critic_hidden,
                self.critic_action_layer + 1,
            ),
        ] {
            let widths_ok = hidden.iter().all(|w| (1..=MAX_HIDDEN_WIDTH).contains(w));
            if !(min_layers..=max_layers).contains(&hidden.len()) || !widths_ok {
                let trunk = if self.trunk > 0 {
                    " after the trunk"
                } else {
                    ""
                };
                return bad(
                    field,
                    format!(
                        "needs {min_layers} to {max_layers} layers{trunk} of width 1 to {MAX_HIDDEN_WIDTH}, got {hidden:?}"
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
        if self.stop_reward_threshold.is_nan() {
            return bad(
                "stop_reward_threshold",
                "must be a number (inf: never stop)".into(),
            );
        }
        Ok(())
    }

    /// Checks that the replay buffer of this environment's transitions fits in
    /// [`MAX_REPLAY_BYTES`].
    pub fn check_replay_memory(&self, spec: &Spec) -> Result<(), ConfigError> {
        let per_transition = crate::replay::Memory::bytes_per_transition(&self.env, spec);
        let replay_bytes = (self.buffer_size as u64).saturating_mul(per_transition as u64);
        if replay_bytes > MAX_REPLAY_BYTES {
            return Err(ConfigError::Invalid {
                field: "buffer_size",
                reason: format!(
                    "{} transitions of {} would need {:.1} GiB; the replay buffer may take at most {} GiB",
                    self.buffer_size,
                    spec.name,
                    replay_bytes as f64 / f64::from(1u32 << 30),
                    MAX_REPLAY_BYTES >> 30
                ),
            });
        }
        Ok(())
    }

    /// The configuration as TOML, as saved in a run's `config.toml`.
    ///
    /// ```
    /// use trainer::config::{Config, Preset};
    /// let c = Config::preset(Preset::Tiny);
    /// assert_eq!(Config::from_toml(&c.to_toml()).unwrap(), c);
    /// ```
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

impl Config {
    /// The deployment the run trains through, with its filter and penalty settings, if any.
    pub fn deployed(&self) -> Option<crate::deployed::DeployedTraining> {
        self.deployment
            .0
            .as_ref()
            .map(|d| crate::deployed::DeployedTraining {
                source: d.source.clone(),
                scenario: d.scenario.clone(),
                filter: self.filter_in_training,
                correction_penalty: self.correction_penalty,
            })
    }

    /// A fresh environment of the run: its `env`, through its deployment if it has one.
    pub fn make_env(&self) -> Result<Box<dyn crate::environment::TrainEnv>, EnvFailure> {
        match self.deployed() {
            Some(task) => Ok(Box::new(crate::deployed::DeployedEnv::new(&task).map_err(
                |e| EnvFailure::Snapshot {
                    name: self.env.to_string(),
                    why: e.to_string(),
                },
            )?)),
            None => self.env.make(),
        }
    }

    /// The run's environment as a checkpoint's snapshot left it.
    pub fn restore_env(
        &self,
        snapshot: &[u8],
    ) -> Result<Box<dyn crate::environment::TrainEnv>, EnvFailure> {
        match self.deployed() {
            Some(task) => Ok(Box::new(crate::deployed::DeployedEnv::restore(
                &task, snapshot,
            )?)),
            None => self.env.restore(snapshot),
        }
    }
}
