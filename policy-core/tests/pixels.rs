//! Image policies: the convolutions give exactly the integers of the direct arithmetic on
//! random architectures, and no file or image makes loading or acting panic.

use policy_core::format::{
    Activation, CRC_LEN, ConvData, ConvShape, Header, IMAGE_INPUT_SCALE, IMAGE_INPUT_ZERO_POINT,
    Input, LayerData, LayerShape, Payload, encode_with_convs, seal,
};
use policy_core::layout::{pack, padded, weights_len};
use policy_core::pixels::ScratchNeeds;
use policy_core::testing::tiny_pixel_policy_bytes;
use policy_core::{ActError, LoadError, PixelPolicy, PixelScratch, Policy, quant};
use proptest::prelude::*;

type Small<'a> = PixelPolicy<'a, 4, 512, 2048, 256>;
type SmallScratch = PixelScratch<512, 2048, 256>;

/// One block of int8 weights (row-major, a row per output), biases and multipliers.
#[derive(Clone, Debug)]
struct Block {
    weights: Vec<i8>,
    bias: Vec<i32>,
    multiplier: Vec<i32>,
    shift: u8,
    zero_point: i8,
}

#[derive(Clone, Debug)]
struct Net {
    convs: Vec<ConvShape>,
    blocks: Vec<Block>,
    dequant: f32,
}

fn block(inputs: usize, outputs: usize) -> impl Strategy<Value = Block> {
    (
        prop::collection::vec(any::<i8>(), inputs * outputs),
        prop::collection::vec(-100_000i32..100_000, outputs),
        prop::collection::vec(0i32..i32::MAX, outputs),
        28u8..=40,
        any::<i8>(),
    )
        .prop_map(|(weights, bias, multiplier, shift, zero_point)| Block {
            weights,
            bias,
            multiplier,
            shift,
            zero_point,
        })
}

/// One or two convolutions over an image of up to 9x9x4, then an output layer of one or two
/// actions.
fn net() -> impl Strategy<Value = Net> {
    (
        3u16..10,
        3u16..10,
        1u16..5,
        1u16..6,
        1u8..4,
        1u8..3,
        any::<bool>(),
        1u16..3,
    )
        .prop_flat_map(|(h, w, c, f, k, s, two, act)| {
            let first = ConvShape {
                height: h,
                width: w,
                channels: c,
                filters: f,
                kernel: k,
                stride: s,
            };
            let [oh, ow, of] = first.output();
            let mut convs = vec![first];
            if two && oh >= 2 && ow >= 2 {
                convs.push(ConvShape {
                    height: oh as u16,
                    width: ow as u16,
                    channels: of as u16,
                    filters: 3,
                    kernel: 2,
                    stride: 1,
                });
            }
            let features = convs.last().unwrap().output_len();
            let mut blocks: Vec<BoxedStrategy<Block>> = convs
                .iter()
                .map(|c| block(c.patch_len(), usize::from(c.filters)).boxed())
                .collect();
            blocks.push(block(features, usize::from(act)).boxed());
            (Just(convs), blocks, 1e-6f32..1e-3)
        })
        .prop_map(|(convs, blocks, dequant)| Net {
            convs,
            blocks,
            dequant,
        })
}

fn le_i32(v: &[i32], rows: usize) -> Vec<u8> {
    let mut v = v.to_vec();
    v.resize(rows, 0);
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn encode_net(net: &Net) -> Vec<u8> {
    let shapes: Vec<(usize, usize)> = net
        .convs
        .iter()
        .map(|c| (c.patch_len(), usize::from(c.filters)))
        .chain([(
            net.convs.last().unwrap().output_len(),
            net.blocks.last().unwrap().bias.len(),
        )])
        .collect();
    let last = net.blocks.len() - 1;
    let owned: Vec<(Vec<u8>, Vec<u8>, Vec<u8>)> = net
        .blocks
        .iter()
        .zip(&shapes)
        .enumerate()
        .map(|(i, (b, &(inputs, outputs)))| {
            let mut packed = vec![0u8; weights_len(inputs, outputs)];
            pack(&b.weights, inputs, &mut packed).unwrap();
            let mult = if i == last {
                vec![]
            } else {
                le_i32(&b.multiplier, padded(outputs))
            };
            (packed, le_i32(&b.bias, padded(outputs)), mult)
        })
        .collect();
    let act = shapes[last].1;
    let dequant: Vec<u8> = (0..act).flat_map(|_| net.dequant.to_le_bytes()).collect();
    let data = |i: usize| LayerData {
        weights: &owned[i].0,
        bias: &owned[i].1,
        multiplier: &owned[i].2,
        shift: if i == last { 0 } else { net.blocks[i].shift },
        output_zero_point: if i == last {
            0
        } else {
            net.blocks[i].zero_point
        },
        dequant: if i == last { &dequant } else { &[] },
        ..LayerData::default()
    };
    let low: Vec<u8> = (0..act).flat_map(|_| (-3.0f32).to_le_bytes()).collect();
    let high: Vec<u8> = (0..act).flat_map(|_| 1.0f32.to_le_bytes()).collect();
    let payload = Payload {
        input: Input {
            quant_scale: IMAGE_INPUT_SCALE,
            zero_point: IMAGE_INPUT_ZERO_POINT,
            ..Input::default()
        },
        layers: [data(last)].into_iter().collect(),
        action_low: &low,
        action_high: &high,
    };
    let convs: Vec<ConvData> = (0..last).map(|i| ConvData::from_hidden(&data(i))).collect();
    let header = Header {
        obs_dim: net.convs[0].input_len() as u16,
        act_dim: act as u16,
        convs: net.convs.iter().copied().collect(),
        layers: [LayerShape {
            inputs: shapes[last].0 as u16,
            outputs: act as u16,
            activation: Activation::Tanh,
        }]
        .into_iter()
        .collect(),
        env: "pixels:test".try_into().unwrap(),
        has_f32: false,
        payload_len: 0,
    };
    let mut out = vec![0u8; 1 << 16];
    let n = encode_with_convs(&header, &payload, &convs, &mut out).unwrap();
    out.truncate(n);
    out
}

/// The network by its definition: each output pixel a sum over its window in i64, each
/// hidden value through `quant::requantize` with the ReLU floor, the action as policy-core
/// maps it (tanh of the dequantised accumulator onto the bounds).
fn reference(net: &Net, image: &[u8]) -> Vec<f32> {
    let mut x: Vec<i64> = image.iter().map(|b| i64::from(*b) - 128).collect();
    for (c, b) in net.convs.iter().zip(&net.blocks) {
        let [oh, ow, f] = c.output();
        let (w, ch, k, s) = (
            usize::from(c.width),
            usize::from(c.channels),
            usize::from(c.kernel),
            usize::from(c.stride),
        );
        let mut y = vec![0i64; oh * ow * f];
        for oy in 0..oh {
            for ox in 0..ow {
                for j in 0..f {
                    let mut acc = i64::from(b.bias[j]);
                    for r in 0..k {
                        for q in 0..k {
                            for i in 0..ch {
                                let v = x[((oy * s + r) * w + ox * s + q) * ch + i];
                                let wt = b.weights[j * c.patch_len() + (r * k + q) * ch + i];
                                acc += i64::from(wt) * v;
                            }
                        }
                    }
                    let acc = acc as i32; // the kernels' sums wrap at 32 bits
                    y[(oy * ow + ox) * f + j] = i64::from(quant::requantize(
                        acc,
                        b.multiplier[j],
                        b.shift,
                        b.zero_point,
                        b.zero_point,
                    ));
                }
            }
        }
        x = y;
    }
    let out = net.blocks.last().unwrap();
    (0..out.bias.len())
        .map(|j| {
            let acc = x
                .iter()
                .enumerate()
                .fold(i64::from(out.bias[j]), |a, (i, v)| {
                    a + i64::from(out.weights[j * x.len() + i]) * v
                }) as i32;
            let y = libm::tanhf(acc as f32 * net.dequant);
            -3.0 + (y + 1.0) * 0.5 * 4.0
        })
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    #[test]
    fn convolutions_give_the_integers_of_their_definition(
        net in net(),
        seed in any::<u64>(),
    ) {
        let bytes = encode_net(&net);
        let policy = Small::load(&bytes).unwrap();
        let mut rng = seed;
        let image: Vec<u8> = (0..net.convs[0].input_len())
            .map(|_| {
                rng = rng.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
                (rng >> 56) as u8
            })
            .collect();
        let mut action = vec![0.0f32; usize::from(policy.header().act_dim)];
        policy.act(&image, &mut SmallScratch::new(), &mut action).unwrap();
        let expected = reference(&net, &image);
        let bits = |v: &[f32]| v.iter().map(|a| a.to_bits()).collect::<Vec<_>>();
        prop_assert_eq!(bits(&action), bits(&expected));
    }

    #[test]
    fn bit_flips_never_panic(flips in prop::collection::vec((any::<prop::sample::Index>(), 0u8..8), 1..8)) {
        let mut bytes = tiny_pixel_policy_bytes().to_vec();
        for (i, bit) in flips {
            let i = i.index(bytes.len());
            bytes[i] ^= 1 << bit;
        }
        exercise(&bytes);
        recrc(&mut bytes);
        exercise(&bytes);
    }

    /// Header mutations behind a valid CRC (sizes, kernels, strides, filter counts): refused,
    /// or a policy that acts on any image of its length without panicking.
    #[test]
    fn header_mutations_behind_a_valid_crc_never_panic(
        edits in prop::collection::vec((0usize..40, any::<u8>()), 1..6),
    ) {
        let mut bytes = tiny_pixel_policy_bytes().to_vec();
        for (i, v) in edits {
            bytes[6 + i] = v;
        }
        recrc(&mut bytes);
        exercise(&bytes);
    }
}

fn recrc(bytes: &mut [u8]) {
    if let Some(end) = bytes.len().checked_sub(CRC_LEN) {
        seal(bytes, end);
    }
}

fn exercise(bytes: &[u8]) {
    if let Ok(p) = Small::load(bytes) {
        let image = vec![200u8; usize::from(p.header().obs_dim)];
        let mut action = vec![0.0f32; usize::from(p.header().act_dim)];
        p.act(&image, &mut SmallScratch::new(), &mut action)
            .unwrap();
        assert!(action.iter().all(|a| a.is_finite()));
    }
}

#[test]
fn each_mismatch_of_file_build_and_call_gets_its_own_error() {
    let bytes = tiny_pixel_policy_bytes();
    assert_eq!(
        Policy::<4, 64>::load(&bytes).unwrap_err(),
        LoadError::Images
    );
    let states = policy_core::testing::tiny_policy_bytes();
    assert_eq!(Small::load(&states).unwrap_err(), LoadError::NoImages);
    let err = PixelPolicy::<4, 64, 512, 32>::load(&bytes).unwrap_err();
    assert_eq!(
        err,
        LoadError::ScratchTooSmall {
            buffer: "patch",
            needs: 36,
            capacity: 32
        }
    );
    assert_eq!(
        err.to_string(),
        "policy needs 36 elements of scratch `patch`; this build holds 32"
    );
    let err = PixelPolicy::<4, 16, 512, 64>::load(&bytes).unwrap_err();
    assert_eq!(
        err,
        LoadError::TooWide {
            found: 32,
            capacity: 16
        }
    );
    let policy = PixelPolicy::<4, 32, 100, 36>::load(&bytes).expect("the exact needs suffice");
    let needs = ScratchNeeds::of(policy.header());
    assert_eq!(
        (needs.front, needs.back, needs.patch, needs.width),
        (100, 0, 36, 32)
    );
    let mut scratch = PixelScratch::new();
    let mut action = [0.0f32; 1];
    assert_eq!(
        policy.act(&[0u8; 431], &mut scratch, &mut action),
        Err(ActError::ObservationLength {
            expected: 432,
            got: 431
        })
    );
    assert_eq!(
        policy.act(&[0u8; 432], &mut scratch, &mut [0.0; 2]),
        Err(ActError::ActionLength {
            expected: 1,
            got: 2
        })
    );
    // Stale maps from an earlier image change nothing: the same image, the same bits.
    let image: Vec<u8> = (0..432).map(|i| (i * 7 % 256) as u8).collect();
    policy.act(&image, &mut scratch, &mut action).unwrap();
    let first = action[0].to_bits();
    policy
        .act(&[255u8; 432], &mut scratch, &mut action)
        .unwrap();
    policy.act(&image, &mut scratch, &mut action).unwrap();
    assert_eq!(action[0].to_bits(), first);
}

/// CRC-32 detects every single-bit error, so no flipped bit of an image policy loads.
#[test]
fn every_single_bit_flip_is_refused() {
    let good = tiny_pixel_policy_bytes();
    for i in 0..good.len() {
        for bit in 0..8 {
            let mut v = good.to_vec();
            v[i] ^= 1 << bit;
            assert!(Small::load(&v).is_err(), "byte {i} bit {bit} loaded");
        }
    }
}
