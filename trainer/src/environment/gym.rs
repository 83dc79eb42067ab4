//! Gymnasium environments, stepped in a Python interpreter embedded with PyO3 (the `gym`
//! feature).
//!
//! Embedded rather than a worker process because of the cost per step on top of the
//! environment's own `step` (Pendulum-v1, 2026-12-15, this project's prototypes): 1.3 us in
//! process against 89 us through pipes to a worker.
//!
//! Seeding follows Gymnasium: `reset(seed=...)` when a seed is given, then the environment's
//! own generator; termination and truncation come back apart; action bounds are read from
//! the action space. Observations and actions cross as float32 (an environment's float64
//! observations are rounded once, as the networks read float32 anyway); rewards as float64.
//!
//! Python is found as it was at build time (`PYO3_PYTHON`); its packages come from the
//! virtual environment in `VIRTUAL_ENV` if set, else from the build's interpreter's own
//! virtual environment.
//!
//! A checkpoint cannot hold a Python object, so a snapshot is a replay log: the last seed,
//! the resets since, and the current episode's actions. Restoring replays them and checks the
//! observation it reaches bit for bit; that is exact for environments that draw randomness
//! only when they reset (Gymnasium's classic-control and MuJoCo tasks), and refused for others.

use super::{EnvFailure, TrainEnv};
use envs::{Spec, Step};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyModule, PyTuple};
use serde::{Deserialize, Serialize};
use std::ffi::CString;
use std::sync::{Mutex, OnceLock};

/// The virtual environment of the interpreter the trainer was built against, if it was one.
const BUILD_VENV: Option<&str> = option_env!("TRAINER_GYM_VENV");

/// The Python half: each function is one call from Rust, with plain types across.
const BRIDGE: &str = r#"
import math, os, site, sys

def add_venv(build_venv):
    global PYTHON_ENV
    venv = os.environ.get("VIRTUAL_ENV") or build_venv
    if venv:
        version = f"python{sys.version_info[0]}.{sys.version_info[1]}"
        site.addsitedir(os.path.join(venv, "lib", version, "site-packages"))
    PYTHON_ENV = venv or sys.prefix

def make(env_id):
    import gymnasium as gym
    import numpy as np
    env = gym.make(env_id)
    spaces = gym.spaces
    for what, space in (("observation", env.observation_space), ("action", env.action_space)):
        if not isinstance(space, spaces.Box):
            raise TypeError(f"its {what} space is {type(space).__name__}, not Box")
    lo, hi = env.action_space.low.ravel(), env.action_space.high.ravel()
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError("its action space is unbounded; the policy's actions need bounds")
    if env.spec is None or env.spec.max_episode_steps is None:
        raise ValueError("it has no time limit (max_episode_steps)")
    dt = getattr(env.unwrapped, "dt", 0.0)
    info = (
        int(np.prod(env.observation_space.shape)),
        int(np.prod(env.action_space.shape)),
        env.observation_space.low.astype(np.float32).ravel().tolist(),
        env.observation_space.high.astype(np.float32).ravel().tolist(),
        lo.astype(np.float32).tolist(),
        hi.astype(np.float32).tolist(),
        int(env.spec.max_episode_steps),
        float(dt) if isinstance(dt, (int, float)) and math.isfinite(dt) else 0.0,
        gym.__version__,
    )
    shape = env.action_space.shape
    dtype = env.action_space.dtype
    def reset(seed):
        obs, _ = env.reset(seed=seed)
        return np.asarray(obs, dtype=np.float32).tobytes()
    def step(action):
        a = np.frombuffer(action, dtype=np.float32).reshape(shape).astype(dtype, copy=False)
        obs, reward, terminated, truncated, _ = env.step(a)
        return np.asarray(obs, dtype=np.float32).tobytes(), float(reward), bool(terminated), bool(truncated)
    default_ctrl_c()
    return env, reset, step, info

def default_ctrl_c():
    # Python's SIGINT handler turns Ctrl-C into a KeyboardInterrupt inside env.step, which
    # ends the run as a Python error (a failure to a sweep); the default action ends it the
    # way it ends a native run, by the signal, resumable from its checkpoint.
    import signal, threading
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_DFL)

def time_steps(env_id, n):
    import time
    import gymnasium as gym
    import numpy as np
    env = gym.make(env_id)
    env.reset(seed=0)
    a = np.zeros(env.action_space.shape, dtype=env.action_space.dtype)
    start = time.perf_counter()
    for _ in range(n):
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    elapsed = time.perf_counter() - start
    env.close()
    return elapsed
"#;

/// Python or a Gymnasium environment failed; the message is one line.
#[derive(Debug, thiserror::Error)]
#[error("{GYM}{id}: {what}", GYM = super::GYM_PREFIX)]
pub struct GymError {
    /// The Gymnasium id.
    pub id: String,
    /// What went wrong.
    pub what: String,
}

/// A Gymnasium environment behind [`TrainEnv`].
pub struct GymEnv {
    id: String,
    reset_fn: Py<PyAny>,
    step_fn: Py<PyAny>,
    // Kept so the environment is closed when this is dropped.
    env: Py<PyAny>,
    spec: &'static Spec,
    log: ReplayLog,
}

/// What a checkpoint keeps of a Gymnasium environment (see the module's doc).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
struct ReplayLog {
    seed: Option<u64>,
    resets_since_seed: u64,
    actions: Vec<f32>,
    obs: Vec<f32>,
}

/// One line of a Python exception: its type and message.
fn one_line(py: Python<'_>, err: &PyErr) -> String {
    let text = err.to_string();
    let mut line = text.lines().next().unwrap_or("").trim().to_string();
    if line.is_empty() {
        line = err.get_type(py).to_string();
    }
    line
}

/// The bridge module, loaded once per process.
fn bridge(py: Python<'_>) -> Result<&Bound<'_, PyModule>, String> {
    static MODULE: OnceLock<Result<Py<PyModule>, String>> = OnceLock::new();
    let module = MODULE.get_or_init(|| {
        let code = CString::new(BRIDGE).expect("no NUL in the bridge");
        let load = || -> PyResult<Py<PyModule>> {
            let m =
                PyModule::from_code(py, &code, c"trainer_gym_bridge.py", c"trainer_gym_bridge")?;
            m.getattr("add_venv")?.call1((BUILD_VENV,))?;
            Ok(m.unbind())
        };
        load().map_err(|e| one_line(py, &e))
    });
    match module {
        Ok(m) => Ok(m.bind(py)),
        Err(e) => Err(e.clone()),
    }
}

/// What `make` in the bridge reports: obs and action dims, bounds, time limit, dt, version.
struct SpaceInfo {
    obs_dim: usize,
    act_dim: usize,
    obs_low: Vec<f32>,
    obs_high: Vec<f32>,
    action_low: Vec<f32>,
    action_high: Vec<f32>,
    max_episode_steps: u32,
    dt: f64,
    version: String,
}

/// Every spec [`intern`] has made, in order.
static SPECS: Mutex<Vec<&'static Spec>> = Mutex::new(Vec::new());

/// The spec this process last read from an environment of `id`, if it has made one: what
/// `EnvName::spec` returns without making another.
pub(super) fn seen_spec(id: &str) -> Option<&'static Spec> {
    let name = format!("{}{id}", super::GYM_PREFIX);
    let specs = SPECS.lock().unwrap_or_else(|e| e.into_inner());
    specs.iter().rev().find(|s| s.name == name).copied()
}

/// The spec of a Gymnasium id, interned: `Spec` holds `'static` slices and the trainer makes
/// an environment per evaluation, so each distinct spec is leaked once per process.
fn intern(id: &str, info: SpaceInfo) -> &'static Spec {
    let mut specs = SPECS.lock().unwrap_or_else(|e| e.into_inner());
    let name = format!("{}{id}", super::GYM_PREFIX);
    let same = |s: &Spec| {
        s.name == name
            && (s.obs_dim, s.act_dim, s.max_episode_steps)
                == (info.obs_dim, info.act_dim, info.max_episode_steps)
            && s.obs_low == info.obs_low
            && s.obs_high == info.obs_high
            && s.action_low == info.action_low
            && s.action_high == info.action_high
            && s.dt.to_bits() == info.dt.to_bits()
    };
    if let Some(s) = specs.iter().find(|s| same(s)) {
        return s;
    }
    let leak = |v: Vec<f32>| -> &'static [f32] { Box::leak(v.into_boxed_slice()) };
    let reference = format!("Gymnasium {} {id}", info.version);
    let spec: &'static Spec = Box::leak(Box::new(Spec {
        name: Box::leak(name.into_boxed_str()),
        reference: Box::leak(reference.into_boxed_str()),
        obs_dim: info.obs_dim,
        act_dim: info.act_dim,
        state_dim: 0,
        state_names: &[],
        obs_low: leak(info.obs_low),
        obs_high: leak(info.obs_high),
        action_low: leak(info.action_low),
        action_high: leak(info.action_high),
        max_episode_steps: info.max_episode_steps,
        dt: info.dt,
    }));
    specs.push(spec);
    spec
}

type Info = (
    usize,
    usize,
    Vec<f32>,
    Vec<f32>,
    Vec<f32>,
    Vec<f32>,
    u32,
    f64,
    String,
);

impl GymEnv {
    /// `gymnasium.make(id)`, checked: Box spaces, bounded actions, a time limit.
    pub fn make(id: &str) -> Result<GymEnv, GymError> {
        let fail = |what: String| GymError {
            id: id.to_string(),
            what,
        };
        Python::attach(|py| {
            let bridge = bridge(py).map_err(|e| fail(format!("Python failed to start: {e}")))?;
            let made = bridge.getattr("make").and_then(|f| f.call1((id,)));
            let made = match made {
                Ok(m) => m,
                Err(e) if e.is_instance_of::<pyo3::exceptions::PyImportError>(py) => {
                    // The environment `add_venv` chose when the bridge loaded.
                    let prefix = bridge
                        .getattr("PYTHON_ENV")
                        .and_then(|p| p.extract::<String>())
                        .unwrap_or_default();
                    return Err(fail(format!(
                        "{} (Python environment {prefix}; README: the Gymnasium setup)",
                        one_line(py, &e)
                    )));
                }
                Err(e) => return Err(fail(one_line(py, &e))),
            };
            let (env, reset_fn, step_fn, info): (Py<PyAny>, Py<PyAny>, Py<PyAny>, Info) =
                made.extract().map_err(|e| fail(one_line(py, &e)))?;
            let (obs_dim, act_dim, obs_low, obs_high, action_low, action_high, steps, dt, version) =
                info;
            let spec = intern(
                id,
                SpaceInfo {
                    obs_dim,
                    act_dim,
                    obs_low,
                    obs_high,
                    action_low,
                    action_high,
                    max_episode_steps: steps,
                    dt,
                    version,
                },
            );
            Ok(GymEnv {
                id: id.to_string(),
                reset_fn,
                step_fn,
                env,
                spec,
                log: ReplayLog::default(),
            })
        })
    }

    /// Seconds for `n` steps of a fresh `id` driven from a Python loop, with zero actions
    /// (resetting when an episode ends): the environment's own cost, beside which
    /// `benches/gym_step.rs` measures what stepping it from Rust adds.
    pub fn python_loop_seconds(id: &str, n: u64) -> Result<f64, GymError> {
        let fail = |what: String| GymError {
            id: id.to_string(),
            what,
        };
        Python::attach(|py| {
            let bridge = bridge(py).map_err(|e| fail(format!("Python failed to start: {e}")))?;
            bridge
                .getattr("time_steps")
                .and_then(|f| f.call1((id, n)))
                .and_then(|t| t.extract::<f64>())
                .map_err(|e| fail(one_line(py, &e)))
        })
    }

    /// Rebuilds an environment from a [`TrainEnv::snapshot`] by replaying its log.
    pub fn restore(id: &str, snapshot: &[u8]) -> Result<GymEnv, EnvFailure> {
        let bad = |why: String| EnvFailure::Snapshot {
            name: format!("{}{id}", super::GYM_PREFIX),
            why,
        };
        let log: ReplayLog = postcard::from_bytes(snapshot).map_err(|e| bad(e.to_string()))?;
        let mut env = GymEnv::make(id)?;
        let spec = env.spec;
        if log.obs.len() != spec.obs_dim || !log.actions.len().is_multiple_of(spec.act_dim) {
            return Err(bad("its dimensions are not this environment's".into()));
        }
        let mut obs = vec![0.0f32; spec.obs_dim];
        if log.seed.is_some() || log.resets_since_seed > 0 {
            env.reset(log.seed, &mut obs)?;
            for _ in 1..log.resets_since_seed {
                env.reset(None, &mut obs)?;
            }
        }
        for action in log.actions.chunks_exact(spec.act_dim) {
            env.step(action, &mut obs)?;
        }
        if obs
            .iter()
            .map(|x| x.to_bits())
            .ne(log.obs.iter().map(|x| x.to_bits()))
        {
            return Err(bad(
                "replaying its seed and actions reached another observation (the environment draws randomness while it steps, so its runs cannot resume)".into(),
            ));
        }
        Ok(env)
    }

    fn fail(&self, py: Python<'_>, call: &str, err: &PyErr) -> GymError {
        GymError {
            id: self.id.clone(),
            what: format!("{call} raised {}", one_line(py, err)),
        }
    }

    fn write_obs(&self, bytes: &[u8], obs: &mut [f32]) -> Result<(), GymError> {
        if bytes.len() != 4 * obs.len() {
            return Err(GymError {
                id: self.id.clone(),
                what: format!(
                    "an observation of {} values, the space has {}",
                    bytes.len() / 4,
                    obs.len()
                ),
            });
        }
        for (o, b) in obs.iter_mut().zip(bytes.chunks_exact(4)) {
            *o = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        }
        Ok(())
    }

    fn check_lengths(&self, obs: usize, action: Option<usize>) -> Result<(), EnvFailure> {
        if obs != self.spec.obs_dim {
            return Err(envs::EnvError::ObservationLength {
                expected: self.spec.obs_dim,
                got: obs,
            }
            .into());
        }
        match action {
            Some(got) if got != self.spec.act_dim => Err(envs::EnvError::ActionLength {
                expected: self.spec.act_dim,
                got,
            }
            .into()),
            _ => Ok(()),
        }
    }
}

impl TrainEnv for GymEnv {
    fn spec(&self) -> &'static Spec {
        self.spec
    }

    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) -> Result<(), EnvFailure> {
        self.check_lengths(obs.len(), None)?;
        // A never-seeded environment starts from seed 0, as the `envs` plants do.
        let seed = seed.or(
            if self.log.seed.is_none() && self.log.resets_since_seed == 0 {
                Some(0)
            } else {
                None
            },
        );
        Python::attach(|py| {
            let out = self
                .reset_fn
                .call1(py, (seed,))
                .map_err(|e| self.fail(py, "reset", &e))?;
            let bytes = out
                .cast_bound::<PyBytes>(py)
                .map_err(|e| self.fail(py, "reset", &e.into()))?;
            self.write_obs(bytes.as_bytes(), obs)
        })?;
        match seed {
            Some(s) => {
                self.log.seed = Some(s);
                self.log.resets_since_seed = 1;
            }
            None => self.log.resets_since_seed += 1,
        }
        self.log.actions.clear();
        self.log.obs.clear();
        self.log.obs.extend_from_slice(obs);
        Ok(())
    }

    fn reset_to_state(&mut self, _state: &[f64], _obs: &mut [f32]) -> Result<(), EnvFailure> {
        Err(GymError {
            id: self.id.clone(),
            what: "a Gymnasium environment cannot be reset to a given state; use a seed".into(),
        }
        .into())
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Result<Step, EnvFailure> {
        self.check_lengths(obs.len(), Some(action.len()))?;
        if !action.iter().all(|a| a.is_finite()) {
            return Err(envs::EnvError::NonFiniteAction.into());
        }
        let mut raw = Vec::with_capacity(4 * action.len());
        for a in action {
            raw.extend_from_slice(&a.to_le_bytes());
        }
        let step = Python::attach(|py| -> Result<Step, GymError> {
            let out = self
                .step_fn
                .call1(py, (PyBytes::new(py, &raw),))
                .map_err(|e| self.fail(py, "step", &e))?;
            let out = out
                .cast_bound::<PyTuple>(py)
                .map_err(|e| self.fail(py, "step", &e.into()))?;
            let (bytes, reward, terminated, truncated): (Bound<'_, PyBytes>, f64, bool, bool) =
                out.extract().map_err(|e| self.fail(py, "step", &e))?;
            self.write_obs(bytes.as_bytes(), obs)?;
            Ok(Step {
                reward,
                terminated,
                truncated,
            })
        })?;
        self.log.actions.extend_from_slice(action);
        self.log.obs.clear();
        self.log.obs.extend_from_slice(obs);
        Ok(step)
    }

    fn snapshot(&self) -> Vec<u8> {
        postcard::to_allocvec(&self.log).expect("a replay log always serialises")
    }
}

impl Drop for GymEnv {
    fn drop(&mut self) {
        // Closing releases the simulator (MuJoCo's model and data); a failure to close is
        // of no consequence to the run.
        Python::attach(|py| {
            let _ = self.env.call_method0(py, "close");
        });
    }
}
