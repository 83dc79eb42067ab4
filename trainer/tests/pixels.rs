//! The stacked-frame replay buffer returns exactly the frames that were stored: every sampled
//! transition's observation and next observation equal the stacks the live episode showed,
//! across episode starts and after the ring has overwritten its oldest frames.

use envs::render::{FRAME_BYTES, Frame};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::HashMap;
use trainer::pixels::{FrameReplay, FrameStack, STACKED_LEN};
use trainer::replay::Batch;

/// A frame no other frame of the test equals: its bytes spell out its number.
fn numbered(n: u32) -> Frame {
    let mut rgb = [0u8; FRAME_BYTES];
    for (i, b) in rgb.iter_mut().enumerate() {
        *b = (n
            .wrapping_mul(2_654_435_761)
            .wrapping_add(i as u32 * 40_503)
            >> 13) as u8;
    }
    rgb[..4].copy_from_slice(&n.to_le_bytes());
    Frame::from_rgb(rgb)
}

struct Seen {
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    reward: f32,
    terminated: bool,
}

#[test]
fn sampled_stacks_are_the_stacks_the_episode_showed() {
    const CAPACITY: usize = 40;
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut replay = FrameReplay::new(CAPACITY, 1);
    let mut live = FrameStack::new();
    // Transition id -> what the live episode showed; ids travel as the action.
    let mut seen: HashMap<u32, Seen> = HashMap::new();
    let (mut frame_no, mut id) = (0u32, 0u32);
    // Episodes of 1 to 9 steps, some terminated: 100 frames or more through a 40-frame ring.
    for episode in 0..20 {
        let first = numbered(frame_no);
        frame_no += 1;
        replay.start_episode(&first);
        live.reset(&first);
        let steps = rng.random_range(1..10);
        for t in 0..steps {
            let obs = live.observation().to_vec();
            let next = numbered(frame_no);
            frame_no += 1;
            let terminated = episode % 3 == 0 && t + 1 == steps;
            let reward = -(id as f64) / 7.0;
            replay.push(&[id as f32], reward, terminated, &next);
            live.push(&next);
            seen.insert(
                id,
                Seen {
                    obs,
                    next_obs: live.observation().to_vec(),
                    reward: reward as f32,
                    terminated,
                },
            );
            id += 1;
        }
        if replay.len() < CAPACITY {
            continue;
        }
        // Sample after every episode once the ring is full, so that every stage of
        // overwriting is sampled.
        let mut batch = Batch::new(32, STACKED_LEN, 1);
        replay.sample(&mut rng, &mut batch);
        for row in 0..batch.size {
            let got = batch.actions[row] as u32;
            let want = &seen[&got];
            let rows = row * STACKED_LEN..(row + 1) * STACKED_LEN;
            assert!(
                batch.obs[rows.clone()] == want.obs[..],
                "transition {got}: obs"
            );
            assert!(
                batch.next_obs[rows] == want.next_obs[..],
                "transition {got}: next obs"
            );
            assert_eq!(batch.rewards[row], want.reward);
            assert_eq!(batch.terminated[row] == 1.0, want.terminated);
            // Only transitions whose whole stack is still in the ring: none older than the
            // ring's length allows.
            assert!(
                got + CAPACITY as u32 > id,
                "transition {got} of {id} was overwritten"
            );
        }
    }
    assert!(frame_no as usize > 2 * CAPACITY, "the ring never wrapped");
}

#[test]
fn a_million_transitions_fit_this_machine() {
    // 24 GiB of RAM; the buffer of a 6-action task must leave most of it to everything else.
    let per_entry = FrameReplay::new(2, 6).bytes_per_entry();
    assert_eq!(per_entry, 64 * 64 * 3 + 6 * 4 + 4 + 2 + 4);
    let million = 1_000_000 * per_entry as u64;
    assert!(million < 13 << 30, "{million} bytes");
}
