//! The DDPG agent (Lillicrap et al. 2015, Algorithm 1), with TD3's fixes (Fujimoto et al.
//! 2018) as switches: actor `mu(s)`, critic(s) `Q(s, a)`, their slow targets, and the update.
//!
//! Actions live in `[-1, 1]` here (the actor ends in tanh); the training loop scales them to
//! the environment's bounds. Batch norm runs on batch statistics in every training pass
//! (target networks included) and on running statistics when acting.
//!
//! ```
//! use trainer::{agent::Agent, config::Config, replay::Batch};
//! let mut cfg = Config::preset(trainer::config::Preset::Tiny);
//! cfg.batch_size = 4;
//! let mut agent = Agent::new(&cfg, 3, 1);
//! let batch = Batch::new(4, 3, 1);
//! let stats = agent.update(&batch);
//! assert!(stats.critic_loss.is_finite());
//! ```

use crate::augment::shift_batch;
use crate::config::{Config, OutputInit};
use crate::nn::encoder::{Encoder, EncoderScratch};
use crate::nn::{
    Adam, FINAL_LAYER_INIT, FINAL_LAYER_INIT_PIXELS, Gradients, Mlp, NetWorkspace, Network, Norm,
    join, soft_update,
};
use crate::replay::Batch;
use crate::threads::{
    Nets, Rows, RunningStats, Shard, each_shard, keep_threads_spinning, sum_shards,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// The hyperparameters the update uses.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct UpdateRule {
    /// Discount.
    pub gamma: f32,
    /// Polyak rate.
    pub tau: f64,
    /// Critic L2 penalty coefficient.
    pub critic_l2: f32,
    /// Whether that penalty covers the output layer.
    pub critic_l2_output: bool,
    /// Slow target networks (else the online networks give the targets).
    pub target_networks: bool,
    /// Critic updates per actor and target update.
    pub policy_delay: u64,
    /// Target policy smoothing noise std (0 = off).
    pub target_policy_noise: f64,
    /// Its clip.
    pub target_noise_clip: f64,
    /// Batch norm running-statistics momentum.
    pub bn_momentum: f32,
    /// DrQ's random shift of the shared encoder's images, pixels each way (0: off).
    pub augment_shift: usize,
}

/// DrQ-v2's shared encoder (Yarats et al. 2021, drqv2.py): one encoder in front of the actor
/// and the critics, trained by the critics' loss only; the actor learns on its features as they
/// are (detached), and the targets read the online encoder, as DrQ-v2's do.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SharedEncoder {
    /// Architecture.
    pub net: Encoder,
    /// Parameters.
    pub params: Vec<f32>,
    /// Batch norm running statistics (empty without batch norm).
    pub stats: Vec<f32>,
    /// Adam state, at the critic's learning rate.
    pub opt: Adam<f32>,
}

/// One critic (or one of TD3's twins): parameters, target, optimiser.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CriticState {
    /// Parameters.
    pub params: Vec<f32>,
    /// Target parameters.
    pub target: Vec<f32>,
    /// Adam state.
    pub opt: Adam<f32>,
}

/// Everything that defines an agent, as checkpointed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AgentState {
    /// Actor architecture.
    pub actor: Network,
    /// Critic architecture.
    pub critic: Network,
    /// Actor parameters.
    pub actor_params: Vec<f32>,
    /// Actor batch norm running statistics (used when acting and exported).
    pub actor_stats: Vec<f32>,
    /// Target actor parameters.
    pub actor_target: Vec<f32>,
    /// Actor Adam state.
    pub actor_opt: Adam<f32>,
    /// One critic for DDPG, two for TD3.
    pub critics: Vec<CriticState>,
    /// Each critic's batch norm running statistics (apart, so that the target computation
    /// can read the critics while their forward passes update these).
    pub critic_stats: Vec<Vec<f32>>,
    /// The encoder in front of both networks, if they share one (then `actor` and `critic`
    /// are the fully connected heads that read its features).
    pub encoder: Option<SharedEncoder>,
    /// The update's hyperparameters.
    pub rule: UpdateRule,
    /// Updates done.
    pub updates: u64,
    /// Stream of the target smoothing noise.
    pub rng: ChaCha8Rng,
}

impl AgentState {
    /// The shape of the images the networks see (height, width, channels), if they see images.
    pub fn image(&self) -> Option<[usize; 3]> {
        let shared = self.encoder.as_ref().map(|e| &e.net);
        shared
            .or(self.actor.encoder.as_ref())
            .map(|e| e.layers[0].input)
    }
}

/// The heads' input for one observation: its features through the shared encoder, if there
/// is one, else the observation itself.
fn head_input<'a>(
    state: &AgentState,
    features: &'a mut Option<Box<FeatureScratch>>,
    obs: &'a [f32],
) -> &'a [f32] {
    match (&state.encoder, features) {
        (Some(e), Some(f)) => e
            .net
            .forward(&e.params, Norm::Running(&e.stats), obs, &mut f.one),
        _ => obs,
    }
}

/// What one update measured.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UpdateStats {
    /// Mean squared Bellman error, averaged over the critics (without the L2 term).
    pub critic_loss: f64,
    /// `-mean Q(s, mu(s))` if the actor was updated this time.
    pub actor_loss: Option<f64>,
}

/// The agent with its scratch buffers (allocated once, for one batch size).
#[derive(Clone, Debug)]
pub struct Agent {
    state: AgentState,
    batch: usize,
    pool: Option<Arc<rayon::ThreadPool>>,
    /// One shard for the whole minibatch, or two halves that two threads work on.
    shards: Vec<Shard>,
    /// TD3's target smoothing noise for the whole minibatch (batch x act_dim).
    target_noise: Vec<f32>,
    ws_act: NetWorkspace<f32>,
    ws_q: NetWorkspace<f32>,
    /// With a shared encoder: its passes' buffers and the features the heads learn on.
    features: Option<Box<FeatureScratch>>,
    /// With random shifts: the shifted minibatch.
    shifted: Option<Box<Batch>>,
}

/// The shared encoder's buffers for one minibatch.
#[derive(Clone, Debug)]
struct FeatureScratch {
    obs: EncoderScratch<f32>,
    next_obs: EncoderScratch<f32>,
    /// One observation's, for acting.
    one: EncoderScratch<f32>,
    /// The minibatch as the heads see it: features in place of images.
    batch: Batch,
    /// The critics' loss's gradient at the features, summed over the critics.
    d_features: Vec<f32>,
    grads: Vec<f32>,
}

impl FeatureScratch {
    fn new(e: &SharedEncoder, batch: usize, act_dim: usize) -> Self {
        FeatureScratch {
            obs: EncoderScratch::new(&e.net, batch),
            next_obs: EncoderScratch::new(&e.net, batch),
            one: EncoderScratch::new(&e.net, 1),
            batch: Batch::new(batch, e.net.features(), act_dim),
            d_features: vec![0.0; batch * e.net.features()],
            grads: vec![0.0; e.net.n_params()],
        }
    }
}

/// Buffers of the target computation.
#[derive(Clone, Debug)]
pub(crate) struct TargetScratch {
    ws_actor: NetWorkspace<f32>,
    ws_critic: NetWorkspace<f32>,
    next_actions: Vec<f32>,
    target_q: Vec<f32>,
    pub(crate) y: Vec<f32>,
}

/// Buffers of the online passes and their gradients.
#[derive(Clone, Debug)]
pub(crate) struct LearnScratch {
    pub(crate) ws_actor: NetWorkspace<f32>,
    pub(crate) ws_critics: Vec<NetWorkspace<f32>>,
    policy_actions: Vec<f32>,
    dq: Vec<Vec<f32>>,
    d_action: Vec<f32>,
    pub(crate) actor_grads: Vec<f32>,
    pub(crate) critic_grads: Vec<Vec<f32>>,
    /// Per critic, its loss's gradient at its input (the shared encoder's features; empty
    /// without a shared encoder).
    pub(crate) d_features: Vec<Vec<f32>>,
    /// Per critic, the sum of squared Bellman errors over the shard's rows.
    squared_errors: [f64; 2],
    /// Sum of `Q(s, mu(s))` over the shard's rows.
    q_sum: f64,
}

impl TargetScratch {
    /// Buffers for `n` rows.
    pub(crate) fn new(state: &AgentState, n: usize) -> Self {
        TargetScratch {
            ws_actor: NetWorkspace::new(&state.actor, n),
            ws_critic: NetWorkspace::new(&state.critic, n),
            next_actions: vec![0.0; n * state.actor.output_dim()],
            target_q: vec![0.0; n],
            y: vec![0.0; n],
        }
    }

    /// y_i = r_i + gamma b_i (1 - terminated_i) Q'(s_{i+1}, mu'(s_{i+1})), with b_i the row's
    /// extra discount of n-step returns ([`Batch::bootstrap`], 1 for one step). A truncated episode is
    /// not terminated, so its last transition still bootstraps. TD3 smooths the target action
    /// with clipped noise and takes the smaller twin target.
    pub(crate) fn compute(&mut self, nets: Nets<'_>, rows: &Rows<'_>) {
        let next = nets.actor.forward(
            nets.target_actor,
            Norm::Batch { running: None },
            rows.next_obs,
            None,
            &mut self.ws_actor,
        );
        self.next_actions.copy_from_slice(next);
        if nets.rule.target_policy_noise > 0.0 {
            for (a, e) in self.next_actions.iter_mut().zip(rows.target_noise) {
                *a = (*a + e).clamp(-1.0, 1.0);
            }
        }
        for k in 0..nets.critics.len() {
            let q_next = nets.critic.forward(
                nets.target_critic(k),
                Norm::Batch { running: None },
                rows.next_obs,
                Some(&self.next_actions),
                &mut self.ws_critic,
            );
            for (t, q) in self.target_q.iter_mut().zip(q_next) {
                *t = if k == 0 { *q } else { t.min(*q) };
            }
        }
        let gamma = nets.rule.gamma;
        let bootstrap = rows.bootstrap.iter().zip(rows.terminated);
        for (((y, r), (b, d)), q) in self
            .y
            .iter_mut()
            .zip(rows.rewards)
            .zip(bootstrap)
            .zip(&self.target_q)
        {
            // An n-step row's reward sums k steps: its bootstrap is gamma^k, gamma b.
            *y = r + gamma * b * (1.0 - d) * q;
        }
    }
}

impl LearnScratch {
    /// Buffers for `n` rows.
    pub(crate) fn new(state: &AgentState, n: usize) -> Self {
        let act_dim = state.actor.output_dim();
        let n_critics = state.critics.len();
        LearnScratch {
            ws_actor: NetWorkspace::new(&state.actor, n),
            ws_critics: vec![NetWorkspace::new(&state.critic, n); n_critics],
            policy_actions: vec![0.0; n * act_dim],
            dq: vec![vec![0.0; n]; n_critics],
            d_action: vec![0.0; n * act_dim],
            actor_grads: vec![0.0; state.actor.n_params()],
            critic_grads: vec![vec![0.0; state.critic.n_params()]; n_critics],
            d_features: vec![
                vec![
                    0.0;
                    if state.encoder.is_some() {
                        n * state.critic.input_dim()
                    } else {
                        0
                    }
                ];
                n_critics
            ],
            squared_errors: [0.0; 2],
            q_sum: 0.0,
        }
    }

    /// Q(s_i, a_i) for each critic, and mu(s_i) when the actor learns this time (its
    /// parameters do not change in the critic step). Needs no targets, so it can run beside
    /// them.
    pub(crate) fn forward(
        &mut self,
        nets: Nets<'_>,
        rows: &Rows<'_>,
        stats: RunningStats<'_>,
        actor_step: bool,
    ) {
        let momentum = nets.rule.bn_momentum;
        let (actor_stats, mut critic_stats) = stats.unzip();
        for (k, (c, ws)) in nets.critics.iter().zip(&mut self.ws_critics).enumerate() {
            let running = critic_stats
                .as_deref_mut()
                .map(|s| (&mut s[k][..], momentum));
            nets.critic.forward(
                &c.params,
                Norm::Batch { running },
                rows.obs,
                Some(rows.actions),
                ws,
            );
        }
        if actor_step {
            let running = actor_stats.map(|s| (s, momentum));
            let mu = nets.actor.forward(
                nets.actor_params,
                Norm::Batch { running },
                rows.obs,
                None,
                &mut self.ws_actor,
            );
            self.policy_actions.copy_from_slice(mu);
        }
    }

    /// The sampled policy gradient over this shard's rows:
    /// 1/N sum_i grad_a Q(s, a)|_{s_i, mu(s_i)} grad_theta mu(s_i). The (updated) critic
    /// passes dQ/da back to its action input only, then the actor takes it.
    pub(crate) fn actor_gradient(&mut self, nets: Nets<'_>, rows: &Rows<'_>, n: usize) {
        let ws_q = &mut self.ws_critics[0];
        let q = nets.critic.forward(
            &nets.critics[0].params,
            Norm::Batch { running: None },
            rows.obs,
            Some(&self.policy_actions),
            ws_q,
        );
        self.q_sum = q.iter().map(|v| f64::from(*v)).sum::<f64>();
        // Minimise -mean Q: dLoss/dQ = -1/N.
        self.dq[0].fill(-1.0 / n as f32);
        nets.critic.backward(
            &nets.critics[0].params,
            rows.obs,
            Some(&self.policy_actions),
            ws_q,
            &self.dq[0],
            Gradients {
                params: None,
                extra: Some(&mut self.d_action),
                input: None,
            },
        );
        nets.actor.backward(
            nets.actor_params,
            rows.obs,
            None,
            &mut self.ws_actor,
            &self.d_action,
            Gradients {
                params: Some(&mut self.actor_grads),
                extra: None,
                input: None,
            },
        );
    }
}

/// Critic `k`'s gradient of L = 1/N sum_i (y_i - Q(s_i, a_i))^2 over one shard's rows (N is
/// the whole minibatch), from its forward pass in `ws`, and its gradient at the critic's input
/// into `d_input` unless that is empty. Returns the sum of squared errors.
#[allow(clippy::too_many_arguments)]
fn critic_gradient(
    nets: Nets<'_>,
    rows: &Rows<'_>,
    y: &[f32],
    n: usize,
    k: usize,
    ws: &mut NetWorkspace<f32>,
    dq: &mut [f32],
    grads: &mut [f32],
    d_input: &mut [f32],
) -> f64 {
    let mut sum = 0.0f64;
    for ((d, q), y) in dq.iter_mut().zip(ws.output()).zip(y) {
        let err = q - y;
        sum += f64::from(err * err);
        *d = 2.0 * err / n as f32;
    }
    nets.critic.backward(
        &nets.critics[k].params,
        rows.obs,
        Some(rows.actions),
        ws,
        dq,
        Gradients {
            params: Some(grads),
            extra: None,
            input: (!d_input.is_empty()).then_some(d_input),
        },
    );
    sum
}

impl Agent {
    /// A freshly initialised agent for `obs_dim` observations and `act_dim` actions.
    pub fn new(cfg: &Config, obs_dim: usize, act_dim: usize) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x6167_656e_7421);
        // Pixels: actor and critic each see them through an encoder of their own, or both
        // through one they share.
        let encoder = cfg.env.image().map(|image| {
            Encoder::paper(image, cfg.batch_norm).expect("the camera's frames fit the encoder")
        });
        let head_in = encoder.as_ref().map_or(obs_dim, Encoder::features);
        let shared = match encoder {
            Some(ref net) if cfg.shared_encoder => {
                let params = net.init_params(&mut rng);
                Some(SharedEncoder {
                    stats: net.init_stats(),
                    opt: Adam::new(net.n_params(), cfg.critic_lr),
                    params,
                    net: net.clone(),
                })
            }
            _ => None,
        };
        let encoder = encoder.filter(|_| shared.is_none());
        let trunk = (cfg.trunk > 0).then_some(cfg.trunk);
        let actor = Network {
            encoder: encoder.clone(),
            head: Mlp::actor(head_in, trunk, &cfg.actor_hidden, act_dim, cfg.batch_norm),
        };
        let critic = Network {
            head: Mlp::critic(
                head_in,
                act_dim,
                trunk,
                &cfg.critic_hidden,
                cfg.critic_action_layer,
                cfg.batch_norm,
            ),
            encoder,
        };
        let input_dim = shared
            .as_ref()
            .map_or(actor.input_dim(), |e| e.net.layers[0].input_len());
        assert_eq!(input_dim, obs_dim, "observations fit the actor");
        // Lillicrap et al. 2015, supplement 7: the final layers start smaller for pixels.
        let output_range = match (cfg.output_init, cfg.env.image()) {
            (OutputInit::Paper, None) => Some(FINAL_LAYER_INIT),
            (OutputInit::Paper, Some(_)) => Some(FINAL_LAYER_INIT_PIXELS),
            (OutputInit::FanIn, _) => None,
        };
        let actor_params: Vec<f32> = actor.init_params(&mut rng, output_range);
        let n_critics = if cfg.twin_critics { 2 } else { 1 };
        let critics = (0..n_critics)
            .map(|_| {
                let params: Vec<f32> = critic.init_params(&mut rng, output_range);
                CriticState {
                    target: params.clone(),
                    opt: Adam::new(critic.n_params(), cfg.critic_lr),
                    params,
                }
            })
            .collect();
        let critic_stats = vec![critic.init_stats(); n_critics];
        let state = AgentState {
            actor_stats: actor.init_stats(),
            actor_target: actor_params.clone(),
            actor_opt: Adam::new(actor.n_params(), cfg.actor_lr),
            actor_params,
            critics,
            critic_stats,
            encoder: shared,
            rule: UpdateRule {
                gamma: cfg.gamma as f32,
                tau: cfg.tau,
                critic_l2: cfg.critic_l2 as f32,
                critic_l2_output: cfg.critic_l2_output,
                target_networks: cfg.target_networks,
                policy_delay: cfg.policy_delay,
                target_policy_noise: cfg.target_policy_noise,
                target_noise_clip: cfg.target_noise_clip,
                bn_momentum: cfg.bn_momentum as f32,
                augment_shift: cfg.augment_shift,
            },
            updates: 0,
            rng,
            actor,
            critic,
        };
        Self::from_state(state, cfg.batch_size)
    }

    /// An agent from a checkpointed state, with scratch for minibatches of `batch`.
    pub fn from_state(state: AgentState, batch: usize) -> Self {
        Agent {
            pool: None,
            shards: vec![Shard::new(&state, 0..batch)],
            target_noise: vec![0.0; batch * state.actor.output_dim()],
            ws_act: NetWorkspace::new(&state.actor, 1),
            ws_q: NetWorkspace::new(&state.critic, 1),
            features: state
                .encoder
                .as_ref()
                .map(|e| Box::new(FeatureScratch::new(e, batch, state.actor.output_dim()))),
            shifted: match (state.image(), state.rule.augment_shift) {
                (Some(image), 1..) => Some(Box::new(Batch::new(
                    batch,
                    image.iter().product(),
                    state.actor.output_dim(),
                ))),
                _ => None,
            },
            batch,
            state,
        }
    }

    /// Runs updates on two threads if `threads` > 1 (1: on the caller's thread).
    ///
    /// Without batch norm, each thread takes half of the minibatch through every pass and
    /// the halves' gradients are summed: deterministic for a given thread count, and equal
    /// to one thread's result up to rounding. With batch norm (whose statistics span the
    /// whole minibatch), independent products run side by side instead, computing every
    /// value exactly as one thread does, so results are bit-identical for any thread count.
    pub fn set_threads(&mut self, threads: usize) {
        self.pool = (threads > 1).then(|| {
            Arc::new(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(2)
                    // The training loop runs on the pool too (see `keep_threads_spinning`).
                    .stack_size(8 << 20)
                    // The control register is per thread: flush on the pool's threads too.
                    .start_handler(|_| std::mem::forget(crate::nn::flush_denormals()))
                    .build()
                    .expect("a thread pool of two threads can be built"),
            )
        });
        let s = &self.state;
        let batch_norm = s.actor.n_stats() + s.critic.n_stats() > 0;
        let halves = self.pool.is_some() && !batch_norm && self.batch >= 2;
        self.shards = if halves {
            let h = self.batch / 2;
            vec![Shard::new(s, 0..h), Shard::new(s, h..self.batch)]
        } else {
            vec![Shard::new(s, 0..self.batch)]
        };
        let inner = self.pool.is_some() && !halves;
        let Shard { learn, targets, .. } = &mut self.shards[0];
        let targets = [&mut targets.ws_actor, &mut targets.ws_critic];
        for ws in learn
            .ws_critics
            .iter_mut()
            .chain([&mut learn.ws_actor])
            .chain(targets)
        {
            ws.set_parallel(inner);
        }
        if let Some(f) = &mut self.features {
            // The shared encoder runs on the whole minibatch, outside the shards.
            f.obs.set_parallel(self.pool.is_some());
            f.next_obs.set_parallel(self.pool.is_some());
        }
    }

    /// The checkpointable state.
    pub fn state(&self) -> &AgentState {
        &self.state
    }

    /// The deterministic action `mu(s)` in `[-1, 1]` for one (already normalised) observation,
    /// with batch norm on its running statistics.
    pub fn act(&mut self, obs: &[f32], action: &mut [f32]) {
        let s = &self.state;
        let input = head_input(s, &mut self.features, obs);
        let out = s.actor.forward(
            &s.actor_params,
            Norm::Running(&s.actor_stats),
            input,
            None,
            &mut self.ws_act,
        );
        action.copy_from_slice(out);
    }

    /// The first critic's estimate `Q(s, a)` for one (already normalised) observation and an
    /// action in `[-1, 1]`, with batch norm on its running statistics: the value the actor
    /// climbs (TD3's too: its actor follows the first twin).
    pub fn q_value(&mut self, obs: &[f32], action: &[f32]) -> f32 {
        let s = &self.state;
        let input = head_input(s, &mut self.features, obs);
        let q = s.critic.forward(
            &s.critics[0].params,
            Norm::Running(&s.critic_stats[0]),
            input,
            Some(action),
            &mut self.ws_q,
        );
        q[0]
    }

    /// One update from a minibatch: Algorithm 1's inner loop.
    pub fn update(&mut self, batch: &Batch) -> UpdateStats {
        assert_eq!(batch.size, self.batch);
        match self.pool.clone() {
            // Already on the pool (inside `keep_threads_spinning`): its other thread waits.
            Some(_) if rayon::current_thread_index().is_some() => self.update_with(batch, true),
            Some(pool) => keep_threads_spinning(Some(&pool), || self.update_with(batch, true)),
            None => self.update_with(batch, false),
        }
    }

    /// The thread pool updates run on, if `set_threads` asked for more than one thread.
    pub fn pool(&self) -> Option<Arc<rayon::ThreadPool>> {
        self.pool.clone()
    }

    /// One update: the images shifted first, if augmenting. With a shared encoder (DrQ-v2's):
    /// the images through the online encoder, Algorithm 1's inner loop on the heads with the
    /// features as the states, then the encoder's step on the critics' gradient at the
    /// features.
    fn update_with(&mut self, batch: &Batch, parallel: bool) -> UpdateStats {
        let shifted = self.shifted.take().map(|mut out| {
            let s = &mut self.state;
            let image = s
                .image()
                .expect("a shifted minibatch comes with an encoder");
            shift_batch(batch, &mut out, image, s.rule.augment_shift, &mut s.rng);
            out
        });
        let input = shifted.as_deref().unwrap_or(batch);
        let stats = match self.features.take() {
            Some(f) => self.update_shared(input, f, parallel),
            None => self.update_heads(input, parallel),
        };
        self.shifted = shifted;
        stats
    }

    /// The update through the shared encoder `f` is the scratch of (see `update_with`).
    fn update_shared(
        &mut self,
        batch: &Batch,
        mut f: Box<FeatureScratch>,
        parallel: bool,
    ) -> UpdateStats {
        let s = &mut self.state;
        let e = s
            .encoder
            .as_mut()
            .expect("feature buffers come with a shared encoder");
        let running = Some((&mut e.stats[..], s.rule.bn_momentum));
        let features = e
            .net
            .forward(&e.params, Norm::Batch { running }, &batch.obs, &mut f.obs);
        f.batch.obs.copy_from_slice(features);
        let none = Norm::Batch { running: None };
        let next = e
            .net
            .forward(&e.params, none, &batch.next_obs, &mut f.next_obs);
        f.batch.next_obs.copy_from_slice(next);
        f.batch.copy_transitions_from(batch);
        let stats = self.update_heads(&f.batch, parallel);
        // The critics' gradient at the features, row by row from the shards, summed over the
        // critics in order.
        let width = self.state.critic.input_dim();
        f.d_features.fill(0.0);
        for shard in &self.shards {
            let rows = &mut f.d_features[shard.rows.start * width..shard.rows.end * width];
            for d in &shard.learn.d_features {
                rows.iter_mut().zip(d).for_each(|(t, v)| *t += v);
            }
        }
        let e = self.state.encoder.as_mut().expect("checked above");
        e.net.backward(
            &e.params,
            &batch.obs,
            &mut f.obs,
            &f.d_features,
            &mut f.grads,
        );
        e.opt.step_on(&mut e.params, &f.grads, parallel);
        self.features = Some(f);
        stats
    }

    /// Algorithm 1's inner loop, step by step in the paper's order and names. With
    /// `parallel`, `crate::threads` runs the passes on two cores.
    fn update_heads(&mut self, batch: &Batch, parallel: bool) -> UpdateStats {
        let Agent {
            state: s,
            shards,
            target_noise,
            ..
        } = self;
        // As Stable-Baselines3: the actor and targets move on every policy_delay-th update.
        s.updates += 1;
        let actor_step = s.updates.is_multiple_of(s.rule.policy_delay);
        // TD3's target smoothing noise, drawn for the whole minibatch in row order.
        if s.rule.target_policy_noise > 0.0 {
            let clip = s.rule.target_noise_clip;
            for e in target_noise.iter_mut() {
                let z: f64 = s.rng.sample(StandardNormal);
                *e = (z * s.rule.target_policy_noise).clamp(-clip, clip) as f32;
            }
        }
        let step = Step {
            batch,
            noise: target_noise,
            parallel,
            // With one shard on two threads, independent passes run side by side.
            inner: parallel && shards.len() == 1,
        };
        step.targets(s, shards, actor_step);
        let critic_loss = step.critic(s, shards);
        if !actor_step {
            return UpdateStats {
                critic_loss,
                actor_loss: None,
            };
        }
        let actor_loss = step.actor(s, shards);
        step.soft_updates(s);
        UpdateStats {
            critic_loss,
            actor_loss: Some(actor_loss),
        }
    }
}

/// What every step of one update shares: the minibatch, TD3's target noise for it, and how
/// the work is spread over threads.
struct Step<'a> {
    batch: &'a Batch,
    noise: &'a [f32],
    /// Two threads are available.
    parallel: bool,
    /// Two threads share one shard's independent passes.
    inner: bool,
}

impl Step<'_> {
    /// Set y_i = r_i + gamma Q'(s_{i+1}, mu'(s_{i+1})) (see [`TargetScratch::compute`]),
    /// beside the online forward passes Q(s_i, a_i) and mu(s_i), which do not need them.
    fn targets(&self, s: &mut AgentState, shards: &mut [Shard], actor_step: bool) {
        // The passes update the batch norm statistics while reading the networks: move the
        // statistics out of the state for the step.
        let mut actor_stats = std::mem::take(&mut s.actor_stats);
        let mut critic_stats = std::mem::take(&mut s.critic_stats);
        let nets = Nets::of(s);
        let stats: RunningStats<'_> = Some((&mut actor_stats, &mut critic_stats));
        each_shard(shards, stats, |shard, stats| {
            let rows = Rows::of(self.batch, self.noise, &shard.rows);
            let (targets, learn) = (&mut shard.targets, &mut shard.learn);
            join(
                self.inner,
                || targets.compute(nets, &rows),
                || learn.forward(nets, &rows, stats, actor_step),
            );
        });
        s.actor_stats = actor_stats;
        s.critic_stats = critic_stats;
    }

    /// Update the critic by minimising the loss L = 1/N sum_i (y_i - Q(s_i, a_i))^2, plus the
    /// L2 penalty critic_l2 / 2 |W|^2 (in the gradient: critic_l2 W). Twin critics learn side
    /// by side. Returns L averaged over the critics (without the penalty).
    fn critic(&self, s: &mut AgentState, shards: &mut [Shard]) -> f64 {
        let n = self.batch.size;
        let nets = Nets::of(s);
        each_shard(shards, None, |shard, _| {
            let rows = Rows::of(self.batch, self.noise, &shard.rows);
            let y = &shard.targets.y;
            let LearnScratch {
                ws_critics,
                dq,
                critic_grads,
                d_features,
                squared_errors,
                ..
            } = &mut shard.learn;
            let learn = |k, ws, dq, grads, d_in: &mut Vec<f32>| {
                critic_gradient(nets, &rows, y, n, k, ws, dq, grads, d_in)
            };
            match (
                &mut ws_critics[..],
                &mut dq[..],
                (&mut critic_grads[..], &mut d_features[..]),
                squared_errors,
            ) {
                ([w0, w1], [d0, d1], ([g0, g1], [f0, f1]), [e0, e1]) => join(
                    self.inner,
                    || *e0 = learn(0, w0, d0, g0, f0),
                    || *e1 = learn(1, w1, d1, g1, f1),
                ),
                ([w0], [d0], ([g0], [f0]), [e0, _]) => *e0 = learn(0, w0, d0, g0, f0),
                _ => unreachable!("one or two critics, each with its buffers"),
            }
        });
        let n_critics = s.critics.len();
        let mut losses = [0.0f64; 2];
        for (k, loss) in losses.iter_mut().enumerate().take(n_critics) {
            sum_shards(shards, |l| &mut l.critic_grads[k]);
            *loss = shards
                .iter()
                .map(|s| s.learn.squared_errors[k])
                .sum::<f64>()
                / n as f64;
        }
        let (critic, rule) = (&s.critic, &s.rule);
        let step = |c: &mut CriticState, grads: &mut Vec<f32>, halves: bool| {
            if rule.critic_l2 > 0.0 {
                let layers = critic.weight_ranges().count() - usize::from(!rule.critic_l2_output);
                for range in critic.weight_ranges().take(layers) {
                    for (g, w) in grads[range.clone()].iter_mut().zip(&c.params[range]) {
                        *g += rule.critic_l2 * w;
                    }
                }
            }
            c.opt.step_on(&mut c.params, grads, halves);
        };
        let parallel = self.parallel;
        match (&mut s.critics[..], &mut shards[0].learn.critic_grads[..]) {
            ([c0, c1], [g0, g1]) => join(parallel, || step(c0, g0, false), || step(c1, g1, false)),
            ([c0], [g0]) => step(c0, g0, parallel),
            _ => unreachable!("one or two critics, each with its gradient"),
        }
        losses[..n_critics].iter().sum::<f64>() / n_critics as f64
    }

    /// Update the actor policy using the sampled policy gradient (see
    /// [`LearnScratch::actor_gradient`]), through the updated critic. Returns
    /// `-mean Q(s_i, mu(s_i))`.
    fn actor(&self, s: &mut AgentState, shards: &mut [Shard]) -> f64 {
        let n = self.batch.size;
        let nets = Nets::of(s);
        each_shard(shards, None, |shard, _| {
            let rows = Rows::of(self.batch, self.noise, &shard.rows);
            shard.learn.actor_gradient(nets, &rows, n);
        });
        sum_shards(shards, |l| &mut l.actor_grads);
        let actor_loss = -shards.iter().map(|s| s.learn.q_sum).sum::<f64>() / n as f64;
        s.actor_opt.step_on(
            &mut s.actor_params,
            &shards[0].learn.actor_grads,
            self.parallel,
        );
        actor_loss
    }

    /// Update the target networks: theta' <- tau theta + (1 - tau) theta'.
    fn soft_updates(&self, s: &mut AgentState) {
        if !s.rule.target_networks {
            return;
        }
        let tau = s.rule.tau;
        let (actor_target, actor_params, critics) =
            (&mut s.actor_target, &s.actor_params, &mut s.critics);
        join(
            self.parallel,
            || soft_update(actor_target, actor_params, tau),
            || {
                for c in critics.iter_mut() {
                    soft_update(&mut c.target, &c.params, tau);
                }
            },
        );
    }
}
