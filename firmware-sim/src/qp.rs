//! The CBF-QP safety filter on clarabel: the same problem as `safety_filter::solve`, solved
//! by an interior-point QP solver whose data is updated in place every tick.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus,
};
use safety_filter::{Constraint, Filtered};
use std::time::Instant;

/// Tolerances tight enough for the closed form and clarabel to agree to 1e-6. clarabel's own
/// equilibration is off: it is computed once, from the data at set-up, so it cannot follow the
/// per-tick updates (it made clarabel cycle to its iteration limit); `fill` scales each row.
const TOLERANCE: f64 = 1e-13;
/// The slack problem's weight (1e4) makes it less well scaled; at 1e-11 clarabel ran out of
/// iterations on some states, at 1e-9 it still agrees with the closed form to 1e-6.
const SLACK_TOLERANCE: f64 = 1e-9;
/// A solution further than this from the clipped policy action counts as an intervention
/// (the interior-point answer is within about 1e-7 of an inactive bound, not on it).
const INTERVENTION: f64 = 1e-6;

/// One solve's answer with its cost.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QpSolve {
    /// The filtered action and what it took.
    pub filtered: Filtered,
    /// Interior-point iterations, summed over the hard and (if used) the slack problem.
    pub iterations: u32,
    /// Host wall time of the solve(s), microseconds.
    pub micros: f64,
}

/// Why clarabel gave no usable answer; the firmware then applies its safe action.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum QpError {
    /// The number of conditions differs from the filter's.
    #[error("expected {expected} barrier conditions, got {got}")]
    Conditions {
        /// Conditions the solver was built for.
        expected: usize,
        /// Conditions given.
        got: usize,
    },
    /// clarabel rejected the data or ended without a solution.
    #[error("clarabel: {0}")]
    Solver(String),
}

/// Two persistent clarabel solvers over `N` barrier conditions: the hard problem
/// `min (u - u_p)^2` s.t. `a_i u >= b_i`, `low <= u <= high`, and the slack problem
/// `min (u - u_p)^2 + w s^2` s.t. `a_i u + s >= b_i`, `s >= 0`, the same bounds, used only
/// when clarabel proves the hard one infeasible. Both are built once; each tick updates
/// `q`, `A` and `b` in place (presolve off, so the sparsity pattern never changes).
///
/// ```
/// use firmware_sim::qp::QpFilter;
/// use safety_filter::Constraint;
/// let mut qp = QpFilter::new(1, [-2.0, 2.0], 1e4).unwrap();
/// let out = qp.solve(&[Constraint { a: -3.0, b: -0.5 }], 2.0, [-2.0, 2.0]).unwrap();
/// assert!((out.filtered.u - 0.5 / 3.0).abs() < 1e-6 && out.filtered.feasible);
/// ```
pub struct QpFilter {
    n: usize,
    bounds: [f64; 2],
    hard: DefaultSolver<f64>,
    soft: DefaultSolver<f64>,
    q_hard: Vec<f64>,
    a_hard: Vec<f64>,
    b_hard: Vec<f64>,
    q_soft: Vec<f64>,
    a_soft: Vec<f64>,
    b_soft: Vec<f64>,
}

fn settings(tolerance: f64) -> clarabel::solver::DefaultSettings<f64> {
    DefaultSettingsBuilder::default()
        .verbose(false)
        .presolve_enable(false)
        .equilibrate_enable(false)
        .tol_gap_abs(tolerance)
        .tol_gap_rel(tolerance)
        .tol_feas(tolerance)
        .build()
        .expect("constant settings are valid")
}

fn solver_error(e: impl std::fmt::Display) -> QpError {
    QpError::Solver(e.to_string())
}

impl QpFilter {
    /// Builds the solvers for `n` barrier conditions, input bounds and slack weight.
    pub fn new(n: usize, bounds: [f64; 2], slack_weight: f64) -> Result<Self, QpError> {
        let mut qp = QpFilter {
            n,
            bounds,
            hard: Self::build_hard(n, bounds)?,
            soft: Self::build_soft(n, bounds, slack_weight)?,
            q_hard: vec![0.0],
            a_hard: vec![0.0; n + 2],
            q_soft: vec![0.0, 0.0],
            b_hard: vec![0.0; n + 2],
            a_soft: vec![0.0; 2 * n + 3],
            b_soft: vec![0.0; n + 3],
        };
        qp.fill(&vec![Constraint { a: 0.0, b: 0.0 }; n]);
        Ok(qp)
    }

    // Rows: the n conditions `-a_i u <= -b_i`, then `u <= high` and `-u <= -low`.
    fn build_hard(n: usize, [low, high]: [f64; 2]) -> Result<DefaultSolver<f64>, QpError> {
        let p = CscMatrix::new(1, 1, vec![0, 1], vec![0], vec![2.0]);
        let mut vals = vec![-1.0; n];
        vals.extend([1.0, -1.0]);
        let a = CscMatrix::new(n + 2, 1, vec![0, n + 2], (0..n + 2).collect(), vals);
        let mut b = vec![0.0; n];
        b.extend([high, -low]);
        DefaultSolver::new(
            &p,
            &[0.0],
            &a,
            &b,
            &[NonnegativeConeT(n + 2)],
            settings(TOLERANCE),
        )
        .map_err(solver_error)
    }

    // Variables (u, s). Rows: `-a_i u - s <= -b_i`, `u <= high`, `-u <= -low`, `-s <= 0`.
    fn build_soft(
        n: usize,
        [low, high]: [f64; 2],
        weight: f64,
    ) -> Result<DefaultSolver<f64>, QpError> {
        let p = CscMatrix::new(2, 2, vec![0, 1, 2], vec![0, 1], vec![2.0, 2.0 * weight]);
        let mut rows: Vec<usize> = (0..n + 2).collect();
        rows.extend(0..n);
        rows.push(n + 2);
        let mut vals = vec![-1.0; n];
        vals.extend([1.0, -1.0]);
        vals.extend(vec![-1.0; n]);
        vals.push(-1.0);
        let a = CscMatrix::new(n + 3, 2, vec![0, n + 2, 2 * n + 3], rows, vals);
        let mut b = vec![0.0; n];
        b.extend([high, -low, 0.0]);
        DefaultSolver::new(
            &p,
            &[0.0, 0.0],
            &a,
            &b,
            &[NonnegativeConeT(n + 3)],
            settings(SLACK_TOLERANCE),
        )
        .map_err(solver_error)
    }

    fn fill(&mut self, conditions: &[Constraint]) {
        let [low, high] = self.bounds;
        let n = self.n;
        for (i, k) in conditions.iter().enumerate() {
            // Normalised rows, as in `safety_filter::solve`: the same half-lines, unit-free
            // slack. Unnormalised, the conditions' sizes differ by 1e3 and clarabel cycled to
            // its iteration limit.
            let k = k.normalized();
            self.a_hard[i] = -k.a;
            self.b_hard[i] = -k.b;
            self.a_soft[i] = -k.a;
            self.b_soft[i] = -k.b;
        }
        self.a_hard[n] = 1.0;
        self.a_hard[n + 1] = -1.0;
        self.b_hard[n] = high;
        self.b_hard[n + 1] = -low;
        self.a_soft[n] = 1.0;
        self.a_soft[n + 1] = -1.0;
        for v in &mut self.a_soft[n + 2..] {
            *v = -1.0;
        }
        self.b_soft[n] = high;
        self.b_soft[n + 1] = -low;
        self.b_soft[n + 2] = 0.0;
    }

    /// Filters the policy's action `u_policy` under the tick's barrier conditions and input
    /// bounds (the actuator's range, narrowed by its rate limit).
    pub fn solve(
        &mut self,
        conditions: &[Constraint],
        u_policy: f64,
        bounds: [f64; 2],
    ) -> Result<QpSolve, QpError> {
        if conditions.len() != self.n {
            return Err(QpError::Conditions {
                expected: self.n,
                got: conditions.len(),
            });
        }
        let start = Instant::now();
        self.bounds = bounds;
        self.fill(conditions);
        let clipped = u_policy.clamp(self.bounds[0], self.bounds[1]);
        self.q_hard[0] = -2.0 * u_policy;
        self.hard.update_q(&self.q_hard).map_err(solver_error)?;
        self.hard.update_A(&self.a_hard).map_err(solver_error)?;
        self.hard.update_b(&self.b_hard).map_err(solver_error)?;
        self.hard.solve();
        let mut iterations = self.hard.info.iterations;
        let filtered = match self.hard.solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {
                let u = self.hard.solution.x[0];
                Filtered {
                    u,
                    slack: 0.0,
                    feasible: true,
                    intervened: (u - clipped).abs() > INTERVENTION,
                    margin: 0.0,
                    in_f32: false,
                }
            }
            // Proven infeasible, or no progress towards a solution: the slack problem, which is
            // always feasible, decides.
            SolverStatus::PrimalInfeasible
            | SolverStatus::AlmostPrimalInfeasible
            | SolverStatus::MaxIterations
            | SolverStatus::InsufficientProgress => {
                self.q_soft[0] = -2.0 * u_policy;
                self.soft.update_q(&self.q_soft).map_err(solver_error)?;
                self.soft.update_A(&self.a_soft).map_err(solver_error)?;
                self.soft.update_b(&self.b_soft).map_err(solver_error)?;
                self.soft.solve();
                iterations += self.soft.info.iterations;
                match self.soft.solution.status {
                    SolverStatus::Solved | SolverStatus::AlmostSolved => {
                        let u = self.soft.solution.x[0];
                        let s = self.soft.solution.x[1];
                        Filtered {
                            u,
                            slack: s.max(0.0),
                            feasible: false,
                            intervened: (u - clipped).abs() > INTERVENTION,
                            margin: 0.0,
                            in_f32: false,
                        }
                    }
                    status => return Err(QpError::Solver(format!("slack problem: {status:?}"))),
                }
            }
            status => return Err(QpError::Solver(format!("{status:?}"))),
        };
        Ok(QpSolve {
            filtered,
            iterations,
            micros: start.elapsed().as_secs_f64() * 1e6,
        })
    }
}
