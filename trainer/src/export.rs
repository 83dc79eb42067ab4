//! `trainer export`: from a trained actor to a `policy-core` int8 policy file.
//!
//! 1. **Fold.** Batch norm (eval statistics) folds into the linear layer before it, and the
//!    actor's input batch norm into its first layer. Observation normalisation becomes the
//!    file's input transform. What remains is a plain float MLP: ReLU hidden layers and a tanh
//!    output.
//! 2. **Calibrate.** Rollouts of the deterministic float actor (on seeds of their own,
//!    [`CALIBRATION_SEED_BASE`]) give the states the deployed policy visits; they run through
//!    the folded network. Each input component's range is mapped onto `[-1, 1]` (folded into
//!    the first layer), and every activation tensor's range (its minimum and maximum, always
//!    including 0) sets its int8 scale and zero point, asymmetric per tensor as in TFLite.
//! 3. **Quantise.** Weights are symmetric int8 per output channel (`[-127, 127]`). Biases are
//!    int32 in accumulator units, with the input zero point folded in and corrected for the
//!    mean shift that quantisation leaves in each output over the calibration states (bias
//!    correction). The hidden layers requantise with a Q31 multiplier and shift
//!    (`policy_core::quant::quantize_multiplier`), and the output layer's accumulators are
//!    dequantised in float for tanh.
//!
//! The parity report's action errors are over the newest replay states (the final policy with
//! its exploration noise); its returns are over the evaluation seeds.
//!
//! ```no_run
//! use trainer::export::{ExportOptions, export_run};
//! let report = export_run("runs/pendulum".as_ref(), "pendulum.policy".as_ref(), &ExportOptions::default()).unwrap();
//! println!("max |int8 - float| = {}", report.max_abs_error);
//! ```

use crate::agent::AgentState;
use crate::eval::{EVAL_SEED_BASE, EvalResult, evaluate, evaluate_agent, evaluate_agent_observing};
use crate::nn::{BN_EPS, Mlp};
use crate::obs_norm::{CLIP, EPSILON, RunningMeanStd};
use crate::train::{TrainError, load_checkpoint};
use crate::{agent::Agent, atomic};
use policy_core::format::{self, Activation, Header, Input, LayerData, LayerShape, Payload};
use policy_core::quant::quantize_multiplier;
use policy_core::{Policy, Scratch, ScratchF32};
use serde::Serialize;
use std::path::Path;

/// Layer capacity the host uses to load exported policies.
pub const HOST_LAYERS: usize = 8;
/// Width capacity the host uses to load exported policies.
pub const HOST_WIDTH: usize = 1024;
/// A policy as the host loads it.
pub type HostPolicy<'a> = Policy<'a, HOST_LAYERS, HOST_WIDTH>;

/// A plain float layer: `y = act(x W + b)`, `W` stored output-major (`out x in`).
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
    /// Hidden layers use ReLU, the last tanh.
    pub activation: Activation,
}

/// The actor with batch norm folded away, and its observation transform.
#[derive(Clone, Debug, PartialEq)]
pub struct FoldedActor {
    /// Per observation component: `x = clamp(obs * scale + offset, low, high)`.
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
        let mlp = &state.actor;
        let p: Vec<f64> = state.actor_params.iter().map(|v| f64::from(*v)).collect();
        let s: Vec<f64> = state.actor_stats.iter().map(|v| f64::from(*v)).collect();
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
        let bn = mlp_affines(mlp, &p, &s);
        let mut layers = Vec::new();
        let n = mlp.layers.len();
        for (i, l) in mlp.layers.iter().enumerate() {
            let (n_in, n_out) = (l.main_in, l.outputs);
            let (w, b) = layer_params(mlp, &p, i);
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
            layers.push(FloatLayer {
                inputs: n_in,
                outputs: n_out,
                weights,
                bias,
                activation: if i + 1 == n {
                    Activation::Tanh
                } else {
                    Activation::Relu
                },
            });
        }
        FoldedActor {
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

    /// The normalised input for a raw observation.
    pub fn normalize(&self, obs: &[f32]) -> Vec<f64> {
        obs.iter()
            .zip(self.input_scale.iter().zip(&self.input_offset))
            .zip(self.input_low.iter().zip(&self.input_high))
            .map(|((o, (s, b)), (lo, hi))| (f64::from(*o) * s + b).max(*lo).min(*hi))
            .collect()
    }

    /// Every layer's output for one raw observation (the last is the tanh output in `[-1, 1]`).
    pub fn activations(&self, obs: &[f32]) -> Vec<Vec<f64>> {
        let mut x = self.normalize(obs);
        let mut out = Vec::with_capacity(self.layers.len());
        for l in &self.layers {
            let y: Vec<f64> = (0..l.outputs)
                .map(|j| {
                    let z = l.bias[j]
                        + (0..l.inputs)
                            .map(|k| l.weights[j * l.inputs + k] * x[k])
                            .sum::<f64>();
                    match l.activation {
                        Activation::Relu => z.max(0.0),
                        Activation::Tanh => z.tanh(),
                        Activation::Identity => z,
                    }
                })
                .collect();
            out.push(y.clone());
            x = y;
        }
        out
    }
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

/// Export settings.
#[derive(Clone, Debug)]
pub struct ExportOptions {
    /// Leave out the f32 weights (a smaller file for int8-only firmware).
    pub int8_only: bool,
    /// States from rollouts of the deterministic actor that calibrate activation ranges and
    /// bias correction; as many of the newest replay states are held out for the parity
    /// report's action errors.
    pub calibration_states: usize,
    /// Evaluation episodes in the parity report.
    pub episodes: usize,
    /// Golden vectors written beside the policy.
    pub golden: usize,
}

impl Default for ExportOptions {
    fn default() -> Self {
        ExportOptions {
            int8_only: false,
            calibration_states: 8192,
            episodes: 10,
            golden: 64,
        }
    }
}

/// What `export` measured and wrote.
#[derive(Clone, Debug, Serialize)]
pub struct ParityReport {
    /// The environment.
    pub env: String,
    /// Layer widths, input to output.
    pub widths: Vec<usize>,
    /// Multiply-accumulates per inference.
    pub macs: usize,
    /// File size, bytes.
    pub file_bytes: usize,
    /// Of which int8 weights, int32 biases and requantisation parameters, bytes.
    pub int8_bytes: usize,
    /// Held-out states compared.
    pub held_out_states: usize,
    /// Largest |int8 action - float actor action| over the held-out states, action units.
    pub max_abs_error: f64,
    /// Mean of the same.
    pub mean_abs_error: f64,
    /// Largest |f32 path - float actor|, action units (0 when exported without f32).
    pub f32_max_abs_error: f64,
    /// Evaluation of the float actor (the trainer's own network).
    pub float_actor: EvalResult,
    /// Evaluation of policy-core's f32 path (absent without f32 weights).
    pub f32_path: Option<EvalResult>,
    /// Evaluation of policy-core's int8 path, as the firmware runs it.
    pub int8_path: EvalResult,
    /// `int8 return / float return - 1` (relative change of the mean return).
    pub int8_return_change: f64,
}

/// Symmetric int8 scale for a value range: `max |x| / 127`.
fn symmetric_scale(max_abs: f64) -> f64 {
    if max_abs > 0.0 { max_abs / 127.0 } else { 1.0 }
}

/// Asymmetric int8 quantisation of `[lo, hi]` (widened to include 0): scale and zero point.
fn asymmetric(lo: f64, hi: f64) -> (f64, i8) {
    let (lo, hi) = (lo.min(0.0), hi.max(0.0));
    let scale = if hi > lo { (hi - lo) / 255.0 } else { 1.0 };
    let zero = (-128.0 - lo / scale).round().clamp(-128.0, 127.0);
    (scale, zero as i8)
}

fn le_f32(v: impl IntoIterator<Item = f64>) -> Vec<u8> {
    v.into_iter()
        .flat_map(|x| (x as f32).to_le_bytes())
        .collect()
}

fn le_i32(v: impl IntoIterator<Item = i32>) -> Vec<u8> {
    v.into_iter().flat_map(i32::to_le_bytes).collect()
}

/// The owned bytes of each layer's arrays, borrowed by the payload when encoding.
struct LayerBytes {
    weights: Vec<u8>,
    bias: Vec<u8>,
    multiplier: Vec<u8>,
    shift: Vec<u8>,
    zero_point: i8,
    dequant: Vec<u8>,
    f32_weights: Vec<u8>,
    f32_bias: Vec<u8>,
}

/// A weight row in int8 at its own symmetric scale, and that scale.
fn quantize_row(row: &[f64]) -> (Vec<i8>, f64) {
    let s_w = symmetric_scale(row.iter().fold(0.0f64, |m, w| m.max(w.abs())));
    let q = row
        .iter()
        .map(|w| (w / s_w).round().clamp(-127.0, 127.0) as i8)
        .collect();
    (q, s_w)
}

/// Pre-activation beyond which tanh is saturated for control: tanh(2.65) = 0.99.
const TANH_SATURATED: f64 = 2.65;

/// `x` through int8 at `(scale, zero point)` and back.
fn fake_quant(x: f64, (scale, zero): (f64, i8)) -> f64 {
    let z = f64::from(zero);
    (((x / scale).round() + z).clamp(-128.0, 127.0) - z) * scale
}

/// Bias correction (Nagel et al. 2019): per layer and output, the mean over `calibration` of
/// the quantised layer's pre-activation minus the float layer's, the quantised layer being fed
/// by the quantised (and already corrected) layers before it. Subtracting it from the bias
/// removes the systematic shift that rounding weights and activations leaves; bang-bang
/// policies switch on the sign of such shifts. For the tanh output only unsaturated states
/// count: where tanh is saturated an error changes nothing, and there the pre-activations
/// (and their errors) are largest, so they would move the switching surface.
fn bias_corrections(
    actor: &FoldedActor,
    quant: &[(f64, i8)],
    calibration: &[Vec<f32>],
) -> Vec<Vec<f64>> {
    let mut float_x: Vec<Vec<f64>> = calibration.iter().map(|o| actor.normalize(o)).collect();
    let mut quant_x = float_x.clone();
    let mut corrections = Vec::with_capacity(actor.layers.len());
    for (i, l) in actor.layers.iter().enumerate() {
        let q_weights: Vec<f64> = l
            .weights
            .chunks_exact(l.inputs)
            .flat_map(|row| {
                let (q_row, s_w) = quantize_row(row);
                q_row.into_iter().map(move |q| f64::from(q) * s_w)
            })
            .collect();
        let pre = |w: &[f64], x: &[f64], j: usize| -> f64 {
            l.bias[j]
                + (0..l.inputs)
                    .map(|k| w[j * l.inputs + k] * x[k])
                    .sum::<f64>()
        };
        let output = l.activation == Activation::Tanh;
        let mut error = vec![0.0f64; l.outputs];
        let mut count = vec![0usize; l.outputs];
        let mut next = Vec::with_capacity(calibration.len());
        for (xf, xq) in float_x.iter_mut().zip(&quant_x) {
            let xq: Vec<f64> = xq.iter().map(|v| fake_quant(*v, quant[i])).collect();
            let zf: Vec<f64> = (0..l.outputs).map(|j| pre(&l.weights, xf, j)).collect();
            let zq: Vec<f64> = (0..l.outputs).map(|j| pre(&q_weights, &xq, j)).collect();
            for (((e, n), f), q) in error.iter_mut().zip(&mut count).zip(&zf).zip(&zq) {
                if !output || f.abs() < TANH_SATURATED {
                    *e += q - f;
                    *n += 1;
                }
            }
            *xf = zf.iter().map(|z| z.max(0.0)).collect();
            next.push(zq);
        }
        for (e, n) in error.iter_mut().zip(&count) {
            *e /= (*n).max(1) as f64;
        }
        quant_x = next
            .into_iter()
            .map(|zq| {
                zq.iter()
                    .zip(&error)
                    .map(|(z, e)| (z - e).max(0.0))
                    .collect()
            })
            .collect();
        corrections.push(error);
    }
    corrections
}

/// Quantises a folded actor with activation ranges from `calibration` (raw observations)
/// and encodes the policy file.
pub fn quantize(
    actor: &FoldedActor,
    calibration: &[Vec<f32>],
    env: &str,
    action_low: &[f32],
    action_high: &[f32],
    with_f32: bool,
) -> Vec<u8> {
    // Ranges: the normalised input, then every hidden layer's (post-ReLU) output.
    let n = actor.layers.len();
    let mut lo = vec![0.0f64; n];
    let mut hi = vec![0.0f64; n];
    for obs in calibration {
        let x = actor.normalize(obs);
        lo[0] = x.iter().copied().fold(lo[0], f64::min);
        hi[0] = x.iter().copied().fold(hi[0], f64::max);
        for (i, a) in actor.activations(obs).iter().enumerate().take(n - 1) {
            lo[i + 1] = a.iter().copied().fold(lo[i + 1], f64::min);
            hi[i + 1] = a.iter().copied().fold(hi[i + 1], f64::max);
        }
    }
    let quant: Vec<(f64, i8)> = (0..n).map(|i| asymmetric(lo[i], hi[i])).collect();
    let corrections = bias_corrections(actor, &quant, calibration);
    let mut owned = Vec::with_capacity(n);
    for (i, l) in actor.layers.iter().enumerate() {
        let (s_in, z_in) = quant[i];
        let last = i + 1 == n;
        let mut weights = Vec::with_capacity(l.inputs * l.outputs);
        let (mut bias, mut mult, mut shift, mut dequant) = (vec![], vec![], vec![], vec![]);
        let rows = l.weights.chunks_exact(l.inputs);
        for ((row, b), correction) in rows.zip(&l.bias).zip(&corrections[i]) {
            let (q_row, s_w) = quantize_row(row);
            let acc_scale = s_in * s_w;
            let q_bias = ((b - correction) / acc_scale)
                .round()
                .clamp(f64::from(i32::MIN) / 2.0, f64::from(i32::MAX) / 2.0)
                as i64;
            let row_sum: i64 = q_row.iter().map(|q| i64::from(*q)).sum();
            bias.push(
                (q_bias - i64::from(z_in) * row_sum).clamp(i64::from(i32::MIN), i64::from(i32::MAX))
                    as i32,
            );
            weights.extend(q_row.iter().map(|q| *q as u8));
            if last {
                dequant.push(acc_scale);
            } else {
                let (m, s) = quantize_multiplier(acc_scale / quant[i + 1].0);
                mult.push(m);
                shift.push(s as i8 as u8);
            }
        }
        owned.push(LayerBytes {
            weights,
            bias: le_i32(bias),
            multiplier: le_i32(mult),
            shift,
            zero_point: if last { 0 } else { quant[i + 1].1 },
            dequant: le_f32(dequant),
            f32_weights: if with_f32 {
                le_f32(l.weights.iter().copied())
            } else {
                vec![]
            },
            f32_bias: if with_f32 {
                le_f32(l.bias.iter().copied())
            } else {
                vec![]
            },
        });
    }
    let input_scale = le_f32(actor.input_scale.iter().copied());
    let input_offset = le_f32(actor.input_offset.iter().copied());
    let input_low = le_f32(actor.input_low.iter().copied());
    let input_high = le_f32(actor.input_high.iter().copied());
    let low = le_f32(action_low.iter().map(|v| f64::from(*v)));
    let high = le_f32(action_high.iter().map(|v| f64::from(*v)));
    let mut layers = heapless::Vec::new();
    let mut shapes = heapless::Vec::new();
    for (l, b) in actor.layers.iter().zip(&owned) {
        let pushed = layers.push(LayerData {
            weights: &b.weights,
            bias: &b.bias,
            multiplier: &b.multiplier,
            shift: &b.shift,
            output_zero_point: b.zero_point,
            dequant: &b.dequant,
            f32_weights: &b.f32_weights,
            f32_bias: &b.f32_bias,
        });
        let shaped = shapes.push(LayerShape {
            inputs: l.inputs as u16,
            outputs: l.outputs as u16,
            activation: l.activation,
        });
        assert!(
            pushed.is_ok() && shaped.is_ok(),
            "actors have at most {} layers",
            format::MAX_FILE_LAYERS
        );
    }
    let payload = Payload {
        input: Input {
            scale: &input_scale,
            offset: &input_offset,
            low: &input_low,
            high: &input_high,
            quant_scale: quant[0].0 as f32,
            zero_point: quant[0].1,
        },
        layers,
        action_low: &low,
        action_high: &high,
    };
    let header = Header {
        obs_dim: actor.layers[0].inputs as u16,
        act_dim: actor.layers[n - 1].outputs as u16,
        layers: shapes,
        env: heapless::String::try_from(env).unwrap_or_default(),
        has_f32: with_f32,
        payload_len: 0,
        payload_crc: 0,
    };
    let size: usize = owned
        .iter()
        .map(|b| {
            b.weights.len()
                + b.bias.len()
                + b.multiplier.len()
                + b.shift.len()
                + b.dequant.len()
                + b.f32_weights.len()
                + b.f32_bias.len()
        })
        .sum::<usize>()
        + 4096;
    let mut out = vec![0u8; size];
    let len =
        format::encode(&header, &payload, &mut out).expect("the buffer is sized for the payload");
    out.truncate(len);
    out
}

/// Golden vectors (`policy_core::golden`'s format): observations and the int8 path's exact
/// actions as bit patterns, for bit-exactness checks on the target.
pub fn golden_vectors(policy: &HostPolicy<'_>, observations: &[Vec<f32>]) -> Vec<u8> {
    let h = policy.header();
    let mut out = policy_core::golden::GOLDEN_MAGIC.to_vec();
    out.extend((observations.len() as u32).to_le_bytes());
    out.extend(h.obs_dim.to_le_bytes());
    out.extend(h.act_dim.to_le_bytes());
    let mut scratch = Box::new(Scratch::<HOST_WIDTH>::new());
    let mut action = vec![0.0f32; usize::from(h.act_dim)];
    for obs in observations {
        policy
            .act(obs, &mut scratch, &mut action)
            .expect("golden observations are finite");
        out.extend(obs.iter().flat_map(|v| v.to_le_bytes()));
        out.extend(action.iter().flat_map(|a| a.to_bits().to_le_bytes()));
    }
    out
}

/// Evaluates a policy file's int8 path (or f32 path) the way the firmware runs it.
pub fn evaluate_policy(
    policy: &HostPolicy<'_>,
    episodes: usize,
    seed: u64,
    f32_path: bool,
) -> Result<EvalResult, TrainError> {
    let id: envs::EnvId = policy
        .env()
        .parse()
        .map_err(|_| TrainError::BadCheckpoint {
            path: "policy".into(),
            reason: format!("unknown environment '{}'", policy.env()),
        })?;
    let spec = id.spec();
    let mut scratch = Box::new(Scratch::<HOST_WIDTH>::new());
    let mut scratch_f32 = Box::new(ScratchF32::<HOST_WIDTH>::new());
    Ok(evaluate(id, episodes, seed, |obs, act| {
        // The policy writes the environment's units, which go to the plant unchanged.
        let r = if f32_path {
            policy.act_f32(obs, &mut scratch_f32, act)
        } else {
            policy.act(obs, &mut scratch, act)
        };
        if r.is_err() {
            // A refused observation gets the safe action: the middle of the bounds.
            for ((a, lo), hi) in act.iter_mut().zip(spec.action_low).zip(spec.action_high) {
                *a = 0.5 * (lo + hi);
            }
        }
    })?)
}

/// Seeds of the calibration rollouts, apart from training's and evaluation's
/// ([`EVAL_SEED_BASE`]), so the parity report's episodes are never calibrated on.
pub const CALIBRATION_SEED_BASE: u64 = 3_000_000_000;

/// At least `count` observations from whole episodes of the deterministic actor, seeded from
/// [`CALIBRATION_SEED_BASE`], truncated to `count`.
fn rollout_states(
    id: envs::EnvId,
    agent: &mut Agent,
    obs_rms: Option<&RunningMeanStd>,
    count: usize,
) -> Result<Vec<Vec<f32>>, TrainError> {
    let mut states: Vec<Vec<f32>> = Vec::with_capacity(count);
    let per_episode = id.spec().max_episode_steps.max(1) as usize;
    let episodes = count.div_ceil(per_episode).max(1);
    evaluate_agent_observing(id, agent, obs_rms, episodes, CALIBRATION_SEED_BASE, |obs| {
        states.push(obs.to_vec())
    })?;
    states.truncate(count);
    Ok(states)
}

/// Exports a run's actor to `out` (and `out.golden`, `out.parity.json`), atomically.
pub fn export_run(
    run: &Path,
    out: &Path,
    options: &ExportOptions,
) -> Result<ParityReport, TrainError> {
    let _ftz = crate::nn::flush_denormals();
    let state = load_checkpoint(run)?;
    let id = state.config.env_id();
    let spec = id.spec();
    let mut actor = FoldedActor::from_agent(&state.agent, state.obs_rms.as_ref());
    // Calibration states: rollouts of the deterministic float actor, the states the deployed
    // policy visits. Held-out states: the newest in the replay buffer (the final policy with
    // exploration noise), for the action-error figures.
    let mut agent = Agent::from_state(state.agent.clone(), 1);
    let rms = state.obs_rms.clone();
    let calibration = rollout_states(id, &mut agent, rms.as_ref(), options.calibration_states)?;
    let held_out: Vec<Vec<f32>> = state
        .replay
        .recent(options.calibration_states)
        .into_iter()
        .map(|o| o.to_vec())
        .collect();
    if held_out.is_empty() {
        return Err(TrainError::BadCheckpoint {
            path: run.join("checkpoint.bin"),
            reason: "the replay buffer is empty; train before exporting".into(),
        });
    }
    actor.rescale_inputs(&calibration);
    let bytes = quantize(
        &actor,
        &calibration,
        id.name(),
        spec.action_low,
        spec.action_high,
        !options.int8_only,
    );
    let policy = HostPolicy::load(&bytes).map_err(|e| TrainError::BadCheckpoint {
        path: out.to_path_buf(),
        reason: format!("exported policy does not load: {e}"),
    })?;

    // Parity over held-out states: the trainer's own float actor against both paths.
    let mut scratch = Box::new(Scratch::<HOST_WIDTH>::new());
    let mut scratch_f32 = Box::new(ScratchF32::<HOST_WIDTH>::new());
    let (mut max_err, mut sum_err, mut f32_max) = (0.0f64, 0.0f64, 0.0f64);
    let mut count = 0usize;
    let mut float_action = vec![0.0f32; spec.act_dim];
    let mut int8_action = vec![0.0f32; spec.act_dim];
    let mut f32_action = vec![0.0f32; spec.act_dim];
    for obs in &held_out {
        let mut x = obs.clone();
        if let Some(r) = &rms {
            r.normalize(&mut x);
        }
        agent.act(&x, &mut float_action);
        crate::eval::scale_action(&mut float_action, spec.action_low, spec.action_high);
        policy
            .act(obs, &mut scratch, &mut int8_action)
            .expect("replay states are finite");
        for (f, q) in float_action.iter().zip(&int8_action) {
            let e = f64::from((f - q).abs());
            max_err = max_err.max(e);
            sum_err += e;
            count += 1;
        }
        if !options.int8_only {
            policy
                .act_f32(obs, &mut scratch_f32, &mut f32_action)
                .expect("replay states are finite");
            for (f, q) in float_action.iter().zip(&f32_action) {
                f32_max = f32_max.max(f64::from((f - q).abs()));
            }
        }
    }
    let float_actor = evaluate_agent(
        id,
        &mut agent,
        rms.as_ref(),
        options.episodes,
        EVAL_SEED_BASE,
    )?;
    let int8_path = evaluate_policy(&policy, options.episodes, EVAL_SEED_BASE, false)?;
    let f32_path = if options.int8_only {
        None
    } else {
        Some(evaluate_policy(
            &policy,
            options.episodes,
            EVAL_SEED_BASE,
            true,
        )?)
    };
    let int8_bytes: usize = policy
        .header()
        .layers
        .iter()
        .map(|l| l.macs() + 9 * usize::from(l.outputs))
        .sum();
    let report = ParityReport {
        env: id.name().to_string(),
        widths: std::iter::once(spec.obs_dim)
            .chain(actor.layers.iter().map(|l| l.outputs))
            .collect(),
        macs: policy.macs(),
        file_bytes: bytes.len(),
        int8_bytes,
        held_out_states: held_out.len(),
        max_abs_error: max_err,
        mean_abs_error: sum_err / count.max(1) as f64,
        f32_max_abs_error: f32_max,
        int8_return_change: int8_path.eval_return_mean / float_actor.eval_return_mean - 1.0,
        float_actor,
        f32_path,
        int8_path,
    };
    let golden: Vec<Vec<f32>> = held_out.iter().take(options.golden).cloned().collect();
    let golden = golden_vectors(&policy, &golden);
    let with_suffix = |suffix: &str| {
        let mut name = out.as_os_str().to_owned();
        name.push(suffix);
        std::path::PathBuf::from(name)
    };
    let io = |p: &Path| {
        let p = p.to_path_buf();
        move |source| TrainError::Io { path: p, source }
    };
    atomic::write(out, &bytes).map_err(io(out))?;
    let golden_path = with_suffix(".golden");
    atomic::write(&golden_path, &golden).map_err(io(&golden_path))?;
    let report_path = with_suffix(".parity.json");
    let json = serde_json::to_string_pretty(&report).expect("a report always serialises");
    atomic::write(&report_path, format!("{json}\n").as_bytes()).map_err(io(&report_path))?;
    Ok(report)
}
