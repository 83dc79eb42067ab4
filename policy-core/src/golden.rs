//! Golden vectors: observations with the int8 path's exact actions, written by the trainer's
//! export and read by the firmware to prove bit-exactness on the target.
//!
//! Little-endian: `"DGLD"`, u32 count, u16 obs_dim, u16 act_dim, then `count` records of
//! `obs_dim` f32 observation components followed by `act_dim` u32 action bit patterns, then a
//! CRC-32 over every byte before it (a flipped bit would otherwise turn a check into a false
//! failure, or a false pass). An image policy's file starts `"DGLI"` instead, and each
//! record's observation is its image's `obs_dim` bytes ([`encode_images`]).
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
use crate::{ActError, PixelPolicy, PixelScratch, Policy, Scratch};

/// The first four bytes of a golden-vector file.
pub const GOLDEN_MAGIC: [u8; 4] = *b"DGLD";
/// The first four bytes of an image policy's golden-vector file.
pub const IMAGE_GOLDEN_MAGIC: [u8; 4] = *b"DGLI";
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
    /// Bytes of one observation component: 4 (f32) or 1 (an image's byte).
    component: usize,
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

/// The size of an image policy's golden-vector file of `count` records of `obs_dim` bytes.
///
/// ```
/// assert_eq!(policy_core::golden::encoded_images_len(2, 432, 1), 12 + 2 * 436 + 4);
/// ```
pub const fn encoded_images_len(count: usize, obs_dim: usize, act_dim: usize) -> usize {
    HEADER + count * (obs_dim + 4 * act_dim) + CRC_LEN
}

/// Writes records after the header's room, then the header and the CRC.
struct Writer<'o> {
    out: &'o mut [u8],
    at: usize,
    count: u32,
}

impl<'o> Writer<'o> {
    fn new(out: &'o mut [u8]) -> Self {
        Writer {
            out,
            at: HEADER,
            count: 0,
        }
    }

    fn put(&mut self, bytes: &[u8]) -> Result<(), GoldenError> {
        let end = self
            .at
            .checked_add(bytes.len())
            .ok_or(GoldenError::BufferTooSmall)?;
        let dst = self
            .out
            .get_mut(self.at..end)
            .ok_or(GoldenError::BufferTooSmall)?;
        dst.copy_from_slice(bytes);
        self.at = end;
        Ok(())
    }

    fn record(&mut self, action: &[f32]) -> Result<(), GoldenError> {
        for a in action {
            self.put(&a.to_bits().to_le_bytes())?;
        }
        self.count = self.count.checked_add(1).ok_or(GoldenError::OutOfRange)?;
        Ok(())
    }

    fn finish(self, magic: [u8; 4], obs_dim: u16, act_dim: u16) -> Result<usize, GoldenError> {
        let head = self
            .out
            .get_mut(..HEADER)
            .ok_or(GoldenError::BufferTooSmall)?;
        head[..4].copy_from_slice(&magic);
        head[4..8].copy_from_slice(&self.count.to_le_bytes());
        head[8..10].copy_from_slice(&obs_dim.to_le_bytes());
        head[10..12].copy_from_slice(&act_dim.to_le_bytes());
        seal(self.out, self.at).ok_or(GoldenError::BufferTooSmall)
    }
}

/// Runs every image through `policy`'s int8 path and writes the golden-vector file (magic
/// [`IMAGE_GOLDEN_MAGIC`]) into `out`; returns its length.
///
/// ```
/// use policy_core::golden::{GoldenVectors, encode_images, encoded_images_len};
/// use policy_core::{PixelPolicy, PixelScratch};
/// # let bytes = policy_core::testing::tiny_pixel_policy_bytes();
/// let policy = PixelPolicy::<4, 64, 512, 64>::load(&bytes).unwrap();
/// let images = [[0u8; 432], [255u8; 432]];
/// let mut file = [0u8; 1024];
/// let mut scratch = PixelScratch::new();
/// let n = encode_images(&policy, images.iter().map(|i| &i[..]), &mut scratch, &mut file).unwrap();
/// assert_eq!(n, encoded_images_len(2, 432, 1));
///
/// // On the target: the image is borrowed from the file, the action must have its bits.
/// let golden = GoldenVectors::parse(&file[..n]).unwrap();
/// let (mut bits, mut action) = ([0u32; 1], [0.0f32; 1]);
/// let image = golden.image(1, &mut bits).unwrap();
/// policy.act(image, &mut scratch, &mut action).unwrap();
/// assert_eq!(action[0].to_bits(), bits[0]);
/// ```
pub fn encode_images<
    'o,
    const LAYERS: usize,
    const WIDTH: usize,
    const MAPS: usize,
    const PATCH: usize,
>(
    policy: &PixelPolicy<'_, LAYERS, WIDTH, MAPS, PATCH>,
    images: impl IntoIterator<Item = &'o [u8]>,
    scratch: &mut PixelScratch<WIDTH, MAPS, PATCH>,
    out: &mut [u8],
) -> Result<usize, GoldenError> {
    let h = policy.header();
    let mut action = [0.0f32; MAX_GOLDEN_ACT_DIM];
    let action = action
        .get_mut(..usize::from(h.act_dim))
        .ok_or(GoldenError::OutOfRange)?;
    let mut w = Writer::new(out);
    for image in images {
        policy
            .act(image, scratch, action)
            .map_err(GoldenError::Observation)?;
        w.put(image)?;
        w.record(action)?;
    }
    w.finish(IMAGE_GOLDEN_MAGIC, h.obs_dim, h.act_dim)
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
    let mut action = [0.0f32; MAX_GOLDEN_ACT_DIM];
    let action = action
        .get_mut(..usize::from(h.act_dim))
        .ok_or(GoldenError::OutOfRange)?;
    let mut w = Writer::new(out);
    for obs in observations {
        policy
            .act(obs, scratch, action)
            .map_err(GoldenError::Observation)?;
        for v in obs {
            w.put(&v.to_le_bytes())?;
        }
        w.record(action)?;
    }
    w.finish(GOLDEN_MAGIC, h.obs_dim, h.act_dim)
}

impl<'a> GoldenVectors<'a> {
    /// Checks the header, the length and the CRC.
    ///
    /// ```
    /// use policy_core::golden::{GoldenError, GoldenVectors};
    /// assert_eq!(GoldenVectors::parse(b"not golden").unwrap_err(), GoldenError::BadMagic);
    /// ```
    pub fn parse(bytes: &'a [u8]) -> Result<Self, GoldenError> {
        let component = match bytes.get(..4) {
            Some(m) if m == GOLDEN_MAGIC => 4,
            Some(m) if m == IMAGE_GOLDEN_MAGIC => 1,
            Some(_) => return Err(GoldenError::BadMagic),
            None if GOLDEN_MAGIC.starts_with(bytes) || IMAGE_GOLDEN_MAGIC.starts_with(bytes) => {
                return Err(GoldenError::Truncated);
            }
            None => return Err(GoldenError::BadMagic),
        };
        let head = bytes.get(..HEADER).ok_or(GoldenError::Truncated)?;
        let count = u32::from_le_bytes([head[4], head[5], head[6], head[7]]) as usize;
        let obs_dim = usize::from(u16::from_le_bytes([head[8], head[9]]));
        let act_dim = usize::from(u16::from_le_bytes([head[10], head[11]]));
        let record = component * obs_dim + 4 * act_dim;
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
            component,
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
        if self.is_images() || obs.len() != self.obs_dim {
            return Err(GoldenError::OutOfRange);
        }
        let o = self.record(index, action_bits)?;
        for (dst, c) in obs.iter_mut().zip(o.chunks_exact(4)) {
            *dst = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
        }
        Ok(())
    }

    /// Whether the records hold images (an image policy's file, `"DGLI"`).
    ///
    /// ```
    /// # let bytes = policy_core::testing::tiny_golden_bytes();
    /// assert!(!policy_core::golden::GoldenVectors::parse(&bytes).unwrap().is_images());
    /// ```
    pub fn is_images(&self) -> bool {
        self.component == 1
    }

    /// Record `index`'s image, borrowed from the file, and its expected action bit patterns
    /// written into `action_bits` (an image policy's file only; see [`encode_images`]).
    pub fn image(&self, index: usize, action_bits: &mut [u32]) -> Result<&'a [u8], GoldenError> {
        if !self.is_images() {
            return Err(GoldenError::OutOfRange);
        }
        self.record(index, action_bits)
    }

    /// Record `index`'s observation bytes; its action bits into `action_bits`.
    fn record(&self, index: usize, action_bits: &mut [u32]) -> Result<&'a [u8], GoldenError> {
        if index >= self.count || action_bits.len() != self.act_dim {
            return Err(GoldenError::OutOfRange);
        }
        let obs = self.component * self.obs_dim;
        let record = obs + 4 * self.act_dim;
        let r = self
            .records
            .get(index * record..(index + 1) * record)
            .ok_or(GoldenError::OutOfRange)?;
        let (o, a) = r.split_at(obs);
        for (dst, c) in action_bits.iter_mut().zip(a.chunks_exact(4)) {
            *dst = u32::from_le_bytes([c[0], c[1], c[2], c[3]]);
        }
        Ok(o)
    }
}
