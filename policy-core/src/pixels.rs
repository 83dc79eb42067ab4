//! Policies that see a camera: convolutions over the frames' bytes in front of the layers,
//! int8 throughout, with every buffer's size a const generic.
//!
//! The image is `height x width x channels` bytes, channels last (the trainer stacks its last
//! three RGB frames into nine channels). Its int8 value is the byte minus 128 exactly
//! ([`IMAGE_INPUT_SCALE`](crate::format::IMAGE_INPUT_SCALE)), so nothing is lost quantising
//! it, and it is read in place: the caller's frame buffer is not copied. Each convolution
//! gathers one output pixel's patch (a kernel row is `kernel * channels` contiguous bytes)
//! into an int16 row and runs the layers' kernel ([`crate::kernel::accumulate`]) over it, one
//! row of weights per filter; its outputs are requantised as a hidden layer's, ReLU included.
//! The feature maps between convolutions alternate between the front and the back of
//! [`PixelScratch`]'s `maps`; the last convolution writes its features straight into the
//! dense layers' activations.
//!
//! ```
//! use policy_core::{LoadError, PixelPolicy, PixelScratch, Policy};
//! # let bytes = policy_core::testing::tiny_pixel_policy_bytes();
//! // A 12x12x3 camera, two convolutions, then two layers onto one action.
//! let policy = PixelPolicy::<4, 64, 512, 64>::load(&bytes).unwrap();
//! let mut scratch = PixelScratch::new();
//! let image = [128u8; 12 * 12 * 3];
//! let mut action = [0.0f32; 1];
//! policy.act(&image, &mut scratch, &mut action).unwrap();
//! assert!((-2.0..=2.0).contains(&action[0]));
//! // It is not a policy on states, and a build without room for its maps refuses it.
//! assert_eq!(Policy::<4, 64>::load(&bytes).unwrap_err(), LoadError::Images);
//! let err = PixelPolicy::<4, 64, 64, 64>::load(&bytes).unwrap_err();
//! assert!(matches!(err, LoadError::ScratchTooSmall { buffer: "maps", .. }));
//! ```

use crate::format::{ConvData, ConvShape, Header, MAX_FILE_CONVS, Payload};
use crate::kernel::{self, Requant};
use crate::layout::{self, padded};
use crate::{ActError, LoadError, Policy, Scratch};

/// The working memory of an image policy: the dense layers' [`Scratch`], one patch of
/// `PATCH` int16 values and `MAPS` bytes of int8 feature maps, word-aligned. `PATCH` is a
/// multiple of four; another is refused when compiling.
///
/// ```
/// // The `pixels` preset's encoder (64x64x9, three 3x3 stride-2 layers of 32 filters):
/// // maps of 31x31x32 and 15x15x32, patches of 3x3x32, 7x7x32 features.
/// type Preset = policy_core::PixelScratch<1568, { 31 * 31 * 32 + 15 * 15 * 32 }, 288>;
/// assert_eq!(core::mem::size_of::<Preset>(), 6 * 1568 + 2 * 288 + 37_952);
/// ```
#[repr(C, align(4))]
pub struct PixelScratch<const WIDTH: usize, const MAPS: usize, const PATCH: usize> {
    dense: Scratch<WIDTH>,
    patch: [i16; PATCH],
    maps: [i8; MAPS],
}

impl<const WIDTH: usize, const MAPS: usize, const PATCH: usize> PixelScratch<WIDTH, MAPS, PATCH> {
    /// Zeroed buffers.
    pub const fn new() -> Self {
        const {
            assert!(
                PATCH.is_multiple_of(layout::GROUP),
                "PATCH must be a multiple of four"
            )
        };
        PixelScratch {
            dense: Scratch::new(),
            patch: [0; PATCH],
            maps: [0; MAPS],
        }
    }
}

impl<const WIDTH: usize, const MAPS: usize, const PATCH: usize> Default
    for PixelScratch<WIDTH, MAPS, PATCH>
{
    fn default() -> Self {
        Self::new()
    }
}

/// How much of each [`PixelScratch`] buffer an image policy needs: the const generics of the
/// smallest build that loads it.
///
/// ```
/// use policy_core::pixels::ScratchNeeds;
/// # let bytes = policy_core::testing::tiny_pixel_policy_bytes();
/// let policy = policy_core::PixelPolicy::<4, 64, 512, 64>::load(&bytes).unwrap();
/// let needs = ScratchNeeds::of(policy.header());
/// assert_eq!((needs.maps(), needs.patch, needs.width), (5 * 5 * 4, 36, 32));
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ScratchNeeds {
    /// Bytes at the front of `maps`: the largest output of the 1st, 3rd... convolution
    /// before the last.
    pub front: usize,
    /// Bytes at the back: the largest of the 2nd, 4th...
    pub back: usize,
    /// A patch, padded to the kernel's groups of four.
    pub patch: usize,
    /// The dense scratch's width: the features, the widest filter bank and layer.
    pub width: usize,
}

impl ScratchNeeds {
    /// The needs of the architecture in `header`.
    pub fn of(header: &Header) -> Self {
        let mut needs = ScratchNeeds {
            front: 0,
            back: 0,
            patch: 0,
            width: 0,
        };
        let maps = header.convs.len().saturating_sub(1);
        for (i, c) in header.convs.iter().enumerate() {
            if i < maps {
                let side = if i % 2 == 0 {
                    &mut needs.front
                } else {
                    &mut needs.back
                };
                *side = (*side).max(c.output_len());
            }
            needs.patch = needs.patch.max(padded(c.patch_len()));
            needs.width = needs.width.max(usize::from(c.filters));
        }
        let features = header.convs.last().map_or(0, ConvShape::output_len);
        let layers = header.layers.iter().map(|l| l.outputs.max(l.inputs));
        needs.width = layers.fold(needs.width.max(features), |w, l| w.max(usize::from(l)));
        needs
    }

    /// Bytes of `maps`: front and back.
    pub fn maps(&self) -> usize {
        self.front.saturating_add(self.back)
    }
}

/// A validated image policy, borrowing the file's bytes: capacities `LAYERS` and `WIDTH` as
/// [`Policy`]'s, and the [`PixelScratch`] it runs in, `MAPS` and `PATCH`.
#[derive(Clone, Debug)]
pub struct PixelPolicy<
    'a,
    const LAYERS: usize,
    const WIDTH: usize,
    const MAPS: usize,
    const PATCH: usize,
> {
    policy: Policy<'a, LAYERS, WIDTH>,
    /// The convolutions' data, their weights in place.
    convs: heapless::Vec<ConvData<'a>, MAX_FILE_CONVS>,
    /// Where the back of `maps` starts.
    split: usize,
}

impl<'a, const LAYERS: usize, const WIDTH: usize, const MAPS: usize, const PATCH: usize>
    PixelPolicy<'a, LAYERS, WIDTH, MAPS, PATCH>
{
    /// [`Policy::load`]'s checks, the convolutions' too, and that this build's scratch holds
    /// them. A file without convolutions is refused ([`LoadError::NoImages`]).
    #[inline(never)]
    pub fn load(bytes: &'a [u8]) -> Result<Self, LoadError> {
        const {
            assert!(
                PATCH.is_multiple_of(layout::GROUP),
                "PATCH must be a multiple of four"
            )
        };
        let policy = Policy::parse(bytes, true)?;
        let h = policy.header();
        let (encoded, mut weights) = policy.conv_bytes();
        let (mut convs, rest): (heapless::Vec<ConvData<'a>, MAX_FILE_CONVS>, &[u8]) =
            postcard::take_from_bytes(encoded).map_err(|_| LoadError::Malformed)?;
        if !rest.is_empty() || convs.len() != h.convs.len() {
            return Err(LoadError::Inconsistent("convolution count"));
        }
        for (d, c) in convs.iter_mut().zip(&h.convs) {
            let (inputs, filters) = (c.patch_len(), usize::from(c.filters));
            let len = layout::weights_len(inputs, filters);
            (d.weights, weights) = weights.split_at_checked(len).ok_or(LoadError::Truncated)?;
            Policy::<'a, LAYERS, WIDTH>::check_layer(inputs, filters, &d.as_layer(), false, false)?;
        }
        let needs = ScratchNeeds::of(h);
        for (buffer, needs, capacity) in
            [("patch", needs.patch, PATCH), ("maps", needs.maps(), MAPS)]
        {
            if needs > capacity {
                return Err(LoadError::ScratchTooSmall {
                    buffer,
                    needs,
                    capacity,
                });
            }
        }
        Ok(PixelPolicy {
            policy,
            convs,
            split: needs.front,
        })
    }

    /// The convolutions' data, input first.
    pub fn convs(&self) -> &[ConvData<'a>] {
        &self.convs
    }

    /// The header: the convolutions, the layers, the environment.
    pub fn header(&self) -> &Header {
        self.policy.header()
    }

    /// The payload, as the file holds it.
    pub fn payload(&self) -> &Payload<'a> {
        self.policy.payload()
    }

    /// The environment the policy was trained on.
    pub fn env(&self) -> &str {
        self.policy.env()
    }

    /// Multiply-accumulates of one inference, convolutions included.
    pub fn macs(&self) -> usize {
        self.policy.macs()
    }

    /// The int8 path on one image (`height * width * channels` bytes, channels last, as the
    /// header's first convolution reads it): the convolutions, the layers, the output onto
    /// the action bounds. Bit-identical on every target; fails only on a wrong length.
    pub fn act(
        &self,
        image: &[u8],
        scratch: &mut PixelScratch<WIDTH, MAPS, PATCH>,
        action: &mut [f32],
    ) -> Result<(), ActError> {
        self.policy.check_lengths(image.len(), action.len())?;
        let h = self.header();
        let PixelScratch { dense, patch, maps } = scratch;
        let (front, back) = maps.split_at_mut(self.split.min(MAPS));
        let last = h.convs.len().saturating_sub(1);
        for (i, (c, d)) in h.convs.iter().zip(&self.convs).enumerate() {
            // Conv i reads conv i - 1's map (front if i - 1 is even) and writes its own
            // (front if i is even), or the features if it is the last.
            let (read, write) = if i % 2 == 0 {
                (&*back, Some(&mut *front))
            } else {
                (&*front, Some(&mut *back))
            };
            let out = if i == last { None } else { write };
            if i == 0 {
                convolve(c, d, image, 128, patch, dense, out);
            } else {
                convolve(c, d, read, 0, patch, dense, out);
            }
        }
        let features = h.convs.last().map_or(0, ConvShape::output_len);
        self.policy.run_layers(features, dense, action);
        Ok(())
    }
}

/// One convolution over `src` (its values minus `offset` are the int8 inputs), its outputs
/// into `out`, or into the dense activations if `None`.
fn convolve<T: Copy + Into<i16>, const WIDTH: usize>(
    c: &ConvShape,
    d: &ConvData<'_>,
    src: &[T],
    offset: i16,
    patch: &mut [i16],
    dense: &mut Scratch<WIDTH>,
    mut out: Option<&mut [i8]>,
) {
    let [oh, ow, filters] = c.output();
    let (width, channels) = (usize::from(c.width), usize::from(c.channels));
    let (kernel, stride) = (usize::from(c.kernel), usize::from(c.stride));
    let row = kernel * channels;
    let len = c.patch_len();
    let patch = patch.get_mut(..padded(len)).unwrap_or(&mut []);
    if let Some(tail) = patch.get_mut(len..) {
        tail.fill(0);
    }
    // ReLU: the floor is the output's zero point.
    let rq = Requant {
        shift: d.shift,
        zero_point: d.output_zero_point,
        floor: d.output_zero_point,
    };
    let Scratch { x, acc } = dense;
    let acc = acc.get_mut(..filters).unwrap_or(&mut []);
    for oy in 0..oh {
        for ox in 0..ow {
            for (r, dst) in patch.chunks_exact_mut(row).take(kernel).enumerate() {
                let start = ((oy * stride + r) * width + ox * stride) * channels;
                let line = src.get(start..start + row).unwrap_or(&[]);
                for (p, v) in dst.iter_mut().zip(line) {
                    *p = (*v).into() - offset;
                }
            }
            kernel::accumulate(d.weights, d.bias, patch, acc);
            let at = (oy * ow + ox) * filters;
            match out.as_deref_mut() {
                Some(map) => {
                    let staged = x.get_mut(..filters).unwrap_or(&mut []);
                    kernel::requantize(acc, d.multiplier, rq, staged);
                    let dst = map.get_mut(at..at + filters).unwrap_or(&mut []);
                    for (m, s) in dst.iter_mut().zip(staged.iter()) {
                        *m = *s as i8;
                    }
                }
                None => {
                    let dst = x.get_mut(at..at + filters).unwrap_or(&mut []);
                    kernel::requantize(acc, d.multiplier, rq, dst);
                }
            }
        }
    }
}
