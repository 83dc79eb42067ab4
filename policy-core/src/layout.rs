//! Where a layer's int8 weights sit in a policy file: the layout the DSP kernel reads with
//! one LDRD per two rows' four weights, and the portable kernel reads the same way.
//!
//! Rows go in blocks of [`BLOCK`] (four) and inputs in groups of [`GROUP`] (four), both
//! zero-padded ([`padded`]). For each block, and in it for each group, the block's four rows
//! each give one word of that group's four weights, so a block's weights are contiguous and
//! read front to back. Inside a word the weights of inputs `(0, 1, 2, 3)` sit in bytes
//! `(0, 2, 1, 3)`: SXTB16 sign-extends bytes 0 and 2 (and, rotated by 8, bytes 1 and 3) into
//! the halfword pairs that meet the activations `(x0, x1)` and `(x2, x3)`, which are int16 in
//! their natural order.
//!
//! ```
//! use policy_core::layout::{offset, pack, weights_len};
//! // Two rows of three inputs: (1, 2, 3) and (4, 5, 6).
//! let rows = [1i8, 2, 3, 4, 5, 6];
//! let mut packed = [0u8; weights_len(3, 2)];
//! assert_eq!(packed.len(), 16); // one block of four rows, one group of four inputs
//! pack(&rows, 3, &mut packed).unwrap();
//! assert_eq!(packed[..8], [1, 3, 2, 0, 4, 6, 5, 0]); // row 0's word, then row 1's
//! assert_eq!(packed[8..], [0; 8]); // the padding rows
//! assert_eq!(packed[offset(1, 2, 3)], 6);
//! ```

use crate::format::EncodeError;

/// Rows the kernel computes together.
pub const BLOCK: usize = 4;
/// Inputs in one weight word.
pub const GROUP: usize = 4;
/// Byte of a word that holds input `i` of its group.
const BYTE_OF_INPUT: [usize; GROUP] = [0, 2, 1, 3];

/// `n` rounded up to a whole number of groups (equally, of blocks): a padded width.
///
/// ```
/// assert_eq!(policy_core::layout::padded(3), 4);
/// assert_eq!(policy_core::layout::padded(64), 64);
/// ```
pub const fn padded(n: usize) -> usize {
    n.div_ceil(GROUP) * GROUP
}

/// Bytes of the packed weights of a layer of `inputs` x `outputs`.
///
/// ```
/// assert_eq!(policy_core::layout::weights_len(3, 64), 4 * 64);
/// ```
pub const fn weights_len(inputs: usize, outputs: usize) -> usize {
    padded(inputs) * padded(outputs)
}

/// The byte of the packed weights that holds row `row`'s weight of input `input`, in a
/// layer of `inputs` inputs.
///
/// ```
/// use policy_core::layout::offset;
/// assert_eq!(offset(0, 1, 64), 2);
/// assert_eq!(offset(1, 0, 64), 4); // the next row's word of the same group
/// assert_eq!(offset(4, 0, 64), 64 * 4); // the second block starts after the first
/// ```
pub const fn offset(row: usize, input: usize, inputs: usize) -> usize {
    let groups = padded(inputs) / GROUP;
    let word = (row / BLOCK * groups + input / GROUP) * BLOCK + row % BLOCK;
    word * 4 + BYTE_OF_INPUT[input % GROUP]
}

/// Writes row-major int8 weights (`weights.len() / inputs` rows of `inputs`) into `out`, the
/// packed layout, zeroing the padding. `out` must be [`weights_len`] long.
///
/// ```
/// use policy_core::format::EncodeError;
/// let mut short = [0u8; 8];
/// assert_eq!(policy_core::layout::pack(&[1, 2], 2, &mut short), Err(EncodeError::Layout));
/// ```
pub fn pack(weights: &[i8], inputs: usize, out: &mut [u8]) -> Result<(), EncodeError> {
    let rows = weights.len().checked_div(inputs).unwrap_or(0);
    if inputs == 0 || rows * inputs != weights.len() || out.len() != weights_len(inputs, rows) {
        return Err(EncodeError::Layout);
    }
    out.fill(0);
    for (row, r) in weights.chunks_exact(inputs).enumerate() {
        for (input, w) in r.iter().enumerate() {
            if let Some(b) = out.get_mut(offset(row, input, inputs)) {
                *b = *w as u8;
            }
        }
    }
    Ok(())
}

/// Whether every padding byte of packed weights (rows past `outputs`, inputs past `inputs`)
/// is zero, as the kernels need: a hidden layer's padded outputs are not zero, and only zero
/// weights make them add nothing.
///
/// ```
/// use policy_core::layout::{pack, padding_is_zero};
/// let mut packed = [0u8; 16];
/// pack(&[1, 2, 3], 3, &mut packed).unwrap();
/// assert!(padding_is_zero(&packed, 3, 1));
/// packed[3] = 1; // input 3 of row 0: padding
/// assert!(!padding_is_zero(&packed, 3, 1));
/// ```
pub fn padding_is_zero(weights: &[u8], inputs: usize, outputs: usize) -> bool {
    let groups = padded(inputs) / GROUP;
    if groups == 0 {
        return weights.is_empty();
    }
    // Inputs of the last group that are real (0: all four are).
    let ragged = inputs % GROUP;
    weights
        .chunks(groups * BLOCK * 4)
        .enumerate()
        .all(|(block, b)| {
            b.chunks(BLOCK * 4).enumerate().all(|(group, g)| {
                g.chunks(4).enumerate().all(|(r, word)| {
                    let real_row = block * BLOCK + r < outputs;
                    if real_row && (group + 1 < groups || ragged == 0) {
                        return true;
                    }
                    // The byte order is its own inverse: byte b holds input BYTE_OF_INPUT[b].
                    word.iter()
                        .zip(BYTE_OF_INPUT)
                        .all(|(w, input)| *w == 0 || (real_row && input < ragged))
                })
            })
        })
}
