//! 2-D convolutions with explicit forward and backward passes, computed in place from the
//! images (implicit GEMM: no patch matrix is ever built): the encoder of the paper's pixel
//! networks.
//!
//! Images are channels-last (`batch x height x width x channels`, row-major), so one kernel
//! row across all channels is one contiguous run of the image, and the layer's output
//! (`batch * out_h * out_w` rows of `filters`) is the next layer's input as it stands.
//! Valid padding: an output pixel exists only where the whole kernel fits.
//!
//! Each pass is a register-blocked kernel over tiles of the output: 6 pixels by a block of up
//! to 32 filters in the forward pass, 6 patch values by the filter block for the weights'
//! gradient, 6 pixels by 32 patch values for the input's. Every sum runs in one fixed order,
//! and the work splits into two fixed halves (images for the forward and input passes, weight
//! rows for the weights' gradient), so one thread and two give the same bits.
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
//! assert_eq!(scratch.column_sums()[0], 4.0 * y[0]); // batch norm's sums, from the same pass
//! ```

use super::gemm::Real;
use super::mlp::join;
use multiversion::multiversion;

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

    /// Blocks of [`PATCH_BLOCK`] values that cover one kernel row's run of the image.
    fn patch_blocks(&self) -> usize {
        (self.kernel * self.input[2]).div_ceil(PATCH_BLOCK)
    }

    /// `y = conv(x) + bias` for `scratch`'s batch; `x` holds that many input images and `y`
    /// that many output images. Keeps the column sums of `y` in `scratch`
    /// ([`ConvScratch::column_sums`]).
    pub fn forward<T: Real>(
        &self,
        params: &[T],
        x: &[T],
        scratch: &mut ConvScratch<T>,
        y: &mut [T],
    ) {
        let (batch, f, patch) = (scratch.batch, self.filters, self.patch_len());
        let (image, out) = (self.input_len(), self.output_len());
        assert!(params.len() >= self.n_params());
        assert!(x.len() >= batch * image && y.len() >= batch * out);
        let (weights, bias) = params.split_at(patch * f);
        let fb = filter_block(f);
        for (kk, row) in weights.chunks_exact(f).enumerate() {
            for (blk, vals) in row.chunks_exact(fb).enumerate() {
                scratch.packed[(blk * patch + kk) * fb..][..fb].copy_from_slice(vals);
            }
        }
        let st = Strides::of(self);
        let half = batch.div_ceil(2);
        let (x0, x1) = x[..batch * image].split_at(half * image);
        let (y0, y1) = y[..batch * out].split_at_mut(half * out);
        let (s0, rest) = scratch.sums.split_at_mut(f);
        let (s1, total) = rest.split_at_mut(f);
        let (packed, corners, bias) = (&scratch.packed[..], &scratch.corners[..], &bias[..f]);
        let relu = scratch.relu;
        join(
            scratch.parallel,
            || forward_images(st, packed, bias, corners, x0, y0, s0, relu),
            || forward_images(st, packed, bias, corners, x1, y1, s1, relu),
        );
        for ((t, a), b) in total.iter_mut().zip(&*s0).zip(&*s1) {
            *t = *a + *b;
        }
    }

    /// From `dy` (the loss's gradient at the output of the last [`Conv2d::forward`] with this
    /// scratch, on the images `x`), writes the parameters' gradient into `d_params` and the
    /// input's into `dx`, each if given (overwriting).
    pub fn backward<T: Real>(
        &self,
        params: &[T],
        x: &[T],
        scratch: &mut ConvScratch<T>,
        dy: &[T],
        d_params: Option<&mut [T]>,
        dx: Option<&mut [T]>,
    ) {
        let (batch, f, patch) = (scratch.batch, self.filters, self.patch_len());
        let (image, out) = (self.input_len(), self.output_len());
        let (x, dy) = (&x[..batch * image], &dy[..batch * out]);
        let st = Strides::of(self);
        let corners = &scratch.corners[..];
        let (mid, half) = (patch / 2, batch.div_ceil(2));
        // Each half of the weights' gradient rows with a half of the images' input gradients:
        // the weights' first half, then the bias and the second half.
        let (mut first, mut second) = (None, None);
        if let Some(d) = d_params {
            let (d_weights, d_bias) = d[..self.n_params()].split_at_mut(patch * f);
            let (dw0, dw1) = d_weights.split_at_mut(mid * f);
            first = Some(dw0);
            second = Some((dw1, d_bias));
        }
        let (mut dx0, mut dx1) = (None, None);
        if let Some(dx) = dx {
            self.pack_transposed(&params[..patch * f], &mut scratch.packed_t);
            let (a, b) = dx[..batch * image].split_at_mut(half * image);
            (dx0, dx1) = (Some(a), Some(b));
        }
        let (dy0, dy1) = dy.split_at(half * out);
        let packed_t = &scratch.packed_t[..];
        join(
            scratch.parallel,
            || {
                if let Some(dw) = first {
                    weight_grad_rows(st, corners, x, dy, 0..mid, dw);
                }
                if let Some(dx) = dx0 {
                    input_grad_images(st, packed_t, corners, dy0, dx);
                }
            },
            || {
                if let Some((dw, d_bias)) = second {
                    weight_grad_rows(st, corners, x, dy, mid..patch, dw);
                    d_bias.fill(T::zero());
                    for row in dy.chunks_exact(f) {
                        for (d, &g) in d_bias.iter_mut().zip(row) {
                            *d += g;
                        }
                    }
                }
                if let Some(dx) = dx1 {
                    input_grad_images(st, packed_t, corners, dy1, dx);
                }
            },
        );
    }

    /// Writes `weights` into `packed_t`'s layout (see [`ConvScratch`]).
    fn pack_transposed<T: Real>(&self, weights: &[T], packed_t: &mut [T]) {
        let (f, run, blocks) = (
            self.filters,
            self.kernel * self.input[2],
            self.patch_blocks(),
        );
        for (i, t) in packed_t.iter_mut().enumerate() {
            let (rest, at) = (i / PATCH_BLOCK, i % PATCH_BLOCK);
            let (rest, c) = (rest / f, rest % f);
            let (ky, jb) = (rest / blocks, rest % blocks);
            let j = jb * PATCH_BLOCK + at;
            *t = if j < run {
                weights[(ky * run + j) * f + c]
            } else {
                T::zero()
            };
        }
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

/// Output pixels (forward pass, input gradient) or patch values (weight gradient) that one
/// tile computes together: 6 x 32 accumulators are 12 of AVX-512's 32 vector registers, with
/// room for two vectors of weights and the broadcast inputs, so each value loaded feeds 6 or
/// 2 multiply-adds. (Tiles of 12 ran at 0.8x: their twelve input pointers outgrow the
/// general registers.) The tails take tiles of 3 and 1. Fixed across machines, since the
/// input gradient's order of sums follows it.
const TILE: usize = 6;

/// The tile for `n` values still to compute: the largest of 6, 3 and 1 that fits.
fn tile_for(n: usize) -> usize {
    [TILE, 3].into_iter().find(|&t| t <= n).unwrap_or(1)
}

/// Patch values the input gradient's tiles compute together: two AVX-512 vectors of f32.
const PATCH_BLOCK: usize = 32;

/// A layer's passes: the packed weights, where each output pixel's patch starts, the column
/// sums of the last forward pass (batch norm's means come from them), and whether the two
/// halves of each pass run on two threads of the current rayon pool.
#[derive(Clone, Debug)]
pub struct ConvScratch<T> {
    batch: usize,
    parallel: bool,
    /// Whether the forward pass applies ReLU to its output as it writes it.
    relu: bool,
    /// The offset in one image of each output pixel's patch corner.
    corners: Vec<usize>,
    /// The weights by blocks of filters, `[block][patch value][filter in block]`.
    packed: Vec<T>,
    /// The weights transposed for the input gradient, `[kernel row][block of patch
    /// values][filter][patch value in block]`, zero past each kernel row's end.
    packed_t: Vec<T>,
    /// Each half's column sums of the last forward pass, then their total.
    sums: Vec<T>,
}

impl<T: Real> ConvScratch<T> {
    /// Buffers for `conv` at `batch` images.
    pub fn new(conv: &Conv2d, batch: usize) -> Self {
        let [_, w, c] = conv.input;
        let [oh, ow, _] = conv.output_shape();
        let s = conv.stride;
        ConvScratch {
            batch,
            parallel: false,
            relu: false,
            corners: (0..oh * ow)
                .map(|p| ((p / ow) * s * w + (p % ow) * s) * c)
                .collect(),
            packed: vec![T::zero(); conv.patch_len() * conv.filters],
            packed_t: vec![
                T::zero();
                conv.kernel * conv.patch_blocks() * conv.filters * PATCH_BLOCK
            ],
            sums: vec![T::zero(); 3 * conv.filters],
        }
    }

    /// Runs each pass's two halves on two threads of the current rayon pool (the same bits as
    /// one thread).
    pub fn set_parallel(&mut self, parallel: bool) {
        self.parallel = parallel;
    }

    /// Has the forward pass write `max(0, conv(x) + bias)`: ReLU in the same pass, for a layer
    /// without batch norm between the two.
    pub fn set_relu(&mut self, relu: bool) {
        self.relu = relu;
    }

    /// Per filter, the sum of the last forward pass's outputs over every image and position.
    pub fn column_sums(&self) -> &[T] {
        &self.sums[2 * (self.sums.len() / 3)..]
    }
}

/// The widest filter block a layer's kernels use: the widest of 32, 16, 8, 4, 2 and 1 that
/// divides its filter count.
fn filter_block(filters: usize) -> usize {
    [32, 16, 8, 4, 2]
        .into_iter()
        .find(|b| filters.is_multiple_of(*b))
        .unwrap_or(1)
}

/// Calls `$kernel::<T, FB, _>` with the const filter block `FB` equal to `$fb`.
macro_rules! by_filter_block {
    ($fb:expr, $kernel:ident($($arg:expr),* $(,)?)) => {
        match $fb {
            32 => $kernel::<T, 32>($($arg),*),
            16 => $kernel::<T, 16>($($arg),*),
            8 => $kernel::<T, 8>($($arg),*),
            4 => $kernel::<T, 4>($($arg),*),
            2 => $kernel::<T, 2>($($arg),*),
            _ => $kernel::<T, 1>($($arg),*),
        }
    };
}

/// Calls `$tile::<T, FB, R>` with the const tile size `R` equal to `$n`, one of
/// [`tile_for`]'s.
macro_rules! by_tile {
    ($n:expr, $tile:ident::<$fb:ident>($($arg:expr),* $(,)?)) => {
        match $n {
            TILE => $tile::<T, $fb, TILE>($($arg),*),
            3 => $tile::<T, $fb, 3>($($arg),*),
            _ => $tile::<T, $fb, 1>($($arg),*),
        }
    };
}

/// The sizes every kernel indexes with: values in one kernel row's run (`kernel *
/// channels`), in one image row, in one image; output pixels per image; filters.
#[derive(Clone, Copy)]
struct Strides {
    run: usize,
    row: usize,
    image: usize,
    positions: usize,
    filters: usize,
    kernel: usize,
}

impl Strides {
    fn of(conv: &Conv2d) -> Self {
        let [_, w, c] = conv.input;
        Strides {
            run: conv.kernel * c,
            row: w * c,
            image: conv.input_len(),
            positions: conv.positions(),
            filters: conv.filters,
            kernel: conv.kernel,
        }
    }
}

/// `y = conv(x) + bias` for the images of `x` (then `max(0, y)` if `relu`), and the column
/// sums of `y` into `sums`.
#[multiversion(targets("x86_64+avx512f+avx512vl+fma", "x86_64+avx2+fma"))]
#[allow(clippy::too_many_arguments)]
fn forward_images<T: Real>(
    st: Strides,
    packed: &[T],
    bias: &[T],
    corners: &[usize],
    x: &[T],
    y: &mut [T],
    sums: &mut [T],
    relu: bool,
) {
    by_filter_block!(
        filter_block(st.filters),
        forward_blocks(st, packed, bias, corners, x, y, sums, relu)
    )
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn forward_blocks<T: Real, const FB: usize>(
    st: Strides,
    packed: &[T],
    bias: &[T],
    corners: &[usize],
    x: &[T],
    y: &mut [T],
    sums: &mut [T],
    relu: bool,
) {
    let patch = st.kernel * st.run;
    let total = y.len() / st.filters;
    sums.fill(T::zero());
    for blk in 0..st.filters / FB {
        let w = &packed[blk * patch * FB..][..patch * FB];
        let bias: &[T; FB] = block(&bias[blk * FB..]);
        let mut q = 0;
        while q < total {
            let n = tile_for(total - q);
            let sums: &mut [T; FB] = block_mut(&mut sums[blk * FB..]);
            by_tile!(
                n,
                forward_tile::<FB>(st, w, bias, corners, x, y, q, blk, sums, relu)
            );
            q += n;
        }
    }
}

/// Output pixels `q..q + R` (counted over every image of `x`) for one block of filters.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn forward_tile<T: Real, const FB: usize, const R: usize>(
    st: Strides,
    w: &[T],
    bias: &[T; FB],
    corners: &[usize],
    x: &[T],
    y: &mut [T],
    q: usize,
    blk: usize,
    sums: &mut [T; FB],
    relu: bool,
) {
    let mut acc = [*bias; R];
    let corner: [usize; R] = std::array::from_fn(|r| {
        (q + r) / st.positions * st.image + corners[(q + r) % st.positions]
    });
    // Every read of x below is at corner[r] + ky * row + j with ky < kernel and j < run.
    let span = (st.kernel - 1) * st.row + st.run;
    assert!(corner.iter().all(|&c| c + span <= x.len()));
    for ky in 0..st.kernel {
        let wk = &w[ky * st.run * FB..][..st.run * FB];
        let at: [usize; R] = std::array::from_fn(|r| corner[r] + ky * st.row);
        for (j, wrow) in wk.chunks_exact(FB).enumerate() {
            // Loaded once for the tile's pixels, not once per pixel.
            let wv: [T; FB] = *block(wrow);
            for r in 0..R {
                // SAFETY: j < run (wk holds run rows of FB), so at[r] + j < corner[r] + span,
                // within x by the assert above. Unchecked because the checks kept the
                // accumulators out of registers: 0.7x as fast.
                let a = unsafe { *x.get_unchecked(at[r] + j) };
                for c in 0..FB {
                    acc[r][c] = a.mul_add(wv[c], acc[r][c]);
                }
            }
        }
    }
    if relu {
        for v in acc.iter_mut().flatten() {
            *v = v.max(T::zero());
        }
    }
    for (r, acc) in acc.iter().enumerate() {
        y[(q + r) * st.filters + blk * FB..][..FB].copy_from_slice(acc);
        for c in 0..FB {
            sums[c] += acc[c];
        }
    }
}

/// Rows `rows` of the weights' gradient (`patch x filters`): the sum over every image and
/// position of `x`'s patch values times `dy`, one image at a time so that its `x` and `dy`
/// stay in cache for every tile.
#[multiversion(targets("x86_64+avx512f+avx512vl+fma", "x86_64+avx2+fma"))]
fn weight_grad_rows<T: Real>(
    st: Strides,
    corners: &[usize],
    x: &[T],
    dy: &[T],
    rows: std::ops::Range<usize>,
    dw: &mut [T],
) {
    by_filter_block!(
        filter_block(st.filters),
        weight_grad_blocks(st, corners, x, dy, rows, dw)
    )
}

#[inline(always)]
fn weight_grad_blocks<T: Real, const FB: usize>(
    st: Strides,
    corners: &[usize],
    x: &[T],
    dy: &[T],
    rows: std::ops::Range<usize>,
    dw: &mut [T],
) {
    dw.fill(T::zero());
    let images = dy.len() / (st.positions * st.filters);
    for b in 0..images {
        let xb = &x[b * st.image..][..st.image];
        let dyb = &dy[b * st.positions * st.filters..][..st.positions * st.filters];
        for blk in 0..st.filters / FB {
            let mut kk = rows.start;
            while kk < rows.end {
                // A tile stays within one kernel row, where its patch values are contiguous.
                let n = tile_for((rows.end - kk).min(st.run - kk % st.run));
                let at = (kk - rows.start) * st.filters + blk * FB;
                by_tile!(
                    n,
                    weight_grad_tile::<FB>(st, corners, xb, dyb, kk, blk, &mut dw[at..])
                );
                kk += n;
            }
        }
    }
}

/// Adds one image's contribution to the weights' gradient rows `kk..kk + R`, one block of
/// filters.
#[inline(always)]
fn weight_grad_tile<T: Real, const FB: usize, const R: usize>(
    st: Strides,
    corners: &[usize],
    xb: &[T],
    dyb: &[T],
    kk: usize,
    blk: usize,
    dw: &mut [T],
) {
    let (ky, j) = (kk / st.run, kk % st.run);
    let mut acc: [[T; FB]; R] = std::array::from_fn(|r| *block(&dw[r * st.filters..]));
    for (&corner, d) in corners.iter().zip(dyb.chunks_exact(st.filters)) {
        let xs: [T; R] = *block(&xb[corner + ky * st.row + j..]);
        let d: [T; FB] = *block(&d[blk * FB..]);
        for r in 0..R {
            let a = xs[r];
            for c in 0..FB {
                acc[r][c] = a.mul_add(d[c], acc[r][c]);
            }
        }
    }
    for (r, acc) in acc.iter().enumerate() {
        dw[r * st.filters..][..FB].copy_from_slice(acc);
    }
}

/// The input's gradient for the images of `dy`, overwriting `dx`: each output pixel's patch
/// gradient (`dy` times the transposed weights), added where its patch was read.
#[multiversion(targets("x86_64+avx512f+avx512vl+fma", "x86_64+avx2+fma"))]
fn input_grad_images<T: Real>(
    st: Strides,
    packed_t: &[T],
    corners: &[usize],
    dy: &[T],
    dx: &mut [T],
) {
    dx.fill(T::zero());
    let images = dx.len() / st.image;
    for b in 0..images {
        let dyb = &dy[b * st.positions * st.filters..][..st.positions * st.filters];
        let dxb = &mut dx[b * st.image..][..st.image];
        let mut p = 0;
        while p < st.positions {
            let n = tile_for(st.positions - p);
            by_tile!(
                n,
                input_grad_tile::<PATCH_BLOCK>(st, packed_t, corners, dyb, dxb, p)
            );
            p += n;
        }
    }
}

/// Output pixels `p..p + R` of one image: their patch gradients, block by block of
/// [`PATCH_BLOCK`] patch values, added into `dxb`.
#[inline(always)]
fn input_grad_tile<T: Real, const JB: usize, const R: usize>(
    st: Strides,
    packed_t: &[T],
    corners: &[usize],
    dyb: &[T],
    dxb: &mut [T],
    p: usize,
) {
    let blocks = st.run.div_ceil(JB);
    let rows: [usize; R] = std::array::from_fn(|r| (p + r) * st.filters);
    // Every read of dyb below is at rows[r] + c with c < filters.
    assert!((p + R) * st.filters <= dyb.len());
    for ky in 0..st.kernel {
        for jb in 0..blocks {
            let mut acc = [[T::zero(); JB]; R];
            let wt = &packed_t[(ky * blocks + jb) * st.filters * JB..][..st.filters * JB];
            for (c, wrow) in wt.chunks_exact(JB).enumerate() {
                let wrow: [T; JB] = *block(wrow);
                for r in 0..R {
                    // SAFETY: c < filters (wt holds filters rows of JB), so rows[r] + c <
                    // (p + R) * filters, within dyb by the assert above. Unchecked as in
                    // forward_tile.
                    let g = unsafe { *dyb.get_unchecked(rows[r] + c) };
                    for i in 0..JB {
                        acc[r][i] = g.mul_add(wrow[i], acc[r][i]);
                    }
                }
            }
            let n = JB.min(st.run - jb * JB);
            for (r, acc) in acc.iter().enumerate() {
                let at = corners[p + r] + ky * st.row + jb * JB;
                if n == JB {
                    // A whole block: its sums stay in registers (layer 2 at batch 256: 22.3 ms
                    // through the general loop's round trip via the stack, 20.4 ms so).
                    let out: &mut [T; JB] = block_mut(&mut dxb[at..]);
                    for i in 0..JB {
                        out[i] += acc[i];
                    }
                } else {
                    for (o, a) in dxb[at..at + n].iter_mut().zip(acc) {
                        *o += *a;
                    }
                }
            }
        }
    }
}

/// The first `N` values of `s` as an array (a programming error if `s` is shorter).
#[inline(always)]
fn block<T, const N: usize>(s: &[T]) -> &[T; N] {
    s[..N].try_into().expect("a slice of at least N values")
}

/// The first `N` values of `s` as a mutable array.
#[inline(always)]
fn block_mut<T, const N: usize>(s: &mut [T]) -> &mut [T; N] {
    (&mut s[..N])
        .try_into()
        .expect("a slice of at least N values")
}
