//! Synthetic policies for documentation examples, property tests and the fuzzer: a valid
//! 3-16-16-1 int8 network with f32 weights, and an image policy (12x12x3, two convolutions,
//! 32-16-1), built without a heap.

use crate::format::{
    Activation, ConvData, ConvShape, Header, IMAGE_INPUT_SCALE, IMAGE_INPUT_ZERO_POINT, Input,
    LayerData, LayerShape, Payload, encode, encode_with_convs,
};
use crate::layout::{pack, padded, weights_len};
use crate::quant::{layer_shift, multiplier};

/// Capacity of [`tiny_policy_bytes`]' buffer.
pub const TINY_CAPACITY: usize = 4096;
const SIZES: [usize; 4] = [3, 16, 16, 1];

/// A deterministic pseudo-random byte stream (a 32-bit LCG), for weights.
fn lcg(state: &mut u32) -> u8 {
    *state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
    (*state >> 24) as u8
}

/// Encoded bytes of a valid 3-16-16-1 policy with `tanh` output onto `[-2, 2]`.
pub fn tiny_policy_bytes() -> heapless::Vec<u8, TINY_CAPACITY> {
    let mut seed = 12_345u32;
    let mut weights = [[0u8; 256]; 3];
    let mut f32_weights = [[0u8; 1024]; 3];
    let mut bias = [[0u8; 64]; 3];
    let mut f32_bias = [[0u8; 64]; 3];
    let mut mult = [[0u8; 64]; 2];
    let mut shift = [0u8; 2];
    let mut dequant = [0u8; 4];
    let mut layers = heapless::Vec::new();
    let mut shapes = heapless::Vec::new();
    for l in 0..3 {
        let (n_in, n_out) = (SIZES[l], SIZES[l + 1]);
        let mut rows = [0i8; 256];
        for i in 0..n_in * n_out {
            let w = (lcg(&mut seed) as i8) / 2;
            rows[i] = w;
            f32_weights[l][4 * i..4 * i + 4].copy_from_slice(&(f32::from(w) / 64.0).to_le_bytes());
        }
        let _ = pack(
            &rows[..n_in * n_out],
            n_in,
            &mut weights[l][..weights_len(n_in, n_out)],
        );
        let mut reals = [0.0f64; 16];
        for j in 0..n_out {
            let b = i32::from(lcg(&mut seed) as i8) * 4;
            bias[l][4 * j..4 * j + 4].copy_from_slice(&b.to_le_bytes());
            f32_bias[l][4 * j..4 * j + 4].copy_from_slice(&(b as f32 / 640.0).to_le_bytes());
            reals[j] = 0.004 + f64::from(lcg(&mut seed)) * 1e-5;
        }
        if l < 2 {
            shift[l] = layer_shift(reals.iter().copied().fold(0.0, f64::max));
            for (j, r) in reals[..n_out].iter().enumerate() {
                mult[l][4 * j..4 * j + 4].copy_from_slice(&multiplier(*r, shift[l]).to_le_bytes());
            }
        }
        let activation = if l == 2 {
            Activation::Tanh
        } else {
            Activation::Relu
        };
        let _ = shapes.push(LayerShape {
            inputs: n_in as u16,
            outputs: n_out as u16,
            activation,
        });
    }
    dequant.copy_from_slice(&0.002f32.to_le_bytes());
    for l in 0..3 {
        let (n_in, n_out) = (SIZES[l], SIZES[l + 1]);
        let hidden = l < 2;
        let rows = padded(n_out);
        let _ = layers.push(LayerData {
            weights: &weights[l][..weights_len(n_in, n_out)],
            bias: &bias[l][..4 * rows],
            multiplier: if hidden { &mult[l][..4 * rows] } else { &[] },
            shift: if hidden { shift[l] } else { 0 },
            output_zero_point: if hidden { -128 } else { 0 },
            dequant: if hidden { &[] } else { &dequant },
            f32_weights: &f32_weights[l][..4 * n_in * n_out],
            f32_bias: &f32_bias[l][..4 * n_out],
        });
    }
    let scale = [0u8; 12];
    let mut ones = [0u8; 12];
    for c in ones.chunks_exact_mut(4) {
        c.copy_from_slice(&1.0f32.to_le_bytes());
    }
    let mut low = [0u8; 12];
    let mut high = [0u8; 12];
    for (l, h) in low.chunks_exact_mut(4).zip(high.chunks_exact_mut(4)) {
        l.copy_from_slice(&f32::NEG_INFINITY.to_le_bytes());
        h.copy_from_slice(&f32::INFINITY.to_le_bytes());
    }
    let payload = Payload {
        input: Input {
            scale: &ones,
            offset: &scale,
            low: &low,
            high: &high,
            quant_scale: 1.0 / 32.0,
            zero_point: 0,
        },
        layers,
        action_low: &(-2.0f32).to_le_bytes(),
        action_high: &2.0f32.to_le_bytes(),
    };
    let header = Header {
        obs_dim: 3,
        act_dim: 1,
        convs: heapless::Vec::new(),
        layers: shapes,
        env: heapless::String::try_from("pendulum").unwrap_or_default(),
        has_f32: true,
        payload_len: 0,
    };
    let mut buf = [0u8; TINY_CAPACITY];
    let n = encode(&header, &payload, &mut buf).unwrap_or(0);
    heapless::Vec::from_slice(&buf[..n]).unwrap_or_default()
}

/// Capacity of [`tiny_golden_bytes`]' buffer.
pub const TINY_GOLDEN_CAPACITY: usize = 256;

/// Golden vectors of [`tiny_policy_bytes`] on four fixed observations.
pub fn tiny_golden_bytes() -> heapless::Vec<u8, TINY_GOLDEN_CAPACITY> {
    let policy_bytes = tiny_policy_bytes();
    let Ok(policy) = crate::Policy::<4, 16>::load(&policy_bytes) else {
        return heapless::Vec::new();
    };
    let observations = [
        [1.0f32, 0.0, 0.0],
        [0.0, 1.0, -1.0],
        [-1.0, 0.5, 8.0],
        [0.7, -0.7, 3.0],
    ];
    let mut buf = [0u8; TINY_GOLDEN_CAPACITY];
    let n = crate::golden::encode(
        &policy,
        observations.iter().map(|o| &o[..]),
        &mut crate::Scratch::new(),
        &mut buf,
    )
    .unwrap_or(0);
    heapless::Vec::from_slice(&buf[..n]).unwrap_or_default()
}

/// Capacity of [`tiny_pixel_policy_bytes`]' buffer.
pub const TINY_PIXEL_CAPACITY: usize = 4096;

/// The convolutions of [`tiny_pixel_policy_bytes`]: 12x12x3, 4 filters of 3x3 at stride 2
/// (5x5x4), 8 of 3x3 at stride 2 (2x2x8: 32 features).
pub const TINY_PIXEL_CONVS: [ConvShape; 2] = [
    ConvShape {
        height: 12,
        width: 12,
        channels: 3,
        filters: 4,
        kernel: 3,
        stride: 2,
    },
    ConvShape {
        height: 5,
        width: 5,
        channels: 4,
        filters: 8,
        kernel: 3,
        stride: 2,
    },
];

/// Encoded bytes of a valid image policy: [`TINY_PIXEL_CONVS`], then 32-16-1 with `tanh`
/// output onto `[-2, 2]`.
pub fn tiny_pixel_policy_bytes() -> heapless::Vec<u8, TINY_PIXEL_CAPACITY> {
    // (inputs, outputs) of each block: the two convolutions, then the two layers.
    const BLOCKS: [(usize, usize); 4] = [(27, 4), (36, 8), (32, 16), (16, 1)];
    let mut seed = 54_321u32;
    let mut weights = [[0u8; 640]; 4];
    let mut bias = [[0u8; 64]; 4];
    let mut mult = [[0u8; 64]; 3];
    let mut shift = [0u8; 3];
    for (b, &(n_in, n_out)) in BLOCKS.iter().enumerate() {
        let mut rows = [0i8; 640];
        for w in rows.iter_mut().take(n_in * n_out) {
            *w = (lcg(&mut seed) as i8) / 4;
        }
        let _ = pack(
            &rows[..n_in * n_out],
            n_in,
            &mut weights[b][..weights_len(n_in, n_out)],
        );
        let mut reals = [0.0f64; 16];
        for j in 0..n_out {
            let v = i32::from(lcg(&mut seed) as i8) * 8;
            bias[b][4 * j..4 * j + 4].copy_from_slice(&v.to_le_bytes());
            reals[j] = 0.0005 + f64::from(lcg(&mut seed)) * 4e-6;
        }
        if b < 3 {
            shift[b] = layer_shift(reals.iter().copied().fold(0.0, f64::max));
            for (j, r) in reals[..n_out].iter().enumerate() {
                mult[b][4 * j..4 * j + 4].copy_from_slice(&multiplier(*r, shift[b]).to_le_bytes());
            }
        }
    }
    let data = |b: usize| {
        let (n_in, n_out) = BLOCKS[b];
        let hidden = b < 3;
        let rows = padded(n_out);
        LayerData {
            weights: &weights[b][..weights_len(n_in, n_out)],
            bias: &bias[b][..4 * rows],
            multiplier: if hidden { &mult[b][..4 * rows] } else { &[] },
            shift: if hidden { shift[b] } else { 0 },
            output_zero_point: if hidden { -128 } else { 0 },
            dequant: &[],
            f32_weights: &[],
            f32_bias: &[],
        }
    };
    let dequant = 0.002f32.to_le_bytes();
    let mut convs: heapless::Vec<ConvData<'_>, 2> = heapless::Vec::new();
    let mut layers = heapless::Vec::new();
    for b in 0..2 {
        let _ = convs.push(ConvData::from_hidden(&data(b)));
    }
    let _ = layers.push(data(2));
    let _ = layers.push(LayerData {
        dequant: &dequant,
        ..data(3)
    });
    let mut shapes = heapless::Vec::new();
    let _ = shapes.push(LayerShape {
        inputs: 32,
        outputs: 16,
        activation: Activation::Relu,
    });
    let _ = shapes.push(LayerShape {
        inputs: 16,
        outputs: 1,
        activation: Activation::Tanh,
    });
    let payload = Payload {
        input: Input {
            quant_scale: IMAGE_INPUT_SCALE,
            zero_point: IMAGE_INPUT_ZERO_POINT,
            ..Input::default()
        },
        layers,
        action_low: &(-2.0f32).to_le_bytes(),
        action_high: &2.0f32.to_le_bytes(),
    };
    let header = Header {
        obs_dim: 12 * 12 * 3,
        act_dim: 1,
        convs: heapless::Vec::from_slice(&TINY_PIXEL_CONVS).unwrap_or_default(),
        layers: shapes,
        env: heapless::String::try_from("pixels:pendulum").unwrap_or_default(),
        has_f32: false,
        payload_len: 0,
    };
    let mut buf = [0u8; TINY_PIXEL_CAPACITY];
    let n = encode_with_convs(&header, &payload, &convs, &mut buf).unwrap_or(0);
    heapless::Vec::from_slice(&buf[..n]).unwrap_or_default()
}
