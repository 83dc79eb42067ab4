//! Every layer's backward pass against central finite differences, in f64: Linear, ReLU,
//! tanh, batch norm with batch statistics and with running statistics, the input batch norm,
//! the critic's action-input path, the gradient at the main input, and chains of convolutions
//! (the pixel encoder's among them), alone and learning from the head's input gradient.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use trainer::nn::conv::{Conv2d, ConvScratch};
use trainer::nn::encoder::Encoder;
use trainer::nn::{Gradients, Mlp, NetWorkspace, Network, Norm, Workspace};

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

/// The central difference of `f` at `x`.
fn central(mut f: impl FnMut(f64) -> f64, x: f64) -> f64 {
    (f(x + H) - f(x - H)) / (2.0 * H)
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
    let mut d_x = vec![0.0; x.len()];
    mlp.backward(
        &params,
        &x,
        extra,
        &mut ws,
        &c,
        Gradients {
            params: Some(&mut grads),
            extra: Some(&mut d_extra),
            input: Some(&mut d_x),
        },
    );
    let mut moved = x.clone();
    for i in 0..x.len() {
        let numeric = central(
            |v| {
                moved[i] = v;
                loss(mlp, &params, &stats, batch_stats, &moved, extra, &c)
            },
            x[i],
        );
        moved[i] = x[i];
        assert!(
            close(d_x[i], numeric),
            "input {i}: analytic {} numeric {numeric}",
            d_x[i]
        );
    }

    for i in 0..params.len() {
        let orig = params[i];
        let numeric = central(
            |v| {
                params[i] = v;
                loss(mlp, &params, &stats, batch_stats, &x, extra, &c)
            },
            orig,
        );
        params[i] = orig;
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
            let numeric = central(
                |v| {
                    e[i] = v;
                    loss(mlp, &params, &stats, batch_stats, &x, Some(&e), &c)
                },
                orig,
            );
            e[i] = orig;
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
                input: None,
            },
        );
        assert_eq!(only, d_extra);
    }
}

#[test]
fn actor_without_batch_norm() {
    check(&Mlp::actor(3, None, &[6, 5], 2, false), true, 1);
}

#[test]
fn actor_with_batch_norm_batch_statistics() {
    check(&Mlp::actor(3, None, &[6, 5], 2, true), true, 2);
}

#[test]
fn actor_with_batch_norm_running_statistics() {
    check(&Mlp::actor(3, None, &[6, 5], 2, true), false, 3);
}

#[test]
fn critic_action_input_path_without_batch_norm() {
    check(&Mlp::critic(3, 2, None, &[6, 5], 1, false), true, 4);
}

#[test]
fn critic_with_batch_norm_and_action_input() {
    check(&Mlp::critic(3, 2, None, &[6, 5], 1, true), true, 5);
    check(&Mlp::critic(4, 1, None, &[7, 6, 5], 1, true), true, 6);
}

#[test]
fn critic_with_the_action_at_its_input() {
    check(&Mlp::critic(3, 2, None, &[6, 5], 0, false), true, 8);
    check(&Mlp::critic(3, 2, None, &[6, 5], 0, true), true, 9);
}

#[test]
fn heads_behind_drq_trunk() {
    // Layer norm's gamma and beta, its per-row statistics, and the tanh after it.
    check(&Mlp::actor(3, Some(4), &[6, 5], 2, false), true, 21);
    check(&Mlp::critic(3, 2, Some(4), &[6, 5], 0, false), true, 22);
    // The trunk in front of batch-normalised hidden layers, on both statistics.
    check(&Mlp::actor(3, Some(4), &[6, 5], 2, true), true, 23);
    check(&Mlp::critic(3, 2, Some(4), &[6, 5], 1, true), false, 24);
}

#[test]
fn the_trunks_features_do_not_grow_with_its_input() {
    // Without a bias, layer norm makes the trunk blind to its input's scale (once the
    // variance is well above its floor, LN_EPS): what lets the
    // heads read an encoder whose features grow as the critic trains it.
    let mlp = Mlp::actor(5, Some(4), &[3], 1, false);
    let mut rng = ChaCha8Rng::seed_from_u64(25);
    let mut params: Vec<f64> = mlp.init_params(&mut rng, None);
    let (_, b) = mlp.linear_offsets(0);
    params[b..b + 4].fill(0.0);
    let x: Vec<f64> = (0..BATCH * 5).map(|_| rng.random_range(0.0..1.0)).collect();
    let run = |params: &[f64], scale: f64| {
        let mut ws = Workspace::new(&mlp, BATCH);
        let scaled: Vec<f64> = x.iter().map(|v| v * scale).collect();
        mlp.forward(params, Norm::Running(&[]), &scaled, None, &mut ws)
            .to_vec()
    };
    let (small, large) = (run(&params, 100.0), run(&params, 10_000.0));
    for (s, l) in small.iter().zip(&large) {
        assert!((s - l).abs() < 1e-6, "{s} against {l}");
    }
    // And with a bias the same inputs do move it: the check above can fail.
    params[b] = 0.5;
    let (small, large) = (run(&params, 100.0), run(&params, 10_000.0));
    assert!(small.iter().zip(&large).any(|(s, l)| (s - l).abs() > 1e-3));
}

#[test]
fn critic_with_running_statistics() {
    check(&Mlp::critic(3, 2, None, &[6, 5], 1, true), false, 7);
}

/// A chain of convolutions with tanh between them, and its loss `sum(c * output)`.
struct ConvChain {
    layers: Vec<Conv2d>,
    batch: usize,
}

impl ConvChain {
    /// Every layer's output, input first, each after its tanh (the last is linear).
    fn forward(&self, params: &[Vec<f64>], x: &[f64]) -> (Vec<Vec<f64>>, Vec<ConvScratch<f64>>) {
        let mut values = vec![x.to_vec()];
        let mut scratches = Vec::new();
        for (i, (conv, p)) in self.layers.iter().zip(params).enumerate() {
            let mut scratch = ConvScratch::new(conv, self.batch);
            let mut y = vec![0.0; self.batch * conv.output_len()];
            conv.forward(p, values.last().unwrap(), &mut scratch, &mut y);
            if i + 1 < self.layers.len() {
                y.iter_mut().for_each(|v| *v = v.tanh());
            }
            values.push(y);
            scratches.push(scratch);
        }
        (values, scratches)
    }

    fn loss(&self, params: &[Vec<f64>], x: &[f64], c: &[f64]) -> f64 {
        let (values, _) = self.forward(params, x);
        values
            .last()
            .unwrap()
            .iter()
            .zip(c)
            .map(|(y, c)| y * c)
            .sum()
    }
}

/// Analytic gradients of a conv chain against central differences, at `probes` random
/// weights of each layer (and every bias) and `probes` random input values.
fn check_convs(layers: Vec<Conv2d>, batch: usize, probes: usize, seed: u64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let chain = ConvChain { layers, batch };
    let mut params: Vec<Vec<f64>> = chain
        .layers
        .iter()
        .map(|l| l.init_params(&mut rng))
        .collect();
    let x: Vec<f64> = (0..batch * chain.layers[0].input_len())
        .map(|_| rng.random_range(0.0..1.0))
        .collect();
    let last = chain.layers.last().unwrap();
    let c: Vec<f64> = (0..batch * last.output_len())
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();

    let (values, mut scratches) = chain.forward(&params, &x);
    let mut grads: Vec<Vec<f64>> = chain
        .layers
        .iter()
        .map(|l| vec![0.0; l.n_params()])
        .collect();
    let mut dy = c.clone();
    let mut dx = Vec::new();
    for i in (0..chain.layers.len()).rev() {
        let conv = &chain.layers[i];
        let mut d_in = vec![0.0; batch * conv.input_len()];
        conv.backward(
            &params[i],
            &values[i],
            &mut scratches[i],
            &dy,
            Some(&mut grads[i]),
            Some(&mut d_in),
        );
        if i > 0 {
            // Through the previous layer's tanh.
            dy = d_in
                .iter()
                .zip(&values[i])
                .map(|(g, v)| g * (1.0 - v * v))
                .collect();
        } else {
            dx = d_in;
        }
    }

    let numeric = |params: &mut Vec<Vec<f64>>, layer: usize, at: usize| {
        let orig = params[layer][at];
        let n = central(
            |v| {
                params[layer][at] = v;
                chain.loss(params, &x, &c)
            },
            orig,
        );
        params[layer][at] = orig;
        n
    };
    for (layer, conv) in chain.layers.iter().enumerate() {
        let weights = conv.n_params() - conv.filters;
        let picks: Vec<usize> = (0..probes)
            .map(|_| rng.random_range(0..weights))
            .chain(weights..conv.n_params())
            .collect();
        for at in picks {
            let n = numeric(&mut params, layer, at);
            assert!(
                close(grads[layer][at], n),
                "layer {layer} param {at}: analytic {} numeric {n}",
                grads[layer][at]
            );
        }
    }
    for _ in 0..probes {
        let at = rng.random_range(0..x.len());
        let mut moved = x.clone();
        let n = central(
            |v| {
                moved[at] = v;
                chain.loss(&params, &moved, &c)
            },
            x[at],
        );
        assert!(
            close(dx[at], n),
            "input {at}: analytic {} numeric {n}",
            dx[at]
        );
    }
}

#[test]
fn the_pixel_encoders_convolutions() {
    // The `pixels` preset's encoder: 64x64 frames, 3 stacked (9 channels), three 3x3 layers of
    // 32 filters at stride 2 (64 -> 31 -> 15 -> 7).
    let layers = vec![
        Conv2d::new([64, 64, 9], 32, 3, 2).unwrap(),
        Conv2d::new([31, 31, 32], 32, 3, 2).unwrap(),
        Conv2d::new([15, 15, 32], 32, 3, 2).unwrap(),
    ];
    check_convs(layers, 2, 40, 11);
}

#[test]
fn convolutions_of_other_shapes() {
    // Stride 1, an even kernel, a non-square image, a stride that skips the last column.
    let layers = vec![
        Conv2d::new([7, 9, 2], 3, 2, 1).unwrap(),
        Conv2d::new([6, 8, 3], 4, 3, 2).unwrap(),
    ];
    check_convs(layers, 3, 60, 12);
}

#[test]
fn convolutions_on_every_kernel_block() {
    // Filter counts that take each filter block (6: 2 wide, 40: 8, 48: 16, 5: 1, 4: 4), kernel
    // rows longer than one patch block (3 x 12 = 36 > 32 values), and output pixel counts that
    // leave partial tiles.
    let layers = vec![
        Conv2d::new([11, 13, 5], 6, 3, 1).unwrap(),
        Conv2d::new([9, 11, 6], 40, 2, 2).unwrap(),
        Conv2d::new([4, 5, 40], 48, 3, 1).unwrap(),
    ];
    check_convs(layers, 3, 40, 13);
    let layers = vec![
        Conv2d::new([8, 8, 12], 5, 3, 2).unwrap(),
        Conv2d::new([3, 3, 5], 4, 2, 1).unwrap(),
    ];
    check_convs(layers, 1, 40, 14);
}

/// A direct convolution, value by value: the definition the kernels are checked against.
fn direct_convolution(conv: &Conv2d, params: &[f64], x: &[f64], batch: usize) -> Vec<f64> {
    let [_, w, c] = conv.input;
    let [oh, ow, f] = conv.output_shape();
    let (k, s, patch) = (conv.kernel, conv.stride, conv.patch_len());
    let mut y = vec![0.0; batch * oh * ow * f];
    for b in 0..batch {
        for (oy, ox, filter) in output_grid(oh, ow, f) {
            let mut sum = params[patch * f + filter];
            for ky in 0..k {
                for kx in 0..k {
                    for ch in 0..c {
                        let v =
                            x[b * conv.input_len() + ((oy * s + ky) * w + ox * s + kx) * c + ch];
                        sum += v * params[((ky * k + kx) * c + ch) * f + filter];
                    }
                }
            }
            y[((b * oh + oy) * ow + ox) * f + filter] = sum;
        }
    }
    y
}

fn output_grid(a: usize, b: usize, c: usize) -> impl Iterator<Item = (usize, usize, usize)> {
    (0..a).flat_map(move |i| (0..b).flat_map(move |j| (0..c).map(move |k| (i, j, k))))
}

#[test]
fn the_forward_pass_is_the_direct_convolution() {
    let mut rng = ChaCha8Rng::seed_from_u64(15);
    for (input, filters, kernel, stride, batch) in [
        ([64, 64, 9], 32, 3, 2, 3),
        ([11, 13, 5], 6, 3, 1, 2),
        ([9, 11, 6], 40, 2, 2, 1),
        ([5, 7, 33], 3, 5, 1, 4),
    ] {
        let conv = Conv2d::new(input, filters, kernel, stride).unwrap();
        let params: Vec<f64> = conv.init_params(&mut rng);
        let x: Vec<f64> = (0..batch * conv.input_len())
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let mut scratch = ConvScratch::new(&conv, batch);
        let mut y = vec![0.0; batch * conv.output_len()];
        conv.forward(&params, &x, &mut scratch, &mut y);
        let want = direct_convolution(&conv, &params, &x, batch);
        for (i, (a, b)) in y.iter().zip(&want).enumerate() {
            assert!(
                (a - b).abs() <= 1e-12,
                "{conv:?} output {i}: {a} against {b}"
            );
        }
        for (filter, sum) in scratch.column_sums().iter().enumerate() {
            let want: f64 = want.iter().skip(filter).step_by(filters).sum();
            assert!((sum - want).abs() <= 1e-9, "{conv:?} column sum {filter}");
        }
    }
}

/// Every pass of one layer in f32, its halves on one thread or on two.
fn passes_bits(conv: &Conv2d, batch: usize, parallel: bool) -> Vec<u32> {
    let mut rng = ChaCha8Rng::seed_from_u64(16);
    let params: Vec<f32> = conv.init_params(&mut rng);
    let x: Vec<f32> = (0..batch * conv.input_len())
        .map(|_| rng.random_range(0.0..1.0))
        .collect();
    let dy: Vec<f32> = (0..batch * conv.output_len())
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let mut scratch = ConvScratch::new(conv, batch);
    scratch.set_parallel(parallel);
    let mut y = vec![0.0f32; batch * conv.output_len()];
    let mut d_params = vec![0.0f32; conv.n_params()];
    let mut dx = vec![0.0f32; batch * conv.input_len()];
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    pool.install(|| {
        conv.forward(&params, &x, &mut scratch, &mut y);
        conv.backward(
            &params,
            &x,
            &mut scratch,
            &dy,
            Some(&mut d_params),
            Some(&mut dx),
        );
    });
    y.iter()
        .chain(scratch.column_sums())
        .chain(&d_params)
        .chain(&dx)
        .map(|v| v.to_bits())
        .collect()
}

#[test]
fn one_thread_and_two_give_the_same_bits() {
    for (input, filters, batch) in [
        ([31, 31, 32], 32, 7),
        ([15, 15, 32], 32, 16),
        ([9, 11, 6], 40, 1),
    ] {
        let conv = Conv2d::new(input, filters, 3, 2).unwrap();
        assert_eq!(
            passes_bits(&conv, batch, false),
            passes_bits(&conv, batch, true),
            "{conv:?} at batch {batch}"
        );
    }
}

/// The pixel networks' gradient path, through [`Network`]: a critic head (the action entering
/// at its second layer) behind an encoder, with batch norm on batch statistics if asked, its
/// parameter gradients (the encoder's from the head's input gradient) and the action's.
fn check_pixel_network(encoder: Encoder, probes: usize, seed: u64) {
    check_pixel_network_head(encoder, None, 1, probes, seed);
}

/// [`check_pixel_network`] with a trunk of `trunk` features and the action entering at
/// hidden layer `action_layer`.
fn check_pixel_network_head(
    encoder: Encoder,
    trunk: Option<usize>,
    action_layer: usize,
    probes: usize,
    seed: u64,
) {
    let batch = 3;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let batch_norm = encoder.batch_norm;
    let head = Mlp::critic(
        encoder.features(),
        2,
        trunk,
        &[6, 5],
        action_layer,
        batch_norm,
    );
    let net = Network {
        encoder: Some(encoder),
        head,
    };
    let mut params: Vec<f64> = net.init_params(&mut rng, None);
    // Batch norm's scales and shifts off 1 and 0, so that their paths carry gradients of
    // a useful size.
    for p in params.iter_mut() {
        *p += rng.random_range(-0.1..0.1);
    }
    let x: Vec<f64> = (0..batch * net.input_dim())
        .map(|_| rng.random_range(0.0..1.0))
        .collect();
    let mut action: Vec<f64> = (0..batch * 2)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let c: Vec<f64> = (0..batch).map(|_| rng.random_range(-1.0..1.0)).collect();
    let loss = |params: &[f64], action: &[f64]| {
        let mut ws = NetWorkspace::new(&net, batch);
        let out = net.forward(
            params,
            Norm::Batch { running: None },
            &x,
            Some(action),
            &mut ws,
        );
        out.iter().zip(&c).map(|(o, c)| o * c).sum::<f64>()
    };

    let mut ws = NetWorkspace::new(&net, batch);
    net.forward(
        &params,
        Norm::Batch { running: None },
        &x,
        Some(&action),
        &mut ws,
    );
    let mut grads = vec![0.0; net.n_params()];
    let mut d_action = vec![0.0; action.len()];
    net.backward(
        &params,
        &x,
        Some(&action),
        &mut ws,
        &c,
        Gradients {
            params: Some(&mut grads),
            extra: Some(&mut d_action),
            input: None,
        },
    );
    let encoder_params = net.encoder.as_ref().unwrap().n_params();
    for k in 0..probes {
        // Half the probes in the encoder, whose parameters are a small share of the whole.
        let at = if k % 2 == 0 {
            rng.random_range(0..encoder_params)
        } else {
            rng.random_range(0..params.len())
        };
        let orig = params[at];
        let numeric = central(
            |v| {
                params[at] = v;
                loss(&params, &action)
            },
            orig,
        );
        params[at] = orig;
        assert!(
            close(grads[at], numeric),
            "param {at}: analytic {} numeric {numeric}",
            grads[at]
        );
    }
    for at in 0..action.len() {
        let orig = action[at];
        let numeric = central(
            |v| {
                action[at] = v;
                loss(&params, &action)
            },
            orig,
        );
        action[at] = orig;
        assert!(
            close(d_action[at], numeric),
            "action {at}: analytic {} numeric {numeric}",
            d_action[at]
        );
    }
}

#[test]
fn the_encoder_learns_from_the_heads_input_gradient() {
    for (batch_norm, seed) in [(false, 13), (true, 15)] {
        check_pixel_network(
            Encoder::new([12, 12, 3], &[4, 5], 3, 2, batch_norm).unwrap(),
            200,
            seed,
        );
    }
    // The `drq` preset's head: the trunk in front of the critic, no batch norm.
    check_pixel_network_head(
        Encoder::new([12, 12, 3], &[4, 5], 3, 2, false).unwrap(),
        Some(4),
        0,
        200,
        16,
    );
    // The `pixels` preset's networks, batch norm in the encoder and the head.
    check_pixel_network(Encoder::paper([64, 64, 9], true).unwrap(), 60, 14);
}
