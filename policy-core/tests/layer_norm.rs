//! Layer-normalised layers (DrQ-v2's trunk, `Activation::LayerNormTanh`): the file's version
//! and checks, the int8 path against its definition bit for bit, the f32 path beside it, and
//! property tests that no file or observation makes them panic. They need the `layer-norm`
//! feature (the workspace's tests have it, through the trainer); without it, only the test
//! that such a file is refused for want of it runs
//! (`cargo test -p policy-core --test layer_norm`).
// Without the feature most helpers serve no test.
#![cfg_attr(not(feature = "layer-norm"), allow(dead_code, unused_imports))]

use policy_core::format::{
    Activation, CRC_LEN, Header, Input, LAYER_NORM_EPS, LAYER_NORM_TANH_SCALE, LayerData,
    LayerShape, Payload, VERSION, VERSION_WITHOUT_LAYER_NORM, encode, layer_block_len, seal,
};
use policy_core::layout::{pack, padded, weights_len};
use policy_core::quant::{layer_shift, multiplier, saturate_round_i8};
use policy_core::{LoadError, Policy, Scratch, ScratchF32};
use proptest::prelude::*;

type Small<'a> = Policy<'a, 4, 16>;

/// Scale of the observation's int8 values.
const INPUT_SCALE: f32 = 1.0 / 32.0;
/// Every weight row's scale.
const WEIGHT_SCALE: f32 = 0.01;
/// A ReLU layer's output scale: wide enough that no test input saturates it.
const RELU_SCALE: f32 = 0.02;

/// One layer's arrays, owned.
struct Layer {
    shape: LayerShape,
    block: Vec<u8>,
    bias: Vec<u8>,
    multiplier: Vec<u8>,
    shift: u8,
    zero_point: i8,
    dequant: Vec<u8>,
    f32_weights: Vec<u8>,
    f32_bias: Vec<u8>,
    weights: Vec<i8>,
    bias_q: Vec<i32>,
    gamma: Vec<f32>,
    beta: Vec<f32>,
}

fn lcg(state: &mut u32) -> u32 {
    *state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
    *state >> 8
}

fn le<T: Copy, const N: usize>(v: &[T], bytes: impl Fn(T) -> [u8; N]) -> Vec<u8> {
    v.iter().flat_map(|x| bytes(*x)).collect()
}

/// A network of `sizes` with these activations, int8 weights and f32 weights that are
/// exactly their dequantised values.
fn network(sizes: &[usize], activations: &[Activation], seed: u32) -> Vec<Layer> {
    let mut state = seed;
    let (mut s_in, mut z_in) = (INPUT_SCALE, 0i32);
    let mut layers = Vec::new();
    for (i, act) in activations.iter().enumerate() {
        let (n_in, n_out) = (sizes[i], sizes[i + 1]);
        let weights: Vec<i8> = (0..n_in * n_out)
            .map(|_| ((lcg(&mut state) % 161) as i32 - 80) as i8)
            .collect();
        let bias_q: Vec<i32> = (0..n_out)
            .map(|_| (lcg(&mut state) % 2001) as i32 - 1000)
            .collect();
        let acc_scale = s_in * WEIGHT_SCALE;
        let z_in_before = z_in;
        let (gamma, beta): (Vec<f32>, Vec<f32>) = (0..n_out)
            .map(|_| {
                let g = 0.5 + (lcg(&mut state) % 1000) as f32 / 1000.0;
                let b = ((lcg(&mut state) % 600) as f32 - 300.0) / 1000.0;
                (g, b)
            })
            .unzip();
        let mut packed = vec![0u8; weights_len(n_in, n_out)];
        pack(&weights, n_in, &mut packed).unwrap();
        let mut block = packed;
        let rows = padded(n_out);
        let (mut mult, mut shift, mut zero_point, mut dequant) = (vec![], 0, 0, vec![]);
        match act {
            Activation::Relu => {
                let real = f64::from(acc_scale / RELU_SCALE);
                shift = layer_shift(real);
                mult = vec![multiplier(real, shift); n_out];
                mult.resize(rows, 0);
                zero_point = -128;
                (s_in, z_in) = (RELU_SCALE, -128);
            }
            Activation::LayerNormTanh => {
                block.extend(le(&gamma, f32::to_le_bytes));
                block.extend(le(&beta, f32::to_le_bytes));
                dequant = vec![acc_scale; n_out];
                (s_in, z_in) = (LAYER_NORM_TANH_SCALE, 0);
            }
            _ => dequant = vec![acc_scale; n_out],
        }
        // The input's zero point folded into the bias, as the format has it.
        let mut bias_padded: Vec<i32> = bias_q
            .iter()
            .zip(weights.chunks_exact(n_in))
            .map(|(b, row)| b - z_in_before * row.iter().map(|w| i32::from(*w)).sum::<i32>())
            .collect();
        bias_padded.resize(rows, 0);
        let f32_weights: Vec<f32> = weights
            .iter()
            .map(|w| f32::from(*w) * WEIGHT_SCALE)
            .collect();
        let f32_bias: Vec<f32> = bias_q.iter().map(|b| *b as f32 * acc_scale).collect();
        layers.push(Layer {
            shape: LayerShape {
                inputs: n_in as u16,
                outputs: n_out as u16,
                activation: *act,
            },
            block,
            bias: le(&bias_padded, i32::to_le_bytes),
            multiplier: le(&mult, i32::to_le_bytes),
            shift,
            zero_point,
            dequant: le(&dequant, f32::to_le_bytes),
            f32_weights: le(&f32_weights, f32::to_le_bytes),
            f32_bias: le(&f32_bias, f32::to_le_bytes),
            weights,
            bias_q,
            gamma,
            beta,
        });
    }
    layers
}

/// The policy file of `layers` on 3 observations, actions in `[-2, 2]`.
fn encode_layers(layers: &[Layer]) -> Vec<u8> {
    let f32_bytes = |v: f32| le(&[v; 3], f32::to_le_bytes);
    let (ones, zeros) = (f32_bytes(1.0), f32_bytes(0.0));
    let (low, high) = (f32_bytes(f32::NEG_INFINITY), f32_bytes(f32::INFINITY));
    let (a_low, a_high) = ((-2.0f32).to_le_bytes(), 2.0f32.to_le_bytes());
    let payload = Payload {
        input: Input {
            scale: &ones,
            offset: &zeros,
            low: &low,
            high: &high,
            quant_scale: INPUT_SCALE,
            zero_point: 0,
        },
        layers: layers
            .iter()
            .map(|l| LayerData {
                weights: &l.block,
                bias: &l.bias,
                multiplier: &l.multiplier,
                shift: l.shift,
                output_zero_point: l.zero_point,
                dequant: &l.dequant,
                f32_weights: &l.f32_weights,
                f32_bias: &l.f32_bias,
            })
            .collect(),
        action_low: &a_low,
        action_high: &a_high,
    };
    let header = Header {
        obs_dim: 3,
        act_dim: 1,
        layers: layers.iter().map(|l| l.shape).collect(),
        env: "pendulum".try_into().unwrap(),
        has_f32: true,
        ..Header::default()
    };
    let mut out = vec![0u8; 8192];
    let n = encode(&header, &payload, &mut out).unwrap();
    out.truncate(n);
    out
}

/// The trunk first: 3 observations, 8 layer-normalised features, one tanh action.
fn trunk_net() -> Vec<Layer> {
    network(
        &[3, 8, 1],
        &[Activation::LayerNormTanh, Activation::Tanh],
        7,
    )
}

/// A trunk between ReLU layers, as behind DrQ-v2's encoder: 3-8-6-5-1.
fn deep_net() -> Vec<Layer> {
    network(
        &[3, 8, 6, 5, 1],
        &[
            Activation::Relu,
            Activation::LayerNormTanh,
            Activation::Relu,
            Activation::Tanh,
        ],
        11,
    )
}

/// The int8 path of [`trunk_net`] by the format's definition, in the same f32 operations.
fn defined_action(layers: &[Layer], obs: [f32; 3]) -> f32 {
    let q: Vec<i32> = obs
        .iter()
        .map(|o| i32::from(saturate_round_i8(o / INPUT_SCALE)))
        .collect();
    let trunk = &layers[0];
    let n_out = 8;
    let real: Vec<f32> = (0..n_out)
        .map(|j| {
            let acc: i32 = trunk.bias_q[j]
                + (0..3)
                    .map(|k| i32::from(trunk.weights[j * 3 + k]) * q[k])
                    .sum::<i32>();
            acc as f32 * (INPUT_SCALE * WEIGHT_SCALE)
        })
        .collect();
    let mean = real.iter().fold(0.0f32, |s, v| s + v) / n_out as f32;
    let var = real.iter().fold(0.0f32, |s, v| s + (v - mean) * (v - mean)) / n_out as f32;
    let inv_std = 1.0 / libm::sqrtf(var + LAYER_NORM_EPS);
    let h: Vec<i32> = (0..n_out)
        .map(|j| {
            let z = trunk.gamma[j] * ((real[j] - mean) * inv_std) + trunk.beta[j];
            i32::from(saturate_round_i8(libm::tanhf(z) / LAYER_NORM_TANH_SCALE))
        })
        .collect();
    let out = &layers[1];
    let acc: i32 = out.bias_q[0]
        + (0..n_out)
            .map(|k| i32::from(out.weights[k]) * h[k])
            .sum::<i32>();
    let y = libm::tanhf(acc as f32 * (LAYER_NORM_TANH_SCALE * WEIGHT_SCALE));
    -2.0 + (y + 1.0) * 0.5 * 4.0
}

fn observations() -> impl Iterator<Item = [f32; 3]> {
    (0..125).map(|i| {
        let v = |d: i32| (d - 2) as f32 * 0.75;
        [v(i % 5), v(i / 5 % 5), v(i / 25)]
    })
}

#[cfg(feature = "layer-norm")]
#[test]
fn the_int8_path_is_the_formats_definition_bit_for_bit() {
    let layers = trunk_net();
    let bytes = encode_layers(&layers);
    let policy = Small::load(&bytes).unwrap();
    let mut scratch = Scratch::new();
    let mut actions = vec![];
    for obs in observations() {
        let mut a = [0.0f32];
        policy.act(&obs, &mut scratch, &mut a).unwrap();
        let defined = defined_action(&layers, obs);
        assert_eq!(
            a[0].to_bits(),
            defined.to_bits(),
            "{obs:?}: {a:?} against {defined}"
        );
        actions.push(a[0]);
    }
    // The test can fail: the actions differ from one observation to the next.
    actions.dedup();
    assert!(actions.len() > 50, "{} distinct actions", actions.len());
}

#[cfg(feature = "layer-norm")]
#[test]
fn the_int8_path_follows_the_f32_path_through_a_trunk() {
    for layers in [trunk_net(), deep_net()] {
        let bytes = encode_layers(&layers);
        let policy = Small::load(&bytes).unwrap();
        let (mut scratch, mut scratch_f32) = (Scratch::new(), ScratchF32::new());
        let (mut worst, mut total, mut n) = (0.0f32, 0.0f32, 0.0f32);
        let mut spread = (f32::INFINITY, f32::NEG_INFINITY);
        for obs in observations() {
            let (mut a, mut b) = ([0.0f32], [0.0f32]);
            policy.act(&obs, &mut scratch, &mut a).unwrap();
            policy.act_f32(&obs, &mut scratch_f32, &mut b).unwrap();
            worst = worst.max((a[0] - b[0]).abs());
            (total, n) = (total + (a[0] - b[0]).abs(), n + 1.0);
            spread = (spread.0.min(b[0]), spread.1.max(b[0]));
        }
        // Rounding the trunk's features to 1/127 and the ReLU layers' to 0.02 moves the
        // action (range 4) by a hundredth on average; layer norm divides by each sample's
        // spread, so where that is small its inputs' rounding grows, to 0.12 at worst here.
        assert!(total / n < 0.02, "int8 against f32: mean {}", total / n);
        assert!(worst < 0.15, "int8 against f32: worst {worst}");
        assert!(spread.1 - spread.0 > 0.5, "f32 actions span {spread:?}");
    }
}

/// `bytes` after `edit`, with the CRC made right again.
fn resealed(bytes: &[u8], edit: impl FnOnce(&mut Vec<u8>)) -> Vec<u8> {
    let mut v = bytes.to_vec();
    edit(&mut v);
    let end = v.len() - CRC_LEN;
    seal(&mut v, end).unwrap();
    v
}

#[cfg(feature = "layer-norm")]
#[test]
fn a_trunk_needs_version_5_and_finite_scales() {
    let trunk = encode_layers(&trunk_net());
    assert_eq!(u16::from_le_bytes([trunk[4], trunk[5]]), VERSION);
    // A file without layer norm stays what earlier exports wrote.
    let plain = policy_core::testing::tiny_policy_bytes();
    assert_eq!(
        u16::from_le_bytes([plain[4], plain[5]]),
        VERSION_WITHOUT_LAYER_NORM
    );
    for (version, file) in [
        (VERSION_WITHOUT_LAYER_NORM, &trunk[..]),
        (VERSION, &plain[..]),
    ] {
        let v = resealed(file, |v| v[4..6].copy_from_slice(&version.to_le_bytes()));
        assert_eq!(
            Policy::<4, 64>::load(&v).unwrap_err(),
            LoadError::Inconsistent("the version is not the one its layers need")
        );
    }
    // The trunk's scales sit at the end of its block: the block starts where the weights
    // do, the output layer's follows it, and the CRC ends the file.
    let layers = trunk_net();
    let out_block = layer_block_len(&layers[1].shape);
    let beta_end = trunk.len() - CRC_LEN - out_block;
    let nan = resealed(&trunk, |v| {
        v[beta_end - 4..beta_end].copy_from_slice(&f32::NAN.to_le_bytes())
    });
    assert_eq!(
        Small::load(&nan).unwrap_err(),
        LoadError::Inconsistent("non-finite layer norm")
    );
    // Layer norm is for hidden layers.
    let last = network(
        &[3, 8, 1],
        &[Activation::Relu, Activation::LayerNormTanh],
        3,
    );
    assert_eq!(
        Small::load(&encode_layers(&last)).unwrap_err(),
        LoadError::Inconsistent("ReLU or layer norm on the output layer")
    );
}

#[cfg(not(feature = "layer-norm"))]
#[test]
fn without_the_feature_a_trunk_is_refused_for_want_of_it() {
    assert_eq!(
        Small::load(&encode_layers(&deep_net())).unwrap_err(),
        LoadError::LayerNormNotBuilt
    );
    // Policies without one load as before.
    assert!(Policy::<4, 64>::load(&policy_core::testing::tiny_policy_bytes()).is_ok());
}

#[cfg(feature = "layer-norm")]
proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn bit_flips_never_panic(flips in prop::collection::vec((any::<prop::sample::Index>(), 0u8..8), 1..8), crc in any::<bool>()) {
        let mut bytes = encode_layers(&deep_net());
        for (i, bit) in flips {
            let i = i.index(bytes.len() - CRC_LEN);
            bytes[i] ^= 1 << bit;
        }
        if crc {
            let end = bytes.len() - CRC_LEN;
            seal(&mut bytes, end).unwrap();
        }
        if let Ok(p) = Small::load(&bytes) {
            let mut a = [0.0f32; 16];
            let act = usize::from(p.header().act_dim);
            let _ = p.act(&[1e30, -1e30, 0.5], &mut Scratch::new(), &mut a[..act]);
            let _ = p.act_f32(&[1e30, -1e30, 0.5], &mut ScratchF32::new(), &mut a[..act]);
        }
    }

    #[test]
    fn any_finite_observation_gives_a_bounded_action(obs in prop::array::uniform3(-1e30f32..1e30)) {
        let bytes = encode_layers(&deep_net());
        let p = Small::load(&bytes).unwrap();
        let (mut a, mut b) = ([0.0f32], [0.0f32]);
        p.act(&obs, &mut Scratch::new(), &mut a).unwrap();
        p.act_f32(&obs, &mut ScratchF32::new(), &mut b).unwrap();
        prop_assert!((-2.0..=2.0).contains(&a[0]) && (-2.0..=2.0).contains(&b[0]));
    }
}
