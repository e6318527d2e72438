//! The sliding surface σ = F y = F C x = S x of (2) and the regular form (6)–(10) it induces
//! (SPEC §2, paper Section III.A and the design procedure's steps 1–2): the specification
//! and result types, [`build`], and the small pieces every route shares.
//!
//! Three routes end with the same objects — S, F, W, W^g, J = W^g A W, Jd = W^g Ad W — put
//! together by one step (`finish`: the step-1 residual ‖FC − S‖/‖S‖ against the tolerance,
//! the identity SB = I of (6), the spectrum of J):
//!
//! | step | file | SPEC | paper |
//! |---|---|---|---|
//! | T = [W B], T⁻¹ = [W^g; S], J, Jd in the basis with the best rate | [`mod@regular_form`] | §2, §4 | (6)–(10), A5 |
//! | Route A: eigenstructure assignment, F = S C⁺, its residual | [`mod@route_a`] | §2 Route A | (2), (6) |
//! | Route B: F = (CB)⁺ + K Nᵀ, K searched | [`mod@route_b`] | §2 Route B, §4 | (2), (18) |
//! | Route B's default: the front (rate, damping, ‖F‖), its rule | [`front`] | §2 Route B | (18) |
//! | the simplex minimiser of both searches | [`mod@nelder_mead`] | §2 Route B | — |
//! | a given F, normalised to SB = I | [`given`] | §2 | (2), (6) |
//!
//! Imports run one way: the files use this one (types, rank checks, Route B's family
//! F = (CB)⁺ + K Nᵀ, its box and rate scale), `regular_form` and `nelder_mead`; `given`,
//! `route_a` and `front` use nothing else; `route_b` uses `front`; only [`build`] here
//! dispatches to the routes.

use nalgebra::{Complex, DMatrix};
use serde::{Deserialize, Serialize};

use crate::linalg::{self, ComplexValue, left_null_space, norm2, numerical_rank, pinv, serde_rows};
use crate::plant::Plant;

pub mod front;
pub mod given;
pub mod nelder_mead;
pub mod regular_form;
pub mod route_a;
pub mod route_b;

pub use given::route_given;
pub use regular_form::{Basis, BasisCandidate, RegularForm, regular_form, regular_form_coarse};
pub use route_a::{RouteAReport, route_a};
pub use route_b::{K_BOX_FACTOR, RouteBReport, route_b};

/// What Route B optimises over K (SPEC §2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RouteBObjective {
    /// The documented rule on the front of (observer rate, damping of eig J, ‖F‖)
    /// ([`front::balanced`]): a well-damped sliding motion and a small output gain within
    /// 10 % of the best damped observer rate. Default.
    #[default]
    Balanced,
    /// Minimise the observer rate λ = λmax + kβ‖Jd‖ (must be < 0); on the shipped examples
    /// it runs into the box (`route_b.on_box`).
    ObserverRate,
    /// Minimise the spectral abscissa λmax of J (ignores the delay coupling).
    SpectralAbscissa,
}

/// A checked surface specification.
#[derive(Debug, Clone, PartialEq)]
pub enum SurfaceSpec {
    /// Route B.
    Output {
        /// Objective.
        objective: RouteBObjective,
        /// Random restarts besides K = 0.
        restarts: usize,
        /// Seed of the restarts.
        seed: u64,
    },
    /// Route A with n − m eigenvalues (conjugate pairs complete).
    Eigenstructure {
        /// Spectrum of J.
        eigenvalues: Vec<Complex<f64>>,
    },
    /// A given F (m×p).
    Given {
        /// F.
        f: DMatrix<f64>,
    },
}

/// The route a [`Surface`] was built by (its `route` member: `"output"`, `"eigenstructure"`
/// or `"given"`, the `route` tags of the request's `surface`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Route {
    /// Route B, the output family ([`route_b()`]).
    Output,
    /// Route A, eigenstructure assignment ([`route_a()`]).
    Eigenstructure,
    /// A given F ([`route_given`]).
    Given,
}

/// Why no surface could be built at all.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SurfaceError {
    /// A matrix that must have full rank does not.
    #[error(
        "{field}: {what} has numerical rank {rank}, needs {needed} (smallest singular value {smallest:.3e}); {hint}"
    )]
    RankDeficient {
        /// Field the user should change.
        field: String,
        /// Which product, e.g. `CB`.
        what: String,
        /// Numerical rank.
        rank: usize,
        /// Required rank.
        needed: usize,
        /// Smallest singular value (the margin).
        smallest: f64,
        /// What to do.
        hint: String,
    },
    /// T = [W B] is singular (Assumption A5 fails).
    #[error("T = [W B] is singular (condition number {cond:.3e}): {hint}")]
    TSingular {
        /// cond(T).
        cond: f64,
        /// What to do.
        hint: String,
    },
}

/// The sliding surface and regular form, as reported.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Surface {
    /// Which route built it.
    pub route: Route,
    /// S (m×n), SB = I.
    #[serde(rename = "S", with = "serde_rows")]
    pub s: DMatrix<f64>,
    /// F (m×p), σ = F y.
    #[serde(rename = "F", with = "serde_rows")]
    pub f: DMatrix<f64>,
    /// ‖FC − S‖ / ‖S‖.
    pub fc_residual: f64,
    /// FC = S to tolerance.
    pub realizable: bool,
    /// The tolerance used for `realizable`.
    pub fc_tolerance: f64,
    /// ‖SB − I‖.
    pub sb_residual: f64,
    /// Eigenvalues of J (sorted by decreasing real part).
    #[serde(rename = "eig_J")]
    pub eig_j: Vec<ComplexValue>,
    /// The regular form.
    #[serde(flatten)]
    pub form: RegularForm,
    /// Route A diagnostics.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub route_a: Option<RouteAReport>,
    /// Route B diagnostics.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub route_b: Option<RouteBReport>,
}

/// The objects every route ends with (SPEC §2): S, F and the regular form, plus the checks of
/// step 1 (‖FC − S‖/‖S‖ against `fc_tolerance`) and of (6) (‖SB − I‖) and the spectrum of J.
fn finish(
    plant: &Plant,
    route: Route,
    s: DMatrix<f64>,
    f: DMatrix<f64>,
    form: RegularForm,
    fc_tolerance: f64,
) -> Surface {
    let fc_residual = norm2(&(&f * &plant.c - &s)) / norm2(&s).max(f64::MIN_POSITIVE);
    let m = plant.m();
    let sb_residual = norm2(&(&s * &plant.b - DMatrix::<f64>::identity(m, m)));
    Surface {
        route,
        eig_j: linalg::eigenvalues_json(&form.j),
        s,
        f,
        fc_residual,
        realizable: fc_residual <= fc_tolerance,
        fc_tolerance,
        sb_residual,
        form,
        route_a: None,
        route_b: None,
    }
}

/// Check rank(CB) = m, returning CB.
pub(crate) fn cb_full_rank(plant: &Plant) -> Result<DMatrix<f64>, SurfaceError> {
    let cb = &plant.c * &plant.b;
    let r = numerical_rank(&cb);
    if r.rank < plant.m() {
        return Err(SurfaceError::RankDeficient {
            field: "plant.C".into(),
            what: "CB".into(),
            rank: r.rank,
            needed: plant.m(),
            smallest: linalg::singular_values(&cb).last().copied().unwrap_or(0.0),
            hint: "an output surface needs rank(CB) = m (Assumption 1): measure outputs that see every input".into(),
        });
    }
    Ok(cb)
}

/// Check rank(B) = m.
pub fn b_full_rank(plant: &Plant) -> Result<(), SurfaceError> {
    let r = numerical_rank(&plant.b);
    if r.rank < plant.m() {
        return Err(SurfaceError::RankDeficient {
            field: "plant.B".into(),
            what: "B".into(),
            rank: r.rank,
            needed: plant.m(),
            smallest: linalg::singular_values(&plant.b).last().copied().unwrap_or(0.0),
            hint: "remove dependent input columns (Assumption 1 needs rank B = m)".into(),
        });
    }
    Ok(())
}

/// Route B's family F = (CB)⁺ + K Nᵀ (SB = I for every K): ((CB)⁺, N) with N an orthonormal
/// basis of the left null space of CB, after checking that B and CB have full column rank.
pub(crate) fn output_family(plant: &Plant) -> Result<(DMatrix<f64>, DMatrix<f64>), SurfaceError> {
    b_full_rank(plant)?;
    let cb = cb_full_rank(plant)?;
    Ok((pinv(&cb), left_null_space(&cb)))
}

/// Whether some |K_ij| is within 1 % of the box bound (and the box is not empty).
pub fn on_box(k: &[f64], k_box: f64) -> bool {
    k_box > 0.0 && k.iter().any(|v| v.abs() >= 0.99 * k_box)
}

/// The plant's rate scale ρ = max(‖A‖, ‖Ad‖) (1 when both vanish): Route B minimises its
/// objective divided by ρ, a number that does not change with the model's time unit.
fn rate_scale(plant: &Plant) -> f64 {
    let rho = norm2(&plant.a).max(norm2(&plant.ad));
    if rho > 0.0 && rho.is_finite() { rho } else { 1.0 }
}

/// Build the surface for a checked spec.
pub fn build(plant: &Plant, spec: &SurfaceSpec, beta: f64, fc_tolerance: f64) -> Result<Surface, SurfaceError> {
    match spec {
        SurfaceSpec::Output { objective, restarts, seed } => {
            route_b(plant, *objective, *restarts, *seed, beta, fc_tolerance)
        }
        SurfaceSpec::Eigenstructure { eigenvalues } => route_a(plant, eigenvalues, beta, fc_tolerance),
        SurfaceSpec::Given { f } => route_given(plant, f, beta, fc_tolerance),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::PlantParts;
    use nalgebra::dmatrix;

    /// The hand-worked 3-state plant: A = [[0,1,0],[0,0,1],[-1,-2,-3]], B = e3,
    /// C = [[1,0,0],[0,0,1]] (p = 2, m = 1), Ad = 0.
    pub(super) fn plant3() -> Plant {
        Plant::new(PlantParts {
            a: dmatrix![0.0, 1.0, 0.0; 0.0, 0.0, 1.0; -1.0, -2.0, -3.0],
            ad: DMatrix::zeros(3, 3),
            b: dmatrix![0.0; 0.0; 1.0],
            c: dmatrix![1.0, 0.0, 0.0; 0.0, 0.0, 1.0],
            delay_max_secs: 0.1,
            ..Default::default()
        })
        .unwrap()
    }
}
