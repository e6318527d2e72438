//! Observer-error LMI (17), corrected (SPEC §3), and the nominal delay-independent
//! Lyapunov–Krasovskii condition for `x' = A x + Ad x(t − d(t))`.
//!
//! Both are the same LMI in different letters. With V = eᵀK1e + ∫_{t−d(t)}^{t} eᵀK2e ds
//! along e' = J e + Jd e(t − d(t)), |d'| ≤ τD < 1:
//!
//! ```text
//!   V' ≤ [e; e_d]ᵀ [ Jᵀ K1 + K1 J + K2    K1 Jd        ] [e; e_d]
//!                  [ Jdᵀ K1               −(1 − τD) K2 ]
//! ```
//!
//! so the LMI `< 0` with K1 ≻ 0, K2 ≻ 0 proves asymptotic stability for every delay
//! (delay-independent; τD = 0 for a constant delay).
//!
//! The paper prints (17) as `[J K1 + K1 Jᵀ + K2, K1 Jd⁻¹; Jdᵀ K1, −K2] < 0`. That matrix is
//! not symmetric (its (1,2) block must be the transpose of `Jdᵀ K1`, i.e. `K1 Jd`), `Jd⁻¹`
//! need not exist, and the derivative of eᵀK1e along e' = J e + … gives `Jᵀ K1 + K1 J`, not
//! `J K1 + K1 Jᵀ`. The corrected form above is what the studio solves (SPEC §3).

use nalgebra::DMatrix;

use super::certificate::{LmiResult, solve_and_certify};
use super::criteria::{InputError, square_pair, tau};
use super::model::{Affine, BlockLmi, LmiProblem};
use super::solve::LmiSettings;

/// The printed form of (17), quoted in every observer result.
pub const PAPER_17: &str = "paper's printed (17): [J K1 + K1 Jᵀ + K2, K1 Jd⁻¹; Jdᵀ K1, −K2] < 0 — \
not symmetric (the (1,2) block must be the transpose of Jdᵀ K1, i.e. K1 Jd), Jd⁻¹ need not exist, \
and d/dt(eᵀK1e) along e' = Je + Jd e_d gives Jᵀ K1 + K1 J; solved instead (SPEC §3): \
[Jᵀ K1 + K1 J + K2, K1 Jd; Jdᵀ K1, −(1 − τD) K2] < 0, K1 > 0, K2 > 0";

/// The LMI `[AᵀP + PA + Q, P Ad; AdᵀP, −(1 − τD) Q] ≺ 0`, P ≻ 0, Q ≻ 0.
pub(crate) fn lk_di_problem(
    a: &DMatrix<f64>,
    ad: &DMatrix<f64>,
    tau_d: f64,
    p_name: &str,
    q_name: &str,
    lmi_name: &str,
) -> LmiProblem {
    let n = a.nrows();
    let mut prob = LmiProblem::new();
    let p = prob.sym_pd(p_name, n);
    let q = prob.sym_pd(q_name, n);
    let mut l = BlockLmi::new(lmi_name, vec![n, n]);
    l.add(0, 0, Affine::x_a(p, a).he() + Affine::var(q));
    l.add(1, 0, Affine::at_x(ad, p));
    l.add(1, 1, Affine::var(q).scale(-(1.0 - tau_d)));
    prob.add_lmi(l);
    prob
}

fn check_pair(a_name: &str, a: &DMatrix<f64>, ad_name: &str, ad: &DMatrix<f64>, tau_d: f64) -> Result<(), InputError> {
    square_pair((a_name, ad_name), a, ad)?;
    tau(tau_d)
}

/// Observer-error LMI (17), corrected (SPEC §3): is e' = J e + Jd e(t − d(t)) asymptotically
/// stable for every delay with |d'| ≤ τD? Variables `K1`, `K2`.
pub fn observer_lmi(j: &DMatrix<f64>, jd: &DMatrix<f64>, tau_d: f64, settings: &LmiSettings) -> LmiResult {
    const NAME: &str = "observer_lmi_17_corrected";
    if let Err(e) = check_pair("J", j, "Jd", jd, tau_d) {
        let mut r = LmiResult::invalid(NAME, e);
        r.notes.push(PAPER_17.into());
        return r;
    }
    let prob = lk_di_problem(j, jd, tau_d, "K1", "K2", "(17) corrected");
    let mut r = solve_and_certify(NAME, &prob, settings);
    r.notes.push(PAPER_17.into());
    r.params.insert("tau_d".into(), tau_d);
    r
}

/// Delay-independent LK condition for x' = A x + Ad x(t − d(t)), |d'| ≤ τD < 1 (the nominal
/// version of SPEC §6's (38), used by `/api/lmi`). Variables `P`, `Q`.
pub fn lk_delay_independent(a: &DMatrix<f64>, ad: &DMatrix<f64>, tau_d: f64, settings: &LmiSettings) -> LmiResult {
    const NAME: &str = "lk_delay_independent";
    if let Err(e) = check_pair("A", a, "Ad", ad, tau_d) {
        return LmiResult::invalid(NAME, e);
    }
    let prob = lk_di_problem(a, ad, tau_d, "P", "Q", "[AᵀP + PA + Q, P Ad; AdᵀP, −(1 − τD) Q] < 0");
    let mut r = solve_and_certify(NAME, &prob, settings);
    r.notes.push(
        "V = xᵀPx + ∫_{t−d(t)}^{t} xᵀQx ds; certifies every delay d(t) ≥ 0 with |d'(t)| ≤ τD (delay-independent)"
            .into(),
    );
    r.params.insert("tau_d".into(), tau_d);
    r
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::spectral_abscissa;
    use nalgebra::dmatrix;
    use proptest::prelude::*;

    /// e' = −a e + b e(t − d) is stable for every delay iff |b| < a (a > 0); with a
    /// time-varying delay and this functional the boundary is |b| < a √(1 − τD).
    #[test]
    fn scalar_boundary_is_exact() {
        let s = LmiSettings::default();
        for a in [0.5, 1.0, 7.0] {
            let ok = observer_lmi(&dmatrix![-a], &dmatrix![0.9 * a], 0.0, &s);
            assert!(ok.is_feasible(), "a = {a}: {ok:?}");
            // The 2×2 LMI [−2aK1 + K2, bK1; bK1, −K2] by hand: negative definite iff its
            // (1,1) entry is negative and its determinant positive.
            let (k1, k2) =
                (ok.variables["K1"].as_matrix().unwrap()[(0, 0)], ok.variables["K2"].as_matrix().unwrap()[(0, 0)]);
            let (m11, m12, m22) = (-2.0 * a * k1 + k2, 0.9 * a * k1, -k2);
            assert!(k1 > 0.0 && k2 > 0.0 && m11 < 0.0 && m11 * m22 - m12 * m12 > 0.0, "K1 = {k1}, K2 = {k2}");
            let neg = observer_lmi(&dmatrix![-a], &dmatrix![-0.9 * a], 0.0, &s);
            assert!(neg.is_feasible(), "a = {a}, b < 0: {neg:?}");
            let bad = observer_lmi(&dmatrix![-a], &dmatrix![1.1 * a], 0.0, &s);
            assert!(bad.is_infeasible(), "a = {a}: {bad:?}");
            assert!(bad.margin < bad.margin_tol, "{bad:?}");
        }
        let tau_d: f64 = 0.36; // √(1 − τD) = 0.8
        let ok = observer_lmi(&dmatrix![-1.0], &dmatrix![0.75], tau_d, &s);
        assert!(ok.is_feasible(), "{ok:?}");
        let bad = observer_lmi(&dmatrix![-1.0], &dmatrix![0.85], tau_d, &s);
        assert!(bad.is_infeasible(), "{bad:?}");
        assert!(ok.notes.iter().any(|n| n.contains("printed (17)")));
    }

    #[test]
    fn bad_input_is_a_result_not_a_panic() {
        let s = LmiSettings::default();
        let r = observer_lmi(&dmatrix![f64::NAN], &dmatrix![0.0], 0.0, &s);
        assert_eq!(r.status, crate::lmi::LmiStatus::InvalidInput);
        assert_eq!(r.feasible, None, "invalid input is no decision");
        let r = observer_lmi(&DMatrix::zeros(0, 0), &DMatrix::zeros(0, 0), 0.0, &s);
        assert_eq!((r.status, r.feasible), (crate::lmi::LmiStatus::InvalidInput, None), "{r:?}");
        let r = observer_lmi(&dmatrix![-1.0, 0.0; 0.0, -1.0], &dmatrix![0.0], 0.0, &s);
        assert!(r.notes[0].contains("Jd must be 2×2"), "{:?}", r.notes);
        let r = lk_delay_independent(&dmatrix![-1.0], &dmatrix![0.0], 1.0, &s);
        assert_eq!(r.status, crate::lmi::LmiStatus::InvalidInput);
        assert!(serde_json::to_string(&r).is_ok());
    }

    #[test]
    fn two_state_nominal_lk() {
        // Benchmark system of the delay-dependent tests: A + Ad Hurwitz but |Ad| too large
        // relative to A's second mode: not delay-independently stable (it loses stability at
        // h ≈ 6.17), so the delay-independent condition must fail.
        let a = dmatrix![-2.0, 0.0; 0.0, -0.9];
        let ad = dmatrix![-1.0, 0.0; -1.0, -1.0];
        let r = lk_delay_independent(&a, &ad, 0.0, &LmiSettings::default());
        assert!(r.is_infeasible(), "{r:?}");
        // A strongly damped system is.
        let r = lk_delay_independent(
            &dmatrix![-3.0, 1.0; 0.0, -3.0],
            &dmatrix![0.5, 0.0; 0.3, -0.5],
            0.0,
            &LmiSettings::default(),
        );
        assert!(r.is_feasible(), "{r:?}");
        assert!(r.variables.contains_key("P") && r.variables.contains_key("Q"));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]
        /// Whenever the criterion says feasible, the LMI rebuilt here from K1, K2 holds, and the
        /// necessary conditions of delay-independent stability hold: J Hurwitz (from the
        /// (1,1) block) and J + Jd Hurwitz (zero delay).
        #[test]
        fn feasible_implies_certificate(n in 1usize..4,
                                        entries in proptest::collection::vec(-2.0f64..2.0, 18),
                                        shift in 0.0f64..3.0) {
            let j = DMatrix::from_fn(n, n, |r, c| entries[r * 3 + c] - if r == c { shift } else { 0.0 });
            let jd = DMatrix::from_fn(n, n, |r, c| 0.5 * entries[9 + r * 3 + c]);
            let res = observer_lmi(&j, &jd, 0.0, &LmiSettings::default());
            if res.is_feasible() {
                // Rebuilt here, not through certificate.rs: [JᵀK1 + K1J + K2, K1Jd; JdᵀK1, −K2].
                let (k1, k2) = (res.variables["K1"].as_matrix().unwrap().clone(), res.variables["K2"].as_matrix().unwrap().clone());
                let mut m = DMatrix::<f64>::zeros(2 * n, 2 * n);
                m.view_mut((0, 0), (n, n)).copy_from(&(j.transpose() * &k1 + &k1 * &j + &k2));
                m.view_mut((0, n), (n, n)).copy_from(&(&k1 * &jd));
                m.view_mut((n, 0), (n, n)).copy_from(&(jd.transpose() * &k1));
                m.view_mut((n, n), (n, n)).copy_from(&(-&k2));
                let sym = (&m + m.transpose()) * 0.5;
                prop_assert!(sym.symmetric_eigen().eigenvalues.max() < 0.0);
                prop_assert!(k1.symmetric_eigen().eigenvalues.min() > 0.0 && k2.symmetric_eigen().eigenvalues.min() > 0.0);
                prop_assert!(spectral_abscissa(&j) < 0.0);
                prop_assert!(spectral_abscissa(&(&j + &jd)) < 0.0);
            }
        }
    }
}
