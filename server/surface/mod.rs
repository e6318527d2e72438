//! The sliding surface σ = F y = S x and the regular form (SPEC §2, paper (2), (6)–(10),
//! Section III.A steps 1–2).
//!
//! Three routes end with the same objects — S, F, W, W^g, J = W^g A W, Jd = W^g Ad W:
//!
//! - **Route A** ([`route_a`], the paper's eigenstructure assignment): for each chosen
//!   eigenvalue λi of J, [wi; vi] ∈ ker[A − λi I, B] (complex pairs via the real 2×2 block
//!   form); T = [W B], S = B^g (last m rows of T⁻¹), F = S C⁺. FC = S is solvable iff
//!   ker C ⊆ range W, which generally fails for an arbitrary spectrum: the residual
//!   ‖FC − S‖/‖S‖ is reported and a surface above tolerance is *not realizable from the
//!   output*. Within each kernel the eigenvector is chosen closest (least squares) to a basis
//!   vector of ker C, which is the choice that gives FC = S its best chance.
//! - **Route B** ([`route_b`], output-constrained): F = (CB)⁺ + K Nᵀ with N an orthonormal
//!   basis of the left null space of CB, so SB = I for every K ∈ R^{m×(p−m)}; W spans ker S.
//!   K is chosen by a seeded multi-start Nelder–Mead search on a [`RouteBObjective`]; the
//!   default is the observer rate λ = λmax + kβ‖Jd‖ of Lemma 4 (SPEC §4), which tracks what
//!   the design needs (the spectral abscissa alone is flat and is best where J turns
//!   defective). With p = m there is no freedom: the spectrum is the invariant zeros.
//! - **Given F** ([`route_given`]): FCB must be invertible; F is normalised to (FCB)⁻¹F so SB = I.
//!
//! The basis of z (columns of W) is a free choice that changes k, ‖Jd‖ and ‖W‖ (SPEC §4):
//! [`regular_form`] evaluates an orthonormal basis of ker S and the real modal basis
//! (eigenvectors of J) and keeps the one with the most negative observer rate.

use nalgebra::{Complex, DMatrix};
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::bounds::{self, TransientConstant};
use crate::linalg::{self, ComplexValue, cond, left_null_space, norm2, null_space, numerical_rank, pinv, serde_rows};
use crate::plant::Plant;

pub mod front;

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

/// Whether some |K_ij| is within 1 % of the box bound (and the box is not empty).
pub fn on_box(k: &[f64], k_box: f64) -> bool {
    k_box > 0.0 && k.iter().any(|v| v.abs() >= 0.99 * k_box)
}

/// Route B searches K in the box |K_ij| ≤ K_BOX_FACTOR · 2‖(CB)⁺‖ (in the units of F, so the
/// box follows a change of the model's units).
pub const K_BOX_FACTOR: f64 = 10.0;

/// The sliding surface and regular form, as reported.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Surface {
    /// `output`, `eigenstructure` or `given`.
    pub route: String,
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

/// Build T = [W B] and split T⁻¹ = [W^g; S].
fn split_t(w: &DMatrix<f64>, b: &DMatrix<f64>) -> Result<(DMatrix<f64>, DMatrix<f64>, f64, f64), SurfaceError> {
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

fn finish(
    plant: &Plant,
    route: &str,
    s: DMatrix<f64>,
    f: DMatrix<f64>,
    form: RegularForm,
    fc_tolerance: f64,
) -> Surface {
    let fc_residual = norm2(&(&f * &plant.c - &s)) / norm2(&s).max(f64::MIN_POSITIVE);
    let m = plant.m();
    let sb_residual = norm2(&(&s * &plant.b - DMatrix::<f64>::identity(m, m)));
    Surface {
        route: route.into(),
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

/// The plant's rate scale ρ = max(‖A‖, ‖Ad‖) (1 when both vanish): Route B minimises its
/// objective divided by ρ, a number that does not change with the model's time unit.
fn rate_scale(plant: &Plant) -> f64 {
    let rho = norm2(&plant.a).max(norm2(&plant.ad));
    if rho > 0.0 && rho.is_finite() { rho } else { 1.0 }
}

/// Route B objective at S divided by `rho` (lower is better); non-Hurwitz / defective J gets
/// 1e6 + λmax/ρ.
fn objective(plant: &Plant, s: &DMatrix<f64>, obj: RouteBObjective, beta: f64, rho: f64) -> f64 {
    const PENALTY: f64 = 1e6;
    let Ok(form) = regular_form_on_grid(plant, s, beta, None, SEARCH_GRID_POINTS) else { return 2.0 * PENALTY };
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

/// Nelder–Mead minimisation of `f` from `x0` with initial step `step`; returns (x, f(x), evals).
pub(crate) fn nelder_mead(
    f: &mut dyn FnMut(&[f64]) -> f64,
    x0: &[f64],
    step: f64,
    max_evals: usize,
) -> (Vec<f64>, f64, usize) {
    let d = x0.len();
    let mut simplex: Vec<Vec<f64>> = vec![x0.to_vec()];
    for i in 0..d {
        let mut x = x0.to_vec();
        x[i] += step;
        simplex.push(x);
    }
    let mut vals: Vec<f64> = simplex.iter().map(|x| f(x)).collect();
    let mut evals = d + 1;
    while evals < max_evals {
        let mut idx: Vec<usize> = (0..=d).collect();
        idx.sort_by(|&a, &b| vals[a].total_cmp(&vals[b]));
        simplex = idx.iter().map(|&i| simplex[i].clone()).collect();
        vals = idx.iter().map(|&i| vals[i]).collect();
        if (vals[d] - vals[0]).abs() <= 1e-10 * (1.0 + vals[0].abs()) {
            break;
        }
        let centroid: Vec<f64> = (0..d).map(|j| simplex[..d].iter().map(|x| x[j]).sum::<f64>() / d as f64).collect();
        let along = |t: f64| -> Vec<f64> { (0..d).map(|j| centroid[j] + t * (simplex[d][j] - centroid[j])).collect() };
        let xr = along(-1.0);
        let fr = f(&xr);
        evals += 1;
        if fr < vals[0] {
            let xe = along(-2.0);
            let fe = f(&xe);
            evals += 1;
            if fe < fr {
                simplex[d] = xe;
                vals[d] = fe;
            } else {
                simplex[d] = xr;
                vals[d] = fr;
            }
        } else if fr < vals[d - 1] {
            simplex[d] = xr;
            vals[d] = fr;
        } else {
            let xc = if fr < vals[d] { along(-0.5) } else { along(0.5) };
            let fc = f(&xc);
            evals += 1;
            if fc < vals[d].min(fr) {
                simplex[d] = xc;
                vals[d] = fc;
            } else {
                for i in 1..=d {
                    let xi: Vec<f64> = (0..d).map(|j| simplex[0][j] + 0.5 * (simplex[i][j] - simplex[0][j])).collect();
                    vals[i] = f(&xi);
                    simplex[i] = xi;
                }
                evals += d;
            }
        }
    }
    let best = (0..=d).min_by(|&a, &b| vals[a].total_cmp(&vals[b])).unwrap_or(0);
    (simplex[best].clone(), vals[best], evals)
}

/// Route B's family F = (CB)⁺ + K Nᵀ (SB = I for every K): ((CB)⁺, N) with N an orthonormal
/// basis of the left null space of CB, after checking that B and CB have full column rank.
pub(crate) fn output_family(plant: &Plant) -> Result<(DMatrix<f64>, DMatrix<f64>), SurfaceError> {
    b_full_rank(plant)?;
    let cb = cb_full_rank(plant)?;
    Ok((pinv(&cb), left_null_space(&cb)))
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
    let mut surface = finish(plant, "output", s, f, form, fc_tolerance);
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
    Ok(finish(plant, "given", s, f, form, fc_tolerance))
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
    let mut surface = finish(plant, "eigenstructure", s, f, form, fc_tolerance);
    surface.route_a =
        Some(RouteAReport { requested: eigenvalues.iter().map(|&z| z.into()).collect(), j_residual, n: v * pinv(&w) });
    Ok(surface)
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
    fn plant3() -> Plant {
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
        let (wg_h, s_h, _, _) = split_t(&wh, &p.b).unwrap();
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
