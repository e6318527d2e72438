//! Slice kernels of the stepping loop (SPEC §8): the dense products y = M x and y += M x of
//! the plant (1), the observer (12) and the stacked surface maps [F C; E], [F C; Ed] of
//! (2)/(22)/(32), the dot product and the Euclidean norm ‖v‖ (and its square) of a slice.
//!
//! Every row of a [`Mat`] product sums in one fixed order (two accumulators for rows of up to
//! 32 columns, [`dot`]'s four beyond), whichever path computes it (a kernel chosen at
//! construction, or the product inlined and unrolled in a loop monomorphised for its shape),
//! so every path gives the same bits. Nothing here allocates after construction.

use nalgebra::DMatrix;

/// y = M x for a (column-major) nalgebra matrix, without allocation.
#[inline]
pub fn matvec(m: &DMatrix<f64>, x: &[f64], y: &mut [f64]) {
    let (r, c) = m.shape();
    let data = m.as_slice();
    for (i, yi) in y[..r].iter_mut().enumerate() {
        let mut acc = 0.0;
        for (j, &xj) in x[..c].iter().enumerate() {
            acc += data[j * r + i] * xj;
        }
        *yi = acc;
    }
}

/// A small dense matrix stored row by row, for the stepping loop: y = M x is one short dot
/// product per row (independent accumulators, no store-to-load chains through y). For up to
/// 32 columns the product runs through a kernel monomorphised for that column count (fully
/// unrolled, no bounds checks in the inner loop), chosen once at construction.
#[derive(Debug, Clone)]
pub struct Mat {
    rows: usize,
    cols: usize,
    data: Vec<f64>,
    kern: Kern,
}

/// y[..rows] = M x for a row-major M with a fixed column count.
type Kern = fn(&[f64], usize, &[f64], &mut [f64]);

#[inline]
fn kern_fixed<const C: usize>(data: &[f64], rows: usize, x: &[f64], y: &mut [f64]) {
    let Some(x) = x.first_chunk::<C>() else { return };
    let (chunks, _) = data.as_chunks::<C>();
    for (yi, r) in y[..rows].iter_mut().zip(chunks) {
        *yi = dot_pairs(r, x);
    }
}

/// One row of a product, summed as [`Mat::mul`] sums it.
#[inline(always)]
fn row_dot(r: &[f64], x: &[f64]) -> f64 {
    if r.len() <= MAX_FIXED_COLS { dot_pairs(r, x) } else { dot(r, x) }
}

/// Σ rⱼ xⱼ with two accumulators (even and odd j), the summation order of the short-row
/// kernels (kept identical everywhere so that every path gives the same bits).
#[inline(always)]
fn dot_pairs(r: &[f64], x: &[f64]) -> f64 {
    let c = r.len();
    let x = &x[..c];
    let (mut a0, mut a1) = (0.0, 0.0);
    let mut j = 0;
    while j + 1 < c {
        a0 += r[j] * x[j];
        a1 += r[j + 1] * x[j + 1];
        j += 2;
    }
    if c % 2 == 1 {
        a0 += r[c - 1] * x[c - 1];
    }
    a0 + a1
}

fn kern_generic(data: &[f64], rows: usize, x: &[f64], y: &mut [f64]) {
    let c = if rows > 0 { data.len() / rows } else { 0 };
    if c == 0 {
        y[..rows].iter_mut().for_each(|v| *v = 0.0);
        return;
    }
    let x = &x[..c];
    for (i, yi) in y[..rows].iter_mut().enumerate() {
        *yi = dot(&data[i * c..i * c + c], x);
    }
}

macro_rules! pick_kernel {
    ($c:expr; $($k:literal)*) => {
        match $c {
            $($k => kern_fixed::<$k> as Kern,)*
            _ => kern_generic as Kern,
        }
    };
}

/// Widest row with a monomorphised kernel (wider rows use [`dot`]).
const MAX_FIXED_COLS: usize = 32;

fn kernel_for(cols: usize) -> Kern {
    pick_kernel!(cols; 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16 17 18 19 20 21 22 23 24 25 26 27 28 29 30 31 32)
}

impl Mat {
    /// Row-major copy of `m`.
    pub fn from(m: &DMatrix<f64>) -> Self {
        let (rows, cols) = m.shape();
        let mut data = Vec::with_capacity(rows * cols);
        for i in 0..rows {
            for j in 0..cols {
                data.push(m[(i, j)]);
            }
        }
        Self { rows, cols, data, kern: kernel_for(cols) }
    }

    /// Rows.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Columns.
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// y = M x.
    #[inline]
    pub fn mul(&self, x: &[f64], y: &mut [f64]) {
        if self.cols == 0 {
            y[..self.rows].iter_mut().for_each(|v| *v = 0.0);
            return;
        }
        (self.kern)(&self.data, self.rows, x, y);
    }

    /// y = M x where the caller knows the shape: with `fixed` (rows, cols compile-time
    /// constants of a monomorphised loop, see the shape module) the product is inlined and
    /// fully unrolled; otherwise this is [`Self::mul`]. Same summation order either way.
    #[inline(always)]
    pub fn mul_sized(&self, fixed: bool, rows: usize, cols: usize, x: &[f64], y: &mut [f64]) {
        if !fixed {
            self.mul(x, y);
            return;
        }
        debug_assert!(rows == self.rows && cols == self.cols);
        let y = &mut y[..rows];
        if cols == 0 {
            y.iter_mut().for_each(|v| *v = 0.0);
            return;
        }
        let (data, x) = (&self.data[..rows * cols], &x[..cols]);
        for (i, yi) in y.iter_mut().enumerate() {
            *yi = row_dot(&data[i * cols..i * cols + cols], x);
        }
    }

    /// y += M x, shapes as in [`Self::mul_sized`] (the same sums as `mul` for either flag).
    #[inline(always)]
    pub fn mul_acc_sized(&self, fixed: bool, rows: usize, cols: usize, x: &[f64], y: &mut [f64]) {
        let (rows, cols) = if fixed { (rows, cols) } else { (self.rows, self.cols) };
        debug_assert!(rows == self.rows && cols == self.cols);
        if cols == 0 {
            return;
        }
        let (data, x, y) = (&self.data[..rows * cols], &x[..cols], &mut y[..rows]);
        for (i, yi) in y.iter_mut().enumerate() {
            *yi += row_dot(&data[i * cols..i * cols + cols], x);
        }
    }
}

/// Σ aᵢ bᵢ.
#[inline]
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    if n < 8 {
        let mut acc = 0.0;
        for (x, y) in a.iter().zip(b) {
            acc += x * y;
        }
        return acc;
    }
    let mut acc = [0.0f64; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        acc[0] += x[0] * y[0];
        acc[1] += x[1] * y[1];
        acc[2] += x[2] * y[2];
        acc[3] += x[3] * y[3];
    }
    for (k, (x, y)) in ra.iter().zip(rb).enumerate() {
        acc[k] += x * y;
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3])
}

/// Euclidean norm of a slice.
#[inline(always)]
pub fn norm(v: &[f64]) -> f64 {
    match v {
        [] => 0.0,
        [a] => a.abs(),
        _ => norm_sq(v).sqrt(),
    }
}

/// Squared Euclidean norm of a slice, Σ vᵢ² (not the spectral norm [`crate::linalg::norm2`]).
#[inline(always)]
pub fn norm_sq(v: &[f64]) -> f64 {
    let mut acc = 0.0;
    for x in v {
        acc += x * x;
    }
    acc
}
