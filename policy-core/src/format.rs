//! The policy file: what the trainer's export writes and the firmware loads.
//!
//! ```text
//! "DPOL"  u16 version (LE)  postcard(Header)  payload (Header::payload_len bytes, CRC-32 checked)
//! ```
//!
//! The payload is `postcard(Payload)`. Its arrays are byte slices (int8 weights, little-endian
//! i32 biases and multipliers, little-endian f32 scales) borrowed from the file itself, so a
//! policy in flash is used in place: loading copies no weights into RAM.
//!
//! ```
//! use policy_core::format::{MAGIC, VERSION};
//! assert_eq!(&MAGIC, b"DPOL");
//! assert_eq!(VERSION, 1);
//! ```

use serde::{Deserialize, Serialize};

/// The first four bytes of every policy file.
pub const MAGIC: [u8; 4] = *b"DPOL";
/// The format version this crate reads and writes.
pub const VERSION: u16 = 1;
/// The most layers a file may declare.
pub const MAX_FILE_LAYERS: usize = 8;
/// The longest environment name a file may carry.
pub const MAX_ENV_NAME: usize = 32;
/// CRC-32 as zlib and PNG use it (ISO-HDLC).
pub const CRC32: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// A layer's nonlinearity.
///
/// ```
/// use policy_core::format::Activation;
/// assert_ne!(Activation::Relu, Activation::Tanh);
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Activation {
    /// `max(0, x)`: a clamp at the quantised zero.
    Relu,
    /// `tanh(x)`, on the output layer only.
    Tanh,
    /// No nonlinearity.
    Identity,
}

/// One layer's shape.
///
/// ```
/// use policy_core::format::{Activation, LayerShape};
/// let l = LayerShape { inputs: 3, outputs: 64, activation: Activation::Relu };
/// assert_eq!(l.macs(), 192);
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct LayerShape {
    /// Input width.
    pub inputs: u16,
    /// Output width.
    pub outputs: u16,
    /// Nonlinearity after the layer.
    pub activation: Activation,
}

impl LayerShape {
    /// Multiply-accumulates of the layer for one observation.
    pub fn macs(&self) -> usize {
        usize::from(self.inputs) * usize::from(self.outputs)
    }
}

/// The header: the architecture, where it came from, and the payload's length and CRC.
///
/// ```
/// use policy_core::format::Header;
/// let h = Header::default();
/// assert_eq!(h.layers.len(), 0);
/// ```
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// Observation dimension.
    pub obs_dim: u16,
    /// Action dimension.
    pub act_dim: u16,
    /// The layers, input to output.
    pub layers: heapless::Vec<LayerShape, MAX_FILE_LAYERS>,
    /// The environment the policy was trained on (e.g. `pendulum`).
    pub env: heapless::String<MAX_ENV_NAME>,
    /// Whether the payload also carries f32 weights for the float reference path.
    pub has_f32: bool,
    /// Payload length, bytes.
    pub payload_len: u32,
    /// CRC-32 of the payload.
    pub payload_crc: u32,
}

/// The input transform: `x = clamp(obs * scale + offset, low, high)` per component
/// (observation normalisation, the actor's input batch norm and the per-component range
/// folded together), then for the int8 path
/// `q = saturate(round(x / quant_scale) + zero_point)`.
///
/// ```
/// let i = policy_core::format::Input::default();
/// assert!(i.scale.is_empty());
/// ```
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Input<'a> {
    /// f32 per observation component.
    #[serde(borrow)]
    pub scale: &'a [u8],
    /// f32 per observation component.
    #[serde(borrow)]
    pub offset: &'a [u8],
    /// f32 per component: lower clamp of the transformed value (may be -inf).
    #[serde(borrow)]
    pub low: &'a [u8],
    /// f32 per component: upper clamp (may be +inf).
    #[serde(borrow)]
    pub high: &'a [u8],
    /// Quantisation scale of the first layer's input.
    pub quant_scale: f32,
    /// Quantisation zero point of the first layer's input.
    pub zero_point: i8,
}

/// One layer's data.
///
/// ```
/// let l = policy_core::format::LayerData::default();
/// assert!(l.weights.is_empty());
/// ```
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LayerData<'a> {
    /// int8 weights, `outputs x inputs`, one output's row after another; zero point 0.
    #[serde(borrow)]
    pub weights: &'a [u8],
    /// i32 per output: the bias in accumulator units minus `input_zero_point * sum(row)`.
    #[serde(borrow)]
    pub bias: &'a [u8],
    /// Hidden layers: i32 Q31 requantisation multiplier per output (empty on the output layer).
    #[serde(borrow)]
    pub multiplier: &'a [u8],
    /// Hidden layers: i8 shift per output (empty on the output layer).
    #[serde(borrow)]
    pub shift: &'a [u8],
    /// Hidden layers: the zero point of the layer's int8 output.
    pub output_zero_point: i8,
    /// Output layer: f32 per output, `real = accumulator * dequant` (empty on hidden layers).
    #[serde(borrow)]
    pub dequant: &'a [u8],
    /// f32 weights for the reference path (empty without them), same layout as `weights`.
    #[serde(borrow)]
    pub f32_weights: &'a [u8],
    /// f32 biases for the reference path (empty without them).
    #[serde(borrow)]
    pub f32_bias: &'a [u8],
}

/// Everything after the header.
///
/// ```
/// let p = policy_core::format::Payload::default();
/// assert!(p.layers.is_empty());
/// ```
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Payload<'a> {
    /// The input transform.
    #[serde(borrow)]
    pub input: Input<'a>,
    /// The layers, input to output.
    #[serde(borrow)]
    pub layers: heapless::Vec<LayerData<'a>, MAX_FILE_LAYERS>,
    /// f32 lower action bound per component (the output in `[-1, 1]` maps onto the bounds).
    #[serde(borrow)]
    pub action_low: &'a [u8],
    /// f32 upper action bound per component.
    #[serde(borrow)]
    pub action_high: &'a [u8],
}

/// Why a policy could not be written.
///
/// ```
/// use policy_core::format::EncodeError;
/// assert_ne!(EncodeError::BufferTooSmall, EncodeError::TooLarge);
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EncodeError {
    /// The output buffer cannot hold the file.
    BufferTooSmall,
    /// The payload is larger than 4 GiB.
    TooLarge,
}

/// Writes a policy file into `out` and returns its length. The header's `payload_len` and
/// `payload_crc` are filled in here.
///
/// ```
/// use policy_core::format::{Header, Payload, encode};
/// let mut buf = [0u8; 256];
/// let n = encode(&Header::default(), &Payload::default(), &mut buf).unwrap();
/// assert_eq!(&buf[..4], b"DPOL");
/// assert!(n > 6);
/// ```
pub fn encode(
    header: &Header,
    payload: &Payload<'_>,
    out: &mut [u8],
) -> Result<usize, EncodeError> {
    // The payload goes to the end of the buffer first, so that its length and CRC are known
    // before the header is written in front of it.
    let reserve = 6 + 128;
    let tail = out.get_mut(reserve..).ok_or(EncodeError::BufferTooSmall)?;
    let payload_len = postcard::to_slice(payload, tail)
        .map_err(|_| EncodeError::BufferTooSmall)?
        .len();
    let payload_crc = CRC32.checksum(&out[reserve..reserve + payload_len]);
    let header = Header {
        payload_len: u32::try_from(payload_len).map_err(|_| EncodeError::TooLarge)?,
        payload_crc,
        ..header.clone()
    };
    let mut head = [0u8; 128];
    let head = postcard::to_slice(&header, &mut head).map_err(|_| EncodeError::BufferTooSmall)?;
    let start = 6 + head.len();
    out[..4].copy_from_slice(&MAGIC);
    out[4..6].copy_from_slice(&VERSION.to_le_bytes());
    out[6..start].copy_from_slice(head);
    out.copy_within(reserve..reserve + payload_len, start);
    Ok(start + payload_len)
}
