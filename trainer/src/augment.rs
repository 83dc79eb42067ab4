//! DrQ's image augmentation: random shifts (Kostrikov, Yarats and Fergus 2020; DrQ-v2,
//! Yarats et al. 2021, `RandomShiftsAug` in drqv2.py). Each stack of a minibatch moves by a
//! whole number of pixels, drawn once per stack in `[-pad, pad]` along each axis, and the
//! pixels it uncovers repeat the edge (replicate padding of `pad`, then a crop of the original
//! size). Every frame of a stack moves together, so the motion between them is kept.
//!
//! ```
//! use trainer::augment::random_shift;
//! use rand::SeedableRng;
//! // One 4x4 image of one channel: 0..16 row by row.
//! let image: Vec<f32> = (0..16).map(|v| v as f32).collect();
//! let mut out = vec![0.0; 16];
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
//! let shifts = random_shift(&image, &mut out, [4, 4, 1], 1, &mut rng);
//! let (dy, dx) = shifts[0];
//! // Each output pixel is the input pixel `(y + dy, x + dx)`, clamped to the image.
//! let at = |y: i64, x: i64| image[(y.clamp(0, 3) * 4 + x.clamp(0, 3)) as usize];
//! assert_eq!(out[0], at(dy, dx));
//! assert_eq!(out[15], at(3 + dy, 3 + dx));
//! ```

use crate::replay::Batch;
use rand::Rng;

/// Shifts each image of `images` (channels-last, `shape` = height, width, channels) by its
/// own draw of `(dy, dx)` in `[-pad, pad]^2` into `out`, edges repeated; returns the draws, one
/// per image, in order (rows first, then columns from the same generator).
pub fn random_shift(
    images: &[f32],
    out: &mut [f32],
    shape: [usize; 3],
    pad: usize,
    rng: &mut impl Rng,
) -> Vec<(i64, i64)> {
    let [h, w, c] = shape;
    let len = h * w * c;
    let pad = pad as i64;
    images
        .chunks_exact(len)
        .zip(out.chunks_exact_mut(len))
        .map(|(src, dst)| {
            let dy = rng.random_range(-pad..=pad);
            let dx = rng.random_range(-pad..=pad);
            shift_one(src, dst, [h, w, c], dy, dx);
            (dy, dx)
        })
        .collect()
}

/// A minibatch of images shifted into `out`: its observations, then its next observations,
/// each stack by its own draw ([`random_shift`]), and the rest copied.
pub fn shift_batch(
    batch: &Batch,
    out: &mut Batch,
    shape: [usize; 3],
    pad: usize,
    rng: &mut impl Rng,
) {
    random_shift(&batch.obs, &mut out.obs, shape, pad, rng);
    random_shift(&batch.next_obs, &mut out.next_obs, shape, pad, rng);
    out.copy_transitions_from(batch);
}

/// `dst(y, x) = src(clamp(y + dy), clamp(x + dx))`, each pixel's `c` values together.
fn shift_one(src: &[f32], dst: &mut [f32], [h, w, c]: [usize; 3], dy: i64, dx: i64) {
    let clamp = |v: i64, n: usize| v.clamp(0, n as i64 - 1) as usize;
    // The columns that read inside the image form one contiguous run of the source row.
    let first = (-dx).clamp(0, w as i64) as usize;
    let last = (w as i64 - dx).clamp(0, w as i64) as usize;
    for (y, row) in dst.chunks_exact_mut(w * c).enumerate() {
        let from = &src[clamp(y as i64 + dy, h) * w * c..][..w * c];
        if first < last {
            let sx = (first as i64 + dx) as usize;
            row[first * c..last * c].copy_from_slice(&from[sx * c..(sx + last - first) * c]);
        }
        for x in (0..first).chain(last..w) {
            let sx = clamp(x as i64 + dx, w);
            row[x * c..(x + 1) * c].copy_from_slice(&from[sx * c..(sx + 1) * c]);
        }
    }
}
