//! The stacked-frame replay buffer returns exactly the frames that were stored: every sampled
//! transition's observation and next observation equal the stacks the live episode showed,
//! across episode starts and after the ring has overwritten its oldest frames; and a pixel
//! environment step is three plant steps and the frame after them.

use envs::render::{FRAME_BYTES, Frame};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::HashMap;
use trainer::pixels::{FrameReplay, FrameStack, PixelTask, STACKED_LEN};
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
    let per_entry = FrameReplay::bytes_per_entry(6);
    assert_eq!(per_entry, 64 * 64 * 3 + 6 * 4 + 4 + 2 + 4);
    let million = 1_000_000 * per_entry as u64;
    assert!(million < 13 << 30, "{million} bytes");
    // And the trainer takes such a buffer (it refuses the same count of whole transitions).
    let mut cfg = trainer::config::Config::preset(trainer::config::Preset::Pixels);
    cfg.buffer_size = 1_000_000;
    cfg.env = "pixels:reacher".parse().unwrap();
    for (entries, fits) in [(1_000_000, true), (2_000_000, false)] {
        cfg.buffer_size = entries;
        assert_eq!(cfg.validate().is_ok(), fits, "{entries}");
    }
}

/// The plant's own frame, scaled as an observation's channels are.
fn rendered(env: &envs::AnyEnv) -> Vec<f32> {
    use envs::render::Render;
    let mut frame = Frame::new();
    env.render(&mut frame);
    frame.rgb().iter().map(|b| *b as f32 / 255.0).collect()
}

/// The frame at position `k` (0 oldest) of a stacked observation.
fn frame_in(obs: &[f32], k: usize) -> Vec<f32> {
    obs.chunks_exact(9)
        .flat_map(|px| px[3 * k..3 * k + 3].to_vec())
        .collect()
}

#[test]
fn a_pixel_step_is_three_plant_steps_and_the_frame_after_them() {
    use envs::Env;
    use trainer::environment::TrainEnv;
    use trainer::pixels::PixelEnv;
    let mut pixels = PixelEnv::new(PixelTask::paper(envs::EnvId::CartpoleSwingup));
    let mut plant = envs::EnvId::CartpoleSwingup.make_with(envs::math::Math::Host);
    let (mut obs, mut state_obs) = (vec![0.0; STACKED_LEN], [0.0; 5]);
    pixels.reset(Some(4), &mut obs).unwrap();
    Env::reset(&mut plant, Some(4), &mut state_obs).unwrap();
    let reset = rendered(&plant);
    for k in 0..3 {
        assert_eq!(frame_in(&obs, k), reset, "every slot holds the reset frame");
    }
    let mut frames = vec![reset.clone(), reset.clone(), reset];
    for (t, a) in [0.7f32, -1.0, 0.2, 1.0].into_iter().enumerate() {
        let step = pixels.step(&[a], &mut obs).unwrap();
        let mut reward = 0.0;
        for _ in 0..3 {
            reward += Env::step(&mut plant, &[a], &mut state_obs).unwrap().reward;
        }
        assert_eq!(step.reward, reward, "step {t}");
        frames.remove(0);
        frames.push(rendered(&plant));
        for (k, frame) in frames.iter().enumerate() {
            assert!(frame_in(&obs, k) == *frame, "step {t} slot {k}");
        }
    }
    assert_ne!(frames[0], frames[2], "the cart moved");
}

#[test]
fn pixel_episodes_end_on_the_plants_time_limit_and_resume_from_snapshots() {
    use trainer::environment::TrainEnv;
    use trainer::pixels::PixelEnv;
    let mut env = PixelEnv::new(PixelTask::paper(envs::EnvId::Pendulum));
    let mut obs = vec![0.0; STACKED_LEN];
    env.reset(Some(1), &mut obs).unwrap();
    let mut resumed = None;
    let mut steps = 0;
    loop {
        steps += 1;
        let step = env.step(&[0.3], &mut obs).unwrap();
        if steps == 10 {
            let task = PixelTask::paper(envs::EnvId::Pendulum);
            resumed = Some((
                PixelEnv::restore(task, &env.snapshot()).unwrap(),
                obs.clone(),
            ));
        }
        if step.truncated {
            assert!(!step.terminated);
            break;
        }
        assert!(steps < 100, "no end");
    }
    // 200 plant steps: 66 steps of 3, then one of 2.
    assert_eq!(steps, 67);
    assert_eq!(env.spec().max_episode_steps, 67);
    let (mut again, mut other) = resumed.unwrap();
    for _ in 10..67 {
        again.step(&[0.3], &mut other).unwrap();
    }
    assert!(other == obs, "the restored environment went elsewhere");
}

#[test]
fn a_task_holds_each_action_for_its_repeat_until_the_time_limit() {
    use envs::Env;
    use trainer::environment::EnvName;
    for repeat in [1u8, 2, 8] {
        let name: EnvName = format!("pixels:cartpole-swingup@{repeat}").parse().unwrap();
        assert_eq!(
            name.to_string(),
            format!("pixels:cartpole-swingup@{repeat}")
        );
        let mut pixels = name.make().unwrap();
        let mut plant = envs::EnvId::CartpoleSwingup.make_with(envs::math::Math::Host);
        let (mut obs, mut state_obs) = (vec![0.0; STACKED_LEN], [0.0; 5]);
        pixels.reset(Some(2), &mut obs).unwrap();
        Env::reset(&mut plant, Some(2), &mut state_obs).unwrap();
        let limit = envs::EnvId::CartpoleSwingup.spec().max_episode_steps;
        let (mut steps, mut plant_steps) = (0, 0);
        loop {
            let a = [if steps % 2 == 0 { 0.8f32 } else { -0.8 }];
            let step = pixels.step(&a, &mut obs).unwrap();
            steps += 1;
            let mut reward = 0.0;
            for _ in 0..repeat {
                let s = Env::step(&mut plant, &a, &mut state_obs).unwrap();
                reward += s.reward;
                plant_steps += 1;
                if s.done() {
                    break;
                }
            }
            assert_eq!(step.reward, reward, "repeat {repeat} step {steps}");
            if step.truncated {
                break;
            }
        }
        assert_eq!(plant_steps, limit, "repeat {repeat}");
        assert_eq!(steps, limit.div_ceil(u32::from(repeat)));
        assert_eq!(pixels.spec().max_episode_steps, steps);
        let restored = name.restore(&pixels.snapshot()).unwrap();
        assert_eq!(restored.spec().dt, pixels.spec().dt);
        let pendulum: EnvName = "pixels:pendulum".parse().unwrap();
        let err = pendulum
            .restore(&pixels.snapshot())
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains("pixels:cartpole-swingup"), "{err}");
    }
    for bad in [
        "pixels:pendulum@0",
        "pixels:pendulum@9",
        "pixels:pendulum@",
        "pixels:x@2",
    ] {
        assert!(bad.parse::<EnvName>().is_err(), "{bad}");
    }
}

#[test]
fn every_plant_has_its_own_pixel_spec() {
    use trainer::environment::TrainEnv;
    for id in envs::EnvId::ALL {
        let spec = trainer::pixels::PixelEnv::new(PixelTask::paper(id)).spec();
        assert_eq!(spec.name, format!("pixels:{}", id.name()));
        assert_eq!(spec.act_dim, id.spec().act_dim);
        assert_eq!(
            spec.max_episode_steps,
            id.spec().max_episode_steps.div_ceil(3)
        );
    }
}

/// One step of the test's episodes, as the live episode showed it.
struct Step {
    episode: u32,
    reward: f32,
    terminated: bool,
    next_obs: Vec<f32>,
}

#[test]
fn n_step_targets_stop_at_episode_ends_and_time_limits() {
    const N: usize = 3;
    const GAMMA: f32 = 0.9;
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let mut replay = FrameReplay::new(400, 1);
    let mut live = FrameStack::new();
    let mut steps: Vec<Step> = Vec::new();
    let mut frame_no = 0u32;
    // Episodes of 1 to 6 steps: every third terminates, the others hit their time limit.
    for episode in 0..30u32 {
        let first = numbered(frame_no);
        frame_no += 1;
        replay.start_episode(&first);
        live.reset(&first);
        let length = rng.random_range(1..7);
        for t in 0..length {
            let next = numbered(frame_no);
            frame_no += 1;
            let terminated = episode % 3 == 0 && t + 1 == length;
            let id = steps.len();
            let reward = 1.0 + id as f64 / 8.0;
            replay.push(&[id as f32], reward, terminated, &next);
            live.push(&next);
            steps.push(Step {
                episode,
                reward: reward as f32,
                terminated,
                next_obs: live.observation().to_vec(),
            });
        }
    }
    let mut batch = Batch::new(256, STACKED_LEN, 1);
    replay.sample_n_step(&mut rng, &mut batch, N, GAMMA);
    let (mut cut_short, mut whole) = (0, 0);
    for row in 0..batch.size {
        let id = batch.actions[row] as usize;
        // By hand: add the next step's reward while the episode goes on and fewer than N are in.
        let (mut last, mut reward, mut discount) = (id, steps[id].reward, 1.0f32);
        for _ in 1..N {
            let on = !steps[last].terminated
                && steps
                    .get(last + 1)
                    .is_some_and(|s| s.episode == steps[id].episode);
            if !on {
                break;
            }
            last += 1;
            discount *= GAMMA;
            reward += discount * steps[last].reward;
        }
        assert_eq!(
            batch.rewards[row].to_bits(),
            reward.to_bits(),
            "row {row}, step {id}"
        );
        assert_eq!(batch.bootstrap[row], discount, "row {row}, step {id}");
        assert_eq!(
            batch.terminated[row] == 1.0,
            steps[last].terminated,
            "row {row}, step {id}"
        );
        let rows = row * STACKED_LEN..(row + 1) * STACKED_LEN;
        assert!(
            batch.next_obs[rows] == steps[last].next_obs[..],
            "row {row}, step {id}"
        );
        if last - id + 1 < N {
            cut_short += 1;
        } else {
            whole += 1;
        }
    }
    // The draw covered both: returns cut short by an episode's end and whole ones.
    assert!(
        cut_short > 20 && whole > 20,
        "{cut_short} cut short, {whole} whole"
    );
}
