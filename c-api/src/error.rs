//! The error codes every function returns, and their messages.
//!
//! ```
//! use ddpg_mcu::{ddpg_error, ddpg_error_message};
//! let m = |code| unsafe { core::ffi::CStr::from_ptr(ddpg_error_message(code)) };
//! assert_eq!(m(ddpg_error::DDPG_ERR_BAD_CRC as i32).to_str(), Ok("policy file CRC mismatch"));
//! assert_eq!(m(-7).to_str(), Ok("unknown error code"));
//! ```

use controller::BootError;
use core::ffi::{c_char, c_int};
use policy_core::golden::GoldenError;
use policy_core::{ActError, LoadError};

/// What a call did: `DDPG_OK`, or why it refused. Codes are stable: new ones are only added.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ddpg_error {
    /// It worked.
    DDPG_OK = 0,
    /// A pointer argument is null.
    DDPG_ERR_NULL_POINTER = 1,
    /// A pointer is not aligned for its type (storage: to its `*_ALIGN`).
    DDPG_ERR_MISALIGNED = 2,
    /// The storage is shorter than its `*_SIZE`.
    DDPG_ERR_STORAGE_TOO_SMALL = 3,
    /// The storage holds no object of this kind: never loaded, a failed load, or moved.
    DDPG_ERR_NOT_LOADED = 4,
    /// A length is too large for memory.
    DDPG_ERR_LENGTH = 5,
    /// The output buffer cannot hold what is to be written.
    DDPG_ERR_BUFFER_TOO_SMALL = 6,
    /// Not a policy file (bad magic).
    DDPG_ERR_BAD_MAGIC = 10,
    /// A policy format version this build does not read.
    DDPG_ERR_UNSUPPORTED_VERSION = 11,
    /// The policy file ends early.
    DDPG_ERR_TRUNCATED = 12,
    /// The policy file does not decode.
    DDPG_ERR_MALFORMED = 13,
    /// The policy file's CRC-32 does not match its bytes.
    DDPG_ERR_BAD_CRC = 14,
    /// The policy has more layers, or wider ones, or needs more scratch, than this build holds.
    DDPG_ERR_TOO_LARGE = 15,
    /// The policy's header and payload disagree, or a value is out of range.
    DDPG_ERR_INCONSISTENT = 16,
    /// An image policy given to a state policy's function.
    DDPG_ERR_IMAGE_POLICY = 17,
    /// A state policy given to an image policy's function.
    DDPG_ERR_STATE_POLICY = 18,
    /// The policy has a layer norm and this build has none.
    DDPG_ERR_LAYER_NORM_NOT_BUILT = 19,
    /// An observation value is NaN or infinite.
    DDPG_ERR_NON_FINITE_OBSERVATION = 30,
    /// The observation (or image) length is not the policy's.
    DDPG_ERR_OBSERVATION_LENGTH = 31,
    /// The action length is not the policy's.
    DDPG_ERR_ACTION_LENGTH = 32,
    /// The sensor sample's length is not the plant's state size.
    DDPG_ERR_SAMPLE_LENGTH = 33,
    /// The deployment config failed its checks (magic, version, CRC, values).
    DDPG_ERR_DEPLOYMENT = 40,
    /// The policy was trained on another plant than the deployment's.
    DDPG_ERR_WRONG_PLANT = 41,
    /// The policy's observation or action size is not the deployment plant's.
    DDPG_ERR_DIMENSIONS = 42,
    /// The sensor latency is longer than this build's command history.
    DDPG_ERR_LATENCY_TOO_LONG = 43,
    /// The safety filter could not be built from the deployment's barriers.
    DDPG_ERR_FILTER = 44,
    /// Not a golden-vector file, or a corrupted one.
    DDPG_ERR_GOLDEN = 50,
    /// No golden record of that index, or a buffer of the wrong length for it.
    DDPG_ERR_GOLDEN_RANGE = 51,
    /// A link frame from the host did not decode (bad COBS or postcard).
    DDPG_ERR_LINK_MALFORMED = 60,
}

/// The one-line message of the code `error` (a [`ddpg_error`]; any other value has one too):
/// a NUL-terminated string in static memory.
#[unsafe(no_mangle)]
pub extern "C" fn ddpg_error_message(error: c_int) -> *const c_char {
    use ddpg_error::*;
    let Some(error) = ddpg_error::ALL.into_iter().find(|e| *e as c_int == error) else {
        return c"unknown error code".as_ptr();
    };
    let m = match error {
        DDPG_OK => c"ok",
        DDPG_ERR_NULL_POINTER => c"a pointer argument is null",
        DDPG_ERR_MISALIGNED => c"a pointer is not aligned for its type",
        DDPG_ERR_STORAGE_TOO_SMALL => c"the storage is smaller than its DDPG_*_SIZE",
        DDPG_ERR_NOT_LOADED => c"the storage holds no loaded object of this kind",
        DDPG_ERR_LENGTH => c"a length is too large for memory",
        DDPG_ERR_BUFFER_TOO_SMALL => c"the output buffer is too small",
        DDPG_ERR_BAD_MAGIC => c"not a policy file (bad magic)",
        DDPG_ERR_UNSUPPORTED_VERSION => c"unsupported policy format version",
        DDPG_ERR_TRUNCATED => c"policy file is truncated",
        DDPG_ERR_MALFORMED => c"policy file is malformed",
        DDPG_ERR_BAD_CRC => c"policy file CRC mismatch",
        DDPG_ERR_TOO_LARGE => c"policy is larger than this build's capacities",
        DDPG_ERR_INCONSISTENT => c"policy file is inconsistent",
        DDPG_ERR_IMAGE_POLICY => c"policy observes images: load it with ddpg_pixel_policy_load",
        DDPG_ERR_STATE_POLICY => c"policy observes states: load it with ddpg_policy_load",
        DDPG_ERR_LAYER_NORM_NOT_BUILT => c"policy has a layer norm this build does not hold",
        DDPG_ERR_NON_FINITE_OBSERVATION => c"an observation value is not finite",
        DDPG_ERR_OBSERVATION_LENGTH => c"the observation length is not the policy's",
        DDPG_ERR_ACTION_LENGTH => c"the action length is not the policy's",
        DDPG_ERR_SAMPLE_LENGTH => c"the sample length is not the plant's state size",
        DDPG_ERR_DEPLOYMENT => c"deployment config rejected",
        DDPG_ERR_WRONG_PLANT => c"the policy was trained on another plant than the deployment's",
        DDPG_ERR_DIMENSIONS => c"the policy's sizes are not the deployment plant's",
        DDPG_ERR_LATENCY_TOO_LONG => c"the sensor latency is longer than the command history",
        DDPG_ERR_FILTER => c"the safety filter could not be built",
        DDPG_ERR_GOLDEN => c"not a golden-vector file, or a corrupted one",
        DDPG_ERR_GOLDEN_RANGE => c"golden record index or buffer length out of range",
        DDPG_ERR_LINK_MALFORMED => c"link frame is malformed (bad COBS or postcard)",
    };
    m.as_ptr()
}

/// What an `extern "C"` function returns for its body `f`: `DDPG_OK`, or the first error.
pub(crate) fn answer(f: impl FnOnce() -> Result<(), ddpg_error>) -> ddpg_error {
    f().err().unwrap_or(ddpg_error::DDPG_OK)
}

impl ddpg_error {
    /// Every code, for reading one back from an integer without trusting it.
    const ALL: [ddpg_error; 29] = {
        use ddpg_error::*;
        [
            DDPG_OK,
            DDPG_ERR_NULL_POINTER,
            DDPG_ERR_MISALIGNED,
            DDPG_ERR_STORAGE_TOO_SMALL,
            DDPG_ERR_NOT_LOADED,
            DDPG_ERR_LENGTH,
            DDPG_ERR_BUFFER_TOO_SMALL,
            DDPG_ERR_BAD_MAGIC,
            DDPG_ERR_UNSUPPORTED_VERSION,
            DDPG_ERR_TRUNCATED,
            DDPG_ERR_MALFORMED,
            DDPG_ERR_BAD_CRC,
            DDPG_ERR_TOO_LARGE,
            DDPG_ERR_INCONSISTENT,
            DDPG_ERR_IMAGE_POLICY,
            DDPG_ERR_STATE_POLICY,
            DDPG_ERR_LAYER_NORM_NOT_BUILT,
            DDPG_ERR_NON_FINITE_OBSERVATION,
            DDPG_ERR_OBSERVATION_LENGTH,
            DDPG_ERR_ACTION_LENGTH,
            DDPG_ERR_SAMPLE_LENGTH,
            DDPG_ERR_DEPLOYMENT,
            DDPG_ERR_WRONG_PLANT,
            DDPG_ERR_DIMENSIONS,
            DDPG_ERR_LATENCY_TOO_LONG,
            DDPG_ERR_FILTER,
            DDPG_ERR_GOLDEN,
            DDPG_ERR_GOLDEN_RANGE,
            DDPG_ERR_LINK_MALFORMED,
        ]
    };
}

impl From<LoadError> for ddpg_error {
    fn from(e: LoadError) -> Self {
        use ddpg_error::*;
        match e {
            LoadError::BadMagic => DDPG_ERR_BAD_MAGIC,
            LoadError::UnsupportedVersion(_) => DDPG_ERR_UNSUPPORTED_VERSION,
            LoadError::Truncated => DDPG_ERR_TRUNCATED,
            LoadError::Malformed => DDPG_ERR_MALFORMED,
            LoadError::BadCrc { .. } => DDPG_ERR_BAD_CRC,
            LoadError::TooManyLayers { .. }
            | LoadError::TooWide { .. }
            | LoadError::ScratchTooSmall { .. } => DDPG_ERR_TOO_LARGE,
            LoadError::Inconsistent(_) => DDPG_ERR_INCONSISTENT,
            LoadError::Images => DDPG_ERR_IMAGE_POLICY,
            LoadError::NoImages => DDPG_ERR_STATE_POLICY,
            LoadError::LayerNormNotBuilt => DDPG_ERR_LAYER_NORM_NOT_BUILT,
        }
    }
}

impl From<ActError> for ddpg_error {
    fn from(e: ActError) -> Self {
        use ddpg_error::*;
        match e {
            ActError::NonFiniteObservation { .. } => DDPG_ERR_NON_FINITE_OBSERVATION,
            ActError::ObservationLength { .. } => DDPG_ERR_OBSERVATION_LENGTH,
            ActError::ActionLength { .. } => DDPG_ERR_ACTION_LENGTH,
            // The int8 path never reads the f32 weights.
            ActError::NoF32Weights => DDPG_ERR_INCONSISTENT,
        }
    }
}

impl From<BootError> for ddpg_error {
    fn from(e: BootError) -> Self {
        use ddpg_error::*;
        match e {
            BootError::Policy(e) => e.into(),
            BootError::Deployment(_) => DDPG_ERR_DEPLOYMENT,
            BootError::WrongPlant { .. } => DDPG_ERR_WRONG_PLANT,
            BootError::Dimensions => DDPG_ERR_DIMENSIONS,
            BootError::LatencyTooLong => DDPG_ERR_LATENCY_TOO_LONG,
            BootError::Filter(_) => DDPG_ERR_FILTER,
        }
    }
}

impl From<GoldenError> for ddpg_error {
    fn from(e: GoldenError) -> Self {
        use ddpg_error::*;
        match e {
            GoldenError::OutOfRange | GoldenError::BufferTooSmall => DDPG_ERR_GOLDEN_RANGE,
            GoldenError::Observation(e) => e.into(),
            GoldenError::BadMagic
            | GoldenError::Truncated
            | GoldenError::TrailingBytes
            | GoldenError::BadCrc => DDPG_ERR_GOLDEN,
        }
    }
}
