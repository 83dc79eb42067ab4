//! The policy file: what the trainer's export writes and the firmware loads.
//!
//! ```text
//! "DPOL"  u16 version (LE)  postcard(Header)  postcard(Payload)  postcard([ConvData])
//! zeros to a multiple of 4  weights of every convolution, then of every layer   u32 CRC-32 (LE)
//! ```
//!
//! The CRC-32 covers every byte before it: magic, version, header (architecture, environment
//! name, lengths), payload and weights, so no byte that decides an action goes unchecked. The
//! header's `payload_len` says where the payload and the convolutions' data (a sequence,
//! empty for a policy on states, kept apart so that a policy on states holds none of it)
//! end; the weights start at the next multiple
//! of four bytes from the file's start ([`WEIGHTS_ALIGN`]), so that a file at an aligned
//! address has aligned weights (the DSP kernel's loads need it), and each layer's are
//! [`layout::weights_len`](crate::layout::weights_len) bytes in the kernel's packed layout
//! ([`crate::layout`]), followed, on a [`Activation::LayerNormTanh`] layer, by its layer
//! norm's scales and then shifts, one little-endian f32 per output ([`layer_block_len`]); a
//! convolution's are those of a layer whose inputs are one patch
//! ([`ConvShape::patch_len`]) and whose outputs are its filters. The payload's arrays are byte slices (little-endian i32 biases and
//! multipliers, little-endian f32 scales) borrowed from the file itself, as the weights are, so
//! a policy in flash is used in place: loading copies nothing into RAM.
//!
//! Version 5 adds [`Activation::LayerNormTanh`] layers; a file without one is written as
//! version 4, byte for byte what earlier exports wrote, and both are read. Versions 1 to 3
//! (1 and 2: row-major weights inside the payload, TFLite's requantisation; 3: no
//! convolutions in the header) are refused with
//! [`LoadError::UnsupportedVersion`](crate::LoadError::UnsupportedVersion): export them again.
//!
//! ```
//! use policy_core::format::{CRC_LEN, VERSION, encode};
//! use policy_core::{LoadError, Policy};
//! # let mut file = policy_core::testing::tiny_policy_bytes();
//! // `file` is a policy written by `encode` (the trainer's export); flip any one bit of it
//! // and the loader refuses it.
//! assert!(Policy::<4, 64>::load(&file).is_ok());
//! let middle = file.len() / 2;
//! file[middle] ^= 0x02; // a weight, a bias, a scale...
//! assert!(matches!(Policy::<4, 64>::load(&file), Err(LoadError::BadCrc { .. })));
//! file[middle] ^= 0x02;
//! file[12] ^= 0x02; // inside the header: an activation, a width, the env name...
//! assert!(Policy::<4, 64>::load(&file).is_err());
//! ```

use serde::{Deserialize, Serialize};

/// The first four bytes of every policy file.
pub const MAGIC: [u8; 4] = *b"DPOL";
/// The newest format version, which files with an [`Activation::LayerNormTanh`] layer carry.
pub const VERSION: u16 = 5;
/// The version of files without one (they need nothing of version 5); read as well.
pub const VERSION_WITHOUT_LAYER_NORM: u16 = 4;
/// Layer norm's variance floor, in the trainer and here alike (PyTorch's `nn.LayerNorm`
/// default).
pub const LAYER_NORM_EPS: f32 = 1e-5;
/// Quantisation scale of a [`Activation::LayerNormTanh`] layer's int8 output, whose zero
/// point is 0: tanh's range `[-1, 1]` onto `[-127, 127]`, whatever the inputs.
pub const LAYER_NORM_TANH_SCALE: f32 = 1.0 / 127.0;
/// The weights start at a multiple of this many bytes from the file's start.
pub const WEIGHTS_ALIGN: usize = 4;
/// Bytes of the trailing CRC-32.
pub const CRC_LEN: usize = 4;
/// The most layers a file may declare.
pub const MAX_FILE_LAYERS: usize = 8;
/// The most convolutions a file may declare: the paper's three. Each slot costs every
/// loaded policy 36 bytes, on the micro:bit's 16 KiB too.
pub const MAX_FILE_CONVS: usize = 3;
/// The longest environment name a file may carry.
pub const MAX_ENV_NAME: usize = 32;
/// Quantisation scale of an image policy's input: the network sees each byte `b` of the
/// camera's frames as `b / 255`, so its int8 value is exactly `b - 128`
/// ([`IMAGE_INPUT_ZERO_POINT`]) and quantising the input loses nothing.
pub const IMAGE_INPUT_SCALE: f32 = 1.0 / 255.0;
/// Quantisation zero point of an image policy's input: byte 0 is int8 -128.
pub const IMAGE_INPUT_ZERO_POINT: i8 = -128;
/// CRC-32 as zlib and PNG use it (ISO-HDLC). A `static`, so that its 1 KiB table is in
/// flash once however many checks use it (a `const` copies it into each crate that does).
pub static CRC32: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// Bytes at an address that is a multiple of [`WEIGHTS_ALIGN`]: a policy file kept in one
/// has aligned weights, as the DSP kernel's loads want (elsewhere it takes the portable
/// kernel: the same bits, about twice the instructions).
///
/// ```
/// use policy_core::format::{Aligned, WEIGHTS_ALIGN};
/// static POLICY: &Aligned<[u8]> = &Aligned(*b"DPOL..."); // or *include_bytes!("x.policy")
/// assert_eq!(POLICY.0.as_ptr() as usize % WEIGHTS_ALIGN, 0);
/// ```
#[repr(C, align(4))]
pub struct Aligned<B: ?Sized>(pub B);

/// A layer's nonlinearity.
///
/// ```
/// use policy_core::format::{Activation, LayerShape};
/// // Hidden layers use ReLU; the output layer's tanh maps onto the action bounds.
/// let out = LayerShape { inputs: 64, outputs: 1, activation: Activation::Tanh };
/// assert_eq!(out.activation, Activation::Tanh);
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Activation {
    /// `max(0, x)`: a clamp at the quantised zero.
    Relu,
    /// `tanh(x)`, on the output layer only.
    Tanh,
    /// No nonlinearity.
    Identity,
    /// Hidden layers only: layer norm over the layer's outputs (each sample's mean and
    /// variance, then a scale and a shift per output, [`LAYER_NORM_EPS`]), then tanh, as in
    /// DrQ-v2's trunk. The int8 path dequantises the accumulators as an output layer's, and
    /// the output is `round(tanh(.) / LAYER_NORM_TANH_SCALE)` at zero point 0.
    LayerNormTanh,
}

/// Bytes of one layer's block in the weights section: its packed weights, and on an
/// [`Activation::LayerNormTanh`] layer the layer norm's f32 scales and shifts after them.
///
/// ```
/// use policy_core::format::{Activation, LayerShape, layer_block_len};
/// use policy_core::layout::weights_len;
/// let relu = LayerShape { inputs: 1568, outputs: 50, activation: Activation::Relu };
/// assert_eq!(layer_block_len(&relu), weights_len(1568, 50));
/// let trunk = LayerShape { activation: Activation::LayerNormTanh, ..relu };
/// assert_eq!(layer_block_len(&trunk), weights_len(1568, 50) + 2 * 4 * 50);
/// ```
pub fn layer_block_len(l: &LayerShape) -> usize {
    let (inputs, outputs) = (usize::from(l.inputs), usize::from(l.outputs));
    let norm = if l.activation == Activation::LayerNormTanh {
        8 * outputs
    } else {
        0
    };
    // Saturating: on a 32-bit core a file's u16 widths could overflow, and a saturated
    // length never passes the loader's checks.
    let padded = crate::layout::padded;
    padded(inputs)
        .saturating_mul(padded(outputs))
        .saturating_add(norm)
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

/// One convolution's shape: valid padding, channels last (HWC), ReLU after it, its output
/// the next convolution's input (or, flattened in the same order, the first layer's).
///
/// ```
/// use policy_core::format::ConvShape;
/// // The `pixels` preset's first layer: 32 filters of 3x3 at stride 2 over 64x64x9.
/// let c = ConvShape { height: 64, width: 64, channels: 9, filters: 32, kernel: 3, stride: 2 };
/// assert_eq!(c.output(), [31, 31, 32]);
/// assert_eq!((c.patch_len(), c.output_len()), (81, 31 * 31 * 32));
/// assert_eq!(c.macs(), 31 * 31 * 32 * 81);
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ConvShape {
    /// Input height, pixels.
    pub height: u16,
    /// Input width, pixels.
    pub width: u16,
    /// Input channels.
    pub channels: u16,
    /// Filters: the output's channels.
    pub filters: u16,
    /// Kernel side, pixels.
    pub kernel: u8,
    /// Step between kernel positions, pixels.
    pub stride: u8,
}

impl ConvShape {
    /// Output height, width and channels (zeros if the kernel does not fit or a size is 0).
    pub fn output(&self) -> [usize; 3] {
        let (k, s) = (usize::from(self.kernel), usize::from(self.stride));
        let side = |n: u16| {
            let n = usize::from(n);
            if k == 0 || s == 0 || k > n {
                0
            } else {
                (n - k) / s + 1
            }
        };
        [
            side(self.height),
            side(self.width),
            usize::from(self.filters),
        ]
    }

    // The products saturate: on a 32-bit core a file's u16 sizes could overflow `usize`, and
    // a saturated size never passes the loader's checks.

    /// Values in one input image.
    pub fn input_len(&self) -> usize {
        usize::from(self.height)
            .saturating_mul(usize::from(self.width))
            .saturating_mul(usize::from(self.channels))
    }

    /// Values in one output image.
    pub fn output_len(&self) -> usize {
        let [h, w, c] = self.output();
        h.saturating_mul(w).saturating_mul(c)
    }

    /// Inputs one output pixel reads: `kernel * kernel * channels`, in (kernel row, kernel
    /// column, channel) order, the order of the weights' columns.
    pub fn patch_len(&self) -> usize {
        let k = usize::from(self.kernel);
        k.saturating_mul(k)
            .saturating_mul(usize::from(self.channels))
    }

    /// Multiply-accumulates of the convolution for one image.
    pub fn macs(&self) -> usize {
        self.output_len().saturating_mul(self.patch_len())
    }
}

/// The header: the architecture, where it came from, and the payload's length.
///
/// ```
/// use policy_core::Policy;
/// # let bytes = policy_core::testing::tiny_policy_bytes();
/// let policy = Policy::<4, 64>::load(&bytes).unwrap();
/// let h = policy.header();
/// assert_eq!((h.obs_dim, h.act_dim, h.env.as_str()), (3, 1, "pendulum"));
/// assert_eq!(h.layers.iter().map(|l| l.outputs).collect::<Vec<_>>(), [16, 16, 1]);
/// ```
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// Observation dimension: for a policy with convolutions, the values of its image
    /// (`height * width * channels` of the first).
    pub obs_dim: u16,
    /// Action dimension.
    pub act_dim: u16,
    /// The convolutions in front of the layers, input first (none for a policy on states).
    pub convs: heapless::Vec<ConvShape, MAX_FILE_CONVS>,
    /// The layers, input to output.
    pub layers: heapless::Vec<LayerShape, MAX_FILE_LAYERS>,
    /// The environment the policy was trained on (e.g. `pendulum`).
    pub env: heapless::String<MAX_ENV_NAME>,
    /// Whether the payload also carries f32 weights for the float reference path.
    pub has_f32: bool,
    /// Payload length, bytes (filled in by [`encode`]).
    pub payload_len: u32,
}

/// The input transform: `x = clamp(obs * scale + offset, low, high)` per component
/// (observation normalisation, the actor's input batch norm and the per-component range
/// folded together), then for the int8 path
/// `q = saturate(round(x / quant_scale) + zero_point)`.
///
/// ```
/// use policy_core::format::Input;
/// // Observation normalisation `(obs - 1) / 2` for one component, unclamped, quantised in
/// // steps of 1/32.
/// let (scale, offset) = (0.5f32.to_le_bytes(), (-0.5f32).to_le_bytes());
/// let (low, high) = (f32::NEG_INFINITY.to_le_bytes(), f32::INFINITY.to_le_bytes());
/// let input = Input { scale: &scale, offset: &offset, low: &low, high: &high,
///                     quant_scale: 1.0 / 32.0, zero_point: 0 };
/// assert_eq!(input.scale.len(), 4);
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
/// use policy_core::format::LayerData;
/// // An output layer of one unit over two inputs (packed: one block of four rows, one group
/// // of four inputs), weights 3 and -2, bias 10, and each accumulator unit worth 0.01
/// // before tanh.
/// let mut w = [0u8; 16];
/// policy_core::layout::pack(&[3, -2], 2, &mut w).unwrap();
/// let b: Vec<u8> = [10i32, 0, 0, 0].iter().flat_map(|b| b.to_le_bytes()).collect();
/// let dq = 0.01f32.to_le_bytes();
/// let out = LayerData { weights: &w, bias: &b, dequant: &dq, ..LayerData::default() };
/// assert!(out.multiplier.is_empty() && out.f32_weights.is_empty());
/// ```
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LayerData<'a> {
    /// int8 weights in the packed layout ([`crate::layout`]), zero point 0, padding zero; on
    /// an [`Activation::LayerNormTanh`] layer the layer norm's f32 scales, then its shifts,
    /// follow them ([`layer_block_len`]). In the file they follow the payload (see the
    /// module's layout), not inside it.
    #[serde(skip)]
    pub weights: &'a [u8],
    /// i32 per padded output (padding zero): the bias in accumulator units minus
    /// `input_zero_point * sum(row)`.
    #[serde(borrow)]
    pub bias: &'a [u8],
    /// Hidden layers: i32 multiplier `m` per padded output (padding zero), the real
    /// multiplier being `m / 2^shift` ([`crate::quant`]); empty on the output layer and on
    /// [`Activation::LayerNormTanh`] layers.
    #[serde(borrow)]
    pub multiplier: &'a [u8],
    /// Hidden layers: the layer's power of two, in [`crate::quant::SHIFTS`] (0 on the output
    /// layer and on [`Activation::LayerNormTanh`] layers).
    pub shift: u8,
    /// Hidden layers: the zero point of the layer's int8 output.
    pub output_zero_point: i8,
    /// Output layer and [`Activation::LayerNormTanh`] layers: f32 per output,
    /// `real = accumulator * dequant` (empty on other hidden layers).
    #[serde(borrow)]
    pub dequant: &'a [u8],
    /// f32 weights for the reference path (empty without them), row-major, unpadded.
    #[serde(borrow)]
    pub f32_weights: &'a [u8],
    /// f32 biases for the reference path (empty without them).
    #[serde(borrow)]
    pub f32_bias: &'a [u8],
}

/// One convolution's data: a hidden layer's arrays ([`LayerData`]'s fields of the same
/// names) for a layer of [`ConvShape::patch_len`] inputs and [`ConvShape::filters`] outputs.
///
/// ```
/// use policy_core::format::ConvData;
/// # let bytes = policy_core::testing::tiny_pixel_policy_bytes();
/// let policy = policy_core::PixelPolicy::<4, 64, 512, 64>::load(&bytes).unwrap();
/// let first: &ConvData = &policy.convs()[0];
/// assert_eq!(first.weights.len(), 28 * 4); // a 3x3x3 patch, padded to 28, by 4 filters
/// ```
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ConvData<'a> {
    /// int8 weights in the packed layout, one row per filter; after the payload, as a
    /// layer's.
    #[serde(skip)]
    pub weights: &'a [u8],
    /// i32 per padded filter: as [`LayerData::bias`].
    #[serde(borrow)]
    pub bias: &'a [u8],
    /// i32 per padded filter: as [`LayerData::multiplier`].
    #[serde(borrow)]
    pub multiplier: &'a [u8],
    /// As [`LayerData::shift`].
    pub shift: u8,
    /// The zero point of the output, which is also ReLU's floor.
    pub output_zero_point: i8,
}

impl<'a> ConvData<'a> {
    /// A hidden layer's arrays as a convolution's (its output-layer and f32 arrays, which a
    /// convolution has none of, left behind).
    ///
    /// ```
    /// use policy_core::format::{ConvData, LayerData};
    /// let layer = LayerData { shift: 32, output_zero_point: -128, ..LayerData::default() };
    /// assert_eq!(ConvData::from_hidden(&layer).as_layer(), layer);
    /// ```
    pub fn from_hidden(layer: &LayerData<'a>) -> Self {
        ConvData {
            weights: layer.weights,
            bias: layer.bias,
            multiplier: layer.multiplier,
            shift: layer.shift,
            output_zero_point: layer.output_zero_point,
        }
    }

    /// The same arrays as a hidden layer's.
    pub fn as_layer(&self) -> LayerData<'a> {
        LayerData {
            weights: self.weights,
            bias: self.bias,
            multiplier: self.multiplier,
            shift: self.shift,
            output_zero_point: self.output_zero_point,
            ..LayerData::default()
        }
    }
}

/// Everything between the header and the CRC.
///
/// ```
/// use policy_core::Policy;
/// # let bytes = policy_core::testing::tiny_policy_bytes();
/// // A loaded policy's payload is validated against its header: every layer has its data.
/// let policy = Policy::<4, 64>::load(&bytes).unwrap();
/// assert_eq!(policy.macs(), 3 * 16 + 16 * 16 + 16);
/// ```
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Payload<'a> {
    /// The input transform (for images: empty arrays, and the quantisation of
    /// [`IMAGE_INPUT_SCALE`] and [`IMAGE_INPUT_ZERO_POINT`]).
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
/// use policy_core::format::{Header, Payload, EncodeError, encode};
/// let mut small = [0u8; 8];
/// let err = encode(&Header::default(), &Payload::default(), &mut small).unwrap_err();
/// assert_eq!(err, EncodeError::BufferTooSmall);
/// assert_eq!(err.to_string(), "the output buffer is too small for the policy file");
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EncodeError {
    /// The output buffer cannot hold the file.
    BufferTooSmall,
    /// The payload is larger than 4 GiB.
    TooLarge,
    /// A convolution's weights are not [`crate::layout::weights_len`] bytes for its shape, or
    /// a layer's not [`layer_block_len`] (or the header and payload have different numbers
    /// of them).
    Layout,
}

impl core::fmt::Display for EncodeError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            EncodeError::BufferTooSmall => "the output buffer is too small for the policy file",
            EncodeError::TooLarge => "the policy payload is larger than 4 GiB",
            EncodeError::Layout => "a layer's weights do not have the packed length of its shape",
        })
    }
}

impl core::error::Error for EncodeError {}

/// A byte string that ends in the CRC-32 of everything before it (policy files, golden
/// vectors, deployment configs, checkpoints), split apart.
///
/// ```
/// use policy_core::format::{seal, unseal};
/// let mut buf = *b"body....";
/// let n = seal(&mut buf, 4).unwrap();
/// let sealed = unseal(&buf[..n]).unwrap();
/// assert_eq!(sealed.body, b"body");
/// assert!(sealed.intact());
/// buf[0] ^= 1;
/// assert!(!unseal(&buf[..n]).unwrap().intact());
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Sealed<'a> {
    /// The bytes the CRC covers.
    pub body: &'a [u8],
    /// The CRC the bytes carry.
    pub stored: u32,
    /// The CRC of `body`.
    pub computed: u32,
}

impl Sealed<'_> {
    /// Whether the stored CRC is the body's.
    pub fn intact(&self) -> bool {
        self.stored == self.computed
    }
}

/// Splits `bytes` into its body and trailing CRC-32 (None if shorter than the CRC).
#[inline]
pub fn unseal(bytes: &[u8]) -> Option<Sealed<'_>> {
    let (body, crc) = bytes.split_last_chunk::<CRC_LEN>()?;
    Some(Sealed {
        body,
        stored: u32::from_le_bytes(*crc),
        computed: CRC32.checksum(body),
    })
}

/// Writes the CRC-32 of `out[..end]` right after it; returns the length with the CRC (None if
/// `out` has no room for it).
#[inline]
pub fn seal(out: &mut [u8], end: usize) -> Option<usize> {
    let crc = CRC32.checksum(out.get(..end)?);
    out.get_mut(end..end.checked_add(CRC_LEN)?)?
        .copy_from_slice(&crc.to_le_bytes());
    Some(end + CRC_LEN)
}

/// Where the parts of a file lie, as byte ranges from its start, by what its header says.
///
/// ```
/// use policy_core::format::{Activation, Header, LayerShape, sections};
/// let mut h = Header { payload_len: 101, ..Header::default() };
/// h.layers.push(LayerShape { inputs: 3, outputs: 64, activation: Activation::Relu }).unwrap();
/// let s = sections(&h, 30).unwrap();
/// assert_eq!(s.payload, 30..131);
/// assert_eq!(s.weights, 132..132 + 4 * 64); // from the next multiple of four
/// ```
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Sections {
    /// The postcard-encoded payload.
    pub payload: core::ops::Range<usize>,
    /// Every convolution's packed weights, then every layer's block ([`layer_block_len`]),
    /// one after another; the CRC follows.
    pub weights: core::ops::Range<usize>,
}

/// The sections of a file whose header ends (and payload starts) at `payload_start`; `None`
/// if they would not fit in `usize`.
pub fn sections(header: &Header, payload_start: usize) -> Option<Sections> {
    let payload_end = payload_start.checked_add(usize::try_from(header.payload_len).ok()?)?;
    let weights_start = payload_end.checked_next_multiple_of(WEIGHTS_ALIGN)?;
    let mut len = 0usize;
    for c in &header.convs {
        let inputs = crate::layout::padded(c.patch_len());
        let outputs = crate::layout::padded(usize::from(c.filters));
        len = len.checked_add(inputs.checked_mul(outputs)?)?;
    }
    for l in &header.layers {
        len = len.checked_add(layer_block_len(l))?;
    }
    Some(Sections {
        payload: payload_start..payload_end,
        weights: weights_start..weights_start.checked_add(len)?,
    })
}

/// The (inputs, outputs) of every block of packed weights, in the file's order: each
/// convolution's (a patch in, its filters out), then each layer's (whose block may hold its
/// layer norm after the weights: [`layer_block_len`]).
///
/// ```
/// # let bytes = policy_core::testing::tiny_policy_bytes();
/// let policy = policy_core::Policy::<4, 64>::load(&bytes).unwrap();
/// let shapes: Vec<_> = policy_core::format::weight_shapes(policy.header()).collect();
/// assert_eq!(shapes, [(3, 16), (16, 16), (16, 1)]);
/// ```
pub fn weight_shapes(header: &Header) -> impl Iterator<Item = (usize, usize)> + '_ {
    let convs = header
        .convs
        .iter()
        .map(|c| (c.patch_len(), usize::from(c.filters)));
    let layers = header
        .layers
        .iter()
        .map(|l| (usize::from(l.inputs), usize::from(l.outputs)));
    convs.chain(layers)
}

/// The most bytes a postcard-encoded [`Header`] takes: magic and version aside, every field
/// at its widest (varints of u16 take 3 bytes, of u32 5).
const MAX_HEADER_LEN: usize =
    3 + 3 + 1 + MAX_FILE_CONVS * 14 + 1 + MAX_FILE_LAYERS * 7 + 1 + MAX_ENV_NAME + 1 + 5;

/// Writes a policy file into `out` and returns its length. The header's `payload_len` is
/// filled in here, and the CRC-32 over everything is appended. A policy on states: for one
/// with convolutions, [`encode_with_convs`].
///
/// ```
/// use policy_core::format::{CRC32, CRC_LEN, Header, Payload, encode};
/// let mut buf = [0u8; 256];
/// let n = encode(&Header::default(), &Payload::default(), &mut buf).unwrap();
/// let (body, crc) = buf[..n].split_at(n - CRC_LEN);
/// assert_eq!(&body[..4], b"DPOL");
/// assert_eq!(crc, CRC32.checksum(body).to_le_bytes());
/// ```
pub fn encode(
    header: &Header,
    payload: &Payload<'_>,
    out: &mut [u8],
) -> Result<usize, EncodeError> {
    encode_with_convs(header, payload, &[], out)
}

/// [`encode`] for a policy whose header declares convolutions, with their data.
pub fn encode_with_convs(
    header: &Header,
    payload: &Payload<'_>,
    convs: &[ConvData<'_>],
    out: &mut [u8],
) -> Result<usize, EncodeError> {
    let conv_blocks = weight_shapes(header)
        .zip(convs)
        .all(|((inputs, outputs), c)| {
            c.weights.len() == crate::layout::weights_len(inputs, outputs)
        });
    let layer_blocks = header
        .layers
        .iter()
        .zip(&payload.layers)
        .all(|(shape, l)| l.weights.len() == layer_block_len(shape));
    let shapes_fit = header.layers.len() == payload.layers.len()
        && header.convs.len() == convs.len()
        && conv_blocks
        && layer_blocks;
    if !shapes_fit {
        return Err(EncodeError::Layout);
    }
    // The payload goes behind room for the widest header first, so that its length is known
    // before the header is written in front of it.
    let reserve = 6 + MAX_HEADER_LEN;
    let tail = out.get_mut(reserve..).ok_or(EncodeError::BufferTooSmall)?;
    let payload_len = postcard::to_slice(payload, tail)
        .map_err(|_| EncodeError::BufferTooSmall)?
        .len();
    let tail = tail
        .get_mut(payload_len..)
        .ok_or(EncodeError::BufferTooSmall)?;
    let payload_len = payload_len
        + postcard::to_slice(convs, tail)
            .map_err(|_| EncodeError::BufferTooSmall)?
            .len();
    let header = Header {
        payload_len: u32::try_from(payload_len).map_err(|_| EncodeError::TooLarge)?,
        ..header.clone()
    };
    let mut head = [0u8; MAX_HEADER_LEN];
    let head = postcard::to_slice(&header, &mut head).map_err(|_| EncodeError::BufferTooSmall)?;
    let start = 6 + head.len();
    let sections = sections(&header, start).ok_or(EncodeError::TooLarge)?;
    if out.len() < sections.weights.end + CRC_LEN {
        return Err(EncodeError::BufferTooSmall);
    }
    let layer_norm = header
        .layers
        .iter()
        .any(|l| l.activation == Activation::LayerNormTanh);
    let version = if layer_norm {
        VERSION
    } else {
        VERSION_WITHOUT_LAYER_NORM
    };
    out[..4].copy_from_slice(&MAGIC);
    out[4..6].copy_from_slice(&version.to_le_bytes());
    out[6..start].copy_from_slice(head);
    out.copy_within(reserve..reserve + payload_len, start);
    out[sections.payload.end..sections.weights.start].fill(0);
    let mut at = sections.weights.start;
    let conv_weights = convs.iter().map(|c| c.weights);
    for w in conv_weights.chain(payload.layers.iter().map(|l| l.weights)) {
        out[at..at + w.len()].copy_from_slice(w);
        at += w.len();
    }
    seal(out, sections.weights.end).ok_or(EncodeError::BufferTooSmall)
}
