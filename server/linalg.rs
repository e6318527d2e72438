//! Dense linear-algebra helpers shared by every step of the method.
//!
//! Everything here is a thin, documented layer over nalgebra: spectral norms, numerical rank
//! with the margin that decided it (SPEC "Norms"/"Rank": singular values above
//! `tol = max(rows, cols) · eps · s_max`, MATLAB's convention), null spaces, the
//! Moore–Penrose pseudo-inverse, eigenvalues and the matrix exponential, plus the serde
//! representation of matrices used in every JSON contract (nested row-major arrays).

use nalgebra::{Complex, DMatrix, Dyn, SVD, Schur};
use serde::{Deserialize, Serialize};

/// Iteration cap for nalgebra's iterative decompositions (SVD, Schur, symmetric eigen):
/// nalgebra's default (0) iterates until convergence, which never comes for some inputs
/// (e.g. entries near f64::MAX). Not converging within the cap is treated like a
/// non-finite result.
pub fn max_iterations(n: usize) -> usize {
    2000 * (n + 1)
}

/// SVD of a finite real matrix with bounded iterations; `None` if the matrix has a
/// non-finite entry or the iteration did not converge. Singular values sorted descending.
pub fn svd_bounded(m: DMatrix<f64>, compute_u: bool, compute_v: bool) -> Option<SVD<f64, Dyn, Dyn>> {
    if !all_finite(&m) {
        return None;
    }
    let n = m.nrows().max(m.ncols());
    SVD::try_new(m, compute_u, compute_v, f64::EPSILON, max_iterations(n))
}

/// Spectral norm ‖M‖₂ (largest singular value); 0 for an empty matrix.
///
/// A vector's is its Euclidean length; a matrix with two rows or two columns has the closed
/// form σ₁² = λmax(G) = (a + d)/2 + √(((a − d)/2)² + b²) of its 2 × 2 Gram matrix
/// G = [a b; b d] (sums of products, no cancellation in a, d, and |δb| ≤ ε√(ad) ≤ ελmax,
/// so σ₁ to a few ulps); larger matrices go through the SVD. These are the sizes of the
/// design's inner loops (Route B evaluates ‖J‖, ‖Jd‖, ‖F‖ of small plants thousands of
/// times), where the SVD's allocations dominated.
///
/// ```
/// use nalgebra::dmatrix;
/// let m = dmatrix![3.0, 0.0; 0.0, -4.0];
/// assert!((ftsmc_studio::linalg::norm2(&m) - 4.0).abs() < 1e-12);
/// // [1 2; 3 4]: the Gram matrix is [10 14; 14 20], so σ₁² = 15 + √(25 + 196).
/// let m = dmatrix![1.0, 2.0; 3.0, 4.0];
/// assert!((ftsmc_studio::linalg::norm2(&m) - (15.0 + 221f64.sqrt()).sqrt()).abs() < 1e-14);
/// ```
pub fn norm2(m: &DMatrix<f64>) -> f64 {
    let (r, c) = m.shape();
    if r == 0 || c == 0 {
        return 0.0;
    }
    if !all_finite(m) {
        return f64::INFINITY;
    }
    if r == 1 || c == 1 {
        let v = m.norm();
        if v.is_finite() {
            return v;
        }
    } else if r == 2 || c == 2 {
        // G = MᵀM (two columns) or MMᵀ (two rows).
        let (a, b, d) = if c == 2 {
            let (x, y) = (m.column(0), m.column(1));
            (x.norm_squared(), x.dot(&y), y.norm_squared())
        } else {
            let (x, y) = (m.row(0), m.row(1));
            (x.norm_squared(), x.dot(&y), y.norm_squared())
        };
        let h = 0.5 * (a - d);
        let v = (0.5 * (a + d) + (h * h + b * b).sqrt()).sqrt();
        // Squares of entries beyond ~1e154 overflow: the SVD then.
        if v.is_finite() {
            return v;
        }
    }
    singular_values(m).first().copied().unwrap_or(0.0)
}

/// Singular values, sorted in descending order (empty for an empty matrix).
///
/// A matrix with a non-finite entry (e.g. an overflowed intermediate) has no meaningful
/// SVD (nalgebra would panic): it is reported as min(r, c) infinite singular values.
pub fn singular_values(m: &DMatrix<f64>) -> Vec<f64> {
    if m.nrows() == 0 || m.ncols() == 0 {
        return Vec::new();
    }
    if !all_finite(m) {
        return vec![f64::INFINITY; m.nrows().min(m.ncols())];
    }
    let Some(svd) = svd_bounded(m.clone(), false, false) else {
        return vec![f64::INFINITY; m.nrows().min(m.ncols())];
    };
    let mut s: Vec<f64> = svd.singular_values.iter().copied().collect();
    s.sort_by(|a, b| b.total_cmp(a));
    s
}

/// A numerical rank decision with the margin that decided it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RankReport {
    /// Number of singular values above `tol`.
    pub rank: usize,
    /// Smallest singular value that was kept (counted in the rank); `None` if rank is 0.
    pub smallest_kept: Option<f64>,
    /// Largest singular value that was dropped; `None` if the matrix has full rank.
    pub largest_dropped: Option<f64>,
    /// The threshold `max(rows, cols) · eps · s_max`.
    pub tol: f64,
}

/// Rank tolerance in MATLAB's convention for a matrix with the given singular values.
pub fn rank_tol(rows: usize, cols: usize, s_max: f64) -> f64 {
    (rows.max(cols) as f64) * f64::EPSILON * s_max
}

/// Numerical rank (SPEC "Rank") with the smallest kept and largest dropped singular value.
///
/// ```
/// use nalgebra::dmatrix;
/// let r = ftsmc_studio::linalg::numerical_rank(&dmatrix![1.0, 2.0; 2.0, 4.0]);
/// assert_eq!(r.rank, 1);
/// ```
pub fn numerical_rank(m: &DMatrix<f64>) -> RankReport {
    let s = singular_values(m);
    let s_max = s.first().copied().unwrap_or(0.0);
    let tol = rank_tol(m.nrows(), m.ncols(), s_max);
    let rank = s.iter().filter(|&&v| v > tol).count();
    RankReport {
        rank,
        smallest_kept: if rank > 0 { Some(s[rank - 1]) } else { None },
        largest_dropped: s.get(rank).copied(),
        tol,
    }
}

/// Full SVD of `m` (r × c): returns (U r×r, singular values sorted descending padded with
/// zeros to min(r,c)... , V c×c). Obtained by padding `m` to a square matrix so nalgebra's
/// thin SVD yields complete orthonormal bases.
fn full_svd(m: &DMatrix<f64>) -> (DMatrix<f64>, Vec<f64>, DMatrix<f64>) {
    let (r, c) = m.shape();
    if !all_finite(m) {
        return (DMatrix::identity(r, r), vec![f64::INFINITY; r.min(c)], DMatrix::identity(c, c));
    }
    let k = r.max(c);
    let mut padded = DMatrix::<f64>::zeros(k, k);
    padded.view_mut((0, 0), (r, c)).copy_from(m);
    let Some(svd) = svd_bounded(padded, true, true) else {
        return (DMatrix::identity(r, r), vec![f64::INFINITY; r.min(c)], DMatrix::identity(c, c));
    };
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        // nalgebra always returns U and Vᵀ when asked; an empty matrix has empty bases.
        return (DMatrix::identity(r, r), Vec::new(), DMatrix::identity(c, c));
    };
    let mut order: Vec<usize> = (0..k).collect();
    order.sort_by(|&a, &b| svd.singular_values[b].total_cmp(&svd.singular_values[a]));
    let mut uu = DMatrix::<f64>::zeros(k, k);
    let mut vv = DMatrix::<f64>::zeros(k, k);
    let mut s = Vec::with_capacity(k);
    for (j, &o) in order.iter().enumerate() {
        uu.set_column(j, &u.column(o));
        vv.set_column(j, &vt.row(o).transpose());
        s.push(svd.singular_values[o]);
    }
    (uu.view((0, 0), (r, r.min(k))).into_owned(), s, vv.view((0, 0), (c, c.min(k))).into_owned())
}

/// Orthonormal basis (columns) of the null space ker M, using the rank tolerance of
/// [`numerical_rank`].
pub fn null_space(m: &DMatrix<f64>) -> DMatrix<f64> {
    let (r, c) = m.shape();
    if c == 0 {
        return DMatrix::zeros(0, 0);
    }
    if r == 0 {
        return DMatrix::identity(c, c);
    }
    let rank = numerical_rank(m).rank;
    let (_, _, v) = full_svd(m);
    // Columns of V beyond the rank span ker M (the padded rows contribute zero singular
    // values whose right singular vectors lie in ker M as well).
    v.columns(rank, c - rank).into_owned()
}

/// Orthonormal basis (columns) of the left null space {v : vᵀM = 0}.
pub fn left_null_space(m: &DMatrix<f64>) -> DMatrix<f64> {
    null_space(&m.transpose())
}

/// Moore–Penrose pseudo-inverse with the rank tolerance of [`numerical_rank`].
pub fn pinv(m: &DMatrix<f64>) -> DMatrix<f64> {
    let (r, c) = m.shape();
    if r == 0 || c == 0 {
        return DMatrix::zeros(c, r);
    }
    if !all_finite(m) {
        return DMatrix::from_element(c, r, f64::NAN);
    }
    let s = singular_values(m);
    let tol = rank_tol(r, c, s.first().copied().unwrap_or(0.0));
    svd_bounded(m.clone(), true, true)
        .and_then(|svd| svd.pseudo_inverse(tol.max(f64::MIN_POSITIVE)).ok())
        .unwrap_or_else(|| DMatrix::from_element(c, r, f64::NAN))
}

/// 2-norm condition number σ_max/σ_min of a square matrix (∞ if singular).
pub fn cond(m: &DMatrix<f64>) -> f64 {
    let s = singular_values(m);
    match (s.first(), s.last()) {
        (Some(&hi), Some(&lo)) if lo > 0.0 => hi / lo,
        (Some(_), Some(_)) => f64::INFINITY,
        _ => 1.0,
    }
}

/// Distance of range(D) from range(B): ‖(I − B B⁺) D‖ / max(‖D‖, tiny). Zero iff
/// range(D) ⊆ range(B) (the matching condition of SPEC §1).
pub fn range_residual(b: &DMatrix<f64>, d: &DMatrix<f64>) -> f64 {
    if d.ncols() == 0 {
        return 0.0;
    }
    let proj = b * pinv(b);
    let resid = d - &proj * d;
    norm2(&resid) / norm2(d).max(f64::MIN_POSITIVE)
}

/// Eigenvalues of a real square matrix (complex in general); NaN for a non-finite matrix.
pub fn eigenvalues(m: &DMatrix<f64>) -> Vec<Complex<f64>> {
    if m.nrows() == 0 {
        return Vec::new();
    }
    if !all_finite(m) {
        return vec![Complex::new(f64::NAN, f64::NAN); m.nrows()];
    }
    let Some(schur) = Schur::try_new(m.clone(), f64::EPSILON, max_iterations(m.nrows())) else {
        return vec![Complex::new(f64::NAN, f64::NAN); m.nrows()];
    };
    let mut ev: Vec<Complex<f64>> = schur.complex_eigenvalues().iter().copied().collect();
    ev.sort_by(|a, b| b.re.total_cmp(&a.re).then(b.im.total_cmp(&a.im)));
    ev
}

/// Spectral abscissa: the largest real part of the eigenvalues (−∞ for an empty matrix).
pub fn spectral_abscissa(m: &DMatrix<f64>) -> f64 {
    eigenvalues(m).iter().map(|z| z.re).fold(f64::NEG_INFINITY, f64::max)
}

/// A bound δ on how far the computed eigenvalues of `m` ([`eigenvalues`]) can be from the
/// exact ones, in either direction: every exact eigenvalue lies within δ of a computed one and
/// vice versa. The Schur form is backward stable: the computed eigenvalues are exact for
/// m + E with ‖E‖₂ ≤ u‖m‖₂ up to a modest constant (Golub & Van Loan, *Matrix Computations*,
/// 4th ed., §7.5.6), taken here as ‖E‖₂ ≤ η‖m‖₂ with η = 10n²ε. Elsner's theorem (Stewart &
/// Sun, *Matrix Perturbation Theory*, IV.1.3) then bounds the spectral variation of an n×n
/// matrix by (‖m‖ + ‖m + E‖)^{1−1/n} ‖E‖^{1/n} ≤ ‖m‖ (2 + η)^{1−1/n} η^{1/n}, which holds
/// for defective matrices too (a Jordan block of size k moves its eigenvalue by ‖E‖^{1/k}).
/// So Re λ of every exact eigenvalue is at least `spectral_abscissa(m) − δ` for the
/// rightmost one. n = 2: δ ≈ 1.3·10⁻⁷‖m‖; n = 3: 4.3·10⁻⁵‖m‖. 0 for an empty matrix, +∞ for a
/// non-finite one (no eigenvalue is trusted).
///
/// ```
/// # use ftsmc_studio::linalg::eigenvalue_error_bound;
/// let d = eigenvalue_error_bound(&nalgebra::dmatrix![0.0, 1.0; 0.0, 0.0]);
/// assert!(d > 1e-8 && d < 1e-6);
/// ```
pub fn eigenvalue_error_bound(m: &DMatrix<f64>) -> f64 {
    let n = m.nrows();
    if n == 0 {
        return 0.0;
    }
    let eta = 10.0 * (n * n) as f64 * f64::EPSILON;
    let k = 1.0 / n as f64;
    norm2(m) * (2.0 + eta).powf(1.0 - k) * eta.powf(k)
}

/// Largest eigenvalue of a symmetric matrix (the symmetric part is used).
pub fn max_sym_eig(m: &DMatrix<f64>) -> f64 {
    if m.nrows() == 0 {
        return f64::NEG_INFINITY;
    }
    if !all_finite(m) {
        return f64::NAN;
    }
    sym_eigenvalues(m).map_or(f64::NAN, |ev| ev.iter().copied().fold(f64::NEG_INFINITY, f64::max))
}

/// Eigenvalues of the symmetric part of a finite square matrix (bounded iterations; `None`
/// for a non-finite entry or no convergence), without eigenvectors: nalgebra's symmetric QR
/// algorithm (Householder tridiagonalisation, then implicit QR steps with Wilkinson shifts,
/// as in `SymmetricEigen::try_new`) with its eigenvector updates left out — the certificates
/// and the interior-point start need eigenvalues only, and the eigenvectors cost about as
/// much again. Unordered, like nalgebra's.
pub fn sym_eigenvalues(m: &DMatrix<f64>) -> Option<Vec<f64>> {
    if !all_finite(m) || !m.is_square() {
        return None;
    }
    let n = m.nrows();
    let mut s = (m + m.transpose()) * 0.5;
    let amax = s.camax();
    if n == 0 || amax == 0.0 {
        return Some(vec![0.0; n]);
    }
    s.unscale_mut(amax);
    if n == 1 {
        return Some(vec![s[(0, 0)] * amax]);
    }
    let (diag, off) = nalgebra::linalg::SymmetricTridiagonal::new(s).unpack_tridiagonal();
    let (mut d, mut e): (Vec<f64>, Vec<f64>) = (diag.iter().copied().collect(), off.iter().copied().collect());
    tridiagonal_eigenvalues(&mut d, &mut e, f64::EPSILON, max_iterations(n))?;
    Some(d.into_iter().map(|v| v * amax).collect())
}

/// The eigenvalues of the symmetric tridiagonal matrix with diagonal `d` and off-diagonal `e`
/// in place of `d` (`e` is destroyed): the iteration of nalgebra's
/// `SymmetricEigen::do_decompose` without eigenvectors. `None` after `max_niter` steps.
fn tridiagonal_eigenvalues(d: &mut [f64], e: &mut [f64], eps: f64, max_niter: usize) -> Option<()> {
    use nalgebra::{Vector2, linalg::givens::GivensRotation};
    let dim = d.len();
    let mut niter = 0;
    let (mut start, mut end) = delimit_subproblem(d, e, dim - 1, eps);
    while end != start {
        let subdim = end - start + 1;
        if subdim > 2 {
            let m = end - 1;
            let n = end;
            let mut vec = Vector2::new(d[start] - wilkinson_shift(d[m], d[n], e[m]), e[start]);
            for i in start..n {
                let j = i + 1;
                match GivensRotation::cancel_y(&vec) {
                    Some((rot, norm)) => {
                        if i > start {
                            e[i - 1] = norm;
                        }
                        let (mii, mjj, mij) = (d[i], d[j], e[i]);
                        let (c, s) = (rot.c(), rot.s());
                        let (cc, ss, cs) = (c * c, s * s, c * s);
                        let b = cs * 2.0 * mij;
                        d[i] = (cc * mii + ss * mjj) - b;
                        d[j] = (ss * mii + cc * mjj) + b;
                        e[i] = cs * (mii - mjj) + mij * (cc - ss);
                        if i != n - 1 {
                            vec.x = e[i];
                            vec.y = -s * e[i + 1];
                            e[i + 1] *= c;
                        }
                    }
                    None => break,
                }
            }
            if e[m].abs() <= eps * (d[m].abs() + d[n].abs()) {
                end -= 1;
            }
        } else if subdim == 2 {
            // [[a, b], [b, c]]: (a + c)/2 ± hypot((a − c)/2, b), which never fails (nalgebra
            // takes the general 2 × 2 formula here).
            let (a, b, c) = (d[start], e[start], d[start + 1]);
            let (mean, r) = (0.5 * (a + c), (0.5 * (a - c)).hypot(b));
            d[start] = mean + r;
            d[start + 1] = mean - r;
            end -= 1;
        }
        let sub = delimit_subproblem(d, e, end, eps);
        start = sub.0;
        end = sub.1;
        niter += 1;
        if niter == max_niter {
            return None;
        }
    }
    Some(())
}

/// nalgebra's `SymmetricEigen::delimit_subproblem`: the last unreduced block ending at or
/// before `end`, zeroing the negligible off-diagonal entry that bounds it.
fn delimit_subproblem(d: &[f64], e: &mut [f64], end: usize, eps: f64) -> (usize, usize) {
    let mut n = end;
    while n > 0 {
        let m = n - 1;
        if e[m].abs() > eps * (d[n].abs() + d[m].abs()) {
            break;
        }
        n -= 1;
    }
    if n == 0 {
        return (0, 0);
    }
    let mut new_start = n - 1;
    while new_start > 0 {
        let m = new_start - 1;
        if e[m] == 0.0 || e[m].abs() <= eps * (d[new_start].abs() + d[m].abs()) {
            e[m] = 0.0;
            break;
        }
        new_start -= 1;
    }
    (new_start, n)
}

/// nalgebra's `wilkinson_shift`: the eigenvalue of [[tmm, tmn], [tmn, tnn]] nearer tnn.
fn wilkinson_shift(tmm: f64, tnn: f64, tmn: f64) -> f64 {
    let sq = tmn * tmn;
    if sq != 0.0 {
        let d = (tmm - tnn) * 0.5;
        tnn - sq / (d + d.signum() * (d * d + sq).sqrt())
    } else {
        tnn
    }
}

/// Smallest eigenvalue of a symmetric matrix (the symmetric part is used).
pub fn min_sym_eig(m: &DMatrix<f64>) -> f64 {
    if m.nrows() == 0 {
        return f64::INFINITY;
    }
    if !all_finite(m) {
        return f64::NAN;
    }
    sym_eigenvalues(m).map_or(f64::NAN, |ev| ev.iter().copied().fold(f64::INFINITY, f64::min))
}

/// Matrix exponential exp(M) (nalgebra's scaling-and-squaring Padé approximant).
pub fn expm(m: &DMatrix<f64>) -> DMatrix<f64> {
    // nalgebra's scaling step casts log2‖M‖₁ to an integer; a huge ‖M‖₁ would mean an
    // absurd number of squarings. e^{1e15} overflows anyway: report it as non-finite.
    if !all_finite(m) || m.lp_norm(1) > 1e15 {
        return DMatrix::from_element(m.nrows(), m.ncols(), f64::NAN);
    }
    m.clone().exp()
}

/// True when every entry is finite.
pub fn all_finite(m: &DMatrix<f64>) -> bool {
    m.iter().all(|v| v.is_finite())
}

/// Nested row-major rows of a matrix, the JSON representation used throughout.
pub fn rows(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..m.nrows()).map(|i| m.row(i).iter().copied().collect()).collect()
}

/// A complex number as it appears in JSON results: `{ "re": .., "im": .. }`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ComplexValue {
    /// Real part.
    pub re: f64,
    /// Imaginary part.
    pub im: f64,
}

impl From<Complex<f64>> for ComplexValue {
    fn from(z: Complex<f64>) -> Self {
        Self { re: z.re, im: z.im }
    }
}

/// Eigenvalues as JSON-friendly values, sorted by decreasing real part.
pub fn eigenvalues_json(m: &DMatrix<f64>) -> Vec<ComplexValue> {
    eigenvalues(m).into_iter().map(ComplexValue::from).collect()
}

/// serde adapter: `DMatrix<f64>` as nested row-major arrays (`[[1, 2], [3, 4]]`).
///
/// Use with `#[serde(with = "crate::linalg::serde_rows")]`.
pub mod serde_rows {
    use nalgebra::DMatrix;
    use serde::{Deserialize, Deserializer, Serializer, de::Error as _};

    /// Serialize as a list of rows.
    pub fn serialize<S: Serializer>(m: &DMatrix<f64>, s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq((0..m.nrows()).map(|i| m.row(i).iter().copied().collect::<Vec<f64>>()))
    }

    /// Deserialize from a list of equally long rows.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<DMatrix<f64>, D::Error> {
        let rows: Vec<Vec<f64>> = Vec::deserialize(d)?;
        super::from_rows(&rows).map_err(D::Error::custom)
    }
}

/// Build a matrix from row-major rows; rows must have equal length.
///
/// An empty list gives a 0×0 matrix; `[[]]`-style empty rows give r×0.
pub fn from_rows(rows: &[Vec<f64>]) -> Result<DMatrix<f64>, String> {
    let r = rows.len();
    let c = rows.first().map_or(0, Vec::len);
    if let Some((i, row)) = rows.iter().enumerate().find(|(_, row)| row.len() != c) {
        return Err(format!("row {} has {} entries, row 1 has {}", i + 1, row.len(), c));
    }
    Ok(DMatrix::from_fn(r, c, |i, j| rows[i][j]))
}

#[cfg(test)]
mod tests {
    /// Jordan blocks J_k(−1) (exact eigenvalue −1 of multiplicity k) behind a Householder
    /// similarity Q J Qᵀ (so that the Schur iteration has work to do): the computed eigenvalues
    /// move by up to ≈ ε^(1/k), and stay within the bound, which is below 0.05 up to k = 6.
    #[test]
    fn eigenvalue_error_bound_covers_jordan_blocks() {
        for k in 1..=6 {
            let j = DMatrix::from_fn(k, k, |i, j| {
                if i == j {
                    -1.0
                } else if j == i + 1 {
                    1.0
                } else {
                    0.0
                }
            });
            let v = DMatrix::from_fn(k, 1, |i, _| (i + 1) as f64);
            let q = DMatrix::identity(k, k) - &v * v.transpose() * (2.0 / v.norm_squared());
            let m = &q * j * q.transpose();
            let d = eigenvalue_error_bound(&m);
            assert!(d < 0.05, "k = {k}: δ = {d}");
            for z in eigenvalues(&m) {
                assert!((z - Complex::new(-1.0, 0.0)).norm() <= d, "k = {k}: λ = {z}, δ = {d}");
            }
        }
        assert_eq!(eigenvalue_error_bound(&DMatrix::zeros(0, 0)), 0.0);
    }

    /// The closed forms of `norm2` (vectors, two rows or two columns) against nalgebra's SVD
    /// on seeded random matrices of every such shape up to 7, entries spread over 12 decades.
    #[test]
    fn norm2_closed_forms_agree_with_the_svd() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut checked = 0;
        for _ in 0..50 {
            for (r, c) in (1..=7).flat_map(|k| [(1, k), (k, 1), (2, k), (k, 2)]) {
                let scale = 10f64.powi(rng.random_range(-6..6));
                let m = DMatrix::from_fn(r, c, |_, _| scale * rng.random_range(-1.0..1.0));
                let svd = nalgebra::SVD::new(m.clone(), false, false).singular_values.max();
                let ours = norm2(&m);
                assert!((ours - svd).abs() <= 1e-14 * svd, "{r}×{c}: {ours} vs {svd}");
                checked += 1;
            }
        }
        assert_eq!(checked, 50 * 28);
        // Entries whose squares overflow still get the SVD's finite answer.
        let big = DMatrix::from_row_slice(2, 2, &[1e200, 0.0, 0.0, -3e200]);
        assert!((norm2(&big) / 3e200 - 1.0).abs() < 1e-14);
        assert_eq!(norm2(&DMatrix::from_row_slice(1, 2, &[f64::NAN, 1.0])), f64::INFINITY);
    }

    use super::*;

    /// The eigenvalues without eigenvectors are nalgebra's (with them), sorted, on random
    /// symmetric matrices of sizes 1 … 24, matrices with repeated and zero eigenvalues,
    /// diagonal and 2 × 2 ones; the symmetric part is what counts.
    #[test]
    fn eigenvalues_without_vectors_are_nalgebras() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut cases: Vec<DMatrix<f64>> = Vec::new();
        for n in 1..=24 {
            cases.push(DMatrix::from_fn(n, n, |_, _| rng.random::<f64>() * 2.0 - 1.0));
        }
        let q = nalgebra::linalg::QR::new(DMatrix::from_fn(6, 6, |_, _| rng.random::<f64>() - 0.5)).q();
        let d = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![2.0, 2.0, 2.0, -1.0, 0.0, 0.0]));
        cases.push(&q * d * q.transpose());
        cases.push(DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![3.0, -1.0, 2.0])));
        cases.push(DMatrix::from_row_slice(2, 2, &[1.0, 1e-17, 1e-17, 1.0]));
        cases.push(DMatrix::zeros(3, 3));
        for m in cases {
            let mut got = sym_eigenvalues(&m).expect("converges");
            let sym = (&m + m.transpose()) * 0.5;
            let mut want: Vec<f64> = nalgebra::SymmetricEigen::new(sym.clone()).eigenvalues.iter().copied().collect();
            got.sort_by(f64::total_cmp);
            want.sort_by(f64::total_cmp);
            let scale = sym.camax().max(f64::MIN_POSITIVE);
            for (g, w) in got.iter().zip(&want) {
                assert!((g - w).abs() <= 1e-13 * scale, "n = {}: {g} vs {w}", m.nrows());
            }
            assert_eq!(got.len(), m.nrows());
        }
        assert_eq!(sym_eigenvalues(&DMatrix::from_row_slice(1, 1, &[f64::NAN])), None);
        assert_eq!(sym_eigenvalues(&DMatrix::zeros(2, 3)), None);
    }
    use nalgebra::dmatrix;

    #[test]
    fn null_space_of_wide_matrix_is_orthonormal_and_annihilated() {
        let m = dmatrix![1.0, 1.0, 0.0];
        let n = null_space(&m);
        assert_eq!(n.shape(), (3, 2));
        assert!((&m * &n).norm() < 1e-12);
        assert!((n.transpose() * &n - DMatrix::identity(2, 2)).norm() < 1e-12);
    }

    #[test]
    fn rank_reports_margins() {
        let r = numerical_rank(&dmatrix![1.0, 0.0; 0.0, 1e-20]);
        assert_eq!(r.rank, 1);
        assert_eq!(r.smallest_kept, Some(1.0));
        assert_eq!(r.largest_dropped, Some(1e-20));
    }

    #[test]
    fn pinv_of_tall_matrix() {
        // B = [0; 1]: B⁺ = [0 1].
        let p = pinv(&dmatrix![0.0; 1.0]);
        assert!((p - dmatrix![0.0, 1.0]).norm() < 1e-14);
    }

    #[test]
    fn range_residual_detects_matching() {
        let b = dmatrix![0.0; 1.0];
        assert!(range_residual(&b, &dmatrix![0.0; 3.0]) < 1e-14);
        assert!((range_residual(&b, &dmatrix![1.0; 0.0]) - 1.0).abs() < 1e-14);
    }

    #[test]
    fn expm_of_diagonal() {
        let e = expm(&dmatrix![-1.0, 0.0; 0.0, -2.0]);
        assert!((e[(0, 0)] - (-1.0f64).exp()).abs() < 1e-12);
        assert!((e[(1, 1)] - (-2.0f64).exp()).abs() < 1e-12);
    }
}
