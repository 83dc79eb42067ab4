//! Stage 3, **quantise**: activation ranges from the calibration states, int8 weights per
//! output channel in the kernel's packed layout, int32 biases with bias correction, a
//! multiplier per output over a power of two per layer, and the encoded policy file and its
//! golden vectors.

use super::{FloatLayer, FoldedActor, FoldedConv};
use policy_core::format::{
    self, Activation, ConvData, ConvShape, Header, IMAGE_INPUT_SCALE, IMAGE_INPUT_ZERO_POINT,
    Input, LAYER_NORM_TANH_SCALE, LayerData, LayerShape, Payload,
};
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

/// Bias correction (Nagel et al. 2019): per layer and output, the mean over the calibration
/// inputs of the quantised layer's pre-activation minus the float layer's, the quantised
/// layer being fed by the quantised (and already corrected) layers before it (`float_x` and
/// `quant_x` are the first layer's inputs by the float and the quantised path). Subtracting
/// it from the bias removes the systematic shift that rounding weights and activations
/// leaves; bang-bang policies switch on the sign of such shifts. For the tanh output only
/// unsaturated states count: where tanh is saturated an error changes nothing, and there
/// the pre-activations (and their errors) are largest, so they would move the switching
/// surface.
fn bias_corrections(
    layers: &[FloatLayer],
    quant: &[(f64, i8)],
    mut float_x: Vec<Vec<f64>>,
    mut quant_x: Vec<Vec<f64>>,
) -> Vec<Vec<f64>> {
    let mut corrections = Vec::with_capacity(layers.len());
    for (i, l) in layers.iter().enumerate() {
        let q_weights = dequantized(l);
        let output = l.activation == Activation::Tanh;
        let mut error = vec![0.0f64; l.outputs];
        let mut count = vec![0usize; l.outputs];
        let mut next = Vec::with_capacity(quant_x.len());
        for (xf, xq) in float_x.iter_mut().zip(&quant_x) {
            let xq: Vec<f64> = xq.iter().map(|v| fake_quant(*v, quant[i])).collect();
            let zf = l.pre_activation(xf, None);
            let zq = l.pre_activation(&xq, Some(&q_weights));
            for (((e, n), f), q) in error.iter_mut().zip(&mut count).zip(&zf).zip(&zq) {
                if !output || f.abs() < TANH_SATURATED {
                    *e += q - f;
                    *n += 1;
                }
            }
            *xf = l.activate(&zf);
            next.push(zq);
        }
        for (e, n) in error.iter_mut().zip(&count) {
            *e /= (*n).max(1) as f64;
        }
        quant_x = next
            .into_iter()
            .map(|zq| {
                let corrected: Vec<f64> = zq.iter().zip(&error).map(|(z, e)| z - e).collect();
                l.activate(&corrected)
            })
            .collect();
        corrections.push(error);
    }
    corrections
}

/// A layer's weights after int8 per-row quantisation, back in real units.
fn dequantized(l: &FloatLayer) -> Vec<f64> {
    l.weights
        .chunks_exact(l.inputs)
        .flat_map(|row| {
            let (q_row, s_w) = quantize_row(row);
            q_row.into_iter().map(move |q| f64::from(q) * s_w)
        })
        .collect()
}

/// One layer's (or convolution's) int8 arrays: weights per row at their own scale, packed;
/// biases in accumulator units with `correction` removed and the input zero point folded in;
/// for a hidden layer (`output` its quantisation) a multiplier per row over the layer's
/// power of two, for the output layer and a layer norm's (`output` None) the
/// dequantisation scales, and after a layer norm's weights its scales and shifts.
fn quantize_layer(
    l: &FloatLayer,
    (s_in, z_in): (f64, i8),
    output: Option<(f64, i8)>,
    correction: &[f64],
    with_f32: bool,
) -> LayerBytes {
    let mut weights = Vec::with_capacity(l.inputs * l.outputs);
    let (mut bias, mut reals, mut dequant) = (vec![], vec![], vec![]);
    let rows = l.weights.chunks_exact(l.inputs);
    for ((row, b), correction) in rows.zip(&l.bias).zip(correction) {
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
        match output {
            None => dequant.push(acc_scale),
            Some((s_out, _)) => reals.push(acc_scale / s_out),
        }
    }
    let shift = match output {
        None => 0,
        Some(_) => quant::layer_shift(reals.iter().copied().fold(0.0, f64::max)),
    };
    // The kernel's padded rows: zero bias, zero multiplier.
    let rows = layout::padded(l.outputs);
    bias.resize(rows, 0);
    let mut mult: Vec<i32> = reals.iter().map(|r| quant::multiplier(*r, shift)).collect();
    if output.is_some() {
        mult.resize(rows, 0);
    }
    let mut packed = vec![0u8; layout::weights_len(l.inputs, l.outputs)];
    layout::pack(&weights, l.inputs, &mut packed)
        .expect("the buffer has the packed length of the layer");
    if let Some((gamma, beta)) = &l.layer_norm {
        packed.extend(le_f32(gamma.iter().chain(beta).copied()));
    }
    let f32s = |v: &[f64]| {
        if with_f32 {
            le_f32(v.iter().copied())
        } else {
            vec![]
        }
    };
    LayerBytes {
        weights: packed,
        bias: le_i32(bias),
        multiplier: le_i32(mult),
        shift,
        zero_point: output.map_or(0, |(_, z)| z),
        dequant: le_f32(dequant),
        f32_weights: f32s(&l.weights),
        f32_bias: f32s(&l.bias),
    }
}

/// What the convolutions of an image actor give the layers behind them.
struct ConvChain {
    bytes: Vec<LayerBytes>,
    /// The features of every calibration image by the float path and the quantised one.
    float: Vec<Vec<f64>>,
    quant: Vec<Vec<f64>>,
    /// The features' int8 scale and zero point.
    features: (f64, i8),
}

/// Calibrates and quantises the convolutions on `images` (values in `[0, 1]`): each
/// output's range over every image and position sets its int8 scale (asymmetric per tensor,
/// the floor at 0 after ReLU), and each filter's bias is corrected by the mean error of its
/// quantised pre-activation, as [`bias_corrections`] does for the layers.
fn quantize_convs(convs: &[FoldedConv], images: &[Vec<f32>]) -> ConvChain {
    let mut q_in = (f64::from(IMAGE_INPUT_SCALE), IMAGE_INPUT_ZERO_POINT);
    let mut float_x: Vec<Vec<f32>> = images.to_vec();
    let mut quant_x = float_x.clone();
    let mut bytes = Vec::with_capacity(convs.len());
    for conv in convs {
        let f = conv.shape.filters;
        let zf = conv.forward(&float_x, None);
        let yf: Vec<Vec<f32>> = zf
            .iter()
            .map(|z| z.iter().map(|v| v.max(0.0)).collect())
            .collect();
        // The whole range: clipping it at the 99.9th to 99.999th percentile left the
        // `pixels` pendulum's held-out action error no smaller (mean 0.166 to 0.186, against
        // 0.167).
        let hi = yf
            .iter()
            .flatten()
            .fold(0.0f64, |m, v| m.max(f64::from(*v)));
        let q_out = asymmetric(0.0, hi);
        for x in &mut quant_x {
            x.iter_mut()
                .for_each(|v| *v = fake_quant(f64::from(*v), q_in) as f32);
        }
        let zq = conv.forward(&quant_x, Some(&dequantized(&conv.layer)));
        let mut error = vec![0.0f64; f];
        for (k, (q, fl)) in zq.iter().flatten().zip(zf.iter().flatten()).enumerate() {
            error[k % f] += f64::from(*q) - f64::from(*fl);
        }
        let n = (images.len() * conv.shape.positions()).max(1) as f64;
        error.iter_mut().for_each(|e| *e /= n);
        quant_x = zq
            .into_iter()
            .map(|z| {
                z.iter()
                    .enumerate()
                    .map(|(k, v)| (f64::from(*v) - error[k % f]).max(0.0) as f32)
                    .collect()
            })
            .collect();
        bytes.push(quantize_layer(
            &conv.layer,
            q_in,
            Some(q_out),
            &error,
            false,
        ));
        float_x = yf;
        q_in = q_out;
    }
    let widen = |v: Vec<Vec<f32>>| -> Vec<Vec<f64>> {
        v.into_iter()
            .map(|x| x.into_iter().map(f64::from).collect())
            .collect()
    };
    ConvChain {
        bytes,
        float: widen(float_x),
        quant: widen(quant_x),
        features: q_in,
    }
}

/// Quantises a folded actor with activation ranges from `calibration` (raw observations:
/// states, or images with values in `[0, 1]`) and encodes the policy file. An image
/// actor's file carries no f32 weights, whatever `with_f32` says.
pub fn quantize(
    actor: &FoldedActor,
    calibration: &[Vec<f32>],
    env: &str,
    action_low: &[f32],
    action_high: &[f32],
    with_f32: bool,
) -> Vec<u8> {
    let images = !actor.convs.is_empty();
    let with_f32 = with_f32 && !images;
    // The first layer's inputs by the float and the quantised path, and their quantisation.
    let (convs, float_x, quant_x, q_in) = if images {
        let chain = quantize_convs(&actor.convs, calibration);
        (chain.bytes, chain.float, chain.quant, chain.features)
    } else {
        let x: Vec<Vec<f64>> = calibration.iter().map(|o| actor.normalize(o)).collect();
        let lo = x.iter().flatten().copied().fold(0.0, f64::min);
        let hi = x.iter().flatten().copied().fold(0.0, f64::max);
        (vec![], x.clone(), x, asymmetric(lo, hi))
    };
    // Ranges of every hidden layer's (post-ReLU) output.
    let n = actor.layers.len();
    let mut lo = vec![0.0f64; n];
    let mut hi = vec![0.0f64; n];
    for x in &float_x {
        for (i, a) in actor.activations(x).iter().enumerate().take(n - 1) {
            lo[i + 1] = a.iter().copied().fold(lo[i + 1], f64::min);
            hi[i + 1] = a.iter().copied().fold(hi[i + 1], f64::max);
        }
    }
    // A layer norm's tanh output has the format's fixed quantisation.
    let quant: Vec<(f64, i8)> = std::iter::once(q_in)
        .chain((1..n).map(|i| match actor.layers[i - 1].activation {
            Activation::LayerNormTanh => (f64::from(LAYER_NORM_TANH_SCALE), 0),
            _ => asymmetric(lo[i], hi[i]),
        }))
        .collect();
    let corrections = bias_corrections(&actor.layers, &quant, float_x, quant_x);
    let owned: Vec<LayerBytes> = actor
        .layers
        .iter()
        .enumerate()
        .map(|(i, l)| {
            let output = match l.activation {
                Activation::LayerNormTanh => None,
                _ => quant.get(i + 1).copied(),
            };
            quantize_layer(l, quant[i], output, &corrections[i], with_f32)
        })
        .collect();
    fn data(b: &LayerBytes) -> LayerData<'_> {
        LayerData {
            weights: &b.weights,
            bias: &b.bias,
            multiplier: &b.multiplier,
            shift: b.shift,
            output_zero_point: b.zero_point,
            dequant: &b.dequant,
            f32_weights: &b.f32_weights,
            f32_bias: &b.f32_bias,
        }
    }
    let f32_bytes = |v: &[f64]| {
        if images {
            vec![]
        } else {
            le_f32(v.iter().copied())
        }
    };
    let input_scale = f32_bytes(&actor.input_scale);
    let input_offset = f32_bytes(&actor.input_offset);
    let input_low = f32_bytes(&actor.input_low);
    let input_high = f32_bytes(&actor.input_high);
    let low = le_f32(action_low.iter().map(|v| f64::from(*v)));
    let high = le_f32(action_high.iter().map(|v| f64::from(*v)));
    let shapes: heapless::Vec<LayerShape, { format::MAX_FILE_LAYERS }> = actor
        .layers
        .iter()
        .map(|l| LayerShape {
            inputs: l.inputs as u16,
            outputs: l.outputs as u16,
            activation: l.activation,
        })
        .collect();
    let conv_shapes: heapless::Vec<ConvShape, { format::MAX_FILE_CONVS }> = actor
        .convs
        .iter()
        .map(|c| {
            let [height, width, channels] = c.shape.input.map(|v| v as u16);
            ConvShape {
                height,
                width,
                channels,
                filters: c.shape.filters as u16,
                kernel: c.shape.kernel as u8,
                stride: c.shape.stride as u8,
            }
        })
        .collect();
    assert!(
        shapes.len() == n && conv_shapes.len() == actor.convs.len(),
        "actors have at most {} layers and {} convolutions",
        format::MAX_FILE_LAYERS,
        format::MAX_FILE_CONVS
    );
    let (quant_scale, zero_point) = if images {
        (IMAGE_INPUT_SCALE, IMAGE_INPUT_ZERO_POINT)
    } else {
        (q_in.0 as f32, q_in.1)
    };
    let payload = Payload {
        input: Input {
            scale: &input_scale,
            offset: &input_offset,
            low: &input_low,
            high: &input_high,
            quant_scale,
            zero_point,
        },
        layers: owned.iter().map(data).collect(),
        action_low: &low,
        action_high: &high,
    };
    let conv_data: Vec<ConvData<'_>> = convs
        .iter()
        .map(|b| ConvData::from_hidden(&data(b)))
        .collect();
    let obs_dim = match actor.convs.first() {
        Some(c) => c.shape.input_len(),
        None => actor.layers[0].inputs,
    };
    let header = Header {
        obs_dim: obs_dim as u16,
        act_dim: actor.layers[n - 1].outputs as u16,
        convs: conv_shapes,
        layers: shapes,
        env: heapless::String::try_from(env).unwrap_or_default(),
        has_f32: with_f32,
        payload_len: 0,
    };
    let size: usize = convs
        .iter()
        .chain(&owned)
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
    let len = format::encode_with_convs(&header, &payload, &conv_data, &mut out)
        .expect("the buffer is sized for the payload");
    out.truncate(len);
    out
}
