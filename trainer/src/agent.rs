//! The DDPG agent (Lillicrap et al. 2015, Algorithm 1), with TD3's fixes (Fujimoto et al.
//! 2018) as switches: actor `mu(s)`, critic(s) `Q(s, a)`, their slow targets, and the update.
//!
//! Actions live in `[-1, 1]` here (the actor ends in tanh); the training loop scales them to
//! the environment's bounds. Batch norm runs on batch statistics in every training pass
//! (target networks included) and on running statistics when acting.
//!
//! ```
//! use trainer::{agent::Agent, config::Config, replay::Batch};
//! let mut cfg = Config::preset("tiny").unwrap();
//! cfg.batch_size = 4;
//! let mut agent = Agent::new(&cfg, 3, 1);
//! let batch = Batch::new(4, 3, 1);
//! let stats = agent.update(&batch);
//! assert!(stats.critic_loss.is_finite());
//! ```

use crate::config::Config;
use crate::nn::{Adam, Gradients, Mlp, Norm, Workspace, join, soft_update};
use crate::replay::Batch;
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
    pub actor: Mlp,
    /// Critic architecture.
    pub critic: Mlp,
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
    /// The update's hyperparameters.
    pub rule: UpdateRule,
    /// Updates done.
    pub updates: u64,
    /// Stream of the target smoothing noise.
    pub rng: ChaCha8Rng,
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
    ws_actor: Workspace<f32>,
    ws_target_actor: Workspace<f32>,
    ws_critics: Vec<Workspace<f32>>,
    ws_target_critic: Workspace<f32>,
    ws_act: Workspace<f32>,
    next_actions: Vec<f32>,
    policy_actions: Vec<f32>,
    target_q: Vec<f32>,
    y: Vec<f32>,
    dq: Vec<Vec<f32>>,
    d_action: Vec<f32>,
    actor_grads: Vec<f32>,
    critic_grads: Vec<Vec<f32>>,
}

impl Agent {
    /// A freshly initialised agent for `obs_dim` observations and `act_dim` actions.
    pub fn new(cfg: &Config, obs_dim: usize, act_dim: usize) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x6167_656e_7421);
        let actor = Mlp::actor(obs_dim, &cfg.actor_hidden, act_dim, cfg.batch_norm);
        let critic = Mlp::critic(
            obs_dim,
            act_dim,
            &cfg.critic_hidden,
            cfg.critic_action_layer,
            cfg.batch_norm,
        );
        let actor_params: Vec<f32> = actor.init_params(&mut rng);
        let n_critics = if cfg.twin_critics { 2 } else { 1 };
        let critics = (0..n_critics)
            .map(|_| {
                let params: Vec<f32> = critic.init_params(&mut rng);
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
            rule: UpdateRule {
                gamma: cfg.gamma as f32,
                tau: cfg.tau,
                critic_l2: cfg.critic_l2 as f32,
                target_networks: cfg.target_networks,
                policy_delay: cfg.policy_delay,
                target_policy_noise: cfg.target_policy_noise,
                target_noise_clip: cfg.target_noise_clip,
                bn_momentum: cfg.bn_momentum as f32,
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
        let act_dim = state.actor.output_dim();
        let n_critics = state.critics.len();
        Agent {
            pool: None,
            ws_actor: Workspace::new(&state.actor, batch),
            ws_target_actor: Workspace::new(&state.actor, batch),
            ws_critics: vec![Workspace::new(&state.critic, batch); n_critics],
            ws_target_critic: Workspace::new(&state.critic, batch),
            ws_act: Workspace::new(&state.actor, 1),
            next_actions: vec![0.0; batch * act_dim],
            policy_actions: vec![0.0; batch * act_dim],
            target_q: vec![0.0; batch],
            y: vec![0.0; batch],
            dq: vec![vec![0.0; batch]; n_critics],
            d_action: vec![0.0; batch * act_dim],
            actor_grads: vec![0.0; state.actor.n_params()],
            critic_grads: vec![vec![0.0; state.critic.n_params()]; n_critics],
            batch,
            state,
        }
    }

    /// Runs updates on `threads` threads (1: on the caller's thread). Independent products
    /// run side by side; every value is computed exactly as on one thread, so results are
    /// bit-identical for any thread count.
    pub fn set_threads(&mut self, threads: usize) {
        self.pool = (threads > 1).then(|| {
            Arc::new(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    // The control register is per thread: flush on the pool's threads too.
                    .start_handler(|_| std::mem::forget(crate::nn::flush_denormals()))
                    .build()
                    .expect("a thread pool of a few threads can be built"),
            )
        });
        let parallel = self.pool.is_some();
        for ws in self.ws_critics.iter_mut().chain([&mut self.ws_actor]) {
            ws.set_parallel(parallel);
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
        let out = s.actor.forward(
            &s.actor_params,
            Norm::Running(&s.actor_stats),
            obs,
            None,
            &mut self.ws_act,
        );
        action.copy_from_slice(out);
    }

    /// One update from a minibatch: Algorithm 1's inner loop.
    pub fn update(&mut self, batch: &Batch) -> UpdateStats {
        assert_eq!(batch.size, self.batch);
        match self.pool.clone() {
            Some(pool) => pool.install(|| self.update_with(batch, true)),
            None => self.update_with(batch, false),
        }
    }

    fn update_with(&mut self, batch: &Batch, parallel: bool) -> UpdateStats {
        let n = batch.size;
        let Agent {
            state: s,
            ws_actor,
            ws_target_actor,
            ws_critics,
            ws_target_critic,
            next_actions,
            policy_actions,
            target_q,
            y,
            dq,
            d_action,
            actor_grads,
            critic_grads,
            ..
        } = self;
        let AgentState {
            actor,
            critic,
            actor_params,
            actor_stats,
            actor_target,
            actor_opt,
            critics,
            critic_stats,
            rule,
            updates,
            rng,
        } = s;
        // As Stable-Baselines3: the actor and targets move on every policy_delay-th update.
        *updates += 1;
        let actor_step = updates.is_multiple_of(rule.policy_delay);
        let momentum = rule.bn_momentum;

        let targets = || {
            // y_i = r_i + gamma (1 - terminated_i) Q'(s_{i+1}, mu'(s_{i+1})). A truncated
            // episode is not terminated, so its last transition still bootstraps. TD3 smooths
            // the target action with clipped noise and takes the smaller twin target.
            let target_actor = if rule.target_networks {
                &*actor_target
            } else {
                &*actor_params
            };
            let next = actor.forward(
                target_actor,
                Norm::Batch { running: None },
                &batch.next_obs,
                None,
                ws_target_actor,
            );
            next_actions.copy_from_slice(next);
            if rule.target_policy_noise > 0.0 {
                let clip = rule.target_noise_clip;
                for a in next_actions.iter_mut() {
                    let e: f64 = rng.sample(StandardNormal);
                    let e = (e * rule.target_policy_noise).clamp(-clip, clip);
                    *a = (*a + e as f32).clamp(-1.0, 1.0);
                }
            }
            for (k, c) in critics.iter().enumerate() {
                let target_critic = if rule.target_networks {
                    &c.target
                } else {
                    &c.params
                };
                let q_next = critic.forward(
                    target_critic,
                    Norm::Batch { running: None },
                    &batch.next_obs,
                    Some(next_actions),
                    ws_target_critic,
                );
                for (t, q) in target_q.iter_mut().zip(q_next) {
                    *t = if k == 0 { *q } else { t.min(*q) };
                }
            }
            for i in 0..n {
                y[i] = batch.rewards[i] + rule.gamma * (1.0 - batch.terminated[i]) * target_q[i];
            }
        };
        // Forward passes that do not need the targets, beside them: Q(s_i, a_i) for each
        // critic, and mu(s_i) when the actor learns this time (its parameters do not change
        // in the critic step).
        let online = || {
            for ((c, stats), ws) in critics
                .iter()
                .zip(critic_stats.iter_mut())
                .zip(ws_critics.iter_mut())
            {
                critic.forward(
                    &c.params,
                    Norm::Batch {
                        running: Some((stats, momentum)),
                    },
                    &batch.obs,
                    Some(&batch.actions),
                    ws,
                );
            }
            if actor_step {
                let mu = actor.forward(
                    actor_params,
                    Norm::Batch {
                        running: Some((actor_stats, momentum)),
                    },
                    &batch.obs,
                    None,
                    ws_actor,
                );
                policy_actions.copy_from_slice(mu);
            }
        };
        join(parallel, targets, online);

        // Update the critic by minimising L = 1/N sum_i (y_i - Q(s_i, a_i))^2, plus the L2
        // penalty critic_l2 / 2 |W|^2 (in the gradient: critic_l2 W). Twin critics learn
        // side by side.
        let mut losses = [0.0f64; 2];
        let learn = |c: &mut CriticState,
                     ws: &mut Workspace<f32>,
                     grads: &mut Vec<f32>,
                     dq: &mut Vec<f32>,
                     loss: &mut f64| {
            let q = ws.output();
            let mut sum = 0.0f64;
            for ((d, q), y) in dq.iter_mut().zip(q).zip(y.iter()) {
                let err = q - y;
                sum += f64::from(err * err);
                *d = 2.0 * err / n as f32;
            }
            *loss = sum / n as f64;
            critic.backward(
                &c.params,
                &batch.obs,
                Some(&batch.actions),
                ws,
                dq,
                Gradients {
                    params: Some(grads),
                    extra: None,
                },
            );
            if rule.critic_l2 > 0.0 {
                for range in critic.weight_ranges() {
                    for (g, w) in grads[range.clone()].iter_mut().zip(&c.params[range]) {
                        *g += rule.critic_l2 * w;
                    }
                }
            }
            c.opt.step(&mut c.params, grads);
        };
        match (
            &mut critics[..],
            &mut ws_critics[..],
            &mut critic_grads[..],
            &mut dq[..],
            &mut losses,
        ) {
            ([c0, c1], [w0, w1], [g0, g1], [d0, d1], [l0, l1]) => join(
                parallel,
                || learn(c0, w0, g0, d0, l0),
                || learn(c1, w1, g1, d1, l1),
            ),
            ([c0], [w0], [g0], [d0], [l0, _]) => learn(c0, w0, g0, d0, l0),
            _ => unreachable!("one or two critics, each with its buffers"),
        }
        let critic_loss = losses[..critics.len()].iter().sum::<f64>() / critics.len() as f64;
        if !actor_step {
            return UpdateStats {
                critic_loss,
                actor_loss: None,
            };
        }

        // Update the actor with the sampled policy gradient
        // grad J = 1/N sum_i grad_a Q(s, a)|_{s_i, mu(s_i)} grad_theta mu(s_i):
        // the (updated) critic passes dQ/da back to its action input only, then the actor takes it.
        let c0 = &critics[0];
        let ws_q = &mut ws_critics[0];
        let q = critic.forward(
            &c0.params,
            Norm::Batch { running: None },
            &batch.obs,
            Some(policy_actions),
            ws_q,
        );
        let actor_loss = -q.iter().map(|v| f64::from(*v)).sum::<f64>() / n as f64;
        // Minimise -mean Q: dLoss/dQ = -1/N.
        dq[0].fill(-1.0 / n as f32);
        critic.backward(
            &c0.params,
            &batch.obs,
            Some(policy_actions),
            ws_q,
            &dq[0],
            Gradients {
                params: None,
                extra: Some(d_action),
            },
        );
        actor.backward(
            actor_params,
            &batch.obs,
            None,
            ws_actor,
            d_action,
            Gradients {
                params: Some(actor_grads),
                extra: None,
            },
        );
        actor_opt.step(actor_params, actor_grads);

        // Update the target networks: theta' <- tau theta + (1 - tau) theta'.
        if rule.target_networks {
            let tau = rule.tau;
            join(
                parallel,
                || soft_update(actor_target, actor_params, tau),
                || {
                    for c in critics.iter_mut() {
                        soft_update(&mut c.target, &c.params, tau);
                    }
                },
            );
        }
        UpdateStats {
            critic_loss,
            actor_loss: Some(actor_loss),
        }
    }

    /// The critic's value `Q_1(s, a)` for a minibatch (batch statistics), e.g. for tests.
    pub fn q_values(&mut self, obs: &[f32], actions: &[f32]) -> Vec<f32> {
        let s = &self.state;
        s.critic
            .forward(
                &s.critics[0].params,
                Norm::Batch { running: None },
                obs,
                Some(actions),
                &mut self.ws_target_critic,
            )
            .to_vec()
    }
}
