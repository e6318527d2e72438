//! Integration tests of the delayed closed-loop simulator (SPEC §8, issue 3).
//!
//! - x' = −x(t − 1), x = 1 on [−1, 0], against the method-of-steps solution (error and the
//!   observed order of RK4 + Hermite);
//! - a coupled linear DDE against an independent solution (augmented matrix exponential);
//! - an initial function given by samples against an exact exponential solution;
//! - the paper's central claim on the example designs: under adversarial Σ, Σd and ζ, σ enters
//!   the band before ‖σ(0)‖/α + allowance, on a seeded Monte Carlo batch;
//! - ‖Σ‖, ‖Σd‖ ≤ 1 and ‖ζ‖ ≤ kξ + km(‖x‖ + ‖x_d‖) at every RK4 stage of every run;
//! - bit-identical batches in rayon pools of 1 and 2 threads;
//! - the Rerun recording read back with rerun's own decoder;
//! - request errors naming the JSON path; divergence stops a run, not the batch.

use std::io::BufReader;

use ftsmc_studio::record::{rrd_bytes, write_rrd};
use ftsmc_studio::sim::{
    Assumption, BatchProgress, RunResult, SimError, SimulateRequest, SimulateRequestDto, SimulationOutcome, simulate,
};
use nalgebra::{DMatrix, DVector};
use serde_json::{Value, json};

fn no_progress(_: BatchProgress) {}

fn request(v: Value) -> SimulateRequest {
    let dto: SimulateRequestDto = serde_json::from_value(v).expect("request JSON");
    SimulateRequest::try_from(dto).expect("valid request")
}

fn run(v: Value) -> SimulationOutcome {
    simulate(&request(v), &no_progress).expect("simulation")
}

/// The 2-state open-loop plant: x1' = −x1(t − 1) (decoupled), x2' = −x2.
fn dde_request(h: f64, horizon: f64) -> Value {
    json!({
        "plant": {"A": [[0, 0], [0, -1]], "Ad": [[-1, 0], [0, 0]], "B": [[0], [1]], "C": [[0, 1]], "delay": {"max": 1.0}},
        "simulation": {"horizon": horizon, "step": h, "controller": "none", "history": {"x0": [1, 1]},
                       "delay": {"kind": "constant", "d": 1.0}, "max_trace_points": 8, "record_runs": 0}
    })
}

/// Method of steps for x' = −x(t − 1), x = 1 on [−1, 0]. On [k − 1, k] the solution is
/// x(t) = Σ_{j=0}^{k} (−1)^j (t − j + 1)^j / j!  (terms with t − j + 1 < 0 vanish):
///
/// - [0, 1]: x' = −1, x(0) = 1 ⇒ x = 1 − t.
/// - [1, 2]: x' = −(1 − (t − 1)) = t − 2, x(1) = 0 ⇒ x = (t − 2)²/2 − 1/2 = 1 − t + (t − 1)²/2.
/// - [2, 3]: with u = t − 2 ∈ [0, 1], s = t − 1 ∈ [1, 2] and s − 2 = u − 1, so
///   x(t − 1) = (u − 1)²/2 − 1/2 = u²/2 − u and x' = −x(t − 1) = u − u²/2. From x(2) = −1/2:
///   x(t) = −1/2 + u²/2 − u³/6 = −1/2 + (t − 2)²/2 − (t − 2)³/6
///        = 1 − t + (t − 1)²/2 − (t − 2)³/6   (same value −1/2 at t = 2, same derivative
///   −1 + (t − 1) − (t − 2)²/2 = u − u²/2), hence x(3) = −1/2 + 1/2 − 1/6 = −1/6.
fn exact_delay_solution(t: f64) -> f64 {
    let mut x = 0.0;
    let mut fact = 1.0;
    for j in 0..64 {
        if j > 0 {
            fact *= j as f64;
        }
        let base = t - j as f64 + 1.0;
        if base < 0.0 {
            break;
        }
        let sign = if j % 2 == 0 { 1.0 } else { -1.0 };
        x += sign * base.powi(j) / fact;
    }
    x
}

#[test]
fn method_of_steps_formula_matches_the_hand_derivation() {
    for &t in &[0.0f64, 0.3, 1.0, 1.7, 2.0, 2.5, 3.0] {
        let by_hand = if t <= 1.0 {
            1.0 - t
        } else if t <= 2.0 {
            1.0 - t + (t - 1.0).powi(2) / 2.0
        } else {
            1.0 - t + (t - 1.0).powi(2) / 2.0 - (t - 2.0).powi(3) / 6.0
        };
        assert!((exact_delay_solution(t) - by_hand).abs() < 1e-14, "t = {t}");
    }
    assert!((exact_delay_solution(3.0) + 1.0 / 6.0).abs() < 1e-15);
}

#[test]
fn delay_equation_error_at_t3() {
    let o = run(dde_request(1e-3, 3.0));
    let r = &o.batch.runs[0];
    assert_eq!(r.final_state.t, 3.0);
    let err = (r.final_state.x[0] - exact_delay_solution(3.0)).abs();
    let err2 = (r.final_state.x[1] - (-3.0f64).exp()).abs();
    println!("x' = −x(t−1): |x(3) − (−1/6)| = {err:.3e} at h = 1e-3; |x2(3) − e^-3| = {err2:.3e}");
    assert!(err < 1e-9, "error {err:e}");
    assert!(err2 < 1e-9);
    assert_eq!(r.metrics.extrapolated_delay_lookups, 0);
}

#[test]
fn delay_equation_observed_order_is_four() {
    // On [0, 3] the pieces are polynomials of degree ≤ 3 and RK4 + Hermite reproduce them to
    // rounding (Simpson and cubic Hermite are exact there). From [3, 4] on, x(t − 1) is of
    // degree ≥ 4 and the truncation error shows: measure at T = 6. The steps divide 1 so
    // that the kinks of the solution at integer t are step points.
    let t_end = 6.0;
    let exact = exact_delay_solution(t_end);
    let hs = [0.1, 0.05, 0.025];
    let errs: Vec<f64> =
        hs.iter().map(|&h| (run(dde_request(h, t_end)).batch.runs[0].final_state.x[0] - exact).abs()).collect();
    let orders: Vec<f64> = errs.windows(2).map(|w| (w[0] / w[1]).log2()).collect();
    println!("x' = −x(t−1) at T = 6: errors {errs:?} at h = {hs:?}; observed orders {orders:.3?}");
    for p in &orders {
        assert!((p - 4.0).abs() < 0.3, "observed order {p}");
    }
}

/// Independent solution of x' = A x + Ad x(t − 1), x = φ (constant) on [−1, 0], at t = K:
/// on [j, j + 1] write X_i(s) = x(s + i) for s ∈ [0, 1]; then X_i' = A X_i + Ad X_{i−1}
/// (X_{−1} = φ). The stacked vector [X_j; X_{j−1}; …; X_0; φ] obeys a linear ODE with a
/// block-bidiagonal matrix M_j, and its initial value is known ([X_{j−1}(1) = x(j), …,
/// X_0(0) = x(0)], i.e. x at the integers) so x(j + 1) is the first block of exp(M_j)·ξ(0).
fn linear_dde_by_expm(a: &DMatrix<f64>, ad: &DMatrix<f64>, phi: &DVector<f64>, k: usize) -> DVector<f64> {
    let n = a.nrows();
    let mut at_int: Vec<DVector<f64>> = vec![phi.clone()]; // x(0), x(1), …
    for j in 0..k {
        let blocks = j + 2; // X_j, …, X_0, φ
        let mut m = DMatrix::zeros(blocks * n, blocks * n);
        for b in 0..=j {
            // block b is X_{j−b}; its delayed partner is block b + 1 (X_{j−b−1} or φ).
            m.view_mut((b * n, b * n), (n, n)).copy_from(a);
            m.view_mut((b * n, (b + 1) * n), (n, n)).copy_from(ad);
        }
        let mut xi0 = DVector::zeros(blocks * n);
        for b in 0..=j {
            // X_{j−b}(0) = x(j − b).
            xi0.rows_mut(b * n, n).copy_from(&at_int[j - b]);
        }
        xi0.rows_mut((j + 1) * n, n).copy_from(phi);
        let xi1 = ftsmc_studio::linalg::expm(&m) * xi0;
        at_int.push(xi1.rows(0, n).into_owned());
    }
    at_int[k].clone()
}

#[test]
fn linear_dde_against_independent_solution() {
    let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -2.0, -1.0]);
    let ad = DMatrix::from_row_slice(2, 2, &[0.0, 0.0, -0.5, 0.3]);
    let phi = DVector::from_vec(vec![1.0, -0.5]);
    let exact = linear_dde_by_expm(&a, &ad, &phi, 4);
    let o = run(json!({
        "plant": {"A": [[0, 1], [-2, -1]], "Ad": [[0, 0], [-0.5, 0.3]], "B": [[0], [1]], "C": [[1, 0]], "delay": {"max": 1.0}},
        "simulation": {"horizon": 4.0, "step": 0.005, "controller": "none", "history": {"x0": [1.0, -0.5]}, "record_runs": 0}
    }));
    let x = &o.batch.runs[0].final_state.x;
    let err = ((x[0] - exact[0]).powi(2) + (x[1] - exact[1]).powi(2)).sqrt();
    println!("2-state linear DDE at t = 4: ‖x − x_expm‖ = {err:.3e} (h = 5e-3), x = {x:?}");
    assert!(err < 1e-8, "error {err:e}");
}

#[test]
fn sampled_initial_function_and_exponential_solution() {
    // x1' = a x1 + b x1(t − 1) has the solution e^{λt} when λ = a + b e^{−λ}; give φ = e^{λt}
    // on [−1, 0] as 2001 samples (piecewise linear, error ≤ Δ²λ²/8 ≈ 8e-9).
    let (lambda, b) = (-0.5f64, 0.3f64);
    let a = lambda - b * (-lambda).exp();
    let samples: Vec<Vec<f64>> = (0..=2000)
        .map(|i| {
            let t = -1.0 + i as f64 / 2000.0;
            vec![t, (lambda * t).exp(), (-t).exp()]
        })
        .collect();
    let o = run(json!({
        "plant": {"A": [[a, 0], [0, -1]], "Ad": [[b, 0], [0, 0]], "B": [[0], [1]], "C": [[0, 1]], "delay": {"max": 1.0}},
        "simulation": {"horizon": 3.0, "step": 0.01, "controller": "none", "history": {"samples": samples}, "record_runs": 0}
    }));
    let x = &o.batch.runs[0].final_state.x;
    let err = (x[0] - (3.0 * lambda).exp()).abs();
    println!("sampled φ, x' = a x + b x(t−1): |x(3) − e^(3λ)| = {err:.3e}");
    assert!(err < 1e-7, "error {err:e}");
    assert!((x[1] - (-3.0f64).exp()).abs() < 1e-8);
}

/// The run breaks no assumption but (possibly) the listed ones, and has no batch-wide reason.
fn covered_except(r: &RunResult, allowed: &[Assumption]) -> bool {
    r.assumption_violations.iter().all(|v| allowed.contains(&v.assumption))
        && r.outside_theory_reasons.len() == r.assumption_violations.len()
}

fn example(name: &str) -> Value {
    let path = format!("{}/examples/{name}.json", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    serde_json::from_str(&text).expect("example JSON")
}

/// A seeded adversarial Monte Carlo batch on an example design. The observer starts from
/// φ̂ = φ(0) (so ‖e(0)‖ = 0 ≤ e0 and the lemmas' premise holds); the horizon is short.
fn adversarial_batch(name: &str) -> Value {
    let mut v = example(name);
    let sim = &mut v["simulation"];
    let x0 = sim["history"]["x0"].clone();
    sim["observer_guess"] = x0;
    sim["horizon"] = json!(4.0);
    sim["step"] = json!(0.001);
    sim["record_runs"] = json!(0);
    sim["scenarios"] = json!([
        {"name": "adversarial", "uncertainty": "adversarial", "disturbance": "adversarial", "seed": 11},
        {"name": "random", "uncertainty": "random_piecewise", "disturbance": "random", "seed": 12, "switch_period": 0.1},
        {"name": "sinusoidal", "uncertainty": "sinusoidal", "disturbance": "sinusoidal", "seed": 13, "omega": 7.0}
    ]);
    sim["monte_carlo"] = json!({"runs": 4, "seed": 2024, "x0_spread": 0.3});
    v
}

#[test]
fn reaching_within_the_bound_under_adversarial_uncertainty() {
    for name in ["matched", "mismatched"] {
        let o = run(adversarial_batch(name));
        assert!(o.design.as_ref().is_some_and(|d| d.valid), "{name}: the example design must be valid");
        assert_eq!(o.batch.runs.len(), 12);
        for r in &o.batch.runs {
            let m = &r.metrics;
            let (tr, bound) = (m.reaching_time.expect("reached"), m.reaching_time_bound.expect("bound"));
            println!(
                "{name} run {:2} ({:>10}): reaching {tr:.3} s ≤ ‖σ(0)‖/α = {bound:.3} s + {:.3} (band {:.3e}); max ‖e‖/η = {:.3}; max ‖Σ‖ = {}, ‖Σd‖ = {}, ‖ζ‖/bound = {}",
                r.index,
                r.scenario.scenario.name.as_deref().unwrap_or(""),
                m.reaching_allowance,
                m.band,
                m.max_e_over_eta.unwrap_or(f64::NAN),
                m.max_uncertainty_norm,
                m.max_delayed_uncertainty_norm,
                m.max_disturbance_ratio
            );
            assert!(!r.diverged, "{name} run {} diverged", r.index);
            assert!(tr <= bound + m.reaching_allowance, "{name} run {}: reached at {tr} > {bound}", r.index);
            assert_eq!(m.reached_within_bound, Some(true));
            assert!(m.final_x_norm < 0.2 * r.traces.x.row(0).iter().map(|v| v * v).sum::<f64>().sqrt().max(1.0));
            // Assumptions 3/4 hold at every RK4 stage (instrumented in the loop).
            assert!(m.max_uncertainty_norm <= 1.0 + 1e-12);
            assert!(m.max_delayed_uncertainty_norm <= 1.0 + 1e-12);
            assert!(m.max_disturbance_ratio <= 1.0 + 1e-12);
        }
        // The adversarial realisations sit on the boundary of the admissible set.
        let adv = &o.batch.runs[0].metrics;
        assert!((adv.max_uncertainty_norm - 1.0).abs() < 1e-12 && (adv.max_disturbance_ratio - 1.0).abs() < 1e-12);
        assert_eq!(o.batch.summary.reached_within_bound_fraction, Some(1.0));
    }
}

#[test]
fn observer_error_stays_below_eta_when_the_lemma_applies() {
    // Matched case: Lemma 4 gives ‖e(t)‖ ≤ η1(t) = k e0 e^{λt} when ‖e(0)‖ ≤ e0. The Monte
    // Carlo offsets (≤ 0.3 per state) make ‖e(0)‖ = ‖W^g offset‖ ≤ ‖W^g‖·0.3·√3: take e0 just
    // above that bound, with W^g of the basis the design chose.
    let mut v = adversarial_batch("matched");
    let wg_norm = {
        let probe = run(v.clone());
        let wg = &probe.design.as_ref().expect("design").surface.form.wg;
        ftsmc_studio::linalg::norm2(wg)
    };
    v["constants"]["e0"] = json!(wg_norm * 0.3 * 3f64.sqrt() * 1.001);
    let o = run(v);
    for r in &o.batch.runs {
        // ‖e(0)‖ ≤ e0 and β hold; ‖z_d‖ ≤ ε‖z‖ does not on these runs (ε = 1.5), which the
        // lemma's bound on e does not use.
        assert!(covered_except(r, &[Assumption::Epsilon]), "{:?}", r.outside_theory_reasons);
        let q = r.metrics.max_e_over_eta.expect("η");
        assert!(q <= 1.0, "run {}: max ‖e‖/η = {q}", r.index);
    }
}

#[test]
fn lemma5_case2_observer_error_stays_below_eta() {
    // Case 2 (mismatched): Lemma 5 gives ‖e(t)‖ ≤ η2(t), η2' = λη2 + forcing (27), when
    // ‖e(0)‖ ≤ e0 — under the lemma's own premises ‖e_d‖ ≤ β‖e‖, ‖z_d‖ ≤ ε‖z‖, ‖z‖ ≤ γ, which
    // the run reports as metrics. e0 is chosen as in the matched test above. (Measured: the
    // bound holds with max ‖e‖/η2 ≤ 0.56 although these runs leave the premises — max ‖z‖
    // 10.4–18.7 > γ = 10, ‖z_d‖/‖z‖ up to 2.2 > ε = 1.5 — so the proof does not cover them.)
    let mut v = adversarial_batch("mismatched");
    let wg_norm = {
        let probe = run(v.clone());
        let d = probe.design.as_ref().expect("design");
        assert_eq!(d.case.case, ftsmc_studio::gains::Case::Mismatched);
        ftsmc_studio::linalg::norm2(&d.surface.form.wg)
    };
    v["constants"]["e0"] = json!(wg_norm * 0.3 * 3f64.sqrt() * 1.001);
    let o = run(v);
    let c = o.design.as_ref().expect("design").constants;
    for r in &o.batch.runs {
        assert!(covered_except(r, &[Assumption::Epsilon, Assumption::Gamma]), "{:?}", r.outside_theory_reasons);
        let m = &r.metrics;
        let q = m.max_e_over_eta.expect("η");
        println!(
            "run {:2}: max ‖e‖/η2 = {q:.3}; max ‖z‖ = {:.3} (γ = {}), max ‖z_d‖/‖z‖ = {:?} (ε = {})",
            r.index,
            m.max_z_norm.unwrap_or(f64::NAN),
            c.gamma,
            m.razumikhin.max_zd_over_z,
            c.epsilon
        );
        assert!(q <= 1.0, "run {}: max ‖e‖/η2 = {q}", r.index);
    }
}

fn bits(o: &SimulationOutcome) -> Vec<u64> {
    o.batch
        .runs
        .iter()
        .flat_map(|r| {
            r.final_state.x.iter().chain(&r.final_state.z_hat).chain([&r.final_state.eta]).map(|v| v.to_bits())
        })
        .collect()
}

#[test]
fn batches_are_identical_across_thread_counts() {
    let mut v = adversarial_batch("mismatched");
    v["simulation"]["horizon"] = json!(1.0);
    v["simulation"]["scenarios"][1]["switch_period"] = json!(0.05);
    // Record the first 3 runs, so that the full-rate traces are compared too.
    v["simulation"]["record_runs"] = json!(3);
    let req = request(v);
    let in_pool = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
        pool.install(|| simulate(&req, &no_progress).expect("simulation"))
    };
    let (a, b) = (in_pool(1), in_pool(2));
    assert_eq!(bits(&a), bits(&b));
    // Everything but the design report (which carries solver wall-clock times) is identical.
    let (ja, jb) = (serde_json::to_string(&a.batch).expect("json"), serde_json::to_string(&b.batch).expect("json"));
    assert!(ja == jb, "the batch JSON differs between 1 and 2 threads");
    // record_runs = 3 ⇒ runs 0, 1, 2 recorded; T = 1 s at h = 1e-3 is 1000 steps and the default
    // record_every = ⌈1000/5000⌉ = 1, so every step point k = 0…1000 is kept: 1001 samples.
    assert_eq!(a.recorded.iter().map(|r| r.index).collect::<Vec<_>>(), vec![0, 1, 2]);
    for r in &a.recorded {
        assert_eq!(r.every, 1);
        assert_eq!(r.t.len(), 1001, "run {}", r.index);
        assert_eq!(r.x.rows(), 1001, "run {}", r.index);
        assert_eq!(r.u.rows(), 1001, "run {}", r.index);
        assert!((r.t[1000] - 1.0).abs() < 1e-12);
    }
    assert_eq!(a.recorded, b.recorded);
    // Different seeds do give different runs (the generator is really used).
    assert_ne!(a.batch.runs[4].final_state.x, a.batch.runs[5].final_state.x);
}

#[test]
fn zoh_and_boundary_layer() {
    let mut v = adversarial_batch("matched");
    v["simulation"]["monte_carlo"] = json!({"runs": 1});
    v["simulation"]["scenarios"] = json!([{"uncertainty": "adversarial", "disturbance": "adversarial", "seed": 1}]);
    let base = run(v.clone());
    v["simulation"]["delta"] = json!(0.02);
    let layer = run(v.clone());
    v["simulation"]["delta"] = json!(0.0);
    v["simulation"]["sample_period"] = json!(0.005);
    let zoh = run(v);
    let (b, l, z) = (&base.batch.runs[0].metrics, &layer.batch.runs[0].metrics, &zoh.batch.runs[0].metrics);
    println!(
        "chattering index: sign {:.3e}, boundary layer δ = 0.02 {:.3e}, ZOH Ts = 5 ms {:.3e}; reaching {:?} / {:?} / {:?}",
        b.chattering_index, l.chattering_index, z.chattering_index, b.reaching_time, l.reaching_time, z.reaching_time
    );
    assert!(l.chattering_index < 0.1 * b.chattering_index);
    for m in [b, l, z] {
        assert_eq!(m.reached_within_bound, Some(true));
    }
    assert!((z.reaching_allowance - 0.01).abs() < 1e-15);
}

#[test]
fn recording_reads_back_with_the_rerun_decoder() {
    use rerun::external::re_log_encoding::DecoderApp;
    use rerun::log::{Chunk, LogMsg};
    let mut v = adversarial_batch("matched");
    v["simulation"]["horizon"] = json!(0.5);
    v["simulation"]["monte_carlo"] = json!({"runs": 1});
    v["simulation"]["record_runs"] = json!(2);
    v["simulation"]["record_every"] = json!(10);
    let o = run(v);
    assert_eq!(o.recorded.len(), 2);
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("runs.rrd");
    write_rrd(&path, &o).expect("write");
    let leftovers: Vec<_> =
        std::fs::read_dir(dir.path()).expect("dir").filter_map(Result::ok).map(|e| e.file_name()).collect();
    assert_eq!(leftovers.len(), 1, "temporary file left behind: {leftovers:?}");
    let from_file = std::fs::read(&path).expect("read");

    // Rows per non-static entity of a decoded recording.
    let rows_per_entity = |bytes: &[u8]| {
        let mut rows = std::collections::BTreeMap::<String, usize>::new();
        for msg in DecoderApp::decode_lazy(BufReader::new(bytes)) {
            if let LogMsg::ArrowMsg(_, arrow) = msg.expect("decodable message") {
                let chunk = Chunk::from_arrow_msg(&arrow).expect("chunk");
                if !chunk.is_static() {
                    *rows.entry(chunk.entity_path().to_string()).or_default() += chunk.num_rows();
                }
            }
        }
        rows
    };
    // The in-memory recording (what the HTTP API stores) has the same content as the file.
    let in_memory = rrd_bytes(&o).expect("bytes");
    assert_eq!(rows_per_entity(&in_memory), rows_per_entity(&from_file));

    let mut paths = std::collections::BTreeMap::<String, usize>::new();
    let mut x_first: Option<Vec<f64>> = None;
    let mut eta_rows = 0;
    for msg in DecoderApp::decode_lazy(BufReader::new(&from_file[..])) {
        let msg = msg.expect("decodable message");
        if let LogMsg::ArrowMsg(_, arrow) = msg {
            let chunk = Chunk::from_arrow_msg(&arrow).expect("chunk");
            let p = chunk.entity_path().to_string();
            *paths.entry(p.clone()).or_default() += chunk.num_rows();
            if p == "/runs/0/x" && !chunk.is_static() {
                assert!(chunk.timelines().keys().any(|k| k.as_str() == "time"));
                let comp = rerun::Scalars::descriptor_scalars().component;
                if let Some(row) = chunk.iter_slices::<f64>(comp).next() {
                    x_first.get_or_insert_with(|| row.to_vec());
                }
            }
            if p == "/runs/0/error/eta" && !chunk.is_static() {
                eta_rows += chunk.num_rows();
            }
        }
    }
    for p in [
        "/design",
        "/summary",
        "/runs/0/info",
        "/runs/0/x",
        "/runs/0/y",
        "/runs/0/sigma",
        "/runs/0/u",
        "/runs/0/z_hat",
        "/runs/0/e",
        "/runs/0/error/norm_e",
        "/runs/0/error/eta",
        "/runs/0/delay",
        "/runs/1/x",
    ] {
        assert!(paths.contains_key(p), "missing {p}; have {:?}", paths.keys().collect::<Vec<_>>());
    }
    // T = 0.5 s at h = 1e-3 is 500 steps; record_every = 10 keeps k = 0, 10, …, 500: 51 samples.
    assert_eq!(eta_rows, 51);
    let rec0 = &o.recorded[0];
    assert_eq!(rec0.t.len(), 51);
    // One Monte Carlo run without x0_spread: x(0) = φ(0) = the example's x0 = [1, −0.5, 0.5].
    assert_eq!(x_first.expect("x values"), vec![1.0, -0.5, 0.5]);
    assert_eq!(rec0.x.row(0), o.batch.runs[0].traces.x.row(0));
}

#[test]
fn request_errors_name_the_field() {
    let base = dde_request(1e-3, 1.0);
    let field = |patch: &dyn Fn(&mut Value)| {
        let mut v = base.clone();
        patch(&mut v);
        let dto: SimulateRequestDto = serde_json::from_value(v).expect("json");
        SimulateRequest::try_from(dto).expect_err("must be rejected").field().to_owned()
    };
    assert_eq!(field(&|v| v["simulation"]["step"] = json!(-1.0)), "simulation.step");
    assert_eq!(field(&|v| v["simulation"]["history"] = json!({"x0": [1.0]})), "simulation.history.x0");
    assert_eq!(field(&|v| v["simulation"]["delay"] = json!({"kind": "constant", "d": 2.0})), "simulation.delay.d");
    assert_eq!(
        field(&|v| v["simulation"]["delay"] = json!({"kind": "sinusoidal", "d0": 0.9, "amplitude": 0.2, "omega": 0.0})),
        "simulation.delay.amplitude"
    );
    // A time-varying delay on a plant declared constant (τD = 0).
    assert_eq!(
        field(&|v| v["simulation"]["delay"] = json!({"kind": "sinusoidal", "d0": 0.5, "amplitude": 0.2, "omega": 1.0})),
        "simulation.delay.omega"
    );
    assert_eq!(field(&|v| v["simulation"]["sample_period"] = json!(0.0015)), "simulation.sample_period");
    assert_eq!(field(&|v| v["simulation"]["monte_carlo"] = json!({"runs": 0})), "simulation.monte_carlo.runs");
    assert_eq!(field(&|v| v["plant"]["B"] = json!([[0]])), "plant.B");
    // Guards against requests that would exhaust memory instead of failing cleanly.
    assert_eq!(
        field(&|v| {
            v["plant"]["delay"]["max"] = json!(1e5);
            v["simulation"]["delay"] = json!({"kind": "constant", "d": 1e5});
        }),
        "simulation.step"
    );
    assert_eq!(field(&|v| v["simulation"]["monte_carlo"] = json!({"runs": 10_000_000})), "simulation.monte_carlo.runs");
    // Unknown members are rejected, by name.
    let mut v = base.clone();
    v["simulation"]["bogus"] = json!(1);
    let e = serde_json::from_value::<SimulateRequestDto>(v).expect_err("unknown member");
    assert!(e.to_string().contains("unknown field `bogus`"), "{e}");
    let mut v = base.clone();
    v["bogus"] = json!(1);
    let e = serde_json::from_value::<SimulateRequestDto>(v).expect_err("unknown member");
    assert!(e.to_string().contains("unknown field `bogus`"), "{e}");

    // a·ω = 0.2·1.5 = 0.3 > τD = 0.25: rejected on omega; (the accepted profile is tested in
    // sinusoidal_delay_profile_against_a_closed_form).
    assert_eq!(
        field(&|v| {
            v["plant"]["delay"] = json!({"max": 1.0, "rate_bound": 0.25});
            v["simulation"]["delay"] = json!({"kind": "sinusoidal", "d0": 0.6, "amplitude": 0.2, "omega": 1.5});
        }),
        "simulation.delay.omega"
    );

    // The DTO round-trips through its JSON shape.
    let dto: SimulateRequestDto = serde_json::from_value(base.clone()).expect("json");
    let back: SimulateRequestDto = serde_json::from_value(serde_json::to_value(&dto).expect("ser")).expect("de");
    assert_eq!(dto, back);
}

#[test]
fn invalid_design_is_refused_unless_allowed() {
    let mut v = example("infeasible");
    v["simulation"]["controller"] = json!("ftsmc");
    v["simulation"]["horizon"] = json!(0.5);
    let req = request(v.clone());
    let e = simulate(&req, &no_progress).expect_err("invalid design");
    assert!(matches!(e, SimError::InvalidDesign { .. }));
    assert_eq!(e.field(), Some("simulation.controller"));
    assert!(e.to_string().contains("allow_invalid_design"));
    v["simulation"]["allow_invalid_design"] = json!(true);
    let o = run(v);
    assert!(o.batch.runs.iter().all(|r| r.outside_theory));
    assert_eq!(o.batch.summary.outside_theory, o.batch.runs.len());
}

#[test]
fn divergence_stops_the_run_not_the_batch() {
    // x1' = x1: leaves ‖x‖ ≤ 10 at t = ln 10 from x1(0) = 1.
    let o = run(json!({
        "plant": {"A": [[1, 0], [0, -1]], "Ad": [[0, 0], [0, 0]], "B": [[0], [1]], "C": [[0, 1]], "delay": {"max": 0.1}},
        "simulation": {"horizon": 5.0, "step": 0.001, "controller": "none", "history": {"x0": [1, 0]}, "divergence_bound": 10.0,
                       "scenarios": [{"seed": 1}, {"seed": 2}]}
    }));
    assert_eq!(o.batch.runs.len(), 2);
    for r in &o.batch.runs {
        assert!(r.diverged);
        let t = r.diverged_at.expect("time");
        assert!((t - 10f64.ln()).abs() < 2e-3, "diverged at {t}");
    }
    assert_eq!(o.batch.summary.diverged, 2);
    // RK4 on x' = x multiplies x by R = 1 + h + h²/2 + h³/6 + h⁴/24 per step, so x_k = R^k and
    // the run stops after the first step k with R^k > 10: k = ⌊ln 10 / ln R⌋ + 1 = 2303 at
    // h = 1e-3 (ln 10 / ln R = 2302.585…), i.e. at t = 2.303 s with ‖x‖ = R^2303.
    let h = 1e-3f64;
    let r_step = 1.0 + h + h * h / 2.0 + h.powi(3) / 6.0 + h.powi(4) / 24.0;
    let k = (10f64.ln() / r_step.ln()).floor() + 1.0;
    assert_eq!(k, 2303.0);
    // The JSON result is still produced, and says so.
    let doc: Value = serde_json::from_str(&serde_json::to_string(&o).expect("json")).expect("parse");
    assert_eq!(doc["summary"]["diverged"], 2);
    for run in doc["runs"].as_array().expect("runs") {
        assert_eq!(run["diverged"], true);
        let at = run["diverged_at"].as_f64().expect("diverged_at");
        assert!((at - 2.303).abs() < 1e-12, "diverged_at {at}");
        assert!((run["final_state"]["t"].as_f64().unwrap() - 2.303).abs() < 1e-12);
        let x1 = run["final_state"]["x"][0].as_f64().unwrap();
        assert!((x1 / r_step.powi(2303) - 1.0).abs() < 1e-12, "x1 = {x1}");
        assert!((run["metrics"]["final_x_norm"].as_f64().unwrap() - r_step.powi(2303)).abs() < 1e-10);
    }
}

// ------------------------------------------------------------------------------------------
// Zero-order hold, the sinusoidal delay profile, the Monte Carlo streams.

#[test]
fn zoh_holds_u_between_the_sample_instants() {
    // h = 1 ms, Ts = 5 ms: u is computed at t = 5j ms (steps k = 5j) and held for the four
    // step points after each. T = 0.1 s is 100 steps, i.e. 101 step points; max_trace_points
    // = 102 leaves room for every one of them, so the trace must have stride 1 (t_i = i·h).
    let mut v = adversarial_batch("matched");
    v["simulation"]["horizon"] = json!(0.1);
    v["simulation"]["max_trace_points"] = json!(102);
    v["simulation"]["monte_carlo"] = json!({"runs": 1});
    v["simulation"]["scenarios"] = json!([{"uncertainty": "adversarial", "disturbance": "adversarial", "seed": 1}]);
    let continuous = run(v.clone());
    v["simulation"]["sample_period"] = json!(0.005);
    let zoh = run(v);
    assert_eq!(zoh.settings.sample_period, Some(0.005));
    let (c, z) = (&continuous.batch.runs[0].traces, &zoh.batch.runs[0].traces);
    for tr in [c, z] {
        assert_eq!(tr.t.len(), 101);
        for (i, t) in tr.t.iter().enumerate() {
            assert!((t - i as f64 * 1e-3).abs() < 1e-12, "trace point {i} at t = {t}");
        }
        assert_eq!(tr.u.rows(), 101);
    }
    let u = |tr: &ftsmc_studio::sim::trace::Traces, k: usize| tr.u.row(k)[0];
    // Both start from the same state, and the first sample is at t = 0: same u(0).
    assert_eq!(u(z, 0), u(c, 0));
    assert!(u(z, 0) != 0.0);
    let mut changes_at_samples = 0;
    for k in 0..=100 {
        let sample = 5 * (k / 5);
        assert_eq!(u(z, k), u(z, sample), "ZOH: u at step {k} differs from u at the sample instant {sample}");
        if k % 5 == 0 && k > 0 && u(z, k) != u(z, k - 5) {
            changes_at_samples += 1;
        }
    }
    // … and the held value really is re-sampled (20 sample instants after t = 0), while the
    // continuous controller changes between every two step points.
    assert!(changes_at_samples >= 18, "u changed at only {changes_at_samples} of 20 sample instants");
    let continuous_changes = (1..=100).filter(|&k| u(c, k) != u(c, k - 1)).count();
    assert!(continuous_changes >= 95, "the continuous u changed at only {continuous_changes} of 100 steps");
}

/// t1 with t1 − d(t1) = target, for d(t) = d0 + a sin ωt (t − d(t) is increasing: |d'| < 1).
fn solve_lag(target: f64, d0: f64, a: f64, w: f64) -> f64 {
    let mut t = target + d0;
    for _ in 0..60 {
        let f = t - d0 - a * (w * t).sin() - target;
        t -= f / (1.0 - a * w * (w * t).cos());
    }
    t
}

#[test]
fn sinusoidal_delay_profile_against_a_closed_form() {
    // x1' = −x1(t − d(t)), x2' = −x2, φ = 1, with d(t) = d0 + a sin ωt, d0 = 0.6, a = 0.2,
    // ω = 1.5: d ∈ [0.4, 0.8] ⊆ [0, d̄ = 1], |d'| ≤ a·ω = 0.3 while the plant declares
    // τD = 0.5 (so the reported bound must be a·ω, not τD).
    //
    // - While t − d(t) ≤ 0 (t ≤ t1, t1 = d(t1)): x1(t − d) = φ = 1, so x1 = 1 − t.
    // - While 0 ≤ t − d(t) ≤ t1 (t1 ≤ t ≤ t2, t2 − d(t2) = t1): x1(t − d) = 1 − (t − d(t)), so
    //   x1' = t − d0 − a sin ωt − 1 and
    //   x1(t) = 1 − t1 + (t² − t1²)/2 − (1 + d0)(t − t1) + (a/ω)(cos ωt − cos ωt1).
    let (d0, a, w) = (0.6f64, 0.2f64, 1.5f64);
    let t1 = solve_lag(0.0, d0, a, w);
    let t2 = solve_lag(t1, d0, a, w);
    let horizon = 1.5;
    assert!(t1 > 0.7 && t1 < 0.8 && t2 > horizon, "t1 = {t1}, t2 = {t2}");
    let exact = |t: f64| {
        if t <= t1 {
            1.0 - t
        } else {
            1.0 - t1 + (t * t - t1 * t1) / 2.0 - (1.0 + d0) * (t - t1) + (a / w) * ((w * t).cos() - (w * t1).cos())
        }
    };
    let mut v = dde_request(1e-3, horizon);
    v["plant"]["delay"] = json!({"max": 1.0, "rate_bound": 0.5});
    v["simulation"]["delay"] = json!({"kind": "sinusoidal", "d0": d0, "amplitude": a, "omega": w});
    v["simulation"]["max_trace_points"] = json!(152);
    v["simulation"]["record_runs"] = json!(1);
    v["simulation"]["record_every"] = json!(1);
    let o = run(v);
    let r = &o.batch.runs[0];
    assert!((o.settings.delay_rate_bound - a * w).abs() < 1e-15, "reported {}", o.settings.delay_rate_bound);
    assert!((r.metrics.delay_rate_bound - 0.3).abs() < 1e-15, "reported {}", r.metrics.delay_rate_bound);
    assert_eq!(r.metrics.extrapolated_delay_lookups, 0);
    // The profile itself, at every recorded step point t_k = k·h.
    let rec = &o.recorded[0];
    assert_eq!(rec.delay.len(), 1501);
    for (k, d) in rec.delay.iter().enumerate() {
        let t = k as f64 * 1e-3;
        assert!((d - (d0 + a * (w * t).sin())).abs() < 1e-14, "d({t}) = {d}");
    }
    // x1 against the closed form along the trace and at T; x2 = e^{−t}.
    let mut worst: f64 = 0.0;
    for (i, &t) in r.traces.t.iter().enumerate() {
        worst = worst.max((r.traces.x.row(i)[0] - exact(t)).abs());
    }
    let err = (r.final_state.x[0] - exact(horizon)).abs();
    println!(
        "x' = −x(t − d(t)), d = 0.6 + 0.2 sin 1.5t: t1 = {t1:.6}, max trace error {worst:.3e}, |x1(1.5) − exact| = {err:.3e}"
    );
    assert!(r.traces.t.len() > 100);
    assert!(worst < 1e-8 && err < 1e-8, "trace error {worst:e}, final error {err:e}");
    assert!((r.final_state.x[1] - (-horizon).exp()).abs() < 1e-10);
}

/// SplitMix64's first output for `seed` (Steele, Lea & Flood 2014; Vigna's reference code).
fn splitmix64(seed: u64) -> u64 {
    let mut z = seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[test]
fn monte_carlo_streams_and_offsets_follow_the_documented_scheme() {
    use rand::{Rng, SeedableRng};
    // The published first outputs of SplitMix64 (seed 0 and Vigna's seed 1234567).
    assert_eq!(splitmix64(0), 0xE220_A839_7B1D_CDAF);
    assert_eq!(splitmix64(1_234_567), 6_457_827_717_110_365_317);

    // 2 scenarios × 4 runs on the open-loop DDE x1' = −x1(t − 1), x2' = −x2, φ = [1, 1].
    let (spread, mc_seed, seeds) = (0.25f64, 77u64, [5u64, 9u64]);
    let mut v = dde_request(0.01, 0.5);
    v["simulation"]["scenarios"] = json!([{"seed": seeds[0]}, {"seed": seeds[1]}]);
    v["simulation"]["monte_carlo"] = json!({"runs": 4, "seed": mc_seed, "x0_spread": spread});
    let o = run(v.clone());
    assert_eq!(o.batch.runs.len(), 8);
    let mut offsets = Vec::new();
    for (i, r) in o.batch.runs.iter().enumerate() {
        let (s, mc) = (i / 4, i % 4);
        assert_eq!(r.index, i);
        assert_eq!(r.scenario.index, s, "run {i}");
        assert_eq!(r.scenario.monte_carlo_index, Some(mc), "run {i}");
        assert_eq!(r.scenario.stream, mc as u64, "run {i}: stream = Monte Carlo index");
        assert_eq!(r.scenario.scenario.seed, seeds[s], "run {i}");
        // Stream r of ChaCha20(scenario.seed ⊕ mix(seed)), one U[−spread, spread] draw per state.
        let mut rng = rand_chacha::ChaCha20Rng::seed_from_u64(seeds[s] ^ splitmix64(mc_seed));
        rng.set_stream(mc as u64);
        let expected: Vec<f64> = (0..2).map(|_| rng.random_range(-spread..=spread)).collect();
        let off = &r.scenario.x0_offset;
        assert_eq!(off, &expected, "run {i}: x0_offset");
        assert!(off.iter().all(|o| o.abs() <= spread), "run {i}: {off:?}");
        // The offset shifts the whole initial function φ on [−d̄, 0], not only x(0): on [0, 1]
        // x1' = −φ1 = −(1 + o1), so x1(0.5) = (1 + o1)/2 (RK4 is exact on a constant slope);
        // x2(0.5) = (1 + o2) e^{−0.5}.
        assert_eq!(r.traces.x.row(0), &[1.0 + off[0], 1.0 + off[1]][..], "run {i}: x(0) = φ(0) + offset");
        assert!((r.final_state.x[0] - (1.0 + off[0]) * 0.5).abs() < 1e-14, "run {i}");
        assert!((r.final_state.x[1] - (1.0 + off[1]) * (-0.5f64).exp()).abs() < 1e-9, "run {i}");
        offsets.push(off.clone());
    }
    for i in 0..8 {
        for j in 0..i {
            assert_ne!(offsets[i], offsets[j], "runs {i} and {j} drew the same offset");
        }
    }
    // The same request gives the same offsets, bit for bit.
    let again = run(v.clone());
    for (a, b) in o.batch.runs.iter().zip(&again.batch.runs) {
        assert_eq!(
            a.scenario.x0_offset.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            b.scenario.x0_offset.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
        );
    }
    // Without Monte Carlo: one run per scenario on stream 0, no offset, no Monte Carlo index.
    v["simulation"].as_object_mut().unwrap().remove("monte_carlo");
    let plain = run(v);
    assert_eq!(plain.batch.runs.len(), 2);
    for r in &plain.batch.runs {
        assert_eq!(r.scenario.stream, 0);
        assert_eq!(r.scenario.monte_carlo_index, None);
        assert_eq!(r.scenario.x0_offset, vec![0.0, 0.0]);
        assert!((r.final_state.x[0] - 0.5).abs() < 1e-14);
    }
}

/// `summary.e0_required` is the largest ‖e(0)‖ = ‖W^g(φ̂ − φ(0))‖ over the runs, computed
/// here from the design's W^g, the guess and each run's x(0) (history.x0 + its Monte Carlo
/// offset); the verdict-area sentence counts the runs it leaves uncovered, and with
/// constants.e0 just above it no run is outside the theory.
#[test]
fn e0_required_covers_every_run_and_the_note_says_so() {
    let mut v = example("matched");
    let sim = &mut v["simulation"];
    sim["horizon"] = json!(1.0);
    sim["record_runs"] = json!(0);
    sim["observer_guess"] = json!([0.5, 0.0, -0.25]);
    sim["monte_carlo"] = json!({"runs": 3, "seed": 5, "x0_spread": 0.4});
    // An e0 below some runs' ‖e(0)‖ (the example's own e0 covers its runs).
    v["constants"]["e0"] = json!(0.5);
    let out = run(v.clone());
    let serde_json::Value::Object(doc) = serde_json::to_value(&out).expect("json") else { panic!("not an object") };
    let rows: Vec<Vec<f64>> = serde_json::from_value(doc["design"]["surface"]["Wg"].clone()).expect("Wg rows");
    let wg = DMatrix::from_fn(rows.len(), rows[0].len(), |i, j| rows[i][j]);
    let guess = DVector::from_vec(vec![0.5, 0.0, -0.25]);
    let x0 = DVector::from_vec(vec![1.0, -0.5, 0.5]);
    let mut worst: f64 = 0.0;
    for r in &out.batch.runs {
        let offset = DVector::from_vec(r.scenario.x0_offset.clone());
        let e0 = (&wg * (&guess - (&x0 + offset))).norm();
        assert!((r.metrics.e0_norm.expect("observer") - e0).abs() <= 1e-12 * e0.max(1.0), "run {}", r.index);
        worst = worst.max(e0);
    }
    let req = out.batch.summary.e0_required.expect("e0_required");
    assert!((req - worst).abs() <= 1e-12 * worst, "e0_required {req} vs {worst}");
    let e0 = out.design.as_ref().expect("design").constants.e0;
    let late = out.batch.runs.iter().filter(|r| r.metrics.e0_norm.is_some_and(|x| x > e0)).count();
    assert!(late > 0, "the test needs runs with ‖e(0)‖ > e0 = {e0}");
    let note = out.theory_note.clone().expect("a note");
    assert!(note.starts_with(&format!("{late} of {} runs start with", out.batch.runs.len())), "{note}");
    assert!(note.contains(&format!("{worst:.4}")), "{note}");

    assert_eq!(out.batch.summary.assumption_violations.e0, late);
    for r in &out.batch.runs {
        let v = r.assumption_violations.iter().find(|v| v.assumption == Assumption::E0);
        let e0n = r.metrics.e0_norm.expect("observer");
        match v {
            Some(v) => assert!(v.first_t == 0.0 && v.observed == e0n && v.assumed == e0 && e0n > e0),
            None => assert!(e0n <= e0),
        }
    }

    // constants.e0 just above the requirement: no run starts outside the theory, and the note
    // (if any: ε is not met on this example) says nothing about e0.
    v["constants"]["e0"] = json!(worst * 1.001);
    let covered = run(v);
    assert_eq!(covered.batch.summary.assumption_violations.e0, 0, "{:?}", covered.theory_note);
    assert!(covered.theory_note.as_deref().is_none_or(|n| !n.contains("e0")), "{:?}", covered.theory_note);
}

/// The shipped examples' default runs (examples/*.json with the FTSMC controller) start and
/// stay inside the theory: ‖e(0)‖ ≤ e0 (η(0) = k·e0 bounds the initial observer error),
/// ‖e‖ ≤ η throughout and ‖z‖ ≤ γ. A Razumikhin constant (β, ε) a preset cannot meet is not
/// hidden: the example's row in the README says "β = … is not met" / "ε = … is not met", and
/// the page's note names it.
#[test]
fn the_examples_default_runs_are_inside_the_theory() {
    let readme = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/README.md")).expect("README");
    for name in ["matched", "mismatched", "tradeoff"] {
        let v = example(name);
        let c = &v["constants"];
        let (e0, gamma) = (c["e0"].as_f64().expect("e0"), c["gamma"].as_f64().expect("gamma"));
        let out = run(v);
        assert!(out.design.as_ref().is_some_and(|d| d.valid), "{name}: the design is not valid");
        assert!(!out.batch.runs.is_empty());
        let row = readme
            .lines()
            .find(|l| l.starts_with(&format!("| `examples/{name}.json`")))
            .unwrap_or_else(|| panic!("no README row for {name}"));
        for r in &out.batch.runs {
            let m = &r.metrics;
            assert!(m.e0_norm.expect("observer") <= e0, "{name} run {}: ‖e(0)‖ = {:?} > e0 = {e0}", r.index, m.e0_norm);
            assert!(m.max_e_over_eta.expect("η") <= 1.0, "{name} run {}: max ‖e‖/η = {:?}", r.index, m.max_e_over_eta);
            assert!(
                m.max_z_norm.expect("z") <= gamma,
                "{name} run {}: max ‖z‖ = {:?} > γ = {gamma}",
                r.index,
                m.max_z_norm
            );
            assert!(
                covered_except(r, &[Assumption::Beta, Assumption::Epsilon]),
                "{name} run {}: {:?}",
                r.index,
                r.outside_theory_reasons
            );
            for a in &r.assumption_violations {
                let said = format!("{} = {} is not met", a.assumption.symbol(), a.assumed);
                assert!(
                    row.contains(&said),
                    "{name}: run {} breaks {:?}; the README row must say \"{said}\"",
                    r.index,
                    a
                );
            }
        }
        let note = out.theory_note.unwrap_or_default();
        for a in out.batch.runs.iter().flat_map(|r| &r.assumption_violations) {
            assert!(note.contains(a.assumption.inequality()), "{name}: the note must name {:?}: {note}", a.assumption);
        }
    }
}

/// The Razumikhin ratio and its first crossing, recomputed from the run's own trajectory: with
/// every step point in the trace (stride 1) and d a whole number of steps, ‖z(t − d)‖/‖z(t)‖
/// with z = W^g x is read off the trace (for t < d the history is the constant x0, so
/// z(t − d) = z(0)); its maximum over the points the metric counts (‖z(t)‖ above 1e-9 of the
/// running maximum) is the reported `observed`, and the first point past ε is `first_t`. With
/// γ below ‖z(0)‖ the Case 2 example breaks ‖z‖ ≤ γ at t = 0; Case 1 does not assume it (its
/// gains and η never use γ), so the matched example reports no γ violation.
#[test]
fn assumption_violations_match_the_trajectory() {
    for (name, case2) in [("matched", false), ("mismatched", true)] {
        let mut v = example(name);
        let sim = &mut v["simulation"];
        let (h, d): (f64, f64) = (0.001, 0.5);
        sim["horizon"] = json!(2.0);
        sim["step"] = json!(h);
        sim["max_trace_points"] = json!(100_000);
        sim["record_runs"] = json!(0);
        sim["scenarios"] = json!([{"uncertainty": "none", "disturbance": "none", "seed": 1}]);
        v["constants"]["gamma"] = json!(1.0);
        let out = run(v);
        let design = out.design.as_ref().expect("design");
        let r = &out.batch.runs[0];
        assert_eq!(r.traces.stride, 1);
        let wg = &design.surface.form.wg;
        let z: Vec<f64> =
            (0..r.traces.t.len()).map(|k| (wg * DVector::from_column_slice(r.traces.x.row(k))).norm()).collect();
        let lag = (d / h).round() as usize;
        let (mut max_z, mut max_ratio, mut first): (f64, f64, Option<f64>) = (0.0, 0.0, None);
        let eps = design.constants.epsilon;
        for k in 0..z.len() {
            max_z = max_z.max(z[k]);
            let zd = if k >= lag { z[k - lag] } else { z[0] };
            if z[k] > 1e-9 * max_z && z[k] > 0.0 {
                max_ratio = max_ratio.max(zd / z[k]);
                if first.is_none() && max_ratio > eps * (1.0 + 1e-9) {
                    first = Some(r.traces.t[k]);
                }
            }
        }
        let ve = r.assumption_violations.iter().find(|v| v.assumption == Assumption::Epsilon).expect("ε broken");
        assert!((ve.observed - max_ratio).abs() <= 1e-9 * max_ratio, "{name}: {} vs {max_ratio}", ve.observed);
        assert_eq!(Some(ve.first_t), first, "{name}");
        assert_eq!(ve.assumed, eps);
        let vg = r.assumption_violations.iter().find(|v| v.assumption == Assumption::Gamma);
        if case2 {
            let vg = vg.expect("γ broken");
            assert_eq!(vg.first_t, 0.0);
            assert!((vg.observed - max_z).abs() <= 1e-9 * max_z && z[0] > 1.0, "{name}: {} vs {max_z}", vg.observed);
        } else {
            assert!(vg.is_none(), "{name}: Case 1 does not assume ‖z‖ ≤ γ");
        }
        assert!(r.outside_theory);
        assert_eq!(out.batch.summary.assumption_violations.epsilon, 1);
    }
}

/// Transient metrics against closed forms, open loop (u = 0), h = 10⁻³:
/// - A = diag(−1, −2), x(0) = [1, 1]: ‖x(t)‖² = e^{−2t} + e^{−4t} falls monotonically, so
///   peak_ratio = 1; ‖x‖ ≤ 0.02‖x(0)‖ ⇔ y² + y ≤ 8·10⁻⁴ with y = e^{−2t}, i.e. from
///   t* = −ln((√(1 + 3.2·10⁻³) − 1)/2)/2 on; the first step point after it is the settling time;
/// - A = [−1 5; 0 −1], x(0) = [0, 1]: x = (5t e^{−t}, e^{−t}), ‖x‖ = √(1 + 25t²) e^{−t} peaks
///   where 25t² − 25t + 1 = 0, t = (25 + √525)/50, at √(1 + 25t²) e^{−t} ≈ 1.8773;
/// - peak_u = 0 without a controller.
#[test]
fn transient_metrics_match_closed_forms() {
    let req = |a: Value, x0: Value| {
        json!({
            "plant": {"A": a, "Ad": [[0, 0], [0, 0]], "B": [[0], [1]], "C": [[1, 0], [0, 1]], "delay": {"max": 0.1}},
            "simulation": {"horizon": 6.0, "step": 1e-3, "controller": "none", "history": {"x0": x0}, "record_runs": 0}
        })
    };
    let h = 1e-3;
    let diag = run(req(json!([[-1, 0], [0, -2]]), json!([1, 1])));
    let m = &diag.batch.runs[0].metrics;
    assert_eq!(m.peak_ratio, Some(1.0));
    let t_star = -(((1.0f64 + 3.2e-3).sqrt() - 1.0) / 2.0).ln() / 2.0;
    let ts = m.settling_time.expect("settled");
    assert!(ts >= t_star && ts < t_star + h * (1.0 + 1e-9), "settling {ts} vs t* = {t_star}");
    assert_eq!(m.peak_u, 0.0);

    let shear = run(req(json!([[-1, 5], [0, -1]]), json!([0, 1])));
    let m = &shear.batch.runs[0].metrics;
    let tp = (25.0 + 525f64.sqrt()) / 50.0;
    let peak = (1.0 + 25.0 * tp * tp).sqrt() * (-tp).exp();
    let got = m.peak_ratio.expect("x(0) ≠ 0");
    assert!((got - peak).abs() <= 1e-6 * peak, "peak ratio {got} vs {peak}");
    let summary = &shear.batch.summary.metrics;
    assert_eq!(summary["peak_ratio"].max, got);
}
