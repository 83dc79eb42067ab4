//! Linear barriers and the CBF condition they give at a state.

use envs::bounded::Bounded;
use envs::real::Real;
use envs::{ControlAffine, MAX_STATE_DIM};

/// Most barriers one filter keeps (cartpole: two cart-position and two pole-rate barriers).
pub const MAX_BARRIERS: usize = 4;

/// A barrier `h(x) = c·x + d`; the safe set is `h(x) >= 0`.
///
/// A bound on a state component that the input drives directly (a rate) is one barrier. A bound
/// on a position, which the input reaches only through its rate, uses the exponential-CBF form
/// `h = k (limit - p) - p_dot` ([`LinearBarrier::position_upper`]): keeping it non-negative keeps
/// `limit - p` non-negative too, since `d/dt (limit - p) >= -k (limit - p)`.
///
/// ```
/// use safety_filter::LinearBarrier;
/// let b = LinearBarrier::upper(1, 6.0, 2); // omega <= 6
/// assert_eq!(b.value(&[0.0, 4.0]), 2.0);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct LinearBarrier {
    /// Coefficients `c` over the state (unused entries zero).
    pub c: [f64; MAX_STATE_DIM],
    /// Offset `d`.
    pub d: f64,
    /// Length of the state it applies to.
    pub state_dim: usize,
}

impl LinearBarrier {
    /// `x[index] <= limit`.
    ///
    /// ```
    /// let b = safety_filter::LinearBarrier::upper(0, 1.0, 2);
    /// assert!(b.value(&[1.5, 0.0]) < 0.0);
    /// ```
    pub fn upper(index: usize, limit: f64, state_dim: usize) -> Self {
        let mut c = [0.0; MAX_STATE_DIM];
        if let Some(ci) = c.get_mut(index) {
            *ci = -1.0;
        }
        LinearBarrier {
            c,
            d: limit,
            state_dim,
        }
    }

    /// `x[index] >= limit`.
    ///
    /// ```
    /// let b = safety_filter::LinearBarrier::lower(0, -1.0, 2);
    /// assert!(b.value(&[-1.5, 0.0]) < 0.0);
    /// ```
    pub fn lower(index: usize, limit: f64, state_dim: usize) -> Self {
        let mut c = [0.0; MAX_STATE_DIM];
        if let Some(ci) = c.get_mut(index) {
            *ci = 1.0;
        }
        LinearBarrier {
            c,
            d: -limit,
            state_dim,
        }
    }

    /// Position `x[pos] <= limit` through its rate `x[rate]`, with decay rate `k` (1/s):
    /// `h = k (limit - x[pos]) - x[rate]`.
    ///
    /// ```
    /// let b = safety_filter::LinearBarrier::position_upper(0, 2, 1.0, 2.0, 4);
    /// // 0.5 m from the limit, closing at 1 m/s: h = 2 * 0.5 - 1 = 0.
    /// assert_eq!(b.value(&[0.5, 0.0, 1.0, 0.0]), 0.0);
    /// ```
    pub fn position_upper(pos: usize, rate: usize, limit: f64, k: f64, state_dim: usize) -> Self {
        let mut c = [0.0; MAX_STATE_DIM];
        if let Some(cp) = c.get_mut(pos) {
            *cp = -k;
        }
        if let Some(cr) = c.get_mut(rate) {
            *cr = -1.0;
        }
        LinearBarrier {
            c,
            d: k * limit,
            state_dim,
        }
    }

    /// Position `x[pos] >= limit` through its rate: `h = k (x[pos] - limit) + x[rate]`.
    ///
    /// ```
    /// let b = safety_filter::LinearBarrier::position_lower(0, 2, -1.0, 2.0, 4);
    /// assert_eq!(b.value(&[-0.5, 0.0, -1.0, 0.0]), 0.0);
    /// ```
    pub fn position_lower(pos: usize, rate: usize, limit: f64, k: f64, state_dim: usize) -> Self {
        let mut c = [0.0; MAX_STATE_DIM];
        if let Some(cp) = c.get_mut(pos) {
            *cp = k;
        }
        if let Some(cr) = c.get_mut(rate) {
            *cr = 1.0;
        }
        LinearBarrier {
            c,
            d: -k * limit,
            state_dim,
        }
    }

    /// `h(x)` (components of `x` past `state_dim` are ignored).
    ///
    /// ```
    /// let b = safety_filter::LinearBarrier::lower(1, -6.0, 2);
    /// assert_eq!(b.value(&[0.0, -6.0]), 0.0);
    /// ```
    pub fn value(&self, x: &[f64]) -> f64 {
        self.value_in(x)
    }

    /// `h(x)` in any [`Real`].
    fn value_in<R: Real>(&self, x: &[R]) -> R {
        self.c
            .iter()
            .zip(x)
            .take(self.state_dim)
            .fold(R::constant(0.0), |acc, (c, x)| acc + R::constant(*c) * *x)
            + R::constant(self.d)
    }

    /// The CBF condition `Lf h + Lg h u >= -alpha h` at `x` as `a u >= b`, for a plant with one
    /// input: `a = c·g(x)`, `b = -alpha h(x) - c·f(x)`.
    ///
    /// ```
    /// use envs::pendulum::Pendulum;
    /// use safety_filter::LinearBarrier;
    /// let b = LinearBarrier::upper(1, 6.0, 2);
    /// let k = b.condition(&Pendulum::default(), &[0.0, 6.0], 1.0);
    /// // g = (0, 3), so a = -3; upright and at the bound: b = 0.
    /// assert_eq!((k.a, k.b), (-3.0, 0.0));
    /// ```
    pub fn condition(&self, model: &dyn ControlAffine, x: &[f64], alpha: f64) -> Constraint {
        let n = self.state_dim.min(MAX_STATE_DIM).min(x.len());
        let (mut f, mut g) = ([0.0; MAX_STATE_DIM], [0.0; MAX_STATE_DIM]);
        model.drift(&x[..n], &mut f[..n]);
        model.input_matrix(&x[..n], &mut g[..n]);
        let lf: f64 = self.c[..n].iter().zip(&f[..n]).map(|(c, f)| c * f).sum();
        let lg: f64 = self.c[..n].iter().zip(&g[..n]).map(|(c, g)| c * g).sum();
        Constraint {
            a: lg,
            b: -alpha * self.value(x) - lf,
        }
    }
}

/// One CBF condition on a scalar input: `a u >= b`.
///
/// ```
/// let k = safety_filter::Constraint { a: 2.0, b: 1.0 };
/// assert!(k.holds(0.5, 0.0) && !k.holds(0.4, 0.0));
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Constraint {
    /// `Lg h(x)`.
    pub a: f64,
    /// `-alpha h(x) - Lf h(x)`.
    pub b: f64,
}

impl Constraint {
    /// Whether `a u >= b - tol`.
    ///
    /// ```
    /// let k = safety_filter::Constraint { a: -1.0, b: 0.0 };
    /// assert!(k.holds(-1.0, 0.0));
    /// ```
    pub fn holds(&self, u: f64, tol: f64) -> bool {
        self.a * u >= self.b - tol
    }

    /// The same half-line with `max(|a|, |b|) = 1` (unchanged if both are zero).
    ///
    /// ```
    /// let k = safety_filter::Constraint { a: -4.0, b: 2.0 }.normalized();
    /// assert_eq!((k.a, k.b), (-1.0, 0.5));
    /// ```
    pub fn normalized(&self) -> Constraint {
        let n = self.a.abs().max(self.b.abs());
        if n > 0.0 {
            Constraint {
                a: self.a / n,
                b: self.b / n,
            }
        } else {
            *self
        }
    }
}

/// A barrier over the state: a [`LinearBarrier`] or the energy barrier of a swinging body.
///
/// ```
/// use safety_filter::{Barrier, LinearBarrier};
/// let b = Barrier::from(LinearBarrier::upper(1, 6.0, 2));
/// assert_eq!(b.value(&[0.0, 5.0]), 1.0);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum Barrier {
    /// `h = c·x + d`.
    Linear(LinearBarrier),
    /// A cap on a swinging body's rate that gravity cannot break:
    /// `h = max_rate^2 - rate^2 - 2 G (1 + cos angle)`, the margin left at the bottom of a free
    /// swing (angle 0 upright, `rate_dot = G sin(angle) + ...`). A free swing conserves
    /// `rate^2 + 2 G cos(angle)`, so `h` changes only through the input, and `u = 0` always
    /// satisfies the CBF condition: unlike a linear rate bound, this safe set stays invariant
    /// with bounded torque.
    SwingRate {
        /// Index of the angle in the state.
        angle: usize,
        /// Index of its rate.
        rate: usize,
        /// Largest rate allowed anywhere on the swing, 1/s.
        max_rate: f64,
        /// `G`, the coefficient of `sin(angle)` in the rate's acceleration, 1/s^2.
        gravity_gain: f64,
    },
}

impl From<LinearBarrier> for Barrier {
    fn from(b: LinearBarrier) -> Self {
        Barrier::Linear(b)
    }
}

impl Barrier {
    /// `h(x)`.
    ///
    /// ```
    /// use safety_filter::Barrier;
    /// let b = Barrier::SwingRate { angle: 0, rate: 1, max_rate: 6.0, gravity_gain: 15.0 };
    /// // Hanging at rest: the whole 36 of headroom; upright at rest: 36 - 60 < 0.
    /// assert_eq!(b.value(&[core::f64::consts::PI, 0.0]), 36.0);
    /// assert!(b.value(&[0.0, 0.0]) < 0.0);
    /// ```
    pub fn value(&self, x: &[f64]) -> f64 {
        self.value_in(x, f64::NAN)
    }

    /// `h(x)` in any [`Real`]; a state too short for the barrier reads `missing`.
    fn value_in<R: Real>(&self, x: &[R], missing: R) -> R {
        match *self {
            Barrier::Linear(ref b) => b.value_in(x),
            Barrier::SwingRate {
                angle,
                rate,
                max_rate,
                gravity_gain,
            } => {
                let (th, w) = (
                    x.get(angle).copied().unwrap_or(missing),
                    x.get(rate).copied().unwrap_or(missing),
                );
                R::constant(max_rate) * R::constant(max_rate)
                    - w * w
                    - R::constant(2.0) * R::constant(gravity_gain) * (R::constant(1.0) + th.cos())
            }
        }
    }

    /// Writes `dh/dx` (length of `grad`; components past the state are left zero).
    fn gradient_in<R: Real>(&self, x: &[R], grad: &mut [R], missing: R) {
        grad.iter_mut().for_each(|g| *g = R::constant(0.0));
        match *self {
            Barrier::Linear(ref b) => {
                for (g, c) in grad.iter_mut().zip(&b.c).take(b.state_dim) {
                    *g = R::constant(*c);
                }
            }
            Barrier::SwingRate {
                angle,
                rate,
                gravity_gain,
                ..
            } => {
                let th = x.get(angle).copied().unwrap_or(missing);
                let w = x.get(rate).copied().unwrap_or(missing);
                if let Some(g) = grad.get_mut(angle) {
                    *g = R::constant(2.0) * R::constant(gravity_gain) * th.sin();
                }
                if let Some(g) = grad.get_mut(rate) {
                    *g = R::constant(-2.0) * w;
                }
            }
        }
    }

    /// The condition `(a, b)` from the model's `f(x)` and `g(x)`, in any [`Real`].
    fn terms_in<R: Real>(&self, f: &[R], g: &[R], x: &[R], alpha: R, missing: R) -> (R, R) {
        let mut dh = [R::constant(0.0); MAX_STATE_DIM];
        let n = x.len().min(MAX_STATE_DIM);
        self.gradient_in(x, &mut dh[..n], missing);
        let zero = R::constant(0.0);
        let lf = dh[..n]
            .iter()
            .zip(f)
            .fold(zero, |acc, (d, f)| acc + *d * *f);
        let lg = dh[..n]
            .iter()
            .zip(g)
            .fold(zero, |acc, (d, g)| acc + *d * *g);
        (lg, -alpha * self.value_in(x, missing) - lf)
    }

    /// The condition at `x` in f32 with error bounds, from the model's bounded `f(x)` and
    /// `g(x)` (see [`BarrierFilter::filter_f32`](crate::BarrierFilter::filter_f32)).
    pub(crate) fn bounded_condition(
        &self,
        f: &[Bounded],
        g: &[Bounded],
        x: &[Bounded],
        alpha: Bounded,
    ) -> (Bounded, Bounded) {
        let missing = Bounded {
            value: f32::NAN,
            error: f32::INFINITY,
        };
        self.terms_in(f, g, x, alpha, missing)
    }

    /// The CBF condition at `x` for a one-input plant with `state_dim` states, as `a u >= b`:
    /// `a = dh/dx · g(x)`, `b = -alpha h(x) - dh/dx · f(x)`.
    ///
    /// ```
    /// use envs::pendulum::Pendulum;
    /// use safety_filter::Barrier;
    /// let b = Barrier::SwingRate { angle: 0, rate: 1, max_rate: 6.0, gravity_gain: 15.0 };
    /// let k = b.condition(&Pendulum::default(), &[1.0, 2.0], 2, 1.0);
    /// // The swing's energy changes only through torque: Lf h = 0, Lg h = -2 w * 3.
    /// assert!((k.a + 12.0).abs() < 1e-12 && (k.b + b.value(&[1.0, 2.0])).abs() < 1e-12);
    /// ```
    pub fn condition(
        &self,
        model: &dyn ControlAffine,
        x: &[f64],
        state_dim: usize,
        alpha: f64,
    ) -> Constraint {
        let n = state_dim.min(MAX_STATE_DIM).min(x.len());
        let (mut f, mut g) = ([0.0; MAX_STATE_DIM], [0.0; MAX_STATE_DIM]);
        model.drift(&x[..n], &mut f[..n]);
        model.input_matrix(&x[..n], &mut g[..n]);
        let (a, b) = self.terms_in(&f[..n], &g[..n], &x[..n], alpha, f64::NAN);
        Constraint { a, b }
    }
}
