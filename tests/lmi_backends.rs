//! The LMI results under the built-in pure-Rust LAPACK and under OpenBLAS must agree.
//!
//! This test computes a fixed set of certificates (hand-checkable scalar boundaries, the
//! standard delay benchmark, and the example designs' LMIs) and writes their verdicts and
//! margins to `artifacts/lmi-<backend>.json`. `.ci/run` runs it once per backend
//! (`cargo test --release --test lmi_backends` and the same with `--features openblas`) and
//! compares the two files (`.ci/compare_lmi.py`): verdicts and the examples' design verdicts
//! must be identical, margins above the solver's noise floor equal to 1e-6 relative, and
//! bisected delays within two bisection tolerances. The studio's own interior-point method
//! (the default solver) uses no LAPACK, so every entry is recorded a second time solved by
//! clarabel (keys ending in `_clarabel`), whose PSD cones do.

use ftsmc_studio::design::design;
use ftsmc_studio::lmi::{self, LmiSettings, LmiSolver};
use ftsmc_studio::request::{DesignRequest, DesignRequestDto};
use nalgebra::dmatrix;
use serde_json::{Value, json};

const BACKEND: &str = if cfg!(feature = "openblas") { "openblas" } else { "builtin" };

fn entry(r: &lmi::LmiResult) -> Value {
    json!({"feasible": r.feasible, "margin": r.margin, "margin_tol": r.margin_tol, "status": r.status.to_string()})
}

#[test]
fn lmi_results_are_recorded_for_backend_comparison() {
    let mut out = serde_json::Map::new();
    for (solver, suffix) in [(LmiSolver::Ipm, ""), (LmiSolver::Clarabel, "_clarabel")] {
        record(solver, suffix, &mut out);
    }
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("artifacts");
    std::fs::create_dir_all(&dir).expect("artifacts dir");
    let path = dir.join(format!("lmi-{BACKEND}.json"));
    std::fs::write(&path, serde_json::to_string_pretty(&Value::Object(out)).expect("json")).expect("write");
    eprintln!("LMI results for backend {BACKEND} written to {}", path.display());
}

/// The fixed set of certificates solved by `solver`, keys ending in `suffix`.
fn record(solver: LmiSolver, suffix: &str, out: &mut serde_json::Map<String, Value>) {
    let s = LmiSettings::builder().solver(solver).build();
    // e' = −e + b e(t − d): delay-independently stable iff |b| < 1.
    for b in [0.9, 1.1] {
        let r = lmi::observer_lmi(&dmatrix![-1.0], &dmatrix![b], 0.0, &s);
        assert_eq!(r.is_feasible(), b < 1.0, "b = {b}");
        out.insert(format!("observer_scalar_b{b}{suffix}"), entry(&r));
    }
    let a = dmatrix![-2.0, 0.0; 0.0, -0.9];
    let ad = dmatrix![-1.0, 0.0; -1.0, -1.0];
    let dd = lmi::max_delay_jensen(&a, &ad, 0.0, &s, 1e-3, 10.0);
    // Literature value of the Jensen criterion on this benchmark: 4.472 (exact limit 6.17);
    // a certified delay never exceeds the criterion's own boundary.
    assert!(dd.h_max > 4.40 && dd.h_max <= 4.4721, "h* = {}", dd.h_max);
    out.insert(format!("jensen_benchmark_h_max{suffix}"), json!(dd.h_max));
    out.insert(format!("jensen_benchmark_tol{suffix}"), json!(dd.tol_secs));
    for e in ftsmc_studio::examples::EXAMPLES {
        let id = e.id;
        let dto: DesignRequestDto = serde_json::from_str(e.json).expect("json");
        let mut req = DesignRequest::try_from(dto).expect("request");
        req.lmi.solver = solver;
        let r = design(&req).expect("design");
        out.insert(format!("{id}_observer{suffix}"), entry(&r.observer.lmi));
        out.insert(format!("{id}_sliding_paper{suffix}"), entry(&r.sliding.paper));
        out.insert(format!("{id}_sliding_lk{suffix}"), entry(&r.sliding.lk_delay_independent));
        let ids: Vec<&str> = r.reasons.iter().map(|f| f.id.as_str()).collect();
        out.insert(format!("{id}_verdict{suffix}"), json!({"valid": r.valid, "failed": ids}));
        if let Some(dd) = &r.sliding.delay_dependent {
            out.insert(format!("{id}_delay_dependent_h_max{suffix}"), json!(dd.h_max));
            out.insert(format!("{id}_delay_dependent_tol{suffix}"), json!(dd.tol_secs));
        }
    }
}
