//! Every layer's backward pass against central finite differences, in f64: Linear, ReLU,
//! tanh, batch norm with batch statistics and with running statistics, the input batch norm,
//! and the critic's action-input path.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use trainer::nn::{Gradients, Mlp, Norm, Workspace};

const BATCH: usize = 5;
const H: f64 = 1e-6;
const TOL: f64 = 1e-6;

/// Batch statistics (training) or the given running statistics (eval mode).
fn norm_mode(batch_stats: bool, stats: &[f64]) -> Norm<'_, f64> {
    if batch_stats {
        Norm::Batch { running: None }
    } else {
        Norm::Running(stats)
    }
}

/// A scalar loss of the network's output: sum of c * out, with fixed random c.
fn loss(
    mlp: &Mlp,
    params: &[f64],
    stats: &[f64],
    batch_stats: bool,
    x: &[f64],
    extra: Option<&[f64]>,
    c: &[f64],
) -> f64 {
    let mut ws = Workspace::new(mlp, BATCH);
    let norm = norm_mode(batch_stats, stats);
    let out = mlp.forward(params, norm, x, extra, &mut ws);
    out.iter().zip(c).map(|(o, c)| o * c).sum()
}

fn close(analytic: f64, numeric: f64) -> bool {
    (analytic - numeric).abs() <= TOL * (1.0 + analytic.abs().max(numeric.abs()))
}

fn check(mlp: &Mlp, batch_stats: bool, seed: u64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut params: Vec<f64> = mlp.init_params(&mut rng, Some(trainer::nn::FINAL_LAYER_INIT));
    // Move batch norm's gamma and beta and the tiny final layer off their initial values so
    // that every path carries a gradient of a useful size.
    for p in params.iter_mut() {
        *p += rng.random_range(-0.5..0.5);
    }
    let mut stats: Vec<f64> = mlp.init_stats();
    for (i, s) in stats.iter_mut().enumerate() {
        *s = if i % 2 == 0 {
            rng.random_range(-0.3..0.3)
        } else {
            rng.random_range(0.5..2.0)
        };
    }
    // init_stats lays out [mean.., var..] per layer; any positive entries serve as variances
    // only where they land in the variance halves, so force positivity everywhere.
    stats.iter_mut().for_each(|s| *s = s.abs() + 0.1);
    let x: Vec<f64> = (0..BATCH * mlp.input_dim)
        .map(|_| rng.random_range(-2.0..2.0))
        .collect();
    let extra: Vec<f64> = (0..BATCH * mlp.extra_dim())
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let extra = (mlp.extra_dim() > 0).then_some(&extra[..]);
    let c: Vec<f64> = (0..BATCH * mlp.output_dim())
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();

    let mut ws = Workspace::new(mlp, BATCH);
    let norm = norm_mode(batch_stats, &stats);
    mlp.forward(&params, norm, &x, extra, &mut ws);
    let mut grads = vec![0.0; mlp.n_params()];
    let mut d_extra = vec![0.0; BATCH * mlp.extra_dim()];
    mlp.backward(
        &params,
        &x,
        extra,
        &mut ws,
        &c,
        Gradients {
            params: Some(&mut grads),
            extra: Some(&mut d_extra),
        },
    );

    for i in 0..params.len() {
        let orig = params[i];
        params[i] = orig + H;
        let up = loss(mlp, &params, &stats, batch_stats, &x, extra, &c);
        params[i] = orig - H;
        let down = loss(mlp, &params, &stats, batch_stats, &x, extra, &c);
        params[i] = orig;
        let numeric = (up - down) / (2.0 * H);
        assert!(
            close(grads[i], numeric),
            "param {i}: analytic {} numeric {numeric}",
            grads[i]
        );
    }
    if let Some(e) = extra {
        let mut e = e.to_vec();
        for i in 0..e.len() {
            let orig = e[i];
            e[i] = orig + H;
            let up = loss(mlp, &params, &stats, batch_stats, &x, Some(&e), &c);
            e[i] = orig - H;
            let down = loss(mlp, &params, &stats, batch_stats, &x, Some(&e), &c);
            e[i] = orig;
            let numeric = (up - down) / (2.0 * H);
            assert!(
                close(d_extra[i], numeric),
                "action input {i}: analytic {} numeric {numeric}",
                d_extra[i]
            );
        }
        // The input-gradient-only pass (the actor update's) gives the same action gradient.
        let mut ws = Workspace::new(mlp, BATCH);
        let norm = norm_mode(batch_stats, &stats);
        mlp.forward(&params, norm, &x, extra, &mut ws);
        let mut only = vec![0.0; d_extra.len()];
        mlp.backward(
            &params,
            &x,
            extra,
            &mut ws,
            &c,
            Gradients {
                params: None,
                extra: Some(&mut only),
            },
        );
        assert_eq!(only, d_extra);
    }
}

#[test]
fn actor_without_batch_norm() {
    check(&Mlp::actor(3, &[6, 5], 2, false), true, 1);
}

#[test]
fn actor_with_batch_norm_batch_statistics() {
    check(&Mlp::actor(3, &[6, 5], 2, true), true, 2);
}

#[test]
fn actor_with_batch_norm_running_statistics() {
    check(&Mlp::actor(3, &[6, 5], 2, true), false, 3);
}

#[test]
fn critic_action_input_path_without_batch_norm() {
    check(&Mlp::critic(3, 2, &[6, 5], 1, false), true, 4);
}

#[test]
fn critic_with_batch_norm_and_action_input() {
    check(&Mlp::critic(3, 2, &[6, 5], 1, true), true, 5);
    check(&Mlp::critic(4, 1, &[7, 6, 5], 1, true), true, 6);
}

#[test]
fn critic_with_the_action_at_its_input() {
    check(&Mlp::critic(3, 2, &[6, 5], 0, false), true, 8);
    check(&Mlp::critic(3, 2, &[6, 5], 0, true), true, 9);
}

#[test]
fn critic_with_running_statistics() {
    check(&Mlp::critic(3, 2, &[6, 5], 1, true), false, 7);
}
