//! Route B, the output-constrained surface (SPEC §2 Route B: what the paper's step 1, FC = S,
//! actually requires): F = (CB)⁺ + K Nᵀ with N an orthonormal basis of the left null space
//! of CB, so S = F C satisfies SB = I of (6) for every K ∈ R^{m×(p−m)}, and FC = S holds by
//! construction; W spans ker S and the regular form (6)–(10) follows.
//!
//! K is chosen by a seeded multi-start [`nelder_mead`](super::nelder_mead::nelder_mead)
//! search in the box |K_ij| ≤ [`K_BOX_FACTOR`]·2‖(CB)⁺‖ on a [`RouteBObjective`] divided by
//! the plant's rate scale ρ = max(‖A‖, ‖Ad‖): the observer rate λ = λmax + kβ‖Jd‖ of Lemma 4
//! (18) (SPEC §4), which tracks what the design needs, or the spectral abscissa λmax of J
//! (flat over a range of K and best where J turns defective). The default, `balanced`, takes
//! the point of [`super::front`]'s rule instead. With p = m there is no freedom: the spectrum
//! is the invariant zeros of (A, B, C). [`RouteBReport`] says what the search did, and
//! whether the box rather than the objective chose K (`on_box`).

use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use super::nelder_mead::nelder_mead;
use super::{
    Route, RouteBObjective, Surface, SurfaceError, finish, front, on_box, output_family, rate_scale, regular_form,
    regular_form_coarse,
};
use crate::bounds;
use crate::linalg::{norm2, serde_rows};
use crate::plant::Plant;

/// Route B search diagnostics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RouteBReport {
    /// Objective used.
    pub objective: RouteBObjective,
    /// The free parameter K (m × (p − m)); empty when p = m.
    #[serde(rename = "K", with = "serde_rows")]
    pub k: DMatrix<f64>,
    /// Objective value at K (+∞ replaced by a penalty ≥ 1e6 when J is not Hurwitz); for
    /// `balanced`, the observer rate at K (k on the search grid).
    pub objective_value: f64,
    /// Objective evaluations.
    pub evaluations: usize,
    /// m(p − m), the number of free parameters.
    pub free_parameters: usize,
    /// Set when p = m: the spectrum is fixed (the invariant zeros of (A, B, C)).
    pub fixed_spectrum: bool,
    /// The search box |K_ij| ≤ k_box (K_BOX_FACTOR · 2‖(CB)⁺‖).
    pub k_box: f64,
    /// Whether the chosen K lies on the box: some |K_ij| within 1 % of `k_box`. The optimum
    /// is then an artefact of the box, not of the objective (it kept improving towards the
    /// bound, usually through ever larger F and gains).
    pub on_box: bool,
}

/// Route B searches K in the box |K_ij| ≤ K_BOX_FACTOR · 2‖(CB)⁺‖ (in the units of F, so the
/// box follows a change of the model's units).
pub const K_BOX_FACTOR: f64 = 10.0;

/// Route B objective at S divided by `rho` (lower is better); non-Hurwitz / defective J gets
/// 1e6 + λmax/ρ.
fn objective(plant: &Plant, s: &DMatrix<f64>, obj: RouteBObjective, beta: f64, rho: f64) -> f64 {
    const PENALTY: f64 = 1e6;
    let Ok(form) = regular_form_coarse(plant, s, beta) else { return 2.0 * PENALTY };
    let lmax = bounds::lambda_max(&form.j) / rho;
    match obj {
        RouteBObjective::SpectralAbscissa => lmax,
        RouteBObjective::ObserverRate | RouteBObjective::Balanced => {
            let best = form.candidates.iter().filter_map(|c| c.rate).fold(f64::INFINITY, f64::min);
            if best.is_finite() { best / rho } else { PENALTY + lmax }
        }
    }
}

fn s_of_k(plant: &Plant, f0: &DMatrix<f64>, nb: &DMatrix<f64>, k: &[f64]) -> (DMatrix<f64>, DMatrix<f64>) {
    let m = plant.m();
    let r = nb.ncols();
    let kmat = DMatrix::from_column_slice(m, r, k);
    let f = f0 + &kmat * nb.transpose();
    let s = &f * &plant.c;
    (f, s)
}

/// Route B: output-constrained surface with K searched (SPEC §2).
pub fn route_b(
    plant: &Plant,
    objective_kind: RouteBObjective,
    restarts: usize,
    seed: u64,
    beta: f64,
    fc_tolerance: f64,
) -> Result<Surface, SurfaceError> {
    let (f0, nb) = output_family(plant)?;
    let (m, r) = (plant.m(), nb.ncols());
    let dim = m * r;
    let mut evaluations = 0;
    let mut k_box = 0.0;
    let mut best_k = vec![0.0; dim];
    let mut best_val;
    let rho = rate_scale(plant);
    if objective_kind == RouteBObjective::Balanced {
        let search = front::search(plant, beta, seed, restarts)?;
        let fr = front::front(&search);
        let chosen = front::balanced(&fr).map(|p| p.k.clone()).unwrap_or_else(|| vec![0.0; dim]);
        let (f, s) = s_of_k(plant, &f0, &nb, &chosen);
        let value = objective(plant, &s, RouteBObjective::ObserverRate, beta, rho);
        return route_b_surface(
            plant,
            (f, s),
            &chosen,
            objective_kind,
            value * rho,
            search.evaluations,
            search.k_box,
            beta,
            fc_tolerance,
        );
    }
    {
        let (_, s) = s_of_k(plant, &f0, &nb, &best_k);
        best_val = objective(plant, &s, objective_kind, beta, rho);
        evaluations += 1;
    }
    if dim > 0 {
        // K is measured in units of ‖(CB)⁺‖ (F = (CB)⁺ + K Nᵀ): the box, the random starts
        // and the simplex move with the model's units.
        let scale = norm2(&f0) * 2.0;
        k_box = K_BOX_FACTOR * scale;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut starts = vec![vec![0.0; dim]];
        let restarts = if plant.n() - plant.m() > 8 { restarts.min(1) } else { restarts };
        for _ in 0..restarts {
            starts.push((0..dim).map(|_| rng.random_range(-scale..scale)).collect());
        }
        // Evaluation budget per start; larger J makes every evaluation dearer (k needs
        // matrix exponentials of size n − m), so the budget shrinks with (n − m)².
        let q = plant.n() - plant.m();
        let size_factor = ((q * q) as f64 / 16.0).max(1.0);
        let budget = (((150 * dim) as f64 / size_factor) as usize).clamp(120, 1500);
        for x0 in starts {
            let mut f = |k: &[f64]| {
                // Keep K in the box |K_ij| ≤ k_box: beyond it the rate can keep improving
                // only through ever larger F (and gains), which no design wants.
                let excess = k.iter().map(|v| (v.abs() - k_box).max(0.0)).sum::<f64>() / k_box;
                if excess > 0.0 {
                    return 2e6 + excess;
                }
                let (_, s) = s_of_k(plant, &f0, &nb, k);
                objective(plant, &s, objective_kind, beta, rho)
            };
            let (x, v, e) = nelder_mead(&mut f, &x0, 0.25 * scale, budget);
            evaluations += e;
            if v < best_val {
                best_val = v;
                best_k = x;
            }
        }
    }
    let fs = s_of_k(plant, &f0, &nb, &best_k);
    route_b_surface(plant, fs, &best_k, objective_kind, best_val * rho, evaluations, k_box, beta, fc_tolerance)
}

/// The surface of Route B's chosen K (F and S given), re-evaluated on the fine grid, with its
/// report.
#[allow(clippy::too_many_arguments)]
fn route_b_surface(
    plant: &Plant,
    (f, s): (DMatrix<f64>, DMatrix<f64>),
    k: &[f64],
    objective: RouteBObjective,
    objective_value: f64,
    evaluations: usize,
    k_box: f64,
    beta: f64,
    fc_tolerance: f64,
) -> Result<Surface, SurfaceError> {
    let (m, dim) = (plant.m(), k.len());
    let form = regular_form(plant, &s, beta, None)?;
    let mut surface = finish(plant, Route::Output, s, f, form, fc_tolerance);
    surface.route_b = Some(RouteBReport {
        objective,
        k: DMatrix::from_column_slice(m, dim / m.max(1), k),
        objective_value,
        evaluations,
        free_parameters: dim,
        fixed_spectrum: dim == 0,
        k_box,
        on_box: on_box(k, k_box),
    });
    Ok(surface)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::PlantParts;
    use crate::surface::tests::plant3;
    use nalgebra::dmatrix;
    #[test]
    fn route_b_p_equals_m_reports_the_invariant_zero() {
        // n = 2, m = p = 1: A = [[0, 1], [2, -1]], B = e2, C = [3 1]. CB = 1 so F = 1, S = C;
        // on σ = 3x1 + x2 = 0, x1' = x2 = −3x1: J = −3, the zero of (s + 3)/(s² + s − 2).
        let p = Plant::new(PlantParts {
            a: dmatrix![0.0, 1.0; 2.0, -1.0],
            ad: DMatrix::zeros(2, 2),
            b: dmatrix![0.0; 1.0],
            c: dmatrix![3.0, 1.0],
            delay_max_secs: 0.1,
            ..Default::default()
        })
        .unwrap();
        let s = route_b(&p, RouteBObjective::ObserverRate, 3, 1, 1.2, 1e-8).unwrap();
        let rb = s.route_b.as_ref().unwrap();
        assert!(rb.fixed_spectrum && rb.free_parameters == 0);
        assert!((s.eig_j[0].re + 3.0).abs() < 1e-12 && s.eig_j[0].im == 0.0);
        assert!((&s.f - dmatrix![1.0]).norm() < 1e-12);
    }

    #[test]
    fn route_b_finds_the_best_spectral_abscissa() {
        // C = [[1,0,0],[0,3,1]]: F = [f 1] (SB = 1) gives x2' = −f x1 − 3x2 on σ = 0, i.e. the
        // polynomial s² + 3s + f. Its spectral abscissa is −3/2 + √(9/4 − f) for f ≤ 9/4 and −3/2
        // beyond: the best achievable λmax is exactly −1.5.
        let mut p = plant3();
        p.c = dmatrix![1.0, 0.0, 0.0; 0.0, 3.0, 1.0];
        let s = route_b(&p, RouteBObjective::SpectralAbscissa, 4, 7, 1.2, 1e-8).unwrap();
        let lmax = s.eig_j.iter().map(|z| z.re).fold(f64::NEG_INFINITY, f64::max);
        assert!((lmax + 1.5).abs() < 1e-6, "λmax = {lmax}");
        assert!(s.f[(0, 0)] >= 2.25 - 1e-6, "F = {}", s.f);
        assert!(s.realizable);
    }
}
