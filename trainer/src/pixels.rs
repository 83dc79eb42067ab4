//! Observations from pixels as in the paper: the last [`STACK`] frames of
//! [`envs::render`], channels side by side and scaled to `[0, 1]`, and a replay buffer that
//! keeps each frame once, as bytes, and rebuilds the stacks of a sampled transition from
//! their indices.
//!
//! A stack at the start of an episode repeats the reset frame (as Gymnasium's `FrameStack`
//! and DMC's pixel wrappers do), and never reaches into the episode before. [`PixelEnv`] is
//! a built-in plant behind its camera, with the paper's action repeat.
//!
//! ```
//! use envs::render::Frame;
//! use trainer::pixels::{FrameReplay, FrameStack, STACKED_LEN};
//! use trainer::replay::Batch;
//! use rand::SeedableRng;
//! let mut replay = FrameReplay::new(100, 1);
//! let mut live = FrameStack::new();
//! let frame = Frame::new();
//! replay.start_episode(&frame);
//! live.reset(&frame);
//! replay.push(&[0.5], -1.0, false, &frame);
//! live.push(&frame);
//! let mut batch = Batch::new(1, STACKED_LEN, 1);
//! replay.sample(&mut rand_chacha::ChaCha8Rng::seed_from_u64(0), &mut batch);
//! assert_eq!(batch.actions, [0.5]);
//! assert_eq!(batch.next_obs, live.observation());
//! ```

use crate::environment::{EnvFailure, TrainEnv};
use crate::replay::Batch;
use envs::Env;
use envs::render::{FRAME_BYTES, Frame, Render, SIDE};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Frames per observation (Lillicrap et al. 2015, section 4: "the 3 most recent frames").
pub const STACK: usize = 3;
/// Plant steps per agent step, the action held throughout, unless the task says otherwise
/// (the paper's action repeat of 3, with which 3 frames span 9 steps of the plant).
pub const PAPER_ACTION_REPEAT: u8 = 3;
/// The largest action repeat of a pixel task (PlaNet's and DrQ's on cartpole, Hafner et al.
/// 2019, Kostrikov et al. 2020).
pub const MAX_ACTION_REPEAT: u8 = 8;

/// A built-in plant seen through its camera, and the plant steps each action is held for:
/// `pixels:<plant>` at the paper's repeat, `pixels:<plant>@<repeat>` at another.
///
/// ```
/// use trainer::pixels::PixelTask;
/// let task: PixelTask = "cartpole-swingup@8".parse().unwrap();
/// assert_eq!((task.plant, task.action_repeat()), (envs::EnvId::CartpoleSwingup, 8));
/// assert_eq!("pendulum".parse::<PixelTask>().unwrap().action_repeat(), 3);
/// assert!("pendulum@9".parse::<PixelTask>().is_err());
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct PixelTask {
    /// The plant behind the camera.
    pub plant: envs::EnvId,
    /// The repeat the name gives; `None`: [`PAPER_ACTION_REPEAT`].
    repeat: Option<u8>,
}

impl PixelTask {
    /// `plant` at the paper's action repeat, the name without `@`.
    pub fn paper(plant: envs::EnvId) -> Self {
        PixelTask {
            plant,
            repeat: None,
        }
    }

    /// `plant` at `repeat` plant steps per action, if it is in `1..=MAX_ACTION_REPEAT`.
    pub fn with_repeat(plant: envs::EnvId, repeat: u8) -> Option<Self> {
        (1..=MAX_ACTION_REPEAT)
            .contains(&repeat)
            .then_some(PixelTask {
                plant,
                repeat: Some(repeat),
            })
    }

    /// Plant steps per agent step.
    pub fn action_repeat(&self) -> u8 {
        self.repeat.unwrap_or(PAPER_ACTION_REPEAT)
    }

    /// The name gave no repeat of its own.
    pub fn default_repeat(&self) -> bool {
        self.repeat.is_none()
    }
}

impl std::str::FromStr for PixelTask {
    type Err = ();

    fn from_str(s: &str) -> Result<Self, ()> {
        match s.split_once('@') {
            None => s.parse().map(PixelTask::paper).map_err(|_| ()),
            Some((plant, repeat)) => {
                let plant = plant.parse().map_err(|_| ())?;
                let repeat = repeat.parse().map_err(|_| ())?;
                PixelTask::with_repeat(plant, repeat).ok_or(())
            }
        }
    }
}

impl std::fmt::Display for PixelTask {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.plant.name())?;
        match self.repeat {
            Some(r) => write!(f, "@{r}"),
            None => Ok(()),
        }
    }
}
/// Channels of an observation: three colours per frame.
pub const CHANNELS: usize = 3 * STACK;
/// Values in one observation: `SIDE x SIDE x CHANNELS`, channels-last, oldest frame first.
pub const STACKED_LEN: usize = SIDE * SIDE * CHANNELS;
/// The shape of an observation: height, width, channels.
pub const IMAGE: [usize; 3] = [SIDE, SIDE, CHANNELS];

/// Writes the observation of `frames` (oldest first) into `out`: each pixel's channels are
/// the frames' red, green and blue in turn, each byte divided by 255.
fn stack_into(frames: [&[u8]; STACK], out: &mut [f32]) {
    for (p, pixel) in out[..STACKED_LEN].chunks_exact_mut(CHANNELS).enumerate() {
        for (k, frame) in frames.iter().enumerate() {
            for c in 0..3 {
                pixel[k * 3 + c] = frame[p * 3 + c] as f32 / 255.0;
            }
        }
    }
}

/// The newest frame of an observation, as the bytes it was made of: the inverse of the
/// scaling in [`FrameStack`] (`b / 255` rounds back to `b` for every byte).
///
/// ```
/// use envs::render::Frame;
/// use trainer::pixels::{FrameStack, newest_frame};
/// let mut rgb = [0u8; envs::render::FRAME_BYTES];
/// rgb.iter_mut().enumerate().for_each(|(i, b)| *b = i as u8);
/// let frame = Frame::from_rgb(rgb);
/// let mut stack = FrameStack::new();
/// stack.reset(&Frame::new());
/// stack.push(&frame);
/// assert!(newest_frame(stack.observation()) == frame);
/// ```
pub fn newest_frame(obs: &[f32]) -> Frame {
    let mut rgb = [0u8; FRAME_BYTES];
    for (pixel, out) in obs[..STACKED_LEN]
        .chunks_exact(CHANNELS)
        .zip(rgb.chunks_exact_mut(3))
    {
        for (o, v) in out.iter_mut().zip(&pixel[CHANNELS - 3..]) {
            *o = (v * 255.0).round() as u8;
        }
    }
    Frame::from_rgb(rgb)
}

/// The live episode's last frames, for acting: the observation the replay buffer rebuilds
/// for the same frames, value for value.
///
/// ```
/// use envs::render::Frame;
/// let mut stack = trainer::pixels::FrameStack::new();
/// stack.reset(&Frame::new());
/// assert!(stack.observation().iter().all(|v| *v == 0.0));
/// ```
#[derive(Clone)]
pub struct FrameStack {
    frames: [Frame; STACK],
    observation: Vec<f32>,
}

impl Default for FrameStack {
    fn default() -> Self {
        Self::new()
    }
}

impl FrameStack {
    /// An empty stack (all black until [`FrameStack::reset`]).
    pub fn new() -> Self {
        FrameStack {
            frames: core::array::from_fn(|_| Frame::new()),
            observation: vec![0.0; STACKED_LEN],
        }
    }

    /// Starts an episode: every slot holds the reset frame.
    pub fn reset(&mut self, frame: &Frame) {
        self.frames.iter_mut().for_each(|f| f.clone_from(frame));
        self.refresh();
    }

    /// Adds the newest frame, dropping the oldest.
    pub fn push(&mut self, frame: &Frame) {
        self.frames.rotate_left(1);
        self.frames[STACK - 1].clone_from(frame);
        self.refresh();
    }

    /// The observation: [`STACKED_LEN`] values in `[0, 1]`.
    pub fn observation(&self) -> &[f32] {
        &self.observation
    }

    fn refresh(&mut self) {
        let frames = core::array::from_fn(|k| &self.frames[k].rgb()[..]);
        stack_into(frames, &mut self.observation);
    }
}

/// Uniform replay over transitions whose observations are frame stacks, storing each frame
/// once: an episode of `T` steps takes `T + 1` entries (its frames), each entry also holding
/// the transition that leaves it, if any.
///
/// Memory is [`FrameReplay::bytes_per_entry`] per entry, taken as entries arrive (and
/// reserved at creation, so the buffer never moves); a checkpoint holds only the entries held.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameReplay {
    capacity: usize,
    act_dim: usize,
    /// Entries pushed since creation; entry `a` lives at `a % capacity`.
    total: u64,
    #[serde(with = "serde_bytes")]
    frames: Vec<u8>,
    actions: Vec<f32>,
    rewards: Vec<f32>,
    terminated: Vec<bool>,
    /// Whether the entry has a transition (every entry but an episode's last frame).
    acted: Vec<bool>,
    /// The entry's step within its episode (0 for the reset frame).
    step: Vec<u32>,
}

impl FrameReplay {
    /// Room for `capacity` frames (at least 2) of an environment with `act_dim` actions.
    pub fn new(capacity: usize, act_dim: usize) -> Self {
        let mut replay = FrameReplay {
            capacity: capacity.max(2),
            act_dim,
            total: 0,
            frames: vec![],
            actions: vec![],
            rewards: vec![],
            terminated: vec![],
            acted: vec![],
            step: vec![],
        };
        replay.reserve_capacity();
        replay
    }

    /// Reserves the room of every entry not yet held (after reading a checkpoint back).
    pub fn reserve_capacity(&mut self) {
        let missing = self.capacity - self.len();
        self.frames.reserve_exact(missing * FRAME_BYTES);
        self.actions.reserve_exact(missing * self.act_dim);
        self.rewards.reserve_exact(missing);
        self.terminated.reserve_exact(missing);
        self.acted.reserve_exact(missing);
        self.step.reserve_exact(missing);
    }

    /// Bytes each entry (about one transition) takes with `act_dim` actions: its frame,
    /// action, reward and flags.
    ///
    /// ```
    /// let bytes = trainer::pixels::FrameReplay::bytes_per_entry(1);
    /// assert_eq!(bytes, 64 * 64 * 3 + 4 + 4 + 1 + 1 + 4);
    /// ```
    pub fn bytes_per_entry(act_dim: usize) -> usize {
        FRAME_BYTES
            + act_dim * size_of::<f32>()
            + size_of::<f32>()
            + 2 * size_of::<bool>()
            + size_of::<u32>()
    }

    /// Entries held: frames, and so transitions plus one per episode held.
    pub fn len(&self) -> usize {
        self.total.min(self.capacity as u64) as usize
    }

    /// Whether nothing is held.
    pub fn is_empty(&self) -> bool {
        self.total == 0
    }

    fn slot(&self, entry: u64) -> usize {
        (entry % self.capacity as u64) as usize
    }

    fn append(&mut self, frame: &[u8], step: u32) {
        let i = self.slot(self.total);
        if i == self.rewards.len() {
            self.frames.extend_from_slice(frame);
            self.actions.extend((0..self.act_dim).map(|_| 0.0));
            self.rewards.push(0.0);
            self.terminated.push(false);
            self.acted.push(false);
            self.step.push(step);
        } else {
            self.frames[i * FRAME_BYTES..(i + 1) * FRAME_BYTES].copy_from_slice(frame);
            self.acted[i] = false;
            self.step[i] = step;
        }
        self.total += 1;
    }

    /// Starts an episode with its reset frame.
    pub fn start_episode(&mut self, frame: &Frame) {
        self.append(frame.rgb(), 0);
    }

    /// Records the transition from the newest frame: the action taken there, the reward,
    /// whether the episode terminated, and the frame it led to.
    ///
    /// Panics if no episode was started or `action` has the wrong length (programming errors).
    pub fn push(&mut self, action: &[f32], reward: f64, terminated: bool, next: &Frame) {
        assert!(self.total > 0, "push before start_episode");
        assert_eq!(action.len(), self.act_dim);
        let i = self.slot(self.total - 1);
        let ad = self.act_dim;
        self.actions[i * ad..(i + 1) * ad].copy_from_slice(action);
        self.rewards[i] = reward as f32;
        self.terminated[i] = terminated;
        self.acted[i] = true;
        let step = self.step[i].saturating_add(1);
        self.append(next.rgb(), step);
    }

    /// Whether `entry` can be sampled: it has a transition and every frame of its stack is
    /// still held (its next frame, newer, always is).
    fn sampleable(&self, entry: u64) -> bool {
        let oldest = self.total - self.len() as u64;
        let i = self.slot(entry);
        let back = (self.step[i] as u64).min(STACK as u64 - 1);
        self.acted[i] && entry >= oldest + back
    }

    /// The frames of the stack ending at `entry`, oldest first.
    fn stack_of(&self, entry: u64) -> [&[u8]; STACK] {
        let back = self.step[self.slot(entry)] as u64;
        core::array::from_fn(|k| {
            let age = (STACK - 1 - k) as u64;
            let i = self.slot(entry - age.min(back));
            &self.frames[i * FRAME_BYTES..(i + 1) * FRAME_BYTES]
        })
    }

    /// The observations of the newest `n` entries whose whole stack is held, newest first
    /// (held-out states for an export's action errors).
    pub fn recent(&self, n: usize) -> Vec<Vec<f32>> {
        let oldest = self.total - self.len() as u64;
        (oldest..self.total)
            .rev()
            .filter(|&e| e >= oldest + u64::from(self.step[self.slot(e)]).min(STACK as u64 - 1))
            .take(n)
            .map(|e| {
                let mut obs = vec![0.0; STACKED_LEN];
                stack_into(self.stack_of(e), &mut obs);
                obs
            })
            .collect()
    }

    /// Fills `batch` (observations of [`STACKED_LEN`]) with transitions drawn uniformly.
    ///
    /// Panics if no transition can be sampled yet.
    pub fn sample(&self, rng: &mut impl Rng, batch: &mut Batch) {
        self.sample_n_step(rng, batch, 1, 1.0);
    }

    /// [`FrameReplay::sample`] with `n`-step returns, as [`crate::replay::Memory::sample_n_step`].
    pub fn sample_n_step(&self, rng: &mut impl Rng, batch: &mut Batch, n: usize, gamma: f32) {
        let (len, oldest) = (self.len() as u64, self.total - self.len() as u64);
        let ad = self.act_dim;
        for row in 0..batch.size {
            // Draws that land on an episode's last frame (about one in an episode's length)
            // are drawn again; past a bound the first sampleable entry from there is taken.
            let mut entry = oldest + rng.random_range(0..len);
            let mut tries = 1;
            while !self.sampleable(entry) && tries < 64 {
                entry = oldest + rng.random_range(0..len);
                tries += 1;
            }
            let mut scanned = 0;
            while !self.sampleable(entry) {
                assert!(scanned < len, "no transition to sample");
                entry = oldest + (entry - oldest + 1) % len;
                scanned += 1;
            }
            let i = self.slot(entry);
            let obs = &mut batch.obs[row * STACKED_LEN..(row + 1) * STACKED_LEN];
            stack_into(self.stack_of(entry), obs);
            batch.actions[row * ad..(row + 1) * ad]
                .copy_from_slice(&self.actions[i * ad..(i + 1) * ad]);
            // The steps from `entry` on: each next entry exists (the last step acted), and
            // one acted on means the episode went on from it.
            let (mut last, mut reward, mut discount) = (entry, self.rewards[i], 1.0f32);
            for _ in 1..n {
                let (j, after) = (self.slot(last), self.slot(last + 1));
                if self.terminated[j] || !self.acted[after] {
                    break;
                }
                last += 1;
                discount *= gamma;
                reward += discount * self.rewards[after];
            }
            let next = &mut batch.next_obs[row * STACKED_LEN..(row + 1) * STACKED_LEN];
            stack_into(self.stack_of(last + 1), next);
            batch.rewards[row] = reward;
            let ended = self.terminated[self.slot(last)];
            batch.terminated[row] = if ended { 1.0 } else { 0.0 };
            batch.bootstrap[row] = discount;
        }
    }
}

/// A built-in plant seen through its camera, as the paper's pixel tasks: each step holds the
/// action for the task's action repeat of plant steps (fewer if the episode ends) and returns
/// their summed reward, and the observation is the stack of the frames after the last three
/// steps.
///
/// ```
/// use trainer::environment::TrainEnv;
/// use trainer::pixels::{PixelEnv, PixelTask, STACKED_LEN};
/// let mut env = PixelEnv::new(PixelTask::paper(envs::EnvId::Pendulum));
/// assert_eq!(env.spec().max_episode_steps, 67); // 200 plant steps, 3 at a time
/// let mut obs = vec![0.0; STACKED_LEN];
/// env.reset(Some(0), &mut obs).unwrap();
/// let step = env.step(&[1.0], &mut obs).unwrap();
/// assert!(step.reward < 0.0 && obs.iter().all(|v| (0.0..=1.0).contains(v)));
/// ```
pub struct PixelEnv {
    env: envs::AnyEnv,
    task: PixelTask,
    frame: Frame,
    stack: FrameStack,
}

/// The observation bounds of every pixel task.
static DARK: [f32; STACKED_LEN] = [0.0; STACKED_LEN];
static BRIGHT: [f32; STACKED_LEN] = [1.0; STACKED_LEN];

const fn through_camera(plant: &'static envs::Spec, name: &'static str, repeat: u32) -> envs::Spec {
    envs::Spec {
        name,
        reference: plant.reference,
        obs_dim: STACKED_LEN,
        act_dim: plant.act_dim,
        state_dim: plant.state_dim,
        state_names: plant.state_names,
        obs_low: &DARK,
        obs_high: &BRIGHT,
        action_low: plant.action_low,
        action_high: plant.action_high,
        max_episode_steps: plant.max_episode_steps.div_ceil(repeat),
        dt: plant.dt * repeat as f64,
    }
}

/// Every plant's pixel task at `repeat`, in the order of [`envs::EnvId`]'s variants.
const fn camera_specs(repeat: u32) -> [envs::Spec; 4] {
    use envs::{Plant, cartpole_swingup, mountain_car, pendulum, reacher};
    [
        through_camera(pendulum::Pendulum::SPEC, "pixels:pendulum", repeat),
        through_camera(
            mountain_car::MountainCar::SPEC,
            "pixels:mountain-car",
            repeat,
        ),
        through_camera(
            cartpole_swingup::CartpoleSwingup::SPEC,
            "pixels:cartpole-swingup",
            repeat,
        ),
        through_camera(reacher::Reacher::SPEC, "pixels:reacher", repeat),
    ]
}

/// The pixel tasks' specs by action repeat (row `r - 1` for repeat `r`).
static SPECS: [[envs::Spec; 4]; MAX_ACTION_REPEAT as usize] = [
    camera_specs(1),
    camera_specs(2),
    camera_specs(3),
    camera_specs(4),
    camera_specs(5),
    camera_specs(6),
    camera_specs(7),
    camera_specs(8),
];

/// The spec of a pixel task: stacked frames for observations, and the action repeat in its
/// time base and episode length.
///
/// ```
/// use trainer::pixels::{PixelTask, spec};
/// let task = PixelTask::paper(envs::EnvId::CartpoleSwingup);
/// assert_eq!((spec(task).name, spec(task).max_episode_steps), ("pixels:cartpole-swingup", 334));
/// let task = PixelTask::with_repeat(envs::EnvId::CartpoleSwingup, 8).unwrap();
/// assert_eq!((spec(task).max_episode_steps, spec(task).dt), (125, 0.08));
/// ```
pub fn spec(task: PixelTask) -> &'static envs::Spec {
    // SPECS's rows are in the order of the variants.
    let plant = match task.plant {
        envs::EnvId::Pendulum => 0,
        envs::EnvId::MountainCar => 1,
        envs::EnvId::CartpoleSwingup => 2,
        envs::EnvId::Reacher => 3,
    };
    &SPECS[usize::from(task.action_repeat()) - 1][plant]
}

impl PixelEnv {
    /// `task`'s plant (with the host's `sin` and `cos`, as every native training) and camera.
    pub fn new(task: PixelTask) -> Self {
        PixelEnv {
            env: task.plant.make_with(envs::math::Math::Host),
            task,
            frame: Frame::new(),
            stack: FrameStack::new(),
        }
    }

    /// Continues from a [`TrainEnv::snapshot`] of an environment of `task`.
    pub fn restore(task: PixelTask, bytes: &[u8]) -> Result<Self, postcard::Error> {
        let (env, frames): (envs::AnyEnv, Vec<u8>) = postcard::from_bytes(bytes)?;
        if frames.len() != STACK * FRAME_BYTES {
            return Err(postcard::Error::DeserializeUnexpectedEnd);
        }
        let mut stack = FrameStack::new();
        for (slot, bytes) in stack
            .frames
            .iter_mut()
            .zip(frames.chunks_exact(FRAME_BYTES))
        {
            let mut rgb = [0; FRAME_BYTES];
            rgb.copy_from_slice(bytes);
            *slot = Frame::from_rgb(rgb);
        }
        stack.refresh();
        Ok(PixelEnv {
            env,
            task,
            frame: Frame::new(),
            stack,
        })
    }

    /// The plant behind the camera (after [`PixelEnv::restore`]: the snapshot's).
    pub fn plant(&self) -> envs::EnvId {
        self.env.id()
    }

    fn observe_reset(&mut self, obs: &mut [f32]) {
        self.env.render(&mut self.frame);
        self.stack.reset(&self.frame);
        obs[..STACKED_LEN].copy_from_slice(self.stack.observation());
    }
}

impl TrainEnv for PixelEnv {
    fn spec(&self) -> &'static envs::Spec {
        spec(self.task)
    }

    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) -> Result<(), EnvFailure> {
        let mut state_obs = [0.0; envs::MAX_OBS_DIM];
        let n = Env::spec(&self.env).obs_dim;
        Env::reset(&mut self.env, seed, &mut state_obs[..n])?;
        self.observe_reset(obs);
        Ok(())
    }

    fn reset_to_state(&mut self, state: &[f64], obs: &mut [f32]) -> Result<(), EnvFailure> {
        let mut state_obs = [0.0; envs::MAX_OBS_DIM];
        let n = Env::spec(&self.env).obs_dim;
        Env::reset_to_state(&mut self.env, state, &mut state_obs[..n])?;
        self.observe_reset(obs);
        Ok(())
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Result<envs::Step, EnvFailure> {
        let mut state_obs = [0.0; envs::MAX_OBS_DIM];
        let n = Env::spec(&self.env).obs_dim;
        let mut total = envs::Step {
            reward: 0.0,
            terminated: false,
            truncated: false,
        };
        for _ in 0..self.task.action_repeat() {
            let step = Env::step(&mut self.env, action, &mut state_obs[..n])?;
            total.reward += step.reward;
            (total.terminated, total.truncated) = (step.terminated, step.truncated);
            if step.done() {
                break;
            }
        }
        self.env.render(&mut self.frame);
        self.stack.push(&self.frame);
        obs[..STACKED_LEN].copy_from_slice(self.stack.observation());
        Ok(total)
    }

    fn snapshot(&self) -> Vec<u8> {
        let frames: Vec<u8> = self
            .stack
            .frames
            .iter()
            .flat_map(|f| f.rgb())
            .copied()
            .collect();
        postcard::to_allocvec(&(&self.env, frames)).expect("an environment always serialises")
    }
}
