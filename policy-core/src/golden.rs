//! Golden vectors: observations with the int8 path's exact actions, written by the trainer's
//! export and read by the firmware to prove bit-exactness on the target.
//!
//! Little-endian: `"DGLD"`, u32 count, u16 obs_dim, u16 act_dim, then `count` records of
//! `obs_dim` f32 observation components followed by `act_dim` u32 action bit patterns.
//!
//! ```
//! use policy_core::golden::{GoldenError, GoldenVectors};
//! assert_eq!(GoldenVectors::parse(b"DGLD").unwrap_err(), GoldenError::Truncated);
//! ```

/// The first four bytes of a golden-vector file.
pub const GOLDEN_MAGIC: [u8; 4] = *b"DGLD";
const HEADER: usize = 12;

/// Why a golden-vector file was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GoldenError {
    /// It does not start with `DGLD`.
    BadMagic,
    /// It is shorter than its header says.
    Truncated,
    /// Record `index` does not exist, or a buffer has the wrong length.
    OutOfRange,
}

/// A parsed golden-vector file, borrowing its bytes.
#[derive(Clone, Copy, Debug)]
pub struct GoldenVectors<'a> {
    obs_dim: usize,
    act_dim: usize,
    count: usize,
    records: &'a [u8],
}

impl<'a> GoldenVectors<'a> {
    /// Checks the header and the length.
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
        let need = count.checked_mul(record).ok_or(GoldenError::Truncated)?;
        let records = bytes
            .get(HEADER..HEADER + need)
            .ok_or(GoldenError::Truncated)?;
        Ok(GoldenVectors {
            obs_dim,
            act_dim,
            count,
            records,
        })
    }

    /// Number of records.
    pub fn len(&self) -> usize {
        self.count
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Observation dimension.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Action dimension.
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// Writes record `index`'s observation and expected action bit patterns.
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
