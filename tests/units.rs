//! Verdicts that do not depend on units (README "Units and the LMI margin").
//!
//! Changing the model's time unit by a factor s maps x' = A x + Ad x(t − d) + … to
//! x' = sA x + sAd x(t − d/s) + …: the same system, so every stability verdict, every
//! certificate and every relative LMI margin must be the same, and every certified delay must
//! scale by 1/s. Each test below sweeps s ∈ {1e-6, 1e-3, 1, 1e3, 1e6}.
//!
//! The expectations are independent of the program: the scalar boundary |b| < a√(1 − τD) is
//! derived by hand (2×2 determinant of the LK LMI), the published Jensen value 4.472 of the
//! classic plant is from the literature, and everything else is "the same as at s = 1".

use ftsmc_studio::design::{DesignReport, design};
use ftsmc_studio::lmi::{self, LmiResult, LmiSettings, SlidingData};
use ftsmc_studio::request::{DesignRequest, DesignRequestDto};
use nalgebra::{DMatrix, dmatrix};
use rand::{Rng, SeedableRng};
use serde_json::{Value, json};

const SCALES: [f64; 5] = [1e-6, 1e-3, 1.0, 1e3, 1e6];

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs())
}

/// Margins equal to 1e-6 relative — unless both are at the solver's noise level (within
/// 10 × margin_tol of 0, where clarabel's 1e-8 accuracy is all there is), where only the
/// verdict is compared.
fn same_margin(a: &LmiResult, b: &LmiResult) -> bool {
    let floor = 10.0 * a.margin_tol.max(b.margin_tol);
    (a.margin.abs() <= floor && b.margin.abs() <= floor) || close(a.margin, b.margin, 1e-6)
}

/// Same decision and the same relative margin as the reference.
fn assert_same(reference: &LmiResult, other: &LmiResult, what: &str) {
    assert_eq!(other.feasible, reference.feasible, "{what}: {other:?}");
    assert!(other.decided, "{what} must be decided: {other:?}");
    assert!(same_margin(reference, other), "{what}: margin {} vs {}", other.margin, reference.margin);
}

#[test]
fn scalar_delay_independent_boundary_holds_in_every_unit() {
    // x' = −a x + b x(t − d(t)), |d'| ≤ τD: the LK LMI [−2aP + Q, bP; bP, −(1 − τD)Q] ≺ 0 has a
    // solution iff |b| < a√(1 − τD) (its determinant (2aP − Q)(1 − τD)Q − b²P² > 0 is best at
    // Q = aP√(1 − τD)·… ; the boundary is where the best determinant vanishes).
    let settings = LmiSettings::default();
    for tau_d in [0.0, 0.3] {
        let edge = (1.0f64 - tau_d).sqrt();
        for (factor, holds) in [(0.9, true), (0.999, true), (-0.999, true), (1.001, false), (1.1, false)] {
            let at = |s: f64| lmi::lk_delay_independent(&dmatrix![-s], &dmatrix![factor * edge * s], tau_d, &settings);
            let reference = at(1.0);
            assert_eq!(reference.feasible, Some(holds), "τD = {tau_d}, b = {factor}·a√(1 − τD): {reference:?}");
            for s in SCALES {
                assert_same(&reference, &at(s), &format!("τD = {tau_d}, factor {factor}, s = {s}"));
            }
        }
    }
}

/// J stable, Jd a random perturbation of size `spread`: small spreads give feasible draws,
/// large ones infeasible ones.
fn random_pair(rng: &mut rand_chacha::ChaCha8Rng, r: usize, spread: f64) -> (DMatrix<f64>, DMatrix<f64>) {
    let mut j = DMatrix::from_fn(r, r, |_, _| rng.random_range(-1.0..1.0));
    for i in 0..r {
        j[(i, i)] -= 1.5 + rng.random_range(0.0..1.0);
    }
    let jd = DMatrix::from_fn(r, r, |_, _| rng.random_range(-spread..spread));
    (j, jd)
}

#[test]
fn observer_sliding_and_lk_certificates_are_unit_free_on_random_data() {
    let settings = LmiSettings::default();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(13);
    let (mut feasible, mut infeasible) = (0, 0);
    for case in 0..6 {
        let r = 2 + case % 2;
        let (j, jd) = random_pair(&mut rng, r, if case < 3 { 0.6 } else { 2.5 });
        let d = DMatrix::from_fn(r, 1, |_, _| rng.random_range(-0.5..0.5));
        let e = DMatrix::from_fn(1, r, |_, _| rng.random_range(-0.5..0.5));
        let dd = DMatrix::from_fn(r, 1, |_, _| rng.random_range(-0.3..0.3));
        let ed = DMatrix::from_fn(1, r, |_, _| rng.random_range(-0.3..0.3));
        let tau_d = if case % 3 == 0 { 0.2 } else { 0.0 };
        // Time scaling: rates (J, Jd, D̄, D̄d) × s; Ē, Ēd are output maps and stay.
        let criteria = |s: f64| {
            let data = SlidingData { a: &j * s, ad: &jd * s, d: &d * s, dd: &dd * s, e: e.clone(), ed: ed.clone() };
            [
                ("observer (17)", lmi::observer_lmi(&data.a, &data.ad, tau_d, &settings)),
                ("delay-independent LK", lmi::lk_delay_independent(&data.a, &data.ad, tau_d, &settings)),
                ("sliding LK (38)", lmi::sliding_lk_delay_independent(&data, tau_d, &settings)),
                ("sliding (37)", lmi::sliding_paper(&data, 1.1, 1.1, &settings)),
            ]
        };
        let reference = criteria(1.0);
        for (_, r) in &reference {
            match r.feasible {
                Some(true) => feasible += 1,
                Some(false) => infeasible += 1,
                None => panic!("undecided at s = 1: {r:?}"),
            }
        }
        for s in SCALES {
            for ((name, r0), (_, rs)) in reference.iter().zip(criteria(s).iter()) {
                assert_same(r0, rs, &format!("case {case}, {name}, s = {s}"));
            }
        }
    }
    assert!(feasible > 0 && infeasible > 0, "the draws exercise both verdicts: {feasible} / {infeasible}");
}

#[test]
fn certified_delays_scale_with_the_time_unit() {
    // The classic plant A = [−2 0; 0 −0.9], Ad = [−1 0; −1 −1]: Jensen's criterion certifies
    // h ≤ 4.472 (published), never more. In units scaled by s: A·s, Ad·s, h/s; the search cap
    // and tolerance are given in the same units.
    let settings = LmiSettings::default();
    let a = dmatrix![-2.0, 0.0; 0.0, -0.9];
    let ad = dmatrix![-1.0, 0.0; -1.0, -1.0];
    type Search = fn(&DMatrix<f64>, &DMatrix<f64>, &LmiSettings, f64, f64) -> lmi::DelayBoundResult;
    let searches: [(&str, Search); 3] = [
        ("jensen", |a, ad, s, tol, cap| lmi::max_delay_jensen(a, ad, 0.0, s, tol, cap)),
        ("wirtinger", |a, ad, s, tol, cap| lmi::max_delay_wirtinger(a, ad, s, tol, cap)),
        ("jensen_rcc τD = 0.3", |a, ad, s, tol, cap| lmi::max_delay_jensen(a, ad, 0.3, s, tol, cap)),
    ];
    for (name, search) in searches {
        let h_at = |s: f64| search(&(&a * s), &(&ad * s), &settings, 1e-3 / s, 10.0 / s);
        let reference = h_at(1.0);
        assert!(reference.certified && !reference.hit_cap, "{name}: {reference:?}");
        if name == "jensen" {
            assert!(reference.h_max <= 4.4721 && reference.h_max > 4.40, "{name}: h* = {}", reference.h_max);
        }
        for s in SCALES {
            let r = h_at(s);
            assert!(
                close(r.h_max * s, reference.h_max, 1e-3),
                "{name}, s = {s}: h*·s = {} vs {}",
                r.h_max * s,
                reference.h_max
            );
            assert_eq!(r.undecided_solves, 0, "{name}, s = {s}");
        }
    }
}

fn request(v: Value) -> DesignRequest {
    DesignRequest::try_from(serde_json::from_value::<DesignRequestDto>(v).expect("DTO parses")).expect("valid request")
}

fn scale_matrix(v: &Value, s: f64) -> Value {
    let m: Vec<Vec<f64>> = match v {
        Value::String(text) => ftsmc_studio::matrix_text::parse_matrix(text)
            .expect("matrix literal")
            .row_iter()
            .map(|r| r.iter().copied().collect())
            .collect(),
        other => serde_json::from_value(other.clone()).expect("nested rows"),
    };
    json!(m.iter().map(|r| r.iter().map(|x| x * s).collect::<Vec<_>>()).collect::<Vec<_>>())
}

/// The time-scaled twin of a design request: A, Ad, B, D, Dd × s; d̄ / s; a Route A spectrum
/// × s; a given F / s. Everything else (C, E, Ed, kξ, km, τD, the constants) unchanged.
fn twin(v: &Value, s: f64) -> Value {
    let mut t = v.clone();
    for key in ["A", "Ad", "B", "D", "Dd"] {
        if let Some(m) = v["plant"].get(key) {
            t["plant"][key] = scale_matrix(m, s);
        }
    }
    t["plant"]["delay"]["max"] = json!(v["plant"]["delay"]["max"].as_f64().expect("d̄") / s);
    if let Some(f) = v["surface"].get("F") {
        t["surface"]["F"] = scale_matrix(f, 1.0 / s);
    }
    if let Some(ev) = v["surface"].get("eigenvalues").and_then(Value::as_array) {
        t["surface"]["eigenvalues"] = json!(
            ev.iter()
                .map(|z| match z {
                    Value::Array(pair) => json!([pair[0].as_f64().unwrap() * s, pair[1].as_f64().unwrap() * s]),
                    x => json!(x.as_f64().unwrap() * s),
                })
                .collect::<Vec<_>>()
        );
    }
    t
}

fn lmis(r: &DesignReport) -> [(&'static str, &LmiResult); 3] {
    [("observer", &r.observer.lmi), ("sliding (37)", &r.sliding.paper), ("sliding LK", &r.sliding.lk_delay_independent)]
}

fn assert_twins(base: &Value, what: &str) {
    let r0 = design(&request(base.clone())).expect("design computes");
    let ids0: Vec<String> = r0.reasons.iter().map(|f| f.id.clone()).collect();
    for s in SCALES {
        let rs = design(&request(twin(base, s))).expect("twin design computes");
        let ids: Vec<String> = rs.reasons.iter().map(|f| f.id.clone()).collect();
        assert_eq!(rs.verdict, r0.verdict, "{what}, s = {s}: {ids:?} vs {ids0:?}");
        assert_eq!(ids, ids0, "{what}, s = {s}");
        for ((name, l0), (_, ls)) in lmis(&r0).iter().zip(lmis(&rs).iter()) {
            assert_eq!(ls.feasible, l0.feasible, "{what}, {name}, s = {s}");
            if l0.margin.is_finite() {
                assert!(same_margin(l0, ls), "{what}, {name}, s = {s}: {} vs {}", ls.margin, l0.margin);
            }
        }
        // F → F/s.
        let f0 = &r0.surface.f;
        let fs = &rs.surface.f * s;
        assert!((&fs - f0).norm() <= 1e-6 * f0.norm(), "{what}, s = {s}: F·s = {fs} vs {f0}");
        // The delay chart: the same certified delays in the twin's unit.
        if let (Some(c0), Some(cs)) = (&r0.sliding.delay_chart, &rs.sliding.delay_chart) {
            for (e0, es) in c0.certified.iter().zip(&cs.certified) {
                assert_eq!(es.criterion, e0.criterion);
                assert!(
                    close(es.h_max * s, e0.h_max, 1e-6),
                    "{what}, {}, s = {s}: h_max·s = {} vs {}",
                    e0.criterion,
                    es.h_max * s,
                    e0.h_max
                );
            }
        }
        if let (Some(d0), Some(ds)) = (&r0.sliding.delay_dependent, &rs.sliding.delay_dependent) {
            assert_eq!(ds.certified, d0.certified, "{what}, s = {s}");
            assert!(close(ds.h_max * s, d0.h_max, 1e-6), "{what}, s = {s}: h*·s = {} vs {}", ds.h_max * s, d0.h_max);
        }
    }
}

#[test]
fn design_twins_of_every_example_with_the_surface_given() {
    for e in ftsmc_studio::examples::EXAMPLES {
        let mut v: Value = serde_json::from_str(e.json).expect("example JSON");
        v.as_object_mut().expect("object").remove("simulation");
        // The surface the example's own route chooses, given explicitly.
        let r = design(&request(v.clone())).expect("design computes");
        if r.surface.route == ftsmc_studio::surface::Route::Output {
            let f: Vec<Vec<f64>> = r.surface.f.row_iter().map(|row| row.iter().copied().collect()).collect();
            v["surface"] = json!({"route": "given", "F": f});
        }
        assert_twins(&v, &format!("{} (given surface)", e.id));
    }
}

#[test]
fn design_twins_of_every_example_with_its_own_route() {
    for e in ftsmc_studio::examples::EXAMPLES {
        let mut v: Value = serde_json::from_str(e.json).expect("example JSON");
        v.as_object_mut().expect("object").remove("simulation");
        assert_twins(&v, e.id);
    }
}
