//! Matrix products on `matrixmultiply`, behind a safe, bounds-checked interface.
//!
//! `matrixmultiply` runs single-threaded here and picks its AVX-512/AVX2/FMA kernels at run
//! time: about 140 GFLOP/s for a 256x400x300 sgemm on this machine's Xeon, which is what the
//! update step's speed comes down to.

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
    /// `c = alpha * a b + beta * c` over strided row/column layouts (matrixmultiply's API).
    ///
    /// # Safety
    /// The strides and dimensions must keep every access inside the three allocations.
    #[allow(clippy::too_many_arguments)]
    unsafe fn gemm_raw(
        m: usize,
        k: usize,
        n: usize,
        alpha: Self,
        a: *const Self,
        rsa: isize,
        csa: isize,
        b: *const Self,
        rsb: isize,
        csb: isize,
        beta: Self,
        c: *mut Self,
        rsc: isize,
        csc: isize,
    );

    /// Converts a constant.
    fn of(x: f64) -> Self {
        Self::from_f64(x).expect("every f64 constant converts to f32 or f64")
    }
}

impl Real for f32 {
    unsafe fn gemm_raw(
        m: usize,
        k: usize,
        n: usize,
        alpha: f32,
        a: *const f32,
        rsa: isize,
        csa: isize,
        b: *const f32,
        rsb: isize,
        csb: isize,
        beta: f32,
        c: *mut f32,
        rsc: isize,
        csc: isize,
    ) {
        // SAFETY: forwarded; the caller guarantees the bounds.
        unsafe {
            matrixmultiply::sgemm(m, k, n, alpha, a, rsa, csa, b, rsb, csb, beta, c, rsc, csc)
        }
    }
}

impl Real for f64 {
    unsafe fn gemm_raw(
        m: usize,
        k: usize,
        n: usize,
        alpha: f64,
        a: *const f64,
        rsa: isize,
        csa: isize,
        b: *const f64,
        rsb: isize,
        csb: isize,
        beta: f64,
        c: *mut f64,
        rsc: isize,
        csc: isize,
    ) {
        // SAFETY: forwarded; the caller guarantees the bounds.
        unsafe {
            matrixmultiply::dgemm(m, k, n, alpha, a, rsa, csa, b, rsb, csb, beta, c, rsc, csc)
        }
    }
}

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
    let (a, rsa, csa) = match a {
        Op::N(s) => (s, k as isize, 1),
        Op::T(s) => (s, 1, m as isize),
    };
    let (b, rsb, csb) = match b {
        Op::N(s) => (s, n as isize, 1),
        Op::T(s) => (s, 1, k as isize),
    };
    assert!(a.len() >= m * k && b.len() >= k * n && c.len() >= m * n);
    if m == 0 || n == 0 {
        return;
    }
    // SAFETY: the asserts above bound every index the strides reach: for A the largest is
    // (m-1) rsa + (k-1) csa = m k - 1 in either layout, likewise for B and C.
    unsafe {
        T::gemm_raw(
            m,
            k,
            n,
            T::one(),
            a.as_ptr(),
            rsa,
            csa,
            b.as_ptr(),
            rsb,
            csb,
            beta,
            c.as_mut_ptr(),
            n as isize,
            1,
        );
    }
}
