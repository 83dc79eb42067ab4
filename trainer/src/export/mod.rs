//! `trainer export`: from a trained actor to a `policy-core` int8 policy file.
//!
//! 1. **Fold.** Batch norm (eval statistics) folds into the linear layer before it (per
//!    output; after a convolution, per filter), and the actor's input batch norm into its
//!    first layer. Observation normalisation becomes the file's input transform. What remains
//!    is plain float convolutions, for an actor on pixels, and a plain float MLP: ReLU hidden
//!    layers and a tanh output.
//! 2. **Calibrate.** Rollouts of the deterministic float actor (on seeds of their own,
//!    [`CALIBRATION_SEED_BASE`]) give the states the deployed policy visits; they run through
//!    the folded network. Each input component's range is mapped onto `[-1, 1]` (folded into
//!    the first layer), and every activation tensor's range (its minimum and maximum, always
//!    including 0) sets its int8 scale and zero point, asymmetric per tensor as in TFLite.
//!    An image's bytes need none of it: `b / 255` is int8 `b - 128` exactly.
//! 3. **Quantise.** Weights are symmetric int8 per output channel (`[-127, 127]`; a
//!    convolution's per filter). Biases are
//!    int32 in accumulator units, with the input zero point folded in and corrected for the
//!    mean shift that quantisation leaves in each output over the calibration states (bias
//!    correction). The weights go into the kernel's packed layout (`policy_core::layout`).
//!    The hidden layers requantise with an integer multiplier per output over a power of two
//!    per layer (`policy_core::quant::layer_shift` and `multiplier`), and the output layer's
//!    accumulators are dequantised in float for tanh.
//!
//! 4. **Parity.** The int8 path (and the f32 path) against the trainer's own float actor:
//!    action errors over the newest replay states (the final policy with its exploration
//!    noise), and returns over the evaluation seeds.
//!
//! Each stage is a module: [`fold`], [`calibrate`], [`quantize`], [`parity`]; [`host`] loads
//! either kind of file on the host.
//!
//! ```no_run
//! use trainer::export::{ExportOptions, export_run};
//! let report = export_run("runs/pendulum".as_ref(), "pendulum.policy".as_ref(), &ExportOptions::default()).unwrap();
//! println!("max |int8 - float| = {}", report.max_abs_error);
//! ```

pub mod calibrate;
pub mod fold;
pub mod host;
pub mod parity;
pub mod quantize;

pub use calibrate::CALIBRATION_SEED_BASE;
pub use fold::{FloatLayer, FoldedActor, FoldedConv};
pub use host::{
    HOST_LAYERS, HOST_MAPS, HOST_PATCH, HOST_WIDTH, HostPolicy, HostScratch, image_bytes,
};
pub use parity::{ParityReport, ReturnChange, evaluate_policy};
pub use quantize::quantize;

use crate::agent::Agent;
use crate::eval::{EVAL_SEED_BASE, evaluate_agent};
use crate::replay::Memory;
use crate::train::{TrainError, load_checkpoint};
use calibrate::rollout_states;
use policy_core::LoadError;
use policy_core::format::MAX_ENV_NAME;
use std::path::{Path, PathBuf};

/// Why an export failed.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The run folder or its checkpoint could not be used.
    #[error(transparent)]
    Run(#[from] TrainError),
    /// The replay buffer holds no transition to compare the paths on.
    #[error("{0}: the run has taken no step yet; train before exporting")]
    NoSteps(PathBuf),
    /// `--out` (or the file beside it) is one of the run's own files.
    #[error("{0}: that is the run's own file; choose an --out outside the run's files")]
    WouldOverwriteRun(PathBuf),
    /// An output path holds a device, pipe or folder, or a file not to be replaced.
    #[error(transparent)]
    Output(#[from] artifacts::OutputError),
    /// More golden vectors were asked for than there are held-out states.
    #[error("--golden {asked}: the run has {held_out} held-out states to draw golden vectors from")]
    GoldenBeyondHeldOut {
        /// Golden vectors asked for.
        asked: usize,
        /// Held-out states.
        held_out: usize,
    },
    /// The file written does not load back (an export bug).
    #[error("{path}: the exported policy does not load: {source}")]
    DoesNotLoad {
        /// The file.
        path: PathBuf,
        /// Why.
        source: LoadError,
    },
    /// The environment's name does not fit a policy file.
    #[error("the environment's name {0:?} is longer than a policy file's {MAX_ENV_NAME} bytes")]
    EnvNameTooLong(String),
    /// A policy file names an environment this trainer does not have.
    #[error("the policy was trained on `{0}`, which is not an environment here")]
    UnknownEnv(String),
    /// An environment refused an input during calibration or evaluation.
    #[error("environment: {0}")]
    Env(#[from] crate::environment::EnvFailure),
    /// Writing an output file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The reason.
        source: std::io::Error,
    },
}

/// Export settings.
#[derive(Clone, Debug)]
pub struct ExportOptions {
    /// Leave out the f32 weights (a smaller file for int8-only firmware).
    pub int8_only: bool,
    /// States from rollouts of the deterministic actor that calibrate activation ranges and
    /// bias correction; as many of the newest replay states are held out for the parity
    /// report's action errors. `None`: [`CALIBRATION_STATES`], or [`CALIBRATION_IMAGES`] for
    /// an actor on pixels.
    pub calibration_states: Option<usize>,
    /// Evaluation episodes in the parity report.
    pub episodes: usize,
    /// Golden vectors written beside the policy (at most the held-out states).
    pub golden: usize,
    /// Replace existing output files (else an existing one is refused before any work).
    pub force: bool,
}

impl Default for ExportOptions {
    fn default() -> Self {
        ExportOptions {
            int8_only: false,
            calibration_states: None,
            episodes: 10,
            golden: 64,
            force: false,
        }
    }
}

/// Calibration states of an actor on states, unless asked otherwise.
pub const CALIBRATION_STATES: usize = 8192;
/// Calibration images of an actor on pixels, unless asked otherwise: each gives a filter
/// hundreds of positions (961 in the `pixels` preset's first layer), and each costs 5.4M
/// multiply-accumulates twice in f64.
pub const CALIBRATION_IMAGES: usize = 1024;

/// Fewer held-out states than this make the action-error figures a warning's matter.
const MIN_HELD_OUT: usize = 1000;

/// `path` with `suffix` appended to its file name: the files export writes beside the policy.
fn with_suffix(path: &Path, suffix: &str) -> PathBuf {
    let mut name = path.as_os_str().to_owned();
    name.push(suffix);
    PathBuf::from(name)
}

/// Refuses an output path that names one of the run's own files.
fn check_not_run_file(run: &Path, path: &Path) -> Result<(), ExportError> {
    let canonical = |p: &Path| {
        let parent = p
            .parent()
            .filter(|d| !d.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        Some(std::fs::canonicalize(parent).ok()?.join(p.file_name()?))
    };
    let target = canonical(path);
    let owned = crate::train::RUN_FILES
        .iter()
        .any(|f| canonical(&run.join(f)) == target && target.is_some());
    if owned {
        return Err(ExportError::WouldOverwriteRun(path.to_path_buf()));
    }
    Ok(())
}

/// Exports a run's actor to `out` (and `out.golden`, `out.parity.json`), atomically.
pub fn export_run(
    run: &Path,
    out: &Path,
    options: &ExportOptions,
) -> Result<ParityReport, ExportError> {
    let _ftz = crate::nn::flush_denormals();
    for path in [
        out.to_path_buf(),
        with_suffix(out, ".golden"),
        with_suffix(out, ".parity.json"),
    ] {
        check_not_run_file(run, &path)?;
        artifacts::check_output(&path, options.force)?;
    }
    let state = load_checkpoint(run)?;
    let name = &state.config.env;
    if name.to_string().len() > MAX_ENV_NAME {
        return Err(ExportError::EnvNameTooLong(name.to_string()));
    }
    let spec = name.spec()?;
    let images = state.agent.actor.encoder.is_some() || state.agent.encoder.is_some();
    let count = options.calibration_states.unwrap_or(if images {
        CALIBRATION_IMAGES
    } else {
        CALIBRATION_STATES
    });
    let with_f32 = !options.int8_only && !images;
    let mut actor = FoldedActor::from_agent(&state.agent, state.obs_rms.as_ref());
    // Calibration states: rollouts of the deterministic float actor, the states the deployed
    // policy visits. Held-out states: the newest in the replay buffer (the final policy with
    // exploration noise), for the action-error figures.
    let mut agent = Agent::from_state(state.agent.clone(), 1);
    let rms = state.obs_rms.clone();
    let calibration = rollout_states(name, &mut agent, rms.as_ref(), count)?;
    let held_out: Vec<Vec<f32>> = match &state.replay {
        Memory::Transitions(replay) => replay
            .recent(count)
            .into_iter()
            .map(|o| o.to_vec())
            .collect(),
        Memory::Frames(replay) => replay.recent(count),
    };
    if held_out.is_empty() {
        return Err(ExportError::NoSteps(run.to_path_buf()));
    }
    if options.golden > held_out.len() {
        return Err(ExportError::GoldenBeyondHeldOut {
            asked: options.golden,
            held_out: held_out.len(),
        });
    }
    let mut warnings = Vec::new();
    if held_out.len() < MIN_HELD_OUT {
        warnings.push(format!(
            "the run took only {} steps: the action errors rest on {} held-out states (train for at least {MIN_HELD_OUT} steps for figures to trust)",
            state.env_steps,
            held_out.len()
        ));
    }
    if !images {
        actor.rescale_inputs(&calibration);
    }
    let bytes = quantize(
        &actor,
        &calibration,
        &name.to_string(),
        spec.action_low,
        spec.action_high,
        with_f32,
    );
    let policy = HostPolicy::load(&bytes).map_err(|source| ExportError::DoesNotLoad {
        path: out.to_path_buf(),
        source,
    })?;

    // Parity over held-out states: the trainer's own float actor against both paths.
    let errors = parity::action_errors(&policy, &held_out, with_f32, |obs, action| {
        let mut x = obs.to_vec();
        if let Some(r) = &rms {
            r.normalize(&mut x);
        }
        agent.act(&x, action);
        crate::eval::scale_action(action, spec.action_low, spec.action_high);
    });
    let float_actor = evaluate_agent(
        name,
        &mut agent,
        rms.as_ref(),
        options.episodes,
        EVAL_SEED_BASE,
    )?;
    let int8_path = evaluate_policy(&policy, options.episodes, EVAL_SEED_BASE, false)?;
    let f32_path = if with_f32 {
        Some(evaluate_policy(
            &policy,
            options.episodes,
            EVAL_SEED_BASE,
            true,
        )?)
    } else {
        None
    };
    let h = policy.header();
    let int8_bytes: usize = policy_core::format::weight_shapes(h)
        .map(|(inputs, outputs)| inputs * outputs + 9 * outputs)
        .sum();
    let report = ParityReport {
        env: name.to_string(),
        widths: std::iter::once(spec.obs_dim)
            .chain(actor.convs.iter().map(|c| c.shape.output_len()))
            .chain(actor.layers.iter().map(|l| l.outputs))
            .collect(),
        macs: policy.macs(),
        file_bytes: bytes.len(),
        int8_bytes,
        scratch: host::scratch_type(h),
        held_out_states: held_out.len(),
        max_abs_error: errors.max,
        mean_abs_error: errors.mean,
        f32_max_abs_error: errors.f32_max,
        int8_return_change: ReturnChange::of(
            float_actor.eval_return_mean,
            int8_path.eval_return_mean,
        ),
        warnings,
        float_actor,
        f32_path,
        int8_path,
    };
    let golden: Vec<Vec<f32>> = held_out.iter().take(options.golden).cloned().collect();
    let golden = policy
        .golden_vectors(&golden)
        .expect("held-out replay states are finite and the buffer is sized for them");
    let io = |p: &Path| {
        let p = p.to_path_buf();
        move |source| ExportError::Io { path: p, source }
    };
    let json = serde_json::to_string_pretty(&report).expect("a report always serialises");
    for (path, bytes) in [
        (out.to_path_buf(), bytes.clone()),
        (with_suffix(out, ".golden"), golden),
        (
            with_suffix(out, ".parity.json"),
            format!("{json}\n").into_bytes(),
        ),
    ] {
        artifacts::write_atomic(&path, &bytes).map_err(io(&path))?;
    }
    Ok(report)
}
