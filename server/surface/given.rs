//! A given F (SPEC §2: "The user may also give F directly"): the surface σ = F y of (2) for
//! the user's F. FCB must be invertible (rank m, else a typed error naming `surface.F`); F
//! is normalised to (FCB)⁻¹F so that S = F C satisfies SB = I of (6), and the regular form
//! (6)–(10) is built on ker S like every other route. FC = S holds by construction.

use nalgebra::DMatrix;

use super::{Route, Surface, SurfaceError, b_full_rank, finish, regular_form};
use crate::linalg::{self, numerical_rank};
use crate::plant::Plant;

/// A user-given F: FCB must be invertible; F is normalised to (FCB)⁻¹F so SB = I.
pub fn route_given(plant: &Plant, f: &DMatrix<f64>, beta: f64, fc_tolerance: f64) -> Result<Surface, SurfaceError> {
    b_full_rank(plant)?;
    let fcb = f * &plant.c * &plant.b;
    let r = numerical_rank(&fcb);
    let inv = if r.rank == plant.m() { fcb.clone().try_inverse() } else { None };
    let Some(inv) = inv else {
        return Err(SurfaceError::RankDeficient {
            field: "surface.F".into(),
            what: "FCB".into(),
            rank: r.rank,
            needed: plant.m(),
            smallest: linalg::singular_values(&fcb).last().copied().unwrap_or(0.0),
            hint: "the surface must see every input: choose F with FCB invertible".into(),
        });
    };
    let f = inv * f;
    let s = &f * &plant.c;
    let form = regular_form(plant, &s, beta, None)?;
    Ok(finish(plant, Route::Given, s, f, form, fc_tolerance))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::surface::tests::plant3;
    use nalgebra::dmatrix;
    #[test]
    fn given_f_by_hand() {
        // F = [2 1] ⇒ S = F C = [2 0 1]; SB = 1 already. ker S = span{(0,1,0), (1,0,-2)}.
        // With z-coordinates: x = W z + B σ; on σ = 0, x3 = −2 x1 and
        // x1' = x2, x2' = x3 = −2 x1: J has eigenvalues ±i√2 (marginal: not Hurwitz).
        let p = plant3();
        let s = route_given(&p, &dmatrix![2.0, 1.0], 1.2, 1e-8).unwrap();
        assert!((&s.s - dmatrix![2.0, 0.0, 1.0]).norm() < 1e-12);
        assert!(s.realizable);
        let mut im: Vec<f64> = s.eig_j.iter().map(|z| z.im.abs()).collect();
        im.sort_by(f64::total_cmp);
        assert!((im[0] - 2f64.sqrt()).abs() < 1e-9 && (im[1] - 2f64.sqrt()).abs() < 1e-9);
        assert!(s.eig_j.iter().all(|z| z.re.abs() < 1e-9));
        // Identities (6): SB = I, SW = 0, W^g W = I, W^g B = 0.
        let f = &s.form;
        assert!((&s.s * &f.w).norm() < 1e-12);
        assert!((&f.wg * &f.w - DMatrix::<f64>::identity(2, 2)).norm() < 1e-12);
        assert!((&f.wg * &p.b).norm() < 1e-12);
    }

    #[test]
    fn hand_worked_hurwitz_surface() {
        // C = [[1,0,0],[0,1,1]] (y1 = x1, y2 = x2 + x3), CB = [0; 1], F = [2 1]:
        // S = F C = [2 1 1], SB = 1. ker S = span W_h, W_h = [[1,0],[0,1],[-2,-1]];
        // T = [W_h B] = [[1,0,0],[0,1,0],[-2,-1,1]], T⁻¹ = [[1,0,0],[0,1,0],[2,1,1]], so
        // W^g_h = [[1,0,0],[0,1,0]] and J_h = W^g_h A W_h = [[0,1],[-2,-1]]
        // (on σ = 0: x3 = −2x1 − x2, x1' = x2, x2' = −2x1 − x2): trace −1, det 2.
        let mut p = plant3();
        p.c = dmatrix![1.0, 0.0, 0.0; 0.0, 1.0, 1.0];
        let s = route_given(&p, &dmatrix![2.0, 1.0], 1.2, 1e-8).unwrap();
        assert!((&s.s - dmatrix![2.0, 1.0, 1.0]).norm() < 1e-12);
        assert!((&s.f - dmatrix![2.0, 1.0]).norm() < 1e-12);
        assert!(s.fc_residual < 1e-14 && s.realizable);
        let wh = dmatrix![1.0, 0.0; 0.0, 1.0; -2.0, -1.0];
        let (wg_h, s_h, _, _) = crate::surface::regular_form::split_t(&wh, &p.b).unwrap();
        assert!((wg_h - dmatrix![1.0, 0.0, 0.0; 0.0, 1.0, 0.0]).norm() < 1e-12);
        assert!((s_h - dmatrix![2.0, 1.0, 1.0]).norm() < 1e-12);
        // The chosen basis spans the same ker S, and J is similar to J_h.
        let f = &s.form;
        assert!((&s.s * &f.w).norm() < 1e-12);
        assert!((f.j.trace() + 1.0).abs() < 1e-12);
        assert!((f.j.determinant() - 2.0).abs() < 1e-12);
        assert!((&f.wg * &f.w - DMatrix::<f64>::identity(2, 2)).norm() < 1e-12);
        // The paper's (6): T T⁻¹ = I.
        assert!(f.t_inverse_residual < 1e-12);
    }

    #[test]
    fn given_f_is_normalised_and_checked() {
        // F = [4 2] on C = [[1,0,0],[0,1,1]]: FCB = 2, so F ← F/2 = [2 1] and S = [2 1 1].
        let mut p = plant3();
        p.c = dmatrix![1.0, 0.0, 0.0; 0.0, 1.0, 1.0];
        let s = route_given(&p, &dmatrix![4.0, 2.0], 1.2, 1e-8).unwrap();
        assert!((&s.f - dmatrix![2.0, 1.0]).norm() < 1e-12);
        assert!((&s.s - dmatrix![2.0, 1.0, 1.0]).norm() < 1e-12);
        // F = [1 0]: FCB = 0, not invertible — a typed error naming surface.F.
        match route_given(&p, &dmatrix![1.0, 0.0], 1.2, 1e-8) {
            Err(SurfaceError::RankDeficient { field, what, .. }) => {
                assert_eq!((field.as_str(), what.as_str()), ("surface.F", "FCB"))
            }
            other => panic!("expected FCB rank error, got {other:?}"),
        }
    }
}
