//! Observer-error bounds: Lemma 4 (18) and Lemma 5 (27) of the paper (SPEC §4).
//!
//! - λmax: the largest real part of the eigenvalues of J.
//! - k with ‖exp(Jt)‖ ≤ k·exp(λmax t) for all t ≥ 0. The smallest such constant,
//!   k* = sup_t ‖exp(Jt)‖·exp(−λmax t), is computed by [`transient_constant`]: the function
//!   g(t) = ‖exp(Jt)‖e^{−λmax t} is sampled on a grid reaching well past the slowest
//!   transient, its peak is bracketed and refined by golden-section search, and the result is
//!   rounded up by [`K_SAFETY`]. The simple bound κ(V) = ‖V‖‖V⁻¹‖ of the (real) modal matrix
//!   is reported beside it. A defective dominant eigenvalue has no finite k at rate λmax.
//! - The rate λ = λmax + k β ‖Jd‖, which must be < 0 for the lemmas to bound anything.
//! - Self-consistency: an error decaying like e^{λt} has ‖e(t−d)‖/‖e(t)‖ = e^{−λd}, so the
//!   Razumikhin constant must satisfy β ≥ exp(−(λmax + kβ‖Jd‖)d̄); [`self_consistent_beta`]
//!   finds the smallest such β.
//! - Case 2 forcing of (27): η2' = λη2 + kγ(‖W^gD‖‖EW‖ + β2‖W^gDd‖‖EdW‖)
//!   + k(‖W^gD‖‖EB‖‖σ‖ + ‖W^gDd‖‖EdB‖‖σ_d‖), η2(0) = k·e0.

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use crate::linalg::{cond, eigenvalues, expm, norm2, numerical_rank};

/// Largest condition number of a modal matrix accepted as a basis (beyond it the
/// eigenvector coordinates amplify everything they touch; J counts as nearly defective).
pub const MODAL_COND_MAX: f64 = 1e4;

/// Safety factor applied to the numerically found supremum k* (k = K_SAFETY · k*).
pub const K_SAFETY: f64 = 1.01;

/// How the transient constant k was obtained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TransientConstant {
    /// The sampled-and-refined supremum of ‖exp(Jt)‖e^{−λmax t} (before the safety factor).
    pub k_star: f64,
    /// k = K_SAFETY · k*, the value used.
    pub k: f64,
    /// The t (seconds) where the supremum was found.
    pub t_peak_secs: f64,
    /// The horizon the grid reached (seconds).
    pub horizon_secs: f64,
    /// κ(V) = ‖V‖‖V⁻¹‖ of the real modal matrix, when J is diagonalizable.
    pub kappa_v: Option<f64>,
    /// True if g(t) was still growing at the horizon (supremum possibly not attained).
    pub growing_at_horizon: bool,
}

/// Why no finite k exists.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, thiserror::Error)]
pub enum TransientError {
    /// J is not Hurwitz (λmax ≥ 0): the lemmas do not apply.
    #[error("J is not Hurwitz: λmax = {lambda_max:.6e} ≥ 0")]
    NotHurwitz {
        /// λmax.
        lambda_max: f64,
    },
    /// The dominant eigenvalue is defective: ‖exp(Jt)‖e^{−λmax t} grows without bound.
    #[error(
        "the dominant eigenvalue {lambda_max:.6e} of J is defective (algebraic multiplicity {algebraic}, geometric {geometric}): no finite k at rate λmax"
    )]
    Defective {
        /// λmax.
        lambda_max: f64,
        /// Algebraic multiplicity (eigenvalues within the clustering tolerance).
        algebraic: usize,
        /// Geometric multiplicity (dimension of ker(J − λI)).
        geometric: usize,
    },
    /// ‖exp(Jt)‖e^{−λmax t} overflowed (an extremely non-normal J).
    #[error("‖exp(Jt)‖e^(−λmax t) overflows at t = {t_secs:.3e} s: J is too non-normal for a finite k")]
    Overflow {
        /// Where it overflowed.
        t_secs: f64,
    },
}

/// λmax: the largest real part of the eigenvalues of J.
pub fn lambda_max(j: &DMatrix<f64>) -> f64 {
    crate::linalg::spectral_abscissa(j)
}

/// Real modal matrix V of J (columns: real eigenvectors, and (Re w, Im w) for each complex
/// pair), or `None` if J is (numerically) not diagonalizable.
pub fn real_modal_matrix(j: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    real_modal_decomposition(j).map(|(v, _)| v)
}

/// One diagonal block of the real modal form V⁻¹JV.
#[derive(Debug, Clone, Copy, PartialEq)]
enum ModalBlock {
    /// A real eigenvalue λ: a 1×1 block.
    Real(f64),
    /// A complex pair a ± ib: the 2×2 block [[a, b], [−b, a]] on columns (Re w, Im w).
    Pair(f64, f64),
}

/// [`real_modal_matrix`] with the blocks of V⁻¹JV in column order.
fn real_modal_decomposition(j: &DMatrix<f64>) -> Option<(DMatrix<f64>, Vec<ModalBlock>)> {
    let q = j.nrows();
    let mut blocks = Vec::with_capacity(q);
    let ev = eigenvalues(j);
    let mut cols: Vec<nalgebra::DVector<f64>> = Vec::with_capacity(q);
    let mut i = 0;
    while i < ev.len() {
        let z = ev[i];
        let scale = norm2(j).max(1.0);
        if z.im.abs() <= 1e-12 * scale {
            // Real eigenvalue; count its cluster and take as many kernel vectors.
            let cluster = ev[i..]
                .iter()
                .take_while(|w| (w.re - z.re).abs() <= 1e-9 * scale && w.im.abs() <= 1e-12 * scale)
                .count();
            let m = j - DMatrix::identity(q, q) * z.re;
            let ker = kernel_with_tol(&m, 1e-9 * scale);
            if ker.ncols() < cluster {
                return None;
            }
            for c in 0..cluster {
                let w = ker.column(c).into_owned();
                let nrm = w.norm();
                cols.push(w / nrm.max(f64::MIN_POSITIVE));
                blocks.push(ModalBlock::Real(z.re));
            }
            i += cluster;
        } else if z.im > 0.0 {
            // Complex pair a ± ib: the real embedding [[J − aI, bI], [−bI, J − aI]] has
            // [wr; wi] in its kernel when (J − λI)(wr + i wi) = 0.
            let (a, b) = (z.re, z.im);
            let mut emb = DMatrix::<f64>::zeros(2 * q, 2 * q);
            let jm = j - DMatrix::identity(q, q) * a;
            emb.view_mut((0, 0), (q, q)).copy_from(&jm);
            emb.view_mut((q, q), (q, q)).copy_from(&jm);
            emb.view_mut((0, q), (q, q)).copy_from(&(DMatrix::identity(q, q) * b));
            emb.view_mut((q, 0), (q, q)).copy_from(&(DMatrix::identity(q, q) * -b));
            let ker = kernel_with_tol(&emb, 1e-9 * scale);
            if ker.ncols() < 2 {
                return None;
            }
            let v = ker.column(0);
            let (wr, wi) = (v.rows(0, q).into_owned(), v.rows(q, q).into_owned());
            // One common scale for the pair keeps V⁻¹JV = [[a, b], [−b, a]] a scaled
            // rotation (normal), so that ‖exp(Jt)‖ ≤ κ(V)e^{at} holds; scaling wr and wi
            // separately would make the block non-normal and κ(V) no bound at all.
            let scale = ((wr.norm_squared() + wi.norm_squared()) / 2.0).sqrt();
            if scale > 0.0 {
                cols.push(wr / scale);
                cols.push(wi / scale);
                blocks.push(ModalBlock::Pair(a, b));
            }
            i += 1;
        } else {
            // The conjugate (negative imaginary part) is covered by its partner, wherever
            // the sort placed it.
            i += 1;
        }
    }
    if cols.len() != q {
        return None;
    }
    let v = DMatrix::from_columns(&cols);
    let r = numerical_rank(&v);
    (r.rank == q && cond(&v) <= MODAL_COND_MAX).then_some((v, blocks))
}

fn kernel_with_tol(m: &DMatrix<f64>, tol: f64) -> DMatrix<f64> {
    // Singular vectors for singular values ≤ tol (a looser, eigenvector-oriented tolerance
    // than the strict rank tolerance).
    let n = m.ncols();
    if !crate::linalg::all_finite(m) {
        return DMatrix::zeros(n, 0);
    }
    let Some(svd) = crate::linalg::svd_bounded(m.clone(), false, true) else { return DMatrix::zeros(n, 0) };
    let Some(vt) = svd.v_t else { return DMatrix::zeros(n, 0) };
    let mut idx: Vec<usize> = (0..svd.singular_values.len()).filter(|&i| svd.singular_values[i] <= tol).collect();
    idx.sort_by(|&a, &b| svd.singular_values[a].total_cmp(&svd.singular_values[b]));
    if idx.is_empty() && n > 0 {
        // Always return at least the most singular direction when asked for an eigenvector.
        let (k, _) = svd
            .singular_values
            .iter()
            .enumerate()
            .fold((0, f64::INFINITY), |acc, (i, &s)| if s < acc.1 { (i, s) } else { acc });
        if svd.singular_values[k] <= tol.max(1e-7) {
            idx.push(k);
        }
    }
    let cols: Vec<_> = idx.iter().map(|&i| vt.row(i).transpose()).collect();
    if cols.is_empty() { DMatrix::zeros(n, 0) } else { DMatrix::from_columns(&cols) }
}

/// g(t) = ‖exp(Jt)‖·exp(−λmax t), evaluated many times for one J (SPEC §4, Lemma 4 (18)).
///
/// When J has a real modal decomposition J = V·Λᵣ·V⁻¹ with κ(V) ≤ [`MODAL_COND_MAX`]
/// ([`real_modal_matrix`]), exp((J − λmax I)t) = V·exp((Λᵣ − λmax I)t)·V⁻¹ with the block
/// exponentials in closed form (e^{(λ−λmax)t} for a real λ, e^{(a−λmax)t}·[[cos bt, sin bt],
/// [−sin bt, cos bt]] for a pair a ± ib): two q×q products per t in preallocated buffers
/// instead of a Padé-13 exponential, the same value to ≈ κ(V)·ε relative (test:
/// `modal_evaluation_matches_the_exponential`). Otherwise (defective or ill-conditioned V)
/// every t takes the matrix exponential of (J − λmax I)t.
struct TransientEval {
    lmax: f64,
    path: EvalPath,
}

enum EvalPath {
    Modal { v: DMatrix<f64>, v_inv: DMatrix<f64>, blocks: Vec<ModalBlock>, ve: DMatrix<f64>, m: DMatrix<f64> },
    Expm { shifted: DMatrix<f64> },
}

impl TransientEval {
    fn new(j: &DMatrix<f64>, lmax: f64, modal: Option<(DMatrix<f64>, Vec<ModalBlock>)>) -> Self {
        let q = j.nrows();
        let path = modal
            .and_then(|(v, blocks)| {
                let v_inv = v.clone().try_inverse()?;
                // Use the closed form only if V⁻¹JV is the block form to 1e-11·‖J‖ (the
                // eigenvectors come from kernels found at a looser tolerance).
                let departure = (&v_inv * j * &v - block_form(&blocks, q)?).norm();
                (departure <= 1e-11 * norm2(j).max(f64::MIN_POSITIVE)).then(|| EvalPath::Modal {
                    ve: v.clone(),
                    m: v.clone(),
                    v,
                    v_inv,
                    blocks,
                })
            })
            .unwrap_or_else(|| EvalPath::Expm { shifted: j - DMatrix::<f64>::identity(q, q) * lmax });
        Self { lmax, path }
    }

    fn g(&mut self, t: f64) -> f64 {
        let lmax = self.lmax;
        match &mut self.path {
            EvalPath::Expm { shifted } => {
                // exp((J − λmax I)t) directly: the same quantity without overflowing e^{−λmax t}.
                let v = norm2(&expm(&(&*shifted * t)));
                if v.is_finite() { v } else { f64::INFINITY }
            }
            EvalPath::Modal { v, v_inv, blocks, ve, m } => {
                // ve = V·exp((Λᵣ − λmax I)t), column block by column block.
                let mut c = 0;
                for b in blocks.iter() {
                    match *b {
                        ModalBlock::Real(l) => {
                            let e = ((l - lmax) * t).exp();
                            for r in 0..v.nrows() {
                                ve[(r, c)] = v[(r, c)] * e;
                            }
                            c += 1;
                        }
                        ModalBlock::Pair(a, bb) => {
                            let e = ((a - lmax) * t).exp();
                            let (sn, cs) = (bb * t).sin_cos();
                            for r in 0..v.nrows() {
                                let (x, y) = (v[(r, c)], v[(r, c + 1)]);
                                ve[(r, c)] = e * (cs * x - sn * y);
                                ve[(r, c + 1)] = e * (sn * x + cs * y);
                            }
                            c += 2;
                        }
                    }
                }
                m.gemm(1.0, ve, v_inv, 0.0);
                spectral_norm_small(m)
            }
        }
    }
}

/// The real block-diagonal matrix Λᵣ of `blocks` (`None` if they do not fill q columns).
fn block_form(blocks: &[ModalBlock], q: usize) -> Option<DMatrix<f64>> {
    let mut l = DMatrix::<f64>::zeros(q, q);
    let mut c = 0;
    for b in blocks {
        match *b {
            ModalBlock::Real(x) if c < q => {
                l[(c, c)] = x;
                c += 1;
            }
            ModalBlock::Pair(a, bb) if c + 1 < q => {
                l[(c, c)] = a;
                l[(c + 1, c + 1)] = a;
                l[(c, c + 1)] = bb;
                l[(c + 1, c)] = -bb;
                c += 2;
            }
            _ => return None,
        }
    }
    (c == q).then_some(l)
}

/// ‖M‖₂ of a square matrix; closed form for q ≤ 2 (for M = [[a, b], [c, d]],
/// σ₁ = (√((a+d)² + (c−b)²) + √((a−d)² + (b+c)²))/2, free of cancellation; plain square
/// roots rather than `hypot`, which is several times slower and whose overflow guard is not
/// needed for entries bounded by κ(V) ≤ 10⁴), the SVD beyond.
fn spectral_norm_small(m: &DMatrix<f64>) -> f64 {
    match m.nrows() {
        1 => m[(0, 0)].abs(),
        2 => {
            let (a, b, c, d) = (m[(0, 0)], m[(0, 1)], m[(1, 0)], m[(1, 1)]);
            let (p, q, r, t) = (a + d, c - b, a - d, b + c);
            0.5 * ((p * p + q * q).sqrt() + (r * r + t * t).sqrt())
        }
        _ => norm2(m),
    }
}

/// Grid points of [`transient_constant`] (quadratically spaced on [0, horizon]).
pub const K_GRID_POINTS: usize = 600;

/// Compute k (SPEC §4): the smallest constant with ‖exp(Jt)‖ ≤ k e^{λmax t}, found as the
/// supremum of g on a grid of [`K_GRID_POINTS`] points and refined by golden-section search,
/// times [`K_SAFETY`].
pub fn transient_constant(j: &DMatrix<f64>) -> Result<TransientConstant, TransientError> {
    transient_constant_on_grid(j, K_GRID_POINTS)
}

/// [`transient_constant`] on a grid of `grid_points` (≥ 8) points: coarser grids serve the
/// Route B search, whose final surface is always re-evaluated on the full grid.
pub fn transient_constant_on_grid(j: &DMatrix<f64>, grid_points: usize) -> Result<TransientConstant, TransientError> {
    let q = j.nrows();
    if q == 0 {
        return Ok(TransientConstant {
            k_star: 1.0,
            k: 1.0,
            t_peak_secs: 0.0,
            horizon_secs: 0.0,
            kappa_v: Some(1.0),
            growing_at_horizon: false,
        });
    }
    let lmax = lambda_max(j);
    if !(lmax < 0.0) {
        return Err(TransientError::NotHurwitz { lambda_max: lmax });
    }
    let modal = real_modal_decomposition(j);
    let kappa_v = modal.as_ref().map(|(v, _)| cond(v));
    let has_modal = modal.is_some();
    let mut eval = TransientEval::new(j, lmax, modal);
    // Dominant eigenvalues: within a tolerance relative to |λmax| (not to ‖J‖, which for a
    // strongly non-normal J would merge well-separated eigenvalues).
    let ev = eigenvalues(j);
    let cluster_tol = 1e-8 * lmax.abs();
    let dominant: Vec<_> = ev.iter().filter(|z| (z.re - lmax).abs() <= cluster_tol).collect();
    // Horizon: far past the decay of the non-dominant modes relative to the dominant ones.
    let second = ev.iter().map(|z| z.re).filter(|re| *re < lmax - cluster_tol).fold(f64::NEG_INFINITY, f64::max);
    let gap = if second.is_finite() { lmax - second } else { lmax.abs() };
    let fastest = norm2(j).max(lmax.abs());
    // Every length here is relative to J's own rates, so a change of time unit (J → sJ)
    // scales the horizon by 1/s and leaves k* unchanged.
    let horizon = (40.0 / gap.max(1e-3 * lmax.abs())).max(10.0 / fastest).min(1e6 / lmax.abs());
    let n_grid = grid_points.max(8);
    let mut best = (1.0_f64, 0.0_f64, 0usize);
    let mut vals = Vec::with_capacity(n_grid + 1);
    let tk = |k: usize| horizon * (k as f64 / n_grid as f64).powi(2);
    for k in 0..=n_grid {
        let t = tk(k);
        let v = eval.g(t);
        vals.push(v);
        if v > best.0 {
            best = (v, t, k);
        }
    }
    if !best.0.is_finite() {
        return Err(TransientError::Overflow { t_secs: best.1 });
    }
    // Still growing at the horizon: the maximum over the last 10% of the grid exceeds the
    // maximum before it (a periodic g from a dominant complex pair does not count), and
    // monotonically so over that tail. Only then is J treated as defective.
    let tail_start = n_grid - n_grid / 10;
    let head_max = vals[..tail_start].iter().copied().fold(0.0_f64, f64::max);
    let tail_max = vals[tail_start..].iter().copied().fold(0.0_f64, f64::max);
    let tail_monotone = vals[tail_start..].windows(2).all(|w| w[1] >= w[0]);
    let growing_at_horizon = tail_max > head_max * (1.0 + 1e-6) && tail_monotone;
    if growing_at_horizon && !has_modal {
        let geometric = if dominant.iter().all(|z| z.im == 0.0) {
            null_space_loose(&(j - DMatrix::identity(q, q) * lmax), cluster_tol)
        } else {
            0
        };
        return Err(TransientError::Defective { lambda_max: lmax, algebraic: dominant.len(), geometric });
    }
    // Golden-section refinement between the neighbours of the best grid point.
    let (mut lo, mut hi) = (tk(best.2.saturating_sub(1)), tk((best.2 + 1).min(n_grid)));
    let phi = 0.5 * (5.0_f64.sqrt() - 1.0);
    let golden_iters = if n_grid < K_GRID_POINTS { 20 } else { 60 };
    for _ in 0..golden_iters {
        let a = hi - phi * (hi - lo);
        let b = lo + phi * (hi - lo);
        if eval.g(a) > eval.g(b) {
            hi = b;
        } else {
            lo = a;
        }
        let mid = 0.5 * (lo + hi);
        let v = eval.g(mid);
        if v > best.0 {
            best = (v, mid, best.2);
        }
        if hi - lo < 1e-12 * horizon {
            break;
        }
    }
    Ok(TransientConstant {
        k_star: best.0,
        k: best.0 * K_SAFETY,
        t_peak_secs: best.1,
        horizon_secs: horizon,
        kappa_v,
        growing_at_horizon,
    })
}

/// Dimension of ker M with a looser, eigenvector-oriented tolerance than
/// [`crate::linalg::null_space`]'s strict rank tolerance.
fn null_space_loose(m: &DMatrix<f64>, tol: f64) -> usize {
    // A non-finite M has infinite singular values here (see linalg): dimension 0.
    crate::linalg::singular_values(m).iter().filter(|&&s| s <= tol).count()
}

/// The observer rate λ = λmax + k β ‖Jd‖ of Lemmas 4/5.
pub fn rate(lambda_max: f64, k: f64, beta: f64, jd_norm: f64) -> f64 {
    lambda_max + k * beta * jd_norm
}

/// Smallest β with β = exp(−(λmax + kβ‖Jd‖)·d̄) and λ < 0 (SPEC §4 self-consistency), or
/// `None` if none exists (then no decay rate is consistent with the delay).
pub fn self_consistent_beta(lambda_max: f64, k: f64, jd_norm: f64, delay_max_secs: f64) -> Option<f64> {
    if lambda_max >= 0.0 {
        return None;
    }
    let h = |beta: f64| (-(lambda_max + k * beta * jd_norm) * delay_max_secs).exp();
    if jd_norm * k == 0.0 {
        return Some(h(1.0));
    }
    // Fixed point of h on (0, β_crit) with β_crit where λ(β) = 0; exists iff β_crit > 1.
    let beta_crit = -lambda_max / (k * jd_norm);
    if beta_crit <= 1.0 {
        return None;
    }
    let (mut lo, mut hi) = (0.0_f64, beta_crit);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if mid - h(mid) > 0.0 {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    Some(hi)
}

/// Constant terms of the Case 2 bound dynamics (27).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EtaDynamics {
    /// λ of (18)/(27).
    pub lambda: f64,
    /// k (transient constant).
    pub k: f64,
    /// η(0) = k·e0.
    pub eta0: f64,
    /// Constant forcing kγ(‖W^gD‖‖EW‖ + β2‖W^gDd‖‖EdW‖) (0 in Case 1); the design uses
    /// max(β, ε) for the ‖z_d‖/‖z‖ ratio written β2 here and ε2 in (33).
    pub forcing_const: f64,
    /// Coefficient of ‖σ‖: k‖W^gD‖‖EB‖ (0 in Case 1).
    pub forcing_sigma: f64,
    /// Coefficient of ‖σ_d‖: k‖W^gDd‖‖EdB‖ (0 in Case 1).
    pub forcing_sigma_d: f64,
}

impl EtaDynamics {
    /// η' for the current η, ‖σ‖ and ‖σ_d‖.
    #[inline]
    pub fn derivative(&self, eta: f64, sigma_norm: f64, sigma_d_norm: f64) -> f64 {
        self.lambda * eta + self.forcing_const + self.forcing_sigma * sigma_norm + self.forcing_sigma_d * sigma_d_norm
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::dmatrix;

    #[test]
    fn normal_matrix_has_k_one() {
        // A symmetric (normal) J has ‖exp(Jt)‖ = e^{λmax t} exactly: k* = 1.
        let t = transient_constant(&dmatrix![-1.0, 0.0; 0.0, -3.0]).unwrap();
        assert!((t.k_star - 1.0).abs() < 1e-12);
    }

    #[test]
    fn non_normal_two_by_two_matches_analytic_peak() {
        // J = [[-1, c], [0, -2]]: exp(Jt) = [[e^{-t}, c(e^{-t} - e^{-2t})], [0, e^{-2t}]].
        // g(t) = ‖[[1, c(1 - e^{-t})], [0, e^{-t}]]‖ increases to ‖[[1, c], [0, 0]]‖ = √(1 + c²)
        // as t → ∞ (supremum approached, not attained), so k* → √(1 + c²).
        let c = 3.0;
        let t = transient_constant(&dmatrix![-1.0, c; 0.0, -2.0]).unwrap();
        let expected = (1.0_f64 + c * c).sqrt();
        assert!((t.k_star - expected).abs() < 1e-6 * expected, "k* = {}", t.k_star);
        // κ(V) with V = [[1, -c/1], [0, 1]] normalised columns bounds it from above.
        assert!(t.kappa_v.unwrap() >= t.k_star);
    }

    #[test]
    fn defective_dominant_is_reported() {
        let e = transient_constant(&dmatrix![-1.0, 1.0; 0.0, -1.0]).unwrap_err();
        assert!(matches!(e, TransientError::Defective { .. }), "{e:?}");
        assert!(matches!(transient_constant(&dmatrix![1.0]), Err(TransientError::NotHurwitz { .. })));
    }

    #[test]
    fn self_consistent_beta_solves_fixed_point() {
        let (lmax, k, jd, d) = (-2.0, 1.0, 0.5, 0.3);
        let b = self_consistent_beta(lmax, k, jd, d).unwrap();
        assert!((b - (-(lmax + k * b * jd) * d).exp()).abs() < 1e-12);
        // No consistent β when k‖Jd‖ ≥ |λmax|.
        assert!(self_consistent_beta(-1.0, 1.0, 1.0, 0.3).is_none());
        // No delay coupling: β = e^{-λmax d̄}.
        assert!((self_consistent_beta(-1.0, 1.0, 0.0, 0.5).unwrap() - 0.5f64.exp()).abs() < 1e-15);
    }

    #[test]
    fn kappa_v_bounds_k_star_for_a_complex_pair() {
        // J = [[-1, 5], [-0.2, -1]]: eigenvalues −1 ± i (5·0.2 = 1); non-normal. With V the real
        // modal matrix, V⁻¹JV is a scaled rotation, so ‖exp(Jt)‖ ≤ κ(V)e^{−t}: κ(V) ≥ k*.
        // Here exp(Jt)e^{t} = [[cos t, 5 sin t], [−0.2 sin t, cos t]], whose norm peaks at
        // t = π/2 with value 5: k* = 5 = κ(V) exactly (V = diag(√5, 1/√5) up to scaling).
        let j = dmatrix![-1.0, 5.0; -0.2, -1.0];
        let t = transient_constant(&j).unwrap();
        assert!((t.k_star - 5.0).abs() < 1e-9, "k* = {}", t.k_star);
        let kv = t.kappa_v.unwrap();
        assert!(kv >= t.k_star * (1.0 - 1e-9), "κ(V) = {kv} < k* = {}", t.k_star);
    }

    #[test]
    fn strongly_non_normal_distinct_eigenvalues_are_not_defective() {
        // J = [[-1, c], [0, -2]] with c = 2e6: distinct eigenvalues, k* → √(1 + c²).
        let c = 2e6;
        let t = transient_constant(&dmatrix![-1.0, c; 0.0, -2.0]).unwrap();
        let expected = (1.0_f64 + c * c).sqrt();
        assert!((t.k_star - expected).abs() < 1e-6 * expected, "k* = {}", t.k_star);
    }

    /// The modal evaluation of g(t) equals the Padé exponential's to 1e-12 relative on J with
    /// real, complex and strongly non-normal spectra (J = T Λ T⁻¹ for a chosen T), q = 1…5.
    #[test]
    fn modal_evaluation_matches_the_exponential() {
        let cases: Vec<DMatrix<f64>> = vec![
            nalgebra::dmatrix![-2.0],
            nalgebra::dmatrix![-1.0, 20.0; 0.0, -3.0],
            nalgebra::dmatrix![-0.5, 4.0; -4.0, -0.5],
            nalgebra::dmatrix![-1.0, 5.0, 0.0; -2.0, -1.0, 3.0; 0.0, 0.5, -4.0],
            nalgebra::dmatrix![-0.2, 1.0, 0.0, 0.0; -30.0, -0.2, 9.0, 0.0; 0.0, 0.0, -2.0, 1.0; 1.0, 0.0, 0.0, -5.0],
            DMatrix::from_fn(5, 5, |i, k| if i == k { -1.0 - i as f64 } else { ((i * 7 + k * 3) % 5) as f64 - 2.0 }),
        ];
        for j in cases {
            let lmax = lambda_max(&j);
            assert!(lmax < 0.0, "{j}");
            let modal = real_modal_decomposition(&j);
            assert!(modal.is_some(), "expected a modal decomposition of {j}");
            let mut fast = TransientEval::new(&j, lmax, modal);
            assert!(matches!(fast.path, EvalPath::Modal { .. }), "closed form refused for {j}");
            let mut dense = TransientEval::new(&j, lmax, None);
            for k in 0..200 {
                let t = 0.05 * k as f64;
                let (a, b) = (fast.g(t), dense.g(t));
                assert!((a - b).abs() <= 1e-12 * b.max(1.0), "g({t}) = {a} vs {b} for {j}");
            }
        }
    }
}
