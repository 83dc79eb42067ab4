//! The kernels against a row-major dot product of the unpacked weights (every shape from one
//! input and one row to past a block and a group, random weights, biases and activations over
//! their whole ranges), and the layout's padding check against the bytes no weight maps to.

use policy_core::kernel::{accumulate, portable};
use policy_core::layout::{offset, pack, padded, padding_is_zero, weights_len};
use proptest::prelude::*;

/// `bias_j + sum_i w_ji x_i`, wrapping, from the row-major weights.
fn reference(weights: &[i8], bias: &[i32], input: &[i16], inputs: usize) -> Vec<i32> {
    weights
        .chunks_exact(inputs)
        .zip(bias)
        .map(|(row, b)| {
            row.iter().zip(input).fold(*b, |acc, (w, x)| {
                acc.wrapping_add(i32::from(*w) * i32::from(*x))
            })
        })
        .collect()
}

fn layer() -> impl Strategy<Value = (usize, Vec<i8>, Vec<i32>, Vec<i16>)> {
    (1usize..70, 1usize..11).prop_flat_map(|(inputs, rows)| {
        (
            Just(inputs),
            prop::collection::vec(any::<i8>(), inputs * rows),
            prop::collection::vec(any::<i32>(), rows),
            prop::collection::vec(-128i16..=127, inputs),
        )
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(3000))]

    #[test]
    fn kernels_compute_the_row_major_dot_products((inputs, weights, bias, input) in layer()) {
        let rows = bias.len();
        let mut packed = vec![0u8; weights_len(inputs, rows)];
        pack(&weights, inputs, &mut packed).unwrap();
        let mut bias_bytes = vec![0u8; 4 * padded(rows)];
        for (c, b) in bias_bytes.chunks_exact_mut(4).zip(&bias) {
            c.copy_from_slice(&b.to_le_bytes());
        }
        let mut x = vec![0i16; padded(inputs)];
        x[..inputs].copy_from_slice(&input);
        let (mut fast, mut slow) = (vec![0i32; padded(rows)], vec![0i32; padded(rows)]);
        accumulate(&packed, &bias_bytes, &x, &mut fast);
        portable(&packed, &bias_bytes, &x, &mut slow);
        let expected = reference(&weights, &bias, &input, inputs);
        prop_assert_eq!(&slow[..rows], &expected[..]);
        prop_assert_eq!(&fast, &slow);
        // The padding rows' accumulators are their zero biases.
        prop_assert!(slow[rows..].iter().all(|a| *a == 0));
        // Asked for the real rows only, a last block of fewer rows computes just those.
        let (mut fast, mut slow) = (vec![0i32; rows], vec![0i32; rows]);
        accumulate(&packed, &bias_bytes, &x, &mut fast);
        portable(&packed, &bias_bytes, &x, &mut slow);
        prop_assert_eq!(&slow, &expected);
        prop_assert_eq!(&fast, &slow);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn padding_is_every_byte_no_weight_maps_to(
        inputs in 1usize..20, outputs in 1usize..10, hits in prop::collection::vec(any::<prop::sample::Index>(), 0..4),
    ) {
        let len = weights_len(inputs, outputs);
        let real: std::collections::HashSet<usize> = (0..outputs)
            .flat_map(|r| (0..inputs).map(move |i| offset(r, i, inputs)))
            .collect();
        prop_assert_eq!(real.len(), inputs * outputs); // no two weights share a byte
        prop_assert!(real.iter().all(|b| *b < len));
        let mut packed = vec![0u8; len];
        for h in &hits {
            packed[h.index(len)] = 1;
        }
        let expected = packed.iter().enumerate().all(|(b, w)| *w == 0 || real.contains(&b));
        prop_assert_eq!(padding_is_zero(&packed, inputs, outputs), expected);
    }
}
