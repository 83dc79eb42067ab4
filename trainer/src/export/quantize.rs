//! Stage 3, **quantise**: activation ranges from the calibration states, int8 weights per
//! output channel in the kernel's packed layout, int32 biases with bias correction, a
//! multiplier per output over a power of two per layer, and the encoded policy file and its
//! golden vectors.

use super::{FoldedActor, HOST_WIDTH, HostPolicy};
use policy_core::Scratch;
use policy_core::format::{self, Activation, Header, Input, LayerData, LayerShape, Payload};
use policy_core::layout;
use policy_core::quant;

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
    shift: u8,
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
        let (mut bias, mut reals, mut dequant) = (vec![], vec![], vec![]);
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
            weights.extend(q_row);
            if last {
                dequant.push(acc_scale);
            } else {
                reals.push(acc_scale / quant[i + 1].0);
            }
        }
        let shift = if last {
            0
        } else {
            quant::layer_shift(reals.iter().copied().fold(0.0, f64::max))
        };
        // The kernel's padded rows: zero bias, zero multiplier.
        let rows = layout::padded(l.outputs);
        bias.resize(rows, 0);
        let mut mult: Vec<i32> = reals.iter().map(|r| quant::multiplier(*r, shift)).collect();
        if !last {
            mult.resize(rows, 0);
        }
        let mut packed = vec![0u8; layout::weights_len(l.inputs, l.outputs)];
        layout::pack(&weights, l.inputs, &mut packed)
            .expect("the buffer has the packed length of the layer");
        owned.push(LayerBytes {
            weights: packed,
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
            shift: b.shift,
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
    };
    let size: usize = owned
        .iter()
        .map(|b| {
            b.weights.len()
                + b.bias.len()
                + b.multiplier.len()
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

/// Golden vectors (`policy_core::golden`'s format) of `policy` on `observations`.
pub fn golden_vectors(
    policy: &HostPolicy<'_>,
    observations: &[Vec<f32>],
) -> Result<Vec<u8>, policy_core::golden::GoldenError> {
    let h = policy.header();
    let len = policy_core::golden::encoded_len(
        observations.len(),
        usize::from(h.obs_dim),
        usize::from(h.act_dim),
    );
    let mut out = vec![0u8; len];
    let mut scratch = Box::new(Scratch::<HOST_WIDTH>::new());
    let n = policy_core::golden::encode(
        policy,
        observations.iter().map(Vec::as_slice),
        &mut scratch,
        &mut out,
    )?;
    out.truncate(n);
    Ok(out)
}
