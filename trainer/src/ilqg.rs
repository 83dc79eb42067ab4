//! iLQG (Tassa, Erez and Todorov 2012, "Synthesis and stabilization of complex behaviors
//! through online trajectory optimization"): model-predictive control that, at every step,
//! improves a plan of the next [`Settings::horizon`] actions by iterative LQG on the plant's
//! own model and applies the plan's first action. It is the upper anchor of the DDPG paper's
//! Table 1 (a planner with the true model scores 1, a random policy 0).
//!
//! The model is the `envs` plant itself, a copy whose state is set before each prediction, so
//! the planner predicts exactly the dynamics and the reward that score it. Derivatives are
//! central finite differences of that step: the dynamics' Jacobians and the step cost's
//! (`-reward`) gradient and Hessian. Actions stay in their bounds by clamping in the forward
//! pass (the plants clip them anyway); the backward pass is regularised on `Q_uu` with the
//! adaptive `mu` of Tassa et al. It needs the plant's state, not its observation: it stands
//! for "planning with the true model", which no learned policy has.
//!
//! This is not for a microcontroller (hundreds of model steps per control step) and not a
//! general optimiser: plants with a few states and actions, smooth enough rewards.
//!
//! ```
//! use envs::{Env, EnvId};
//! use trainer::ilqg::{Ilqg, Settings};
//! let mut planner = Ilqg::new(EnvId::Pendulum, Settings::for_plant(EnvId::Pendulum));
//! let mut action = [0.0f32];
//! planner.act(&[0.1, 0.0], &mut action); // near upright, leaning: push it back
//! assert!(action[0] < 0.0 && action[0] >= -2.0);
//! ```

use envs::{AnyEnv, Env, EnvId, Spec};
use nalgebra::{DMatrix, DVector};

/// How far and how hard the planner looks ahead.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Settings {
    /// Steps of the plan.
    pub horizon: usize,
    /// iLQG iterations per control step, warm-started from the last step's shifted plan.
    pub iterations: usize,
    /// Iterations at an episode's first step, from a plan of zero actions.
    pub first_iterations: usize,
}

impl Settings {
    /// Our settings per plant, chosen so that the plan spans the motion the task needs
    /// (a swing-up, a reach) at a cost of seconds per episode.
    pub fn for_plant(id: EnvId) -> Settings {
        let horizon = match id {
            // 1.5 s at 0.05 s: measured best of 20, 30, 40, 60, 100 (longer plans, with no
            // value at their end, settle in worse local optima: -216 at 40, -451 at 100).
            EnvId::Pendulum => 30,
            // 1 s at 0.01 s: DMC's swing-up takes about two.
            EnvId::CartpoleSwingup => 100,
            // 1 s at 0.02 s: the episode itself.
            EnvId::Reacher => 50,
            // A reward flat until the hill top gives a local planner nothing to climb: it
            // holds still (return 0), however far it looks.
            EnvId::MountainCar => 100,
        };
        Settings {
            horizon,
            iterations: 5,
            first_iterations: 50,
        }
    }
}

/// Finite-difference step in each state and action coordinate: large enough that a
/// float32-rounded plant still gives clean second differences, small enough for their
/// truncation error (h^2 = 1e-6 relative) not to matter.
const FD_STEP: f64 = 1e-3;
/// Line-search step sizes of the forward pass, largest first (Tassa et al.).
const LINE_SEARCH: [f64; 8] = [1.0, 0.5, 0.25, 0.125, 0.0625, 0.03, 0.01, 0.003];
/// Bounds of the regularisation `mu` on `Q_uu`.
const MU_MIN: f64 = 1e-6;
const MU_MAX: f64 = 1e10;
/// The share of `mu` added to `Q_uu` itself.
const ACTION_RIDGE: f64 = 1e-6;
/// The most `mu` a control step starts from.
const MU_RESTART: f64 = 1.0;

/// The planner: the plant's model, the current plan and its regularisation.
pub struct Ilqg {
    model: AnyEnv,
    spec: &'static Spec,
    settings: Settings,
    /// `horizon x act_dim` actions in the plant's units.
    plan: Vec<f64>,
    fresh: bool,
    mu: f64,
    obs: Vec<f32>,
    action: Vec<f32>,
}

/// A rolled-out plan: states `0..=horizon`, each step's cost, and whether the plant
/// terminated before each step (then it is frozen and costs nothing).
struct Trajectory {
    states: Vec<Vec<f64>>,
    costs: Vec<f64>,
    ended: Vec<bool>,
    total: f64,
}

/// Per step of the plan, the feedforward `k_t` and the feedback `K_t` of `du = k + K dx`.
type Gains = (Vec<DVector<f64>>, Vec<DMatrix<f64>>);

/// A step's linearisation: `x' ~ fx dx + fu du`, and the cost's quadratic model.
struct StepModel {
    fx: DMatrix<f64>,
    fu: DMatrix<f64>,
    lx: DVector<f64>,
    lu: DVector<f64>,
    lxx: DMatrix<f64>,
    luu: DMatrix<f64>,
    lux: DMatrix<f64>,
}

impl Ilqg {
    /// A planner for plant `id`, with a plan of zero actions.
    pub fn new(id: EnvId, settings: Settings) -> Self {
        let model = id.make_with(envs::math::Math::Host);
        let spec = Env::spec(&model);
        Ilqg {
            plan: vec![0.0; settings.horizon * spec.act_dim],
            fresh: true,
            mu: 1.0,
            obs: vec![0.0; spec.obs_dim],
            action: vec![0.0; spec.act_dim],
            model,
            spec,
            settings,
        }
    }

    /// Forgets the plan: the next [`Ilqg::act`] starts an episode.
    pub fn reset(&mut self) {
        self.plan.fill(0.0);
        self.fresh = true;
        self.mu = 1.0;
    }

    /// Plans from `state` and writes the first action (in the plant's units), then shifts the
    /// plan by one step for the next call.
    pub fn act(&mut self, state: &[f64], action: &mut [f32]) {
        let iterations = if self.fresh {
            self.settings.first_iterations
        } else {
            self.settings.iterations
        };
        self.fresh = false;
        // A plan that could not be improved last step left mu high; the plant has moved since.
        self.mu = self.mu.min(MU_RESTART);
        let mut current = self.rollout(state, &self.plan.clone());
        for _ in 0..iterations {
            match self.improve(state, &current) {
                Some(better) => current = better,
                None if self.mu >= MU_MAX => break,
                None => {}
            }
        }
        let m = self.spec.act_dim;
        for (a, u) in action.iter_mut().zip(&self.plan[..m]) {
            *a = *u as f32;
        }
        self.plan.rotate_left(m);
        let n = self.plan.len();
        let last = self.plan[n - 2 * m..n - m].to_vec();
        self.plan[n - m..].copy_from_slice(&last);
    }

    /// The model's next state and cost (`-reward`) from `x` under `u`, and whether it
    /// terminated. A state the plant refuses costs infinitely much.
    fn predict(&mut self, x: &[f64], u: &[f64]) -> (Vec<f64>, f64, bool) {
        for (a, u) in self.action.iter_mut().zip(u) {
            *a = *u as f32;
        }
        if self.model.reset_to_state(x, &mut self.obs).is_err() {
            return (x.to_vec(), f64::INFINITY, true);
        }
        match self.model.step(&self.action, &mut self.obs) {
            Ok(step) => (self.model.state().to_vec(), -step.reward, step.terminated),
            Err(_) => (x.to_vec(), f64::INFINITY, true),
        }
    }

    fn clamp(&self, u: &mut [f64]) {
        for ((u, lo), hi) in u
            .iter_mut()
            .zip(self.spec.action_low)
            .zip(self.spec.action_high)
        {
            *u = u.clamp(f64::from(*lo), f64::from(*hi));
        }
    }

    fn rollout(&mut self, x0: &[f64], plan: &[f64]) -> Trajectory {
        let m = self.spec.act_dim;
        let mut t = Trajectory {
            states: vec![x0.to_vec()],
            costs: vec![],
            ended: vec![],
            total: 0.0,
        };
        let mut ended = false;
        for u in plan.chunks_exact(m) {
            let x = t.states.last().expect("starts with x0").clone();
            t.ended.push(ended);
            if ended {
                t.states.push(x);
                t.costs.push(0.0);
                continue;
            }
            let (next, cost, terminated) = self.predict(&x, u);
            ended = terminated;
            t.states.push(next);
            t.costs.push(cost);
            t.total += cost;
        }
        t
    }

    /// The model's step from `z = (x, u)` moved by `FD_STEP` times each `(coordinate, sign)`.
    fn predict_moved(&mut self, z: &[f64], n: usize, moves: &[(usize, f64)]) -> (Vec<f64>, f64) {
        let mut w = z.to_vec();
        for &(i, sign) in moves {
            w[i] += sign * FD_STEP;
        }
        let (next, cost, _) = self.predict(&w[..n], &w[n..]);
        (next, cost)
    }

    /// Central differences of the step at `(x, u)`, whose cost is `cost`.
    fn linearise(&mut self, x: &[f64], u: &[f64], cost: f64) -> StepModel {
        let (n, m) = (x.len(), u.len());
        let d = n + m;
        let z: Vec<f64> = x.iter().chain(u).copied().collect();
        let h = FD_STEP;
        let mut fz = DMatrix::zeros(n, d);
        let mut cz = DVector::zeros(d);
        let mut czz = DMatrix::zeros(d, d);
        for i in 0..d {
            let (xp, cp) = self.predict_moved(&z, n, &[(i, 1.0)]);
            let (xm, cm) = self.predict_moved(&z, n, &[(i, -1.0)]);
            for r in 0..n {
                fz[(r, i)] = (xp[r] - xm[r]) / (2.0 * h);
            }
            cz[i] = (cp - cm) / (2.0 * h);
            czz[(i, i)] = (cp - 2.0 * cost + cm) / (h * h);
        }
        for i in 0..d {
            for j in i + 1..d {
                let mut c = |si, sj| self.predict_moved(&z, n, &[(i, si), (j, sj)]).1;
                let v = (c(1.0, 1.0) - c(1.0, -1.0) - c(-1.0, 1.0) + c(-1.0, -1.0)) / (4.0 * h * h);
                czz[(i, j)] = v;
                czz[(j, i)] = v;
            }
        }
        // The cost's curvature, made positive semi-definite: the plants' rewards are not
        // convex (pendulum's wrapped angle has a cusp hanging down, where differences give a
        // curvature of -1e3), and a negative model curvature sends the backward pass away.
        // The line search still takes only steps that lower the true cost.
        let eigen = czz.symmetric_eigen();
        let clipped = eigen.eigenvalues.map(|v| v.max(0.0));
        let czz =
            &eigen.eigenvectors * DMatrix::from_diagonal(&clipped) * eigen.eigenvectors.transpose();
        StepModel {
            fx: fz.columns(0, n).into_owned(),
            fu: fz.columns(n, m).into_owned(),
            lx: cz.rows(0, n).into_owned(),
            lu: cz.rows(n, m).into_owned(),
            lxx: czz.view((0, 0), (n, n)).into_owned(),
            luu: czz.view((n, n), (m, m)).into_owned(),
            lux: czz.view((n, 0), (m, n)).into_owned(),
        }
    }

    /// One iLQG iteration from `current`: linearise, backward pass, line search. Returns the
    /// better trajectory (and keeps its plan), or `None` if no step size improved it.
    fn improve(&mut self, x0: &[f64], current: &Trajectory) -> Option<Trajectory> {
        let m = self.spec.act_dim;
        let plan = self.plan.clone();
        let models: Vec<Option<StepModel>> = (0..self.settings.horizon)
            .map(|t| {
                (!current.ended[t] && current.costs[t].is_finite()).then(|| {
                    let u = &plan[t * m..(t + 1) * m];
                    self.linearise(&current.states[t], u, current.costs[t])
                })
            })
            .collect();
        let (k, big_k) = loop {
            match self.backward(&models) {
                Some(gains) => break gains,
                None if self.mu >= MU_MAX => return None,
                None => self.mu = (self.mu * 10.0).max(1e-4),
            }
        };
        for alpha in LINE_SEARCH {
            let mut candidate = plan.clone();
            let mut x = x0.to_vec();
            let mut trajectory = Trajectory {
                states: vec![x.clone()],
                costs: vec![],
                ended: vec![],
                total: 0.0,
            };
            let mut ended = false;
            for t in 0..self.settings.horizon {
                let dx = DVector::from_iterator(
                    x.len(),
                    x.iter().zip(&current.states[t]).map(|(a, b)| a - b),
                );
                let du = &k[t] * alpha + &big_k[t] * dx;
                let u = &mut candidate[t * m..(t + 1) * m];
                for (u, d) in u.iter_mut().zip(du.iter()) {
                    *u += d;
                }
                self.clamp(u);
                trajectory.ended.push(ended);
                let (next, cost) = if ended {
                    (x.clone(), 0.0)
                } else {
                    let (next, cost, terminated) = self.predict(&x, &candidate[t * m..(t + 1) * m]);
                    ended = terminated;
                    (next, cost)
                };
                trajectory.total += cost;
                trajectory.costs.push(cost);
                trajectory.states.push(next.clone());
                x = next;
            }
            if trajectory.total < current.total {
                self.plan = candidate;
                self.mu = (self.mu / 4.0).max(MU_MIN);
                return Some(trajectory);
            }
        }
        self.mu = (self.mu * 10.0).min(MU_MAX);
        None
    }

    /// The backward pass: feedforward `k_t` and feedback `K_t` per step, or `None` if some
    /// `Q_uu + mu fu' fu` is not positive definite at the current `mu`.
    fn backward(&self, models: &[Option<StepModel>]) -> Option<Gains> {
        let (n, m) = (self.spec.state_dim, self.spec.act_dim);
        let mut vx = DVector::zeros(n);
        let mut vxx = DMatrix::zeros(n, n);
        let mut k = vec![DVector::zeros(m); models.len()];
        let mut big_k = vec![DMatrix::zeros(m, n); models.len()];
        for (t, model) in models.iter().enumerate().rev() {
            let Some(s) = model else {
                // A frozen (terminated) step: nothing to control, value passes unchanged.
                continue;
            };
            let qx = &s.lx + s.fx.transpose() * &vx;
            let qu = &s.lu + s.fu.transpose() * &vx;
            let qxx = &s.lxx + s.fx.transpose() * &vxx * &s.fx;
            let quu = &s.luu + s.fu.transpose() * &vxx * &s.fu;
            let qux = &s.lux + s.fu.transpose() * &vxx * &s.fx;
            // The gains come from V_xx regularised by mu (Tassa et al. 2012, eq. 10), which
            // keeps the step near the trajectory in state space; the value from the plain Qs.
            let vreg = &vxx + DMatrix::identity(n, n) * self.mu;
            // A saturated action (the plant clips it) moves nothing: fu = 0 and luu = 0. A
            // ridge in action space keeps Q_uu invertible there, and its gains zero.
            let quu_reg = &s.luu
                + s.fu.transpose() * &vreg * &s.fu
                + DMatrix::identity(m, m) * (self.mu * ACTION_RIDGE);
            let qux_reg = &s.lux + s.fu.transpose() * &vreg * &s.fx;
            let chol = quu_reg.cholesky()?;
            let kt = -chol.solve(&qu);
            let kk = -chol.solve(&qux_reg);
            vx = &qx + kk.transpose() * &quu * &kt + kk.transpose() * &qu + qux.transpose() * &kt;
            let v =
                &qxx + kk.transpose() * &quu * &kk + kk.transpose() * &qux + qux.transpose() * &kk;
            vxx = (&v + v.transpose()) * 0.5;
            k[t] = kt;
            big_k[t] = kk;
        }
        Some((k, big_k))
    }
}
