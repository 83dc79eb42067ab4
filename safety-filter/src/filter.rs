//! The closed-form one-input CBF filter.

use envs::bounded::Bounded;
use envs::real::clamp;
use envs::{ControlAffine, MAX_STATE_DIM};
use heapless::Vec;

use crate::barrier::{Barrier, Constraint, MAX_BARRIERS};

/// Weight of the slack's square when the hard problem is infeasible (safe-control-gym's 1e4).
const DEFAULT_SLACK_WEIGHT: f64 = 1e4;

/// Why the filter could not produce an action. The firmware then applies its safe action.
///
/// ```
/// use safety_filter::{BarrierFilter, FilterError, LinearBarrier};
/// let f = BarrierFilter::new(&[LinearBarrier::upper(1, 6.0, 2)], 2, 5.0, [-2.0, 2.0]).unwrap();
/// let plant = envs::pendulum::Pendulum::default();
/// let err = f.filter(&plant, &[f64::NAN, 0.0], 0.0).unwrap_err();
/// assert_eq!(err, FilterError::NonFiniteState);
/// assert_eq!(err.to_string(), "the state given to the safety filter is not finite");
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FilterError {
    /// A state component is NaN or infinite.
    NonFiniteState,
    /// The policy's action is NaN or infinite.
    NonFiniteAction,
    /// The barrier conditions came out non-finite (the model overflowed at this state).
    NonFiniteCondition,
    /// More than [`MAX_BARRIERS`] barriers.
    TooManyBarriers,
    /// The state's length is not the filter's `state_dim`.
    StateLength,
    /// No barriers, a state dimension outside `1..=MAX_STATE_DIM`, a non-positive or
    /// non-finite `alpha` or slack weight, or input bounds that are not finite with
    /// `low <= high`.
    BadSettings,
}

impl core::fmt::Display for FilterError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            FilterError::NonFiniteState => "the state given to the safety filter is not finite",
            FilterError::NonFiniteAction => "the action given to the safety filter is not finite",
            FilterError::NonFiniteCondition => {
                "the barrier conditions are not finite at this state (the model overflowed)"
            }
            FilterError::TooManyBarriers => "more barriers than the safety filter holds",
            FilterError::StateLength => "the state's length is not the safety filter's",
            FilterError::BadSettings => {
                "bad safety filter settings (no barriers, a state dimension out of range, a non-positive alpha or slack weight, or input bounds out of order)"
            }
        })
    }
}

impl core::error::Error for FilterError {}

/// The filter's answer for one tick.
///
/// ```
/// let out = safety_filter::solve(&[], 0.5, [-1.0, 1.0], 1e4);
/// assert_eq!((out.u, out.slack, out.feasible, out.intervened), (0.5, 0.0, true, false));
/// assert_eq!((out.margin, out.in_f32), (0.0, false));
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Filtered {
    /// The action to apply.
    pub u: f64,
    /// The slack used, in normalised units (0 when the hard problem is feasible).
    pub slack: f64,
    /// Whether the hard problem (every CBF condition and the input bounds) was feasible.
    pub feasible: bool,
    /// Whether `u` differs from the policy's action clipped to the input bounds.
    pub intervened: bool,
    /// How far inside the exact constraints the answer may sit because the single-precision
    /// path ([`BarrierFilter::filter_f32`]) tightened them by its rounding bound, in the
    /// action's units: the answer is within this (and a few f32 ulps) of the exact filter's.
    /// 0 on the exact path, and when no barrier condition binds.
    pub margin: f64,
    /// Whether the single-precision path answered (false: the exact f64 filter did).
    pub in_f32: bool,
}

/// Solves `min (u - u_policy)^2` subject to every `a_i u >= b_i` and `low <= u <= high`; if no
/// `u` satisfies them all, solves `min (u - u_policy)^2 + slack_weight s^2` subject to
/// `(a_i u - b_i) / n_i + s >= 0`, `s >= 0` and the bounds instead, where
/// `n_i = max(|a_i|, |b_i|)` ([`Constraint::normalized`]): the slack is unit-free, so one weight
/// serves conditions whose sizes differ by orders of magnitude (a rate bound's against a
/// position's), and the problem stays well scaled for an interior-point solver. Both are exact: the first is a clamp to
/// an interval; the second minimises a convex piecewise-quadratic function of `u` whose
/// minimiser is one of at most `2 + MAX_BARRIERS * (MAX_BARRIERS + 1) / 2` candidates.
///
/// Inputs are assumed finite, `low <= high`, `slack_weight > 0` ([`BarrierFilter`] checks).
///
/// ```
/// use safety_filter::{Constraint, solve};
/// // u >= 0.5 and u <= -0.5 cannot both hold: the slack splits the difference.
/// let k = [Constraint { a: 1.0, b: 0.5 }, Constraint { a: -1.0, b: 0.5 }];
/// let out = solve(&k, 0.2, [-1.0, 1.0], 1e4);
/// // Normalised, the conditions read (u - 0.5) / 1 + s >= 0 and (-u - 0.5) / 1 + s >= 0.
/// assert!(!out.feasible && out.u.abs() < 1e-4 && (out.slack - 0.5).abs() < 1e-4);
/// ```
pub fn solve(
    constraints: &[Constraint],
    u_policy: f64,
    bounds: [f64; 2],
    slack_weight: f64,
) -> Filtered {
    let mut normalized: Vec<Constraint, MAX_BARRIERS> = Vec::new();
    for k in constraints.iter().take(MAX_BARRIERS) {
        // Capacity is MAX_BARRIERS, and no more are taken.
        let _ = normalized.push(k.normalized());
    }
    let constraints = &normalized[..];
    let [low, high] = bounds;
    let clipped = clamp(u_policy, low, high);
    let (mut lo, mut hi) = (low, high);
    for k in constraints {
        if k.a > 0.0 {
            lo = lo.max(k.b / k.a);
        } else if k.a < 0.0 {
            hi = hi.min(k.b / k.a);
        } else if k.b > 0.0 {
            // 0 * u >= b > 0: no u helps.
            hi = f64::NEG_INFINITY;
        }
    }
    if lo <= hi {
        let u = clamp(clipped, lo, hi);
        return Filtered {
            u,
            slack: 0.0,
            feasible: true,
            intervened: u != clipped,
            margin: 0.0,
            in_f32: false,
        };
    }

    // phi(u) = (u - u_p)^2 + w * max(0, max_i (b_i - a_i u))^2 is convex; its minimiser over
    // [low, high] is the clamp of its global minimiser, which is u_p (if no condition is
    // violated there), a stationary point of one active piece, or a kink between two pieces.
    let violation = |u: f64| {
        constraints
            .iter()
            .map(|k| k.b - k.a * u)
            .fold(0.0f64, f64::max)
    };
    let cost = |u: f64| {
        let s = violation(u);
        (u - u_policy) * (u - u_policy) + slack_weight * s * s
    };
    let mut candidates: Vec<f64, { 3 + MAX_BARRIERS * (MAX_BARRIERS + 1) / 2 }> = Vec::new();
    let mut push = |u: f64| {
        if u.is_finite() {
            // Capacity covers every candidate below; a full vector only drops duplicates' room.
            let _ = candidates.push(clamp(u, low, high));
        }
    };
    push(u_policy);
    push(low);
    push(high);
    for (i, ki) in constraints.iter().enumerate().take(MAX_BARRIERS) {
        push((u_policy + slack_weight * ki.a * ki.b) / (1.0 + slack_weight * ki.a * ki.a));
        for kj in constraints.iter().take(MAX_BARRIERS).skip(i + 1) {
            if ki.a != kj.a {
                push((ki.b - kj.b) / (ki.a - kj.a));
            }
        }
    }
    let mut best = clipped;
    let mut best_cost = cost(best);
    for &u in &candidates {
        let c = cost(u);
        if c < best_cost {
            best = u;
            best_cost = c;
        }
    }
    Filtered {
        u: best,
        slack: violation(best),
        feasible: false,
        intervened: best != clipped,
        margin: 0.0,
        in_f32: false,
    }
}

/// The safety factor on the f32 path's rounding bound: [`Bounded`]'s per-operation bounds are
/// first order in the bounds themselves; doubling covers the neglected terms (relative size
/// below 2^-20 here) with room to spare.
const MARGIN_FACTOR: f32 = 2.0;

/// The f32 nearest `x` on the side towards the interval's inside: `up` rounds up. Compared
/// with `total_cmp` (integer operations): an f64 `<` is a library call on an f32-only FPU.
fn f32_towards(x: f64, up: bool) -> f32 {
    use core::cmp::Ordering::{Greater, Less};
    let r = x as f32;
    match (f64::from(r).total_cmp(&x), up) {
        (Less, true) => r.next_up(),
        (Greater, false) => r.next_down(),
        _ => r,
    }
}

/// A CBF safety filter for a plant with one input: a set of [`LinearBarrier`]s, the class-K
/// gain `alpha` (1/s) and the input bounds.
///
/// ```
/// use safety_filter::{BarrierFilter, LinearBarrier};
/// let f = BarrierFilter::new(&[LinearBarrier::upper(1, 6.0, 2)], 2, 5.0, [-2.0, 2.0]).unwrap();
/// let plant = envs::pendulum::Pendulum::default();
/// // Far from the bound, the policy's action passes unchanged.
/// let out = f.filter(&plant, &[0.0, 0.0], 1.5).unwrap();
/// assert_eq!((out.u, out.intervened), (1.5, false));
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct BarrierFilter {
    barriers: Vec<Barrier, MAX_BARRIERS>,
    state_dim: usize,
    /// Class-K gain, 1/s.
    pub alpha: f64,
    /// Input bounds `[low, high]`, in the plant's action units.
    pub bounds: [f64; 2],
    /// Weight of the slack's square when the hard problem is infeasible.
    pub slack_weight: f64,
}

impl BarrierFilter {
    /// A filter over a plant with `state_dim` states, with the default slack weight (1e4,
    /// safe-control-gym's).
    ///
    /// ```
    /// use safety_filter::{BarrierFilter, FilterError};
    /// let none: [safety_filter::Barrier; 0] = [];
    /// assert_eq!(BarrierFilter::new(&none, 2, 1.0, [-1.0, 1.0]), Err(FilterError::BadSettings));
    /// ```
    pub fn new(
        barriers: &[impl Into<Barrier> + Copy],
        state_dim: usize,
        alpha: f64,
        bounds: [f64; 2],
    ) -> Result<Self, FilterError> {
        let mut list = Vec::new();
        for b in barriers {
            list.push((*b).into())
                .map_err(|_| FilterError::TooManyBarriers)?;
        }
        let filter = BarrierFilter {
            barriers: list,
            state_dim,
            alpha,
            bounds,
            slack_weight: DEFAULT_SLACK_WEIGHT,
        };
        filter.check()?;
        Ok(filter)
    }

    /// Replaces the slack weight.
    ///
    /// ```
    /// let f = safety_filter::BarrierFilter::new(
    ///     &[safety_filter::LinearBarrier::upper(1, 6.0, 2)], 2, 5.0, [-2.0, 2.0],
    /// ).unwrap();
    /// assert!(f.with_slack_weight(-1.0).is_err());
    /// ```
    pub fn with_slack_weight(mut self, weight: f64) -> Result<Self, FilterError> {
        self.slack_weight = weight;
        self.check()?;
        Ok(self)
    }

    fn check(&self) -> Result<(), FilterError> {
        let [low, high] = self.bounds;
        let ok = !self.barriers.is_empty()
            && (1..=envs::MAX_STATE_DIM).contains(&self.state_dim)
            && self.alpha.is_finite()
            && self.alpha > 0.0
            && self.slack_weight.is_finite()
            && self.slack_weight > 0.0
            && low.is_finite()
            && high.is_finite()
            && low <= high;
        if ok {
            Ok(())
        } else {
            Err(FilterError::BadSettings)
        }
    }

    /// The barriers.
    ///
    /// ```
    /// let b = safety_filter::LinearBarrier::upper(1, 6.0, 2);
    /// let f = safety_filter::BarrierFilter::new(&[b], 2, 5.0, [-2.0, 2.0]).unwrap();
    /// assert_eq!(f.barriers(), &[b.into()]);
    /// ```
    pub fn barriers(&self) -> &[Barrier] {
        &self.barriers
    }

    /// The CBF conditions at state `x`, one per barrier.
    ///
    /// ```
    /// let b = safety_filter::LinearBarrier::upper(1, 6.0, 2);
    /// let f = safety_filter::BarrierFilter::new(&[b], 2, 5.0, [-2.0, 2.0]).unwrap();
    /// let k = f.conditions(&envs::pendulum::Pendulum::default(), &[0.0, 0.0]).unwrap();
    /// assert_eq!(k[0].b, -30.0); // -alpha * h = -5 * 6
    /// ```
    pub fn conditions(
        &self,
        model: &dyn ControlAffine,
        x: &[f64],
    ) -> Result<Vec<Constraint, MAX_BARRIERS>, FilterError> {
        if x.len() != self.state_dim {
            return Err(FilterError::StateLength);
        }
        if !x.iter().all(|v| v.is_finite()) {
            return Err(FilterError::NonFiniteState);
        }
        let mut out = Vec::new();
        for barrier in &self.barriers {
            let k = barrier.condition(model, x, self.state_dim, self.alpha);
            if !(k.a.is_finite() && k.b.is_finite()) {
                return Err(FilterError::NonFiniteCondition);
            }
            out.push(k).map_err(|_| FilterError::TooManyBarriers)?;
        }
        Ok(out)
    }

    /// The filtered action at state `x` for the policy's action `u_policy`.
    ///
    /// ```
    /// let b = safety_filter::LinearBarrier::upper(1, 6.0, 2);
    /// let f = safety_filter::BarrierFilter::new(&[b], 2, 5.0, [-2.0, 2.0]).unwrap();
    /// let plant = envs::pendulum::Pendulum::default();
    /// // At the bound, upright: omega may not grow, so u <= 0.
    /// assert_eq!(f.filter(&plant, &[0.0, 6.0], 1.0).unwrap().u, 0.0);
    /// ```
    pub fn filter(
        &self,
        model: &dyn ControlAffine,
        x: &[f64],
        u_policy: f64,
    ) -> Result<Filtered, FilterError> {
        if !u_policy.is_finite() {
            return Err(FilterError::NonFiniteAction);
        }
        let conditions = self.conditions(model, x)?;
        Ok(solve(&conditions, u_policy, self.bounds, self.slack_weight))
    }

    /// The filtered action as [`BarrierFilter::filter`] gives it, computed in single precision
    /// (an MCU's FPU) where that is safe. Each condition `a u >= b` is evaluated in f32 with a
    /// bound on its rounding error ([`envs::bounded`]), `|a' - a| <= e_a` and `|b' - b| <= e_b`,
    /// and tightened to `a' u >= b' + m` with `m = 2 (e_b + e_a U)`, `U` the largest `|u|`
    /// allowed: every `u` that satisfies the tightened condition satisfies the exact one, and
    /// the divisions that turn conditions into the interval round inwards. So the answer never
    /// admits an action the exact filter would refuse, and sits at most
    /// [`Filtered::margin`] inside its boundary. When the tightened interval is empty (the
    /// exact problem is infeasible, or within rounding of it) or the model has no f32 form,
    /// the exact f64 filter answers.
    ///
    /// ```
    /// use safety_filter::{BarrierFilter, Barrier};
    /// let swing = Barrier::SwingRate { angle: 0, rate: 1, max_rate: 7.8, gravity_gain: 15.0 };
    /// let f = BarrierFilter::new(&[swing], 2, 5.0, [-2.0, 2.0]).unwrap();
    /// let plant = envs::pendulum::Pendulum::default();
    /// let (x, u) = ([3.0, 7.7], 2.0);
    /// let fast = f.filter_f32(&plant, &x, u).unwrap();
    /// let exact = f.filter(&plant, &x, u).unwrap();
    /// assert!(fast.u <= exact.u && exact.u - fast.u <= fast.margin + 1e-6);
    /// // The exact condition holds at the f32 answer.
    /// let k = f.conditions(&plant, &x).unwrap();
    /// assert!(k[0].a * fast.u >= k[0].b);
    /// ```
    pub fn filter_f32(
        &self,
        model: &dyn ControlAffine,
        x: &[f64],
        u_policy: f64,
    ) -> Result<Filtered, FilterError> {
        self.filter_f32_within(model, x, u_policy, self.bounds)
    }

    /// [`BarrierFilter::filter_f32`] with this tick's input bounds (an actuator's range
    /// narrowed by its slew), `low <= high` inside the filter's own.
    pub fn filter_f32_within(
        &self,
        model: &dyn ControlAffine,
        x: &[f64],
        u_policy: f64,
        bounds: [f64; 2],
    ) -> Result<Filtered, FilterError> {
        // The exact filter also answers every input it refuses (a non-finite action or state,
        // a wrong length), with its typed error.
        let exact = |filter: &Self| -> Result<Filtered, FilterError> {
            if !u_policy.is_finite() {
                return Err(FilterError::NonFiniteAction);
            }
            let conditions = filter.conditions(model, x)?;
            Ok(solve(&conditions, u_policy, bounds, filter.slack_weight))
        };
        if x.len() != self.state_dim {
            return Err(FilterError::StateLength);
        }
        let n = self.state_dim.min(MAX_STATE_DIM);
        let zero = Bounded::input(0.0);
        let (mut xs, mut f, mut g) = (
            [zero; MAX_STATE_DIM],
            [zero; MAX_STATE_DIM],
            [zero; MAX_STATE_DIM],
        );
        for (b, v) in xs.iter_mut().zip(x) {
            *b = Bounded::input(*v);
        }
        // Finiteness in f32 (an f64 beyond f32's range is left to the exact filter).
        let u32_policy = u_policy as f32;
        if !(u32_policy.is_finite() && xs[..n].iter().all(Bounded::is_finite)) {
            return exact(self);
        }
        if !(model.drift_bounded(&xs[..n], &mut f[..n])
            && model.input_matrix_bounded(&xs[..n], &mut g[..n]))
        {
            return exact(self);
        }
        let [low, high] = bounds;
        let (low32, high32) = (f32_towards(low, true), f32_towards(high, false));
        let (mut lo, mut hi) = (low32, high32);
        let reach = low32.abs().max(high32.abs());
        let alpha = Bounded::input(self.alpha);
        // The margin of the condition that set each end of the interval.
        let (mut lo_margin, mut hi_margin) = (0.0f32, 0.0f32);
        for barrier in &self.barriers {
            let (a, b) = barrier.bounded_condition(&f[..n], &g[..n], &xs[..n], alpha);
            if !(a.is_finite() && b.is_finite()) {
                return exact(self);
            }
            let slack = b.error + a.error * reach;
            let m = MARGIN_FACTOR * slack;
            // `need` >= b' + m exactly; each quotient is rounded away from the inside.
            let need = (b.value + m).next_up();
            // The answer's distance from the exact boundary: the tightening, and the computed
            // boundary's own error, over the smallest `|a|` the bound allows.
            let distance = |a_abs: f32| (m + slack) / (a_abs - a.error);
            if a.value > 0.0 {
                let end = (need / a.value).next_up();
                if end > lo {
                    (lo, lo_margin) = (end, distance(a.value));
                }
            } else if a.value < 0.0 {
                let end = (need / a.value).next_down();
                if end < hi {
                    (hi, hi_margin) = (end, distance(-a.value));
                }
            } else if need > 0.0 {
                return exact(self);
            }
        }
        if lo.is_nan() || hi.is_nan() || lo > hi {
            return exact(self);
        }
        let clipped = u32_policy.max(low32).min(high32);
        let u = clipped.max(lo).min(hi);
        let margin = if u == lo {
            lo_margin
        } else if u == hi {
            hi_margin
        } else {
            0.0
        };
        Ok(Filtered {
            u: f64::from(u),
            slack: 0.0,
            feasible: true,
            intervened: u != clipped,
            margin: if margin > 0.0 {
                f64::from(margin.next_up())
            } else {
                0.0
            },
            in_f32: true,
        })
    }
}
