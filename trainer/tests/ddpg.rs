//! The DDPG update against one computed independently: on a two-sample problem, the expected
//! parameters after one update come from the loss definitions themselves (Bellman MSE with the
//! L2 penalty for the critic, -Q(s, mu(s)) for the actor), differentiated by central finite
//! differences in f64, Adam's first step written out, and Polyak averaging. Nothing here uses
//! the backward passes under test. Also: TD3's switches and the no-target ablation.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use trainer::agent::{Agent, AgentState};
use trainer::config::{Config, NoiseKind, Preset};
use trainer::nn::encoder::EncoderScratch;
use trainer::nn::{NetWorkspace, Network, Norm};
use trainer::replay::Batch;

const N: usize = 2;
const OBS: usize = 3;
const ACT: usize = 1;

fn config() -> Config {
    let mut c = Config::preset(Preset::Zoo);
    c.actor_hidden = vec![8, 6];
    c.critic_hidden = vec![8, 6];
    c.batch_size = N;
    c.buffer_size = 10;
    c.gamma = 0.9;
    c.tau = 0.25;
    c.critic_l2 = 0.05;
    c.actor_lr = 1e-2;
    c.critic_lr = 1e-2;
    c.noise = NoiseKind::None;
    c
}

fn batch() -> Batch {
    let mut b = Batch::new(N, OBS, ACT);
    b.obs = vec![0.3, -0.8, 1.2, -0.5, 0.4, 0.9];
    b.actions = vec![0.7, -0.2];
    b.rewards = vec![-1.5, 0.25];
    b.next_obs = vec![0.1, 0.5, -1.0, 0.6, -0.3, 0.2];
    b.terminated = vec![0.0, 1.0];
    b
}

/// An agent whose final layers are scaled up, so that every path carries a sizeable gradient.
fn agent(cfg: &Config) -> Agent {
    let mut agent = Agent::new(cfg, OBS, ACT);
    let mut state: AgentState = agent.state().clone();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for p in state
        .actor_params
        .iter_mut()
        .chain(state.critics.iter_mut().flat_map(|c| c.params.iter_mut()))
    {
        *p += rng.random_range(-0.3..0.3);
    }
    // Targets differ from the online networks, as they do after training starts.
    for p in state
        .actor_target
        .iter_mut()
        .chain(state.critics.iter_mut().flat_map(|c| c.target.iter_mut()))
    {
        *p += rng.random_range(-0.2..0.2);
    }
    agent = Agent::from_state(state, N);
    agent
}

fn f64s(v: &[f32]) -> Vec<f64> {
    v.iter().map(|x| f64::from(*x)).collect()
}

fn forward(net: &Network, params: &[f64], x: &[f64], extra: Option<&[f64]>) -> Vec<f64> {
    let mut ws = NetWorkspace::new(net, N);
    net.forward(params, Norm::Batch { running: None }, x, extra, &mut ws)
        .to_vec()
}

fn numeric_grad(params: &[f64], loss: impl Fn(&[f64]) -> f64) -> Vec<f64> {
    let h = 1e-6;
    let mut p = params.to_vec();
    (0..p.len())
        .map(|i| {
            let orig = p[i];
            p[i] = orig + h;
            let up = loss(&p);
            p[i] = orig - h;
            let down = loss(&p);
            p[i] = orig;
            (up - down) / (2.0 * h)
        })
        .collect()
}

/// Adam's first step from zero moments: m = (1-b1) g, v = (1-b2) g^2, bias-corrected to g and
/// g^2, so p <- p - lr g / (|g| + eps).
fn adam_first_step(p: &mut [f64], g: &[f64], lr: f64) {
    for (p, g) in p.iter_mut().zip(g) {
        *p -= lr * g / (g.abs() + 1e-8);
    }
}

fn assert_close(ours: &[f32], expected: &[f64], what: &str) {
    assert_eq!(ours.len(), expected.len());
    for (i, (a, b)) in ours.iter().zip(expected).enumerate() {
        assert!((f64::from(*a) - b).abs() < 2e-5, "{what}[{i}]: {a} vs {b}");
    }
}

/// Expected state after one DDPG update, computed from the definitions.
fn expected_update(
    cfg: &Config,
    before: &AgentState,
    b: &Batch,
) -> (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>) {
    let (actor, critic) = (&before.actor, &before.critic);
    let (s, a, r, s2, done) = (
        f64s(&b.obs),
        f64s(&b.actions),
        f64s(&b.rewards),
        f64s(&b.next_obs),
        f64s(&b.terminated),
    );
    let actor_p = f64s(&before.actor_params);
    let actor_t = f64s(&before.actor_target);
    let critic_p = f64s(&before.critics[0].params);
    let critic_t = f64s(&before.critics[0].target);

    // y_i = r_i + gamma (1 - d_i) Q'(s'_i, mu'(s'_i))
    let a2 = forward(actor, &actor_t, &s2, None);
    let q2 = forward(critic, &critic_t, &s2, Some(&a2));
    let y: Vec<f64> = (0..N)
        .map(|i| r[i] + cfg.gamma * (1.0 - done[i]) * q2[i])
        .collect();

    // Critic: L = mean (Q - y)^2 + l2/2 |W|^2 (W without the output layer's if so configured)
    let mut weights: Vec<std::ops::Range<usize>> = critic.weight_ranges().collect();
    if !cfg.critic_l2_output {
        weights.pop();
    }
    let critic_loss = |p: &[f64]| {
        let q = forward(critic, p, &s, Some(&a));
        let mse = q
            .iter()
            .zip(&y)
            .map(|(q, y)| (q - y) * (q - y))
            .sum::<f64>()
            / N as f64;
        let l2: f64 = weights
            .iter()
            .flat_map(|r| p[r.clone()].iter())
            .map(|w| w * w)
            .sum();
        mse + cfg.critic_l2 / 2.0 * l2
    };
    let mut critic_new = critic_p.clone();
    adam_first_step(
        &mut critic_new,
        &numeric_grad(&critic_p, critic_loss),
        cfg.critic_lr,
    );

    // Actor: J = mean Q(s, mu(s)) with the updated critic; minimise -J.
    let actor_loss = |p: &[f64]| {
        let mu = forward(actor, p, &s, None);
        -forward(critic, &critic_new, &s, Some(&mu))
            .iter()
            .sum::<f64>()
            / N as f64
    };
    let mut actor_new = actor_p.clone();
    adam_first_step(
        &mut actor_new,
        &numeric_grad(&actor_p, actor_loss),
        cfg.actor_lr,
    );

    // Targets: theta' <- tau theta + (1 - tau) theta'
    let polyak = |t: &[f64], o: &[f64]| {
        t.iter()
            .zip(o)
            .map(|(t, o)| cfg.tau * o + (1.0 - cfg.tau) * t)
            .collect::<Vec<_>>()
    };
    let actor_t_new = polyak(&actor_t, &actor_new);
    let critic_t_new = polyak(&critic_t, &critic_new);
    (critic_new, actor_new, critic_t_new, actor_t_new)
}

#[test]
fn one_ddpg_update_on_two_samples_equals_the_definition() {
    for critic_l2_output in [true, false] {
        let mut cfg = config();
        cfg.critic_l2_output = critic_l2_output;
        one_update_equals_the_definition(&cfg);
    }
}

fn one_update_equals_the_definition(cfg: &Config) {
    let cfg = cfg.clone();
    let mut agent = agent(&cfg);
    let before = agent.state().clone();
    let b = batch();
    let stats = agent.update(&b);
    let (critic, actor, critic_t, actor_t) = expected_update(&cfg, &before, &b);
    let after = agent.state();
    assert_close(&after.critics[0].params, &critic, "critic");
    assert_close(&after.actor_params, &actor, "actor");
    assert_close(&after.critics[0].target, &critic_t, "critic target");
    assert_close(&after.actor_target, &actor_t, "actor target");
    assert!(stats.actor_loss.is_some());
}

/// The critic loss the definition gives before any parameter moves: the mean of
/// (Q(s, a) - y)^2 with y = r + gamma (1 - terminated) Q_t(s', mu_t(s')), for the given
/// target actor and critic parameters.
fn bellman_mse(before: &AgentState, b: &Batch, target_actor: &[f32], target_critic: &[f32]) -> f64 {
    let a2 = forward(&before.actor, &f64s(target_actor), &f64s(&b.next_obs), None);
    let q2 = forward(
        &before.critic,
        &f64s(target_critic),
        &f64s(&b.next_obs),
        Some(&a2),
    );
    let q = forward(
        &before.critic,
        &f64s(&before.critics[0].params),
        &f64s(&b.obs),
        Some(&f64s(&b.actions)),
    );
    (0..N)
        .map(|i| {
            let y = f64::from(b.rewards[i]) + 0.9 * (1.0 - f64::from(b.terminated[i])) * q2[i];
            (q[i] - y).powi(2)
        })
        .sum::<f64>()
        / N as f64
}

#[test]
fn the_bellman_target_bootstraps_unless_terminated() {
    // The batch's second sample is terminal: its target is its reward alone.
    let mut cfg = config();
    cfg.critic_l2 = 0.0;
    let mut agent = agent(&cfg);
    let before = agent.state().clone();
    let b = batch();
    assert_eq!(b.terminated, vec![0.0, 1.0]);
    let mse = bellman_mse(&before, &b, &before.actor_target, &before.critics[0].target);
    let stats = agent.update(&b);
    assert!(
        (stats.critic_loss - mse).abs() < 1e-5 * (1.0 + mse),
        "{} vs {mse}",
        stats.critic_loss
    );
}

#[test]
fn td3_delays_the_actor_and_targets_and_takes_the_twin_minimum() {
    let mut cfg = config();
    cfg.twin_critics = true;
    cfg.policy_delay = 2;
    let mut agent = agent(&cfg);
    let before = agent.state().clone();
    assert_eq!(before.critics.len(), 2);
    let b = batch();
    // First update: critics move, actor and targets do not.
    let s1 = agent.update(&b);
    assert!(s1.actor_loss.is_none());
    let mid = agent.state().clone();
    assert_eq!(mid.actor_params, before.actor_params);
    assert_eq!(mid.actor_target, before.actor_target);
    assert_eq!(mid.critics[0].target, before.critics[0].target);
    assert_ne!(mid.critics[0].params, before.critics[0].params);
    assert_ne!(mid.critics[1].params, before.critics[1].params);
    // Second update: everything moves.
    let s2 = agent.update(&b);
    assert!(s2.actor_loss.is_some());
    let after = agent.state();
    assert_ne!(after.actor_params, mid.actor_params);
    assert_ne!(after.actor_target, mid.actor_target);
}

#[test]
fn the_twin_target_is_the_smaller_of_the_two() {
    let mut cfg = config();
    cfg.twin_critics = true;
    // Critic 2's target output bias pushed far up or down.
    let shifted = |delta: f32| {
        agent_with(&cfg, |s| {
            let at = s.critics[1].target.len() - 1;
            s.critics[1].target[at] += delta;
        })
    };
    let lone_critic_after = |twin: &Agent| {
        let mut state = twin.state().clone();
        state.critics.truncate(1);
        let mut lone = Agent::from_state(state, N);
        lone.update(&batch());
        lone.state().critics[0].params.clone()
    };
    // Optimistic twin: the minimum ignores it, so critic 1 learns exactly as a lone critic.
    let mut optimistic = shifted(1e6);
    let expected = lone_critic_after(&optimistic);
    optimistic.update(&batch());
    assert_eq!(optimistic.state().critics[0].params, expected);
    // Pessimistic twin: the minimum takes it, and critic 1 learns something else.
    let mut pessimistic = shifted(-1e6);
    let lone = lone_critic_after(&pessimistic);
    pessimistic.update(&batch());
    assert_ne!(pessimistic.state().critics[0].params, lone);
}

fn agent_with(cfg: &Config, edit: impl FnOnce(&mut AgentState)) -> Agent {
    let mut state = agent(cfg).state().clone();
    edit(&mut state);
    Agent::from_state(state, N)
}

#[test]
fn target_policy_smoothing_changes_the_target_and_is_seeded() {
    let mut cfg = config();
    let plain = agent(&cfg).clone().update(&batch()).critic_loss;
    cfg.target_policy_noise = 0.2;
    cfg.target_noise_clip = 0.5;
    let smoothed_a = agent(&cfg).update(&batch()).critic_loss;
    let smoothed_b = agent(&cfg).update(&batch()).critic_loss;
    assert_ne!(plain, smoothed_a);
    assert_eq!(smoothed_a, smoothed_b);
}

#[test]
fn without_target_networks_the_online_networks_give_the_target() {
    let mut cfg = config();
    cfg.target_networks = false;
    cfg.critic_l2 = 0.0;
    let mut agent = agent(&cfg);
    let before = agent.state().clone();
    let b = batch();
    let mse = bellman_mse(&before, &b, &before.actor_params, &before.critics[0].params);
    let stats = agent.update(&b);
    assert!((stats.critic_loss - mse).abs() < 1e-5 * (1.0 + mse));
    // The (unused) target copies are not averaged.
    assert_eq!(agent.state().actor_target, before.actor_target);
}

/// DDPG, or TD3 with its delay and target smoothing, with or without batch norm.
fn threads_config(twin: bool, batch_norm: bool) -> Config {
    let mut cfg = config();
    cfg.twin_critics = twin;
    cfg.batch_norm = batch_norm;
    cfg.policy_delay = if twin { 2 } else { 1 };
    cfg.target_policy_noise = if twin { 0.2 } else { 0.0 };
    cfg
}

#[test]
fn with_batch_norm_two_threads_give_bit_identical_updates() {
    for twin in [false, true] {
        let cfg = threads_config(twin, true);
        let mut serial = agent(&cfg);
        let mut parallel = serial.clone();
        parallel.set_threads(2);
        for step in 0..6 {
            let mut b = batch();
            b.rewards[0] += step as f32;
            let (s, p) = (serial.update(&b), parallel.update(&b));
            assert_eq!(s, p, "twin {twin} step {step}");
        }
        assert_eq!(serial.state(), parallel.state(), "twin {twin}");
    }
}

#[test]
fn without_batch_norm_two_threads_split_the_batch_deterministically() {
    for twin in [false, true] {
        let cfg = threads_config(twin, false);
        let mut serial = agent(&cfg);
        let mut halves = [serial.clone(), serial.clone()];
        for h in &mut halves {
            h.set_threads(2);
        }
        for step in 0..6 {
            let mut b = batch();
            b.rewards[0] += step as f32;
            let s = serial.update(&b);
            let [h0, h1] = &mut halves;
            let (p0, p1) = (h0.update(&b), h1.update(&b));
            assert_eq!(
                p0, p1,
                "twin {twin} step {step}: two-thread runs agree bit for bit"
            );
            let close = |a: f64, b: f64| (a - b).abs() <= 1e-5 * (1.0 + a.abs());
            assert!(
                close(s.critic_loss, p0.critic_loss),
                "twin {twin} step {step}"
            );
            assert_eq!(s.actor_loss.is_some(), p0.actor_loss.is_some());
            if let (Some(a), Some(b)) = (s.actor_loss, p0.actor_loss) {
                assert!(close(a, b), "twin {twin} step {step}");
            }
        }
        assert_eq!(halves[0].state(), halves[1].state(), "twin {twin}");
        let (s, p) = (serial.state(), halves[0].state());
        for (a, b) in s.actor_params.iter().zip(&p.actor_params) {
            assert!(
                (a - b).abs() <= 1e-5 * (1.0 + a.abs()),
                "twin {twin}: {a} vs {b}"
            );
        }
        for (cs, cp) in s.critics.iter().zip(&p.critics) {
            for (a, b) in cs.params.iter().zip(&cp.params) {
                assert!(
                    (a - b).abs() <= 1e-5 * (1.0 + a.abs()),
                    "twin {twin}: {a} vs {b}"
                );
            }
        }
    }
}

#[test]
fn a_panic_beside_the_spinning_thread_propagates_instead_of_hanging() {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let caught = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        trainer::threads::keep_threads_spinning(Some(&pool), || panic!("update failed"))
    }));
    assert!(caught.is_err());
    assert_eq!(
        trainer::threads::keep_threads_spinning(Some(&pool), || 7),
        7
    );
}

/// DrQ-v2's shared encoder: after one update its Adam state holds the gradient of the critics'
/// losses alone, sum over both critics of 1/N sum_i (y_i - Q_k(E(s_i), a_i))^2 with the
/// targets y held fixed, checked against central differences at probed parameters; and the
/// actor's step leaves it as it is.
#[test]
fn the_shared_encoder_learns_from_the_critics_loss_alone() {
    let mut cfg = Config::preset(Preset::Drq);
    cfg.batch_size = N;
    cfg.augment_shift = 0;
    cfg.target_policy_noise = 0.0;
    cfg.critic_lr = 1e-3;
    let obs = trainer::pixels::STACKED_LEN;
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let mut b = Batch::new(N, obs, ACT);
    for v in b.obs.iter_mut().chain(&mut b.next_obs) {
        *v = rng.random_range(0.0..1.0);
    }
    b.actions = vec![0.4, -0.7];
    b.rewards = vec![-2.0, 0.5];
    b.terminated = vec![0.0, 1.0];
    let mut agent = Agent::new(&cfg, obs, ACT);
    let before = agent.state().clone();
    agent.update(&b);
    let e0 = before.encoder.as_ref().expect("drq shares its encoder");
    let features = |p: &[f64], x: &[f32]| -> Vec<f64> {
        let mut scratch = EncoderScratch::new(&e0.net, N);
        e0.net
            .forward(p, Norm::Batch { running: None }, &f64s(x), &mut scratch)
            .to_vec()
    };
    let enc = f64s(&e0.params);
    // Targets from the initial networks, the next features through the online encoder.
    let next = features(&enc, &b.next_obs);
    let mu = forward(&before.actor, &f64s(&before.actor_target), &next, None);
    let q_next: Vec<Vec<f64>> = before
        .critics
        .iter()
        .map(|c| forward(&before.critic, &f64s(&c.target), &next, Some(&mu)))
        .collect();
    let y: Vec<f64> = (0..N)
        .map(|i| {
            let q = q_next[0][i].min(q_next[1][i]);
            f64::from(b.rewards[i]) + cfg.gamma * (1.0 - f64::from(b.terminated[i])) * q
        })
        .collect();
    let actions = f64s(&b.actions);
    let loss = |p: &[f64]| -> f64 {
        let f = features(p, &b.obs);
        before
            .critics
            .iter()
            .map(|c| {
                let q = forward(&before.critic, &f64s(&c.params), &f, Some(&actions));
                q.iter().zip(&y).map(|(q, y)| (y - q).powi(2)).sum::<f64>() / N as f64
            })
            .sum()
    };
    let after = agent.state().encoder.as_ref().unwrap();
    let beta1 = after.opt.beta1;
    let mut p = enc.clone();
    let h = 1e-5;
    let mut probed = 0;
    for _ in 0..40 {
        let i = rng.random_range(0..enc.len());
        p[i] = enc[i] + h;
        let up = loss(&p);
        p[i] = enc[i] - h;
        let down = loss(&p);
        p[i] = enc[i];
        let numeric = (up - down) / (2.0 * h);
        let ours = f64::from(after.opt.first_moment()[i]) / (1.0 - beta1);
        assert!(
            (ours - numeric).abs() <= 2e-3 * numeric.abs().max(1e-3),
            "encoder parameter {i}: ours {ours}, numeric {numeric}"
        );
        probed += usize::from(numeric.abs() > 1e-4);
    }
    assert!(probed >= 10, "only {probed} probes carried a gradient");
    assert_ne!(after.params, e0.params, "the encoder learned");
    // The actor's learning rate changes the actor's step, not the encoder's.
    let mut fast = cfg.clone();
    fast.actor_lr = 0.1;
    let mut other = Agent::new(&fast, obs, ACT);
    other.update(&b);
    let other_state = other.state();
    assert_eq!(other_state.encoder.as_ref().unwrap().params, after.params);
    assert_ne!(other_state.actor_params, agent.state().actor_params);
}

/// Random shifts reach networks that each have their own encoder (the `pixels` preset with
/// `augment_shift`): the update differs from the unshifted one, and repeats itself exactly.
#[test]
fn random_shifts_reach_networks_with_their_own_encoders() {
    let obs = trainer::pixels::STACKED_LEN;
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut b = Batch::new(N, obs, ACT);
    for v in b.obs.iter_mut().chain(&mut b.next_obs) {
        *v = rng.random_range(0.0..1.0);
    }
    let updated = |shift: usize| {
        let mut cfg = Config::preset(Preset::Pixels);
        cfg.batch_size = N;
        cfg.augment_shift = shift;
        let mut agent = Agent::new(&cfg, obs, ACT);
        agent.update(&b);
        agent.state().critics[0].params.clone()
    };
    let shifted = updated(4);
    assert_ne!(shifted, updated(0));
    assert_eq!(shifted, updated(4));
}
