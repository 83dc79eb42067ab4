//! What a run trains on, chosen by name: one of the `envs` plants (`pendulum`), one seen
//! through its camera (`pixels:pendulum`, [`crate::pixels`]), a Gymnasium environment (`gym:HalfCheetah-v5`, with the `gym` feature), or a plant that the program
//! embedding the trainer registered with [`register`] (its own `envs::Plant`, no fork of
//! `envs`).
//!
//! Every kind is a [`TrainEnv`]: the interface of `envs::Env` that the trainer steps, plus a
//! snapshot for checkpoints, so a run on any of them resumes exactly.
//!
//! ```
//! use trainer::environment::EnvName;
//! let name: EnvName = "pendulum".parse().unwrap();
//! let mut env = name.make().unwrap();
//! let mut obs = vec![0.0f32; env.spec().obs_dim];
//! env.reset(Some(0), &mut obs).unwrap();
//! let step = env.step(&[0.5], &mut obs).unwrap();
//! assert!(step.reward <= 0.0);
//! assert_eq!("gym:Hopper-v5".parse::<EnvName>().unwrap().to_string(), "gym:Hopper-v5");
//! ```

#[cfg(feature = "gym")]
pub mod gym;

use crate::pixels::{self, PixelEnv, PixelTask};
use envs::math::Math;
use envs::{AnyEnv, Env, EnvError, EnvId, Episode, Plant, Spec, Step};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::sync::Mutex;

/// The prefix that names a Gymnasium environment: `gym:<id>`, where `<id>` is anything
/// `gymnasium.make` takes, `module:Name-v0` included.
pub const GYM_PREFIX: &str = "gym:";

/// The prefix that names a built-in plant seen through its camera: `pixels:<plant>`.
pub const PIXELS_PREFIX: &str = "pixels:";

/// The longest Gymnasium id accepted (Gymnasium's own ids are under 40 characters).
pub const MAX_GYM_ID: usize = 200;

/// An environment by name, as the configuration and the command line write it.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub enum EnvName {
    /// One of the `envs` crate's plants.
    Native(EnvId),
    /// One of them observed as stacked camera frames ([`crate::pixels::PixelEnv`]).
    Pixels(PixelTask),
    /// A Gymnasium id, stepped in an embedded Python.
    Gym(String),
    /// A plant registered with [`register`] by the program running the trainer.
    Registered(&'static str),
}

/// Why an environment could not be made, restored or stepped.
#[derive(Debug, thiserror::Error)]
pub enum EnvFailure {
    /// The environment refused an input.
    #[error(transparent)]
    Refused(#[from] EnvError),
    /// The name is not an environment this program knows.
    #[error(
        "unknown environment {0:?}; expected one of {names}, or gym:<id> for a Gymnasium environment",
        names = known_names().join(", ")
    )]
    Unknown(String),
    /// A Gymnasium environment, and this trainer was built without Python.
    #[error(
        "{GYM_PREFIX}{0}: this trainer was built without Gymnasium support; build it with `--features gym` (README: the Gymnasium setup)"
    )]
    NoGymSupport(String),
    /// Python or the Gymnasium environment failed.
    #[cfg(feature = "gym")]
    #[error(transparent)]
    Gym(#[from] gym::GymError),
    /// A controller needs the plant's state, and this environment shows none.
    #[error(
        "{0} shows no plant state; a controller that plans on the state needs one of the built-in plants"
    )]
    NoState(String),
    /// A checkpoint's environment state could not be restored.
    #[error("the checkpointed state of {name} does not restore: {why}")]
    Snapshot {
        /// The environment.
        name: String,
        /// What is wrong.
        why: String,
    },
}

/// What the trainer needs of an environment: `envs::Env`'s calls and a snapshot for
/// checkpoints ([`EnvName::restore`] rebuilds it).
pub trait TrainEnv: Send {
    /// Dimensions, bounds and time base.
    fn spec(&self) -> &'static Spec;
    /// Starts an episode; `Some(seed)` reseeds as Gymnasium's `reset(seed=...)` does.
    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) -> Result<(), EnvFailure>;
    /// Starts an episode from an explicit physical state.
    fn reset_to_state(&mut self, state: &[f64], obs: &mut [f32]) -> Result<(), EnvFailure>;
    /// Advances one step with an action in the environment's own units.
    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Result<Step, EnvFailure>;
    /// Everything needed to continue exactly from here, for a checkpoint.
    fn snapshot(&self) -> Vec<u8>;
    /// The plant's physical state, if this environment has one to show (a Gymnasium
    /// environment does not).
    fn state(&self) -> Option<&[f64]> {
        None
    }
}

// Every `envs` environment: the built-in plants (`AnyEnv`) and registered ones (`Episode<P>`).
impl<E: Env + Serialize + Send> TrainEnv for E {
    fn spec(&self) -> &'static Spec {
        Env::spec(self)
    }
    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) -> Result<(), EnvFailure> {
        Ok(Env::reset(self, seed, obs)?)
    }
    fn reset_to_state(&mut self, state: &[f64], obs: &mut [f32]) -> Result<(), EnvFailure> {
        Ok(Env::reset_to_state(self, state, obs)?)
    }
    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Result<Step, EnvFailure> {
        Ok(Env::step(self, action, obs)?)
    }
    fn snapshot(&self) -> Vec<u8> {
        postcard::to_allocvec(self).expect("an environment always serialises")
    }
    fn state(&self) -> Option<&[f64]> {
        Some(Env::state(self))
    }
}

/// Rebuilds a registered plant's environment from its snapshot.
type Restore = fn(&[u8]) -> Result<Box<dyn TrainEnv>, postcard::Error>;

/// A registered plant: how to make it and how to restore it.
#[derive(Clone, Copy)]
struct Registration {
    spec: &'static Spec,
    make: fn() -> Box<dyn TrainEnv>,
    restore: Restore,
}

static REGISTRY: Mutex<Vec<Registration>> = Mutex::new(Vec::new());

fn registry() -> std::sync::MutexGuard<'static, Vec<Registration>> {
    // The list is only ever pushed to whole: a panic elsewhere leaves it consistent.
    REGISTRY.lock().unwrap_or_else(|e| e.into_inner())
}

/// Why [`register`] refused a plant.
#[derive(Debug, PartialEq, Eq, thiserror::Error)]
pub enum RegisterError {
    /// The plant's `SPEC.name` is taken (by a built-in plant or an earlier registration).
    #[error("an environment named {0:?} exists already")]
    Taken(&'static str),
    /// The name is empty, starts with `gym:` or holds characters other than letters,
    /// digits, `-` and `_`.
    #[error("{0:?} is not a usable environment name (letters, digits, - and _; not gym:)")]
    BadName(&'static str),
}

/// Makes a plant of the embedding program available under its `SPEC.name`, as Gymnasium's
/// `register` does for Python environments: `--env <name>` then trains on it, and its runs
/// checkpoint and resume like any other.
///
/// ```
/// use trainer::environment::{EnvName, register};
/// // A plant outside `envs` would go here; mountain car's name is taken by the built-in one.
/// assert!(register::<envs::mountain_car::MountainCar>().is_err());
/// ```
pub fn register<P>() -> Result<(), RegisterError>
where
    P: Plant + Default + Serialize + DeserializeOwned + Send + 'static,
{
    let name = P::SPEC.name;
    let usable = !name.is_empty()
        && !name.starts_with(GYM_PREFIX)
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
    if !usable {
        return Err(RegisterError::BadName(name));
    }
    let mut list = registry();
    if name.parse::<EnvId>().is_ok() || list.iter().any(|r| r.spec.name == name) {
        return Err(RegisterError::Taken(name));
    }
    list.push(Registration {
        spec: P::SPEC,
        make: || Box::new(Episode::new(P::default())),
        restore: |bytes| Ok(Box::new(postcard::from_bytes::<Episode<P>>(bytes)?)),
    });
    Ok(())
}

/// Every name `--env` takes besides `gym:<id>`: the built-in plants, the same through their
/// cameras, then registered ones.
pub fn known_names() -> Vec<&'static str> {
    let mut names: Vec<&'static str> = EnvId::ALL.iter().map(|id| id.name()).collect();
    names.extend(
        EnvId::ALL
            .iter()
            .map(|id| pixels::spec(PixelTask::paper(*id)).name),
    );
    names.extend(registry().iter().map(|r| r.spec.name));
    names
}

impl EnvName {
    /// A fresh environment.
    pub fn make(&self) -> Result<Box<dyn TrainEnv>, EnvFailure> {
        match self {
            // Gymnasium's own `sin` and `cos` on this machine, so a native plant gives
            // Gymnasium's bits (`envs::math`).
            EnvName::Native(id) => Ok(Box::new(id.make_with(Math::Host))),
            EnvName::Pixels(task) => Ok(Box::new(PixelEnv::new(*task))),
            EnvName::Registered(name) => Ok((lookup(name)?.make)()),
            EnvName::Gym(id) => make_gym(id),
        }
    }

    /// The environment a [`TrainEnv::snapshot`] was taken of.
    pub fn restore(&self, snapshot: &[u8]) -> Result<Box<dyn TrainEnv>, EnvFailure> {
        let bad = |why: String| EnvFailure::Snapshot {
            name: self.to_string(),
            why,
        };
        match self {
            EnvName::Native(_) => {
                let env: AnyEnv = postcard::from_bytes(snapshot).map_err(|e| bad(e.to_string()))?;
                if Env::spec(&env).name != self.to_string() {
                    return Err(bad(format!("it is of {}", Env::spec(&env).name)));
                }
                Ok(Box::new(env))
            }
            EnvName::Pixels(task) => {
                let env = PixelEnv::restore(*task, snapshot).map_err(|e| bad(e.to_string()))?;
                if env.plant() != task.plant {
                    let plant = env.plant().name();
                    return Err(bad(format!("it is of {PIXELS_PREFIX}{plant}")));
                }
                Ok(Box::new(env))
            }
            EnvName::Registered(name) => {
                (lookup(name)?.restore)(snapshot).map_err(|e| bad(e.to_string()))
            }
            EnvName::Gym(id) => restore_gym(id, snapshot),
        }
    }

    /// The environment's specification (a Gymnasium environment is made to read it, once per
    /// process).
    pub fn spec(&self) -> Result<&'static Spec, EnvFailure> {
        match self {
            EnvName::Native(id) => Ok(id.spec()),
            EnvName::Pixels(task) => Ok(pixels::spec(*task)),
            EnvName::Registered(name) => Ok(lookup(name)?.spec),
            EnvName::Gym(id) => match seen_gym_spec(id) {
                Some(spec) => Ok(spec),
                None => Ok(self.make()?.spec()),
            },
        }
    }

    /// The built-in plant trained on, from its state or through its camera.
    ///
    /// ```
    /// use trainer::environment::EnvName;
    /// let plant = |name: &str| name.parse::<EnvName>().unwrap().plant();
    /// assert_eq!(plant("pixels:reacher@4"), Some(envs::EnvId::Reacher));
    /// assert_eq!(plant("reacher"), Some(envs::EnvId::Reacher));
    /// assert_eq!(plant("gym:Pendulum-v1"), None);
    /// ```
    pub fn plant(&self) -> Option<EnvId> {
        match self {
            EnvName::Native(id) => Some(*id),
            EnvName::Pixels(task) => Some(task.plant),
            EnvName::Registered(_) | EnvName::Gym(_) => None,
        }
    }

    /// Plant steps per agent step: a pixel task's action repeat, 1 for anything else.
    ///
    /// ```
    /// use trainer::environment::EnvName;
    /// let repeat = |name: &str| name.parse::<EnvName>().unwrap().action_repeat();
    /// assert_eq!((repeat("pixels:reacher@4"), repeat("pixels:pendulum"), repeat("reacher")), (4, 3, 1));
    /// ```
    pub fn action_repeat(&self) -> u8 {
        match self {
            EnvName::Pixels(task) => task.action_repeat(),
            _ => 1,
        }
    }

    /// The shape (height, width, channels) of an observation that is an image stack.
    ///
    /// ```
    /// use trainer::environment::EnvName;
    /// let name: EnvName = "pixels:pendulum".parse().unwrap();
    /// assert_eq!(name.image(), Some([64, 64, 9]));
    /// assert_eq!("pendulum".parse::<EnvName>().unwrap().image(), None);
    /// ```
    pub fn image(&self) -> Option<[usize; 3]> {
        matches!(self, EnvName::Pixels(_)).then_some(pixels::IMAGE)
    }
}

fn lookup(name: &str) -> Result<Registration, EnvFailure> {
    registry()
        .iter()
        .find(|r| r.spec.name == name)
        .copied()
        .ok_or_else(|| EnvFailure::Unknown(name.to_string()))
}

#[cfg(feature = "gym")]
fn make_gym(id: &str) -> Result<Box<dyn TrainEnv>, EnvFailure> {
    Ok(Box::new(gym::GymEnv::make(id)?))
}

#[cfg(feature = "gym")]
fn restore_gym(id: &str, snapshot: &[u8]) -> Result<Box<dyn TrainEnv>, EnvFailure> {
    Ok(Box::new(gym::GymEnv::restore(id, snapshot)?))
}

#[cfg(feature = "gym")]
fn seen_gym_spec(id: &str) -> Option<&'static Spec> {
    gym::seen_spec(id)
}

#[cfg(not(feature = "gym"))]
fn seen_gym_spec(_id: &str) -> Option<&'static Spec> {
    None
}

#[cfg(not(feature = "gym"))]
fn make_gym(id: &str) -> Result<Box<dyn TrainEnv>, EnvFailure> {
    Err(EnvFailure::NoGymSupport(id.to_string()))
}

#[cfg(not(feature = "gym"))]
fn restore_gym(id: &str, _snapshot: &[u8]) -> Result<Box<dyn TrainEnv>, EnvFailure> {
    Err(EnvFailure::NoGymSupport(id.to_string()))
}

impl std::str::FromStr for EnvName {
    type Err = EnvFailure;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if let Some(id) = s.strip_prefix(GYM_PREFIX) {
            let usable = !id.is_empty()
                && id.len() <= MAX_GYM_ID
                && id
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || "-_.:/".contains(c));
            return if usable {
                Ok(EnvName::Gym(id.to_string()))
            } else {
                Err(EnvFailure::Unknown(s.to_string()))
            };
        }
        if let Some(plant) = s.strip_prefix(PIXELS_PREFIX) {
            return plant
                .parse::<PixelTask>()
                .map(EnvName::Pixels)
                .map_err(|_| EnvFailure::Unknown(s.to_string()));
        }
        if let Ok(id) = s.parse::<EnvId>() {
            return Ok(EnvName::Native(id));
        }
        registry()
            .iter()
            .find(|r| r.spec.name == s)
            .map(|r| EnvName::Registered(r.spec.name))
            .ok_or_else(|| EnvFailure::Unknown(s.to_string()))
    }
}

impl std::fmt::Display for EnvName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            EnvName::Native(id) => f.write_str(id.name()),
            EnvName::Pixels(task) => write!(f, "{PIXELS_PREFIX}{task}"),
            EnvName::Gym(id) => write!(f, "{GYM_PREFIX}{id}"),
            EnvName::Registered(name) => f.write_str(name),
        }
    }
}

impl Serialize for EnvName {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for EnvName {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let text = String::deserialize(d)?;
        text.parse().map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_unknown_names_list_the_known_ones() {
        for text in [
            "pendulum",
            "reacher",
            "gym:Pendulum-v1",
            "gym:my_pkg.envs:Arm-v0",
            "pixels:cartpole-swingup",
        ] {
            assert_eq!(text.parse::<EnvName>().unwrap().to_string(), text);
        }
        let err = "cartpole".parse::<EnvName>().unwrap_err().to_string();
        assert!(
            err.contains("cartpole-swingup") && err.contains("gym:<id>"),
            "{err}"
        );
        for bad in ["gym:", "gym:a b", "gym:x;y", "nope"] {
            assert!(bad.parse::<EnvName>().is_err(), "{bad}");
        }
    }

    #[test]
    fn a_native_snapshot_restores_mid_episode() {
        let name: EnvName = "cartpole-swingup".parse().unwrap();
        let mut env = name.make().unwrap();
        let mut obs = vec![0.0; 5];
        env.reset(Some(4), &mut obs).unwrap();
        env.step(&[0.3], &mut obs).unwrap();
        let mut copy = name.restore(&env.snapshot()).unwrap();
        let (mut a, mut b) = (obs.clone(), obs);
        assert_eq!(
            env.step(&[-0.2], &mut a).unwrap(),
            copy.step(&[-0.2], &mut b).unwrap()
        );
        assert_eq!(a, b);
        let other: EnvName = "pendulum".parse().unwrap();
        assert!(matches!(
            other.restore(&env.snapshot()),
            Err(EnvFailure::Snapshot { .. })
        ));
    }

    #[cfg(not(feature = "gym"))]
    #[test]
    fn gym_names_need_the_feature() {
        let name: EnvName = "gym:Pendulum-v1".parse().unwrap();
        let err = name.make().err().unwrap().to_string();
        assert!(err.contains("--features gym"), "{err}");
    }
}
