//! The int8 kernels of every layer: each row's `bias + sum(w_i * x_i)` over the packed int8
//! weights ([`crate::layout`]) and int16 activations (int8 values), with int32 accumulators;
//! and a hidden layer's requantisation of those accumulators ([`crate::quant`]) into the
//! next layer's activations.
//!
//! Two implementations give the same integers, so the same bits: [`portable`], the reference
//! and the path on every core without the Arm DSP extension (Cortex-M0, M3, x86-64), and on
//! cores with it (Cortex-M4, M7, M33, M55) a loop of LDRD, SXTB16 and SMLAD in the manner of
//! CMSIS-NN's `arm_nn_vec_mat_mult_t_s8`: two MACs per instruction. [`accumulate`] is
//! whichever this build has ([`KERNEL`] names it). The sums wrap at 32 bits in both (SMLAD's
//! result is the low 32 bits too), so neither the order nor the pairing changes a bit.
//!
//! ```
//! use policy_core::kernel::{accumulate, portable};
//! use policy_core::layout::{pack, weights_len};
//! // Two rows of three weights (1, 2, 3) and (-1, 0, 1), biases 10 and 20; the kernels
//! // compute padded blocks of four rows.
//! let mut weights = [0u8; weights_len(3, 2)];
//! pack(&[1, 2, 3, -1, 0, 1], 3, &mut weights).unwrap();
//! let bias: Vec<u8> = [10i32, 20, 0, 0].iter().flat_map(|b| b.to_le_bytes()).collect();
//! let input = [4i16, 5, 6, 0]; // padded to a group of four
//! let (mut fast, mut reference) = ([0i32; 4], [0i32; 4]);
//! accumulate(&weights, &bias, &input, &mut fast);
//! portable(&weights, &bias, &input, &mut reference);
//! assert_eq!(fast, [10 + 4 + 10 + 18, 20 - 4 + 6, 0, 0]);
//! assert_eq!(fast, reference);
//! ```

use crate::layout::{BLOCK, GROUP};
use crate::quant;

#[cfg(arm_dsp)]
#[allow(unsafe_code)]
mod dsp;

/// The kernel this build runs: `"dsp"` (SXTB16/SMLAD) or `"portable"`.
///
/// ```
/// assert!(["dsp", "portable"].contains(&policy_core::kernel::KERNEL));
/// ```
#[cfg(arm_dsp)]
pub const KERNEL: &str = "dsp";
/// The kernel this build runs: `"dsp"` (SXTB16/SMLAD) or `"portable"`.
///
/// ```
/// assert!(["dsp", "portable"].contains(&policy_core::kernel::KERNEL));
/// ```
#[cfg(not(arm_dsp))]
pub const KERNEL: &str = "portable";

/// Bytes of one block's weights for one group of inputs: four rows' words.
const BLOCK_GROUP_BYTES: usize = BLOCK * GROUP;

/// Writes the first `acc.len()` rows' `bias + sum(w_i * x_i)` into `acc`, with this build's
/// kernel. `input` is the padded activations (a whole number of groups); `weights` the packed
/// blocks over that many inputs, `bias` a little-endian int32 per padded row. Rows past the
/// blocks of the weights or the biases are not written.
///
/// On the DSP cores the fast loop needs `weights` and `input` at 4-byte-aligned addresses
/// (LDRD); otherwise this takes the portable kernel, with the same result.
pub fn accumulate(weights: &[u8], bias: &[u8], input: &[i16], acc: &mut [i32]) {
    #[cfg(arm_dsp)]
    dsp::accumulate(weights, bias, input, acc);
    #[cfg(not(arm_dsp))]
    portable(weights, bias, input, acc);
}

/// The reference kernel, as [`accumulate`].
pub fn portable(weights: &[u8], bias: &[u8], input: &[i16], acc: &mut [i32]) {
    let (groups, _) = input.as_chunks::<GROUP>();
    let block_bytes = (groups.len() * BLOCK_GROUP_BYTES).max(1);
    let blocks = weights
        .chunks(block_bytes)
        .zip(bias.chunks_exact(4 * BLOCK))
        .zip(acc.chunks_mut(BLOCK));
    for ((w, b), a) in blocks {
        let mut sums = biases(b);
        let (words, _) = w.as_chunks::<BLOCK_GROUP_BYTES>();
        if a.len() == BLOCK {
            // Four rows share each group's activations, written out: on the Cortex-M3 a loop
            // over the rows made the 64-64 inference 32,203 instructions, against 24,625.
            for (w, x) in words.iter().zip(groups) {
                let [r0, r1, r2, r3] = rows(w);
                sums[0] = sums[0].wrapping_add(dot(r0, x));
                sums[1] = sums[1].wrapping_add(dot(r1, x));
                sums[2] = sums[2].wrapping_add(dot(r2, x));
                sums[3] = sums[3].wrapping_add(dot(r3, x));
            }
        } else {
            // A last block with fewer rows computes only those: on the Cortex-M0 the output
            // layer's one row of four.
            for (w, x) in words.iter().zip(groups) {
                for (s, r) in sums.iter_mut().zip(rows(w)).take(a.len()) {
                    *s = s.wrapping_add(dot(r, x));
                }
            }
        }
        a.copy_from_slice(&sums[..a.len()]);
    }
}

/// A block's words of one group, row by row.
fn rows(w: &[u8; BLOCK_GROUP_BYTES]) -> [&[u8; 4]; BLOCK] {
    let (words, _) = w.as_chunks::<4>();
    [&words[0], &words[1], &words[2], &words[3]]
}

/// One row's word against its group of activations. Bytes (0, 2, 1, 3) hold inputs
/// (0, 1, 2, 3): see `layout`.
fn dot(w: &[u8; 4], x: &[i16; GROUP]) -> i32 {
    i32::from(w[0] as i8) * i32::from(x[0])
        + i32::from(w[2] as i8) * i32::from(x[1])
        + i32::from(w[1] as i8) * i32::from(x[2])
        + i32::from(w[3] as i8) * i32::from(x[3])
}

/// The four little-endian int32s of one block's biases.
fn biases(b: &[u8]) -> [i32; BLOCK] {
    let mut out = [0i32; BLOCK];
    for (o, c) in out.iter_mut().zip(b.chunks_exact(4)) {
        *o = i32::from_le_bytes([c[0], c[1], c[2], c[3]]);
    }
    out
}

/// A hidden layer's requantisation: `shift`, the output zero point and the clamp's floor
/// (the zero point after a ReLU, else -128); the multipliers are per output.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Requant {
    /// The layer's power of two, in [`quant::SHIFTS`].
    pub shift: u8,
    /// The outputs' zero point.
    pub zero_point: i8,
    /// The lowest output.
    pub floor: i8,
}

/// Requantises `acc` into `out` (one output per accumulator, while both last) with the
/// little-endian int32 `multiplier`s: [`quant::requantize`] on every core; on the DSP cores at
/// the export's shift of 32 with the floor at -128, SMMLAR and SSAT.
///
/// ```
/// use policy_core::kernel::{Requant, requantize};
/// let m: Vec<u8> = [1i32 << 30, 1 << 29].iter().flat_map(|m| m.to_le_bytes()).collect();
/// let mut out = [0i16; 2];
/// let rq = Requant { shift: 32, zero_point: -128, floor: -128 };
/// requantize(&[400, 400], &m, rq, &mut out);
/// assert_eq!(out, [100 - 128, 50 - 128]);
/// ```
pub fn requantize(acc: &[i32], multiplier: &[u8], rq: Requant, out: &mut [i16]) {
    #[cfg(arm_dsp)]
    if rq.shift == quant::FAST_SHIFT && rq.floor == i8::MIN {
        return dsp::requantize_fast(acc, multiplier, rq.zero_point, out);
    }
    let floor = i32::from(rq.floor);
    let ms = multiplier
        .chunks_exact(4)
        .map(|m| i32::from_le_bytes([m[0], m[1], m[2], m[3]]));
    if rq.shift >= 32 && quant::SHIFTS.contains(&rq.shift) {
        // The result is the high word of the 64-bit sum shifted by `shift - 32`, which
        // always fits an i32: one SMLAL and one ASR. Through the general 64-bit shift and
        // clamp instead, the M3's inference took 26,418 instructions against 24,653 (the M0's
        // 54,936 against 52,513).
        let rounding = quant::rounding(rq.shift, rq.zero_point);
        let down = u32::from(rq.shift) - 32;
        for ((o, a), m) in out.iter_mut().zip(acc).zip(ms) {
            let high = ((i64::from(*a) * i64::from(m) + rounding) >> 32) as i32;
            *o = (high >> down).clamp(floor, 127) as i16;
        }
    } else {
        for ((o, a), m) in out.iter_mut().zip(acc).zip(ms) {
            *o = i16::from(quant::requantize(*a, m, rq.shift, rq.zero_point, rq.floor));
        }
    }
}
