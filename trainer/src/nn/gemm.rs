//! Matrix products on the `gemm` crate, behind a safe, bounds-checked interface.
//!
//! `gemm` (with its `x86-v4` AVX-512 kernels, picked at run time) runs single-threaded here.
//! Measured on this machine's Xeon against `matrixmultiply`: 123 vs 98 GFLOP/s for the
//! 256x400x300 products of the zoo preset, 120 vs 75 for the 100x64x64 ones of `tiny`.

use num_traits::{Float, FromPrimitive};
use std::fmt::Debug;
use std::iter::Sum;
use std::ops::{AddAssign, MulAssign, SubAssign};

/// A floating-point type the networks compute in: `f32` for training, `f64` for gradient
/// checks against finite differences.
pub trait Real:
    Float
    + FromPrimitive
    + AddAssign
    + SubAssign
    + MulAssign
    + Sum
    + Default
    + Debug
    + Send
    + Sync
    + 'static
{
    /// Converts a constant.
    fn of(x: f64) -> Self {
        Self::from_f64(x).expect("every f64 constant converts to f32 or f64")
    }
}

impl Real for f32 {}
impl Real for f64 {}

/// A row-major matrix operand, used as stored (`N`) or transposed (`T`).
///
/// ```
/// use trainer::nn::gemm::{Op, matmul};
/// // [1 2; 3 4] times its transpose.
/// let a = [1.0f32, 2.0, 3.0, 4.0];
/// let mut c = [0.0f32; 4];
/// matmul(&mut c, 0.0, Op::N(&a), Op::T(&a), (2, 2, 2));
/// assert_eq!(c, [5.0, 11.0, 11.0, 25.0]);
/// ```
#[derive(Clone, Copy)]
pub enum Op<'a, T> {
    /// The slice holds the operand itself.
    N(&'a [T]),
    /// The slice holds the operand's transpose.
    T(&'a [T]),
}

/// `c = op(a) op(b) + beta c` with `op(a)` m x k, `op(b)` k x n and `c` m x n, all row-major.
/// With `beta = 0`, `c` is only written.
///
/// Panics if a slice is shorter than its matrix (a programming error, never data-dependent).
///
/// ```
/// use trainer::nn::gemm::{Op, matmul};
/// let (a, b) = ([1.0f64, 2.0], [3.0f64, 4.0]);
/// let mut c = [1.0f64];
/// matmul(&mut c, 1.0, Op::N(&a), Op::N(&b), (1, 2, 1)); // 1 + 1*3 + 2*4
/// assert_eq!(c, [12.0]);
/// ```
pub fn matmul<T: Real>(
    c: &mut [T],
    beta: T,
    a: Op<'_, T>,
    b: Op<'_, T>,
    (m, k, n): (usize, usize, usize),
) {
    // gemm takes (column stride, row stride) pairs.
    let (a, a_cs, a_rs) = match a {
        Op::N(s) => (s, 1, k as isize),
        Op::T(s) => (s, m as isize, 1),
    };
    let (b, b_cs, b_rs) = match b {
        Op::N(s) => (s, 1, n as isize),
        Op::T(s) => (s, k as isize, 1),
    };
    assert!(a.len() >= m * k && b.len() >= k * n && c.len() >= m * n);
    if m == 0 || n == 0 {
        return;
    }
    // SAFETY: the asserts above bound every index the strides reach: for A the largest is
    // (m-1) k + (k-1) = m k - 1 in either layout, likewise for B and C. gemm computes
    // dst = alpha dst + beta lhs rhs, reading dst only when read_dst is set.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            c.as_mut_ptr(),
            1,
            n as isize,
            beta != T::zero(),
            a.as_ptr(),
            a_cs,
            a_rs,
            b.as_ptr(),
            b_cs,
            b_rs,
            beta,
            T::one(),
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}
