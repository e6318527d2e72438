//! Controller gains: Theorem 1 (23) for Case 1 and Theorem 2 (33) for Case 2 (SPEC §5).
//!
//! The controller (22)/(32) is
//!
//! ```text
//! u = −k1 σ − (k2 (‖ẑ‖ + η) + k3 + k4 ‖σ_d‖) σ/‖σ‖        (σ/‖σ‖ := 0 at σ = 0)
//! ```
//!
//! **Case 1 (23)**: k1 > km‖B‖ + ‖SAB‖, k2 > ‖SAW‖ + ε1‖SAdW‖ + km‖W‖(1 + ε1),
//! k3 > kξ + α, k4 > km‖B‖ + ‖SAdB‖. The matched parametric uncertainty D Σ E x = B(B⁺D)ΣEx
//! is not in (23); the derived bounds fold it into the lumped disturbance with
//! km_eff = km + max(‖B⁺D‖‖E‖, ‖B⁺Dd‖‖Ed‖); the paper's bounds use km literally.
//!
//! **Case 2 (33)** as printed: k̄1 > ‖SAB‖ + ‖SD‖‖EB‖ + km‖B‖,
//! k̄2 > ‖SAW‖ + ε2‖SAdW‖ + (ε2 + 1)‖SDd‖‖EdW‖ + km(ε2 + 1)‖W‖, k̄3 > kξ + α,
//! k̄4 > ‖SAdB‖ + ‖SDd‖‖EdB‖ + km‖B‖. The proof's step (36) needs on ‖z‖:
//! ‖SAW‖ + ‖SD‖‖EW‖ + ε2(‖SAdW‖ + ‖SDd‖‖EdW‖) + km(1 + ε2)‖W‖ — the printed k̄2 drops
//! ‖SD‖‖EW‖. The `derived` rule takes the larger of the two; `paper` takes (33) literally.
//!
//! Gains are bound × (1 + margin). The reaching time obeys t_r ≤ ‖σ(0)‖/α.

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use crate::linalg::{norm2, pinv};
use crate::params::GainRule;
use crate::plant::Plant;

/// Case 1 (matched) or Case 2 (mismatched).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Case {
    /// Case 1: controller (22), gains (23), bound η1 of (18).
    Matched,
    /// Case 2: controller (32), gains (33), bound η2 of (27).
    Mismatched,
}

/// Lower bounds on the four gains.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GainBounds {
    /// Bound on k1.
    pub k1: f64,
    /// Bound on k2.
    pub k2: f64,
    /// Bound on k3.
    pub k3: f64,
    /// Bound on k4.
    pub k4: f64,
}

/// The gains and both sets of bounds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Gains {
    /// k1 (or k̄1).
    pub k1: f64,
    /// k2.
    pub k2: f64,
    /// k3.
    pub k3: f64,
    /// k4.
    pub k4: f64,
    /// The rule used.
    pub rule: GainRule,
    /// The margin: gain = bound × (1 + margin).
    pub margin: f64,
    /// Bounds derived from the proofs (26)/(36).
    pub bounds_derived: GainBounds,
    /// Bounds as printed in (23)/(33).
    pub bounds_paper: GainBounds,
    /// derived − paper, per gain.
    pub difference: GainBounds,
    /// km_eff of Case 1 (km plus the folded matched uncertainty); equals km in Case 2.
    pub k_m_effective: f64,
    /// Notes on what was folded or corrected.
    pub notes: Vec<String>,
}

/// The norms the gain formulas use (all spectral norms).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GainNorms {
    /// ‖SAB‖.
    pub sab: f64,
    /// ‖SAW‖.
    pub saw: f64,
    /// ‖SAdW‖.
    pub sadw: f64,
    /// ‖SAdB‖.
    pub sadb: f64,
    /// ‖B‖.
    pub b: f64,
    /// ‖W‖.
    pub w: f64,
    /// ‖SD‖‖EB‖.
    pub sd_eb: f64,
    /// ‖SD‖‖EW‖.
    pub sd_ew: f64,
    /// ‖SDd‖‖EdW‖.
    pub sdd_edw: f64,
    /// ‖SDd‖‖EdB‖.
    pub sdd_edb: f64,
    /// ‖B⁺D‖‖E‖.
    pub bpd_e: f64,
    /// ‖B⁺Dd‖‖Ed‖.
    pub bpdd_ed: f64,
}

impl GainNorms {
    /// Compute the norms for a plant, S and W.
    pub fn new(plant: &Plant, s: &DMatrix<f64>, w: &DMatrix<f64>) -> Self {
        let b = &plant.b;
        let bp = pinv(b);
        GainNorms {
            sab: norm2(&(s * &plant.a * b)),
            saw: norm2(&(s * &plant.a * w)),
            sadw: norm2(&(s * &plant.ad * w)),
            sadb: norm2(&(s * &plant.ad * b)),
            b: norm2(b),
            w: norm2(w),
            sd_eb: norm2(&(s * &plant.d)) * norm2(&(&plant.e * b)),
            sd_ew: norm2(&(s * &plant.d)) * norm2(&(&plant.e * w)),
            sdd_edw: norm2(&(s * &plant.dd)) * norm2(&(&plant.ed * w)),
            sdd_edb: norm2(&(s * &plant.dd)) * norm2(&(&plant.ed * b)),
            bpd_e: norm2(&(&bp * &plant.d)) * norm2(&plant.e),
            bpdd_ed: norm2(&(&bp * &plant.dd)) * norm2(&plant.ed),
        }
    }
}

/// Case 1 bounds (23) with a given km.
pub fn case1_bounds(nrm: &GainNorms, k_m: f64, k_xi: f64, alpha: f64, eps: f64) -> GainBounds {
    GainBounds {
        k1: k_m * nrm.b + nrm.sab,
        k2: nrm.saw + eps * nrm.sadw + k_m * nrm.w * (1.0 + eps),
        k3: k_xi + alpha,
        k4: k_m * nrm.b + nrm.sadb,
    }
}

/// Case 2 bounds as printed in (33).
pub fn case2_bounds_paper(nrm: &GainNorms, k_m: f64, k_xi: f64, alpha: f64, eps: f64) -> GainBounds {
    GainBounds {
        k1: nrm.sab + nrm.sd_eb + k_m * nrm.b,
        k2: nrm.saw + eps * nrm.sadw + (eps + 1.0) * nrm.sdd_edw + k_m * (eps + 1.0) * nrm.w,
        k3: k_xi + alpha,
        k4: nrm.sadb + nrm.sdd_edb + k_m * nrm.b,
    }
}

/// Case 2 bounds needed by the proof's step (36).
pub fn case2_bounds_proof(nrm: &GainNorms, k_m: f64, k_xi: f64, alpha: f64, eps: f64) -> GainBounds {
    GainBounds {
        k1: nrm.sab + nrm.sd_eb + k_m * nrm.b,
        k2: nrm.saw + nrm.sd_ew + eps * (nrm.sadw + nrm.sdd_edw) + k_m * (1.0 + eps) * nrm.w,
        k3: k_xi + alpha,
        k4: nrm.sadb + nrm.sdd_edb + k_m * nrm.b,
    }
}

fn max_bounds(a: GainBounds, b: GainBounds) -> GainBounds {
    GainBounds { k1: a.k1.max(b.k1), k2: a.k2.max(b.k2), k3: a.k3.max(b.k3), k4: a.k4.max(b.k4) }
}

/// Gains for the case and rule (SPEC §5).
pub fn gains(plant: &Plant, nrm: &GainNorms, case: Case, rule: GainRule, alpha: f64, eps: f64, margin: f64) -> Gains {
    let (k_m, k_xi) = (plant.k_m, plant.k_xi);
    let mut notes = Vec::new();
    let (derived, paper, k_m_effective) = match case {
        Case::Matched => {
            let km_eff = k_m + nrm.bpd_e.max(nrm.bpdd_ed);
            if km_eff > k_m {
                notes.push(format!(
                    "Case 1: the matched uncertainty is folded into the lumped disturbance, km_eff = km + max(‖B⁺D‖‖E‖, ‖B⁺Dd‖‖Ed‖) = {k_m} + {:.4e} = {km_eff:.4e}; the paper's (23) omits it",
                    km_eff - k_m
                ));
            }
            (case1_bounds(nrm, km_eff, k_xi, alpha, eps), case1_bounds(nrm, k_m, k_xi, alpha, eps), km_eff)
        }
        Case::Mismatched => {
            let proof = case2_bounds_proof(nrm, k_m, k_xi, alpha, eps);
            let paper = case2_bounds_paper(nrm, k_m, k_xi, alpha, eps);
            if proof.k2 > paper.k2 {
                notes.push(format!(
                    "Case 2: the proof's step (36) needs k2 > {:.6e}, more than the printed (33) bound {:.6e} (it drops ‖SD‖‖EW‖ = {:.4e})",
                    proof.k2, paper.k2, nrm.sd_ew
                ));
            }
            (max_bounds(proof, paper), paper, k_m)
        }
    };
    let used = match rule {
        GainRule::Derived => derived,
        GainRule::Paper => paper,
    };
    let f = 1.0 + margin;
    Gains {
        k1: used.k1 * f,
        k2: used.k2 * f,
        k3: used.k3 * f,
        k4: used.k4 * f,
        rule,
        margin,
        bounds_derived: derived,
        bounds_paper: paper,
        difference: GainBounds {
            k1: derived.k1 - paper.k1,
            k2: derived.k2 - paper.k2,
            k3: derived.k3 - paper.k3,
            k4: derived.k4 - paper.k4,
        },
        k_m_effective,
        notes,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::PlantParts;
    use nalgebra::dmatrix;

    /// Plant with hand-computable norms: n = 2, m = 1, A = [[0, 1], [2, 3]], Ad = [[0, 0], [1, 0]],
    /// B = e2, S = [1 1] (SB = 1), W = [1; −1] (SW = 0).
    fn plant() -> Plant {
        Plant::new(PlantParts {
            a: dmatrix![0.0, 1.0; 2.0, 3.0],
            ad: dmatrix![0.0, 0.0; 1.0, 0.0],
            b: dmatrix![0.0; 1.0],
            c: DMatrix::identity(1, 2),
            d: Some(dmatrix![1.0; 0.0]),
            e: Some(dmatrix![0.5, 0.0]),
            dd: Some(dmatrix![0.0; 2.0]),
            ed: Some(dmatrix![0.0, 0.25]),
            k_xi: 0.3,
            k_m: 0.2,
            delay_max_secs: 0.1,
            delay_rate_bound: 0.0,
        })
        .unwrap()
    }

    #[test]
    fn norms_by_hand() {
        let p = plant();
        let s = dmatrix![1.0, 1.0];
        let w = dmatrix![1.0; -1.0];
        let n = GainNorms::new(&p, &s, &w);
        // SA = [2, 4]; SAB = 4; SAW = 2 − 4 = −2 ⇒ 2. SAd = [1, 0]: SAdW = 1, SAdB = 0.
        assert!((n.sab - 4.0).abs() < 1e-12);
        assert!((n.saw - 2.0).abs() < 1e-12);
        assert!((n.sadw - 1.0).abs() < 1e-12);
        assert!(n.sadb.abs() < 1e-12);
        assert!((n.w - 2f64.sqrt()).abs() < 1e-12);
        // SD = 1, EB = 0, EW = 0.5; SDd = 2, EdW = −0.25, EdB = 0.25.
        assert!(n.sd_eb.abs() < 1e-12);
        assert!((n.sd_ew - 0.5).abs() < 1e-12);
        assert!((n.sdd_edw - 0.5).abs() < 1e-12);
        assert!((n.sdd_edb - 0.5).abs() < 1e-12);
        // B⁺ = [0 1]: B⁺D = 0; B⁺Dd = 2, ‖Ed‖ = 0.25.
        assert!(n.bpd_e.abs() < 1e-12);
        assert!((n.bpdd_ed - 0.5).abs() < 1e-12);
    }

    #[test]
    fn case2_formulas_by_hand() {
        let p = plant();
        let n = GainNorms::new(&p, &dmatrix![1.0, 1.0], &dmatrix![1.0; -1.0]);
        let (alpha, eps, margin) = (0.5, 1.5, 0.1);
        let g = gains(&p, &n, Case::Mismatched, GainRule::Paper, alpha, eps, margin);
        // (33): k1 > 4 + 0 + 0.2·1 = 4.2; k2 > 2 + 1.5·1 + 2.5·0.5 + 0.2·2.5·√2 = 4.75 + 0.5√2;
        // k3 > 0.3 + 0.5 = 0.8; k4 > 0 + 0.5 + 0.2 = 0.7.
        let k2p = 4.75 + 0.5 * 2f64.sqrt();
        assert!((g.bounds_paper.k1 - 4.2).abs() < 1e-12);
        assert!((g.bounds_paper.k2 - k2p).abs() < 1e-12);
        assert!((g.bounds_paper.k3 - 0.8).abs() < 1e-12);
        assert!((g.bounds_paper.k4 - 0.7).abs() < 1e-12);
        assert!((g.k2 - k2p * 1.1).abs() < 1e-12);
        // (36): k2 > 2 + 0.5 + 1.5(1 + 0.5) + 0.2·2.5·√2 = 4.75 + 0.5√2 — equal here.
        assert!((g.bounds_derived.k2 - k2p).abs() < 1e-12);
    }

    #[test]
    fn case1_folds_matched_uncertainty() {
        let p = plant();
        let n = GainNorms::new(&p, &dmatrix![1.0, 1.0], &dmatrix![1.0; -1.0]);
        let g = gains(&p, &n, Case::Matched, GainRule::Derived, 0.5, 1.5, 0.1);
        // km_eff = 0.2 + max(0, 0.5) = 0.7; k1 > 0.7·1 + 4 = 4.7; paper k1 > 0.2 + 4 = 4.2.
        assert!((g.k_m_effective - 0.7).abs() < 1e-12);
        assert!((g.bounds_derived.k1 - 4.7).abs() < 1e-12);
        assert!((g.bounds_paper.k1 - 4.2).abs() < 1e-12);
        // k2 > 2 + 1.5 + 0.7·√2·2.5.
        assert!((g.bounds_derived.k2 - (3.5 + 0.7 * 2f64.sqrt() * 2.5)).abs() < 1e-12);
        assert!((g.k1 - 4.7 * 1.1).abs() < 1e-12);
    }

    #[test]
    fn case2_derived_exceeds_printed_when_sd_ew_dominates() {
        // Same plant without Dd: ‖SDd‖‖EdW‖ = 0, so (33) has no uncertainty term in k2 while
        // (36) needs ‖SD‖‖EW‖ = 0.5: derived k2 − paper k2 = 0.5 exactly.
        let mut p = plant();
        p.dd = DMatrix::zeros(2, 0);
        p.ed = DMatrix::zeros(0, 2);
        let n = GainNorms::new(&p, &dmatrix![1.0, 1.0], &dmatrix![1.0; -1.0]);
        let g = gains(&p, &n, Case::Mismatched, GainRule::Derived, 0.5, 1.5, 0.1);
        // paper: 2 + 1.5·1 + 0 + 0.2·2.5·√2; derived adds 0.5.
        let paper = 3.5 + 0.5 * 2f64.sqrt();
        assert!((g.bounds_paper.k2 - paper).abs() < 1e-12);
        assert!((g.bounds_derived.k2 - (paper + 0.5)).abs() < 1e-12);
        assert!((g.difference.k2 - 0.5).abs() < 1e-12);
        assert!((g.k2 - (paper + 0.5) * 1.1).abs() < 1e-12);
        assert!(g.notes.iter().any(|n| n.contains("drops")));
    }
}
