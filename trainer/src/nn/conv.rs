//! 2-D convolutions with explicit forward and backward passes, as one GEMM each over an
//! im2col matrix: the encoder of the paper's pixel networks.
//!
//! Images are channels-last (`batch x height x width x channels`, row-major), so that a
//! patch row (one kernel row across all channels) is one contiguous copy, and the layer's
//! output (`batch * out_h * out_w` rows of `filters`) is the next layer's input as it stands.
//! Valid padding: an output pixel exists only where the whole kernel fits.
//!
//! ```
//! use trainer::nn::conv::{Conv2d, ConvScratch};
//! // A 5x5 RGB image, 2 filters of 3x3 at stride 2: a 2x2 output.
//! let conv = Conv2d::new([5, 5, 3], 2, 3, 2).unwrap();
//! assert_eq!(conv.output_shape(), [2, 2, 2]);
//! let params = vec![0.5f32; conv.n_params()];
//! let mut scratch = ConvScratch::new(&conv, 1);
//! let mut y = vec![0.0f32; conv.output_len()];
//! conv.forward(&params, &[1.0; 75], &mut scratch, &mut y);
//! assert_eq!(y[0], 0.5 * 27.0 + 0.5); // 27 weights of 0.5 over ones, plus the bias
//! ```

use super::gemm::{Op, Real, matmul};

/// A convolution whose shape does not work: a zero size, or a kernel larger than the image.
///
/// ```
/// let err = trainer::nn::conv::Conv2d::new([2, 2, 1], 4, 3, 1).unwrap_err();
/// assert!(err.to_string().contains("kernel 3 does not fit"));
/// ```
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ConvShapeError {
    /// A dimension, the kernel, the stride or the filter count is zero.
    #[error("every size of a convolution must be at least 1")]
    Zero,
    /// The kernel is larger than the image it slides over.
    #[error("kernel {kernel} does not fit a {height}x{width} image")]
    TooLarge {
        /// Kernel side.
        kernel: usize,
        /// Image height.
        height: usize,
        /// Image width.
        width: usize,
    },
}

/// A convolution layer's shape and the layout of its parameters: weights as a
/// `(kernel * kernel * channels) x filters` row-major matrix, rows in (kernel row, kernel
/// column, channel) order, then one bias per filter.
///
/// ```
/// let conv = trainer::nn::conv::Conv2d::new([64, 64, 9], 32, 3, 2).unwrap();
/// assert_eq!(conv.output_shape(), [31, 31, 32]);
/// assert_eq!(conv.n_params(), 3 * 3 * 9 * 32 + 32);
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Conv2d {
    /// Input height, width and channels.
    pub input: [usize; 3],
    /// Number of filters: the output's channels.
    pub filters: usize,
    /// Kernel side, pixels.
    pub kernel: usize,
    /// Step between kernel positions, pixels.
    pub stride: usize,
}

/// The im2col matrix of a forward pass (kept for the backward pass) and the backward pass's
/// patch gradients, sized once for a batch.
#[derive(Clone, Debug)]
pub struct ConvScratch<T> {
    batch: usize,
    cols: Vec<T>,
    d_cols: Vec<T>,
}

impl<T: Real> ConvScratch<T> {
    /// Buffers for `conv` at `batch` images.
    pub fn new(conv: &Conv2d, batch: usize) -> Self {
        let n = batch * conv.positions() * conv.patch_len();
        ConvScratch {
            batch,
            cols: vec![T::zero(); n],
            d_cols: vec![T::zero(); n],
        }
    }
}

impl Conv2d {
    /// Checks the shape.
    pub fn new(
        input: [usize; 3],
        filters: usize,
        kernel: usize,
        stride: usize,
    ) -> Result<Self, ConvShapeError> {
        let [height, width, channels] = input;
        if [height, width, channels, filters, kernel, stride].contains(&0) {
            return Err(ConvShapeError::Zero);
        }
        if kernel > height || kernel > width {
            return Err(ConvShapeError::TooLarge {
                kernel,
                height,
                width,
            });
        }
        Ok(Conv2d {
            input,
            filters,
            kernel,
            stride,
        })
    }

    /// Output height, width and channels.
    pub fn output_shape(&self) -> [usize; 3] {
        let [h, w, _] = self.input;
        [
            (h - self.kernel) / self.stride + 1,
            (w - self.kernel) / self.stride + 1,
            self.filters,
        ]
    }

    /// Values in one input image.
    pub fn input_len(&self) -> usize {
        self.input.iter().product()
    }

    /// Values in one output image.
    pub fn output_len(&self) -> usize {
        self.output_shape().iter().product()
    }

    /// Weights and biases.
    pub fn n_params(&self) -> usize {
        self.patch_len() * self.filters + self.filters
    }

    /// Output pixels per image.
    pub fn positions(&self) -> usize {
        let [oh, ow, _] = self.output_shape();
        oh * ow
    }

    /// Inputs one output pixel reads: a row of the weight matrix.
    pub fn patch_len(&self) -> usize {
        self.kernel * self.kernel * self.input[2]
    }

    /// Where each kernel row of each output pixel reads one image: `(output pixel, offset in
    /// its patch, offset in the image)`, each a run of `kernel * channels` values. The one
    /// statement of the layout that `im2col` and its transpose share.
    fn runs(&self) -> impl Iterator<Item = (usize, usize, usize)> + use<> {
        let [_, w, c] = self.input;
        let [oh, ow, _] = self.output_shape();
        let (k, s) = (self.kernel, self.stride);
        (0..oh * ow).flat_map(move |p| {
            let (oy, ox) = (p / ow, p % ow);
            (0..k).map(move |ky| (p, ky * k * c, ((oy * s + ky) * w + ox * s) * c))
        })
    }

    /// Fills `cols` with one row per output pixel: the patch it reads.
    fn im2col<T: Real>(&self, x: &[T], batch: usize, cols: &mut [T]) {
        let (image, patch, run) = (
            self.input_len(),
            self.patch_len(),
            self.kernel * self.input[2],
        );
        for b in 0..batch {
            let (x, cols) = (&x[b * image..], &mut cols[b * self.positions() * patch..]);
            for (p, col, at) in self.runs() {
                cols[p * patch + col..][..run].copy_from_slice(&x[at..at + run]);
            }
        }
    }

    /// Adds each row of `d_cols` back where `im2col` took its patch from, into a zeroed `dx`.
    fn col2im<T: Real>(&self, d_cols: &[T], batch: usize, dx: &mut [T]) {
        let (image, patch, run) = (
            self.input_len(),
            self.patch_len(),
            self.kernel * self.input[2],
        );
        dx[..batch * image].fill(T::zero());
        for b in 0..batch {
            let (d_cols, dx) = (
                &d_cols[b * self.positions() * patch..],
                &mut dx[b * image..],
            );
            for (p, col, at) in self.runs() {
                let from = &d_cols[p * patch + col..][..run];
                for (d, &g) in dx[at..at + run].iter_mut().zip(from) {
                    *d += g;
                }
            }
        }
    }

    /// `y = conv(x) + bias` for `scratch`'s batch; `x` holds that many input images and `y`
    /// that many output images. Keeps the patches in `scratch` for [`Conv2d::backward`].
    pub fn forward<T: Real>(
        &self,
        params: &[T],
        x: &[T],
        scratch: &mut ConvScratch<T>,
        y: &mut [T],
    ) {
        let batch = scratch.batch;
        let (rows, patch) = (batch * self.positions(), self.patch_len());
        assert!(x.len() >= batch * self.input_len() && y.len() >= rows * self.filters);
        self.im2col(x, batch, &mut scratch.cols);
        let (weights, bias) = params.split_at(patch * self.filters);
        for out in y[..rows * self.filters].chunks_exact_mut(self.filters) {
            out.copy_from_slice(&bias[..self.filters]);
        }
        matmul(
            y,
            T::one(),
            Op::N(&scratch.cols),
            Op::N(weights),
            (rows, patch, self.filters),
        );
    }

    /// From `dy` (the loss's gradient at the output of the last [`Conv2d::forward`] with this
    /// scratch), writes the parameters' gradient into `d_params` (overwriting) and, if given,
    /// the input's into `dx` (overwriting).
    pub fn backward<T: Real>(
        &self,
        params: &[T],
        scratch: &mut ConvScratch<T>,
        dy: &[T],
        d_params: &mut [T],
        dx: Option<&mut [T]>,
    ) {
        let batch = scratch.batch;
        let (rows, patch, f) = (batch * self.positions(), self.patch_len(), self.filters);
        let dy = &dy[..rows * f];
        let (d_weights, d_bias) = d_params[..self.n_params()].split_at_mut(patch * f);
        // dW = cols^T dy, db = the column sums of dy.
        matmul(
            d_weights,
            T::zero(),
            Op::T(&scratch.cols),
            Op::N(dy),
            (patch, rows, f),
        );
        d_bias.fill(T::zero());
        for row in dy.chunks_exact(f) {
            for (d, &g) in d_bias.iter_mut().zip(row) {
                *d += g;
            }
        }
        let Some(dx) = dx else { return };
        // d cols = dy W^T, then each patch's gradient added back where the patch came from.
        let weights = &params[..patch * f];
        matmul(
            &mut scratch.d_cols,
            T::zero(),
            Op::N(dy),
            Op::T(weights),
            (rows, f, patch),
        );
        self.col2im(&scratch.d_cols, batch, dx);
    }

    /// Uniform weights and biases in `+-1/sqrt(fan_in)` (PyTorch's default for `Conv2d`,
    /// as the paper's networks other than the final layers).
    pub fn init_params<T: Real>(&self, rng: &mut impl rand::Rng) -> Vec<T> {
        let r = 1.0 / (self.patch_len() as f64).sqrt();
        (0..self.n_params())
            .map(|_| T::of(rng.random_range(-r..r)))
            .collect()
    }
}
