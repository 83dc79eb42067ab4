//! Loading a policy file (every check up front) and running it: the int8 path the firmware
//! uses, and the f32 reference path.
//!
//! `Policy<'a, LAYERS, WIDTH>` borrows the file's bytes; `Scratch<WIDTH>` holds the only RAM
//! that inference needs, `6 * WIDTH` bytes, known at compile time.
//!
//! ```
//! use policy_core::{LoadError, Policy};
//! // A file that is not a policy is refused with a reason, never a panic.
//! assert_eq!(Policy::<4, 64>::load(b"not a policy").unwrap_err(), LoadError::BadMagic);
//! ```

use crate::format::{
    Activation, CRC_LEN, ConvShape, Header, IMAGE_INPUT_SCALE, IMAGE_INPUT_ZERO_POINT,
    LAYER_NORM_EPS, LAYER_NORM_TANH_SCALE, LayerData, LayerShape, MAGIC, Payload, VERSION,
    VERSION_WITHOUT_LAYER_NORM, layer_block_len, sections, unseal, weight_shapes,
};
use crate::kernel::{self, Requant};
use crate::layout::{self, padded};
use crate::quant::{self, saturate_round_i8};

/// Why a policy file was refused.
///
/// ```
/// use policy_core::{LoadError, Policy};
/// # let bytes = policy_core::testing::tiny_policy_bytes();
/// // A file cut short in transfer is refused before any of it is used.
/// let err = Policy::<4, 64>::load(&bytes[..bytes.len() - 10]).unwrap_err();
/// assert_eq!(err, LoadError::Truncated);
/// assert_eq!(err.to_string(), "policy file is truncated");
/// // So is one wider than the build's capacity.
/// let err = Policy::<4, 8>::load(&bytes).unwrap_err();
/// assert_eq!(err, LoadError::TooWide { found: 16, capacity: 8 });
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LoadError {
    /// The file does not start with `DPOL`.
    BadMagic,
    /// A format version this build does not read.
    UnsupportedVersion(u16),
    /// The file ends early.
    Truncated,
    /// The bytes do not decode as a policy.
    Malformed,
    /// The CRC-32 at the end does not match the bytes before it.
    BadCrc {
        /// The value the file carries.
        expected: u32,
        /// The value of its bytes.
        found: u32,
    },
    /// More layers than this build's `LAYERS` capacity.
    TooManyLayers {
        /// In the file.
        found: usize,
        /// Compiled capacity.
        capacity: usize,
    },
    /// A layer (or the observation or action) wider than this build's `WIDTH` capacity.
    TooWide {
        /// In the file.
        found: usize,
        /// Compiled capacity.
        capacity: usize,
    },
    /// The header and payload disagree, or a value is out of range; says which part.
    Inconsistent(&'static str),
    /// The policy observes images (it has convolutions): load it as a
    /// [`PixelPolicy`](crate::PixelPolicy).
    Images,
    /// The policy observes states (no convolutions): load it as a [`Policy`].
    NoImages,
    /// The policy has a layer norm ([`Activation::LayerNormTanh`]) and this build of
    /// policy-core was made without its `layer-norm` feature.
    LayerNormNotBuilt,
    /// An image policy needs more of a [`PixelScratch`](crate::PixelScratch) buffer than this
    /// build's capacity.
    ScratchTooSmall {
        /// Which buffer (`maps` or `patch`).
        buffer: &'static str,
        /// Elements the policy needs.
        needs: usize,
        /// Compiled capacity.
        capacity: usize,
    },
}

impl core::fmt::Display for LoadError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            LoadError::BadMagic => f.write_str("not a policy file (bad magic)"),
            LoadError::UnsupportedVersion(v) => write!(f, "unsupported policy format version {v}"),
            LoadError::Truncated => f.write_str("policy file is truncated"),
            LoadError::Malformed => f.write_str("policy file is malformed"),
            LoadError::BadCrc { expected, found } => {
                write!(
                    f,
                    "policy file CRC mismatch: file says {expected:#010x}, its bytes give {found:#010x}"
                )
            }
            LoadError::TooManyLayers { found, capacity } => {
                write!(
                    f,
                    "policy has {found} layers; this build holds at most {capacity}"
                )
            }
            LoadError::TooWide { found, capacity } => {
                write!(
                    f,
                    "policy has a width of {found}; this build holds at most {capacity}"
                )
            }
            LoadError::Inconsistent(what) => write!(f, "policy file is inconsistent: {what}"),
            LoadError::Images => f.write_str(
                "policy observes images (it has convolutions): load it as a PixelPolicy",
            ),
            LoadError::NoImages => {
                f.write_str("policy observes states, not images: load it as a Policy")
            }
            LoadError::LayerNormNotBuilt => f.write_str(
                "policy has a layer norm: build policy-core with its layer-norm feature",
            ),
            LoadError::ScratchTooSmall {
                buffer,
                needs,
                capacity,
            } => write!(
                f,
                "policy needs {needs} elements of scratch `{buffer}`; this build holds {capacity}"
            ),
        }
    }
}

impl core::error::Error for LoadError {}

/// Why an action could not be computed. The caller falls back to its safe action.
///
/// ```
/// use policy_core::{ActError, Policy, Scratch};
/// # let bytes = policy_core::testing::tiny_policy_bytes();
/// let policy = Policy::<4, 64>::load(&bytes).unwrap();
/// let mut action = [0.0f32; 1];
/// let err = policy.act(&[0.0, 0.0, f32::INFINITY], &mut Scratch::new(), &mut action);
/// assert_eq!(err, Err(ActError::NonFiniteObservation { index: 2 }));
/// let err = policy.act(&[0.0, 0.0], &mut Scratch::new(), &mut action);
/// assert_eq!(err, Err(ActError::ObservationLength { expected: 3, got: 2 }));
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ActError {
    /// Observation component `index` is NaN or infinite.
    NonFiniteObservation {
        /// Which component.
        index: usize,
    },
    /// The observation slice has the wrong length.
    ObservationLength {
        /// The policy's observation dimension.
        expected: usize,
        /// The length given.
        got: usize,
    },
    /// The action slice has the wrong length.
    ActionLength {
        /// The policy's action dimension.
        expected: usize,
        /// The length given.
        got: usize,
    },
    /// The file carries no f32 weights for the reference path.
    NoF32Weights,
}

impl core::fmt::Display for ActError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ActError::NonFiniteObservation { index } => {
                write!(f, "observation {index} is not finite")
            }
            ActError::ObservationLength { expected, got } => {
                write!(
                    f,
                    "observation has {got} components, the policy takes {expected}"
                )
            }
            ActError::ActionLength { expected, got } => {
                write!(
                    f,
                    "action buffer has {got} slots, the policy gives {expected}"
                )
            }
            ActError::NoF32Weights => f.write_str("policy file has no f32 weights"),
        }
    }
}

impl core::error::Error for ActError {}

/// The int8 path's working memory: a layer's `WIDTH` int16 activations (int8 values) and
/// its `WIDTH` int32 accumulators, `6 * WIDTH` bytes, word-aligned for the DSP kernel's loads.
/// A layer reads the activations into the accumulators, then writes its outputs over them.
/// `WIDTH` is a multiple of four (the kernel's groups); another is refused when compiling.
///
/// ```
/// let s = policy_core::Scratch::<64>::new();
/// assert_eq!(core::mem::size_of_val(&s), 384);
/// ```
#[repr(C, align(4))]
pub struct Scratch<const WIDTH: usize> {
    pub(crate) x: [i16; WIDTH],
    pub(crate) acc: [i32; WIDTH],
}

impl<const WIDTH: usize> Scratch<WIDTH> {
    /// Zeroed buffers.
    pub const fn new() -> Self {
        const {
            assert!(
                WIDTH.is_multiple_of(layout::GROUP),
                "WIDTH must be a multiple of four"
            )
        };
        Scratch {
            x: [0; WIDTH],
            acc: [0; WIDTH],
        }
    }
}

impl<const WIDTH: usize> Default for Scratch<WIDTH> {
    fn default() -> Self {
        Self::new()
    }
}

/// Working memory of the f32 path: two activation buffers of `WIDTH` elements, one being
/// read while the next layer writes the other.
pub struct Buffers<T, const WIDTH: usize> {
    a: [T; WIDTH],
    b: [T; WIDTH],
}

/// The f32 path's working memory: `2 * WIDTH` floats.
///
/// ```
/// let s = policy_core::ScratchF32::<64>::new();
/// assert_eq!(core::mem::size_of_val(&s), 512);
/// ```
pub type ScratchF32<const WIDTH: usize> = Buffers<f32, WIDTH>;

impl<const WIDTH: usize> Buffers<f32, WIDTH> {
    /// Zeroed buffers.
    pub const fn new() -> Self {
        Buffers {
            a: [0.0; WIDTH],
            b: [0.0; WIDTH],
        }
    }
}

impl<T: Copy + Default, const WIDTH: usize> Default for Buffers<T, WIDTH> {
    fn default() -> Self {
        Buffers {
            a: [T::default(); WIDTH],
            b: [T::default(); WIDTH],
        }
    }
}

/// A validated policy, borrowing the file's bytes.
#[derive(Clone, Debug)]
pub struct Policy<'a, const LAYERS: usize, const WIDTH: usize> {
    header: Header,
    payload: Payload<'a>,
    /// See [`Policy::conv_bytes`].
    convs: (&'a [u8], &'a [u8]),
}

fn f32s(bytes: &[u8]) -> impl Iterator<Item = f32> + '_ {
    bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
}

/// The `i`th little-endian f32 of `bytes` (0 past the end: lengths are checked at load).
fn f32_at(bytes: &[u8], i: usize) -> f32 {
    match bytes.get(4 * i..4 * i + 4) {
        Some(c) => f32::from_le_bytes([c[0], c[1], c[2], c[3]]),
        None => 0.0,
    }
}

fn i32s(bytes: &[u8]) -> impl Iterator<Item = i32> + '_ {
    bytes
        .chunks_exact(4)
        .map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]]))
}

fn require(ok: bool, what: &'static str) -> Result<(), LoadError> {
    if ok {
        Ok(())
    } else {
        Err(LoadError::Inconsistent(what))
    }
}

fn decode_error(e: postcard::Error) -> LoadError {
    match e {
        postcard::Error::DeserializeUnexpectedEnd => LoadError::Truncated,
        _ => LoadError::Malformed,
    }
}

impl<'a, const LAYERS: usize, const WIDTH: usize> Policy<'a, LAYERS, WIDTH> {
    /// Checks a policy file completely: magic, version, length, the CRC over every byte,
    /// capacity, and that every array has the length and range its layer needs. After this,
    /// inference cannot fail on the file's account.
    // Out of line: its temporaries then share no stack frame with the caller's (on the
    // micro:bit the controller's boot is the deepest the stack goes).
    ///
    /// A file with convolutions is refused ([`LoadError::Images`]): it is a
    /// [`PixelPolicy`](crate::PixelPolicy)'s.
    #[inline(never)]
    pub fn load(bytes: &'a [u8]) -> Result<Self, LoadError> {
        Self::parse(bytes, false)
    }

    /// [`Policy::load`]'s checks, for a file with convolutions if `images`, else without.
    // Inlined into each loader, so that the policy is built where the loader returns it: a
    // copy fewer of it on the stack (on the micro:bit's 16 KiB, the boot is the deepest).
    #[inline(always)]
    pub(crate) fn parse(bytes: &'a [u8], images: bool) -> Result<Self, LoadError> {
        const {
            assert!(
                WIDTH.is_multiple_of(layout::GROUP),
                "WIDTH must be a multiple of four"
            )
        };
        let (magic, rest) = bytes.split_at_checked(4).ok_or(LoadError::BadMagic)?;
        if magic != MAGIC {
            return Err(LoadError::BadMagic);
        }
        let (version, rest) = rest.split_at_checked(2).ok_or(LoadError::Truncated)?;
        let version = u16::from_le_bytes([version[0], version[1]]);
        if version != VERSION && version != VERSION_WITHOUT_LAYER_NORM {
            return Err(LoadError::UnsupportedVersion(version));
        }
        // The header is decoded before the CRC is checked only to find where the file ends;
        // none of its values is used until the CRC has vouched for it.
        let (header, rest): (Header, &[u8]) =
            postcard::take_from_bytes(rest).map_err(decode_error)?;
        let s = sections(&header, bytes.len() - rest.len()).ok_or(LoadError::Truncated)?;
        let need = s
            .weights
            .end
            .checked_add(CRC_LEN)
            .ok_or(LoadError::Truncated)?;
        if bytes.len() < need {
            return Err(LoadError::Truncated);
        }
        require(bytes.len() == need, "bytes after the CRC")?;
        let sealed = unseal(bytes).ok_or(LoadError::Truncated)?;
        if !sealed.intact() {
            return Err(LoadError::BadCrc {
                expected: sealed.stored,
                found: sealed.computed,
            });
        }
        match (images, header.convs.is_empty()) {
            (false, false) => return Err(LoadError::Images),
            (true, true) => return Err(LoadError::NoImages),
            _ => {}
        }
        Self::check_architecture(&header)?;
        let payload = bytes.get(s.payload.clone()).ok_or(LoadError::Truncated)?;
        let (mut payload, convs): (Payload<'a>, &'a [u8]) =
            postcard::take_from_bytes(payload).map_err(decode_error)?;
        // A policy on states has an empty sequence of convolution data.
        require(
            images || convs == [0],
            "convolution data on a policy on states",
        )?;
        let padding = bytes.get(s.payload.end..s.weights.start).unwrap_or(&[]);
        require(
            padding.iter().all(|b| *b == 0),
            "padding before the weights",
        )?;
        let mut weights = bytes.get(s.weights).ok_or(LoadError::Truncated)?;
        require(payload.layers.len() == header.layers.len(), "layer count")?;
        let conv_len: usize = weight_shapes(&header)
            .take(header.convs.len())
            .map(|(inputs, outputs)| layout::weights_len(inputs, outputs))
            .sum();
        let conv_weights;
        (conv_weights, weights) = weights
            .split_at_checked(conv_len)
            .ok_or(LoadError::Truncated)?;
        for (l, shape) in payload.layers.iter_mut().zip(&header.layers) {
            let len = layer_block_len(shape);
            (l.weights, weights) = weights.split_at_checked(len).ok_or(LoadError::Truncated)?;
        }
        let layer_norm = header
            .layers
            .iter()
            .any(|l| l.activation == Activation::LayerNormTanh);
        require(
            layer_norm == (version == VERSION),
            "the version is not the one its layers need",
        )?;
        Self::check_payload(&header, &payload)?;
        Ok(Policy {
            header,
            payload,
            convs: (convs, conv_weights),
        })
    }

    /// An image policy's convolution data, still encoded, and their packed weights (empty
    /// slices for a policy on states): [`PixelPolicy`](crate::PixelPolicy) decodes them.
    pub(crate) fn conv_bytes(&self) -> (&'a [u8], &'a [u8]) {
        self.convs
    }

    fn check_architecture(h: &Header) -> Result<(), LoadError> {
        if h.layers.len() > LAYERS {
            return Err(LoadError::TooManyLayers {
                found: h.layers.len(),
                capacity: LAYERS,
            });
        }
        require(!h.layers.is_empty(), "no layers")?;
        // Observations of states are the first layer's input; images go through the
        // convolutions, whose filters and last output are in the dense scratch.
        let dense_obs = h.convs.is_empty().then_some(h.obs_dim);
        let filters = h.convs.iter().map(|c| c.filters);
        let widths = dense_obs
            .into_iter()
            .chain([h.act_dim])
            .chain(filters)
            .chain(h.layers.iter().map(|l| l.inputs.max(l.outputs)));
        for w in widths {
            if usize::from(w) > WIDTH {
                return Err(LoadError::TooWide {
                    found: usize::from(w),
                    capacity: WIDTH,
                });
            }
        }
        require(
            h.obs_dim > 0 && h.act_dim > 0,
            "empty observation or action",
        )?;
        let mut width = match Self::check_convs(h)? {
            Some(features) => features,
            None => h.obs_dim,
        };
        for l in &h.layers {
            require(
                l.inputs == width && l.outputs > 0,
                "layer widths do not chain",
            )?;
            width = l.outputs;
        }
        require(width == h.act_dim, "last layer is not the action width")?;
        let (last, hidden) = h
            .layers
            .split_last()
            .ok_or(LoadError::Inconsistent("no layers"))?;
        require(
            hidden.iter().all(|l| l.activation != Activation::Tanh),
            "tanh on a hidden layer",
        )?;
        if !cfg!(feature = "layer-norm")
            && hidden
                .iter()
                .any(|l| l.activation == Activation::LayerNormTanh)
        {
            return Err(LoadError::LayerNormNotBuilt);
        }
        require(
            last.activation == Activation::Tanh || last.activation == Activation::Identity,
            "ReLU or layer norm on the output layer",
        )
    }

    /// The convolutions chain, each kernel fits its image, and the first reads the whole
    /// observation; returns the last one's output length (the features), if any.
    fn check_convs(h: &Header) -> Result<Option<u16>, LoadError> {
        let Some(first) = h.convs.first() else {
            return Ok(None);
        };
        require(
            first.input_len() == usize::from(h.obs_dim),
            "the first convolution does not read the observation",
        )?;
        let mut input = (first.height, first.width, first.channels);
        for c in &h.convs {
            require(
                (c.height, c.width, c.channels) == input,
                "convolutions do not chain",
            )?;
            require(
                c.filters > 0 && c.channels > 0 && c.stride > 0 && c.output_len() > 0,
                "a convolution's kernel does not fit its image",
            )?;
            let [oh, ow, f] = c.output();
            input = (
                u16::try_from(oh).map_err(|_| LoadError::Inconsistent("convolution size"))?,
                u16::try_from(ow).map_err(|_| LoadError::Inconsistent("convolution size"))?,
                u16::try_from(f).map_err(|_| LoadError::Inconsistent("convolution size"))?,
            );
        }
        let features = h.convs.last().map_or(0, ConvShape::output_len);
        u16::try_from(features)
            .map(Some)
            .map_err(|_| LoadError::Inconsistent("convolution features wider than a layer"))
    }

    fn check_payload(h: &Header, p: &Payload<'a>) -> Result<(), LoadError> {
        if !h.convs.is_empty() {
            return Self::check_image_payload(h, p);
        }
        let obs = usize::from(h.obs_dim);
        let finite = |b: &[u8]| f32s(b).all(f32::is_finite);
        let inp = &p.input;
        require(
            [inp.scale, inp.offset, inp.low, inp.high]
                .iter()
                .all(|b| b.len() == 4 * obs),
            "input transform length",
        )?;
        require(
            finite(inp.scale) && finite(inp.offset),
            "non-finite input transform",
        )?;
        require(
            f32s(inp.low).zip(f32s(inp.high)).all(|(lo, hi)| lo <= hi),
            "input clamp bounds (NaN or out of order)",
        )?;
        require(
            inp.quant_scale.is_finite() && inp.quant_scale > 0.0,
            "input quantisation scale",
        )?;
        Self::check_action_bounds(h, p)?;
        Self::check_layers(h, p)
    }

    /// An image policy: its input is the fixed image quantisation, with no transform, and
    /// it carries no f32 weights (its convolutions are checked by `PixelPolicy::load`).
    fn check_image_payload(h: &Header, p: &Payload<'a>) -> Result<(), LoadError> {
        let inp = &p.input;
        require(
            [inp.scale, inp.offset, inp.low, inp.high]
                .iter()
                .all(|b| b.is_empty())
                && inp.quant_scale == IMAGE_INPUT_SCALE
                && inp.zero_point == IMAGE_INPUT_ZERO_POINT,
            "image input transform",
        )?;
        require(!h.has_f32, "f32 weights on an image policy")?;
        Self::check_action_bounds(h, p)?;
        Self::check_layers(h, p)
    }

    fn check_action_bounds(h: &Header, p: &Payload<'a>) -> Result<(), LoadError> {
        let act = usize::from(h.act_dim);
        let finite = |b: &[u8]| f32s(b).all(f32::is_finite);
        require(
            p.action_low.len() == 4 * act && p.action_high.len() == 4 * act,
            "action bounds length",
        )?;
        require(
            finite(p.action_low) && finite(p.action_high),
            "non-finite action bounds",
        )?;
        require(
            f32s(p.action_low)
                .zip(f32s(p.action_high))
                .all(|(lo, hi)| lo <= hi),
            "action bounds out of order",
        )
    }

    fn check_layers(h: &Header, p: &Payload<'a>) -> Result<(), LoadError> {
        // The layer count was checked when the weights were placed.
        let last = h.layers.len() - 1;
        for (i, (shape, data)) in h.layers.iter().zip(&p.layers).enumerate() {
            let (inputs, outputs) = (usize::from(shape.inputs), usize::from(shape.outputs));
            let (weights, norm) = split_block(shape, data.weights);
            if let Some((gamma, beta)) = norm {
                require(
                    f32s(gamma).chain(f32s(beta)).all(f32::is_finite),
                    "non-finite layer norm",
                )?;
                require(
                    data.output_zero_point == 0,
                    "a zero point on a layer norm's output",
                )?;
            }
            let data = LayerData { weights, ..*data };
            let dequantised = i == last || norm.is_some();
            Self::check_layer(inputs, outputs, &data, dequantised, h.has_f32)?;
        }
        Ok(())
    }

    /// `d`'s arrays fit a layer of `inputs` and `out` whose accumulators are dequantised in
    /// float (`is_output`: the output layer's, a layer norm's) or requantised in integers.
    pub(crate) fn check_layer(
        inputs: usize,
        out: usize,
        d: &LayerData<'_>,
        is_output: bool,
        has_f32: bool,
    ) -> Result<(), LoadError> {
        let rows = padded(out);
        require(
            layout::padding_is_zero(d.weights, inputs, out),
            "weights padding is not zero",
        )?;
        require(d.bias.len() == 4 * rows, "bias length")?;
        require(
            d.bias.get(4 * out..).unwrap_or(&[]).iter().all(|b| *b == 0),
            "bias padding is not zero",
        )?;
        if is_output {
            require(
                d.multiplier.is_empty() && d.shift == 0,
                "requantisation on the output layer",
            )?;
            require(d.dequant.len() == 4 * out, "output dequantisation length")?;
            require(
                f32s(d.dequant).all(f32::is_finite),
                "non-finite output dequantisation",
            )?;
        } else {
            require(d.multiplier.len() == 4 * rows, "requantisation length")?;
            require(
                d.multiplier
                    .get(4 * out..)
                    .unwrap_or(&[])
                    .iter()
                    .all(|b| *b == 0),
                "multiplier padding is not zero",
            )?;
            require(d.dequant.is_empty(), "dequantisation on a hidden layer")?;
            require(i32s(d.multiplier).all(|m| m >= 0), "negative multiplier")?;
            require(quant::SHIFTS.contains(&d.shift), "shift out of range")?;
        }
        let n = inputs * out;
        if has_f32 {
            require(
                d.f32_weights.len() == 4 * n && d.f32_bias.len() == 4 * out,
                "f32 weights length",
            )?;
            require(
                f32s(d.f32_weights).all(f32::is_finite) && f32s(d.f32_bias).all(f32::is_finite),
                "non-finite f32 weights",
            )?;
        } else {
            require(
                d.f32_weights.is_empty() && d.f32_bias.is_empty(),
                "f32 weights without the flag",
            )?;
        }
        Ok(())
    }

    /// The payload: the input transform, every layer's arrays (the weights too) and the
    /// action bounds, as the file holds them.
    ///
    /// ```
    /// # let bytes = policy_core::testing::tiny_policy_bytes();
    /// let policy = policy_core::Policy::<4, 64>::load(&bytes).unwrap();
    /// assert_eq!(policy.payload().layers[0].weights.len(), 4 * 16);
    /// ```
    pub fn payload(&self) -> &Payload<'a> {
        &self.payload
    }

    /// The header: architecture, environment name, sizes.
    pub fn header(&self) -> &Header {
        &self.header
    }

    /// The environment the policy was trained on.
    pub fn env(&self) -> &str {
        &self.header.env
    }

    /// Multiply-accumulates of one inference.
    pub fn macs(&self) -> usize {
        let convs: usize = self.header.convs.iter().map(ConvShape::macs).sum();
        convs
            + self
                .header
                .layers
                .iter()
                .map(LayerShape::macs)
                .sum::<usize>()
    }

    /// The observation (or image) and action buffers have the header's lengths.
    pub(crate) fn check_lengths(&self, obs: usize, action: usize) -> Result<(), ActError> {
        let (od, ad) = (
            usize::from(self.header.obs_dim),
            usize::from(self.header.act_dim),
        );
        if obs != od {
            return Err(ActError::ObservationLength {
                expected: od,
                got: obs,
            });
        }
        if action != ad {
            return Err(ActError::ActionLength {
                expected: ad,
                got: action,
            });
        }
        Ok(())
    }

    fn check_io(&self, obs: &[f32], action: &[f32]) -> Result<(), ActError> {
        self.check_lengths(obs.len(), action.len())?;
        match obs.iter().position(|x| !x.is_finite()) {
            Some(index) => Err(ActError::NonFiniteObservation { index }),
            None => Ok(()),
        }
    }

    /// The normalised input `x_i` for observation component `i`.
    fn normalized<'s>(&'s self, obs: &'s [f32]) -> impl Iterator<Item = f32> + 's {
        let inp = &self.payload.input;
        obs.iter().enumerate().map(|(i, o)| {
            // By index, and comparisons rather than `max` and `min`: on a Cortex-M4 a zip of
            // the four arrays' iterators and the library calls cost 90 instructions a
            // component. The value is never NaN (finite observation and transform).
            let x = o * f32_at(inp.scale, i) + f32_at(inp.offset, i);
            let (lo, hi) = (f32_at(inp.low, i), f32_at(inp.high, i));
            if x < lo {
                lo
            } else if x > hi {
                hi
            } else {
                x
            }
        })
    }

    fn write_action(
        &self,
        outputs: impl Iterator<Item = f32>,
        activation: Activation,
        action: &mut [f32],
    ) {
        let p = &self.payload;
        for ((a, y), (lo, hi)) in action
            .iter_mut()
            .zip(outputs)
            .zip(f32s(p.action_low).zip(f32s(p.action_high)))
        {
            *a = onto_bounds(y, activation, lo, hi);
        }
    }

    /// The int8 path: quantise the observation, int8 x int8 layers with int32 accumulators
    /// and integer requantisation, and the output layer's accumulators dequantised through
    /// tanh onto the action bounds. Bit-identical on every target.
    pub fn act(
        &self,
        obs: &[f32],
        scratch: &mut Scratch<WIDTH>,
        action: &mut [f32],
    ) -> Result<(), ActError> {
        self.check_io(obs, action)?;
        let inp = &self.payload.input;
        let inv = 1.0 / inp.quant_scale;
        for (q, v) in scratch.x.iter_mut().zip(self.normalized(obs)) {
            *q = i16::from(saturate_round_i8(v * inv + f32::from(inp.zero_point)));
        }
        self.run_layers(usize::from(self.header.obs_dim), scratch, action);
        Ok(())
    }

    /// The layers over the first `inputs` int8 values in `scratch.x` (the quantised
    /// observation, or an image policy's features), the output layer onto the action.
    pub(crate) fn run_layers(
        &self,
        inputs: usize,
        scratch: &mut Scratch<WIDTH>,
        action: &mut [f32],
    ) {
        let Scratch { x, acc } = scratch;
        x.get_mut(inputs..padded(inputs)).unwrap_or(&mut []).fill(0);
        let n_layers = self.header.layers.len();
        for (i, (shape, d)) in self
            .header
            .layers
            .iter()
            .zip(&self.payload.layers)
            .enumerate()
        {
            let n_out = usize::from(shape.outputs);
            let input = x.get(..padded(usize::from(shape.inputs))).unwrap_or(&[]);
            let acc = acc.get_mut(..n_out).unwrap_or(&mut []);
            let (weights, norm) = split_block(shape, d.weights);
            kernel::accumulate(weights, d.bias, input, acc);
            if let Some((gamma, beta)) = norm {
                // The accumulators in real units, normalised, through tanh, at the fixed
                // output scale; the layer's inputs are spent, its outputs go over them.
                let real = || acc.iter().zip(f32s(d.dequant)).map(|(a, s)| *a as f32 * s);
                let (real_x, pad) = x.split_at_mut(n_out.min(WIDTH));
                let (mean, inv_std) = moments(real);
                for (((q, y), g), b) in real_x
                    .iter_mut()
                    .zip(real())
                    .zip(f32s(gamma))
                    .zip(f32s(beta))
                {
                    let h = crate::tanh(g * ((y - mean) * inv_std) + b);
                    *q = i16::from(saturate_round_i8(h / LAYER_NORM_TANH_SCALE));
                }
                pad.get_mut(..padded(n_out) - n_out)
                    .unwrap_or(&mut [])
                    .fill(0);
                continue;
            }
            if i + 1 == n_layers {
                // Dequantise the accumulators straight into the action.
                let p = &self.payload;
                let slots = action
                    .iter_mut()
                    .zip(acc.iter())
                    .zip(f32s(d.dequant))
                    .zip(f32s(p.action_low).zip(f32s(p.action_high)));
                for (((a, acc), scale), (lo, hi)) in slots {
                    *a = onto_bounds(*acc as f32 * scale, shape.activation, lo, hi);
                }
                return;
            }
            let floor = if shape.activation == Activation::Relu {
                d.output_zero_point
            } else {
                i8::MIN
            };
            let rq = Requant {
                shift: d.shift,
                zero_point: d.output_zero_point,
                floor,
            };
            // The layer's inputs are spent: its outputs go over them.
            let (real, pad) = x.split_at_mut(n_out.min(WIDTH));
            kernel::requantize(acc, d.multiplier, rq, real);
            // The next layer's padded inputs: zero, as the first layer's are.
            pad.get_mut(..padded(n_out) - n_out)
                .unwrap_or(&mut [])
                .fill(0);
        }
    }

    /// The f32 reference path: the same network in float (needs a file exported with f32
    /// weights), for FPUs and for measuring the quantisation error.
    pub fn act_f32(
        &self,
        obs: &[f32],
        scratch: &mut ScratchF32<WIDTH>,
        action: &mut [f32],
    ) -> Result<(), ActError> {
        self.check_io(obs, action)?;
        if !self.header.has_f32 {
            return Err(ActError::NoF32Weights);
        }
        let Buffers { a, b } = scratch;
        let (mut x, mut y) = (a, b);
        for (q, v) in x.iter_mut().zip(self.normalized(obs)) {
            *q = v;
        }
        let n_layers = self.header.layers.len();
        for (i, (shape, d)) in self
            .header
            .layers
            .iter()
            .zip(&self.payload.layers)
            .enumerate()
        {
            let (n_in, n_out) = (usize::from(shape.inputs), usize::from(shape.outputs));
            let input = x.get(..n_in).unwrap_or(&[]);
            let rows = d.f32_weights.chunks_exact(4 * n_in).zip(f32s(d.f32_bias));
            let value = |(row, bias): (&[u8], f32)| {
                f32s(row).zip(input).fold(bias, |acc, (w, v)| acc + w * v)
            };
            if i + 1 == n_layers {
                self.write_action(rows.map(value), shape.activation, action);
                return Ok(());
            }
            let y_out = y.get_mut(..n_out).unwrap_or(&mut []);
            for (o, v) in y_out.iter_mut().zip(rows.map(value)) {
                *o = if shape.activation == Activation::Relu {
                    v.max(0.0)
                } else {
                    v
                };
            }
            if let (_, Some((gamma, beta))) = split_block(shape, d.weights) {
                let (mean, inv_std) = moments(|| y_out.iter().copied());
                for ((o, g), b) in y_out.iter_mut().zip(f32s(gamma)).zip(f32s(beta)) {
                    *o = crate::tanh(g * ((*o - mean) * inv_std) + b);
                }
            }
            core::mem::swap(&mut x, &mut y);
        }
        Ok(())
    }
}

/// A layer norm's f32 scales and shifts, as the file holds them.
type LayerNormBytes<'a> = (&'a [u8], &'a [u8]);

/// A layer's block in the weights section split into its packed weights and, on an
/// [`Activation::LayerNormTanh`] layer, its layer norm's scales and shifts (the loader has
/// checked the block's length).
pub(crate) fn split_block<'a>(
    shape: &LayerShape,
    block: &'a [u8],
) -> (&'a [u8], Option<LayerNormBytes<'a>>) {
    // Without the feature the loader refuses such layers, and every layer norm path
    // compiles away.
    if !cfg!(feature = "layer-norm") || shape.activation != Activation::LayerNormTanh {
        return (block, None);
    }
    let n = 4 * usize::from(shape.outputs);
    let at = block.len().saturating_sub(2 * n);
    let (weights, norm) = block.split_at(at);
    let (gamma, beta) = norm.split_at(norm.len().min(n));
    (weights, Some((gamma, beta)))
}

/// The mean of `values` and the inverse of their standard deviation (the biased variance,
/// floored by [`LAYER_NORM_EPS`]), summed in order so that every target gets the same bits.
fn moments<I: Iterator<Item = f32>>(values: impl Fn() -> I) -> (f32, f32) {
    let (sum, n) = values().fold((0.0f32, 0u32), |(s, n), v| (s + v, n + 1));
    let n = n.max(1) as f32;
    let mean = sum / n;
    let var = values().fold(0.0f32, |s, v| s + (v - mean) * (v - mean)) / n;
    (mean, 1.0 / libm::sqrtf(var + LAYER_NORM_EPS))
}

/// The output activation's value `y` mapped onto the action bounds `[lo, hi]`.
fn onto_bounds(y: f32, activation: Activation, lo: f32, hi: f32) -> f32 {
    let y = match activation {
        Activation::Tanh => crate::tanh(y),
        _ => y.clamp(-1.0, 1.0),
    };
    // Only the f32 path can meet a NaN (infinities from extreme observations); the action
    // stays inside its bounds regardless, at their centre.
    let y = if y.is_nan() { 0.0 } else { y };
    lo + (y + 1.0) * 0.5 * (hi - lo)
}
