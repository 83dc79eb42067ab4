//! Golden vectors: observations with the int8 path's exact actions, written by the trainer's
//! export and read by the firmware to prove bit-exactness on the target.
//!
//! Little-endian: `"DGLD"`, u32 count, u16 obs_dim, u16 act_dim, then `count` records of
//! `obs_dim` f32 observation components followed by `act_dim` u32 action bit patterns, then a
//! CRC-32 over every byte before it (a flipped bit would otherwise turn a check into a false
//! failure, or a false pass).
//!
//! ```
//! use policy_core::golden::{GoldenVectors, encode, encoded_len};
//! use policy_core::{Policy, Scratch};
//! # let bytes = policy_core::testing::tiny_policy_bytes();
//! let policy = Policy::<4, 64>::load(&bytes).unwrap();
//! let observations = [[0.5f32, -0.5, 1.0], [1.0, 0.0, -8.0]];
//! let mut file = [0u8; 64];
//! let n = encode(&policy, observations.iter().map(|o| &o[..]), &mut Scratch::new(), &mut file).unwrap();
//! assert_eq!(n, encoded_len(2, 3, 1));
//!
//! // On the target: every record's action must come out with the same bits.
//! let golden = GoldenVectors::parse(&file[..n]).unwrap();
//! let (mut obs, mut bits, mut action) = ([0.0f32; 3], [0u32; 1], [0.0f32; 1]);
//! for i in 0..golden.len() {
//!     golden.get(i, &mut obs, &mut bits).unwrap();
//!     policy.act(&obs, &mut Scratch::new(), &mut action).unwrap();
//!     assert_eq!(action[0].to_bits(), bits[0]);
//! }
//! ```

use crate::format::{CRC_LEN, seal, unseal};
use crate::{ActError, Policy, Scratch};

/// The first four bytes of a golden-vector file.
pub const GOLDEN_MAGIC: [u8; 4] = *b"DGLD";
const HEADER: usize = 12;
/// The widest action a record may carry when encoding (the encoder's stack buffer).
pub const MAX_GOLDEN_ACT_DIM: usize = 16;

/// Why a golden-vector file was refused, or could not be written.
///
/// ```
/// use policy_core::golden::{GoldenError, GoldenVectors};
/// let err = GoldenVectors::parse(b"DGLD").unwrap_err();
/// assert_eq!(err, GoldenError::Truncated);
/// assert_eq!(err.to_string(), "golden-vector file is truncated");
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GoldenError {
    /// It does not start with `DGLD`.
    BadMagic,
    /// It is shorter than its header says.
    Truncated,
    /// It is longer than its header says.
    TrailingBytes,
    /// The CRC-32 at the end does not match the bytes before it.
    BadCrc,
    /// Record `index` does not exist, or a buffer has the wrong length.
    OutOfRange,
    /// The output buffer cannot hold the file.
    BufferTooSmall,
    /// The policy refused an observation being recorded.
    Observation(ActError),
}

impl core::fmt::Display for GoldenError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            GoldenError::BadMagic => f.write_str("not a golden-vector file (bad magic)"),
            GoldenError::Truncated => f.write_str("golden-vector file is truncated"),
            GoldenError::TrailingBytes => f.write_str("golden-vector file has bytes after its CRC"),
            GoldenError::BadCrc => f.write_str("golden-vector file CRC mismatch"),
            GoldenError::OutOfRange => {
                f.write_str("golden record index or buffer length out of range")
            }
            GoldenError::BufferTooSmall => {
                f.write_str("the output buffer is too small for the golden vectors")
            }
            GoldenError::Observation(e) => write!(f, "golden observation refused: {e}"),
        }
    }
}

impl core::error::Error for GoldenError {}

/// A parsed golden-vector file, borrowing its bytes.
#[derive(Clone, Copy, Debug)]
pub struct GoldenVectors<'a> {
    obs_dim: usize,
    act_dim: usize,
    count: usize,
    records: &'a [u8],
}

/// The size of a golden-vector file of `count` records.
///
/// ```
/// assert_eq!(policy_core::golden::encoded_len(64, 3, 1), 12 + 64 * 16 + 4);
/// ```
pub const fn encoded_len(count: usize, obs_dim: usize, act_dim: usize) -> usize {
    HEADER + count * 4 * (obs_dim + act_dim) + CRC_LEN
}

/// Runs every observation through `policy`'s int8 path and writes the golden-vector file
/// into `out`; returns its length.
pub fn encode<'o, const LAYERS: usize, const WIDTH: usize>(
    policy: &Policy<'_, LAYERS, WIDTH>,
    observations: impl IntoIterator<Item = &'o [f32]>,
    scratch: &mut Scratch<WIDTH>,
    out: &mut [u8],
) -> Result<usize, GoldenError> {
    let h = policy.header();
    let act_dim = usize::from(h.act_dim);
    let mut action = [0.0f32; MAX_GOLDEN_ACT_DIM];
    let action = action.get_mut(..act_dim).ok_or(GoldenError::OutOfRange)?;
    let mut at = HEADER;
    let mut count = 0u32;
    let mut put = |at: &mut usize, bytes: [u8; 4]| -> Result<(), GoldenError> {
        let dst = out
            .get_mut(*at..*at + 4)
            .ok_or(GoldenError::BufferTooSmall)?;
        dst.copy_from_slice(&bytes);
        *at += 4;
        Ok(())
    };
    for obs in observations {
        policy
            .act(obs, scratch, action)
            .map_err(GoldenError::Observation)?;
        for v in obs {
            put(&mut at, v.to_le_bytes())?;
        }
        for a in action.iter() {
            put(&mut at, a.to_bits().to_le_bytes())?;
        }
        count = count.checked_add(1).ok_or(GoldenError::OutOfRange)?;
    }
    let head = out.get_mut(..HEADER).ok_or(GoldenError::BufferTooSmall)?;
    head[..4].copy_from_slice(&GOLDEN_MAGIC);
    head[4..8].copy_from_slice(&count.to_le_bytes());
    head[8..10].copy_from_slice(&h.obs_dim.to_le_bytes());
    head[10..12].copy_from_slice(&h.act_dim.to_le_bytes());
    seal(out, at).ok_or(GoldenError::BufferTooSmall)
}

impl<'a> GoldenVectors<'a> {
    /// Checks the header, the length and the CRC.
    ///
    /// ```
    /// use policy_core::golden::{GoldenError, GoldenVectors};
    /// assert_eq!(GoldenVectors::parse(b"not golden").unwrap_err(), GoldenError::BadMagic);
    /// ```
    pub fn parse(bytes: &'a [u8]) -> Result<Self, GoldenError> {
        if bytes.len() < 4 || bytes[..4] != GOLDEN_MAGIC {
            return Err(if bytes.len() < 4 && GOLDEN_MAGIC.starts_with(bytes) {
                GoldenError::Truncated
            } else {
                GoldenError::BadMagic
            });
        }
        let head = bytes.get(..HEADER).ok_or(GoldenError::Truncated)?;
        let count = u32::from_le_bytes([head[4], head[5], head[6], head[7]]) as usize;
        let obs_dim = usize::from(u16::from_le_bytes([head[8], head[9]]));
        let act_dim = usize::from(u16::from_le_bytes([head[10], head[11]]));
        let record = 4 * (obs_dim + act_dim);
        let need = count
            .checked_mul(record)
            .and_then(|n| n.checked_add(HEADER + CRC_LEN))
            .ok_or(GoldenError::Truncated)?;
        if bytes.len() < need {
            return Err(GoldenError::Truncated);
        }
        if bytes.len() > need {
            return Err(GoldenError::TrailingBytes);
        }
        let sealed = unseal(bytes).ok_or(GoldenError::Truncated)?;
        if !sealed.intact() {
            return Err(GoldenError::BadCrc);
        }
        Ok(GoldenVectors {
            obs_dim,
            act_dim,
            count,
            records: sealed.body.get(HEADER..).ok_or(GoldenError::Truncated)?,
        })
    }

    /// Number of records.
    ///
    /// ```
    /// # let bytes = policy_core::testing::tiny_golden_bytes();
    /// let golden = policy_core::golden::GoldenVectors::parse(&bytes).unwrap();
    /// assert_eq!(golden.len(), 4);
    /// ```
    pub fn len(&self) -> usize {
        self.count
    }

    /// Whether there are none.
    ///
    /// ```
    /// # let bytes = policy_core::testing::tiny_golden_bytes();
    /// assert!(!policy_core::golden::GoldenVectors::parse(&bytes).unwrap().is_empty());
    /// ```
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Observation dimension.
    ///
    /// ```
    /// # let bytes = policy_core::testing::tiny_golden_bytes();
    /// assert_eq!(policy_core::golden::GoldenVectors::parse(&bytes).unwrap().obs_dim(), 3);
    /// ```
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Action dimension.
    ///
    /// ```
    /// # let bytes = policy_core::testing::tiny_golden_bytes();
    /// assert_eq!(policy_core::golden::GoldenVectors::parse(&bytes).unwrap().act_dim(), 1);
    /// ```
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// Writes record `index`'s observation and expected action bit patterns.
    ///
    /// ```
    /// use policy_core::golden::{GoldenError, GoldenVectors};
    /// # let bytes = policy_core::testing::tiny_golden_bytes();
    /// let golden = GoldenVectors::parse(&bytes).unwrap();
    /// let (mut obs, mut bits) = ([0.0f32; 3], [0u32; 1]);
    /// assert!(golden.get(0, &mut obs, &mut bits).is_ok());
    /// assert_eq!(golden.get(4, &mut obs, &mut bits), Err(GoldenError::OutOfRange));
    /// ```
    pub fn get(
        &self,
        index: usize,
        obs: &mut [f32],
        action_bits: &mut [u32],
    ) -> Result<(), GoldenError> {
        if index >= self.count || obs.len() != self.obs_dim || action_bits.len() != self.act_dim {
            return Err(GoldenError::OutOfRange);
        }
        let record = 4 * (self.obs_dim + self.act_dim);
        let r = self
            .records
            .get(index * record..(index + 1) * record)
            .ok_or(GoldenError::OutOfRange)?;
        let (o, a) = r.split_at(4 * self.obs_dim);
        for (dst, c) in obs.iter_mut().zip(o.chunks_exact(4)) {
            *dst = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
        }
        for (dst, c) in action_bits.iter_mut().zip(a.chunks_exact(4)) {
            *dst = u32::from_le_bytes([c[0], c[1], c[2], c[3]]);
        }
        Ok(())
    }
}
