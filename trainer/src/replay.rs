//! Uniform experience replay over a ring buffer whose memory is reserved once.
//!
//! ```
//! use trainer::replay::{Batch, ReplayBuffer};
//! use rand::SeedableRng;
//! let mut buf = ReplayBuffer::new(2, 1, 1);
//! for i in 0..3 {
//!     buf.push(&[i as f32], &[0.5], -1.0, &[i as f32 + 1.0], false);
//! }
//! assert_eq!(buf.len(), 2); // the oldest transition was overwritten
//! let mut batch = Batch::new(4, 1, 1);
//! buf.sample(&mut rand_chacha::ChaCha8Rng::seed_from_u64(0), &mut batch);
//! assert!(batch.obs.iter().all(|o| *o >= 1.0));
//! ```

use crate::environment::EnvName;
use crate::pixels::{FrameReplay, newest_frame};
use envs::Spec;
use rand::Rng;
use serde::{Deserialize, Serialize};

/// A run's replay memory: whole transitions, or, for observations that are frame stacks,
/// each frame once ([`FrameReplay`]).
///
/// ```
/// use trainer::replay::{Batch, Memory, ReplayBuffer};
/// use rand::SeedableRng;
/// let mut memory = Memory::Transitions(ReplayBuffer::new(10, 1, 1));
/// memory.start_episode(&[0.0]);
/// memory.push(&[0.0], &[0.5], -1.0, &[1.0], false);
/// let mut batch = Batch::new(2, 1, 1);
/// memory.sample(&mut rand_chacha::ChaCha8Rng::seed_from_u64(0), &mut batch);
/// assert_eq!(batch.next_obs, [1.0, 1.0]);
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Memory {
    /// Every transition whole.
    Transitions(ReplayBuffer),
    /// Frames, with stacks rebuilt when sampled.
    Frames(FrameReplay),
}

impl Memory {
    /// An empty memory for `capacity` transitions of `env` (whose spec is `spec`).
    pub fn new(env: &EnvName, spec: &Spec, capacity: usize) -> Self {
        match env.image() {
            Some(_) => Memory::Frames(FrameReplay::new(capacity, spec.act_dim)),
            None => Memory::Transitions(ReplayBuffer::new(capacity, spec.obs_dim, spec.act_dim)),
        }
    }

    /// Bytes one transition takes in the memory [`Memory::new`] makes for `env`.
    ///
    /// ```
    /// use trainer::{environment::EnvName, replay::Memory};
    /// let pendulum: EnvName = "pendulum".parse().unwrap();
    /// let spec = pendulum.spec().unwrap();
    /// assert_eq!(Memory::bytes_per_transition(&pendulum, spec), (3 + 1 + 1 + 3 + 1) * 4);
    /// ```
    pub fn bytes_per_transition(env: &EnvName, spec: &Spec) -> usize {
        match env.image() {
            Some(_) => FrameReplay::bytes_per_entry(spec.act_dim),
            None => (2 * spec.obs_dim + spec.act_dim + 2) * size_of::<f32>(),
        }
    }

    /// Marks the start of an episode at observation `obs` (a frame memory stores its frame).
    pub fn start_episode(&mut self, obs: &[f32]) {
        if let Memory::Frames(f) = self {
            f.start_episode(&newest_frame(obs));
        }
    }

    /// Stores a transition. A frame memory keeps only `next_obs`'s newest frame: `obs` is
    /// the stack its entries already end in.
    pub fn push(
        &mut self,
        obs: &[f32],
        action: &[f32],
        reward: f64,
        next_obs: &[f32],
        terminated: bool,
    ) {
        match self {
            Memory::Transitions(r) => r.push(obs, action, reward, next_obs, terminated),
            Memory::Frames(f) => f.push(action, reward, terminated, &newest_frame(next_obs)),
        }
    }

    /// Fills `batch` with transitions drawn uniformly.
    pub fn sample(&self, rng: &mut impl Rng, batch: &mut Batch) {
        self.sample_n_step(rng, batch, 1, 1.0);
    }

    /// Fills `batch` with `n`-step transitions drawn uniformly (Sutton and Barto 2018, 7.1;
    /// DrQ-v2's `nstep`): from each drawn step, the rewards of up to `n` steps discounted by
    /// `gamma`, stopping early where the episode terminates or was cut off, the observation
    /// after the last of them, and its extra discount in [`Batch::bootstrap`].
    ///
    /// Panics if `n` > 1 on a memory of whole transitions, which does not link them into
    /// episodes (the configuration refuses it).
    pub fn sample_n_step(&self, rng: &mut impl Rng, batch: &mut Batch, n: usize, gamma: f32) {
        match self {
            Memory::Transitions(r) => {
                assert_eq!(n, 1, "n-step returns need a memory of frames");
                r.sample(rng, batch);
                batch.bootstrap.fill(1.0);
            }
            Memory::Frames(f) => f.sample_n_step(rng, batch, n, gamma),
        }
    }

    /// Restores the reserved capacity after deserialising.
    pub fn reserve_capacity(&mut self) {
        match self {
            Memory::Transitions(r) => r.reserve_capacity(),
            Memory::Frames(f) => f.reserve_capacity(),
        }
    }
}

/// Transitions `(s, a, r, s', terminated)`, oldest overwritten first once full.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReplayBuffer {
    capacity: usize,
    obs_dim: usize,
    act_dim: usize,
    next: usize,
    obs: Vec<f32>,
    actions: Vec<f32>,
    rewards: Vec<f32>,
    next_obs: Vec<f32>,
    terminated: Vec<f32>,
}

/// A sampled minibatch, row-major, reused between samples.
#[derive(Clone, Debug, PartialEq)]
pub struct Batch {
    /// Rows.
    pub size: usize,
    /// States, size x obs_dim.
    pub obs: Vec<f32>,
    /// Actions in `[-1, 1]`, size x act_dim.
    pub actions: Vec<f32>,
    /// Rewards.
    pub rewards: Vec<f32>,
    /// Next states.
    pub next_obs: Vec<f32>,
    /// 1 where the next state is terminal (no bootstrap), else 0. Truncation is not terminal.
    pub terminated: Vec<f32>,
    /// The discount of the bootstrapped value beyond one step's `gamma`: `gamma^(k - 1)` when
    /// the row's reward sums `k` steps (n-step returns, [`Memory::sample_n_step`]); 1 for one.
    pub bootstrap: Vec<f32>,
}

impl Batch {
    /// A batch of `size` rows.
    pub fn new(size: usize, obs_dim: usize, act_dim: usize) -> Self {
        Batch {
            size,
            obs: vec![0.0; size * obs_dim],
            actions: vec![0.0; size * act_dim],
            rewards: vec![0.0; size],
            next_obs: vec![0.0; size * obs_dim],
            terminated: vec![0.0; size],
            bootstrap: vec![1.0; size],
        }
    }

    /// Copies everything but the observations from `other`, a batch of as many rows: the
    /// actions, rewards, terminations and bootstrap discounts.
    pub fn copy_transitions_from(&mut self, other: &Batch) {
        self.actions.copy_from_slice(&other.actions);
        self.rewards.copy_from_slice(&other.rewards);
        self.terminated.copy_from_slice(&other.terminated);
        self.bootstrap.copy_from_slice(&other.bootstrap);
    }
}

impl ReplayBuffer {
    /// An empty buffer of `capacity` transitions; all its memory is reserved here.
    pub fn new(capacity: usize, obs_dim: usize, act_dim: usize) -> Self {
        ReplayBuffer {
            capacity,
            obs_dim,
            act_dim,
            next: 0,
            obs: Vec::with_capacity(capacity * obs_dim),
            actions: Vec::with_capacity(capacity * act_dim),
            rewards: Vec::with_capacity(capacity),
            next_obs: Vec::with_capacity(capacity * obs_dim),
            terminated: Vec::with_capacity(capacity),
        }
    }

    /// Transitions stored.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// Whether nothing is stored.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// Stores a transition, overwriting the oldest once full.
    pub fn push(
        &mut self,
        obs: &[f32],
        action: &[f32],
        reward: f64,
        next_obs: &[f32],
        terminated: bool,
    ) {
        let (od, ad) = (self.obs_dim, self.act_dim);
        assert_eq!((obs.len(), action.len(), next_obs.len()), (od, ad, od));
        let t = if terminated { 1.0 } else { 0.0 };
        if self.len() < self.capacity {
            self.obs.extend_from_slice(obs);
            self.actions.extend_from_slice(action);
            self.rewards.push(reward as f32);
            self.next_obs.extend_from_slice(next_obs);
            self.terminated.push(t);
        } else {
            let i = self.next;
            self.obs[i * od..(i + 1) * od].copy_from_slice(obs);
            self.actions[i * ad..(i + 1) * ad].copy_from_slice(action);
            self.rewards[i] = reward as f32;
            self.next_obs[i * od..(i + 1) * od].copy_from_slice(next_obs);
            self.terminated[i] = t;
        }
        self.next = (self.next + 1) % self.capacity;
    }

    /// Fills `batch` with transitions drawn uniformly with replacement.
    pub fn sample(&self, rng: &mut impl Rng, batch: &mut Batch) {
        assert!(!self.is_empty(), "sampling an empty replay buffer");
        let (od, ad) = (self.obs_dim, self.act_dim);
        for row in 0..batch.size {
            let i = rng.random_range(0..self.len());
            batch.obs[row * od..(row + 1) * od].copy_from_slice(&self.obs[i * od..(i + 1) * od]);
            batch.actions[row * ad..(row + 1) * ad]
                .copy_from_slice(&self.actions[i * ad..(i + 1) * ad]);
            batch.rewards[row] = self.rewards[i];
            batch.next_obs[row * od..(row + 1) * od]
                .copy_from_slice(&self.next_obs[i * od..(i + 1) * od]);
            batch.terminated[row] = self.terminated[i];
        }
    }

    /// The stored states, len x obs_dim, in storage order.
    pub fn observations(&self) -> &[f32] {
        &self.obs
    }

    /// The `n` most recently stored states, oldest first: the states the latest policy
    /// visits (for calibrating quantisation ranges).
    ///
    /// ```
    /// let mut buf = trainer::replay::ReplayBuffer::new(3, 1, 1);
    /// for i in 0..5 {
    ///     buf.push(&[i as f32], &[0.0], 0.0, &[0.0], false);
    /// }
    /// assert_eq!(buf.recent(2), vec![&[3.0][..], &[4.0][..]]);
    /// ```
    pub fn recent(&self, n: usize) -> Vec<&[f32]> {
        let len = self.len();
        let n = n.min(len);
        // Slot `next - 1` holds the newest transition (the ring wraps once full).
        (0..n)
            .map(|k| {
                let i = (self.next + self.capacity - n + k) % self.capacity % len.max(1);
                &self.obs[i * self.obs_dim..(i + 1) * self.obs_dim]
            })
            .collect()
    }

    /// Restores the reserved capacity after deserialising (serde keeps only what is stored).
    pub fn reserve_capacity(&mut self) {
        let missing = self.capacity - self.len();
        self.obs.reserve_exact(missing * self.obs_dim);
        self.actions.reserve_exact(missing * self.act_dim);
        self.rewards.reserve_exact(missing);
        self.next_obs.reserve_exact(missing * self.obs_dim);
        self.terminated.reserve_exact(missing);
    }
}
