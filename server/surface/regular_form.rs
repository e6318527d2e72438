//! The regular form (6)–(10) for a surface S with SB = I (SPEC §2, paper Section III.A):
//! T = [W B] with W a basis of ker S (Assumption 5: T invertible, its condition number
//! reported), T⁻¹ = [W^g; S] so that SB = I, SW = 0, W^g W = I, W^g B = 0 (6), and the
//! z-dynamics of (10): J = W^g A W, Jd = W^g Ad W.
//!
//! The basis of z (the columns of W) is a free choice that changes k, ‖Jd‖ and ‖W‖ (SPEC §4):
//! [`regular_form`] evaluates an orthonormal basis of ker S, the real modal basis
//! (eigenvectors of J) and, for Route A, its assigned eigenvectors, and keeps the one with
//! the most negative observer rate λ = λmax + kβ‖Jd‖ of Lemma 4 (18), with k the transient
//! constant of ‖exp(Jt)‖ ≤ k e^(λmax t).

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use super::SurfaceError;
use crate::bounds::{self, TransientConstant};
use crate::linalg::{self, cond, norm2, null_space, serde_rows};
use crate::plant::Plant;

/// Which basis of ker S the columns of W are.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Basis {
    /// An orthonormal basis of ker S.
    Orthonormal,
    /// Unit-norm (real) eigenvectors of J: J in real block-diagonal form.
    Modal,
    /// Route A's assigned eigenvectors (the paper's choice).
    Eigenstructure,
}

/// One evaluated basis candidate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BasisCandidate {
    /// Which basis.
    pub basis: Basis,
    /// k (with safety factor), if finite.
    pub k: Option<f64>,
    /// ‖Jd‖ in this basis.
    pub jd_norm: f64,
    /// ‖W‖ in this basis.
    pub w_norm: f64,
    /// λ = λmax + kβ‖Jd‖ (None if k is not finite).
    pub rate: Option<f64>,
}

/// The regular form (6)–(10) in a chosen basis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RegularForm {
    /// W (n × (n−m)).
    #[serde(rename = "W", with = "serde_rows")]
    pub w: DMatrix<f64>,
    /// W^g (first n − m rows of T⁻¹).
    #[serde(rename = "Wg", with = "serde_rows")]
    pub wg: DMatrix<f64>,
    /// J = W^g A W.
    #[serde(rename = "J", with = "serde_rows")]
    pub j: DMatrix<f64>,
    /// Jd = W^g Ad W.
    #[serde(rename = "Jd", with = "serde_rows")]
    pub jd: DMatrix<f64>,
    /// cond(T), T = [W B] (Assumption A5).
    pub t_cond: f64,
    /// ‖T T⁻¹ − I‖ (sanity of the inversion).
    pub t_inverse_residual: f64,
    /// The basis used.
    pub basis: Basis,
    /// Every candidate evaluated.
    pub candidates: Vec<BasisCandidate>,
    /// Transient constant of J in the chosen basis (None if J is not Hurwitz or defective).
    pub transient: Option<TransientConstant>,
    /// Why `transient` is None.
    pub transient_error: Option<String>,
}

/// Build T = [W B] and split T⁻¹ = [W^g; S].
pub(super) fn split_t(
    w: &DMatrix<f64>,
    b: &DMatrix<f64>,
) -> Result<(DMatrix<f64>, DMatrix<f64>, f64, f64), SurfaceError> {
    let n = b.nrows();
    let q = w.ncols();
    let mut t = DMatrix::<f64>::zeros(n, n);
    t.view_mut((0, 0), (n, q)).copy_from(w);
    t.view_mut((0, q), (n, n - q)).copy_from(b);
    let c = cond(&t);
    let inv = t.clone().try_inverse().filter(|_| c.is_finite() && c < 1e14);
    let Some(inv) = inv else {
        return Err(SurfaceError::TSingular {
            cond: c,
            hint: "range W and range B must be complementary; choose another spectrum or surface".into(),
        });
    };
    let resid = (&t * &inv - DMatrix::<f64>::identity(n, n)).norm();
    Ok((inv.rows(0, q).into_owned(), inv.rows(q, n - q).into_owned(), c, resid))
}

/// Evaluate a basis W of ker S: W^g, J, Jd, k and the rate.
fn evaluate_basis(
    plant: &Plant,
    w: DMatrix<f64>,
    basis: Basis,
    beta: f64,
    grid_points: usize,
) -> Result<(RegularForm, BasisCandidate), SurfaceError> {
    let (wg, _s, t_cond, t_resid) = split_t(&w, &plant.b)?;
    let j = &wg * &plant.a * &w;
    let jd = &wg * &plant.ad * &w;
    let jd_norm = norm2(&jd);
    let (transient, transient_error) = match bounds::transient_constant_on_grid(&j, grid_points) {
        Ok(t) => (Some(t), None),
        Err(e) => (None, Some(e.to_string())),
    };
    let k = transient.as_ref().map(|t| t.k);
    let lmax = bounds::lambda_max(&j);
    let rate = k.map(|k| bounds::rate(lmax, k, beta, jd_norm));
    let cand = BasisCandidate { basis, k, jd_norm, w_norm: norm2(&w), rate };
    Ok((
        RegularForm {
            w,
            wg,
            j,
            jd,
            t_cond,
            t_inverse_residual: t_resid,
            basis,
            candidates: Vec::new(),
            transient,
            transient_error,
        },
        cand,
    ))
}

/// The regular form for a given S (SB = I): evaluate the orthonormal and modal bases of
/// ker S (plus `extra`, e.g. Route A's eigenvectors) and keep the most negative rate.
pub fn regular_form(
    plant: &Plant,
    s: &DMatrix<f64>,
    beta: f64,
    extra: Option<(DMatrix<f64>, Basis)>,
) -> Result<RegularForm, SurfaceError> {
    regular_form_on_grid(plant, s, beta, extra, bounds::K_GRID_POINTS)
}

/// Route B's search objective evaluates k on this coarser grid (the final surface is
/// re-evaluated with [`bounds::K_GRID_POINTS`]).
const SEARCH_GRID_POINTS: usize = 96;

/// [`regular_form`] with k on Route B's coarse search grid (for searches; a chosen surface is
/// re-evaluated with [`regular_form`]).
pub fn regular_form_coarse(plant: &Plant, s: &DMatrix<f64>, beta: f64) -> Result<RegularForm, SurfaceError> {
    regular_form_on_grid(plant, s, beta, None, SEARCH_GRID_POINTS)
}

fn regular_form_on_grid(
    plant: &Plant,
    s: &DMatrix<f64>,
    beta: f64,
    extra: Option<(DMatrix<f64>, Basis)>,
    grid: usize,
) -> Result<RegularForm, SurfaceError> {
    let w0 = null_space(s);
    let q = plant.n() - plant.m();
    if w0.ncols() != q {
        return Err(SurfaceError::RankDeficient {
            field: "surface".into(),
            what: "S".into(),
            rank: plant.n() - w0.ncols(),
            needed: plant.m(),
            smallest: linalg::singular_values(s).last().copied().unwrap_or(0.0),
            hint: "S must have full row rank m".into(),
        });
    }
    let mut forms = Vec::new();
    if let Some((w, basis)) = extra {
        forms.push(evaluate_basis(plant, w, basis, beta, grid)?);
    } else {
        forms.push(evaluate_basis(plant, w0.clone(), Basis::Orthonormal, beta, grid)?);
    }
    // Modal basis: W V with V the real modal matrix of J in the first basis.
    let first_j = forms[0].0.j.clone();
    if let Some(v) = bounds::real_modal_matrix(&first_j) {
        let w_modal = &forms[0].0.w * v;
        if let Ok(f) = evaluate_basis(plant, w_modal, Basis::Modal, beta, grid) {
            forms.push(f);
        }
    }
    if forms[0].1.basis != Basis::Orthonormal {
        if let Ok(f) = evaluate_basis(plant, w0, Basis::Orthonormal, beta, grid) {
            forms.push(f);
        }
    }
    let candidates: Vec<BasisCandidate> = forms.iter().map(|(_, c)| c.clone()).collect();
    // Keep the most negative rate; rates equal to a relative 1e-9 (e.g. ‖Jd‖ = 0, where
    // every basis has rate λmax) are decided by the smaller k (it scales η(0) and the
    // Case 2 forcing), then the smaller ‖W‖. Forms without a finite rate rank last.
    let better = |a: &BasisCandidate, b: &BasisCandidate| -> std::cmp::Ordering {
        let (ra, rb) = (a.rate.unwrap_or(f64::INFINITY), b.rate.unwrap_or(f64::INFINITY));
        let tie = ra.is_finite() && rb.is_finite() && (ra - rb).abs() <= 1e-9 * ra.abs().max(rb.abs()).max(1.0);
        if !tie {
            return ra.total_cmp(&rb);
        }
        let (ka, kb) = (a.k.unwrap_or(f64::INFINITY), b.k.unwrap_or(f64::INFINITY));
        ka.total_cmp(&kb).then(a.w_norm.total_cmp(&b.w_norm))
    };
    let best = forms.into_iter().min_by(|(_, a), (_, b)| better(a, b));
    let Some((mut form, _)) = best else {
        return Err(SurfaceError::TSingular { cond: f64::INFINITY, hint: "no basis of ker S".into() });
    };
    form.candidates = candidates;
    Ok(form)
}
