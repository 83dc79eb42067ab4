//! The front of the paper's pixel networks: convolutions, each followed by ReLU, whose last
//! output, flattened, is the input of the fully connected layers ([`super::Mlp`]).
//!
//! Parameters are one flat vector, layer after layer, each laid out as [`Conv2d`]'s. The
//! encoder learns from the gradient at the head's input ([`super::Gradients::input`]); the
//! pixels themselves need none.
//!
//! ```
//! use trainer::nn::encoder::{Encoder, EncoderScratch};
//! use rand::SeedableRng;
//! let encoder = Encoder::paper([64, 64, 9]).unwrap();
//! assert_eq!(encoder.features(), 7 * 7 * 32);
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
//! let params: Vec<f32> = encoder.init_params(&mut rng);
//! let mut scratch = EncoderScratch::new(&encoder, 2);
//! let features = encoder.forward(&params, &vec![0.5; 2 * 64 * 64 * 9], &mut scratch);
//! assert!(features.len() == 2 * 7 * 7 * 32 && features.iter().all(|f| *f >= 0.0));
//! ```

use super::conv::{Conv2d, ConvScratch, ConvShapeError};
use super::gemm::Real;

/// Filters of each of the paper's three convolutional layers (Lillicrap et al. 2015, section 7).
pub const PAPER_FILTERS: usize = 32;
/// Kernel side of the `pixels` encoder, pixels: our choice, as the paper gives none; 3x3 at
/// stride 2 leaves 7x7x32 features of a 64x64 frame, so the 200-unit layer after them (314k
/// weights) fits a microcontroller's flash as int8.
pub const PAPER_KERNEL: usize = 3;
/// Stride of every layer of the paper's encoder.
pub const PAPER_STRIDE: usize = 2;

/// A stack of convolutions with ReLU after each.
#[derive(Clone, Debug, PartialEq)]
pub struct Encoder {
    /// The convolutions, input first; each reads the previous one's output.
    pub layers: Vec<Conv2d>,
    /// Where each layer's parameters start in the flat vector.
    offsets: Vec<usize>,
    n_params: usize,
}

/// Every buffer of an encoder's passes for a fixed batch.
pub struct EncoderScratch<T> {
    batch: usize,
    convs: Vec<ConvScratch<T>>,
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
        EncoderScratch {
            batch,
            convs: encoder
                .layers
                .iter()
                .map(|l| ConvScratch::new(l, batch))
                .collect(),
            outputs: sized(),
            d_outputs: sized(),
        }
    }
}

impl Encoder {
    /// The paper's encoder for `input` (height, width, channels): three layers of
    /// [`PAPER_FILTERS`] filters, [`PAPER_KERNEL`] wide, at stride [`PAPER_STRIDE`].
    pub fn paper(input: [usize; 3]) -> Result<Self, ConvShapeError> {
        Self::new(input, &[PAPER_FILTERS; 3], PAPER_KERNEL, PAPER_STRIDE)
    }

    /// One layer per entry of `filters`, all with the same kernel and stride.
    ///
    /// ```
    /// let e = trainer::nn::encoder::Encoder::new([12, 12, 3], &[4, 8], 3, 2).unwrap();
    /// assert_eq!(e.features(), 2 * 2 * 8); // 12 -> 5 -> 2
    /// ```
    pub fn new(
        input: [usize; 3],
        filters: &[usize],
        kernel: usize,
        stride: usize,
    ) -> Result<Self, ConvShapeError> {
        let (mut layers, mut offsets, mut shape, mut n_params) = (vec![], vec![], input, 0);
        for &f in filters {
            let conv = Conv2d::new(shape, f, kernel, stride)?;
            offsets.push(n_params);
            n_params += conv.n_params();
            shape = conv.output_shape();
            layers.push(conv);
        }
        if layers.is_empty() {
            return Err(ConvShapeError::Zero);
        }
        Ok(Encoder {
            layers,
            offsets,
            n_params,
        })
    }

    /// Parameters of every layer.
    pub fn n_params(&self) -> usize {
        self.n_params
    }

    /// Values in one image's features: the last layer's output.
    pub fn features(&self) -> usize {
        self.layers.last().map_or(0, Conv2d::output_len)
    }

    /// Every layer's parameters, [`Conv2d::init_params`] each.
    pub fn init_params<T: Real>(&self, rng: &mut impl rand::Rng) -> Vec<T> {
        self.layers
            .iter()
            .flat_map(|l| l.init_params(rng))
            .collect()
    }

    fn params_of<'a, T>(&self, params: &'a [T], i: usize) -> &'a [T] {
        &params[self.offsets[i]..self.offsets[i] + self.layers[i].n_params()]
    }

    /// The features of `scratch`'s batch of images `x`.
    pub fn forward<'s, T: Real>(
        &self,
        params: &[T],
        x: &[T],
        scratch: &'s mut EncoderScratch<T>,
    ) -> &'s [T] {
        for (i, conv) in self.layers.iter().enumerate() {
            let (done, rest) = scratch.outputs.split_at_mut(i);
            let input = done.last().map_or(x, |v| &v[..]);
            let out = &mut rest[0];
            conv.forward(self.params_of(params, i), input, &mut scratch.convs[i], out);
            out.iter_mut().for_each(|v| *v = v.max(T::zero()));
        }
        &scratch.outputs[self.layers.len() - 1][..scratch.batch * self.features()]
    }

    /// From the gradient at the features of the last [`Encoder::forward`] with `scratch`,
    /// writes every parameter's gradient into `d_params` (overwriting).
    pub fn backward<T: Real>(
        &self,
        params: &[T],
        scratch: &mut EncoderScratch<T>,
        d_features: &[T],
        d_params: &mut [T],
    ) {
        let last = self.layers.len() - 1;
        let n = scratch.d_outputs[last].len();
        scratch.d_outputs[last].copy_from_slice(&d_features[..n]);
        for i in (0..self.layers.len()).rev() {
            let (below, rest) = scratch.d_outputs.split_at_mut(i);
            let d = &mut rest[0];
            for (g, y) in d.iter_mut().zip(&scratch.outputs[i]) {
                if *y <= T::zero() {
                    *g = T::zero();
                }
            }
            let at = self.offsets[i]..self.offsets[i] + self.layers[i].n_params();
            self.layers[i].backward(
                self.params_of(params, i),
                &mut scratch.convs[i],
                d,
                &mut d_params[at],
                below.last_mut().map(|v| &mut v[..]),
            );
        }
    }
}
