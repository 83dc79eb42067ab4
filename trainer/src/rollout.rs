//! `trainer rollout`: replay actions through an environment and print the trajectory as CSV,
//! optionally with a PNG of every state ([`rollout_rendered`]).
//!
//! The CSV has the header `t,action0[,action1...],obs0,obs1,...,reward,terminated,truncated`,
//! a first row `t = -1` with the reset observation (empty action and reward cells), then one
//! row per step until the actions run out or the episode terminates or is truncated. Floats are
//! printed in Rust's shortest round-trip form, so parsing a cell gives back the exact value.
//!
//! ```
//! use trainer::rollout::{Reset, parse_actions, rollout};
//! let actions = parse_actions("2.0\n-2.0\n", 1).unwrap();
//! let mut csv = Vec::new();
//! rollout(&"pendulum".parse().unwrap(), Reset::State(vec![0.1, 0.0]), &actions, &mut csv).unwrap();
//! assert_eq!(String::from_utf8(csv).unwrap().lines().count(), 1 + 1 + 2);
//! ```

use crate::environment::{EnvFailure, EnvName, TrainEnv};
use envs::render::{Frame, Render, SIDE};
use std::io::{self, Write};
use std::path::Path;

/// How the episode starts.
///
/// ```
/// use trainer::rollout::{Reset, parse_actions, rollout};
/// let actions = parse_actions("0.0\n", 1).unwrap();
/// // Gymnasium's reset(seed=7), or an explicit (theta, thetadot).
/// for reset in [Reset::Seed(7), Reset::State(vec![3.0, 0.0])] {
///     let mut csv = Vec::new();
///     rollout(&"pendulum".parse().unwrap(), reset, &actions, &mut csv).unwrap();
///     assert_eq!(String::from_utf8(csv).unwrap().lines().count(), 3);
/// }
/// ```
#[derive(Clone, Debug, PartialEq)]
pub enum Reset {
    /// From the environment's reset distribution with this seed (NumPy's stream, as Gymnasium).
    Seed(u64),
    /// From this physical state (pendulum: theta, thetadot; mountain car: position, velocity).
    State(Vec<f64>),
}

/// What went wrong in a rollout.
#[derive(Debug, thiserror::Error)]
pub enum RolloutError {
    /// A line of the actions file is not `act_dim` comma-separated numbers.
    #[error("actions line {line}: {reason}")]
    BadActionLine {
        /// 1-based line number.
        line: usize,
        /// What is wrong with it.
        reason: String,
    },
    /// The initial state was refused.
    #[error("initial state: {0}")]
    InitialState(EnvFailure),
    /// An action was refused by the environment.
    #[error("actions line {line}: {source}")]
    Step {
        /// 1-based line number of the action.
        line: usize,
        /// The environment's reason.
        source: EnvFailure,
    },
    /// Writing the CSV failed.
    #[error("writing the trajectory: {0}")]
    Write(#[from] io::Error),
    /// A frame (or the folder for them) could not be written.
    #[error("{0}: {1}")]
    Frames(String, io::Error),
    /// `--render` named a folder that already holds files.
    #[error("{0} is not empty; frames go into a new or empty folder")]
    FramesNotEmpty(String),
}

/// Parses an actions file: one action per line, components separated by commas; blank lines
/// are skipped; NaN and infinities are refused here, before anything is simulated.
///
/// ```
/// use trainer::rollout::parse_actions;
/// assert_eq!(parse_actions("0.5, -1\n\n1,2\n", 2).unwrap(), vec![vec![0.5, -1.0], vec![1.0, 2.0]]);
/// assert!(parse_actions("0.5\n", 2).is_err());
/// ```
pub fn parse_actions(text: &str, act_dim: usize) -> Result<Vec<Vec<f32>>, RolloutError> {
    let mut actions = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let bad = |reason: String| RolloutError::BadActionLine {
            line: i + 1,
            reason,
        };
        let values = line
            .split(',')
            .map(|cell| match cell.trim().parse::<f32>() {
                Ok(v) if v.is_finite() => Ok(v),
                _ => Err(bad(format!("'{}' is not a finite number", cell.trim()))),
            })
            .collect::<Result<Vec<f32>, _>>()?;
        if values.len() != act_dim {
            return Err(bad(format!(
                "expected {act_dim} comma-separated value(s), found {}",
                values.len()
            )));
        }
        actions.push(values);
    }
    Ok(actions)
}

/// Parses `--init-state`: comma-separated numbers.
///
/// ```
/// assert_eq!(trainer::rollout::parse_state("0.5,-1").unwrap(), vec![0.5, -1.0]);
/// assert!(trainer::rollout::parse_state("0.5,x").is_err());
/// ```
pub fn parse_state(text: &str) -> Result<Vec<f64>, String> {
    text.split(',')
        .map(|cell| {
            cell.trim()
                .parse::<f64>()
                .map_err(|_| format!("'{}' is not a number", cell.trim()))
        })
        .collect()
}

fn write_row(
    out: &mut impl Write,
    t: i64,
    action: Option<&[f32]>,
    act_dim: usize,
    obs: &[f32],
    step: Option<envs::Step>,
) -> io::Result<()> {
    write!(out, "{t}")?;
    for i in 0..act_dim {
        match action {
            Some(a) => write!(out, ",{:?}", a[i])?,
            None => write!(out, ",")?,
        }
    }
    for o in obs {
        write!(out, ",{o:?}")?;
    }
    match step {
        Some(s) => writeln!(out, ",{:?},{},{}", s.reward, s.terminated, s.truncated),
        None => writeln!(out, ",,false,false"),
    }
}

/// Runs one episode from `reset` through `actions`, writing the CSV trajectory to `out`.
/// Returns the number of steps taken.
///
/// ```
/// use trainer::rollout::{Reset, rollout};
/// let mut csv = Vec::new();
/// let steps = rollout(&"mountain-car".parse().unwrap(), Reset::Seed(1), &vec![vec![1.0]; 5], &mut csv).unwrap();
/// assert_eq!(steps, 5);
/// ```
pub fn rollout(
    name: &EnvName,
    reset: Reset,
    actions: &[Vec<f32>],
    out: &mut impl Write,
) -> Result<usize, RolloutError> {
    let mut env = name.make().map_err(RolloutError::InitialState)?;
    run(env.as_mut(), reset, actions, out, |_, _| Ok(()))
}

/// [`rollout`] of a built-in plant that also writes a 64x64 PNG of every state into `dir`,
/// which must be new or empty: `frame-0000.png` after the reset, then one per step.
///
/// ```
/// use trainer::rollout::{Reset, rollout_rendered};
/// let dir = tempfile::tempdir().unwrap();
/// let frames = dir.path().join("frames");
/// let id = envs::EnvId::Pendulum;
/// rollout_rendered(id, Reset::Seed(0), &vec![vec![0.0]; 3], &mut Vec::new(), &frames).unwrap();
/// assert!(frames.join("frame-0003.png").exists());
/// ```
pub fn rollout_rendered(
    id: envs::EnvId,
    reset: Reset,
    actions: &[Vec<f32>],
    out: &mut impl Write,
    dir: &Path,
) -> Result<usize, RolloutError> {
    let frames_dir = |e: io::Error| RolloutError::Frames(dir.display().to_string(), e);
    match std::fs::read_dir(dir) {
        Ok(mut entries) => {
            if entries.next().is_some() {
                return Err(RolloutError::FramesNotEmpty(dir.display().to_string()));
            }
        }
        Err(e) if e.kind() == io::ErrorKind::NotFound => {}
        Err(e) => return Err(frames_dir(e)),
    }
    let mut env = id.make_with(envs::math::Math::Host);
    let mut frame = Frame::new();
    run(&mut env, reset, actions, out, |env, t| {
        if t == 0 {
            // Only once the reset is accepted, so that bad input leaves nothing behind.
            std::fs::create_dir_all(dir).map_err(frames_dir)?;
        }
        env.render(&mut frame);
        let path = dir.join(format!("frame-{t:04}.png"));
        write_png(&path, &frame).map_err(|e| RolloutError::Frames(path.display().to_string(), e))
    })
}

/// Encodes `frame` as an 8-bit RGB PNG at `path`, atomically.
fn write_png(path: &Path, frame: &Frame) -> io::Result<()> {
    let mut bytes = Vec::new();
    let mut encoder = png::Encoder::new(&mut bytes, SIDE as u32, SIDE as u32);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    encoder
        .write_header()
        .and_then(|mut w| w.write_image_data(frame.rgb()))
        .map_err(io::Error::other)?;
    artifacts::write_atomic(path, &bytes)
}

/// The episode itself; `seen(env, t)` is called after the reset (`t = 0`) and after each
/// step `t` (from 1).
fn run<E: TrainEnv + ?Sized>(
    env: &mut E,
    reset: Reset,
    actions: &[Vec<f32>],
    out: &mut impl Write,
    mut seen: impl FnMut(&E, usize) -> Result<(), RolloutError>,
) -> Result<usize, RolloutError> {
    let spec = env.spec();
    let obs = &mut vec![0.0f32; spec.obs_dim][..];
    match reset {
        Reset::Seed(seed) => env.reset(Some(seed), obs),
        Reset::State(state) => env.reset_to_state(&state, obs),
    }
    .map_err(RolloutError::InitialState)?;
    seen(env, 0)?;

    write!(out, "t")?;
    for i in 0..spec.act_dim {
        write!(out, ",action{i}")?;
    }
    for i in 0..spec.obs_dim {
        write!(out, ",obs{i}")?;
    }
    writeln!(out, ",reward,terminated,truncated")?;
    write_row(out, -1, None, spec.act_dim, obs, None)?;

    let mut steps = 0;
    for (t, action) in actions.iter().enumerate() {
        let step = env.step(action, obs).map_err(|source| RolloutError::Step {
            line: t + 1,
            source,
        })?;
        write_row(out, t as i64, Some(action), spec.act_dim, obs, Some(step))?;
        steps += 1;
        seen(env, steps)?;
        if step.done() {
            break;
        }
    }
    Ok(steps)
}
