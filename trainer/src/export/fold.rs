//! Stage 1, **fold**: batch norm (eval statistics) into the linear layer or convolution
//! before it (per output, per filter), the actor's input batch norm into its first layer,
//! and observation normalisation into the input transform, leaving plain float
//! convolutions (if the actor sees pixels) and a plain float MLP. Layer norm (a trunk's)
//! depends on each sample and stays as it is, with its scales and shifts.

use crate::agent::AgentState;
use crate::nn::conv::{Conv2d, ConvScratch};
use crate::nn::encoder::Encoder;
use crate::nn::{BN_EPS, LN_EPS, Mlp};
use crate::obs_norm::{CLIP, EPSILON, RunningMeanStd};
use policy_core::format::Activation;

/// A plain float layer: `y = act(x W + b)`, `W` stored output-major (`out x in`); on an
/// [`Activation::LayerNormTanh`] layer, `y = tanh(gamma LN(x W + b) + beta)`.
#[derive(Clone, Debug, PartialEq)]
pub struct FloatLayer {
    /// Input width.
    pub inputs: usize,
    /// Output width.
    pub outputs: usize,
    /// Weights, one output's row after another.
    pub weights: Vec<f64>,
    /// Biases.
    pub bias: Vec<f64>,
    /// Hidden layers use ReLU (or a trunk's layer norm and tanh), the last tanh.
    pub activation: Activation,
    /// The layer norm's scales and shifts (`gamma`, `beta`) on an
    /// [`Activation::LayerNormTanh`] layer.
    pub layer_norm: Option<(Vec<f64>, Vec<f64>)>,
}

impl FloatLayer {
    /// The pre-activation `z = W x + b` of input `x`, with `weights` in place of the layer's
    /// own if given (the quantised ones).
    pub fn pre_activation(&self, x: &[f64], weights: Option<&[f64]>) -> Vec<f64> {
        let w = weights.unwrap_or(&self.weights);
        (0..self.outputs)
            .map(|j| {
                self.bias[j]
                    + w[j * self.inputs..(j + 1) * self.inputs]
                        .iter()
                        .zip(x)
                        .map(|(w, x)| w * x)
                        .sum::<f64>()
            })
            .collect()
    }

    /// The activation of pre-activation `z`: ReLU, tanh, or layer norm then tanh.
    pub fn activate(&self, z: &[f64]) -> Vec<f64> {
        match (self.activation, &self.layer_norm) {
            (Activation::Relu, _) => z.iter().map(|v| v.max(0.0)).collect(),
            (Activation::Tanh, _) => z.iter().map(|v| v.tanh()).collect(),
            (Activation::LayerNormTanh, Some((gamma, beta))) => {
                let n = z.len() as f64;
                let mean = z.iter().sum::<f64>() / n;
                let var = z.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
                let inv_std = 1.0 / (var + LN_EPS).sqrt();
                z.iter()
                    .zip(gamma.iter().zip(beta))
                    .map(|(v, (g, b))| (g * (v - mean) * inv_std + b).tanh())
                    .collect()
            }
            (Activation::LayerNormTanh, None) | (Activation::Identity, _) => z.to_vec(),
        }
    }
}

/// A convolution with its batch norm folded in, ReLU after it: `layer` holds one row of
/// `patch_len` weights per filter (the (kernel row, kernel column, channel) order of
/// [`Conv2d`]'s patches).
#[derive(Clone, Debug, PartialEq)]
pub struct FoldedConv {
    /// The geometry.
    pub shape: Conv2d,
    /// Weights (`filters x patch_len`) and biases.
    pub layer: FloatLayer,
}

/// Images a batch of [`FoldedConv::forward`] holds.
const CONV_BATCH: usize = 16;

impl FoldedConv {
    /// The pre-activations (before ReLU) of `images` (each [`Conv2d::input_len`] values),
    /// with `weights` in `layer`'s layout instead of its own if given (the quantised ones).
    pub fn forward(&self, images: &[Vec<f32>], weights: Option<&[f64]>) -> Vec<Vec<f32>> {
        let (patch, filters) = (self.shape.patch_len(), self.shape.filters);
        let w = weights.unwrap_or(&self.layer.weights);
        // Conv2d's layout: (patch x filters) row-major, then the biases.
        let mut params = vec![0.0f64; self.shape.n_params()];
        for j in 0..filters {
            for k in 0..patch {
                params[k * filters + j] = w[j * patch + k];
            }
        }
        params[patch * filters..].copy_from_slice(&self.layer.bias);
        let mut out = Vec::with_capacity(images.len());
        let (n_in, n_out) = (self.shape.input_len(), self.shape.output_len());
        for chunk in images.chunks(CONV_BATCH) {
            let mut scratch = ConvScratch::new(&self.shape, chunk.len());
            let x: Vec<f64> = chunk
                .iter()
                .flat_map(|i| i[..n_in].iter().map(|v| f64::from(*v)))
                .collect();
            let mut y = vec![0.0f64; chunk.len() * n_out];
            self.shape.forward(&params, &x, &mut scratch, &mut y);
            out.extend(
                y.chunks_exact(n_out)
                    .map(|o| o.iter().map(|v| *v as f32).collect()),
            );
        }
        out
    }
}

/// The actor with batch norm folded away, and its observation transform.
#[derive(Clone, Debug, PartialEq)]
pub struct FoldedActor {
    /// The convolutions in front of the layers (empty for an actor on states).
    pub convs: Vec<FoldedConv>,
    /// Per input of the first layer: `x = clamp(obs * scale + offset, low, high)` (the
    /// identity on an image actor's features).
    pub input_scale: Vec<f64>,
    /// See `input_scale`.
    pub input_offset: Vec<f64>,
    /// Lower clamp per component (may be -inf).
    pub input_low: Vec<f64>,
    /// Upper clamp per component (may be +inf).
    pub input_high: Vec<f64>,
    /// The layers.
    pub layers: Vec<FloatLayer>,
}

impl FoldedActor {
    /// Folds an actor's batch norms and the observation normalisation.
    pub fn from_agent(state: &AgentState, obs_rms: Option<&RunningMeanStd>) -> FoldedActor {
        let mlp = &state.actor.head;
        // A shared encoder's parameters and statistics go in front of the head's, where the
        // actor's own encoder keeps them.
        let (encoder, front, front_stats) = match &state.encoder {
            Some(e) => (Some(&e.net), &e.params[..], &e.stats[..]),
            None => (state.actor.encoder.as_ref(), &[][..], &[][..]),
        };
        let widen = |a: &[f32], b: &[f32]| -> Vec<f64> {
            a.iter().chain(b).map(|v| f64::from(*v)).collect()
        };
        let p = widen(front, &state.actor_params);
        let s = widen(front_stats, &state.actor_stats);
        let (convs, p, s) = match encoder {
            Some(e) => (
                fold_encoder(e, &p, &s),
                &p[e.n_params()..],
                &s[e.n_stats()..],
            ),
            None => (vec![], &p[..], &s[..]),
        };
        let obs_dim = mlp.input_dim;
        let (input_scale, input_offset, clip): (Vec<f64>, Vec<f64>, f64) = match obs_rms {
            Some(rms) => (
                rms.var()
                    .iter()
                    .map(|v| 1.0 / (v + EPSILON).sqrt())
                    .collect::<Vec<_>>(),
                rms.mean()
                    .iter()
                    .zip(rms.var())
                    .map(|(m, v)| -m / (v + EPSILON).sqrt())
                    .collect(),
                CLIP,
            ),
            None => (vec![1.0; obs_dim], vec![0.0; obs_dim], f64::INFINITY),
        };
        let bn = mlp_affines(mlp, p, s);
        let mut layers = Vec::new();
        let n = mlp.layers.len();
        for (i, l) in mlp.layers.iter().enumerate() {
            let (n_in, n_out) = (l.main_in, l.outputs);
            let (w, b) = layer_params(mlp, p, i);
            let mut weights = vec![0.0; n_in * n_out];
            let mut bias = b.to_vec();
            // The input batch norm x' = a x + c feeds layer 0: W' = diag(a) W, b' = b + c W.
            let (in_a, in_c) = match (i, &bn.input) {
                (0, Some((a, c))) => (a.clone(), c.clone()),
                _ => (vec![1.0; n_in], vec![0.0; n_in]),
            };
            for j in 0..n_out {
                for k in 0..n_in {
                    let wkj = w[k * n_out + j];
                    weights[j * n_in + k] = in_a[k] * wkj;
                    bias[j] += in_c[k] * wkj;
                }
            }
            // A batch norm after the layer, y = g (z - m) / sqrt(v + eps) + beta, folds in too.
            if let Some((a, c)) = &bn.layers[i] {
                for j in 0..n_out {
                    for k in 0..n_in {
                        weights[j * n_in + k] *= a[j];
                    }
                    bias[j] = a[j] * bias[j] + c[j];
                }
            }
            let layer_norm = mlp
                .layer_norm_offsets(i)
                .map(|(g, b)| (p[g..g + n_out].to_vec(), p[b..b + n_out].to_vec()));
            let activation = match (&layer_norm, i + 1 == n) {
                (_, true) => Activation::Tanh,
                (Some(_), false) => Activation::LayerNormTanh,
                (None, false) => Activation::Relu,
            };
            layers.push(FloatLayer {
                inputs: n_in,
                outputs: n_out,
                weights,
                bias,
                activation,
                layer_norm,
            });
        }
        FoldedActor {
            convs,
            input_scale,
            input_offset,
            input_low: vec![-clip; obs_dim],
            input_high: vec![clip; obs_dim],
            layers,
        }
    }

    /// Maps each input component's range over `calibration` onto `[-1, 1]`, folding the map
    /// into the input transform and the first layer (the network computes the same function).
    /// Then one int8 scale serves every component: an angle's cosine in `[-1, 1]` and an
    /// angular rate in `[-8, 8]` each get the full 255 levels.
    pub fn rescale_inputs(&mut self, calibration: &[Vec<f32>]) {
        let n = self.input_scale.len();
        let mut lo = vec![f64::INFINITY; n];
        let mut hi = vec![f64::NEG_INFINITY; n];
        for obs in calibration {
            for (i, x) in self.normalize(obs).into_iter().enumerate() {
                lo[i] = lo[i].min(x);
                hi[i] = hi[i].max(x);
            }
        }
        let first = &mut self.layers[0];
        for i in 0..n {
            if !(lo[i].is_finite() && hi[i].is_finite()) {
                continue;
            }
            let centre = (hi[i] + lo[i]) / 2.0;
            let half = ((hi[i] - lo[i]) / 2.0).max(1e-6);
            // x' = (x - centre) / half, and W x = (W half) x' + W centre.
            self.input_scale[i] /= half;
            self.input_offset[i] = (self.input_offset[i] - centre) / half;
            self.input_low[i] = (self.input_low[i] - centre) / half;
            self.input_high[i] = (self.input_high[i] - centre) / half;
            for j in 0..first.outputs {
                let w = &mut first.weights[j * first.inputs + i];
                first.bias[j] += *w * centre;
                *w *= half;
            }
        }
    }

    /// The first layer's input for a raw observation of a state (for an image actor: for
    /// its features).
    pub fn normalize(&self, obs: &[f32]) -> Vec<f64> {
        obs.iter()
            .zip(self.input_scale.iter().zip(&self.input_offset))
            .zip(self.input_low.iter().zip(&self.input_high))
            .map(|((o, (s, b)), (lo, hi))| (f64::from(*o) * s + b).max(*lo).min(*hi))
            .collect()
    }

    /// Every layer's output for the first layer's input `x` (the last is the tanh output
    /// in `[-1, 1]`).
    pub fn activations(&self, x: &[f64]) -> Vec<Vec<f64>> {
        let mut x = x.to_vec();
        let mut out = Vec::with_capacity(self.layers.len());
        for l in &self.layers {
            x = l.activate(&l.pre_activation(&x, None));
            out.push(x.clone());
        }
        out
    }
}

/// An encoder's convolutions with each batch norm (eval statistics) folded in per filter:
/// `y = a_f z + c_f` makes the filter's weights `a_f w` and its bias `a_f b + c_f`.
fn fold_encoder(e: &Encoder, p: &[f64], s: &[f64]) -> Vec<FoldedConv> {
    let (mut at, mut stats) = (0, 0);
    let mut convs = Vec::with_capacity(e.layers.len());
    for conv in &e.layers {
        let (patch, f) = (conv.patch_len(), conv.filters);
        let (w, rest) = p[at..].split_at(patch * f);
        let mut weights: Vec<f64> = (0..f * patch)
            .map(|i| w[(i % patch) * f + i / patch])
            .collect();
        let mut bias = rest[..f].to_vec();
        at += conv.n_params();
        if e.batch_norm {
            let (gamma, beta) = (&p[at..at + f], &p[at + f..at + 2 * f]);
            let (mean, var) = (&s[stats..stats + f], &s[stats + f..stats + 2 * f]);
            for j in 0..f {
                let a = gamma[j] / (var[j] + BN_EPS).sqrt();
                weights[j * patch..(j + 1) * patch]
                    .iter_mut()
                    .for_each(|w| *w *= a);
                bias[j] = a * (bias[j] - mean[j]) + beta[j];
            }
            at += 2 * f;
            stats += 2 * f;
        }
        convs.push(FoldedConv {
            shape: *conv,
            layer: FloatLayer {
                inputs: patch,
                outputs: f,
                weights,
                bias,
                activation: Activation::Relu,
                layer_norm: None,
            },
        });
    }
    convs
}

/// Per-feature affine maps `y = a z + c` of an MLP's batch norms in eval mode.
struct Affines {
    input: Option<(Vec<f64>, Vec<f64>)>,
    layers: Vec<Option<(Vec<f64>, Vec<f64>)>>,
}

fn mlp_affines(mlp: &Mlp, p: &[f64], s: &[f64]) -> Affines {
    // In eval mode, y = gamma (z - mean) / sqrt(var + eps) + beta = a z + c per feature.
    let probe = |stats_at: usize, gamma_at: usize, beta_at: usize, n: usize| {
        let a: Vec<f64> = (0..n)
            .map(|j| p[gamma_at + j] / (s[stats_at + n + j] + BN_EPS).sqrt())
            .collect();
        let c: Vec<f64> = (0..n)
            .map(|j| p[beta_at + j] - a[j] * s[stats_at + j])
            .collect();
        (a, c)
    };
    let offsets = mlp.batch_norm_offsets();
    Affines {
        input: offsets
            .input
            .map(|(g, b, st)| probe(st, g, b, mlp.input_dim)),
        layers: offsets
            .layers
            .iter()
            .zip(&mlp.layers)
            .map(|(o, l)| o.map(|(g, b, st)| probe(st, g, b, l.outputs)))
            .collect(),
    }
}

fn layer_params<'p>(mlp: &Mlp, p: &'p [f64], i: usize) -> (&'p [f64], &'p [f64]) {
    let (w, b) = mlp.linear_offsets(i);
    let l = &mlp.layers[i];
    (&p[w..w + l.main_in * l.outputs], &p[b..b + l.outputs])
}
