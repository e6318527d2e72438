//! The command line run as a process (`CARGO_BIN_EXE_ftsmc-studio`), against README's
//! "Command line" and "Simulation" contracts:
//!
//! - `design`: exit 0 for a valid design, 2 for a design computed but not valid (reasons on
//!   stderr, the full result still on stdout), 1 for input it cannot use (bad JSON, a wrong
//!   matrix shape, a wrong type);
//! - `simulate`: exit 0 when done (also when a run diverged), 1 for bad input or an I/O error,
//!   2 for controller `ftsmc` on an invalid design;
//! - stdout carries only JSON (the whole of it parses), errors go to stderr as
//!   `error: FILE: FIELD: message`, FIELD the exact JSON path (also deep ones such as
//!   `simulation.scenarios[1].seed`), the same path the HTTP API puts in `field`;
//! - `simulate --out` writes the recording atomically: after success the directory holds the
//!   complete `.rrd` and nothing else; after a failure (an invalid design, a destination that
//!   cannot be written) it holds no file;
//! - `serve --help` documents the flags and starts nothing.
//!
//! Every expected value is derived from those contracts (or by hand), never copied from a run.

use std::ffi::OsStr;
use std::io::BufReader;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use serde_json::{Value, json};

const BIN: &str = env!("CARGO_BIN_EXE_ftsmc-studio");

fn example(name: &str) -> Value {
    let path = format!("{}/examples/{name}.json", env!("CARGO_MANIFEST_DIR"));
    serde_json::from_str(&std::fs::read_to_string(&path).expect("example file")).expect("example JSON")
}

fn example_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("examples").join(format!("{name}.json"))
}

/// The matched example as a quick simulate request: 5 steps of h = 0.01 s, two scenarios.
fn quick_simulate() -> Value {
    let mut v = example("matched");
    let sim = &mut v["simulation"];
    sim["horizon"] = json!(0.05);
    sim["step"] = json!(0.01);
    sim["max_trace_points"] = json!(4);
    sim["scenarios"] = json!([
        {"uncertainty": "none", "disturbance": "none", "seed": 1},
        {"uncertainty": "adversarial", "disturbance": "adversarial", "seed": 2}
    ]);
    v
}

struct Run {
    code: i32,
    stdout: Vec<u8>,
    stderr: String,
}

fn cli<I, S>(args: I) -> Run
where
    I: IntoIterator<Item = S>,
    S: AsRef<OsStr>,
{
    let out =
        Command::new(BIN).args(args).env_remove("RUST_LOG").stdin(Stdio::null()).output().expect("the binary runs");
    Run {
        code: out.status.code().expect("exited with a code, not a signal"),
        stdout: out.stdout,
        stderr: String::from_utf8(out.stderr).expect("stderr is UTF-8"),
    }
}

impl Run {
    fn expect_code(&self, code: i32) -> &Self {
        assert_eq!(
            self.code,
            code,
            "exit code; stderr:\n{}\nstdout:\n{}",
            self.stderr,
            String::from_utf8_lossy(&self.stdout)
        );
        self
    }

    /// The whole of stdout as one JSON document (no progress bar, no log line).
    fn json(&self) -> Value {
        serde_json::from_slice(&self.stdout).unwrap_or_else(|e| {
            panic!("stdout is not one JSON document ({e}):\n{}", String::from_utf8_lossy(&self.stdout))
        })
    }

    fn expect_empty_stdout(&self) -> &Self {
        assert!(self.stdout.is_empty(), "stdout should be empty:\n{}", String::from_utf8_lossy(&self.stdout));
        self
    }

    /// The error line of stderr, `error: FILE: …`, with `error: FILE: ` removed.
    fn error_about(&self, file: &Path) -> &str {
        let prefix = format!("error: {}: ", file.display());
        let lines: Vec<&str> = self.stderr.lines().filter(|l| l.starts_with("error: ")).collect();
        assert_eq!(lines.len(), 1, "one error line on stderr:\n{}", self.stderr);
        lines[0].strip_prefix(&prefix).unwrap_or_else(|| panic!("`{prefix}…` on stderr:\n{}", self.stderr))
    }

    /// The JSON path an error names: `error: FILE: FIELD: message`.
    fn error_field(&self, file: &Path) -> &str {
        let rest = self.error_about(file);
        rest.split_once(": ").unwrap_or_else(|| panic!("`FIELD: message` in {rest:?}")).0
    }
}

fn write_json(dir: &Path, name: &str, v: &Value) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, serde_json::to_vec_pretty(v).expect("serialise")).expect("write the request");
    path
}

fn files_in(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .expect("read the directory")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

// ---------------------------------------------------------------------------------------
// design

#[test]
fn design_of_a_valid_example_exits_0_with_only_json_on_stdout() {
    // README, Examples: matched.json is a valid Case 1 design.
    let r = cli([OsStr::new("design"), example_path("matched").as_os_str()]);
    r.expect_code(0);
    let v = r.json();
    assert_eq!(v["valid"], true, "{}", v["reasons"]);
    assert_eq!(v["reasons"], json!([]));
    assert_eq!(v["case"]["case"], "matched");
    assert_eq!(v["dims"], json!({"n": 3, "m": 1, "p": 2}));
    assert!(!r.stderr.contains("error"), "{}", r.stderr);
}

#[test]
fn design_computed_but_not_valid_exits_2_reasons_on_stderr_result_on_stdout() {
    // README, Examples: on infeasible.json J is never Hurwitz; the verdict lists
    // `surface.hurwitz` and `observer.rate` among its reasons.
    let r = cli([OsStr::new("design"), example_path("infeasible").as_os_str()]);
    r.expect_code(2);
    let v = r.json();
    assert_eq!(v["valid"], false);
    let ids: Vec<&str> = v["reasons"].as_array().expect("reasons").iter().map(|c| c["id"].as_str().unwrap()).collect();
    for id in ["surface.hurwitz", "observer.rate"] {
        assert!(ids.contains(&id), "{id} among {ids:?}");
    }
    // Every failed condition of the verdict is named on stderr, one per line.
    for id in &ids {
        assert!(r.stderr.lines().any(|l| l.trim_start().starts_with(&format!("- {id}: "))), "{id}:\n{}", r.stderr);
    }
    // The full result, not a summary of it.
    for key in ["dims", "assumptions", "case", "surface", "observer", "gains", "sliding", "controller"] {
        assert!(v.get(key).is_some(), "{key} missing from the result");
    }
}

#[test]
fn design_refuses_input_it_cannot_use_with_exit_1_naming_the_field() {
    let dir = tempfile::tempdir().expect("tempdir");
    let base = example("matched");

    // Not JSON (a truncated document).
    let truncated = dir.path().join("truncated.json");
    std::fs::write(&truncated, r#"{"plant": {"A": "[0 1; -2 -3]""#).expect("write");
    let r = cli([OsStr::new("design"), truncated.as_os_str()]);
    r.expect_code(1).expect_empty_stdout();
    assert!(r.error_about(&truncated).starts_with("not valid JSON: "), "{}", r.stderr);

    // README, Design request: the error names the JSON path, e.g.
    // `plant.B: expected a 3×1 (n×m) matrix, got 2×1` (n = 3 rows of A, m = 1 column).
    let mut v = base.clone();
    v["plant"]["B"] = json!("[0; 1]");
    let file = write_json(dir.path(), "b.json", &v);
    let r = cli([OsStr::new("design"), file.as_os_str()]);
    r.expect_code(1).expect_empty_stdout();
    assert_eq!(r.error_field(&file), "plant.B");
    assert_eq!(r.error_about(&file), "plant.B: expected a 3×1 (n×m) matrix, got 2×1");

    // Each case: the mutation and the exact field it must be reported at.
    let cases: Vec<(&str, Box<dyn Fn(&mut Value)>)> = vec![
        ("plant.A", Box::new(|v| v["plant"]["A"] = json!([[0, 1, 0], [0, 0, 1], [1, -1]]))),
        ("plant.Ad", Box::new(|v| v["plant"]["Ad"] = json!("[0 0; 0 0]"))),
        ("plant.C", Box::new(|v| v["plant"]["C"] = json!("[1 0 x]"))),
        ("plant.k_xi", Box::new(|v| v["plant"]["k_xi"] = json!("abc"))),
        ("plant.delay.max", Box::new(|v| v["plant"]["delay"]["max"] = json!(-1.0))),
        // A missing member is named itself.
        ("plant.delay.max", Box::new(|v| v["plant"]["delay"] = json!({"rate_bound": 0.0}))),
        ("constants.alpha", Box::new(|v| v["constants"]["alpha"] = json!(-1.0))),
        ("constants.beta", Box::new(|v| v["constants"]["beta"] = json!(true))),
        ("constants.alhpa", Box::new(|v| v["constants"]["alhpa"] = json!(0.5))),
        ("case", Box::new(|v| v["case"] = json!("sometimes"))),
    ];
    for (i, (field, mutate)) in cases.iter().enumerate() {
        let mut v = base.clone();
        mutate(&mut v);
        let file = write_json(dir.path(), &format!("case{i}.json"), &v);
        let r = cli([OsStr::new("design"), file.as_os_str()]);
        r.expect_code(1).expect_empty_stdout();
        assert_eq!(r.error_field(&file), *field, "{}", r.stderr);
    }

    // A design the method cannot compute (README, HTTP API: `case: "matched"` on mismatched
    // uncertainty is refused, naming `case`): exit 1; stdout still carries only JSON, the
    // assumption checks and the error with its field.
    let mut v = example("mismatched");
    v["case"] = json!("matched");
    let file = write_json(dir.path(), "forced.json", &v);
    let r = cli([OsStr::new("design"), file.as_os_str()]);
    r.expect_code(1);
    let out = r.json();
    assert_eq!(out["error"]["field"], "case", "{out}");
    assert!(out["assumptions"].as_array().is_some_and(|a| !a.is_empty()), "{out}");
    assert!(r.stderr.starts_with("error: "), "{}", r.stderr);

    // A file that does not exist.
    let missing = dir.path().join("nowhere.json");
    let r = cli([OsStr::new("design"), missing.as_os_str()]);
    r.expect_code(1).expect_empty_stdout();
    assert!(r.stderr.contains(&missing.display().to_string()), "{}", r.stderr);
}

// ---------------------------------------------------------------------------------------
// simulate: errors

#[test]
fn simulate_errors_name_the_deepest_field_exactly() {
    let dir = tempfile::tempdir().expect("tempdir");
    let base = quick_simulate();
    let cases: Vec<(&str, Box<dyn Fn(&mut Value)>)> = vec![
        // Wrong types, deep in the section (serde's path).
        ("simulation.scenarios[1].seed", Box::new(|v| v["simulation"]["scenarios"][1]["seed"] = json!("two"))),
        ("simulation.scenarios[1].seed", Box::new(|v| v["simulation"]["scenarios"][1]["seed"] = json!(-1))),
        ("simulation.scenarios[0].omega", Box::new(|v| v["simulation"]["scenarios"][0]["omega"] = json!([1]))),
        (
            "simulation.scenarios[1].uncertainty",
            Box::new(|v| v["simulation"]["scenarios"][1]["uncertainty"] = json!(7)),
        ),
        ("simulation.scenarios[1].colour", Box::new(|v| v["simulation"]["scenarios"][1]["colour"] = json!("red"))),
        ("simulation.step", Box::new(|v| v["simulation"]["step"] = json!("fast"))),
        ("simulation.horizon", Box::new(|v| drop(v["simulation"].as_object_mut().unwrap().remove("horizon")))),
        ("simulation.delay.kind", Box::new(|v| v["simulation"]["delay"] = json!({"d": 0.5}))),
        ("simulation.stpe", Box::new(|v| v["simulation"]["stpe"] = json!(0.01))),
        ("simulation.history.x0[1]", Box::new(|v| v["simulation"]["history"]["x0"] = json!([1, "a", 0]))),
        // Values out of range (the section's checks, same paths).
        ("simulation.step", Box::new(|v| v["simulation"]["step"] = json!(0.0))),
        ("simulation.step", Box::new(|v| v["simulation"]["step"] = json!(0.1))), // h > T = 0.05
        ("simulation.horizon", Box::new(|v| v["simulation"]["horizon"] = json!(-1.0))),
        ("simulation.history.x0", Box::new(|v| v["simulation"]["history"]["x0"] = json!([1, 2]))), // n = 3
        ("simulation.delay.d", Box::new(|v| v["simulation"]["delay"] = json!({"kind": "constant", "d": 0.6}))), // d̄ = 0.5
        (
            "simulation.scenarios[1].switch_period",
            Box::new(|v| v["simulation"]["scenarios"][1]["switch_period"] = json!(0)),
        ),
        ("simulation.monte_carlo.runs", Box::new(|v| v["simulation"]["monte_carlo"] = json!({"runs": 0}))),
        ("simulation.sample_period", Box::new(|v| v["simulation"]["sample_period"] = json!(0.015))), // not a multiple of h
        // The design part of a simulate request, and the section itself.
        ("plant.B", Box::new(|v| v["plant"]["B"] = json!([[0], [1]]))),
        ("plant.k_m", Box::new(|v| v["plant"]["k_m"] = json!("x"))),
        ("simulation", Box::new(|v| drop(v.as_object_mut().unwrap().remove("simulation")))),
        ("simulation", Box::new(|v| v["simulation"] = json!([]))),
    ];
    for (i, (field, mutate)) in cases.iter().enumerate() {
        let mut v = base.clone();
        mutate(&mut v);
        let file = write_json(dir.path(), &format!("case{i}.json"), &v);
        let out = dir.path().join(format!("case{i}.rrd"));
        let r = cli([OsStr::new("simulate"), file.as_os_str(), OsStr::new("--out"), out.as_os_str()]);
        r.expect_code(1).expect_empty_stdout();
        assert_eq!(r.error_field(&file), *field, "case {i}: {}", r.stderr);
        assert!(!out.exists(), "case {i}: no recording for a refused request");
    }

    // Not JSON at all.
    let file = dir.path().join("garbage.json");
    std::fs::write(&file, "{\"simulation\": {\"horizon\": 1,,}}").expect("write");
    let r = cli([OsStr::new("simulate"), file.as_os_str()]);
    r.expect_code(1).expect_empty_stdout();
    assert!(r.error_about(&file).starts_with("not valid JSON: "), "{}", r.stderr);
}

/// The CLI and the HTTP API read a request the same way: the same field for the same fault.
#[tokio::test]
async fn simulate_errors_name_the_same_field_as_the_http_api() {
    use http_body_util::BodyExt;
    use tower::ServiceExt;
    let dir = tempfile::tempdir().expect("tempdir");
    let state = ftsmc_studio::api::AppState::new(
        dir.path().join("data"),
        concat!(env!("CARGO_MANIFEST_DIR"), "/web"),
        ftsmc_studio::api::Limits::default(),
    )
    .expect("state");
    let app = ftsmc_studio::api::router(state);
    let cases: Vec<(&str, Box<dyn Fn(&mut Value)>)> = vec![
        ("simulation.scenarios[1].seed", Box::new(|v| v["simulation"]["scenarios"][1]["seed"] = json!("two"))),
        ("simulation.step", Box::new(|v| v["simulation"]["step"] = json!("fast"))),
        ("simulation.horizon", Box::new(|v| drop(v["simulation"].as_object_mut().unwrap().remove("horizon")))),
        ("simulation.delay.kind", Box::new(|v| v["simulation"]["delay"] = json!({"d": 0.5}))),
        ("simulation.step", Box::new(|v| v["simulation"]["step"] = json!(-0.01))),
        ("plant.B", Box::new(|v| v["plant"]["B"] = json!("[0; 1]"))),
    ];
    for (i, (field, mutate)) in cases.iter().enumerate() {
        let mut v = quick_simulate();
        mutate(&mut v);
        // The very same bytes to both (serde's messages carry the line and column).
        let bytes = serde_json::to_vec_pretty(&v).expect("serialise");
        let file = dir.path().join(format!("case{i}.json"));
        std::fs::write(&file, &bytes).expect("write");
        let r = cli([OsStr::new("simulate"), file.as_os_str()]);
        r.expect_code(1);
        assert_eq!(r.error_field(&file), *field, "{}", r.stderr);

        let request = axum::http::Request::post("/api/simulate")
            .header("content-type", "application/json")
            .body(axum::body::Body::from(bytes))
            .unwrap();
        let response = app.clone().oneshot(request).await.expect("response");
        assert_eq!(response.status(), 422);
        let body = response.into_body().collect().await.expect("body").to_bytes();
        let problem: Value = serde_json::from_slice(&body).expect("problem JSON");
        assert_eq!(problem["field"], *field, "{problem}");
        // The same words: the problem's detail is the CLI's message after `FILE: `.
        assert_eq!(problem["detail"], r.error_about(&file), "{problem}");
    }
}

// ---------------------------------------------------------------------------------------
// simulate: runs and the recording

#[test]
fn simulate_writes_the_result_json_and_a_complete_recording_atomically() {
    use rerun::external::re_log_encoding::DecoderApp;
    use rerun::log::{Chunk, LogMsg};
    let dir = tempfile::tempdir().expect("tempdir");
    let req = write_json(dir.path(), "request.json", &quick_simulate());
    let out_dir = dir.path().join("out");
    std::fs::create_dir(&out_dir).expect("mkdir");
    let out = out_dir.join("runs.rrd");
    let r = cli([OsStr::new("simulate"), req.as_os_str(), OsStr::new("--out"), out.as_os_str()]);
    r.expect_code(0);
    let v = r.json();

    // README, Result: `recording` is the --out path; two scenarios, no Monte Carlo → 2 runs.
    assert_eq!(v["recording"], out.display().to_string());
    assert_eq!(v["design"]["valid"], true);
    assert_eq!(v["runs"].as_array().expect("runs").len(), 2);
    assert_eq!(v["summary"]["runs"], 2);
    // ⌈T/h⌉ = ⌈0.05/0.01⌉ = 5 steps, ending at 5·h.
    assert_eq!(v["settings"]["steps"], 5);
    assert!((v["settings"]["end_time"].as_f64().unwrap() - 0.05).abs() < 1e-12);
    for (i, run) in v["runs"].as_array().unwrap().iter().enumerate() {
        assert_eq!(run["index"], i);
        assert_eq!(run["scenario"]["seed"], [1, 2][i]);
        assert_eq!(run["diverged"], false);
        assert!((run["final_state"]["t"].as_f64().unwrap() - 0.05).abs() < 1e-12);
    }

    // The directory holds the recording and nothing else (no temporary file).
    assert_eq!(files_in(&out_dir), vec!["runs.rrd".to_owned()]);
    // Complete: every message decodes, and both runs' state series are in it (README,
    // Recording: `/runs/{i}/x`), with the design and summary documents.
    let bytes = std::fs::read(&out).expect("read the recording");
    let mut entities = std::collections::BTreeSet::new();
    for msg in DecoderApp::decode_lazy(BufReader::new(&bytes[..])) {
        if let LogMsg::ArrowMsg(_, arrow) = msg.expect("decodable message") {
            entities.insert(Chunk::from_arrow_msg(&arrow).expect("chunk").entity_path().to_string());
        }
    }
    for e in ["/design", "/summary", "/runs/0/x", "/runs/1/x", "/runs/0/sigma", "/runs/1/u"] {
        assert!(entities.contains(e), "{e} not in the recording: {entities:?}");
    }

    // Without --out: the same result, `recording` null, nothing written next to the request.
    let r = cli([OsStr::new("simulate"), req.as_os_str()]);
    r.expect_code(0);
    let w = r.json();
    assert_eq!(w["recording"], Value::Null);
    assert_eq!(w["runs"].as_array().unwrap().len(), 2);
    assert_eq!(files_in(dir.path()), vec!["out".to_owned(), "request.json".to_owned()]);
}

#[test]
fn simulate_of_an_invalid_design_with_ftsmc_exits_2_and_writes_nothing() {
    // README, Simulation: controller `ftsmc` refuses a design that is not valid, exit 2, every
    // failed condition on stderr.
    let dir = tempfile::tempdir().expect("tempdir");
    let mut v = example("infeasible");
    v["simulation"]["controller"] = json!("ftsmc");
    v["simulation"]["horizon"] = json!(0.05);
    v["simulation"]["step"] = json!(0.01);
    let req = write_json(dir.path(), "request.json", &v);
    let out_dir = dir.path().join("out");
    std::fs::create_dir(&out_dir).expect("mkdir");
    let out = out_dir.join("runs.rrd");
    let r = cli([OsStr::new("simulate"), req.as_os_str(), OsStr::new("--out"), out.as_os_str()]);
    r.expect_code(2).expect_empty_stdout();
    for id in ["surface.hurwitz", "observer.rate"] {
        assert!(r.stderr.lines().any(|l| l.trim_start().starts_with(&format!("- {id}: "))), "{id}:\n{}", r.stderr);
    }
    assert!(r.stderr.contains("allow_invalid_design"), "{}", r.stderr);
    assert_eq!(files_in(&out_dir), Vec::<String>::new(), "no file, partial or temporary");

    // Allowed explicitly, it runs (exit 0) and marks the run outside the theory.
    v["simulation"]["allow_invalid_design"] = json!(true);
    let req = write_json(dir.path(), "allowed.json", &v);
    let r = cli([OsStr::new("simulate"), req.as_os_str(), OsStr::new("--out"), out.as_os_str()]);
    r.expect_code(0);
    let o = r.json();
    assert_eq!(o["design"]["valid"], false);
    assert_eq!(o["runs"][0]["outside_theory"], true);
    assert_eq!(files_in(&out_dir), vec!["runs.rrd".to_owned()]);
}

#[test]
fn simulate_with_an_unwritable_destination_exits_1_and_leaves_no_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    let req = write_json(dir.path(), "request.json", &quick_simulate());

    // A directory that does not exist: refused before the batch.
    let out = dir.path().join("no-such-dir").join("runs.rrd");
    let r = cli([OsStr::new("simulate"), req.as_os_str(), OsStr::new("--out"), out.as_os_str()]);
    r.expect_code(1).expect_empty_stdout();
    assert!(r.stderr.contains("no-such-dir"), "{}", r.stderr);
    assert!(!out.parent().unwrap().exists());

    // A destination that is a directory: the batch runs, the rename onto it fails; the
    // temporary file is gone and the directory is untouched.
    let out_dir = dir.path().join("out");
    let target = out_dir.join("runs.rrd");
    std::fs::create_dir_all(&target).expect("mkdir");
    let r = cli([OsStr::new("simulate"), req.as_os_str(), OsStr::new("--out"), target.as_os_str()]);
    r.expect_code(1).expect_empty_stdout();
    assert!(r.stderr.contains("cannot write the recording"), "{}", r.stderr);
    assert_eq!(files_in(&out_dir), vec!["runs.rrd".to_owned()]);
    assert!(target.is_dir());
    assert_eq!(files_in(&target), Vec::<String>::new());
}

#[test]
fn simulate_exits_0_when_a_run_diverges() {
    // x' = x (A = I, Ad = 0, u = 0 with controller none), x(0) = (1, 1): ‖x(t)‖ = √2·eᵗ
    // crosses the divergence bound 1.5 at t = ln(1.5/√2) ≈ 0.0589 s, i.e. between the step
    // points 0.05 (‖x‖ ≈ 1.4867) and 0.06 (‖x‖ ≈ 1.5016) of h = 0.01.
    let dir = tempfile::tempdir().expect("tempdir");
    let v = json!({
        "plant": {"A": [[1, 0], [0, 1]], "Ad": [[0, 0], [0, 0]], "B": [[0], [1]], "C": [[1, 0], [0, 1]],
                  "delay": {"max": 0.02}},
        "simulation": {"horizon": 1.0, "step": 0.01, "controller": "none", "history": {"x0": [1, 1]},
                       "divergence_bound": 1.5, "max_trace_points": 4}
    });
    let req = write_json(dir.path(), "request.json", &v);
    let out = dir.path().join("runs.rrd");
    let r = cli([OsStr::new("simulate"), req.as_os_str(), OsStr::new("--out"), out.as_os_str()]);
    r.expect_code(0);
    let o = r.json();
    let run = &o["runs"][0];
    assert_eq!(run["diverged"], true, "{run}");
    assert!((run["diverged_at"].as_f64().expect("diverged_at") - 0.06).abs() < 1e-9, "{}", run["diverged_at"]);
    assert_eq!(o["summary"]["diverged"], 1);
    assert!(out.is_file());
    assert_eq!(files_in(dir.path()), vec!["request.json".to_owned(), "runs.rrd".to_owned()]);
}

// ---------------------------------------------------------------------------------------
// shards and merge (README, "Beyond one machine")

/// A Monte Carlo batch of 2 scenarios × 5 runs = 10 runs (3 and 7 do not divide it), with
/// perturbed initial functions, adversarial uncertainty in one scenario, and every run
/// recorded.
fn monte_carlo_batch() -> Value {
    let mut v = quick_simulate();
    v["simulation"]["monte_carlo"] = json!({"runs": 5, "seed": 11, "x0_spread": 0.2});
    v["simulation"]["record_runs"] = json!(10);
    v
}

/// `v` without its members named `*_ms` (the design's measured wall-clock times, which differ
/// between any two runs of the same request).
fn without_timings(v: &Value) -> Value {
    match v {
        Value::Object(m) => Value::Object(
            m.iter().filter(|(k, _)| !k.ends_with("_ms")).map(|(k, x)| (k.clone(), without_timings(x))).collect(),
        ),
        Value::Array(a) => Value::Array(a.iter().map(without_timings).collect()),
        _ => v.clone(),
    }
}

/// `other` is the one-machine result `single` of the same batch: byte for byte from `"runs"`
/// on (every run, the summary, `recording`, the warnings, the theory note), `settings` equal,
/// and `design` equal but for its wall-clock timings.
fn assert_same_batch(single: &[u8], other: &[u8], what: &str) {
    let (a, b) = (String::from_utf8_lossy(single), String::from_utf8_lossy(other));
    let mark = "\n  \"runs\": [";
    let (ia, ib) = (
        a.find(mark).expect("runs in the single result"),
        b.find(mark).unwrap_or_else(|| panic!("{what}: no runs in\n{b}")),
    );
    assert!(a[ia..] == b[ib..], "{what}: differs from the single run from `runs` on:\n{}", &b[ib..]);
    let (va, vb): (Value, Value) = (serde_json::from_str(&a).expect("JSON"), serde_json::from_str(&b).expect("JSON"));
    assert_eq!(va["settings"], vb["settings"], "{what}: settings");
    assert_eq!(without_timings(&va["design"]), without_timings(&vb["design"]), "{what}: design");
    assert_eq!(va.as_object().map(|o| o.len()), vb.as_object().map(|o| o.len()), "{what}: members");
}

/// Run `simulate REQ --shard I/N [--out DIR/shard-I.rrd]` for every I; the shard JSON paths
/// (and recording paths).
fn run_shards(dir: &Path, req: &Path, n: usize, rrd: bool) -> (Vec<PathBuf>, Vec<PathBuf>) {
    let (mut jsons, mut rrds) = (Vec::new(), Vec::new());
    for i in 0..n {
        let mut args = vec![
            OsStr::new("simulate").to_owned(),
            req.as_os_str().to_owned(),
            "--shard".into(),
            format!("{i}/{n}").into(),
        ];
        if rrd {
            let out = dir.join(format!("shard-{i}-of-{n}.rrd"));
            args.extend([OsStr::new("--out").to_owned(), out.clone().into_os_string()]);
            rrds.push(out);
        }
        let r = cli(&args);
        r.expect_code(0);
        let path = dir.join(format!("shard-{i}-of-{n}.json"));
        std::fs::write(&path, &r.stdout).expect("write the shard");
        jsons.push(path);
    }
    (jsons, rrds)
}

fn merge_args(jsons: &[PathBuf]) -> Vec<std::ffi::OsString> {
    let mut args = vec![OsStr::new("merge").to_owned()];
    args.extend(jsons.iter().map(|p| p.clone().into_os_string()));
    args
}

#[test]
fn shards_merged_are_the_single_run_byte_for_byte_for_1_2_3_and_7_shards() {
    let dir = tempfile::tempdir().expect("tempdir");
    let req = write_json(dir.path(), "request.json", &monte_carlo_batch());
    // The reference: the whole batch on one machine.
    let single = cli([OsStr::new("simulate"), req.as_os_str()]);
    single.expect_code(0);
    let whole = single.json();
    assert_eq!(whole["runs"].as_array().expect("runs").len(), 10);
    for n in [1usize, 2, 3, 7] {
        let (mut jsons, _) = run_shards(dir.path(), &req, n, false);
        // Each shard holds its contiguous share (README's split rule, by hand: 10 = 4+3+3 for
        // N = 3, 2+2+2+1+1+1+1 for N = 7) with the batch indices, and names the batch.
        let sizes: Vec<usize> = match n {
            1 => vec![10],
            2 => vec![5, 5],
            3 => vec![4, 3, 3],
            _ => vec![2, 2, 2, 1, 1, 1, 1],
        };
        let mut next = 0;
        for (i, path) in jsons.iter().enumerate() {
            let v: Value = serde_json::from_slice(&std::fs::read(path).expect("shard")).expect("shard JSON");
            assert_eq!(v["shard"]["index"], i);
            assert_eq!(v["shard"]["count"], n);
            assert_eq!(v["shard"]["total_runs"], 10);
            assert_eq!(v["shard"]["request_sha256"].as_str().map(str::len), Some(64));
            let idx: Vec<u64> =
                v["runs"].as_array().expect("runs").iter().map(|r| r["index"].as_u64().unwrap()).collect();
            assert_eq!(idx, (next..next + sizes[i] as u64).collect::<Vec<_>>(), "shard {i}/{n}");
            next += sizes[i] as u64;
            // A shard's run is the whole batch's run of that index, bit for bit.
            for run in v["runs"].as_array().unwrap() {
                let k = run["index"].as_u64().unwrap() as usize;
                assert_eq!(run, &whole["runs"][k], "run {k} in shard {i}/{n}");
            }
        }
        // Merge in any order: stdout is the one-machine stdout.
        jsons.reverse();
        let merged = cli(merge_args(&jsons));
        merged.expect_code(0);
        assert_same_batch(&single.stdout, &merged.stdout, &format!("N = {n}"));
        assert!(merged.stderr.is_empty(), "{}", merged.stderr);
    }
}

#[test]
fn merge_refuses_a_missing_shard_a_duplicate_and_a_shard_of_another_request() {
    let dir = tempfile::tempdir().expect("tempdir");
    let req = write_json(dir.path(), "request.json", &monte_carlo_batch());
    let (jsons, _) = run_shards(dir.path(), &req, 3, false);
    let fails = |files: &[PathBuf]| {
        let r = cli(merge_args(files));
        r.expect_code(1).expect_empty_stdout();
        r.stderr
    };
    let e = fails(&[jsons[0].clone(), jsons[2].clone()]);
    assert!(e.contains("shards [1] of 3 are missing"), "{e}");
    let e = fails(&[jsons[0].clone(), jsons[1].clone(), jsons[1].clone(), jsons[2].clone()]);
    assert!(e.contains("shard 1/3 is given twice"), "{e}");

    // Another request (another Monte Carlo seed): same shape, different hash.
    let mut other = monte_carlo_batch();
    other["simulation"]["monte_carlo"]["seed"] = json!(12);
    let other_dir = dir.path().join("other");
    std::fs::create_dir(&other_dir).expect("mkdir");
    let other_req = write_json(&other_dir, "request.json", &other);
    let (other_jsons, _) = run_shards(&other_dir, &other_req, 3, false);
    let e = fails(&[jsons[0].clone(), other_jsons[1].clone(), jsons[2].clone()]);
    assert!(e.contains("is a shard of another batch") && e.contains("request_sha256"), "{e}");
    // Shards of the same request cut differently do not mix either.
    let (two, _) = run_shards(&other_dir, &req, 2, false);
    let e = fails(&[jsons[0].clone(), jsons[1].clone(), two[1].clone()]);
    assert!(e.contains("count differs"), "{e}");
    // A shard of another studio version, or one that lost a run, is refused.
    let tamper = |name: &str, edit: &dyn Fn(&mut Value)| {
        let mut v: Value = serde_json::from_slice(&std::fs::read(&jsons[1]).expect("read")).expect("json");
        edit(&mut v);
        write_json(dir.path(), name, &v)
    };
    let old = tamper("old.json", &|v| v["shard"]["studio_version"] = json!("0.0.1"));
    let e = fails(&[jsons[0].clone(), old, jsons[2].clone()]);
    assert!(e.contains("studio_version differs"), "{e}");
    let short = tamper("short.json", &|v| {
        v["runs"].as_array_mut().expect("runs").pop();
    });
    let e = fails(&[jsons[0].clone(), short, jsons[2].clone()]);
    assert!(e.contains("should hold runs 4..7") && e.contains("2 runs"), "{e}");
    // A one-machine result is not a shard.
    let single = cli([OsStr::new("simulate"), req.as_os_str()]);
    let path = dir.path().join("single.json");
    std::fs::write(&path, &single.stdout).expect("write");
    let e = fails(&[path]);
    assert!(e.contains("not a shard result") && e.contains("--shard I/N"), "{e}");

    // The request's layout does not change its hash: the same request pretty or compact is
    // the same batch.
    let compact = dir.path().join("compact.json");
    std::fs::write(&compact, serde_json::to_vec(&monte_carlo_batch()).expect("ser")).expect("write");
    let (c, _) = run_shards(&other_dir, &compact, 3, false);
    cli(merge_args(&[jsons[0].clone(), c[1].clone(), jsons[2].clone()])).expect_code(0);
}

#[test]
fn simulate_refuses_a_shard_outside_0_to_n_minus_1_or_more_shards_than_runs() {
    let dir = tempfile::tempdir().expect("tempdir");
    let req = write_json(dir.path(), "request.json", &monte_carlo_batch());
    for (shard, says) in [("3/3", "I = 3 is not below N = 3"), ("1", "I/N"), ("0/0", "at least 1"), ("0/11", "N ≤ 10")]
    {
        let r = cli([OsStr::new("simulate"), req.as_os_str(), OsStr::new("--shard"), OsStr::new(shard)]);
        r.expect_code(1).expect_empty_stdout();
        assert!(r.stderr.contains(says), "--shard {shard}: {}", r.stderr);
    }
}

#[test]
fn merge_with_recordings_writes_one_recording_of_every_recorded_run() {
    use rerun::external::re_log_encoding::DecoderApp;
    use rerun::log::{Chunk, LogMsg};
    fn entities(path: &Path) -> (std::collections::BTreeMap<String, usize>, Vec<String>) {
        let bytes = std::fs::read(path).expect("read the recording");
        let (mut rows, mut ids) = (std::collections::BTreeMap::new(), Vec::new());
        for msg in DecoderApp::decode_lazy(BufReader::new(&bytes[..])) {
            match msg.expect("decodable message") {
                LogMsg::ArrowMsg(_, arrow) => {
                    let c = Chunk::from_arrow_msg(&arrow).expect("chunk");
                    if !c.entity_path().is_reserved() {
                        *rows.entry(c.entity_path().to_string()).or_insert(0) += c.num_rows();
                    }
                }
                LogMsg::SetStoreInfo(info) => ids.push(info.info.store_id.recording_id().to_string()),
                LogMsg::BlueprintActivationCommand(_) => {}
            }
        }
        (rows, ids)
    }
    let dir = tempfile::tempdir().expect("tempdir");
    let req = write_json(dir.path(), "request.json", &monte_carlo_batch());
    let single_rrd = dir.path().join("single.rrd");
    let merged_rrd = dir.path().join("merged.rrd");
    let single = cli([OsStr::new("simulate"), req.as_os_str(), OsStr::new("--out"), single_rrd.as_os_str()]);
    single.expect_code(0);
    let (jsons, rrds) = run_shards(dir.path(), &req, 3, true);
    let mut args = merge_args(&jsons);
    args.push("--rrd".into());
    args.extend(rrds.iter().rev().map(|p| p.clone().into_os_string()));
    args.extend(["--out".into(), merged_rrd.clone().into_os_string()]);
    let merged = cli(&args);
    merged.expect_code(0);
    // The JSON is the single run's but for `recording`.
    let (mut a, mut b) = (single.json(), merged.json());
    assert_eq!(b["recording"], merged_rrd.display().to_string());
    a["recording"] = Value::Null;
    b["recording"] = Value::Null;
    assert_eq!(without_timings(&a), without_timings(&b));
    // The merged recording holds every entity of the single run's with as many rows (every
    // run's series, the design and one summary), under one recording id: the request's hash.
    let (want, _) = entities(&single_rrd);
    let (got, ids) = entities(&merged_rrd);
    assert_eq!(got, want);
    for i in 0..10 {
        assert!(got.contains_key(&format!("/runs/{i}/x")), "/runs/{i}/x: {got:?}");
    }
    let sha = b.get("shard").cloned();
    assert!(sha.is_none(), "no shard header in the merge");
    let shard0: Value = serde_json::from_slice(&std::fs::read(&jsons[0]).expect("read")).expect("json");
    assert_eq!(ids, vec![shard0["shard"]["request_sha256"].as_str().expect("sha").to_owned()]);

    // A recording missing, or one of another shard set, is refused before anything is written.
    let mut args = merge_args(&jsons);
    args.push("--rrd".into());
    args.extend(rrds[..2].iter().map(|p| p.clone().into_os_string()));
    let none = dir.path().join("none.rrd");
    args.extend(["--out".into(), none.clone().into_os_string()]);
    let r = cli(&args);
    r.expect_code(1).expect_empty_stdout();
    assert!(r.stderr.contains("shards [2] of 3 are missing"), "{}", r.stderr);
    assert!(!none.exists());
    let mut args = merge_args(&jsons);
    args.push("--rrd".into());
    args.extend([rrds[0].clone(), rrds[1].clone(), single_rrd.clone()].map(|p| p.into_os_string()));
    args.extend(["--out".into(), none.clone().into_os_string()]);
    let r = cli(&args);
    r.expect_code(1).expect_empty_stdout();
    assert!(r.stderr.contains("is not a shard of this batch"), "{}", r.stderr);
    assert!(!none.exists());
}

#[test]
fn slurm_prints_an_array_script_of_n_shards_with_a_dependent_merge() {
    let dir = tempfile::tempdir().expect("tempdir");
    let req = write_json(dir.path(), "request.json", &monte_carlo_batch());
    let r = cli([
        OsStr::new("slurm"),
        req.as_os_str(),
        OsStr::new("--shards"),
        OsStr::new("3"),
        OsStr::new("--workdir"),
        dir.path().as_os_str(),
    ]);
    r.expect_code(0);
    let s = String::from_utf8(r.stdout.clone()).expect("UTF-8");
    assert!(s.lines().any(|l| l == "#SBATCH --array=0-2"), "{s}");
    assert!(s.contains("--shard \"$I/3\""), "{s}");
    assert!(s.contains("--dependency=\"afterok:${SLURM_ARRAY_JOB_ID}\""), "{s}");
    // 11 shards of 10 runs: refused.
    let r = cli([OsStr::new("slurm"), req.as_os_str(), OsStr::new("--shards"), OsStr::new("11")]);
    r.expect_code(1).expect_empty_stdout();
    assert!(r.stderr.contains("1 to 10 shards"), "{}", r.stderr);
}

/// The script as its tasks run it, without a cluster: `bash job.sh` once per task with the
/// variables Slurm sets (`SLURM_ARRAY_TASK_ID`, `SLURM_ARRAY_JOB_ID`, `SLURM_CPUS_PER_TASK`)
/// and a stand-in `sbatch` on PATH that records how task 0 submits the merge; then that
/// merge's `--wrap` command under `/bin/sh`, as Slurm runs it. The merged result must be the
/// one-machine result. (A real cluster runs the same script in `.ci/check_slurm.sh`.)
#[test]
fn the_slurm_script_runs_as_its_tasks_and_its_dependent_merge() {
    let dir = tempfile::tempdir().expect("tempdir");
    let req = write_json(dir.path(), "request.json", &monte_carlo_batch());
    let work = dir.path().join("work");
    let bin = dir.path().join("bin");
    let local = dir.path().join("local");
    for d in [&work, &bin, &local] {
        std::fs::create_dir(d).expect("mkdir");
    }
    let script = dir.path().join("job.sh");
    cli([
        OsStr::new("slurm"),
        req.as_os_str(),
        OsStr::new("--shards"),
        OsStr::new("3"),
        OsStr::new("--workdir"),
        work.as_os_str(),
        OsStr::new("--out"),
        script.as_os_str(),
    ])
    .expect_code(0)
    .expect_empty_stdout();
    let args_file = dir.path().join("sbatch-args");
    let sbatch = bin.join("sbatch");
    std::fs::write(&sbatch, "#!/bin/sh\nprintf '%s\\n' \"$@\" > \"$FAKE_SBATCH_ARGS\"\necho 4242\n").expect("write");
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&sbatch, std::fs::Permissions::from_mode(0o755)).expect("chmod");
    }
    let path = format!("{}:{}", bin.display(), std::env::var("PATH").unwrap_or_default());
    for i in 0..3 {
        let out = Command::new("bash")
            .arg(&script)
            .env("PATH", &path)
            .env("SLURM_ARRAY_TASK_ID", i.to_string())
            .env("SLURM_ARRAY_JOB_ID", "4241")
            .env("SLURM_CPUS_PER_TASK", "1")
            .env("FAKE_SBATCH_ARGS", &args_file)
            .stdin(Stdio::null())
            .output()
            .expect("bash runs");
        assert!(out.status.success(), "task {i}: {}", String::from_utf8_lossy(&out.stderr));
    }
    let mut names = files_in(&work);
    names.retain(|n| n != "merge.jobid");
    assert_eq!(names, ["shard-0.json", "shard-0.rrd", "shard-1.json", "shard-1.rrd", "shard-2.json", "shard-2.rrd"]);
    assert_eq!(std::fs::read_to_string(work.join("merge.jobid")).expect("merge.jobid").trim(), "4242");
    // Task 0 submitted the merge after the whole array, and only task 0 did (one record).
    let args = std::fs::read_to_string(&args_file).expect("sbatch was called");
    let args: Vec<&str> = args.lines().collect();
    assert!(args.contains(&"--dependency=afterok:4241"), "{args:?}");
    assert!(args.contains(&"--kill-on-invalid-dep=yes"), "{args:?}");
    let wrap = args.iter().find_map(|a| a.strip_prefix("--wrap=")).expect("--wrap");
    let out = Command::new("/bin/sh").arg("-c").arg(wrap).current_dir(&work).stdin(Stdio::null()).output().expect("sh");
    assert!(out.status.success(), "the merge: {}", String::from_utf8_lossy(&out.stderr));
    // The one-machine run, its recording named as the merge names its own.
    let single = Command::new(BIN)
        .args([OsStr::new("simulate"), req.as_os_str(), OsStr::new("--out"), OsStr::new("merged.rrd")])
        .current_dir(&local)
        .stdin(Stdio::null())
        .output()
        .expect("simulate");
    assert!(single.status.success());
    let merged = std::fs::read(work.join("merged.json")).expect("merged.json");
    assert_same_batch(&single.stdout, &merged, "the script's merge");
    assert!(work.join("merged.rrd").is_file());
}

// ---------------------------------------------------------------------------------------
// serve

#[test]
fn serve_help_lists_the_flags_and_starts_nothing() {
    let r = cli(["serve", "--help"]);
    r.expect_code(0);
    let help = String::from_utf8(r.stdout).expect("UTF-8");
    // README, Command line: `serve --addr 127.0.0.1:8080 --data-dir ./data`.
    for flag in ["--addr", "--data-dir"] {
        assert!(help.contains(flag), "{flag} not in:\n{help}");
    }
    assert!(help.contains("127.0.0.1:8080"), "the default address:\n{help}");
    assert!(!r.stderr.contains("listening"), "{}", r.stderr);
}

// ---------------------------------------------------------------------------------------
// delay

#[test]
fn delay_prints_the_chart_and_names_bad_fields() {
    let dir = tempfile::tempdir().expect("tempdir");
    // x' = −x + 0.5 x(t − h): |0.5| < 1, stable for every delay (Hayes): one exact interval
    // that reaches past d_cap (JSON null), no crossing.
    let ok = write_json(dir.path(), "scalar.json", &json!({"A": -1.0, "Ad": 0.5, "d_cap": 2.0, "grid": 6}));
    let run = cli(["delay".as_ref(), ok.as_os_str()]);
    run.expect_code(0);
    let v = run.json();
    assert_eq!(v["exact"]["stable_intervals"], json!([[0.0, null]]), "{}", v["exact"]);
    assert_eq!(v["exact"]["crossings"], json!([]));
    assert_eq!(v["certified"].as_array().expect("entries").len(), 4);
    let bad = write_json(dir.path(), "bad.json", &json!({"A": -1.0, "Ad": 0.5, "tau_d": 1.5}));
    let run = cli(["delay".as_ref(), bad.as_os_str()]);
    run.expect_code(1).expect_empty_stdout();
    assert_eq!(run.error_field(&bad), "tau_d");
}

/// `export FORMAT FILE` writes the script to stdout (or `--out`) and exits 0; an input the
/// design cannot use exits 1 naming the field, as `design` does.
#[test]
fn export_writes_each_script_and_refuses_bad_input_naming_the_field() {
    let py = cli(["export".as_ref(), "cvxpy".as_ref(), example_path("matched").as_os_str()]);
    py.expect_code(0);
    let text = String::from_utf8(py.stdout.clone()).unwrap();
    assert!(text.starts_with("#!/usr/bin/env python3\n"));
    assert_eq!(text.matches("json.loads(r\"\"\"").count(), text.matches("\"\"\"),\n").count());
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("matched_lmis.m");
    let m = cli([
        "export".as_ref(),
        "yalmip".as_ref(),
        example_path("matched").as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
    ]);
    m.expect_code(0).expect_empty_stdout();
    let script = std::fs::read_to_string(&out).unwrap();
    assert!(script.starts_with("% Every LMI of the ftsmc-studio design"));
    assert!(script.contains("problems{1}.key = 'observer_lmi_17_corrected';"));
    let mut bad = example("matched");
    bad.as_object_mut().unwrap().remove("simulation");
    bad["plant"]["C"] = json!([[1.0, 0.0]]);
    let file = write_json(dir.path(), "bad.json", &bad);
    let r = cli(["export".as_ref(), "cvxpy".as_ref(), file.as_os_str()]);
    r.expect_code(1).expect_empty_stdout();
    assert_eq!(r.error_field(&file), "plant.C");
}
