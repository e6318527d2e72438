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
//! **Search.** The front of [`crate::surface::front`] (seeded multi-start Nelder–Mead on seven
//! unit-free scalarisations, every evaluation kept, K in a wide box that only bounds the
//! search: a candidate within 1 % of it is flagged `on_box`); at most [`MAX_CANDIDATES`] of
//! its points, spread evenly along ‖F‖, are
//! designed in full (k on the fine grid, gains, every LMI certificate, the delay charts) with
//! `surface.route = "given"` and that F, in parallel (deterministic: each candidate is an
//! independent design). The final set is filtered for non-dominance again on the full
//! designs' values.
//!
//! **Default choice** ([`choose`]): the rule of [`crate::surface::front::balanced`] — Route B's
//! default objective — on the full designs: among valid candidates with min_damping ≥ 0.5,
//! the smallest ‖F‖ whose observer rate is within 10 % of their best; without one, the valid
//! candidate with the best damping. The rule prefers a well-damped sliding motion and a small
//! output gain to the last few percent of observer rate, which the box-bound optimum of the
//! `observer_rate` objective buys with ever larger F.
//!
//! **Certified delay.** For each candidate, the largest d̄ with [0, d̄] certified for the
//! *uncertain* sliding motion by the design's delay chart
//! ([`crate::design::SlidingReport::uncertain_motion_entries`]: the larger of robust Jensen +
//! RCC and robust Wirtinger + RCC, or of the nominal ones when matched uncertainty does not
//! enter the sliding motion), `null` without a chart. Reported, not a dominance axis.

use nalgebra::DMatrix;
use rayon::prelude::*;
use serde::Serialize;

use crate::design::{DesignError, design};
use crate::linalg::{ComplexValue, norm2};
use crate::request::DesignRequest;
use crate::surface::SurfaceSpec;
use crate::surface::front::{self, min_damping, non_dominated};

/// Most candidates designed in full.
pub const MAX_CANDIDATES: usize = 12;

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
    /// The gains the design would use, [k1, k2, k3, k4].
    pub gains: [f64; 4],
    /// Largest d̄ with [0, d̄] certified for the uncertain sliding motion
    /// ([`crate::design::SlidingReport::uncertain_motion_entries`]).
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

/// The default choice (module doc): an index into `c`.
pub fn choose(c: &[Candidate]) -> Option<usize> {
    let items: Vec<front::Choice> = c
        .iter()
        .map(|x| front::Choice { rate: x.observer_rate, damping: x.min_damping, f: x.f_norm, eligible: x.valid })
        .collect();
    front::rule(&items)
}

/// The Pareto set of output surfaces for `req`'s plant and constants (module doc). Only the
/// surface part of `req` is replaced; its seed (`surface.seed` of an output route, else 0)
/// seeds the starts.
/// Fails only when the plant admits no output surface (B or CB rank-deficient).
pub fn surfaces(req: &DesignRequest) -> Result<SurfaceSet, DesignError> {
    let started = std::time::Instant::now();
    let (seed, restarts) = match req.surface {
        SurfaceSpec::Output { seed, restarts, .. } => (seed, restarts),
        _ => (0, 3),
    };
    let search = front::search(&req.plant, req.constants.beta, seed, restarts)?;
    let mut notes = Vec::new();
    if search.nb.ncols() == 0 {
        notes.push("p = m: F = (CB)⁻¹ is the only output surface; the set has one candidate".into());
    }
    let fr = front::front(&search);
    let picked: Vec<&front::Point> = if fr.len() <= MAX_CANDIDATES {
        fr
    } else {
        (0..MAX_CANDIDATES).map(|i| fr[i * (fr.len() - 1) / (MAX_CANDIDATES - 1)]).collect()
    };
    let (m, r) = (search.f0.nrows(), search.nb.ncols());
    // Full designs of the picked surfaces, in parallel.
    let designed: Vec<Result<Candidate, DesignError>> = picked
        .par_iter()
        .map(|p| {
            let kmat = DMatrix::from_column_slice(m, r, &p.k);
            let f = search.f_of(&p.k);
            let mut sub = req.clone();
            sub.surface = SurfaceSpec::Given { f: f.clone() };
            let d = design(&sub)?;
            let g = &d.gains;
            let robust = d
                .sliding
                .uncertain_motion_entries()
                .max_by(|a, b| a.h_max.total_cmp(&b.h_max))
                .map(|c| (c.h_max, c.hit_cap));
            Ok(Candidate {
                f: d.surface.f.clone(),
                s: d.surface.s.clone(),
                k: kmat,
                eig_j: d.surface.eig_j.clone(),
                observer_rate: d.observer.rate,
                lambda_max: d.observer.lambda_max,
                k_transient: d.observer.k,
                min_damping: min_damping(&d.surface.form.j),
                f_norm: norm2(&d.surface.f),
                gain_max: g.k1.max(g.k2).max(g.k3).max(g.k4),
                gains: [g.k1, g.k2, g.k3, g.k4],
                certified_delay: robust.map(|r| r.0),
                certified_delay_at_cap: robust.is_some_and(|r| r.1),
                valid: d.valid,
                reasons: d.reasons.iter().map(|r| r.id.clone()).collect(),
                on_box: search.on_box(p),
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
    if candidates.len() < 3 && r > 0 {
        notes.push(format!("the front found has {} non-dominated surface(s) only", candidates.len()));
    }
    let chosen = choose(&candidates);
    Ok(SurfaceSet {
        candidates,
        chosen,
        rule: "among valid candidates with min_damping ≥ 0.5, the smallest ‖F‖ whose observer rate is within 10 % of their best; without one, the valid candidate with the best damping".into(),
        objectives: ["observer_rate ↓", "min_damping ↑", "f_norm ↓"],
        evaluations: search.evaluations,
        k_box: search.k_box,
        search_ms: started.elapsed().as_secs_f64() * 1e3,
        notes,
    })
}
