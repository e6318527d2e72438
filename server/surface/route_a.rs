//! Route A, the paper's state-space eigenstructure assignment (SPEC §2 Route A; paper
//! Section III.A, after El-Ghezawi et al. and Zak & Hui): W and N with [A + BN]W = WJ for a
//! chosen spectrum of J, then T = [W B] (Assumption 5), S = B^g (the last m rows of T⁻¹, so
//! (6) holds) and F = S C⁺ (step 1).
//!
//! For each real eigenvalue λi, [wi; vi] ∈ ker[A − λi I, B]; a complex pair a ± ib uses the
//! real 2×2 block [[a, b], [−b, a]] with unknowns [wr; wi; vr; vi]. Within each kernel the
//! vector is chosen closest (least squares) to a basis vector of ker C, the choice that gives
//! FC = S its best chance. FC = S is solvable iff ker C ⊆ range W, which generally fails for
//! an arbitrary spectrum (static output feedback of an (n−m)-order subsystem; Edwards &
//! Spurgeon): the residual ‖FC − S‖/‖S‖ is reported and a surface above tolerance is *not
//! realizable from the output*. [`RouteAReport`] gives ‖W^g A W − J‖/‖J‖ (J got the requested
//! spectrum) and N = V W⁺.

use nalgebra::{Complex, DMatrix};
use serde::{Deserialize, Serialize};

use super::regular_form::split_t;
use super::{Basis, Route, Surface, SurfaceError, b_full_rank, finish, regular_form};
use crate::linalg::{self, ComplexValue, norm2, null_space, numerical_rank, pinv, serde_rows};
use crate::plant::Plant;

/// Route A diagnostics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RouteAReport {
    /// The requested spectrum.
    pub requested: Vec<ComplexValue>,
    /// ‖W^g A W − J_target‖ / ‖J_target‖ in the eigenvector basis.
    pub j_residual: f64,
    /// Feedback N = V W⁺ with (A + BN) W = W J.
    #[serde(rename = "N", with = "serde_rows")]
    pub n: DMatrix<f64>,
}

/// Route A: the paper's eigenstructure assignment (SPEC §2).
pub fn route_a(
    plant: &Plant,
    eigenvalues: &[Complex<f64>],
    beta: f64,
    fc_tolerance: f64,
) -> Result<Surface, SurfaceError> {
    b_full_rank(plant)?;
    let (n, m) = (plant.n(), plant.m());
    let q = n - m;
    let kerc = null_space(&plant.c);
    let mut targets = (0..kerc.ncols()).map(|i| kerc.column(i).into_owned()).cycle();
    let mut w_cols = Vec::with_capacity(q);
    let mut v_cols = Vec::with_capacity(q);
    let mut j_target = DMatrix::<f64>::zeros(q, q);
    let mut i = 0;
    let mut used = vec![false; eigenvalues.len()];
    while i < eigenvalues.len() {
        if used[i] {
            i += 1;
            continue;
        }
        let z = eigenvalues[i];
        used[i] = true;
        let col = w_cols.len();
        if z.im == 0.0 {
            // ker [A − λI, B]: (n + m) × dim.
            let mut mat = DMatrix::<f64>::zeros(n, n + m);
            mat.view_mut((0, 0), (n, n)).copy_from(&(&plant.a - DMatrix::<f64>::identity(n, n) * z.re));
            mat.view_mut((0, n), (n, m)).copy_from(&plant.b);
            let ker = null_space(&mat);
            let kw = ker.rows(0, n).into_owned();
            let coef = match targets.next() {
                Some(t) => pinv(&kw) * t,
                None => nalgebra::DVector::from_fn(ker.ncols(), |r, _| if r == 0 { 1.0 } else { 0.0 }),
            };
            let mut x = &ker * coef;
            if x.rows(0, n).norm() < 1e-12 {
                x = ker.column(0).into_owned();
            }
            let nrm = x.rows(0, n).norm().max(f64::MIN_POSITIVE);
            x /= nrm;
            w_cols.push(x.rows(0, n).into_owned());
            v_cols.push(x.rows(n, m).into_owned());
            j_target[(col, col)] = z.re;
        } else {
            // Mark the conjugate partner as used.
            if let Some(pj) = (0..eigenvalues.len()).find(|&k| !used[k] && eigenvalues[k] == z.conj()) {
                used[pj] = true;
            }
            let (a, b) = (z.re, z.im.abs());
            // Unknowns [wr; wi; vr; vi]; (A − aI)wr + b wi + B vr = 0, −b wr + (A − aI)wi + B vi = 0.
            let mut mat = DMatrix::<f64>::zeros(2 * n, 2 * n + 2 * m);
            let am = &plant.a - DMatrix::<f64>::identity(n, n) * a;
            let bi = DMatrix::<f64>::identity(n, n) * b;
            mat.view_mut((0, 0), (n, n)).copy_from(&am);
            mat.view_mut((0, n), (n, n)).copy_from(&bi);
            mat.view_mut((0, 2 * n), (n, m)).copy_from(&plant.b);
            mat.view_mut((n, 0), (n, n)).copy_from(&(-&bi));
            mat.view_mut((n, n), (n, n)).copy_from(&am);
            mat.view_mut((n, 2 * n + m), (n, m)).copy_from(&plant.b);
            let ker = null_space(&mat);
            let kw = ker.rows(0, 2 * n).into_owned();
            let mut t = nalgebra::DVector::<f64>::zeros(2 * n);
            if let Some(t1) = targets.next() {
                t.rows_mut(0, n).copy_from(&t1);
            }
            if let Some(t2) = targets.next() {
                t.rows_mut(n, n).copy_from(&t2);
            }
            let mut x = if t.norm() > 0.0 { &ker * (pinv(&kw) * t) } else { ker.column(0).into_owned() };
            if x.rows(0, 2 * n).norm() < 1e-12 {
                x = ker.column(0).into_owned();
            }
            let nrm = x.rows(0, 2 * n).norm().max(f64::MIN_POSITIVE);
            x /= nrm;
            w_cols.push(x.rows(0, n).into_owned());
            w_cols.push(x.rows(n, n).into_owned());
            v_cols.push(x.rows(2 * n, m).into_owned());
            v_cols.push(x.rows(2 * n + m, m).into_owned());
            // A wr = a wr − b wi, A wi = b wr + a wi  ⇒  J block [[a, b], [−b, a]].
            j_target[(col, col)] = a;
            j_target[(col, col + 1)] = b;
            j_target[(col + 1, col)] = -b;
            j_target[(col + 1, col + 1)] = a;
        }
        i += 1;
    }
    let w = DMatrix::from_columns(&w_cols);
    let v = DMatrix::from_columns(&v_cols);
    let rw = numerical_rank(&w);
    if rw.rank < q {
        return Err(SurfaceError::RankDeficient {
            field: "surface.eigenvalues".into(),
            what: "W (the assigned eigenvectors)".into(),
            rank: rw.rank,
            needed: q,
            smallest: linalg::singular_values(&w).last().copied().unwrap_or(0.0),
            hint: format!(
                "an eigenvalue repeated more than m = {m} times cannot get independent eigenvectors: make the spectrum distinct or use the output route"
            ),
        });
    }
    let (wg, s, _, _) = split_t(&w, &plant.b)?;
    let j_check = &wg * &plant.a * &w;
    let j_residual = norm2(&(&j_check - &j_target)) / norm2(&j_target).max(f64::MIN_POSITIVE);
    let f = &s * pinv(&plant.c);
    let form = regular_form(plant, &s, beta, Some((w.clone(), Basis::Eigenstructure)))?;
    let mut surface = finish(plant, Route::Eigenstructure, s, f, form, fc_tolerance);
    surface.route_a =
        Some(RouteAReport { requested: eigenvalues.iter().map(|&z| z.into()).collect(), j_residual, n: v * pinv(&w) });
    Ok(surface)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::surface::tests::plant3;
    #[test]
    fn route_a_reports_unrealizable() {
        // With C = [[1,0,0],[0,0,1]], ker C = span{e2}; the requested spectrum {-1,-2} gives
        // W = eigenvectors of A + BN which must contain e2 for FC = S.
        let p = plant3();
        let s = route_a(&p, &[Complex::new(-1.0, 0.0), Complex::new(-2.0, 0.0)], 1.2, 1e-8).unwrap();
        // J has the requested spectrum regardless.
        let ra = s.route_a.as_ref().unwrap();
        assert!(ra.j_residual < 1e-9, "{}", ra.j_residual);
        let mut re: Vec<f64> = s.eig_j.iter().map(|z| z.re).collect();
        re.sort_by(f64::total_cmp);
        assert!((re[0] + 2.0).abs() < 1e-9 && (re[1] + 1.0).abs() < 1e-9);
        // x2 unmeasured: any output surface gives a marginal J (see above), so {-1,-2} is
        // not output-realizable.
        assert!(!s.realizable);
        assert!(s.fc_residual > 1e-3);
    }
}
