//! The front of Route B's family F = (CB)⁺ + K Nᵀ on three axes, from cheap evaluations
//! (SPEC §2; issue "Designs an engineer would deploy").
//!
//! | axis | definition | better |
//! |---|---|---|
//! | rate | λ = λmax + kβ‖Jd‖ of Lemma 4, best basis of ker S, k on the coarse grid, ÷ ρ | lower |
//! | damping | min over eig J of −Re λ/\|λ\| | higher |
//! | ‖F‖ | ‖F‖₂ ÷ ‖(CB)⁺‖ (≥ 1: (CB)⁺ is the smallest F with F·CB = I) | lower |
//!
//! ρ = max(‖A‖, ‖Ad‖), so every axis is unit-free and the search does not change with the
//! model's units. [`search`] runs a seeded multi-start Nelder–Mead on each of [`SWEEP`]'s
//! scalarisations w·rate − (1 − w)·damping + 0.05·ln‖F‖ and keeps *every* evaluation with a
//! Hurwitz J; [`front`] is their non-dominated subset. The box |K_ij| ≤ [`BOX_FACTOR`]·2‖(CB)⁺‖
//! only bounds the search (a point within 1 % of it is `on_box`).
//!
//! [`balanced`] is the studio's default choice of K (Route B's objective `balanced`): among
//! the front's points with damping ≥ 0.5 and rate < 0, the smallest ‖F‖ whose rate is within
//! 10 % of their best; without such a point, the point of best damping among those with
//! rate < 0; without one, the smallest rate. [`crate::surfaces`] applies the same rule to full
//! designs.

use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rayon::prelude::*;

use super::nelder_mead::nelder_mead;
use super::regular_form::regular_form_coarse;
use super::{SurfaceError, on_box, output_family, rate_scale};
use crate::linalg::{eigenvalues, norm2};
use crate::plant::Plant;

/// Scalarisation weights w of the sweep (see the module doc).
pub const SWEEP: [f64; 7] = [0.0, 0.15, 0.3, 0.5, 0.7, 0.85, 1.0];

/// The search box, in units of 2‖(CB)⁺‖.
pub const BOX_FACTOR: f64 = 100.0;

/// The objective of a K that is not a point (module doc of [`search`]'s penalties).
const PENALTY: f64 = 1e6;

/// Nelder–Mead evaluations per start.
const EVALS_PER_START: usize = 150;

/// One evaluated K.
#[derive(Debug, Clone, PartialEq)]
pub struct Point {
    /// λ / ρ.
    pub rate: f64,
    /// min over eig J of −Re λ/|λ|.
    pub damping: f64,
    /// ‖F‖ / ‖(CB)⁺‖.
    pub f_rel: f64,
    /// K, column-major (m × (p − m)).
    pub k: Vec<f64>,
}

/// Everything the search evaluated.
#[derive(Debug, Clone)]
pub struct Search {
    /// Every evaluated K with J Hurwitz by more than 1e-9·ρ and a finite rate.
    pub points: Vec<Point>,
    /// Objective evaluations (including rejected K).
    pub evaluations: usize,
    /// The box bound on |K_ij|.
    pub k_box: f64,
    /// (CB)⁺.
    pub f0: DMatrix<f64>,
    /// N, the orthonormal basis of the left null space of CB.
    pub nb: DMatrix<f64>,
    /// ρ = max(‖A‖, ‖Ad‖).
    pub rho: f64,
}

impl Search {
    /// F = (CB)⁺ + K Nᵀ for a column-major K.
    pub fn f_of(&self, k: &[f64]) -> DMatrix<f64> {
        let kmat = DMatrix::from_column_slice(self.f0.nrows(), self.nb.ncols(), k);
        &self.f0 + kmat * self.nb.transpose()
    }

    /// Whether `p` lies on the box.
    pub fn on_box(&self, p: &Point) -> bool {
        on_box(&p.k, self.k_box)
    }
}

/// min over eig J of −Re λ/|λ| (1 for an empty spectrum).
pub fn min_damping(j: &DMatrix<f64>) -> f64 {
    eigenvalues(j).iter().map(|z| if z.norm() > 0.0 { -z.re / z.norm() } else { 0.0 }).fold(1.0, f64::min)
}

/// a dominates b on (rate ↓, damping ↑, f ↓).
pub fn dominates(a: (f64, f64, f64), b: (f64, f64, f64)) -> bool {
    let no_worse = a.0 <= b.0 && a.1 >= b.1 && a.2 <= b.2;
    let better = a.0 < b.0 || a.1 > b.1 || a.2 < b.2;
    no_worse && better
}

/// Indices of the non-dominated entries of `v` (the first of equal ones kept).
pub fn non_dominated(v: &[(f64, f64, f64)]) -> Vec<usize> {
    (0..v.len())
        .filter(|&i| !v.iter().enumerate().any(|(j, &o)| j != i && (dominates(o, v[i]) || (o == v[i] && j < i))))
        .collect()
}

/// The search of the module doc. `seed` and `restarts` are Route B's.
pub fn search(plant: &Plant, beta: f64, seed: u64, restarts: usize) -> Result<Search, SurfaceError> {
    let (f0, nb) = output_family(plant)?;
    let (m, r) = (plant.m(), nb.ncols());
    let dim = m * r;
    let f0_norm = norm2(&f0).max(f64::MIN_POSITIVE);
    let rho = rate_scale(plant);
    let k_box = BOX_FACTOR * 2.0 * f0_norm;
    // A K with J Hurwitz and a finite rate is a point; any other K gets a penalty ≥ 1e6 that
    // still falls with λmax(J)/ρ (2e6 when S B is singular), so a simplex started where J is
    // not Hurwitz slides towards where it is instead of stopping on a flat plateau.
    let eval = |k: &[f64]| -> Result<Point, f64> {
        let kmat = DMatrix::from_column_slice(m, r, k);
        let f = &f0 + kmat * nb.transpose();
        let form = regular_form_coarse(plant, &(&f * &plant.c), beta).map_err(|_| 2.0 * PENALTY)?;
        let rate = form.candidates.iter().filter_map(|c| c.rate).fold(f64::INFINITY, f64::min);
        let lmax = crate::bounds::lambda_max(&form.j) / rho;
        // Hurwitz by a margin relative to the plant's rate scale: a spectral abscissa within
        // 1e-9·ρ of 0 is rounding of a marginal J, in whatever units (the search must not
        // change with them).
        if rate.is_finite() && lmax < -1e-9 {
            Ok(Point { rate: rate / rho, damping: min_damping(&form.j), f_rel: norm2(&f) / f0_norm, k: k.to_vec() })
        } else {
            Err(PENALTY + lmax.max(-1.0))
        }
    };
    let mut out = Search { points: Vec::new(), evaluations: 0, k_box, f0: f0.clone(), nb: nb.clone(), rho };
    if dim == 0 {
        out.points.extend(eval(&[]).ok());
        out.evaluations = 1;
        return Ok(out);
    }
    let scale = 2.0 * f0_norm;
    // Per weight: K = 0, plus the `restarts` seeded random starts dealt round-robin over the
    // weights (the sweep itself spreads the searches; default 4 → 11 starts in all). The
    // weights run in parallel, each with its own generator, so the result does not depend on
    // the thread count.
    let runs: Vec<(Vec<Point>, usize)> = SWEEP
        .par_iter()
        .enumerate()
        .map(|(wi, &w)| {
            let stream = 0x9e37_79b9_7f4a_7c15u64.wrapping_mul(wi as u64 + 1);
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ stream);
            let mut starts = vec![vec![0.0; dim]];
            for _ in (wi..restarts).step_by(SWEEP.len()) {
                starts.push((0..dim).map(|_| rng.random_range(-scale..scale)).collect());
            }
            let mut seen = Vec::new();
            let mut evals = 0;
            for x0 in starts {
                let mut f = |k: &[f64]| {
                    evals += 1;
                    if k.iter().any(|v| v.abs() > k_box) {
                        return 3.0 * PENALTY + k.iter().map(|v| (v.abs() - k_box).max(0.0)).sum::<f64>() / k_box;
                    }
                    match eval(k) {
                        Ok(p) => {
                            let v = w * p.rate - (1.0 - w) * p.damping + 0.05 * p.f_rel.ln();
                            seen.push(p);
                            v
                        }
                        Err(penalty) => penalty,
                    }
                };
                nelder_mead(&mut f, &x0, 0.25 * scale, EVALS_PER_START);
            }
            (seen, evals)
        })
        .collect();
    for (seen, e) in runs {
        out.points.extend(seen);
        out.evaluations += e;
    }
    Ok(out)
}

/// The non-dominated points of `s`, by increasing ‖F‖ (then rate).
pub fn front(s: &Search) -> Vec<&Point> {
    let axes: Vec<(f64, f64, f64)> = s.points.iter().map(|p| (p.rate, p.damping, p.f_rel)).collect();
    let mut f: Vec<&Point> = non_dominated(&axes).into_iter().map(|i| &s.points[i]).collect();
    f.sort_by(|a, b| a.f_rel.total_cmp(&b.f_rel).then(a.rate.total_cmp(&b.rate)));
    f
}

/// One entry the default rule weighs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Choice {
    /// Observer rate (any consistent unit; `None`: no finite rate).
    pub rate: Option<f64>,
    /// min over eig J of −Re λ/|λ|.
    pub damping: f64,
    /// ‖F‖ (any consistent unit).
    pub f: f64,
    /// Whether the entry may be chosen at all (e.g. only valid designs).
    pub eligible: bool,
}

/// The rule of the module doc, shared by Route B's `balanced` objective and
/// [`crate::surfaces::choose`]: among eligible entries with a negative rate and damping ≥ 0.5,
/// the smallest ‖F‖ whose rate is within 10 % of their best; without one, the eligible entry
/// with a negative rate and the best damping. An index into `items`.
pub fn rule(items: &[Choice]) -> Option<usize> {
    let stable: Vec<usize> =
        (0..items.len()).filter(|&i| items[i].eligible && items[i].rate.is_some_and(|r| r < 0.0)).collect();
    let rate = |i: usize| items[i].rate.unwrap_or(f64::INFINITY);
    let damped: Vec<usize> = stable.iter().copied().filter(|&i| items[i].damping >= 0.5).collect();
    let best = damped.iter().map(|&i| rate(i)).fold(f64::INFINITY, f64::min);
    if best.is_finite() {
        // Rates are negative: within 10 % of the best means rate ≤ 0.9·best.
        return damped
            .into_iter()
            .filter(|&i| rate(i) <= 0.9 * best)
            .min_by(|&a, &b| items[a].f.total_cmp(&items[b].f));
    }
    stable.into_iter().max_by(|&a, &b| items[a].damping.total_cmp(&items[b].damping))
}

/// The default choice of the module doc among `front`: [`rule`], and without any point of
/// negative rate the smallest rate.
pub fn balanced<'a>(front: &[&'a Point]) -> Option<&'a Point> {
    let items: Vec<Choice> =
        front.iter().map(|p| Choice { rate: Some(p.rate), damping: p.damping, f: p.f_rel, eligible: true }).collect();
    rule(&items).map(|i| front[i]).or_else(|| front.iter().copied().min_by(|a, b| a.rate.total_cmp(&b.rate)))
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

    /// The rule on a hand-made front: best damped rate −2.0; within 10 % means ≤ −1.8; of
    /// (−1.9, f 2) and (−2.0, f 5) the smaller ‖F‖ wins; the undamped −3.0 does not count.
    #[test]
    fn balanced_rule_by_hand() {
        let p = |rate, damping, f_rel| Point { rate, damping, f_rel, k: vec![] };
        let pts = [p(-1.0, 0.9, 1.0), p(-1.9, 0.7, 2.0), p(-2.0, 0.6, 5.0), p(-3.0, 0.2, 9.0)];
        let refs: Vec<&Point> = pts.iter().collect();
        assert_eq!(balanced(&refs), Some(&pts[1]));
        let undamped = [p(-1.0, 0.3, 1.0), p(-2.0, 0.1, 2.0)];
        let refs: Vec<&Point> = undamped.iter().collect();
        assert_eq!(balanced(&refs), Some(&undamped[0]));
    }
}
