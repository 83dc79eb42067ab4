//! How an update uses two cores, kept apart from what it computes (`agent`): the minibatch
//! split into shards of rows, each with its own buffers; the read-only view of the networks
//! the shards share; running a step on every shard; summing the shards' gradients in a fixed
//! order; and a pool whose second thread spins between tasks.
//!
//! With one thread (or batch norm, whose statistics span the whole minibatch) there is one
//! shard, and independent products inside it may run side by side instead.

use crate::agent::{AgentState, CriticState, LearnScratch, TargetScratch, UpdateRule};
use crate::nn::{Network, join};
use crate::replay::Batch;
use std::ops::Range;
use std::sync::atomic::{AtomicBool, Ordering};

/// The rows of the minibatch one thread works on, with every buffer their passes need.
#[derive(Clone, Debug)]
pub(crate) struct Shard {
    pub(crate) rows: Range<usize>,
    pub(crate) targets: TargetScratch,
    pub(crate) learn: LearnScratch,
}

impl Shard {
    /// The buffers for `rows` of the minibatch.
    pub(crate) fn new(state: &AgentState, rows: Range<usize>) -> Self {
        Shard {
            targets: TargetScratch::new(state, rows.len()),
            learn: LearnScratch::new(state, rows.len()),
            rows,
        }
    }
}

/// A shard's slice of the minibatch.
pub(crate) struct Rows<'a> {
    pub(crate) obs: &'a [f32],
    pub(crate) actions: &'a [f32],
    pub(crate) rewards: &'a [f32],
    pub(crate) next_obs: &'a [f32],
    pub(crate) terminated: &'a [f32],
    pub(crate) bootstrap: &'a [f32],
    pub(crate) target_noise: &'a [f32],
}

impl<'a> Rows<'a> {
    pub(crate) fn of(batch: &'a Batch, noise: &'a [f32], rows: &Range<usize>) -> Self {
        let per_row = |v: &'a [f32]| {
            let w = v.len() / batch.size;
            &v[rows.start * w..rows.end * w]
        };
        Rows {
            obs: per_row(&batch.obs),
            actions: per_row(&batch.actions),
            rewards: per_row(&batch.rewards),
            next_obs: per_row(&batch.next_obs),
            terminated: per_row(&batch.terminated),
            bootstrap: per_row(&batch.bootstrap),
            target_noise: per_row(noise),
        }
    }
}

/// What the passes read: the networks and the update rule, shared by both threads.
#[derive(Clone, Copy)]
pub(crate) struct Nets<'a> {
    pub(crate) actor: &'a Network,
    pub(crate) critic: &'a Network,
    pub(crate) actor_params: &'a [f32],
    /// The networks the targets come from: the slow copies, or the online ones without them.
    pub(crate) target_actor: &'a [f32],
    pub(crate) critics: &'a [CriticState],
    pub(crate) rule: &'a UpdateRule,
}

impl<'a> Nets<'a> {
    /// The networks of `state`, with the targets each pass reads.
    pub(crate) fn of(state: &'a AgentState) -> Self {
        let rule = &state.rule;
        Nets {
            actor: &state.actor,
            critic: &state.critic,
            actor_params: &state.actor_params,
            target_actor: if rule.target_networks {
                &state.actor_target
            } else {
                &state.actor_params
            },
            critics: &state.critics,
            rule,
        }
    }

    pub(crate) fn target_critic(&self, k: usize) -> &[f32] {
        if self.rule.target_networks {
            &self.critics[k].target
        } else {
            &self.critics[k].params
        }
    }
}

/// The running statistics the batch norm layers update (only the first shard's passes do;
/// the batch is split only without batch norm).
pub(crate) type RunningStats<'a> = Option<(&'a mut [f32], &'a mut [Vec<f32>])>;

/// Runs `f` on `pool` while its second thread spins, taking tasks as they appear, instead of
/// sleeping between them: waking a sleeping rayon worker took 46 us per task on this
/// machine's VM, about 10% of a zoo update. Without a pool, `f` runs as is.
///
/// ```
/// let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
/// let (a, b) = trainer::threads::keep_threads_spinning(Some(&pool), || rayon::join(|| 1, || 2));
/// assert_eq!(a + b, 3);
/// ```
pub fn keep_threads_spinning<R: Send>(
    pool: Option<&rayon::ThreadPool>,
    f: impl FnOnce() -> R + Send,
) -> R {
    /// Stops the spinning thread even if `f` panics (else the join would wait forever).
    struct Done<'a>(&'a AtomicBool);
    impl Drop for Done<'_> {
        fn drop(&mut self) {
            self.0.store(true, Ordering::Release);
        }
    }
    let Some(pool) = pool else {
        return f();
    };
    pool.install(|| {
        let done = AtomicBool::new(false);
        let (r, ()) = rayon::join(
            || {
                let _done = Done(&done);
                f()
            },
            || {
                while !done.load(Ordering::Acquire) {
                    if rayon::yield_now() != Some(rayon::Yield::Executed) {
                        std::hint::spin_loop();
                    }
                }
            },
        );
        r
    })
}

/// Runs `f` on every shard: on the caller's thread for one, side by side for two. Only the
/// first shard gets `stats` (two shards exist only without batch norm).
pub(crate) fn each_shard(
    shards: &mut [Shard],
    stats: RunningStats<'_>,
    f: impl Fn(&mut Shard, RunningStats<'_>) + Sync,
) {
    match shards {
        [one] => f(one, stats),
        [a, b] => join(true, || f(a, stats), || f(b, None)),
        _ => unreachable!("one shard, or two halves"),
    }
}

/// Sums the second shard's gradient into the first's (fixed order, so deterministic), each
/// half of the vector on one thread.
pub(crate) fn sum_shards(shards: &mut [Shard], grads: impl Fn(&mut LearnScratch) -> &mut Vec<f32>) {
    if let [a, b] = shards {
        let (x, y) = (grads(&mut a.learn), grads(&mut b.learn));
        let add = |x: &mut [f32], y: &[f32]| x.iter_mut().zip(y).for_each(|(x, y)| *x += *y);
        let mid = x.len() / 2;
        let ((x0, x1), (y0, y1)) = (x.split_at_mut(mid), y.split_at(mid));
        join(true, || add(x0, y0), || add(x1, y1));
    }
}
