//! Multilayer perceptrons with explicit forward and backward passes: Linear layers, optional
//! batch norm (train mode with batch statistics, eval mode with running statistics) or layer
//! norm (DrQ-v2's trunk), ReLU / tanh / identity, and an optional extra input entering at one
//! layer (the critic's action).
//!
//! Parameters, gradients and running statistics are flat vectors (one per network), so Adam,
//! Polyak averaging and checkpoints are single loops over slices; every activation buffer is
//! allocated once in a [`Workspace`] for a fixed batch size.
//!
//! ```
//! use trainer::nn::{Mlp, Norm, Workspace};
//! use rand::SeedableRng;
//! let critic = Mlp::critic(3, 1, None, &[8, 8], 1, true);
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
//! let params: Vec<f32> = critic.init_params(&mut rng, Some(trainer::nn::FINAL_LAYER_INIT));
//! let mut ws = Workspace::new(&critic, 4);
//! let (s, a) = (vec![0.1f32; 4 * 3], vec![0.5f32; 4]);
//! let q = critic.forward(&params, Norm::Batch { running: None }, &s, Some(&a), &mut ws);
//! assert_eq!(q.len(), 4);
//! ```

use super::batch_norm::{BnBuffers, batch_norm_backward, batch_norm_forward, norm_stats};
use super::gemm::{Op, Real, matmul};
use super::layer_norm::{LnBuffers, layer_norm_backward, layer_norm_forward};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Batch norm's variance floor (PyTorch's default).
pub const BN_EPS: f64 = 1e-5;
/// Range of the final layer's uniform initialisation for low-dimensional inputs
/// (Lillicrap et al. 2015, supplement 7).
pub const FINAL_LAYER_INIT: f64 = 3e-3;
/// The same range for pixel inputs (Lillicrap et al. 2015, supplement 7).
pub const FINAL_LAYER_INIT_PIXELS: f64 = 3e-4;

/// A layer's nonlinearity.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Activation {
    /// `max(0, x)`.
    Relu,
    /// `tanh(x)` (bounded actions).
    Tanh,
    /// No nonlinearity (the critic's value output).
    Identity,
}

/// One Linear layer, optionally followed by batch norm, then its activation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LayerSpec {
    /// Width of the main input (the previous layer's output).
    pub main_in: usize,
    /// Width of the extra input this layer also reads (0 if none).
    pub extra_in: usize,
    /// Output width.
    pub outputs: usize,
    /// Batch norm between the Linear map and the activation.
    pub batch_norm: bool,
    /// Layer norm between the Linear map and the activation (never with batch norm).
    #[serde(default)]
    pub layer_norm: bool,
    /// The nonlinearity.
    pub activation: Activation,
    // Offsets into the flat parameter vector: weights (main_in + extra_in) x outputs,
    // row-major, main rows first; bias; then gamma and beta if batch_norm or layer_norm.
    w: usize,
    b: usize,
    gamma: usize,
    beta: usize,
    // Offsets into the running-statistics vector: mean then variance.
    stats: usize,
}

/// An MLP's architecture and the layout of its flat parameter and statistics vectors.
///
/// ```
/// let actor = trainer::nn::Mlp::actor(3, None, &[400, 300], 1, false);
/// assert_eq!(actor.n_params(), (3 * 400 + 400) + (400 * 300 + 300) + (300 + 1));
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Mlp {
    /// Input width.
    pub input_dim: usize,
    /// The layers, input to output.
    pub layers: Vec<LayerSpec>,
    /// Batch norm on the input itself: offsets of gamma, beta and the statistics.
    input_bn: Option<(usize, usize, usize)>,
    /// Index of the layer that reads the extra input, if any.
    extra_layer: Option<usize>,
    n_params: usize,
    n_stats: usize,
}

/// Offsets of an MLP's batch norms: `(gamma, beta, statistics)` for the input batch norm
/// and for each layer that has one. Statistics hold the means, then the variances.
#[derive(Clone, Debug, PartialEq)]
pub struct BatchNormOffsets {
    /// The input batch norm.
    pub input: Option<(usize, usize, usize)>,
    /// Each layer's batch norm, if it has one.
    pub layers: Vec<Option<(usize, usize, usize)>>,
}

/// What a backward pass writes.
///
/// With `params`, every parameter's gradient (overwriting). With `extra`, dLoss/dExtra for the
/// extra input; with `input`, dLoss/dInput for the main input (what a convolutional encoder in
/// front of the network learns from). Without `params` or `input` the pass stops at the extra
/// input, skipping the work that only they need (the actor update's pass through the critic).
pub struct Gradients<'a, T> {
    /// Parameter gradients, laid out as the parameters.
    pub params: Option<&'a mut [T]>,
    /// Gradient with respect to the extra input (batch x extra width).
    pub extra: Option<&'a mut [T]>,
    /// Gradient with respect to the main input (batch x input width), overwriting.
    pub input: Option<&'a mut [T]>,
}

/// How batch norm layers normalise in a forward pass.
pub enum Norm<'a, T> {
    /// With the batch's own statistics (training); if `running` is given, the running
    /// statistics are moved towards them with the given momentum.
    Batch {
        /// Running statistics to update, and the momentum.
        running: Option<(&'a mut [T], T)>,
    },
    /// With the running statistics (acting and evaluation).
    Running(&'a [T]),
}

#[derive(Clone, Debug)]
struct LayerBuffers<T> {
    bn: Option<BnBuffers<T>>,
    ln: Option<LnBuffers<T>>,
    h: Vec<T>,
    dh: Vec<T>,
}

/// Activation buffers for one MLP at one batch size, allocated once.
///
/// ```
/// let mlp = trainer::nn::Mlp::actor(3, None, &[16], 1, true);
/// let ws = trainer::nn::Workspace::<f32>::new(&mlp, 32);
/// assert_eq!(ws.batch(), 32);
/// ```
#[derive(Clone, Debug)]
pub struct Workspace<T> {
    batch: usize,
    batch_stats: bool,
    parallel: bool,
    input_bn: Option<BnBuffers<T>>,
    input_y: Vec<T>,
    d_input: Vec<T>,
    layers: Vec<LayerBuffers<T>>,
}

impl<T: Real> Workspace<T> {
    /// Buffers for `mlp` at `batch` rows.
    pub fn new(mlp: &Mlp, batch: usize) -> Self {
        let input_bn = mlp.input_bn.is_some();
        let n_in = if input_bn { batch * mlp.input_dim } else { 0 };
        Workspace {
            batch,
            batch_stats: false,
            parallel: false,
            input_bn: input_bn.then(|| BnBuffers::new(batch, mlp.input_dim)),
            input_y: vec![T::zero(); n_in],
            d_input: vec![T::zero(); n_in],
            layers: mlp
                .layers
                .iter()
                .map(|l| LayerBuffers {
                    bn: l.batch_norm.then(|| BnBuffers::new(batch, l.outputs)),
                    ln: l.layer_norm.then(|| LnBuffers::new(batch, l.outputs)),
                    h: vec![T::zero(); batch * l.outputs],
                    dh: vec![T::zero(); batch * l.outputs],
                })
                .collect(),
        }
    }

    /// Splits each layer's two backward products across the current rayon pool's threads.
    pub fn set_parallel(&mut self, parallel: bool) {
        self.parallel = parallel;
    }

    /// The batch size these buffers hold.
    pub fn batch(&self) -> usize {
        self.batch
    }

    /// The output of the last forward pass.
    pub fn output(&self) -> &[T] {
        &self.layers.last().expect("an MLP has layers").h
    }
}

/// What normalises a layer's Linear output before its activation.
#[derive(Clone, Copy, PartialEq)]
enum Normalisation {
    None,
    Batch,
    Layer,
}

/// Width of the trunk's output in front of each head, when it has one: DrQ-v2's
/// `feature_dim` (Yarats et al. 2021, cfgs/config.yaml).
pub const DRQ_TRUNK: usize = 50;

impl Mlp {
    /// Builds an MLP from layer widths. `extra` is `(layer index, width)` of an extra input.
    fn build(
        input_dim: usize,
        widths: &[(usize, Normalisation, Activation)],
        input_batch_norm: bool,
        extra: Option<(usize, usize)>,
    ) -> Self {
        let mut n_params = 0;
        let mut n_stats = 0;
        let take = |n: &mut usize, k: usize| {
            let at = *n;
            *n += k;
            at
        };
        let input_bn = input_batch_norm.then(|| {
            let g = take(&mut n_params, input_dim);
            let b = take(&mut n_params, input_dim);
            let s = take(&mut n_stats, 2 * input_dim);
            (g, b, s)
        });
        let mut main_in = input_dim;
        let mut layers = Vec::with_capacity(widths.len());
        for (i, &(outputs, norm, activation)) in widths.iter().enumerate() {
            let extra_in = match extra {
                Some((at, width)) if at == i => width,
                _ => 0,
            };
            let w = take(&mut n_params, (main_in + extra_in) * outputs);
            let b = take(&mut n_params, outputs);
            let (gamma, beta, stats) = match norm {
                Normalisation::Batch => (
                    take(&mut n_params, outputs),
                    take(&mut n_params, outputs),
                    take(&mut n_stats, 2 * outputs),
                ),
                Normalisation::Layer => (
                    take(&mut n_params, outputs),
                    take(&mut n_params, outputs),
                    0,
                ),
                Normalisation::None => (0, 0, 0),
            };
            layers.push(LayerSpec {
                main_in,
                extra_in,
                outputs,
                batch_norm: norm == Normalisation::Batch,
                layer_norm: norm == Normalisation::Layer,
                activation,
                w,
                b,
                gamma,
                beta,
                stats,
            });
            main_in = outputs;
        }
        Mlp {
            input_dim,
            layers,
            input_bn,
            extra_layer: extra.map(|(at, _)| at),
            n_params,
            n_stats,
        }
    }

    /// DrQ-v2's trunk (Yarats et al. 2021, drqv2.py: Linear, LayerNorm, Tanh), `width` wide,
    /// as the first layer of a head, or nothing.
    fn trunk(width: Option<usize>) -> Vec<(usize, Normalisation, Activation)> {
        width
            .map(|w| (w, Normalisation::Layer, Activation::Tanh))
            .into_iter()
            .collect()
    }

    /// The paper's actor: (batch norm on the state,) (a trunk of `trunk` features: Linear,
    /// layer norm and tanh, as DrQ-v2's,) hidden ReLU layers (each with batch norm), and a
    /// tanh output of `act_dim`.
    ///
    /// ```
    /// let a = trainer::nn::Mlp::actor(17, None, &[400, 300], 6, true);
    /// assert_eq!(a.layers.len(), 3);
    /// let pixels = trainer::nn::Mlp::actor(1568, Some(50), &[200, 200], 1, false);
    /// assert!(pixels.layers[0].layer_norm && pixels.layers[1].main_in == 50);
    /// ```
    pub fn actor(
        obs_dim: usize,
        trunk: Option<usize>,
        hidden: &[usize],
        act_dim: usize,
        batch_norm: bool,
    ) -> Self {
        let bn = if batch_norm {
            Normalisation::Batch
        } else {
            Normalisation::None
        };
        let mut widths = Self::trunk(trunk);
        widths.extend(hidden.iter().map(|&h| (h, bn, Activation::Relu)));
        widths.push((act_dim, Normalisation::None, Activation::Tanh));
        Self::build(obs_dim, &widths, batch_norm, None)
    }

    /// The paper's critic: (batch norm on the state,) (a trunk as the actor's,) hidden ReLU
    /// layers, the action entering at hidden layer `action_layer` (1 in the paper: the
    /// second; 0: with the state or the trunk's features, as RLtools, CleanRL and DrQ-v2 do),
    /// batch norm on the layers before the action, and a linear scalar output.
    ///
    /// ```
    /// let q = trainer::nn::Mlp::critic(17, 6, None, &[400, 300], 1, true);
    /// assert_eq!(q.layers[1].extra_in, 6);
    /// let pixels = trainer::nn::Mlp::critic(1568, 1, Some(50), &[200, 200], 0, false);
    /// assert_eq!((pixels.layers[1].main_in, pixels.layers[1].extra_in), (50, 1));
    /// ```
    pub fn critic(
        obs_dim: usize,
        act_dim: usize,
        trunk: Option<usize>,
        hidden: &[usize],
        action_layer: usize,
        batch_norm: bool,
    ) -> Self {
        assert!(
            action_layer < hidden.len(),
            "the action enters at a hidden layer"
        );
        let mut widths = Self::trunk(trunk);
        let first_hidden = widths.len();
        widths.extend(hidden.iter().enumerate().map(|(i, &h)| {
            let bn = if batch_norm && i < action_layer {
                Normalisation::Batch
            } else {
                Normalisation::None
            };
            (h, bn, Activation::Relu)
        }));
        widths.push((1, Normalisation::None, Activation::Identity));
        let extra = (first_hidden + action_layer, act_dim);
        Self::build(obs_dim, &widths, batch_norm, Some(extra))
    }

    /// Where each batch norm's gamma, beta and running statistics live in the flat vectors.
    pub fn batch_norm_offsets(&self) -> BatchNormOffsets {
        BatchNormOffsets {
            input: self.input_bn,
            layers: self
                .layers
                .iter()
                .map(|l| l.batch_norm.then_some((l.gamma, l.beta, l.stats)))
                .collect(),
        }
    }

    /// Offsets of layer `i`'s layer norm scales and shifts in the parameter vector, if it
    /// has a layer norm.
    pub fn layer_norm_offsets(&self, i: usize) -> Option<(usize, usize)> {
        let l = &self.layers[i];
        l.layer_norm.then_some((l.gamma, l.beta))
    }

    /// Offsets of layer `i`'s weights (`inputs x outputs`, row-major, main rows first) and
    /// bias in the parameter vector.
    pub fn linear_offsets(&self, i: usize) -> (usize, usize) {
        (self.layers[i].w, self.layers[i].b)
    }

    /// Number of trainable parameters.
    pub fn n_params(&self) -> usize {
        self.n_params
    }

    /// Number of running-statistics entries (batch norm means and variances).
    pub fn n_stats(&self) -> usize {
        self.n_stats
    }

    /// Output width.
    pub fn output_dim(&self) -> usize {
        self.layers.last().map_or(0, |l| l.outputs)
    }

    /// Width of the extra input (0 if none).
    pub fn extra_dim(&self) -> usize {
        self.extra_layer.map_or(0, |i| self.layers[i].extra_in)
    }

    /// Multiply-accumulates of one forward pass for one sample.
    pub fn macs(&self) -> usize {
        self.layers
            .iter()
            .map(|l| (l.main_in + l.extra_in) * l.outputs)
            .sum()
    }

    /// Hidden layers' weights and biases uniform in `+-1/sqrt(fan_in)`, the output layer's in
    /// `+-output_range` (the paper's [`FINAL_LAYER_INIT`]; `None`: the fan-in rule too,
    /// PyTorch's default), batch norm `gamma = 1, beta = 0`.
    pub fn init_params<T: Real>(&self, rng: &mut impl Rng, output_range: Option<f64>) -> Vec<T> {
        let mut p = vec![T::zero(); self.n_params];
        if let Some((g, _, _)) = self.input_bn {
            p[g..g + self.input_dim].fill(T::one());
        }
        let last = self.layers.len() - 1;
        for (i, l) in self.layers.iter().enumerate() {
            let fan_in = (l.main_in + l.extra_in) as f64;
            let r = match output_range {
                Some(r) if i == last => r,
                _ => 1.0 / fan_in.sqrt(),
            };
            let n_w = (l.main_in + l.extra_in) * l.outputs;
            for v in &mut p[l.w..l.w + n_w] {
                *v = T::of(rng.random_range(-r..r));
            }
            for v in &mut p[l.b..l.b + l.outputs] {
                *v = T::of(rng.random_range(-r..r));
            }
            if l.batch_norm || l.layer_norm {
                p[l.gamma..l.gamma + l.outputs].fill(T::one());
            }
        }
        p
    }

    /// Fresh running statistics: means 0, variances 1.
    pub fn init_stats<T: Real>(&self) -> Vec<T> {
        let mut s = vec![T::zero(); self.n_stats];
        let mut set_var = |at: usize, n: usize| s[at + n..at + 2 * n].fill(T::one());
        if let Some((_, _, at)) = self.input_bn {
            set_var(at, self.input_dim);
        }
        for l in self.layers.iter().filter(|l| l.batch_norm) {
            set_var(l.stats, l.outputs);
        }
        s
    }

    /// Ranges of the weight matrices in the parameter vector (where an L2 penalty applies).
    pub fn weight_ranges(&self) -> impl Iterator<Item = std::ops::Range<usize>> + '_ {
        self.layers
            .iter()
            .map(|l| l.w..l.w + (l.main_in + l.extra_in) * l.outputs)
    }

    /// Runs the network on `x` (batch x input_dim) and `extra` (batch x extra width), and
    /// returns the output (batch x output_dim), which stays in `ws`.
    pub fn forward<'w, T: Real>(
        &self,
        params: &[T],
        mut norm: Norm<'_, T>,
        x: &[T],
        extra: Option<&[T]>,
        ws: &'w mut Workspace<T>,
    ) -> &'w [T] {
        let batch = ws.batch;
        assert_eq!(params.len(), self.n_params);
        assert_eq!(x.len(), batch * self.input_dim);
        assert_eq!(extra.map_or(0, <[T]>::len), batch * self.extra_dim());
        ws.batch_stats = matches!(norm, Norm::Batch { .. });

        if let Some((g, b, s)) = self.input_bn {
            ws.input_y.copy_from_slice(x);
            batch_norm_forward(
                &mut ws.input_y,
                ws.input_bn
                    .as_mut()
                    .expect("allocated with input batch norm"),
                &params[g..g + self.input_dim],
                &params[b..b + self.input_dim],
                norm_stats(&mut norm, s, self.input_dim),
                batch,
            );
        }
        for i in 0..self.layers.len() {
            let l = &self.layers[i];
            let (before, rest) = ws.layers.split_at_mut(i);
            let buf = &mut rest[0];
            let input: &[T] = match (i, before.last()) {
                (0, _) if self.input_bn.is_some() => &ws.input_y,
                (0, _) => x,
                (_, Some(prev)) => &prev.h,
                (_, None) => unreachable!("layer i > 0 has a predecessor"),
            };
            let bias = &params[l.b..l.b + l.outputs];
            for row in buf.h.chunks_exact_mut(l.outputs) {
                row.copy_from_slice(bias);
            }
            let w_main = &params[l.w..l.w + l.main_in * l.outputs];
            matmul(
                &mut buf.h,
                T::one(),
                Op::N(input),
                Op::N(w_main),
                (batch, l.main_in, l.outputs),
            );
            if l.extra_in > 0 {
                let w_extra = &params[l.w + l.main_in * l.outputs..l.b];
                let e = extra.expect("checked above: the extra input is present");
                matmul(
                    &mut buf.h,
                    T::one(),
                    Op::N(e),
                    Op::N(w_extra),
                    (batch, l.extra_in, l.outputs),
                );
            }
            if let Some(bn) = buf.bn.as_mut() {
                batch_norm_forward(
                    &mut buf.h,
                    bn,
                    &params[l.gamma..l.gamma + l.outputs],
                    &params[l.beta..l.beta + l.outputs],
                    norm_stats(&mut norm, l.stats, l.outputs),
                    batch,
                );
            }
            if let Some(ln) = buf.ln.as_mut() {
                layer_norm_forward(
                    &mut buf.h,
                    ln,
                    &params[l.gamma..l.gamma + l.outputs],
                    &params[l.beta..l.beta + l.outputs],
                );
            }
            match l.activation {
                Activation::Relu => buf.h.iter_mut().for_each(|v| *v = v.max(T::zero())),
                Activation::Tanh => buf.h.iter_mut().for_each(|v| *v = v.tanh()),
                Activation::Identity => {}
            }
        }
        ws.output()
    }

    /// Back-propagates `d_out` (dLoss/dOutput, batch x output_dim) through the last forward
    /// pass, writing what `out` asks for (see [`Gradients`]). With a parallel workspace, each
    /// layer's weight-gradient and input-gradient products run on two threads; the result is
    /// the same bit for bit.
    pub fn backward<T: Real>(
        &self,
        params: &[T],
        x: &[T],
        extra: Option<&[T]>,
        ws: &mut Workspace<T>,
        d_out: &[T],
        out: Gradients<'_, T>,
    ) {
        let Gradients {
            params: mut grads,
            extra: mut d_extra,
            input: mut d_x,
        } = out;
        let batch = ws.batch;
        let parallel = ws.parallel;
        let n = self.layers.len();
        ws.layers[n - 1].dh.copy_from_slice(d_out);
        for i in (0..n).rev() {
            let l = &self.layers[i];
            let (before, rest) = ws.layers.split_at_mut(i);
            let buf = &mut rest[0];
            match l.activation {
                Activation::Relu => {
                    // A select, not a branch: the mask is data-dependent and unpredictable.
                    for (d, h) in buf.dh.iter_mut().zip(&buf.h) {
                        *d = if *h > T::zero() { *d } else { T::zero() };
                    }
                }
                Activation::Tanh => {
                    for (d, h) in buf.dh.iter_mut().zip(&buf.h) {
                        *d *= T::one() - *h * *h;
                    }
                }
                Activation::Identity => {}
            }
            if let Some(bn) = buf.bn.as_mut() {
                let (dg, db) = match grads.as_deref_mut() {
                    Some(g) => {
                        let (a, b) = g.split_at_mut(l.beta);
                        (
                            Some(&mut a[l.gamma..l.gamma + l.outputs]),
                            Some(&mut b[..l.outputs]),
                        )
                    }
                    None => (None, None),
                };
                batch_norm_backward(
                    &mut buf.dh,
                    bn,
                    &params[l.gamma..l.gamma + l.outputs],
                    dg,
                    db,
                    batch,
                    ws.batch_stats,
                );
            }
            if let Some(ln) = buf.ln.as_ref() {
                let grads = grads.as_deref_mut().map(|g| {
                    let (a, b) = g.split_at_mut(l.beta);
                    (&mut a[l.gamma..l.gamma + l.outputs], &mut b[..l.outputs])
                });
                layer_norm_backward(
                    &mut buf.dh,
                    ln,
                    &params[l.gamma..l.gamma + l.outputs],
                    grads,
                );
            }
            let dz: &[T] = &buf.dh;
            let w_main = &params[l.w..l.w + l.main_in * l.outputs];
            let w_extra = &params[l.w + l.main_in * l.outputs..l.b];
            if l.extra_in > 0 {
                if let Some(de) = d_extra.as_deref_mut() {
                    matmul(
                        de,
                        T::zero(),
                        Op::N(dz),
                        Op::T(w_extra),
                        (batch, l.outputs, l.extra_in),
                    );
                }
                if grads.is_none() && d_x.is_none() {
                    return;
                }
            }
            // Without parameter or input gradients, only the layers above the extra input
            // need dX.
            let needs_dx =
                grads.is_some() || d_x.is_some() || self.extra_layer.is_some_and(|e| i > e);
            if !needs_dx {
                return;
            }
            let (input, d_input): (&[T], &mut [T]) = match before.last_mut() {
                Some(prev) => (&prev.h, &mut prev.dh),
                None if self.input_bn.is_some() => (&ws.input_y, &mut ws.d_input),
                None => (x, d_x.as_deref_mut().unwrap_or_default()),
            };
            let weight_grads = || {
                let Some(g) = grads.as_deref_mut() else {
                    return;
                };
                let (gw, gb) =
                    g[l.w..l.b + l.outputs].split_at_mut((l.main_in + l.extra_in) * l.outputs);
                let (gw_main, gw_extra) = gw.split_at_mut(l.main_in * l.outputs);
                matmul(
                    gw_main,
                    T::zero(),
                    Op::T(input),
                    Op::N(dz),
                    (l.main_in, batch, l.outputs),
                );
                if l.extra_in > 0 {
                    let e = extra.expect("forward checked the extra input");
                    matmul(
                        gw_extra,
                        T::zero(),
                        Op::T(e),
                        Op::N(dz),
                        (l.extra_in, batch, l.outputs),
                    );
                }
                gb.fill(T::zero());
                for row in dz.chunks_exact(l.outputs) {
                    for (g, d) in gb.iter_mut().zip(row) {
                        *g += *d;
                    }
                }
            };
            // dX for the previous layer, or for the input batch norm's own parameters.
            let input_grads = || {
                if !d_input.is_empty() {
                    matmul(
                        d_input,
                        T::zero(),
                        Op::N(dz),
                        Op::T(w_main),
                        (batch, l.outputs, l.main_in),
                    );
                }
            };
            join(parallel, weight_grads, input_grads);
            if i == 0
                && let Some((gi, bi, _)) = self.input_bn
                && (grads.is_some() || d_x.is_some())
            {
                let (dg, db) = match grads.as_deref_mut() {
                    Some(g) => {
                        let (a, b) = g.split_at_mut(bi);
                        (
                            Some(&mut a[gi..gi + self.input_dim]),
                            Some(&mut b[..self.input_dim]),
                        )
                    }
                    None => (None, None),
                };
                batch_norm_backward(
                    &mut ws.d_input,
                    ws.input_bn
                        .as_mut()
                        .expect("allocated with input batch norm"),
                    &params[gi..gi + self.input_dim],
                    dg,
                    db,
                    batch,
                    ws.batch_stats,
                );
                if let Some(d) = d_x.as_deref_mut() {
                    d[..ws.d_input.len()].copy_from_slice(&ws.d_input);
                }
            }
        }
    }
}

/// Runs two independent tasks, on two threads of the current rayon pool when `parallel`.
pub fn join<A: FnOnce() + Send, B: FnOnce() + Send>(parallel: bool, a: A, b: B) {
    if parallel {
        rayon::join(a, b);
    } else {
        a();
        b();
    }
}
