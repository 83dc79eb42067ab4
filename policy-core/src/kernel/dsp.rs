//! The kernel for cores with the Arm DSP extension. Per group of four inputs and block of four
//! rows: one LDRD of the four int16 activations, two LDRDs of the four rows' weight words, and
//! per row SXTB16 (bytes 0 and 2 sign-extended into halfwords), SMLAD (two products into the
//! accumulator), SXTB16 rotated by 8 (bytes 1 and 3) and SMLAD: 19 instructions per 16 MACs,
//! and the loop's compare and branch once per two groups. CMSIS-NN's
//! `arm_nn_vec_mat_mult_t_s8` takes 13 per 8 (two rows, int8 activations, unaligned loads);
//! the packed layout (`crate::layout`) and int16 activations are what save the rest. The loop
//! over blocks is in the same assembly, its four counters on the stack (about 20 instructions
//! a block; in Rust, with the registers the inner loop leaves, it took 40).
//!
//! LDRD faults on an address that is not a multiple of four, so the loop runs only on
//! aligned weights and activations (a policy file at an aligned address has them: its weight
//! section starts on a multiple of four); anything else goes the portable way.
//!
//! The requantisation at the export's shift of 32 with the floor at -128 is SMMLAR (the
//! rounded high word of `acc * m` plus the zero point, exactly `quant::requantize`'s sum) and
//! SSAT: seven instructions an output with the loads, the store and the loop.

use core::arch::asm;

use super::{BLOCK, BLOCK_GROUP_BYTES, GROUP, portable};

/// LDRD's alignment on every M-profile core (an unaligned one faults): a word.
const LDRD_ALIGN: usize = 4;

/// One group's 16 MACs: four activations, two rows' words, two rows' SXTB16s and SMLADs, then
/// the other two rows'.
macro_rules! group {
    () => {
        concat!(
            "ldrd {x01}, {x23}, [{px}], #8\n",
            "ldrd {wa}, {wb}, [{pw}], #8\n",
            "sxtb16 {t}, {wa}\n",
            "smlad {a0}, {t}, {x01}, {a0}\n",
            "sxtb16 {wa}, {wa}, ror #8\n",
            "smlad {a0}, {wa}, {x23}, {a0}\n",
            "sxtb16 {t}, {wb}\n",
            "smlad {a1}, {t}, {x01}, {a1}\n",
            "sxtb16 {wb}, {wb}, ror #8\n",
            "smlad {a1}, {wb}, {x23}, {a1}\n",
            "ldrd {wa}, {wb}, [{pw}], #8\n",
            "sxtb16 {t}, {wa}\n",
            "smlad {a2}, {t}, {x01}, {a2}\n",
            "sxtb16 {wa}, {wa}, ror #8\n",
            "smlad {a2}, {wa}, {x23}, {a2}\n",
            "sxtb16 {t}, {wb}\n",
            "smlad {a3}, {t}, {x01}, {a3}\n",
            "sxtb16 {wb}, {wb}, ror #8\n",
            "smlad {a3}, {wb}, {x23}, {a3}\n",
        )
    };
}

/// Every block's accumulators into `acc`: the biases plus `sum(w_i * x_i)` over `groups`
/// groups, for `blocks` blocks.
///
/// # Safety
/// `groups >= 1` and `blocks >= 1`; `x` is 4-byte aligned and readable for `8 * groups`
/// bytes; `w` is 4-byte aligned and readable for `16 * groups * blocks` bytes; `bias` is
/// readable for `16 * blocks` bytes; `acc` is 4-byte aligned and writable for `16 * blocks`
/// bytes.
unsafe fn layer(
    x: *const i16,
    w: *const u8,
    bias: *const u8,
    acc: *mut i32,
    groups: usize,
    blocks: usize,
) {
    // Contract: reads `8 * groups` bytes from `x` per block, `16 * groups * blocks` bytes
    // from `w` and `16 * blocks` from `bias`, front to back (LDRD on `x` and `w`, aligned by
    // the caller; LDR on `bias`, which may be unaligned); writes `16 * blocks` bytes to `acc`
    // (STRD) and 24 bytes below the stack pointer, which it restores: the outer loop's four
    // values live there, the inner loop needing every register. The inner loop is unrolled
    // twice; an odd count enters at the second copy. SMLAD may set the sticky Q flag (nothing
    // reads it); the condition flags are clobbered (no `preserves_flags`).
    unsafe {
        asm!(
            // [sp]: blocks left, [sp, 4]: acc, [sp, 8]: bias, [sp, 12]: x, [sp, 16]: 8 * groups.
            "str {x23}, [sp, #-24]!",
            "str {x01}, [sp, #4]",
            "str {end}, [sp, #8]",
            "str {px}, [sp, #12]",
            "lsl {t}, {t}, #3",
            "str {t}, [sp, #16]",
            "4:",
            "ldr {end}, [sp, #8]",
            "ldr {a0}, [{end}], #4",
            "ldr {a1}, [{end}], #4",
            "ldr {a2}, [{end}], #4",
            "ldr {a3}, [{end}], #4",
            "str {end}, [sp, #8]",
            "ldr {px}, [sp, #12]",
            "ldr {t}, [sp, #16]",
            "add {end}, {px}, {t}",
            "tst {t}, #8",
            "bne 3f",
            "2:",
            group!(),
            "3:",
            group!(),
            "cmp {px}, {end}",
            "bne 2b",
            "ldr {t}, [sp, #4]",
            "strd {a0}, {a1}, [{t}], #8",
            "strd {a2}, {a3}, [{t}], #8",
            "str {t}, [sp, #4]",
            "ldr {t}, [sp]",
            "subs {t}, {t}, #1",
            "str {t}, [sp]",
            "bne 4b",
            "add sp, sp, #24",
            px = inout(reg) x => _,
            pw = inout(reg) w => _,
            t = inout(reg) groups => _,
            end = inout(reg) bias => _,
            x01 = inout(reg) acc => _,
            x23 = inout(reg) blocks => _,
            wa = out(reg) _,
            wb = out(reg) _,
            a0 = out(reg) _,
            a1 = out(reg) _,
            a2 = out(reg) _,
            a3 = out(reg) _,
        );
    }
}

/// One row's `bias + sum(w_i * x_i)` over `groups` groups, its words 16 bytes apart (the
/// first row of a block).
///
/// # Safety
/// `groups >= 1`; `x` is 4-byte aligned and readable for `8 * groups` bytes; `w` is readable
/// for `16 * groups - 12` bytes.
unsafe fn row(x: *const i16, w: *const u8, groups: usize, bias: i32) -> i32 {
    let mut a = bias;
    // Contract: reads `8 * groups` bytes from `x` (LDRD, aligned by the caller) and one word
    // every 16 bytes from `w` (LDR, which may be unaligned); writes only its operand
    // registers. SMLAD may set the sticky Q flag (nothing reads it); the condition flags
    // are clobbered.
    unsafe {
        asm!(
            "2:",
            "ldrd {x01}, {x23}, [{px}], #8",
            "ldr {w}, [{pw}], #16",
            "sxtb16 {t}, {w}",
            "smlad {a}, {t}, {x01}, {a}",
            "sxtb16 {w}, {w}, ror #8",
            "smlad {a}, {w}, {x23}, {a}",
            "subs {n}, {n}, #1",
            "bne 2b",
            px = inout(reg) x => _,
            pw = inout(reg) w => _,
            n = inout(reg) groups => _,
            x01 = out(reg) _,
            x23 = out(reg) _,
            w = out(reg) _,
            t = out(reg) _,
            a = inout(reg) a,
            options(readonly, nostack),
        );
    }
    a
}

/// As [`super::accumulate`]: whole blocks in [`layer`], a last block of one row in [`row`]
/// (an action of one dimension: a quarter of the block's work), anything else portably.
pub fn accumulate(weights: &[u8], bias: &[u8], input: &[i16], acc: &mut [i32]) {
    let groups = input.len() / GROUP;
    let aligned = (weights.as_ptr() as usize).is_multiple_of(LDRD_ALIGN)
        && (input.as_ptr() as usize).is_multiple_of(LDRD_ALIGN);
    if groups == 0 || !aligned {
        return portable(weights, bias, input, acc);
    }
    let block_bytes = BLOCK_GROUP_BYTES * groups;
    let blocks = (weights.len() / block_bytes)
        .min(bias.len() / (4 * BLOCK))
        .min(acc.len() / BLOCK);
    if blocks > 0 {
        // SAFETY: `groups` and `blocks` are at least 1; `input` holds `4 * groups` int16s
        // and `weights` `16 * groups * blocks` bytes, both aligned; `bias` holds
        // `16 * blocks` bytes and `acc` (aligned, as every `i32` is) `4 * blocks`
        // accumulators.
        unsafe {
            layer(
                input.as_ptr(),
                weights.as_ptr(),
                bias.as_ptr(),
                acc.as_mut_ptr(),
                groups,
                blocks,
            )
        };
    }
    let (w, b) = (
        weights.get(blocks * block_bytes..).unwrap_or(&[]),
        bias.get(blocks * 4 * BLOCK..).unwrap_or(&[]),
    );
    let rest = acc.get_mut(blocks * BLOCK..).unwrap_or(&mut []);
    match (rest, b) {
        ([a], [b0, b1, b2, b3, ..]) if w.len() >= block_bytes - 12 => {
            // SAFETY: `groups >= 1`; `input` is aligned with `4 * groups` int16s; `w` holds
            // at least `16 * groups - 12` bytes.
            *a = unsafe {
                row(
                    input.as_ptr(),
                    w.as_ptr(),
                    groups,
                    i32::from_le_bytes([*b0, *b1, *b2, *b3]),
                )
            };
        }
        (rest, b) => portable(w, b, input, rest),
    }
}

/// `quant::requantize` at shift 32 with the floor at -128, for every output while `acc`,
/// `multiplier` (little-endian int32s) and `out` last.
pub fn requantize_fast(acc: &[i32], multiplier: &[u8], zero_point: i8, out: &mut [i16]) {
    let n = acc.len().min(multiplier.len() / 4).min(out.len());
    if n == 0 {
        return;
    }
    // Contract: reads `4 * n` bytes from `acc` and from `multiplier` (LDR, which may be
    // unaligned), writes `2 * n` bytes to `out` (STRH; `out` is an `i16` slice, so aligned),
    // front to back; SMMLAR gives `(zp * 2^32 + acc * m + 2^31) >> 32` and SSAT clamps it to
    // [-128, 127]. Unrolled twice; an odd count enters at the second copy. SSAT may set the
    // sticky Q flag (nothing reads it); the condition flags are clobbered.
    // SAFETY: `n` is at least 1 and within all three slices.
    unsafe {
        asm!(
            "tst {n}, #1",
            "bne 3f",
            "2:",
            "ldr {a}, [{pa}], #4",
            "ldr {m}, [{pm}], #4",
            "smmlar {a}, {a}, {m}, {zp}",
            "ssat {a}, #8, {a}",
            "strh {a}, [{po}], #2",
            "sub {n}, {n}, #1",
            "3:",
            "ldr {a}, [{pa}], #4",
            "ldr {m}, [{pm}], #4",
            "smmlar {a}, {a}, {m}, {zp}",
            "ssat {a}, #8, {a}",
            "strh {a}, [{po}], #2",
            "subs {n}, {n}, #1",
            "bne 2b",
            pa = inout(reg) acc.as_ptr() => _,
            pm = inout(reg) multiplier.as_ptr() => _,
            po = inout(reg) out.as_mut_ptr() => _,
            n = inout(reg) n => _,
            zp = in(reg) i32::from(zero_point),
            a = out(reg) _,
            m = out(reg) _,
            options(nostack),
        );
    }
}
