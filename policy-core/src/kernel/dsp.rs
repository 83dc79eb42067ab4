//! The kernel for cores with the Arm DSP extension: SXTB16 sign-extends bytes 0 and 2 (or,
//! rotated by 8, bytes 1 and 3) of a word into two halfwords, and SMLAD multiplies two pairs
//! of halfwords and adds both products to an accumulator: four int8 MACs from one weight
//! load, two extensions and two SMLADs. CMSIS-NN's `arm_nn_vec_mat_mult_t_s8` takes two rows
//! at a time; here four rows share each input word's load and extension, 26 instructions per
//! 16 MACs in the loop. Rows past the last block of four, and layers the loop cannot take,
//! go through the portable code.
//!
//! Inputs whose length is not a multiple of four are copied, zero-padded, into a word-sized
//! buffer, and each row's last word is read whole: its bytes past the row are the next row's
//! weights, multiplied by the zero padding, so they add nothing.

use core::arch::asm;

use super::{biases, dot, portable};

/// The longest padded input the kernel copies: observations are short, hidden widths are
/// multiples of four; a longer ragged input goes the portable way.
const MAX_PADDED: usize = 64;

/// Adds four rows' `sum(w_i * x_i)` over `words` words to `acc`.
///
/// # Safety
/// `words >= 1`; `x` is readable for `4 * words` bytes; `row0` for `3 * stride + 4 * words`
/// bytes (rows 1 to 3 start `stride`, `2 * stride` and `3 * stride` bytes after row 0).
#[inline(always)]
unsafe fn four_rows(
    x: *const u8,
    row0: *const u8,
    stride: usize,
    words: usize,
    acc: &mut [i32; 4],
) {
    let [mut a0, mut a1, mut a2, mut a3] = *acc;
    // SAFETY: by the caller's contract, every load below is in bounds.
    let end = unsafe { x.add(4 * words) };
    let row3 = row0.wrapping_add(3 * stride);
    // Contract: reads `4 * words` bytes from `x` and from each of the four rows, one word at
    // a time (unaligned LDR, which these cores allow on normal memory), writes nothing but
    // the operand registers and eight bytes below the stack pointer, which it restores (the
    // loop's end address lives there: the loop needs every other register). Per word: the
    // input's bytes (0, 2) and (1, 3) sign-extended once, then for each row the same for its
    // weights and two SMLADs. SMLAD may set the sticky Q flag; nothing reads it, and the
    // condition flags are clobbered by the loop's compare, so flags are not preserved.
    unsafe {
        asm!(
            "str {t}, [sp, #-8]!",
            "2:",
            "ldr {x}, [{px}], #4",
            "sxtb16 {xo}, {x}, ror #8",
            "sxtb16 {x}, {x}",
            "ldr {w}, [{p0}, {s}]",
            "sxtb16 {t}, {w}",
            "smlad {a1}, {t}, {x}, {a1}",
            "sxtb16 {w}, {w}, ror #8",
            "smlad {a1}, {w}, {xo}, {a1}",
            "ldr {w}, [{p0}, {s}, lsl #1]",
            "sxtb16 {t}, {w}",
            "smlad {a2}, {t}, {x}, {a2}",
            "sxtb16 {w}, {w}, ror #8",
            "smlad {a2}, {w}, {xo}, {a2}",
            "ldr {w}, [{p3}], #4",
            "sxtb16 {t}, {w}",
            "smlad {a3}, {t}, {x}, {a3}",
            "sxtb16 {w}, {w}, ror #8",
            "smlad {a3}, {w}, {xo}, {a3}",
            "ldr {w}, [{p0}], #4",
            "sxtb16 {t}, {w}",
            "smlad {a0}, {t}, {x}, {a0}",
            "sxtb16 {w}, {w}, ror #8",
            "smlad {a0}, {w}, {xo}, {a0}",
            "ldr {t}, [sp]",
            "cmp {px}, {t}",
            "bne 2b",
            "add sp, sp, #8",
            px = inout(reg) x => _,
            p0 = inout(reg) row0 => _,
            p3 = inout(reg) row3 => _,
            s = in(reg) stride,
            t = inout(reg) end => _,
            x = out(reg) _,
            xo = out(reg) _,
            w = out(reg) _,
            a0 = inout(reg) a0,
            a1 = inout(reg) a1,
            a2 = inout(reg) a2,
            a3 = inout(reg) a3,
            options(readonly),
        );
    }
    *acc = [a0, a1, a2, a3];
}

/// As [`super::portable`].
pub fn accumulate(weights: &[u8], bias: &[u8], input: &[i8], mut emit: impl FnMut(i32)) {
    let n_in = input.len();
    let words = n_in.div_ceil(4);
    if n_in == 0 || (!n_in.is_multiple_of(4) && n_in > MAX_PADDED) {
        return portable(weights, bias, input, emit);
    }
    // A whole number of words is read in place; a ragged input is copied, zero-padded.
    let mut padded = [0u8; MAX_PADDED];
    let x: *const u8 = if n_in.is_multiple_of(4) {
        input.as_ptr().cast()
    } else {
        for (p, x) in padded.iter_mut().zip(input) {
            *p = *x as u8;
        }
        padded.as_ptr()
    };
    let mut biases = biases(bias);
    let rows = (weights.len() / n_in).min(bias.len() / 4);
    let mut row = 0;
    while row + 4 <= rows {
        // The block's last word may run past its fourth row into the next one; without a
        // next row, the block goes the portable way.
        let start = row * n_in;
        let Some(block) = weights.get(start..start + 3 * n_in + 4 * words) else {
            break;
        };
        let mut acc = [0i32; 4];
        for (a, b) in acc.iter_mut().zip(&mut biases) {
            *a = b;
        }
        // SAFETY: `block` holds `3 * n_in + 4 * words` bytes from row 0; `x` points at
        // `4 * words` bytes (the input itself when `n_in = 4 * words`, else `padded`), with
        // `words >= 1`.
        unsafe { four_rows(x, block.as_ptr(), n_in, words, &mut acc) };
        acc.into_iter().for_each(&mut emit);
        row += 4;
    }
    let rest = weights.get(row * n_in..rows * n_in).unwrap_or(&[]);
    for (r, b) in rest.chunks_exact(n_in).zip(biases) {
        emit(dot(r, input, b));
    }
}
