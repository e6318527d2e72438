//! Integration tests of the design core (issue "Design core"): hand-worked numbers,
//! property tests on random plants, every malformed-input class, and the examples.

use ftsmc_studio::design::design;
use ftsmc_studio::linalg::norm2;
use ftsmc_studio::request::{DesignRequest, DesignRequestDto};
use nalgebra::DMatrix;
use proptest::prelude::*;
use serde_json::json;

fn request(j: serde_json::Value) -> Result<DesignRequest, ftsmc_studio::request::RequestError> {
    DesignRequest::try_from(serde_json::from_value::<DesignRequestDto>(j).expect("DTO parses"))
}

fn example(id: &str) -> DesignRequest {
    let e = ftsmc_studio::examples::find(id).expect("example exists");
    request(serde_json::from_str(e.json).expect("example is JSON")).expect("example is a valid request")
}

#[test]
fn matched_example_is_a_valid_case1_design() {
    let r = design(&example("matched")).expect("design computes");
    assert!(r.valid, "reasons: {:#?}", r.reasons);
    assert_eq!(r.case.case, ftsmc_studio::gains::Case::Matched);
    // Observer rate negative, LMI (17) feasible (rebuilt by hand in a test below).
    assert!(r.observer.rate.unwrap() < 0.0);
    assert!(r.observer.lmi.is_feasible());
    // SB = I and FC = S for an output surface.
    assert!(r.surface.sb_residual < 1e-12 && r.surface.fc_residual < 1e-12);
    // Case 1: k3 = (kξ + α)(1 + margin) = (0.1 + 0.5)·1.2.
    assert!((r.gains.k3 - 0.72).abs() < 1e-12);
}

#[test]
fn mismatched_example_is_case2_with_both_bounds() {
    let r = design(&example("mismatched")).expect("design computes");
    assert_eq!(r.case.case, ftsmc_studio::gains::Case::Mismatched);
    assert!(r.valid, "reasons: {:#?}", r.reasons);
    assert!(r.sliding.paper.is_feasible() || r.sliding.lk_delay_independent.is_feasible());
    let eta = r.controller.eta.expect("eta dynamics");
    assert!(eta.forcing_const > 0.0, "Case 2 has constant forcing kγ(...)");
}

#[test]
fn route_a_example_is_reported_unrealizable() {
    let r = design(&example("route_a_unrealizable")).expect("design computes");
    assert!(!r.surface.realizable);
    assert!(!r.valid);
    assert!(r.reasons.iter().any(|f| f.id == "surface.realizable"));
    // Route A still assigns the requested spectrum {−2, −3} to J.
    let mut re: Vec<f64> = r.surface.eig_j.iter().map(|z| z.re).collect();
    re.sort_by(f64::total_cmp);
    assert!((re[0] + 3.0).abs() < 1e-8 && (re[1] + 2.0).abs() < 1e-8, "{re:?}");
    // Same plant through Route B (the matched example) is realizable.
    assert!(design(&example("matched")).unwrap().surface.realizable);
}

#[test]
fn infeasible_example_lists_every_failure() {
    let r = design(&example("infeasible")).expect("design computes");
    assert!(!r.valid);
    let ids: Vec<&str> = r.reasons.iter().map(|f| f.id.as_str()).collect();
    // On σ = 0 with x3 = −f x1: x1'' = −f x1, marginal for every F: J not Hurwitz, no rate.
    assert!(ids.contains(&"surface.hurwitz"), "{ids:?}");
    assert!(ids.contains(&"observer.rate"), "{ids:?}");
    assert!(r.surface.eig_j.iter().all(|z| z.re.abs() < 1e-6), "{:?}", r.surface.eig_j);
}

fn base() -> serde_json::Value {
    json!({"plant": {"A": "[0 1 0; 0 0 1; 1 -1 2]", "Ad": "[0 0 0; 0.1 0 0; 0 0 0]",
        "B": "[0; 0; 1]", "C": "[1 0 0; 0 3 1]", "k_xi": 0.0, "k_m": 0.0,
        "delay": {"max": 0.5, "rate_bound": 0.0}}})
}

#[test]
fn malformed_inputs_name_their_field() {
    let cases: Vec<(&str, serde_json::Value, &str)> = vec![
        ("/plant/B", json!("[0; 1]"), "plant.B"),
        ("/plant/A", json!("[1 2; 3 4]"), "plant.Ad"),
        ("/plant/A", json!([]), "plant.A"),
        ("/plant/C", json!("[1 0 0; 0 3]"), "plant.C"),
        ("/plant/Ad", json!("[0 0 0; 0 NaN 0; 0 0 0]"), "plant.Ad"),
        ("/plant/k_m", json!(-1.0), "plant.k_m"),
        ("/plant/delay/rate_bound", json!(1.5), "plant.delay.rate_bound"),
        ("/plant/D", json!("[1; 0; 0]"), "plant.E"),
        ("/plant/Ed", json!("[1 0 0]"), "plant.Dd"),
        // 1e308 is valid JSON; it would stall iterative decompositions, so it is refused.
        ("/plant/A", json!([[1e308, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]), "plant.A"),
        ("/constants/alpha", json!(1e300), "constants.alpha"),
    ];
    for (path, value, field) in cases {
        let mut j = base();
        let key = path.rsplit('/').next().unwrap();
        let parent = if path.starts_with("/constants") { "constants" } else { "plant" };
        if j.pointer(path).is_some() {
            *j.pointer_mut(path).unwrap() = value;
        } else {
            j[parent][key] = value;
        }
        let e = request(j).expect_err(path);
        assert_eq!(e.field(), field, "{path}: {e}");
    }
    // Rank-deficient B (two equal columns) and CB = 0 are typed design errors naming the field.
    let mut j = base();
    j["plant"]["B"] = json!("[0 0; 0 0; 1 1]");
    j["plant"]["C"] = json!("[1 0 0; 0 3 1]");
    let e = design(&request(j).unwrap()).unwrap_err();
    assert_eq!(e.field(), "plant.B", "{e}");
    let mut j = base();
    j["plant"]["C"] = json!("[1 0 0; 0 1 0]");
    let e = design(&request(j).unwrap()).unwrap_err();
    assert_eq!(e.field(), "plant.C", "{e}");
    assert!(e.to_string().contains("CB"));
}

/// A random plant with n ∈ {3, 4, 5}, m ∈ {1, 2}, p = m + 1: entries uniform in [−2, 2].
fn random_plant() -> impl Strategy<Value = serde_json::Value> {
    (3usize..=5, 1usize..=2).prop_flat_map(|(n, m)| {
        let p = m + 1;
        (
            prop::collection::vec(-2.0f64..2.0, n * n),
            prop::collection::vec(-0.3f64..0.3, n * n),
            prop::collection::vec(-2.0f64..2.0, n * m),
            prop::collection::vec(-2.0f64..2.0, p * n),
        )
            .prop_map(move |(a, ad, b, c)| {
                let rows = |v: &[f64], r: usize, cols: usize| -> Vec<Vec<f64>> {
                    (0..r).map(|i| v[i * cols..(i + 1) * cols].to_vec()).collect()
                };
                json!({"plant": {"A": rows(&a, n, n), "Ad": rows(&ad, n, n), "B": rows(&b, n, m),
                    "C": rows(&c, p, n), "delay": {"max": 0.1}},
                    "surface": {"route": "output", "restarts": 1},
                    "options": {"delay_dependent": false}})
            })
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 12, .. ProptestConfig::default() })]

    #[test]
    fn regular_form_identities_hold_on_random_plants(j in random_plant()) {
        let req = request(j).unwrap();
        let Ok(r) = design(&req) else { return Ok(()); }; // rank-deficient draws are typed errors
        let p = &req.plant;
        let (n, m) = (p.n(), p.m());
        let s = &r.surface.s;
        let f = &r.surface.form;
        let eye = |k| DMatrix::<f64>::identity(k, k);
        let scale = norm2(s).max(1.0) * norm2(&f.wg).max(1.0);
        prop_assert!(norm2(&(s * &p.b - eye(m))) < 1e-9 * scale);
        prop_assert!(norm2(&(s * &f.w)) < 1e-9 * scale);
        prop_assert!(norm2(&(&f.wg * &f.w - eye(n - m))) < 1e-9 * scale);
        prop_assert!(norm2(&(&f.wg * &p.b)) < 1e-9 * scale);
        // T T⁻¹ = I.
        prop_assert!(f.t_inverse_residual < 1e-8 * f.t_cond.max(1.0));
        // Route B: FC = S exactly (up to rounding).
        prop_assert!(r.surface.fc_residual < 1e-10);
        // A feasible observer LMI (17) holds when rebuilt here from J, Jd, K1 and K2.
        let l = &r.observer.lmi;
        if l.is_feasible() {
            let m = lmi17_block(&f.j, &f.jd, &matrix_var(l, "K1"), &matrix_var(l, "K2"), 0.0);
            prop_assert!(sym_max_eig(&m) < 0.0, "(17) rebuilt: λmax = {}", sym_max_eig(&m));
        }
    }
}

// ---------------------------------------------------------------------------------------
// Claims of the README that are checked here against hand-derived numbers.
// ---------------------------------------------------------------------------------------

/// λmax of a symmetric matrix, by nalgebra's symmetric eigen-decomposition (not the studio's
/// certificate code).
fn sym_max_eig(m: &DMatrix<f64>) -> f64 {
    let s = (m + m.transpose()) * 0.5;
    s.symmetric_eigen().eigenvalues.max()
}

fn matrix_var(l: &ftsmc_studio::lmi::LmiResult, name: &str) -> DMatrix<f64> {
    match &l.variables[name] {
        ftsmc_studio::lmi::VarValue::Matrix(m) => m.clone(),
        ftsmc_studio::lmi::VarValue::Scalar(s) => DMatrix::from_element(1, 1, *s),
    }
}

/// The observer LMI (17), corrected (README "The method, in files"), rebuilt in the test from
/// the J, Jd of the design and the K1, K2 the solver returned.
fn lmi17_block(j: &DMatrix<f64>, jd: &DMatrix<f64>, k1: &DMatrix<f64>, k2: &DMatrix<f64>, tau_d: f64) -> DMatrix<f64> {
    let q = j.nrows();
    let mut m = DMatrix::<f64>::zeros(2 * q, 2 * q);
    m.view_mut((0, 0), (q, q)).copy_from(&(j.transpose() * k1 + k1 * j + k2));
    m.view_mut((0, q), (q, q)).copy_from(&(k1 * jd));
    m.view_mut((q, 0), (q, q)).copy_from(&(jd.transpose() * k1));
    m.view_mut((q, q), (q, q)).copy_from(&(k2 * -(1.0 - tau_d)));
    m
}

#[test]
fn the_observer_certificate_of_the_examples_holds_when_rebuilt_by_hand() {
    for id in ["matched", "mismatched"] {
        let r = design(&example(id)).expect("design computes");
        let l = &r.observer.lmi;
        assert!(l.is_feasible(), "{id}: {l:?}");
        let (k1, k2) = (matrix_var(l, "K1"), matrix_var(l, "K2"));
        let m = lmi17_block(&r.surface.form.j, &r.surface.form.jd, &k1, &k2, 0.0);
        assert!(sym_max_eig(&m) < 0.0, "{id}: (17) rebuilt from K1, K2 is not negative definite");
        assert!(-sym_max_eig(&-&k1) > 0.0 && -sym_max_eig(&-&k2) > 0.0, "{id}: K1, K2 ≻ 0");
    }
}

#[test]
fn case2_derived_k2_exceeds_the_printed_bound_by_the_dropped_term() {
    // Subtracting the printed (33) k2 from the one step (36) needs (SPEC §5):
    //   (‖SAW‖ + ‖SD‖‖EW‖ + ε(‖SAdW‖ + ‖SDd‖‖EdW‖) + km(1+ε)‖W‖)
    // − (‖SAW‖ + ε‖SAdW‖ + (ε+1)‖SDd‖‖EdW‖ + km(ε+1)‖W‖) = ‖SD‖‖EW‖ − ‖SDd‖‖EdW‖,
    // and the derived rule keeps the larger one: difference = max(0, ‖SD‖‖EW‖ − ‖SDd‖‖EdW‖).
    let req = example("mismatched");
    let r = design(&req).expect("design computes");
    let (s, w, p) = (&r.surface.s, &r.surface.form.w, &req.plant);
    let sd_ew = norm2(&(s * &p.d)) * norm2(&(&p.e * w));
    let sdd_edw = norm2(&(s * &p.dd)) * norm2(&(&p.ed * w));
    let expected = (sd_ew - sdd_edw).max(0.0);
    assert!(expected > 1e-3, "the example must exercise the correction: {sd_ew} vs {sdd_edw}");
    let got = r.gains.bounds_derived.k2 - r.gains.bounds_paper.k2;
    assert!((got - expected).abs() < 1e-10 * (1.0 + expected), "difference {got}, expected {expected}");
    assert!((r.gains.k2 - r.gains.bounds_derived.k2 * (1.0 + r.gains.margin)).abs() < 1e-12 * r.gains.k2);
}

/// x' = A x + B u with A = [a11 1; 0 0], Ad = [b 0; 0 0], B = e2, C = I, σ = F y = K x1 + x2:
/// on σ = 0, x2 = −K x1 and x1' = (a11 − K) x1 + b x1(t − d), so J = a11 − K and Jd = b in
/// every basis (1×1 blocks are basis-invariant).
fn scalar_sliding_plant(a11: f64, b: f64, dmax: f64, surface: serde_json::Value) -> serde_json::Value {
    json!({"plant": {"A": [[a11, 1.0], [0.0, 0.0]], "Ad": [[b, 0.0], [0.0, 0.0]], "B": "[0; 1]",
        "C": "[1 0; 0 1]", "delay": {"max": dmax}},
        "surface": surface, "constants": {"beta": 1.2}})
}

#[test]
fn route_b_observer_rate_objective_searches_the_free_parameter() {
    // With a11 = 0, b = 0: J = −K, Jd = 0; k* = 1 (scalar), so the observer rate is
    // λ = −K and the observer_rate objective wants K as large as the box allows.
    // (CB)⁺ = [0 1], ‖(CB)⁺‖ = 1: the box is |K| ≤ 10·max(1, 2·1) = 20 (README, Route B).
    let r = design(
        &request(scalar_sliding_plant(0.0, 0.0, 0.5, json!({"route": "output", "objective": "observer_rate"})))
            .unwrap(),
    )
    .unwrap();
    let rb = r.surface.route_b.as_ref().expect("route B report");
    assert_eq!(rb.free_parameters, 1, "m(p − m) = 1·(2 − 1)");
    assert!(!rb.fixed_spectrum);
    assert!((rb.k_box - 20.0).abs() < 1e-12, "k_box = {}", rb.k_box);
    assert!(
        matches!(rb.objective, ftsmc_studio::surface::RouteBObjective::ObserverRate),
        "objective {:?}",
        rb.objective
    );
    let k = rb.k[(0, 0)];
    assert!((k - 20.0).abs() < 1e-3, "K = {k}: the optimum is the box edge");
    // F = (CB)⁺ + K Nᵀ = [K 1] and J = −K.
    assert!((r.surface.f[(0, 0)] - k).abs() < 1e-9 && (r.surface.f[(0, 1)] - 1.0).abs() < 1e-9, "{}", r.surface.f);
    assert!((r.surface.eig_j[0].re + k).abs() < 1e-9);
    assert!((rb.objective_value + k).abs() < 1e-6, "objective {} = λ = −K", rb.objective_value);

    // Same seed → the same surface, bit for bit; restarts and seed are honoured.
    let again = |restarts: u32, seed: u64| {
        let j = scalar_sliding_plant(
            0.0,
            0.0,
            0.5,
            json!({"route": "output", "objective": "observer_rate", "restarts": restarts, "seed": seed}),
        );
        design(&request(j).unwrap()).unwrap().surface.route_b.unwrap()
    };
    let (a, b) = (again(4, 7), again(4, 7));
    assert_eq!(a.k[(0, 0)].to_bits(), b.k[(0, 0)].to_bits());
    assert_eq!(a.evaluations, b.evaluations);
    let none = again(0, 1);
    assert!(none.evaluations < a.evaluations, "restarts add evaluations: {} vs {}", none.evaluations, a.evaluations);
}

#[test]
fn design_level_delay_dependent_result_is_on_by_default() {
    // Given F = [1 1] with a11 = 1, b = −1: J = 0, Jd = −1, the sliding motion is
    // z' = −z(t − h). Jensen's criterion for it is feasible iff h < √2 (hand reduction in
    // lmi::delay_dependent's tests); the design bisects with tol = 1e-3·min(cap, 10) = 0.01
    // on (0, cap], cap = max(10 d̄, 10) = 10.
    let given = json!({"route": "given", "F": "[1 1]"});
    let r = design(&request(scalar_sliding_plant(1.0, -1.0, 0.5, given.clone())).unwrap()).unwrap();
    assert!((r.surface.form.j[(0, 0)]).abs() < 1e-12 && (r.surface.form.jd[(0, 0)] + 1.0).abs() < 1e-12);
    let dd = r.sliding.delay_dependent.as_ref().expect("on by default");
    assert_eq!(dd.criterion, "jensen_constant_delay");
    assert!(dd.certified && !dd.hit_cap);
    let sqrt2 = std::f64::consts::SQRT_2;
    assert!(dd.h_max <= sqrt2 && dd.h_max >= sqrt2 - 2.0 * 0.01, "h* = {}", dd.h_max);
    assert!((dd.d_cap - 10.0).abs() < 1e-12 && (dd.tol_secs - 0.01).abs() < 1e-12);
    assert!(!r.warnings.iter().any(|w| w.contains("delay-dependent criterion certifies")), "{:?}", r.warnings);
    // d̄ = 2 > √2: the design says the criterion stops short of d̄.
    let r2 = design(&request(scalar_sliding_plant(1.0, -1.0, 2.0, given)).unwrap()).unwrap();
    assert!(r2.warnings.iter().any(|w| w.contains("only up to")), "{:?}", r2.warnings);
    // Switched off, the report has no delay-dependent entry.
    let mut off = scalar_sliding_plant(1.0, -1.0, 0.5, json!({"route": "given", "F": "[1 1]"}));
    off["options"] = json!({"delay_dependent": false});
    assert!(design(&request(off).unwrap()).unwrap().sliding.delay_dependent.is_none());
}

#[test]
fn lmi17_and_lmi37_verdicts_follow_the_scalar_boundary() {
    // Given F = [K 1] with a11 = 0: J = −K, Jd = b. For e' = −K e + b e(t − d) the
    // delay-independent LMI (17) is feasible iff |b| < K (README; hand 2×2 determinant), and
    // with no uncertainty the sliding LK condition is the same LMI. K = 1:
    for (b, holds) in [(0.8, true), (1.25, false)] {
        let r = design(&request(scalar_sliding_plant(0.0, b, 0.5, json!({"route": "given", "F": "[1 1]"}))).unwrap())
            .unwrap();
        let ids: Vec<&str> = r.reasons.iter().map(|f| f.id.as_str()).collect();
        assert_eq!(r.observer.lmi.is_feasible(), holds, "b = {b}");
        assert_eq!(ids.contains(&"observer.lmi17"), !holds, "b = {b}: {ids:?}");
        assert_eq!(ids.contains(&"sliding.lmi37"), !holds, "b = {b}: {ids:?}");
        assert_eq!(ids.contains(&"sliding.lk_delay_independent"), !holds, "b = {b}: {ids:?}");
        if !holds {
            // A failed LMI is listed, decided, with its signed margin t* − tol < 0.
            let f = r.reasons.iter().find(|f| f.id == "observer.lmi17").unwrap();
            assert!(f.margin.is_some_and(|m| m < 0.0) && !f.undecided, "{f:?}");
        }
    }
}

#[test]
fn beta_self_consistency_is_checked_against_the_fixed_point() {
    // Given F = [2 1] with a11 = 0, b = 0.5: J = −2, Jd = 0.5, λmax = −2, k = 1.01·1.
    // β* solves β = exp(−(λmax + kβ‖Jd‖) d̄) (SPEC §4), found here by bisection on
    // g(β) = β − exp((2 − 0.505 β)·d̄), which is increasing where the rate is negative.
    let dmax = 0.5;
    let g = |beta: f64| beta - ((2.0 - 1.01 * 0.5 * beta) * dmax).exp();
    let (mut lo, mut hi) = (1.0, 3.9);
    assert!(g(lo) < 0.0 && g(hi) > 0.0);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if g(mid) < 0.0 { lo = mid } else { hi = mid }
    }
    let beta_star = 0.5 * (lo + hi);
    let mut j = scalar_sliding_plant(0.0, 0.5, dmax, json!({"route": "given", "F": "[2 1]"}));
    j["constants"]["beta"] = json!(1.5);
    let r = design(&request(j.clone()).unwrap()).unwrap();
    let f = r.reasons.iter().find(|f| f.id == "observer.beta_self_consistency").expect("β = 1.5 < β*");
    let got = r.observer.beta_self_consistent.expect("β*");
    assert!((got - beta_star).abs() < 1e-6, "β* = {got}, by hand {beta_star}");
    assert!((f.margin.unwrap() - (1.5 - beta_star)).abs() < 1e-6, "{f:?}");
    j["constants"]["beta"] = json!(beta_star + 0.01);
    let ok = design(&request(j).unwrap()).unwrap();
    assert!(!ok.reasons.iter().any(|f| f.id == "observer.beta_self_consistency"), "{:?}", ok.reasons);
}

#[test]
fn the_modal_basis_wins_when_j_is_non_normal_in_the_orthonormal_one() {
    // Companion plant, C = I, given S = F = [4 5 1]: on σ = 0, x3 = −4x1 − 5x2 and
    // (x1, x2)' = [0 1; −4 −5](x1, x2): eigenvalues −1 and −4 (λ² + 5λ + 4). In the modal
    // basis J = diag(−1, −4), so k* = sup‖exp(Jt)‖e^{t} = 1 and k = 1.01 exactly; Ad = 0
    // makes both rates λmax = −1, and the tie goes to the smaller k (README: ties by k).
    let j = json!({"plant": {"A": "[0 1 0; 0 0 1; 1 -1 2]", "Ad": "[0 0 0; 0 0 0; 0 0 0]", "B": "[0; 0; 1]",
        "C": "[1 0 0; 0 1 0; 0 0 1]", "delay": {"max": 0.5}},
        "surface": {"route": "given", "F": "[4 5 1]"}});
    let r = design(&request(j).unwrap()).unwrap();
    let mut re: Vec<f64> = r.surface.eig_j.iter().map(|z| z.re).collect();
    re.sort_by(f64::total_cmp);
    assert!((re[0] + 4.0).abs() < 1e-9 && (re[1] + 1.0).abs() < 1e-9, "{re:?}");
    let cand =
        |b: ftsmc_studio::surface::Basis| r.surface.form.candidates.iter().find(|c| c.basis == b).unwrap().clone();
    let modal = cand(ftsmc_studio::surface::Basis::Modal);
    let orth = cand(ftsmc_studio::surface::Basis::Orthonormal);
    assert!((modal.k.unwrap() - 1.01).abs() < 1e-6, "modal k = {:?}", modal.k);
    // The orthonormal basis: k*/1.01 must bound sup_t ‖exp(J t)‖e^{t}, evaluated here densely
    // with nalgebra's matrix exponential on J = W^g A W of an orthonormal W of ker S.
    // An orthonormal basis of ker S by hand: v1 = (5, −4, 0)/√41 (S v1 = 20 − 20 = 0) and
    // v2 = Sᵀ × v1, orthogonal to Sᵀ (so S v2 = 0) and to v1.
    let st = nalgebra::Vector3::new(4.0, 5.0, 1.0);
    let v1 = nalgebra::Vector3::new(5.0, -4.0, 0.0).normalize();
    let v2 = st.cross(&v1).normalize();
    let w = DMatrix::from_columns(&[
        nalgebra::DVector::from_column_slice(v1.as_slice()),
        nalgebra::DVector::from_column_slice(v2.as_slice()),
    ]);
    let b = DMatrix::from_column_slice(3, 1, &[0.0, 0.0, 1.0]);
    let mut t = DMatrix::<f64>::zeros(3, 3);
    t.view_mut((0, 0), (3, 2)).copy_from(&w);
    t.view_mut((0, 2), (3, 1)).copy_from(&b);
    let wg = t.try_inverse().unwrap().rows(0, 2).into_owned();
    let a = DMatrix::from_row_slice(3, 3, &[0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 1.0, -1.0, 2.0]);
    let jo = &wg * &a * &w;
    let dense_sup = (0..=4000)
        .map(|i| {
            let tt = i as f64 * 0.005;
            norm2(&(&jo * tt).exp()) * tt.exp()
        })
        .fold(0.0f64, f64::max);
    assert!(dense_sup > 1.05, "the orthonormal J is visibly non-normal: {dense_sup}");
    let ko = orth.k.unwrap() / 1.01;
    assert!(ko >= dense_sup * (1.0 - 1e-9) && ko <= dense_sup * 1.01, "k*_orth = {ko}, dense {dense_sup}");
    assert_eq!(r.surface.form.basis, ftsmc_studio::surface::Basis::Modal);
}

/// Route B's box on the matched example with the observer_rate objective: C B = [0; 1], so
/// ‖(CB)⁺‖ = 1 and the box is |K| ≤ 10·2·1 = 20; the objective keeps improving towards it
/// (K ≈ 20, the measurement), so the report flags `on_box` and the design warns. The
/// default (balanced) objective stops inside, with damping ≥ 0.5.
#[test]
fn a_surface_on_route_b_box_is_flagged() {
    let e = ftsmc_studio::examples::find("matched").expect("example");
    let mut j: serde_json::Value = serde_json::from_str(e.json).expect("json");
    j["surface"] = json!({"route": "output", "objective": "observer_rate"});
    let r = design(&request(j).expect("request")).expect("design");
    let rb = r.surface.route_b.as_ref().expect("route B");
    assert!((rb.k_box - 20.0).abs() < 1e-12, "k_box = {}", rb.k_box);
    let k = rb.k[(0, 0)];
    assert!(k.abs() >= 0.99 * rb.k_box, "K = {k}");
    assert!(rb.on_box);
    assert!(r.warnings.iter().any(|w| w.starts_with("Route B's K lies on its search box")), "{:?}", r.warnings);
    // The flag is the 1 % rule itself.
    assert!(ftsmc_studio::surface::on_box(&[19.81], 20.0) && !ftsmc_studio::surface::on_box(&[19.79], 20.0));
    assert!(!ftsmc_studio::surface::on_box(&[], 0.0));
    let d = design(&example("matched")).expect("default design");
    let rb = d.surface.route_b.as_ref().expect("route B");
    assert!(!rb.on_box && rb.k[(0, 0)].abs() < 0.5 * rb.k_box, "K = {}", rb.k);
    let damping = d.surface.eig_j.iter().map(|z| -z.re / z.re.hypot(z.im)).fold(1.0, f64::min);
    assert!(damping >= 0.5, "damping {damping}");
    assert!(!d.warnings.iter().any(|w| w.starts_with("Route B's K lies on its search box")));
}

/// The Pareto set of output surfaces (`ftsmc_studio::surfaces`) on the matched example:
/// non-dominated on (observer rate ↓, damping ↑, ‖F‖ ↓); every candidate has S = F C, and eig J
/// equals the non-zero spectrum of (I − B(SB)⁻¹S)A, computed here without W; the default
/// choice follows the documented rule, recomputed here from the candidates.
#[test]
fn the_surface_set_is_a_checked_pareto_front() {
    let req = example("matched");
    let set = ftsmc_studio::surfaces::surfaces(&req).expect("set");
    let c = &set.candidates;
    assert!(c.len() >= 3, "{} candidates: {:?}", c.len(), set.notes);
    let ax =
        |x: &ftsmc_studio::surfaces::Candidate| (x.observer_rate.unwrap_or(f64::INFINITY), x.min_damping, x.f_norm);
    for a in c {
        for b in c {
            let (p, q) = (ax(a), ax(b));
            let dominates = p.0 <= q.0 && p.1 >= q.1 && p.2 <= q.2 && (p.0 < q.0 || p.1 > q.1 || p.2 < q.2);
            assert!(!dominates, "{p:?} dominates {q:?}");
        }
    }
    let (a, b, cm) = (&req.plant.a, &req.plant.b, &req.plant.c);
    let (n, m) = (a.nrows(), b.ncols());
    for x in c {
        assert!((&x.f * cm - &x.s).norm() <= 1e-12 * x.s.norm(), "S ≠ F C");
        let sb = &x.s * b;
        let proj = DMatrix::<f64>::identity(n, n) - b * sb.try_inverse().expect("SB invertible") * &x.s;
        let mut ev: Vec<nalgebra::Complex<f64>> = (&proj * a).complex_eigenvalues().iter().copied().collect();
        ev.sort_by(|p, q| p.norm().total_cmp(&q.norm()));
        let mut nonzero: Vec<(f64, f64)> = ev[m..].iter().map(|z| (z.re, z.im)).collect();
        let mut j: Vec<(f64, f64)> = x.eig_j.iter().map(|z| (z.re, z.im)).collect();
        for v in [&mut nonzero, &mut j] {
            v.sort_by(|p, q| p.0.total_cmp(&q.0).then(p.1.total_cmp(&q.1)));
        }
        assert_eq!(nonzero.len(), j.len());
        for (p, q) in nonzero.iter().zip(&j) {
            assert!(
                (p.0 - q.0).abs() < 1e-8 && (p.1 - q.1).abs() < 1e-8,
                "eig J {j:?} vs sliding spectrum {nonzero:?}"
            );
        }
        let damping = x.eig_j.iter().map(|z| -z.re / z.re.hypot(z.im)).fold(1.0, f64::min);
        assert!((damping - x.min_damping).abs() < 1e-9);
        assert!((ftsmc_studio::linalg::norm2(&x.f) - x.f_norm).abs() < 1e-12);
        // Matched uncertainty leaves the sliding motion nominal: its certified delay is the
        // nominal time-varying criteria's, never missing for want of a robust entry.
        assert!(x.certified_delay.is_some(), "certified delay {:?}", x.certified_delay);
    }
    // The rule: among valid candidates with damping ≥ 0.5, the smallest ‖F‖ within 10 % of the best rate.
    let ok: Vec<usize> = (0..c.len()).filter(|&i| c[i].valid && c[i].min_damping >= 0.5).collect();
    let best = ok.iter().filter_map(|&i| c[i].observer_rate).fold(f64::INFINITY, f64::min);
    let expect = ok
        .iter()
        .copied()
        .filter(|&i| c[i].observer_rate.unwrap() <= 0.9 * best)
        .min_by(|&p, &q| c[p].f_norm.total_cmp(&c[q].f_norm));
    assert_eq!(set.chosen, expect);
    let chosen = &c[set.chosen.expect("a valid, damped candidate")];
    assert!(chosen.min_damping >= 0.5 && chosen.valid && !chosen.on_box);
    // The gains reported are the ones a design with that F uses (designed again here).
    let mut again = req.clone();
    again.surface = ftsmc_studio::surface::SurfaceSpec::Given { f: chosen.f.clone() };
    let g = design(&again).expect("design").gains;
    assert_eq!(chosen.gains, [g.k1, g.k2, g.k3, g.k4]);
    assert_eq!(chosen.gain_max, chosen.gains.iter().copied().fold(f64::MIN, f64::max));
}

/// A front derived by hand (one free parameter, p = m + 1): the triple integrator
/// x1' = x2, x2' = x3, x3' = u with y = (x1, 2x2 + x3) and no delayed term. C B = [0; 1], so
/// (CB)⁺ = [0 1], N = [1; 0] and Route B's family is F = [K 1], S = F C = [K 2 1]. On σ = 0,
/// x3 = −K x1 − 2 x2, so the sliding motion is x1'' + 2 x1' + K x1 = 0: eig J = −1 ± √(1 − K).
/// With Jd = 0 the observer rate is λmax: −1 + √(1 − K) for 0 < K ≤ 1 (damping 1), and −1 for
/// K > 1 (damping 1/√K). ‖F‖ = √(K² + 1). So K > 1 is dominated by K = 1 (same rate, more
/// damping, smaller ‖F‖), and the front is K ∈ (0, 1]: from (rate → 0⁻, ‖F‖ → 1) to
/// (rate = −1, ‖F‖ = √2). The default rule (best damped rate −1, so rate ≤ −0.9) picks the
/// smallest ‖F‖ with √(1 − K) ≤ 0.1, i.e. K ≥ 0.99.
#[test]
fn a_front_derived_by_hand_has_the_right_end_points() {
    let req = request(json!({
        "plant": {"A": "[0 1 0; 0 0 1; 0 0 0]", "Ad": "[0 0 0; 0 0 0; 0 0 0]", "B": "[0; 0; 1]",
                  "C": "[1 0 0; 0 2 1]", "delay": {"max": 0.1}},
        "surface": {"route": "output"}, "constants": {"beta": 1.2, "e0": 1.0}
    }))
    .expect("request");
    let set = ftsmc_studio::surfaces::surfaces(&req).expect("set");
    let c = &set.candidates;
    assert!(c.len() >= 3, "{} candidates", c.len());
    for x in c {
        let k = x.f[(0, 0)];
        assert!((x.f[(0, 1)] - 1.0).abs() < 1e-12 && k > 0.0, "F = {}", x.f);
        let (rate, damping) = if k <= 1.0 { (-1.0 + (1.0 - k).sqrt(), 1.0) } else { (-1.0, 1.0 / k.sqrt()) };
        let r = x.observer_rate.expect("a finite rate");
        // Near the double root K = 1 the spectrum is sensitive to rounding (√ of O(ε)).
        assert!((r - rate).abs() < 1e-6, "K = {k}: rate {r} vs −1 + √(1 − K) = {rate}");
        assert!((x.min_damping - damping).abs() < 1e-6, "K = {k}: damping {} vs {damping}", x.min_damping);
        assert!((x.f_norm - (k * k + 1.0).sqrt()).abs() < 1e-12, "K = {k}: ‖F‖ = {}", x.f_norm);
        assert!(k <= 1.0 + 1e-3, "K = {k} > 1 is dominated by K = 1");
        assert!(!x.on_box && x.valid, "K = {k}: {:?}", x.reasons);
    }
    let slow = c.iter().min_by(|a, b| a.f_norm.total_cmp(&b.f_norm)).expect("candidates");
    let fast =
        c.iter().min_by(|a, b| a.observer_rate.unwrap().total_cmp(&b.observer_rate.unwrap())).expect("candidates");
    assert!(slow.f_norm - 1.0 < 1e-3 && slow.observer_rate.unwrap() > -0.05, "slow end: K = {}", slow.f[(0, 0)]);
    assert!(
        (fast.observer_rate.unwrap() + 1.0).abs() < 1e-3 && (fast.f_norm - 2f64.sqrt()).abs() < 1e-3,
        "fast end: K = {}",
        fast.f[(0, 0)]
    );
    let chosen = &c[set.chosen.expect("a chosen candidate")];
    let k = chosen.f[(0, 0)];
    assert!((0.99..=1.0 + 1e-3).contains(&k), "chosen K = {k}");
    // No candidate with rate ≤ −0.9 has a smaller ‖F‖.
    assert!(c.iter().all(|x| x.observer_rate.unwrap() > -0.9 || x.f_norm >= chosen.f_norm));
}

/// The report without its wall-clock fields (`*_ms`), which no two runs share.
fn without_times(v: &mut serde_json::Value) {
    match v {
        serde_json::Value::Object(m) => {
            m.retain(|k, _| !k.ends_with("_ms"));
            m.values_mut().for_each(without_times);
        }
        serde_json::Value::Array(a) => a.iter_mut().for_each(without_times),
        _ => {}
    }
}

/// The design runs its independent searches (the observer beside the sliding certificates,
/// the delay charts' criteria, the φ2d grid, the interval scans) on rayon's pool: on one
/// thread and on three the whole report is the same, bit for bit, timings aside — for a
/// design whose charts are certified at the cap (`mismatched`, with the robust criteria)
/// and one where the exact map rules every delay out (`infeasible`).
#[test]
fn the_design_does_not_depend_on_the_thread_count() {
    for id in ["mismatched", "infeasible"] {
        let req = example(id);
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
            let mut v = serde_json::to_value(pool.install(|| design(&req)).expect("design computes")).expect("json");
            without_times(&mut v);
            v
        };
        let (one, three) = (run(1), run(3));
        assert!(one["sliding"]["delay_chart"]["certified"].as_array().is_some_and(|c| c.len() >= 4), "{id}");
        assert_eq!(one, three, "{id}: the report depends on the thread count");
    }
}

/// Matched uncertainty does not enter the sliding motion (SPEC §1: W^gD = W^gDd = 0, so
/// D̄ = D̄d = 0 in SPEC §6): a matched design's sliding chart carries no robust criteria —
/// it is the nominal chart, the observer's, with a note saying why — while a mismatched
/// design's has both robust criteria. W^gD is computed here from the report's W^g.
#[test]
fn matched_uncertainty_leaves_the_sliding_chart_nominal() {
    for (id, matched) in [("matched", true), ("route_a_unrealizable", true), ("mismatched", false)] {
        let req = example(id);
        let r = design(&req).expect("design computes");
        let wg = &r.surface.form.wg;
        let enters = norm2(&(wg * &req.plant.d)).max(norm2(&(wg * &req.plant.dd)));
        assert_eq!(enters <= 1e-12 * norm2(wg), matched, "{id}: ‖W^gD‖, ‖W^gDd‖ up to {enters:e}");
        assert_eq!(r.sliding.uncertainty_enters, !matched, "{id}");
        let sliding = r.sliding.delay_chart.as_ref().expect("a sliding chart");
        let observer = r.observer.delay_chart.as_ref().expect("an observer chart");
        let robust = sliding.certified.iter().filter(|c| c.criterion.starts_with("robust_")).count();
        assert_eq!(robust, if matched { 0 } else { 2 }, "{id}");
        // What certifies the uncertain motion: the two time-varying-delay criteria either way.
        let uncertain: Vec<&str> = r.sliding.uncertain_motion_entries().map(|c| c.criterion.as_str()).collect();
        let expect: &[&str] = if matched {
            &["jensen_rcc_time_varying_delay", "wirtinger_rcc_time_varying_delay"]
        } else {
            &["robust_jensen_rcc_time_varying_delay", "robust_wirtinger_rcc_time_varying_delay"]
        };
        assert_eq!(uncertain, expect, "{id}");
        let names =
            |c: &ftsmc_studio::delay::DelayChart| c.certified.iter().map(|e| e.criterion.clone()).collect::<Vec<_>>();
        if matched {
            assert_eq!(names(sliding), names(observer), "{id}");
            assert!(sliding.notes.iter().any(|n| n.contains("matched")), "{id}: {:?}", sliding.notes);
        } else {
            assert_eq!(names(sliding).len(), names(observer).len() + 2, "{id}");
        }
    }
}

/// The design's `sliding.delay_dependent` (read from its delay chart when the chart's Jensen
/// entry certified the cap) is what the bisection gives on its own: the same bound, intervals
/// and solve, for every example whose chart reaches the cap — and, with the chart off, the
/// bisection itself.
#[test]
fn the_delay_bound_read_from_the_chart_is_the_bisections() {
    for id in ["matched", "mismatched", "route_a_unrealizable", "tradeoff"] {
        let req = example(id);
        let r = design(&req).expect("design computes");
        let got = r.sliding.delay_dependent.as_ref().expect("delay-dependent bound requested");
        let chart = r.observer.delay_chart.as_ref().expect("delay chart on by default");
        let jensen = chart.certified.iter().find(|c| c.criterion == got.criterion).expect("chart entry");
        assert!(jensen.hit_cap, "{id}: this test is about charts that certify the cap");
        let alone = ftsmc_studio::delay::chart::max_delay_jensen(
            &r.surface.form.j,
            &r.surface.form.jd,
            req.plant.delay.rate_bound,
            &req.lmi,
            got.tol_secs,
            got.d_cap,
        );
        assert_eq!(got.criterion, alone.criterion, "{id}");
        assert_eq!((got.h_max, got.hit_cap, got.certified), (alone.h_max, alone.hit_cap, alone.certified), "{id}");
        assert_eq!(got.certified_intervals, alone.certified_intervals, "{id}");
        assert_eq!((got.solves, got.undecided_solves), (alone.solves, alone.undecided_solves), "{id}");
        assert_eq!(got.first_uncertified, alone.first_uncertified, "{id}");
        assert_eq!(got.result.feasible, alone.result.feasible, "{id}");
        assert_eq!(got.result.margin, alone.result.margin, "{id}: the same solve gives the same margin");
        assert_eq!(got.notes, alone.notes, "{id}");
        assert_eq!((got.tau_d, got.rate_unknown), (alone.tau_d, alone.rate_unknown), "{id}");
        // Without the chart, the bisection runs itself.
        let mut off = req.clone();
        off.delay_chart = false;
        let r_off = design(&off).expect("design computes");
        let b = r_off.sliding.delay_dependent.as_ref().expect("delay-dependent bound requested");
        assert!(r_off.observer.delay_chart.is_none());
        assert_eq!((b.h_max, b.solves, b.result.margin), (alone.h_max, alone.solves, alone.result.margin), "{id}");
    }
}
