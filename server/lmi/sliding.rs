//! Sliding-mode stability certificates (SPEC §6): the paper's Theorem 3 with LMI (37)
//! corrected, and the rigorous delay-independent Lyapunov–Krasovskii condition (38).
//!
//! The sliding motion is z' = (Ā + D̄ΣĒ) z + (Ād + D̄dΣdĒd) z(t − d(t)), ‖Σ‖, ‖Σd‖ ≤ 1, with
//! Ā = J, Ād = Jd, D̄ = W^gD, D̄d = W^gDd, Ē = EW, Ēd = EdW ([`SlidingData`]). An uncertainty
//! pair is **absent** when D̄ has no columns or Ē has no rows (then D̄ΣĒ = 0 identically) and
//! its blocks and multiplier are left out of the LMI (exact, not an approximation).
//!
//! ## (37), corrected — Razumikhin-type, paper's Theorem 3
//!
//! The proof ends in (46): Π + φĒᵀĒ + μ2φ1dĒdᵀĒd + φ⁻¹HD̄D̄ᵀH + φ1d⁻¹HD̄dD̄dᵀH < 0 with
//! Π = ĀᵀH + HĀ + φ2d⁻¹H + μ1φ2dĀdᵀHĀd. By a Schur complement that is
//!
//! ```text
//!   [ Π + φĒᵀĒ + μ2φ1dĒdᵀĒd   HD̄    HD̄d  ]
//!   [ D̄ᵀH                    −φI     0    ]  < 0,   H ≻ 0, φ > 0, φ1d > 0,
//!   [ D̄dᵀH                    0    −φ1dI  ]
//! ```
//!
//! linear in (H, φ, φ1d) for fixed (φ2d, μ1, μ2). μ1, μ2 > 1 are the user's Razumikhin
//! constants; φ2d has the unit of time (φ2d⁻¹H stands beside ĀᵀH), so it is searched on a
//! log grid *relative to the data's time scale* T = 1/max(‖Ā‖, ‖Ād‖, ‖D̄‖‖Ē‖, ‖D̄d‖‖Ēd‖):
//! φ2d ∈ T·[[`LmiSettings::phi2d_min`], [`LmiSettings::phi2d_max`]]
//! ([`LmiSettings::phi2d_grid_points`] points), then refined by a golden-section search on
//! log φ2d around the best grid point, maximising the margin. A change of the time unit
//! moves T and the grid with it, so the search finds the same certificate.
//! The printed (37) has −φ⁻¹I and −(μ2φ1d)⁻¹I against the Ē, Ēd blocks and −φ⁻¹I, −φ1d⁻¹I
//! against the HD̄, HD̄d blocks; its Schur complement gives φHD̄D̄ᵀH and φ1dHD̄dD̄dᵀH, which
//! contradicts (46). The studio solves the form above.
//!
//! ## (38) — delay-independent Lyapunov–Krasovskii (beyond the paper)
//!
//! V = zᵀHz + ∫_{t−d(t)}^{t} zᵀQz ds, |d'| ≤ τD < 1, S-procedure on w = ΣĒz, w_d = ΣdĒd z_d:
//!
//! ```text
//!   [ ĀᵀH + HĀ + Q + φĒᵀĒ   HĀd                    HD̄    HD̄d  ]
//!   [ ĀdᵀH                  −(1 − τD)Q + φdĒdᵀĒd     0      0   ]  < 0,   H, Q ≻ 0, φ, φd > 0.
//!   [ D̄ᵀH                   0                      −φI     0   ]
//!   [ D̄dᵀH                  0                       0    −φdI  ]
//! ```

use std::collections::BTreeMap;

use nalgebra::DMatrix;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::certificate::{LmiResult, solve_and_certify};
use super::criteria::{finite, shaped, square, tau};
use super::model::{Affine, BlockLmi, LmiProblem};
use super::solve::{LmiSettings, LmiStatus};
use crate::linalg::{eigenvalue_error_bound, norm2, spectral_abscissa};

/// Data of the sliding motion (SPEC §6). `d` is (n−m)×qa (qa may be 0), `e` is qb×(n−m)
/// (qb may be 0); likewise `dd`, `ed`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SlidingData {
    /// Ā = J.
    #[serde(with = "crate::linalg::serde_rows")]
    pub a: DMatrix<f64>,
    /// Ād = Jd.
    #[serde(with = "crate::linalg::serde_rows")]
    pub ad: DMatrix<f64>,
    /// D̄ = W^g D.
    #[serde(with = "crate::linalg::serde_rows")]
    pub d: DMatrix<f64>,
    /// D̄d = W^g Dd.
    #[serde(with = "crate::linalg::serde_rows")]
    pub dd: DMatrix<f64>,
    /// Ē = E W.
    #[serde(with = "crate::linalg::serde_rows")]
    pub e: DMatrix<f64>,
    /// Ēd = Ed W.
    #[serde(with = "crate::linalg::serde_rows")]
    pub ed: DMatrix<f64>,
}

impl SlidingData {
    /// Nominal data (no uncertainty): D̄, D̄d r×0, Ē, Ēd 0×r.
    pub fn nominal(a: DMatrix<f64>, ad: DMatrix<f64>) -> Self {
        let r = a.nrows();
        Self {
            a,
            ad,
            d: DMatrix::zeros(r, 0),
            dd: DMatrix::zeros(r, 0),
            e: DMatrix::zeros(0, r),
            ed: DMatrix::zeros(0, r),
        }
    }
}

/// Validated view: r, and whether each uncertainty pair is present.
struct Checked {
    r: usize,
    unc: bool,
    unc_d: bool,
    notes: Vec<String>,
}

fn check(data: &SlidingData) -> Result<Checked, String> {
    let r = square("a (Ā = J)", &data.a)?;
    shaped("ad (Ād = Jd)", &data.ad, r, r)?;
    let mut notes = Vec::new();
    let mut pair = |dn: &str, d: &DMatrix<f64>, en: &str, e: &DMatrix<f64>| -> Result<bool, String> {
        if d.ncols() > 0 {
            shaped(dn, d, r, d.ncols())?;
        } else {
            finite(dn, d)?;
        }
        if e.nrows() > 0 {
            shaped(en, e, e.nrows(), r)?;
        } else {
            finite(en, e)?;
        }
        let present = d.ncols() > 0 && e.nrows() > 0;
        if !present && (d.ncols() > 0 || e.nrows() > 0) {
            notes.push(format!(
                "{dn} is {}×{} and {en} is {}×{}: the uncertainty term is identically zero and is left out",
                d.nrows(),
                d.ncols(),
                e.nrows(),
                e.ncols()
            ));
        }
        Ok(present)
    };
    let unc = pair("d (D̄)", &data.d, "e (Ē)", &data.e)?;
    let unc_d = pair("dd (D̄d)", &data.dd, "ed (Ēd)", &data.ed)?;
    Ok(Checked { r, unc, unc_d, notes })
}

/// The printed (37) and why it is corrected.
pub const PAPER_37: &str = "paper's printed (37): [Π, Ēᵀ, Ēdᵀ, HD̄, HD̄d; Ē, −φ⁻¹I, 0, 0, 0; Ēd, 0, −(μ2φ1d)⁻¹I, 0, 0; \
D̄ᵀH, 0, 0, −φ⁻¹I, 0; D̄dᵀH, 0, 0, 0, −φ1d⁻¹I] < 0 — its Schur complement gives φHD̄D̄ᵀH + φ1dHD̄dD̄dᵀH, \
contradicting the proof's (46) which needs φ⁻¹HD̄D̄ᵀH + φ1d⁻¹HD̄dD̄dᵀH; solved instead (SPEC §6): \
[Π + φĒᵀĒ + μ2φ1dĒdᵀĒd, HD̄, HD̄d; D̄ᵀH, −φI, 0; D̄dᵀH, 0, −φ1dI] < 0, Π = ĀᵀH + HĀ + φ2d⁻¹H + μ1φ2dĀdᵀHĀd";

fn paper_problem(data: &SlidingData, c: &Checked, mu1: f64, mu2: f64, phi2d: f64) -> LmiProblem {
    let r = c.r;
    let mut p = LmiProblem::new();
    let h = p.sym_pd("H", r);
    let qa = if c.unc { data.d.ncols() } else { 0 };
    let qd = if c.unc_d { data.dd.ncols() } else { 0 };
    let mut l = BlockLmi::new("(37) corrected", vec![r, qa, qd]);
    let pi = Affine::x_a(h, &data.a).he()
        + Affine::var(h).scale(1.0 / phi2d)
        + Affine::lxr(&data.ad.transpose(), h, &data.ad).scale(mu1 * phi2d);
    l.add(0, 0, pi);
    if c.unc {
        let phi = p.scalar_pos("phi");
        l.add(0, 0, Affine::scalar(phi, &(data.e.transpose() * &data.e)));
        l.add(1, 0, Affine::lxr(&data.d.transpose(), h, &DMatrix::identity(r, r)));
        l.add(1, 1, Affine::scalar_eye(phi, qa).scale(-1.0));
    }
    if c.unc_d {
        let phi1d = p.scalar_pos("phi1d");
        l.add(0, 0, Affine::scalar(phi1d, &(data.ed.transpose() * &data.ed)).scale(mu2));
        l.add(2, 0, Affine::lxr(&data.dd.transpose(), h, &DMatrix::identity(r, r)));
        l.add(2, 2, Affine::scalar_eye(phi1d, qd).scale(-1.0));
    }
    p.add_lmi(l);
    p
}

/// The data's time scale T = 1/max(‖Ā‖, ‖Ād‖, ‖D̄‖‖Ē‖, ‖D̄d‖‖Ēd‖) (1 when all vanish).
fn time_scale(data: &SlidingData) -> f64 {
    let nrm = |m: &DMatrix<f64>| if m.is_empty() { 0.0 } else { norm2(m) };
    let rate = nrm(&data.a).max(nrm(&data.ad)).max(nrm(&data.d) * nrm(&data.e)).max(nrm(&data.dd) * nrm(&data.ed));
    if rate > 0.0 && rate.is_finite() { 1.0 / rate } else { 1.0 }
}

/// Grid points of the φ2d scan solved together (a fixed number, so that where the scan ends
/// does not depend on the thread count).
const PHI2D_CHUNK: usize = 4;

/// A φ2d whose margin is within this of the program's cap t ≤ 1 ends the φ2d search: the
/// interior-point method stops within its tolerance (10⁻⁸) of the optimum, so a margin at the
/// cap reads 1 − O(10⁻⁸).
const MARGIN_CAP_SLACK: f64 = 1e-6;

/// The necessary condition of (37) on φ2d. Every term of its (1,1) block other than
/// ĀᵀH + HĀ + φ2d⁻¹H is positive semidefinite for H ≻ 0, φ, φ1d > 0 (μ1φ2dĀdᵀHĀd, φĒᵀĒ,
/// μ2φ1dĒdᵀĒd), and a negative definite matrix has negative definite diagonal blocks, so (37)
/// needs (Ā + I/(2φ2d))ᵀH + H(Ā + I/(2φ2d)) ≺ 0 with H ≻ 0: Ā + I/(2φ2d) Hurwitz, i.e.
/// α(Ā) < −1/(2φ2d) (Lyapunov). Where it fails, the strict LMI is infeasible and the margin
/// program's optimum is t* = 0 exactly (it is homogeneous: all variables 0 and t = 0 is a
/// point of it). The computed α is trusted only to [`eigenvalue_error_bound`] δ: a φ2d is
/// excluded when α − δ ≥ −1/(2φ2d), so an exclusion is a proof given the backward-error
/// constant η = 10n²ε that bound assumes for the Schur form (a generous multiple of the
/// textbook O(n²)·ε), never a rounding of α.
struct Phi2dExclusion {
    /// The computed spectral abscissa α(Ā) (1/s).
    alpha: f64,
    /// δ of [`eigenvalue_error_bound`] (1/s).
    err: f64,
}

impl Phi2dExclusion {
    fn of(a: &DMatrix<f64>) -> Self {
        Self { alpha: spectral_abscissa(a), err: eigenvalue_error_bound(a) }
    }

    /// α − δ + 1/(2φ2d): (37) is infeasible at φ2d (seconds) when this is ≥ 0.
    fn margin(&self, phi2d_secs: f64) -> f64 {
        self.alpha - self.err + 0.5 / phi2d_secs
    }

    fn excludes(&self, phi2d_secs: f64) -> bool {
        self.margin(phi2d_secs) >= 0.0
    }

    fn note(&self, grid: usize, refine: u32, npts: usize, all: bool) -> String {
        let bound = if self.alpha - self.err >= 0.0 {
            "at every φ2d > 0".to_string()
        } else {
            format!("for every φ2d ≤ {:.6e} s", 0.5 / (self.err - self.alpha))
        };
        format!(
            "{grid} of the {npts} grid points and {refine} refinement points not solved: (37) needs J + I/(2φ2d) Hurwitz (its (1,1) block is at least (J + I/(2φ2d))ᵀH + H(J + I/(2φ2d))), and α(J) − δ ≥ −1/(2φ2d) {bound} (α(J) = {:.6e}, eigenvalue error bound δ = {:.1e}), so t* = 0 there",
            self.alpha, self.err,
        ) + if all { "; the largest grid φ2d, excluded too, was solved for the reported result" } else { "" }
    }
}

fn score(r: &LmiResult) -> f64 {
    if matches!(r.status, LmiStatus::Solved | LmiStatus::AlmostSolved) && r.margin.is_finite() {
        r.margin
    } else {
        f64::NEG_INFINITY
    }
}

/// Theorem 3 / LMI (37), corrected (see the module doc), with the φ2d search. Params:
/// `phi2d` (chosen), `mu1`, `mu2`, `solves`. Variables `H`, `phi`, `phi1d` (the scalars only
/// when the corresponding uncertainty is present).
pub fn sliding_paper(data: &SlidingData, mu1: f64, mu2: f64, settings: &LmiSettings) -> LmiResult {
    const NAME: &str = "sliding_paper_37_corrected";
    let invalid = |e: String| {
        let mut r = LmiResult::invalid(NAME, e);
        r.notes.push(PAPER_37.into());
        r
    };
    let c = match check(data) {
        Ok(c) => c,
        Err(e) => return invalid(e),
    };
    for (name, mu) in [("mu1", mu1), ("mu2", mu2)] {
        if !(mu.is_finite() && mu > 1.0) {
            return invalid(format!("{name} must be finite and > 1 (Theorem 3), got {mu}"));
        }
    }
    if let Err(e) = settings.validate() {
        return invalid(e.to_string());
    }
    let mut solves = 0u32;
    let mut iterations = 0u32;
    let mut solve_ms = 0.0;
    let t_scale = time_scale(data);
    let solve_at =
        |phi2d_rel: f64| solve_and_certify(NAME, &paper_problem(data, &c, mu1, mu2, phi2d_rel * t_scale), settings);
    let mut count = |r: &LmiResult| {
        solves += 1;
        iterations = iterations.saturating_add(r.iterations);
        solve_ms += r.solve_ms;
    };
    let (lo, hi) = (settings.phi2d_min.ln(), settings.phi2d_max.ln());
    let npts = settings.phi2d_grid_points;
    let grid: Vec<f64> =
        (0..npts).map(|k| if npts == 1 { lo } else { lo + (hi - lo) * k as f64 / (npts - 1) as f64 }).collect();
    // The grid points where (37) cannot be feasible ([`Phi2dExclusion`]) are not solved: t* = 0
    // there exactly. If every point is excluded, the largest φ2d (the nearest to the
    // condition) is still solved, so that the reported verdict and margin come from a solve.
    let exclusion = Phi2dExclusion::of(&data.a);
    let excluded = |u: f64| exclusion.excludes(u.exp() * t_scale);
    let mut kept: Vec<usize> = (0..npts).filter(|&k| !excluded(grid[k])).collect();
    let all_excluded = kept.is_empty();
    if all_excluded {
        kept.push(npts - 1);
    }
    let skipped_grid = npts - kept.len();
    // The kept points are solved on rayon's pool, [`PHI2D_CHUNK`] at a time, read back in
    // grid order, so the choice below (and the whole result) does not depend on the thread
    // count. The scan ends with the chunk in which a point reaches the margin program's cap
    // t ≤ 1: no φ2d can give more.
    let mut best: Option<(f64, f64, LmiResult)> = None; // (score, u, result)
    let mut best_k = 0;
    for chunk in kept.chunks(PHI2D_CHUNK) {
        let scan: Vec<LmiResult> = chunk.par_iter().map(|&k| solve_at(grid[k].exp())).collect();
        for (&k, r) in chunk.iter().zip(scan) {
            count(&r);
            let s = score(&r);
            if best.as_ref().is_none_or(|b| s > b.0) {
                best = Some((s, grid[k], r));
                best_k = k;
            }
        }
        if best.as_ref().is_some_and(|b| b.0 >= 1.0 - MARGIN_CAP_SLACK) {
            break;
        }
    }
    let mut skipped_refine = 0u32;
    // An excluded refinement point is not solved either: its t* = 0 can never be the best.
    let mut eval = |phi2d_rel: f64| {
        if exclusion.excludes(phi2d_rel * t_scale) {
            skipped_refine += 1;
            return None;
        }
        let r = solve_at(phi2d_rel);
        count(&r);
        Some(r)
    };
    // Golden-section refinement on u = ln φ2d in the bracket around the best grid point —
    // unless the grid already reached the margin program's cap t ≤ 1 ([`super::solve`]):
    // no φ2d can give more, and the refinement would only trade rounding.
    let at_cap = best.as_ref().is_some_and(|b| b.0 >= 1.0 - MARGIN_CAP_SLACK);
    if npts >= 2 && settings.phi2d_refine_iters > 0 && !at_cap {
        let (mut a, mut b) = (grid[best_k.saturating_sub(1)], grid[(best_k + 1).min(npts - 1)]);
        let g = (5f64.sqrt() - 1.0) / 2.0;
        let mut x1 = b - g * (b - a);
        let mut x2 = a + g * (b - a);
        let mut r1 = eval(x1.exp());
        let mut r2 = eval(x2.exp());
        let score_of = |r: &Option<LmiResult>| r.as_ref().map_or(f64::NEG_INFINITY, score);
        for _ in 0..settings.phi2d_refine_iters {
            let (s1, s2) = (score_of(&r1), score_of(&r2));
            for (s, u, r) in [(s1, x1, &r1), (s2, x2, &r2)] {
                if let Some(r) = r.as_ref().filter(|_| best.as_ref().is_none_or(|bb| s > bb.0)) {
                    best = Some((s, u, r.clone()));
                }
            }
            if s1 >= s2 {
                b = x2;
                x2 = x1;
                r2 = r1;
                x1 = b - g * (b - a);
                r1 = eval(x1.exp());
            } else {
                a = x1;
                x1 = x2;
                r1 = r2;
                x2 = a + g * (b - a);
                r2 = eval(x2.exp());
            }
        }
        for (u, r) in [(x1, r1), (x2, r2)] {
            let s = score_of(&r);
            if let Some(r) = r.filter(|_| best.as_ref().is_none_or(|bb| s > bb.0)) {
                best = Some((s, u, r));
            }
        }
    }
    let Some((_, u, mut r)) = best else {
        return invalid("φ2d search evaluated no point".into());
    };
    r.notes.splice(0..0, c.notes);
    r.notes.push(PAPER_37.into());
    r.notes.push(format!(
        "φ2d searched on a log grid T·[{:.1e}, {:.1e}] ({} points, data time scale T = {:.4e} s) then {}; best φ2d = {:.6e} s",
        settings.phi2d_min,
        settings.phi2d_max,
        npts,
        t_scale,
        if at_cap {
            format!("ended at grid point {} of {npts}, whose margin reaches the program's cap t = 1 (not refined)", best_k + 1)
        } else {
            "golden-section refined".to_string()
        },
        u.exp() * t_scale
    ));
    if skipped_grid + skipped_refine as usize > 0 {
        r.notes.push(exclusion.note(skipped_grid, skipped_refine, npts, all_excluded));
    }
    r.iterations = iterations;
    r.solve_ms = solve_ms;
    let mut params = BTreeMap::new();
    params.insert("phi2d".into(), u.exp() * t_scale);
    params.insert("time_scale_secs".into(), t_scale);
    params.insert("mu1".into(), mu1);
    params.insert("mu2".into(), mu2);
    params.insert("solves".into(), solves as f64);
    params.insert("phi2d_skipped".into(), (skipped_grid + skipped_refine as usize) as f64);
    r.params = params;
    r
}

/// Delay-independent LK condition (38) for the uncertain sliding motion (see the module
/// doc). Variables `H`, `Q`, `phi`, `phi_d` (scalars only when the uncertainty is present).
pub fn sliding_lk_delay_independent(data: &SlidingData, tau_d: f64, settings: &LmiSettings) -> LmiResult {
    const NAME: &str = "sliding_lk_delay_independent";
    let c = match check(data) {
        Ok(c) => c,
        Err(e) => return LmiResult::invalid(NAME, e),
    };
    if let Err(e) = tau(tau_d) {
        return LmiResult::invalid(NAME, e);
    }
    let r = c.r;
    let eye = DMatrix::identity(r, r);
    let mut p = LmiProblem::new();
    let h = p.sym_pd("H", r);
    let q = p.sym_pd("Q", r);
    let qa = if c.unc { data.d.ncols() } else { 0 };
    let qd = if c.unc_d { data.dd.ncols() } else { 0 };
    let mut l = BlockLmi::new("(38) delay-independent LK", vec![r, r, qa, qd]);
    l.add(0, 0, Affine::x_a(h, &data.a).he() + Affine::var(q));
    l.add(1, 0, Affine::at_x(&data.ad, h));
    l.add(1, 1, Affine::var(q).scale(-(1.0 - tau_d)));
    if c.unc {
        let phi = p.scalar_pos("phi");
        l.add(0, 0, Affine::scalar(phi, &(data.e.transpose() * &data.e)));
        l.add(2, 0, Affine::lxr(&data.d.transpose(), h, &eye));
        l.add(2, 2, Affine::scalar_eye(phi, qa).scale(-1.0));
    }
    if c.unc_d {
        let phi_d = p.scalar_pos("phi_d");
        l.add(1, 1, Affine::scalar(phi_d, &(data.ed.transpose() * &data.ed)));
        l.add(3, 0, Affine::lxr(&data.dd.transpose(), h, &eye));
        l.add(3, 3, Affine::scalar_eye(phi_d, qd).scale(-1.0));
    }
    p.add_lmi(l);
    let mut res = solve_and_certify(NAME, &p, settings);
    res.notes.splice(0..0, c.notes);
    res.notes.push(
        "V = zᵀHz + ∫_{t−d(t)}^{t} zᵀQz ds with the S-procedure on ‖Σ‖, ‖Σd‖ ≤ 1: certifies every delay with |d'| ≤ τD, no Razumikhin constants".into(),
    );
    res.params.insert("tau_d".into(), tau_d);
    res
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::dmatrix;

    fn scalar(a: f64, b: f64) -> SlidingData {
        SlidingData::nominal(dmatrix![-a], dmatrix![b])
    }

    #[test]
    fn lk_without_uncertainty_has_the_exact_scalar_boundary() {
        let s = LmiSettings::default();
        let ok = sliding_lk_delay_independent(&scalar(2.0, 1.8), 0.0, &s);
        assert!(ok.is_feasible(), "{ok:?}");
        // [−4H + Q, 1.8H; 1.8H, −Q] ≺ 0 by hand: (1,1) < 0 and determinant > 0.
        let (h, q) = (ok.variables["H"].as_matrix().unwrap()[(0, 0)], ok.variables["Q"].as_matrix().unwrap()[(0, 0)]);
        assert!(
            h > 0.0 && q > 0.0 && -4.0 * h + q < 0.0 && (-4.0 * h + q) * -q - (1.8 * h).powi(2) > 0.0,
            "H = {h}, Q = {q}"
        );
        let bad = sliding_lk_delay_independent(&scalar(2.0, 2.2), 0.0, &s);
        assert!(bad.is_infeasible(), "{bad:?}");
        assert!(!ok.variables.contains_key("phi"));
    }

    /// z' = (−a + Σε) z with |Σ| ≤ 1 is robustly stable iff ε < a; the S-procedure LMI is
    /// lossless here (min over φ of φε² + h²/φ is 2hε), so the boundary is exact.
    #[test]
    fn lk_with_uncertainty_has_the_exact_robust_boundary() {
        let s = LmiSettings::default();
        let mk = |eps: f64| SlidingData {
            a: dmatrix![-1.0],
            ad: dmatrix![0.0],
            d: dmatrix![1.0],
            dd: DMatrix::zeros(1, 0),
            e: dmatrix![eps],
            ed: DMatrix::zeros(0, 1),
        };
        let ok = sliding_lk_delay_independent(&mk(0.9), 0.0, &s);
        assert!(ok.is_feasible(), "{ok:?}");
        assert!(ok.variables.contains_key("phi"));
        assert!(sliding_lk_delay_independent(&mk(1.1), 0.0, &s).is_infeasible());
        // Delayed uncertainty on a delay-free nominal: z' = −z + Σd ε z(t − d): |ε| < 1.
        let mkd = |eps: f64| SlidingData {
            a: dmatrix![-1.0],
            ad: dmatrix![0.0],
            d: DMatrix::zeros(1, 0),
            dd: dmatrix![1.0],
            e: DMatrix::zeros(0, 1),
            ed: dmatrix![eps],
        };
        assert!(sliding_lk_delay_independent(&mkd(0.9), 0.0, &s).is_feasible());
        assert!(sliding_lk_delay_independent(&mkd(1.1), 0.0, &s).is_infeasible());
    }

    /// Scalar, no uncertainty: (37) reads −2a + 1/φ2d + μ1φ2d b² < 0 (divided by H); the best
    /// φ2d is 1/(|b|√μ1) and the boundary is |b|√μ1 < a.
    #[test]
    fn paper_37_scalar_boundary_and_phi2d() {
        let s = LmiSettings::default();
        let mu1 = 1.1;
        let ok = sliding_paper(&scalar(1.0, 0.9), mu1, 1.1, &s);
        assert!(ok.is_feasible(), "{ok:?}");
        let phi = ok.params["phi2d"];
        let expect = 1.0 / (0.9 * mu1.sqrt());
        assert!((phi / expect - 1.0).abs() < 0.05, "φ2d = {phi}, expected {expect}");
        // Unscaled margin at the optimum (H = 1): 2a − 2|b|√μ1. The equilibration
        // (lmi::scaling) fits d²c to the terms HA, AᵀH (size a each), H/φ2d and μ1φ2d b² H:
        // d²c = 1/(a·a·(1/φ2d)·μ1φ2d b²)^(1/4) = (a²μ1b²)^(−1/4), independent of φ2d, so the
        // reported (relative) margin is (2a − 2|b|√μ1)/(a²μ1b²)^(1/4) (with Ĥ = 1 < the bound).
        let t = (2.0 - 2.0 * 0.9 * mu1.sqrt()) / (mu1 * 0.81f64).powf(0.25);
        assert!((ok.margin - t).abs() < 1e-3, "t* = {}, expected {t}", ok.margin);
        // a = 1: (37) needs 1/φ2d < 2a (module doc of Phi2dExclusion; here by hand: the LHS
        // is ≥ μ1φ2d b² ≥ 0 once 1/φ2d ≥ 2a), so the grid points 10^(−3 + k/4) ≤ 0.5 s,
        // k = 0..=10, are not solved: 11 of 25; the refinement bracket [10^−0.25, 10^0.25]
        // around the best grid point 1 s lies above 0.5 s.
        assert_eq!(ok.params["phi2d_skipped"], 11.0);
        assert_eq!(ok.params["solves"], (25 - 11 + 2 + s.phi2d_refine_iters) as f64);
        assert!(ok.notes.iter().any(|n| n.contains("11 of the 25 grid points")), "{:?}", ok.notes);
        let bad = sliding_paper(&scalar(1.0, 0.97), mu1, 1.1, &s);
        assert!(bad.is_infeasible(), "{bad:?}");
        assert!(ok.notes.iter().any(|n| n.contains("printed (37)")));
    }

    /// With |b| ≪ a the unscaled margin above, (2a − 2|b|√μ1)/(a²μ1b²)^(1/4), is far beyond
    /// the program's cap (a = 1, b = 0.01, μ1 = 1.1: 19.3 > 1), so a grid point reaches the
    /// cap t = 1 and the φ2d search ends with the chunk of 4 grid points it is in (fewer than
    /// the 25 grid points, no refinement).
    #[test]
    fn paper_37_at_the_margin_cap_ends_with_the_grid() {
        let s = LmiSettings::default();
        let mu1: f64 = 1.1;
        assert!((2.0 - 2.0 * 0.01 * mu1.sqrt()) / (mu1 * 1e-4f64).powf(0.25) > 19.0);
        let r = sliding_paper(&scalar(1.0, 0.01), mu1, 1.1, &s);
        assert!(r.is_feasible(), "{r:?}");
        assert!(r.margin >= 1.0 - MARGIN_CAP_SLACK && r.margin <= 1.0 + 1e-9, "t* = {}", r.margin);
        let solves = r.params["solves"] as usize;
        assert!(solves < s.phi2d_grid_points && solves % PHI2D_CHUNK == 0, "{solves} solves");
        assert!(r.notes.iter().any(|n| n.contains("(not refined)")), "{:?}", r.notes);
        // Below the cap the refinement runs: the 14 grid points above 1/(2a) = 0.5 s, 2 + 12
        // golden-section solves.
        let below = sliding_paper(&scalar(1.0, 0.9), mu1, 1.1, &s);
        assert!(below.margin < 0.5);
        assert_eq!(below.params["solves"], (14 + 2 + s.phi2d_refine_iters) as f64);
    }

    /// The excluded φ2d are infeasible, checked by solving them: the scalar (37) at φ2d ≤ 1/(2a)
    /// (by hand, its LHS −2a + 1/φ2d + μ1φ2d b² is ≥ 0 there), and the Jordan block
    /// J = [−1 1; 0 −1] (α = −1 exactly, computed to ≈ √ε). With J = 0 every φ2d > 0 is
    /// excluded: one solve, infeasible, for the report.
    #[test]
    fn paper_37_skips_only_provably_infeasible_phi2d() {
        let s = LmiSettings::default();
        let data = scalar(1.0, 0.9);
        let c = check(&data).expect("data");
        let ex = Phi2dExclusion::of(&data.a);
        assert!(ex.excludes(0.5 - 1e-6) && !ex.excludes(0.5 + 1e-6));
        for phi in [1e-3, 0.1, 0.3162, 0.5 - 1e-6] {
            let r = solve_and_certify("t", &paper_problem(&data, &c, 1.1, 1.1, phi), &s);
            assert!(r.is_infeasible() && r.margin.abs() < 1e-7, "φ2d = {phi}: {r:?}");
        }
        let jordan = SlidingData::nominal(dmatrix![-1.0, 1.0; 0.0, -1.0], dmatrix![0.1, 0.0; 0.0, 0.1]);
        let ex = Phi2dExclusion::of(&jordan.a);
        assert!(ex.err > 0.0 && ex.err < 1e-6, "δ = {}", ex.err);
        assert!(ex.excludes(0.5 / (1.0 + 2e-6)) && !ex.excludes(0.5 / (1.0 - 2e-6)));
        let zero = sliding_paper(&SlidingData::nominal(dmatrix![0.0], dmatrix![0.1]), 1.1, 1.1, &s);
        assert!(zero.is_infeasible(), "{zero:?}");
        assert_eq!(zero.params["solves"], 1.0);
        // The largest grid point: T·10³ with T = 1/max(‖J‖, ‖Jd‖) = 10 s.
        assert!((zero.params["phi2d"] / 1e4 - 1.0).abs() < 1e-12, "{:?}", zero.params);
        assert!(
            zero.notes.iter().any(|n| n.contains("at every φ2d > 0") && n.contains("was solved")),
            "{:?}",
            zero.notes
        );
    }

    /// The φ2d grid is solved on rayon's pool: one thread and three give the same result.
    #[test]
    fn paper_37_does_not_depend_on_the_thread_count() {
        let s = LmiSettings::default();
        let data = scalar(1.0, 0.9);
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
            pool.install(|| sliding_paper(&data, 1.1, 1.1, &s))
        };
        let (one, three) = (run(1), run(3));
        assert_eq!(one.margin.to_bits(), three.margin.to_bits());
        assert_eq!(one.params, three.params);
        assert_eq!(one.variables, three.variables);
        assert_eq!((one.status, one.iterations), (three.status, three.iterations));
    }

    #[test]
    fn paper_37_with_uncertainty_runs_and_bad_input_is_reported() {
        let s = LmiSettings::default();
        let data = SlidingData {
            a: dmatrix![-2.0, 1.0; 0.0, -3.0],
            ad: dmatrix![0.2, 0.0; 0.1, 0.3],
            d: dmatrix![0.3; 0.1],
            dd: dmatrix![0.1; 0.2],
            e: dmatrix![0.2, 0.1],
            ed: dmatrix![0.1, 0.1],
        };
        // Feasible by hand with H = I: ĀᵀH + HĀ = [[-4, 1], [1, -6]] has λmax = −5 + √2 ≈ −3.59;
        // the best φ2d makes φ2d⁻¹I + μ1φ2dĀdᵀĀd ⪯ 2√μ1‖Ād‖I ≈ 0.79I (‖Ād‖ ≈ 0.36); the best φ,
        // φ1d make the uncertainty terms ⪯ (2‖D̄‖‖Ē‖ + 2√μ2‖D̄d‖‖Ēd‖)I ≈ (0.14 + 0.07)I. Sum < 0.
        let r = sliding_paper(&data, 1.2, 1.2, &s);
        assert!(r.is_feasible(), "{r:?}");
        assert!(r.variables.contains_key("phi") && r.variables.contains_key("phi1d"));
        let lk = sliding_lk_delay_independent(&data, 0.2, &s);
        assert!(lk.is_feasible(), "{lk:?}");
        assert_eq!(sliding_paper(&data, 1.0, 1.2, &s).status, LmiStatus::InvalidInput);
        let mut bad = data.clone();
        bad.e = dmatrix![0.2, 0.1, 0.0];
        let r = sliding_lk_delay_independent(&bad, 0.0, &s);
        assert_eq!(r.status, LmiStatus::InvalidInput);
        assert!(r.notes[0].contains("e (Ē) must be 1×2"), "{:?}", r.notes);
        let round: SlidingData = serde_json::from_str(&serde_json::to_string(&data).unwrap_or_default()).expect("json");
        assert_eq!(round, data);
    }
}
