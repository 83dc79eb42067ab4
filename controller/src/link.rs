//! The processor-in-the-loop link between `firmware-sim` (the world) and the firmware on the
//! target: postcard messages, each COBS-framed (ending in a zero byte), over a serial port.
//!
//! The target first sends [`TargetFrame::Ready`] (its receiver is on from then: bytes sent
//! earlier would be lost), with the calibration of its SysTick in instructions. The host
//! sends [`HostFrame::Boot`] once (the policy file and the deployment config, which
//! the target boots its controller from, exactly as from flash), then per episode
//! [`HostFrame::Reset`] and per tick [`HostFrame::Tick`] with the sensor sample; the target
//! answers each with a [`TargetFrame`]: the command, the status word and the tick's SysTick
//! count. A frame that does not decode is answered with [`TargetFrame::BadFrame`] and changes
//! nothing.
//!
//! ```
//! use controller::link::{HostFrame, MAX_TICK_FRAME, encode, decode};
//! let mut sample = heapless::Vec::new();
//! sample.extend_from_slice(&[3.1, -0.2]).unwrap();
//! let mut buf = [0u8; MAX_TICK_FRAME];
//! let n = encode(&HostFrame::Tick { sample: Some(sample.clone()) }, &mut buf).unwrap();
//! assert_eq!(buf[n - 1], 0); // the COBS frame delimiter
//! assert_eq!(decode::<HostFrame>(&mut buf[..n]).unwrap(), HostFrame::Tick { sample: Some(sample) });
//! ```

use envs::MAX_STATE_DIM;
use serde::{Deserialize, Serialize};

/// The largest tick frame either way, COBS overhead included.
pub const MAX_TICK_FRAME: usize = 128;
/// The largest boot frame: a 32 KiB policy file and its deployment config.
pub const MAX_BOOT_FRAME: usize = 36 * 1024;
/// The longest boot error message carried back.
pub const MAX_ERROR: usize = 120;

/// What the host sends.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum HostFrame<'a> {
    /// Boot the controller from a policy file and a deployment config.
    Boot {
        /// The policy file's bytes.
        #[serde(borrow)]
        policy: &'a [u8],
        /// The deployment config's bytes.
        #[serde(borrow)]
        config: &'a [u8],
    },
    /// Power-up state: a new episode.
    Reset,
    /// One tick's sensor sample in state order (None: none arrived; NaN: a missing channel).
    Tick {
        /// The sample.
        sample: Option<heapless::Vec<f64, MAX_STATE_DIM>>,
    },
}

/// What the target answers.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum TargetFrame {
    /// The target listens, and its SysTick calibration: `instructions` took `ticks`.
    Ready {
        /// Instructions of the calibration loop.
        calibration_instructions: u32,
        /// SysTick ticks it took.
        calibration_ticks: u32,
    },
    /// The boot's outcome.
    Booted {
        /// Why the controller refused to run, if it did.
        error: Option<heapless::String<MAX_ERROR>>,
    },
    /// The episode was reset.
    Reset,
    /// One tick.
    Tick {
        /// The command sent to the actuator.
        command: f64,
        /// The policy's action (NaN if it did not run).
        policy_action: f64,
        /// The status word ([`crate::Status`]).
        status: u16,
        /// SysTick ticks the controller's tick took.
        ticks: u32,
    },
    /// The frame did not decode, or came out of order (a tick before boot); nothing changed.
    BadFrame(LinkError),
}

/// Why a frame was refused.
///
/// ```
/// use controller::link::{LinkError, TargetFrame, decode};
/// let mut bad = [0x05, 0x01, 0x00];
/// assert_eq!(decode::<TargetFrame>(&mut bad), Err(LinkError::Malformed));
/// assert_eq!(LinkError::Malformed.to_string(), "link frame is malformed (bad COBS or postcard)");
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum LinkError {
    /// Bad COBS framing or bytes that do not decode as a frame.
    Malformed,
    /// Longer than the receive buffer.
    TooLong,
    /// A frame that is not expected now (a tick before boot, a second boot).
    OutOfOrder,
    /// The output buffer cannot hold the frame.
    BufferTooSmall,
}

impl core::fmt::Display for LinkError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            LinkError::Malformed => "link frame is malformed (bad COBS or postcard)",
            LinkError::TooLong => "link frame is longer than the receive buffer",
            LinkError::OutOfOrder => {
                "link frame out of order (a tick before boot, or a second boot)"
            }
            LinkError::BufferTooSmall => "the output buffer is too small for the link frame",
        })
    }
}

impl core::error::Error for LinkError {}

/// Encodes `frame` with COBS (ending in its zero delimiter) into `out`; returns its length.
pub fn encode<T: Serialize>(frame: &T, out: &mut [u8]) -> Result<usize, LinkError> {
    postcard::to_slice_cobs(frame, out)
        .map(|b| b.len())
        .map_err(|_| LinkError::BufferTooSmall)
}

/// Decodes one COBS frame (with or without its delimiter) in place.
pub fn decode<'a, T: Deserialize<'a>>(frame: &'a mut [u8]) -> Result<T, LinkError> {
    postcard::from_bytes_cobs(frame).map_err(|_| LinkError::Malformed)
}
