//! The front of the paper's pixel networks: convolutions, each followed by batch norm (if
//! asked) and ReLU, whose last output, flattened, is the input of the fully connected layers
//! ([`super::Mlp`]).
//!
//! Parameters are one flat vector, layer after layer, each laid out as [`Conv2d`]'s followed
//! by its batch norm's scales and shifts (one per filter); running statistics are one vector
//! too, each layer's means then variances. Batch norm normalises each filter over every
//! image and position of the batch (PyTorch's `BatchNorm2d`). The encoder learns from the
//! gradient at the head's input ([`super::Gradients::input`]); the pixels themselves need none.
//!
//! ```
//! use trainer::nn::encoder::{Encoder, EncoderScratch};
//! use trainer::nn::Norm;
//! use rand::SeedableRng;
//! let encoder = Encoder::paper([64, 64, 9], true).unwrap();
//! assert_eq!(encoder.features(), 7 * 7 * 32);
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
//! let params: Vec<f32> = encoder.init_params(&mut rng);
//! let mut scratch = EncoderScratch::new(&encoder, 2);
//! let x: Vec<f32> = (0..2 * 64 * 64 * 9).map(|i| (i % 7) as f32 / 7.0).collect();
//! let features = encoder.forward(&params, Norm::Batch { running: None }, &x, &mut scratch);
//! assert!(features.len() == 2 * 7 * 7 * 32 && features.iter().all(|f| *f >= 0.0));
//! ```

use super::Norm;
use super::batch_norm::{BnBuffers, batch_norm_relu_forward, norm_stats, relu_batch_norm_backward};
use super::conv::{Conv2d, ConvScratch, ConvShapeError};
use super::gemm::Real;
use super::mlp::join;
use multiversion::multiversion;
use serde::{Deserialize, Serialize};

/// Filters of each of the paper's three convolutional layers (Lillicrap et al. 2015, section 7).
pub const PAPER_FILTERS: usize = 32;
/// Kernel side of the `pixels` encoder, pixels: our choice, as the paper gives none; 3x3 at
/// stride 2 leaves 7x7x32 features of a 64x64 frame, so the 200-unit layer after them (314k
/// weights) fits a microcontroller's flash as int8.
pub const PAPER_KERNEL: usize = 3;
/// Stride of every layer of the paper's encoder.
pub const PAPER_STRIDE: usize = 2;

/// A stack of convolutions, each with batch norm (optional) and ReLU after it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "EncoderLayers", into = "EncoderLayers")]
pub struct Encoder {
    /// The convolutions, input first; each reads the previous one's output.
    pub layers: Vec<Conv2d>,
    /// Whether each convolution is followed by batch norm.
    pub batch_norm: bool,
    /// Where each layer's parameters start in the flat vector.
    offsets: Vec<usize>,
    n_params: usize,
}

/// An encoder as checkpoints store it: the layers, checked to chain when read back.
#[derive(Clone, Serialize, Deserialize)]
struct EncoderLayers {
    layers: Vec<Conv2d>,
    batch_norm: bool,
}

impl From<Encoder> for EncoderLayers {
    fn from(e: Encoder) -> Self {
        EncoderLayers {
            layers: e.layers,
            batch_norm: e.batch_norm,
        }
    }
}

impl TryFrom<EncoderLayers> for Encoder {
    type Error = String;

    fn try_from(stored: EncoderLayers) -> Result<Self, String> {
        let first = stored.layers.first().ok_or("an encoder has layers")?;
        let mut shape = first.input;
        let mut rebuilt = Vec::with_capacity(stored.layers.len());
        for l in &stored.layers {
            if l.input != shape {
                return Err(format!("layer input {:?} is not {shape:?}", l.input));
            }
            let conv =
                Conv2d::new(l.input, l.filters, l.kernel, l.stride).map_err(|e| e.to_string())?;
            shape = conv.output_shape();
            rebuilt.push(conv);
        }
        Ok(Encoder::from_layers(rebuilt, stored.batch_norm))
    }
}

/// Every buffer of an encoder's passes for a fixed batch.
#[derive(Clone, Debug)]
pub struct EncoderScratch<T> {
    batch: usize,
    batch_stats: bool,
    parallel: bool,
    convs: Vec<ConvScratch<T>>,
    norms: Vec<Option<BnBuffers<T>>>,
    /// Each layer's output after its ReLU.
    outputs: Vec<Vec<T>>,
    /// The gradient at each layer's output.
    d_outputs: Vec<Vec<T>>,
}

impl<T: Real> EncoderScratch<T> {
    /// Buffers for `encoder` at `batch` images.
    pub fn new(encoder: &Encoder, batch: usize) -> Self {
        let sized = || {
            encoder
                .layers
                .iter()
                .map(|l| vec![T::zero(); batch * l.output_len()])
                .collect::<Vec<_>>()
        };
        let mut scratch = EncoderScratch {
            batch,
            batch_stats: false,
            parallel: false,
            convs: encoder
                .layers
                .iter()
                .map(|l| ConvScratch::new(l, batch))
                .collect(),
            norms: encoder
                .layers
                .iter()
                .map(|l| {
                    encoder
                        .batch_norm
                        .then(|| BnBuffers::new(batch * l.positions(), l.filters))
                })
                .collect(),
            outputs: sized(),
            d_outputs: sized(),
        };
        // Without batch norm between them, each convolution applies its ReLU itself.
        for c in &mut scratch.convs {
            c.set_relu(!encoder.batch_norm);
        }
        scratch
    }

    /// Runs each pass's two halves (of the images, or of the rows of batch norm) on two threads
    /// of the current rayon pool, with the same bits as one thread.
    pub fn set_parallel(&mut self, parallel: bool) {
        self.parallel = parallel;
        for c in &mut self.convs {
            c.set_parallel(parallel);
        }
    }

    /// The features of the last forward pass.
    pub fn features(&self) -> &[T] {
        self.outputs.last().map_or(&[], |v| &v[..])
    }
}

impl Encoder {
    /// The paper's encoder for `input` (height, width, channels): three layers of
    /// [`PAPER_FILTERS`] filters, [`PAPER_KERNEL`] wide, at stride [`PAPER_STRIDE`].
    pub fn paper(input: [usize; 3], batch_norm: bool) -> Result<Self, ConvShapeError> {
        Self::new(
            input,
            &[PAPER_FILTERS; 3],
            PAPER_KERNEL,
            PAPER_STRIDE,
            batch_norm,
        )
    }

    /// One layer per entry of `filters`, all with the same kernel and stride.
    ///
    /// ```
    /// let e = trainer::nn::encoder::Encoder::new([12, 12, 3], &[4, 8], 3, 2, false).unwrap();
    /// assert_eq!(e.features(), 2 * 2 * 8); // 12 -> 5 -> 2
    /// ```
    pub fn new(
        input: [usize; 3],
        filters: &[usize],
        kernel: usize,
        stride: usize,
        batch_norm: bool,
    ) -> Result<Self, ConvShapeError> {
        let (mut layers, mut shape) = (vec![], input);
        for &f in filters {
            let conv = Conv2d::new(shape, f, kernel, stride)?;
            shape = conv.output_shape();
            layers.push(conv);
        }
        if layers.is_empty() {
            return Err(ConvShapeError::Zero);
        }
        Ok(Self::from_layers(layers, batch_norm))
    }

    fn from_layers(layers: Vec<Conv2d>, batch_norm: bool) -> Self {
        let mut offsets = Vec::with_capacity(layers.len());
        let mut n_params = 0;
        for l in &layers {
            offsets.push(n_params);
            n_params += l.n_params() + if batch_norm { 2 * l.filters } else { 0 };
        }
        Encoder {
            layers,
            batch_norm,
            offsets,
            n_params,
        }
    }

    /// Parameters of every layer.
    pub fn n_params(&self) -> usize {
        self.n_params
    }

    /// Running statistics of every batch norm: two per filter of each layer.
    pub fn n_stats(&self) -> usize {
        if self.batch_norm {
            self.layers.iter().map(|l| 2 * l.filters).sum()
        } else {
            0
        }
    }

    /// Values in one image's features: the last layer's output.
    pub fn features(&self) -> usize {
        self.layers.last().map_or(0, Conv2d::output_len)
    }

    /// Multiply-accumulates of one image's forward pass.
    pub fn macs(&self) -> usize {
        self.layers
            .iter()
            .map(|l| l.positions() * (l.n_params() - l.filters))
            .sum()
    }

    /// Every layer's parameters, [`Conv2d::init_params`] each; batch norms start as the
    /// identity (scale 1, shift 0).
    pub fn init_params<T: Real>(&self, rng: &mut impl rand::Rng) -> Vec<T> {
        let mut params = Vec::with_capacity(self.n_params);
        for l in &self.layers {
            params.extend(l.init_params::<T>(rng));
            if self.batch_norm {
                params.extend((0..l.filters).map(|_| T::one()));
                params.extend((0..l.filters).map(|_| T::zero()));
            }
        }
        params
    }

    /// Running statistics at their start: means 0, variances 1.
    pub fn init_stats<T: Real>(&self) -> Vec<T> {
        let mut stats = Vec::with_capacity(self.n_stats());
        for l in self.layers.iter().filter(|_| self.batch_norm) {
            stats.extend((0..l.filters).map(|_| T::zero()));
            stats.extend((0..l.filters).map(|_| T::one()));
        }
        stats
    }

    /// Ranges of the convolution weights in the parameter vector (where an L2 penalty applies).
    pub fn weight_ranges(&self) -> impl Iterator<Item = std::ops::Range<usize>> + '_ {
        self.layers
            .iter()
            .zip(&self.offsets)
            .map(|(l, &at)| at..at + l.n_params() - l.filters)
    }

    /// Offsets of layer `i`'s batch norm scales and shifts, and of its running statistics.
    fn norm_offsets(&self, i: usize) -> (usize, usize, usize) {
        let l = &self.layers[i];
        let gamma = self.offsets[i] + l.n_params();
        let stats = self.layers[..i].iter().map(|l| 2 * l.filters).sum();
        (gamma, gamma + l.filters, stats)
    }

    /// The features of `scratch`'s batch of images `x`, with batch norm as `norm` says (its
    /// statistics laid out as [`Encoder::init_stats`]).
    pub fn forward<'s, T: Real>(
        &self,
        params: &[T],
        mut norm: Norm<'_, T>,
        x: &[T],
        scratch: &'s mut EncoderScratch<T>,
    ) -> &'s [T] {
        assert_eq!(params.len(), self.n_params);
        scratch.batch_stats = matches!(norm, Norm::Batch { .. });
        for (i, conv) in self.layers.iter().enumerate() {
            let (done, rest) = scratch.outputs.split_at_mut(i);
            let input = done.last().map_or(x, |v| &v[..]);
            let out = &mut rest[0];
            let at = self.offsets[i];
            conv.forward(
                &params[at..at + conv.n_params()],
                input,
                &mut scratch.convs[i],
                out,
            );
            let rows = scratch.batch * conv.positions();
            // Without batch norm the convolution applied ReLU as it wrote its output.
            if let Some(bn) = scratch.norms[i].as_mut() {
                let (g, b, s) = self.norm_offsets(i);
                let f = conv.filters;
                batch_norm_relu_forward(
                    out,
                    bn,
                    &params[g..g + f],
                    &params[b..b + f],
                    norm_stats(&mut norm, s, f),
                    rows,
                    scratch.convs[i].column_sums(),
                    scratch.parallel,
                );
            }
        }
        &scratch.outputs[self.layers.len() - 1][..scratch.batch * self.features()]
    }

    /// From the gradient at the features of the last [`Encoder::forward`] with `scratch` (on
    /// the images `x`), writes every parameter's gradient into `d_params` (overwriting).
    pub fn backward<T: Real>(
        &self,
        params: &[T],
        x: &[T],
        scratch: &mut EncoderScratch<T>,
        d_features: &[T],
        d_params: &mut [T],
    ) {
        let last = self.layers.len() - 1;
        let n = scratch.d_outputs[last].len();
        scratch.d_outputs[last].copy_from_slice(&d_features[..n]);
        for i in (0..self.layers.len()).rev() {
            let conv = &self.layers[i];
            let (below, rest) = scratch.d_outputs.split_at_mut(i);
            let d = &mut rest[0];
            match scratch.norms[i].as_mut() {
                Some(bn) => {
                    let (g, b, _) = self.norm_offsets(i);
                    let f = conv.filters;
                    let (d_gamma, d_beta) = d_params[g..b + f].split_at_mut(f);
                    relu_batch_norm_backward(
                        d,
                        &scratch.outputs[i],
                        bn,
                        &params[g..g + f],
                        d_gamma,
                        d_beta,
                        scratch.batch * conv.positions(),
                        scratch.batch_stats,
                        scratch.parallel,
                    );
                }
                None => {
                    let rows = scratch.batch * conv.positions();
                    let half = rows.div_ceil(2) * conv.filters;
                    let (d0, d1) = d[..rows * conv.filters].split_at_mut(half);
                    let (y0, y1) = scratch.outputs[i][..rows * conv.filters].split_at(half);
                    join(scratch.parallel, || relu_mask(d0, y0), || relu_mask(d1, y1));
                }
            }
            let at = self.offsets[i]..self.offsets[i] + conv.n_params();
            let input = if i == 0 {
                x
            } else {
                &scratch.outputs[i - 1][..]
            };
            conv.backward(
                &params[at.clone()],
                input,
                &mut scratch.convs[i],
                d,
                Some(&mut d_params[at]),
                below.last_mut().map(|v| &mut v[..]),
            );
        }
    }
}

/// ReLU's gradient: zero where the layer's output `y` is (a select, so that it vectorises).
#[multiversion(targets("x86_64+avx512f+avx512vl+fma", "x86_64+avx2+fma"))]
fn relu_mask<T: Real>(d: &mut [T], y: &[T]) {
    for (g, y) in d.iter_mut().zip(y) {
        *g = if *y > T::zero() { *g } else { T::zero() };
    }
}
