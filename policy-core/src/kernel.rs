//! The int8 matrix-vector kernel of every layer: each row's `bias + sum(w_i * x_i)` over int8
//! weights (row-major, one row per output) and int8 inputs, with int32 accumulators.
//!
//! Two implementations give the same integers, so the same bits: [`portable`], the reference
//! and the path on every core without the Arm DSP extension (Cortex-M0, M3, x86-64), and on
//! cores with it (Cortex-M4, M7, M33, M55) a kernel of SXTB16 and SMLAD, CMSIS-NN's scheme in
//! `arm_nn_vec_mat_mult_t_s8`: four bytes per load, sign-extended in pairs, two MACs per
//! instruction. [`accumulate`] is whichever this build has ([`KERNEL`] names it). The sums
//! wrap at 32 bits in both (SMLAD's result is the low 32 bits too), so neither the order nor
//! the pairing changes a bit.
//!
//! ```
//! use policy_core::kernel::{accumulate, portable};
//! // Two rows of three weights (1, 2, 3) and (-1, 0, 1), biases 10 and 20.
//! let weights = [1u8, 2, 3, (-1i8) as u8, 0, 1];
//! let bias: Vec<u8> = [10i32, 20].iter().flat_map(|b| b.to_le_bytes()).collect();
//! let (mut fast, mut reference) = (Vec::new(), Vec::new());
//! accumulate(&weights, &bias, &[4, 5, 6], |acc| fast.push(acc));
//! portable(&weights, &bias, &[4, 5, 6], |acc| reference.push(acc));
//! assert_eq!(fast, [10 + 4 + 10 + 18, 20 - 4 + 6]);
//! assert_eq!(fast, reference);
//! ```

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

/// Calls `emit` with every row's `bias + sum(w_i * x_i)`, in row order, with this build's
/// kernel. `weights` holds `bias.len() / 4` rows of `input.len()` bytes (int8); `bias` is
/// little-endian int32s. Rows past the shorter of the two are not emitted.
pub fn accumulate(weights: &[u8], bias: &[u8], input: &[i8], emit: impl FnMut(i32)) {
    #[cfg(arm_dsp)]
    dsp::accumulate(weights, bias, input, emit);
    #[cfg(not(arm_dsp))]
    portable(weights, bias, input, emit);
}

/// The reference kernel, as [`accumulate`]. Four rows at a time share each input load: on
/// Cortex-M4 (QEMU) a 64-64 inference went from 32,946 to 26,744 instructions against one row
/// at a time.
pub fn portable(weights: &[u8], bias: &[u8], input: &[i8], mut emit: impl FnMut(i32)) {
    let n_in = input.len();
    if n_in == 0 {
        biases(bias).for_each(emit);
        return;
    }
    let mut biases = biases(bias);
    let mut blocks = weights.chunks_exact(4 * n_in);
    for block in &mut blocks {
        let mut rows = block.chunks_exact(n_in);
        let (Some(r0), Some(r1), Some(r2), Some(r3)) =
            (rows.next(), rows.next(), rows.next(), rows.next())
        else {
            return;
        };
        let mut acc = [0i32; 4];
        for (a, b) in acc.iter_mut().zip(&mut biases) {
            *a = b;
        }
        for ((((x, w0), w1), w2), w3) in input.iter().zip(r0).zip(r1).zip(r2).zip(r3) {
            let x = i32::from(*x);
            acc[0] = acc[0].wrapping_add(i32::from(*w0 as i8) * x);
            acc[1] = acc[1].wrapping_add(i32::from(*w1 as i8) * x);
            acc[2] = acc[2].wrapping_add(i32::from(*w2 as i8) * x);
            acc[3] = acc[3].wrapping_add(i32::from(*w3 as i8) * x);
        }
        acc.into_iter().for_each(&mut emit);
    }
    for (row, b) in blocks.remainder().chunks_exact(n_in).zip(biases) {
        emit(dot(row, input, b));
    }
}

/// `bias + sum(w_i * x_i)` of one row, wrapping at 32 bits.
///
/// ```
/// assert_eq!(policy_core::kernel::dot(&[2, 0xFF], &[3, 4], 1), 1 + 6 - 4);
/// ```
pub fn dot(row: &[u8], input: &[i8], bias: i32) -> i32 {
    row.iter().zip(input).fold(bias, |acc, (w, x)| {
        acc.wrapping_add(i32::from(*w as i8) * i32::from(*x))
    })
}

/// The little-endian int32s of `bytes` (a trailing partial word is ignored).
fn biases(bytes: &[u8]) -> impl Iterator<Item = i32> + '_ {
    bytes
        .chunks_exact(4)
        .map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]]))
}
