//! DrQ's random shift (`trainer::augment`): the range of its draws, one draw per stack moving
//! every frame of it, and the repeated edges.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use trainer::augment::random_shift;

/// The definition, pixel by pixel: `out(y, x, c) = in(clamp(y + dy), clamp(x + dx), c)`.
fn shifted(image: &[f32], [h, w, c]: [usize; 3], dy: i64, dx: i64) -> Vec<f32> {
    let mut out = vec![0.0; image.len()];
    for y in 0..h {
        for x in 0..w {
            let sy = (y as i64 + dy).clamp(0, h as i64 - 1) as usize;
            let sx = (x as i64 + dx).clamp(0, w as i64 - 1) as usize;
            for ch in 0..c {
                out[(y * w + x) * c + ch] = image[(sy * w + sx) * c + ch];
            }
        }
    }
    out
}

#[test]
fn every_stack_moves_by_its_own_draw_with_every_frame_together() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for (shape, pad, batch) in [([64, 64, 9], 4, 6), ([5, 7, 2], 3, 9), ([3, 3, 1], 5, 4)] {
        let len = shape.iter().product::<usize>();
        let images: Vec<f32> = (0..batch * len)
            .map(|_| rng.random_range(0.0..1.0))
            .collect();
        let mut out = vec![f32::NAN; images.len()];
        let shifts = random_shift(&images, &mut out, shape, pad, &mut rng);
        assert_eq!(shifts.len(), batch);
        for (b, &(dy, dx)) in shifts.iter().enumerate() {
            let want = shifted(&images[b * len..][..len], shape, dy, dx);
            assert_eq!(
                &out[b * len..][..len],
                &want[..],
                "{shape:?} stack {b} by ({dy}, {dx})"
            );
        }
    }
}

#[test]
fn draws_cover_every_shift_within_the_pad_and_no_other() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let shape = [4, 4, 1];
    let images = vec![0.5f32; 2000 * 16];
    let mut out = vec![0.0; images.len()];
    let shifts = random_shift(&images, &mut out, shape, 4, &mut rng);
    for axis in [0, 1] {
        let mut seen = [0usize; 9];
        for s in &shifts {
            let v = if axis == 0 { s.0 } else { s.1 };
            assert!((-4..=4).contains(&v), "shift {v} outside +-4");
            seen[(v + 4) as usize] += 1;
        }
        // 2000 draws over 9 values: each about 222; none missing or far off uniform.
        assert!(seen.iter().all(|&n| (150..300).contains(&n)), "{seen:?}");
    }
    // Rows and columns are drawn apart: not always equal.
    assert!(shifts.iter().any(|(dy, dx)| dy != dx));
}

#[test]
fn uncovered_pixels_repeat_the_edge() {
    // A 1x6 ramp moved 3 to the left (dx = +3 reads 3 columns further right): the last three
    // columns repeat the last value, not zeros.
    let image = [0.0f32, 1.0, 2.0, 3.0, 4.0, 5.0];
    assert_eq!(
        shifted(&image, [1, 6, 1], 0, 3),
        [3.0, 4.0, 5.0, 5.0, 5.0, 5.0]
    );
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut out = [0.0f32; 6];
    // Draw until each extreme comes up (1 in 7 a draw; 200 draws miss one with odds 1e-13).
    let mut found = [false; 2];
    for _ in 0..200 {
        match random_shift(&image, &mut out, [1, 6, 1], 3, &mut rng)[0].1 {
            3 => {
                assert_eq!(out, [3.0, 4.0, 5.0, 5.0, 5.0, 5.0]);
                found[0] = true;
            }
            -3 => {
                assert_eq!(out, [0.0, 0.0, 0.0, 0.0, 1.0, 2.0]);
                found[1] = true;
            }
            _ => {}
        }
    }
    assert_eq!(found, [true, true]);
}
