//! The Pareto set of output surfaces σ = F y (SPEC §2, Route B; issue "Designs an engineer
//! would deploy").
//!
//! Route B's family F = (CB)⁺ + K Nᵀ (SB = I for every K) is searched for surfaces that
//! trade three things an engineer weighs, none of them decided by a box:
//!
//! | objective | definition | better |
//! |---|---|---|
//! | `observer_rate` | λ = λmax + kβ‖Jd‖ of Lemma 4 (1/s, the best basis of ker S) | lower |
//! | `min_damping` | min over eig J of −Re λ/\|λ\| | higher |
//! | `f_norm` | ‖F‖₂ (the output gain the switching term multiplies) | lower |
//!
//! **Search.** Every objective evaluation of Route B's cheap form (k on the coarse grid) is
//! kept. A seeded multi-start Nelder–Mead runs on each of [`SWEEP`] scalarisations
//! w·(rate/ρ) − (1 − w)·damping + 0.05·log(‖F‖/‖(CB)⁺‖) (ρ = max(‖A‖, ‖Ad‖), so the
//! sweep is the same in every unit system), with K inside a wide box |K_ij| ≤
//! [`BOX_FACTOR`]·2‖(CB)⁺‖ that only bounds the search: a candidate within 1 % of it is
//! flagged `on_box`. The non-dominated points of everything evaluated on the three axes
//! form the front; at most [`MAX_CANDIDATES`] of them, spread evenly along ‖F‖, are
//! designed in full (k on the fine grid, gains, every LMI certificate, the delay charts) with
//! `surface.route = "given"` and that F, in parallel (deterministic: each candidate is an
//! independent design). The final set is filtered for non-dominance again on the full
//! designs' values.
//!
//! **Default choice** ([`choose`]): among valid candidates with min_damping ≥ 0.5, take the
//! best observer rate; the chosen surface is the smallest ‖F‖ whose rate is within 10 % of
//! it. Without such a candidate, the valid candidate with the best damping. The rule prefers
//! a surface with well-damped sliding motion and a small output gain to the last few
//! percent of observer rate, which the box-bound optimum of Route B buys with ever larger F.
//!
//! **Certified delay.** For each candidate, the largest d̄ with [0, d̄] certified for the
//! *uncertain* sliding motion by the robust delay-dependent criteria of the design's delay
//! chart (the larger of robust Jensen + RCC and robust Wirtinger + RCC), `null` when the
//! chart has no robust entry. Reported, not a dominance axis.

use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rayon::prelude::*;
use serde::Serialize;

use crate::design::{DesignError, design};
use crate::linalg::{ComplexValue, eigenvalues, left_null_space, norm2, pinv};
use crate::request::DesignRequest;
use crate::surface::{self, SurfaceSpec};

/// Scalarisation weights w of the sweep (see the module doc).
pub const SWEEP: [f64; 7] = [0.0, 0.15, 0.3, 0.5, 0.7, 0.85, 1.0];

/// The search box, in units of 2‖(CB)⁺‖ (Route B's own box is 10).
pub const BOX_FACTOR: f64 = 100.0;

/// Most candidates designed in full.
pub const MAX_CANDIDATES: usize = 12;

/// Nelder–Mead evaluations per start.
const EVALS_PER_START: usize = 150;

/// One surface of the set.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Candidate {
    /// F (m × p).
    #[serde(rename = "F", with = "crate::linalg::serde_rows")]
    pub f: DMatrix<f64>,
    /// S = F C.
    #[serde(rename = "S", with = "crate::linalg::serde_rows")]
    pub s: DMatrix<f64>,
    /// K of F = (CB)⁺ + K Nᵀ.
    #[serde(rename = "K", with = "crate::linalg::serde_rows")]
    pub k: DMatrix<f64>,
    /// Eigenvalues of J.
    #[serde(rename = "eig_J")]
    pub eig_j: Vec<ComplexValue>,
    /// λ = λmax + kβ‖Jd‖ (1/s), `null` when J has no finite k.
    pub observer_rate: Option<f64>,
    /// λmax of J.
    pub lambda_max: f64,
    /// k of Lemma 4.
    pub k_transient: Option<f64>,
    /// min over eig J of −Re λ/|λ|.
    pub min_damping: f64,
    /// ‖F‖₂.
    pub f_norm: f64,
    /// max(k1, k2, k3, k4) of the design's gains.
    pub gain_max: f64,
    /// Largest d̄ with [0, d̄] certified for the uncertain sliding motion (robust criteria).
    pub certified_delay: Option<f64>,
    /// The criterion still held at the chart's cap: `certified_delay` is then a lower bound
    /// (the cap), not the criterion's limit.
    pub certified_delay_at_cap: bool,
    /// Whether the design is valid.
    pub valid: bool,
    /// The failed conditions' ids.
    pub reasons: Vec<String>,
    /// Some |K_ij| within 1 % of the search box.
    pub on_box: bool,
}

/// `POST /api/surfaces`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SurfaceSet {
    /// Non-dominated candidates, by increasing ‖F‖.
    pub candidates: Vec<Candidate>,
    /// Index of the default choice in `candidates` ([`choose`]), `null` if none is valid.
    pub chosen: Option<usize>,
    /// The rule that chose it.
    pub rule: String,
    /// The dominance axes.
    pub objectives: [&'static str; 3],
    /// Objective evaluations of the search.
    pub evaluations: usize,
    /// The search box |K_ij| ≤ k_box.
    pub k_box: f64,
    /// Wall time (ms).
    pub search_ms: f64,
    /// Notes (e.g. p = m: a single surface).
    pub notes: Vec<String>,
}

/// One evaluated point of the search: (rate/ρ, damping, ‖F‖/‖F0‖, K).
#[derive(Debug, Clone)]
struct Point {
    rate: f64,
    damping: f64,
    f_rel: f64,
    k: Vec<f64>,
}

/// a dominates b (minimising rate and f, maximising damping).
fn dominates(a: (f64, f64, f64), b: (f64, f64, f64)) -> bool {
    let no_worse = a.0 <= b.0 && a.1 >= b.1 && a.2 <= b.2;
    let better = a.0 < b.0 || a.1 > b.1 || a.2 < b.2;
    no_worse && better
}

/// Indices of the non-dominated entries of `v` (first of equal ones kept).
fn non_dominated(v: &[(f64, f64, f64)]) -> Vec<usize> {
    (0..v.len())
        .filter(|&i| !v.iter().enumerate().any(|(j, &o)| j != i && (dominates(o, v[i]) || (o == v[i] && j < i))))
        .collect()
}

/// min over eig J of −Re λ/|λ| (1 for an empty spectrum).
pub fn min_damping(j: &DMatrix<f64>) -> f64 {
    eigenvalues(j).iter().map(|z| if z.norm() > 0.0 { -z.re / z.norm() } else { 0.0 }).fold(1.0, f64::min)
}

/// The default choice (module doc): an index into `c`.
pub fn choose(c: &[Candidate]) -> Option<usize> {
    let damped: Vec<usize> =
        (0..c.len()).filter(|&i| c[i].valid && c[i].min_damping >= 0.5 && c[i].observer_rate.is_some()).collect();
    let best = damped.iter().filter_map(|&i| c[i].observer_rate).fold(f64::INFINITY, f64::min);
    if best.is_finite() {
        // Rates are negative: within 10 % of the best means rate ≤ 0.9·best.
        return damped
            .iter()
            .copied()
            .filter(|&i| c[i].observer_rate.is_some_and(|r| r <= 0.9 * best))
            .min_by(|&a, &b| c[a].f_norm.total_cmp(&c[b].f_norm));
    }
    (0..c.len()).filter(|&i| c[i].valid).max_by(|&a, &b| c[a].min_damping.total_cmp(&c[b].min_damping))
}

/// The Pareto set of output surfaces for `req`'s plant and constants (module doc). Only the
/// surface part of `req` is replaced; its seed (`surface.seed` of an output route, else 0)
/// seeds the starts.
/// Fails only when the plant admits no output surface (B or CB rank-deficient).
pub fn surfaces(req: &DesignRequest) -> Result<SurfaceSet, DesignError> {
    let started = std::time::Instant::now();
    let plant = &req.plant;
    let beta = req.constants.beta;
    surface::b_full_rank(plant)?;
    let cb = surface::cb_full_rank(plant)?;
    let f0 = pinv(&cb);
    let nb = left_null_space(&cb);
    let (m, r) = (plant.m(), nb.ncols());
    let dim = m * r;
    let f0_norm = norm2(&f0).max(f64::MIN_POSITIVE);
    let rho = {
        let v = norm2(&plant.a).max(norm2(&plant.ad));
        if v > 0.0 && v.is_finite() { v } else { 1.0 }
    };
    let k_box = BOX_FACTOR * 2.0 * f0_norm;
    let seed = match req.surface {
        SurfaceSpec::Output { seed, .. } => seed,
        _ => 0,
    };
    let restarts = match req.surface {
        SurfaceSpec::Output { restarts, .. } => restarts.max(1),
        _ => 3,
    };
    let mut notes = Vec::new();
    let eval = |k: &[f64]| -> Option<Point> {
        let kmat = DMatrix::from_column_slice(m, r, k);
        let f = &f0 + &kmat * nb.transpose();
        let s = &f * &plant.c;
        let form = surface::regular_form_coarse(plant, &s, beta).ok()?;
        let rate = form.candidates.iter().filter_map(|c| c.rate).fold(f64::INFINITY, f64::min);
        if !rate.is_finite() || !(crate::bounds::lambda_max(&form.j) < 0.0) {
            return None;
        }
        Some(Point { rate: rate / rho, damping: min_damping(&form.j), f_rel: norm2(&f) / f0_norm, k: k.to_vec() })
    };
    let mut points: Vec<Point> = Vec::new();
    let mut evaluations = 0usize;
    if dim == 0 {
        notes.push("p = m: F = (CB)⁻¹ is the only output surface; the set has one candidate".into());
        if let Some(p) = eval(&[]) {
            points.push(p);
        }
        evaluations = 1;
    } else {
        let scale = 2.0 * f0_norm;
        // Per weight: its starts (K = 0 and seeded random ones), searched in parallel.
        let runs: Vec<(Vec<Point>, usize)> = SWEEP
            .par_iter()
            .enumerate()
            .map(|(wi, &w)| {
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(
                    seed ^ (0x9e37_79b9_7f4a_7c15u64.wrapping_mul(wi as u64 + 1)),
                );
                let mut starts = vec![vec![0.0; dim]];
                for _ in 0..restarts {
                    starts.push((0..dim).map(|_| rng.random_range(-scale..scale)).collect());
                }
                let mut seen = Vec::new();
                let mut evals = 0;
                for x0 in starts {
                    let mut f = |k: &[f64]| {
                        evals += 1;
                        if k.iter().any(|v| v.abs() > k_box) {
                            return 1e6 + k.iter().map(|v| (v.abs() - k_box).max(0.0)).sum::<f64>() / k_box;
                        }
                        match eval(k) {
                            Some(p) => {
                                let v = w * p.rate - (1.0 - w) * p.damping + 0.05 * p.f_rel.ln();
                                seen.push(p);
                                v
                            }
                            None => 1e6,
                        }
                    };
                    surface::nelder_mead(&mut f, &x0, 0.25 * scale, EVALS_PER_START);
                }
                (seen, evals)
            })
            .collect();
        for (seen, e) in runs {
            points.extend(seen);
            evaluations += e;
        }
    }
    // The front of everything evaluated, spread along ‖F‖.
    let axes: Vec<(f64, f64, f64)> = points.iter().map(|p| (p.rate, p.damping, p.f_rel)).collect();
    let mut front: Vec<&Point> = non_dominated(&axes).into_iter().map(|i| &points[i]).collect();
    front.sort_by(|a, b| a.f_rel.total_cmp(&b.f_rel).then(a.rate.total_cmp(&b.rate)));
    let picked: Vec<&Point> = if front.len() <= MAX_CANDIDATES {
        front
    } else {
        (0..MAX_CANDIDATES).map(|i| front[i * (front.len() - 1) / (MAX_CANDIDATES - 1)]).collect()
    };
    // Full designs of the picked surfaces, in parallel.
    let designed: Vec<Result<Candidate, DesignError>> = picked
        .par_iter()
        .map(|p| {
            let kmat = DMatrix::from_column_slice(m, r, &p.k);
            let f = &f0 + &kmat * nb.transpose();
            let mut sub = req.clone();
            sub.surface = SurfaceSpec::Given { f: f.clone() };
            let d = design(&sub)?;
            let g = &d.gains;
            let robust = d
                .sliding
                .delay_chart
                .as_ref()
                .and_then(|ch| {
                    ch.certified
                        .iter()
                        .filter(|c| c.criterion.starts_with("robust_"))
                        .max_by(|a, b| a.h_max.total_cmp(&b.h_max))
                })
                .map(|c| (c.h_max, c.hit_cap));
            let form = &d.surface.form;
            Ok(Candidate {
                f: d.surface.f.clone(),
                s: d.surface.s.clone(),
                k: kmat,
                eig_j: d.surface.eig_j.clone(),
                observer_rate: form.candidates.iter().filter_map(|c| c.rate).reduce(f64::min),
                lambda_max: crate::bounds::lambda_max(&form.j),
                k_transient: form.transient.as_ref().map(|t| t.k),
                min_damping: min_damping(&form.j),
                f_norm: norm2(&d.surface.f),
                gain_max: g.k1.max(g.k2).max(g.k3).max(g.k4),
                certified_delay: robust.map(|r| r.0),
                certified_delay_at_cap: robust.is_some_and(|r| r.1),
                valid: d.valid,
                reasons: d.reasons.iter().map(|r| r.id.clone()).collect(),
                on_box: surface::on_box(&p.k, k_box),
            })
        })
        .collect();
    let mut all = Vec::with_capacity(designed.len());
    for c in designed {
        match c {
            Ok(c) => all.push(c),
            Err(e) => notes.push(format!("a surface of the front could not be designed and was left out: {e}")),
        }
    }
    // Non-dominance on the full designs' values (k on the fine grid may reorder the rates).
    let axes: Vec<(f64, f64, f64)> =
        all.iter().map(|c| (c.observer_rate.unwrap_or(f64::INFINITY), c.min_damping, c.f_norm)).collect();
    let keep = non_dominated(&axes);
    let candidates: Vec<Candidate> = keep.into_iter().map(|i| all[i].clone()).collect();
    if candidates.len() < 3 && dim > 0 {
        notes.push(format!("the front found has {} non-dominated surface(s) only", candidates.len()));
    }
    let chosen = choose(&candidates);
    Ok(SurfaceSet {
        candidates,
        chosen,
        rule: "among valid candidates with min_damping ≥ 0.5, the smallest ‖F‖ whose observer rate is within 10 % of their best; without one, the valid candidate with the best damping".into(),
        objectives: ["observer_rate ↓", "min_damping ↑", "f_norm ↓"],
        evaluations,
        k_box,
        search_ms: started.elapsed().as_secs_f64() * 1e3,
        notes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dominance_on_three_axes() {
        assert!(dominates((-2.0, 0.6, 1.0), (-1.0, 0.5, 1.0)));
        assert!(!dominates((-2.0, 0.4, 1.0), (-1.0, 0.5, 1.0)));
        assert!(!dominates((-1.0, 0.5, 1.0), (-1.0, 0.5, 1.0)));
        let v = [(-1.0, 0.5, 1.0), (-2.0, 0.6, 1.0), (-3.0, 0.1, 2.0), (-2.0, 0.6, 1.0)];
        assert_eq!(non_dominated(&v), vec![1, 2]);
    }

    #[test]
    fn damping_of_known_spectra() {
        // eig = −1 ± i: damping 1/√2; −2 (real): 1.
        let j = nalgebra::dmatrix![-1.0, 1.0, 0.0; -1.0, -1.0, 0.0; 0.0, 0.0, -2.0];
        assert!((min_damping(&j) - 0.5f64.sqrt()).abs() < 1e-12);
    }
}
