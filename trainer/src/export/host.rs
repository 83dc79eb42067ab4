//! Policy files as the host runs them: a policy on states or on images, behind one type, at
//! capacities that hold every policy the trainer exports.

use policy_core::format::Header;
use policy_core::layout::padded;
use policy_core::pixels::ScratchNeeds;
use policy_core::{ActError, LoadError, PixelPolicy, PixelScratch, Policy, Scratch, ScratchF32};

/// Layer capacity the host uses to load exported policies.
pub const HOST_LAYERS: usize = 8;
/// Width capacity the host uses to load exported policies (the `pixels` preset's 7x7x32
/// features are the widest layer input the trainer makes).
pub const HOST_WIDTH: usize = 2048;
/// Bytes of feature maps the host holds for an image policy (the `pixels` preset needs
/// 37,952).
pub const HOST_MAPS: usize = 1 << 17;
/// Patch capacity the host holds for an image policy (the preset's largest is 3x3x32).
pub const HOST_PATCH: usize = 1024;

/// The smallest firmware build that runs a policy of architecture `h`, as Rust types: the
/// policy's capacities and its scratch.
///
/// ```
/// let bytes = policy_core::testing::tiny_pixel_policy_bytes();
/// let policy = trainer::export::HostPolicy::load(&bytes).unwrap();
/// assert_eq!(
///     trainer::export::host::scratch_type(policy.header()),
///     "PixelPolicy<2, 32, 100, 36> with PixelScratch<32, 100, 36>"
/// );
/// ```
pub fn scratch_type(h: &Header) -> String {
    let layers = h.layers.len();
    if h.convs.is_empty() {
        let widths = [h.obs_dim, h.act_dim].into_iter();
        let width = widths
            .chain(h.layers.iter().map(|l| l.outputs))
            .map(|w| padded(usize::from(w)))
            .max()
            .unwrap_or(0);
        return format!("Policy<{layers}, {width}> with Scratch<{width}>");
    }
    let n = ScratchNeeds::of(h);
    let (w, m, p) = (padded(n.width), n.maps(), n.patch);
    format!("PixelPolicy<{layers}, {w}, {m}, {p}> with PixelScratch<{w}, {m}, {p}>")
}

/// A policy file loaded on the host.
///
/// ```
/// use trainer::export::{HostPolicy, HostScratch};
/// let bytes = policy_core::testing::tiny_pixel_policy_bytes();
/// let policy = HostPolicy::load(&bytes).unwrap();
/// assert!(policy.sees_images());
/// // The host acts on observations as the trainer makes them: images as values in [0, 1].
/// let mut action = [0.0f32];
/// policy.act(&[0.5; 432], &mut HostScratch::new(), &mut action).unwrap();
/// ```
#[derive(Clone, Debug)]
pub enum HostPolicy<'a> {
    /// A policy on states.
    States(Policy<'a, HOST_LAYERS, HOST_WIDTH>),
    /// A policy on images.
    Pixels(PixelPolicy<'a, HOST_LAYERS, HOST_WIDTH, HOST_MAPS, HOST_PATCH>),
}

/// Every buffer either kind of [`HostPolicy`] runs in (on the heap: the maps are large).
pub struct HostScratch {
    int8: Box<Scratch<HOST_WIDTH>>,
    f32: Box<ScratchF32<HOST_WIDTH>>,
    pixels: Box<PixelScratch<HOST_WIDTH, HOST_MAPS, HOST_PATCH>>,
    image: Vec<u8>,
}

impl Default for HostScratch {
    fn default() -> Self {
        Self::new()
    }
}

impl HostScratch {
    /// Zeroed buffers.
    pub fn new() -> Self {
        HostScratch {
            int8: Box::new(Scratch::new()),
            f32: Box::new(ScratchF32::new()),
            pixels: Box::new(PixelScratch::new()),
            image: Vec::new(),
        }
    }
}

/// The bytes an image observation was made of: the inverse of the trainer's `b / 255`
/// (exact for every byte), values outside `[0, 1]` clamped.
///
/// ```
/// assert_eq!(trainer::export::image_bytes(&[0.0, 1.0 / 255.0, 1.0, 7.0], &mut vec![]), [0, 1, 255, 255]);
/// ```
pub fn image_bytes<'b>(obs: &[f32], out: &'b mut Vec<u8>) -> &'b [u8] {
    out.clear();
    out.extend(
        obs.iter()
            .map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8),
    );
    out
}

impl<'a> HostPolicy<'a> {
    /// Loads either kind.
    pub fn load(bytes: &'a [u8]) -> Result<Self, LoadError> {
        match Policy::load(bytes) {
            Err(LoadError::Images) => PixelPolicy::load(bytes).map(HostPolicy::Pixels),
            loaded => loaded.map(HostPolicy::States),
        }
    }

    /// Whether the policy sees images.
    pub fn sees_images(&self) -> bool {
        matches!(self, HostPolicy::Pixels(_))
    }

    /// The header.
    pub fn header(&self) -> &Header {
        match self {
            HostPolicy::States(p) => p.header(),
            HostPolicy::Pixels(p) => p.header(),
        }
    }

    /// The environment the policy was trained on.
    pub fn env(&self) -> &str {
        &self.header().env
    }

    /// Multiply-accumulates of one inference.
    pub fn macs(&self) -> usize {
        match self {
            HostPolicy::States(p) => p.macs(),
            HostPolicy::Pixels(p) => p.macs(),
        }
    }

    /// The int8 path on a trainer observation (an image's values in `[0, 1]`, turned back
    /// into the bytes a camera gives).
    pub fn act(
        &self,
        obs: &[f32],
        scratch: &mut HostScratch,
        action: &mut [f32],
    ) -> Result<(), ActError> {
        match self {
            HostPolicy::States(p) => p.act(obs, &mut scratch.int8, action),
            HostPolicy::Pixels(p) => {
                let image = image_bytes(obs, &mut scratch.image);
                p.act(image, &mut scratch.pixels, action)
            }
        }
    }

    /// The f32 reference path (policies on states exported with f32 weights).
    pub fn act_f32(
        &self,
        obs: &[f32],
        scratch: &mut HostScratch,
        action: &mut [f32],
    ) -> Result<(), ActError> {
        match self {
            HostPolicy::States(p) => p.act_f32(obs, &mut scratch.f32, action),
            HostPolicy::Pixels(_) => Err(ActError::NoF32Weights),
        }
    }

    /// Golden vectors (`policy_core::golden`'s format) of the policy on `observations`.
    pub fn golden_vectors(
        &self,
        observations: &[Vec<f32>],
    ) -> Result<Vec<u8>, policy_core::golden::GoldenError> {
        use policy_core::golden;
        let h = self.header();
        let (obs, act) = (usize::from(h.obs_dim), usize::from(h.act_dim));
        let mut scratch = HostScratch::new();
        let (mut out, n) = match self {
            HostPolicy::States(p) => {
                let mut out = vec![0u8; golden::encoded_len(observations.len(), obs, act)];
                let obs = observations.iter().map(Vec::as_slice);
                let n = golden::encode(p, obs, &mut scratch.int8, &mut out)?;
                (out, n)
            }
            HostPolicy::Pixels(p) => {
                let len = golden::encoded_images_len(observations.len(), obs, act);
                let mut out = vec![0u8; len];
                let images: Vec<Vec<u8>> = observations
                    .iter()
                    .map(|o| image_bytes(o, &mut vec![]).to_vec())
                    .collect();
                let images = images.iter().map(Vec::as_slice);
                let n = golden::encode_images(p, images, &mut scratch.pixels, &mut out)?;
                (out, n)
            }
        };
        out.truncate(n);
        Ok(out)
    }
}
