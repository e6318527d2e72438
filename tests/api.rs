//! The HTTP API through the Router (`tower::ServiceExt::oneshot`): every endpoint, every
//! error class, jobs and their server-sent events, and one test over a real socket.

use std::time::Duration;

use axum::Router;
use axum::body::Body;
use axum::http::{Method, Request, StatusCode, header};
use ftsmc_studio::api::{self, AppState, Limits};
use http_body_util::BodyExt;
use serde_json::{Value, json};
use tower::ServiceExt;

const MATCHED: &str = include_str!("../examples/matched.json");

struct Studio {
    app: Router,
    _dir: tempfile::TempDir,
}

fn studio_with(limits: Limits) -> Studio {
    let dir = tempfile::tempdir().unwrap();
    let web = concat!(env!("CARGO_MANIFEST_DIR"), "/web");
    let state = AppState::new(dir.path(), web, limits).unwrap();
    Studio { app: api::router(state), _dir: dir }
}

fn studio() -> Studio {
    studio_with(Limits::default())
}

/// The matched example with a short horizon (fast enough for many tests).
fn sim_request() -> Value {
    let mut v: Value = serde_json::from_str(MATCHED).unwrap();
    v["simulation"]["horizon"] = json!(2.0);
    v
}

fn design_request() -> Value {
    let mut v = sim_request();
    v.as_object_mut().unwrap().remove("simulation");
    v
}

struct Reply {
    status: StatusCode,
    headers: axum::http::HeaderMap,
    body: Vec<u8>,
}

impl Reply {
    fn json(&self) -> Value {
        serde_json::from_slice(&self.body)
            .unwrap_or_else(|e| panic!("not JSON ({e}): {}", String::from_utf8_lossy(&self.body)))
    }
    fn content_type(&self) -> &str {
        self.headers.get(header::CONTENT_TYPE).and_then(|v| v.to_str().ok()).unwrap_or("")
    }
    /// Assert an RFC 9457 problem with this status (and field, if given).
    fn problem(&self, status: u16, field: Option<&str>) -> Value {
        assert_eq!(self.status.as_u16(), status, "body: {}", String::from_utf8_lossy(&self.body));
        assert_eq!(self.content_type(), "application/problem+json");
        let p = self.json();
        assert_eq!(p["status"], status);
        // The README's table: one kind per status (503 is `busy` or `timeout`).
        let kinds: &[&str] = match status {
            400 => &["malformed-json"],
            404 => &["not-found"],
            405 => &["method-not-allowed"],
            413 => &["payload-too-large"],
            415 => &["unsupported-media-type"],
            422 => &["invalid-value"],
            409 => &["conflict"],
            429 => &["too-many-jobs"],
            503 => &["busy", "timeout"],
            500 => &["internal"],
            other => panic!("status {other} is not in the README's table"),
        };
        let kind = p["type"].as_str().unwrap();
        assert!(
            kinds.iter().any(|k| kind == format!("urn:ftsmc-studio:problem:{k}")),
            "status {status} with type {kind}"
        );
        assert!(!p["title"].as_str().unwrap().is_empty());
        assert!(!p["detail"].as_str().unwrap().is_empty());
        if let Some(f) = field {
            assert_eq!(p["field"], f, "problem: {p}");
        }
        p
    }
}

async fn send(app: &Router, req: Request<Body>) -> Reply {
    let res = app.clone().oneshot(req).await.unwrap();
    let status = res.status();
    let headers = res.headers().clone();
    let body = res.into_body().collect().await.unwrap().to_bytes().to_vec();
    Reply { status, headers, body }
}

async fn get(app: &Router, uri: &str) -> Reply {
    send(app, Request::get(uri).body(Body::empty()).unwrap()).await
}

async fn post_raw(app: &Router, uri: &str, content_type: Option<&str>, body: impl Into<Body>) -> Reply {
    let mut b = Request::builder().method(Method::POST).uri(uri);
    if let Some(ct) = content_type {
        b = b.header(header::CONTENT_TYPE, ct);
    }
    send(app, b.body(body.into()).unwrap()).await
}

async fn post(app: &Router, uri: &str, body: &Value) -> Reply {
    post_raw(app, uri, Some("application/json"), body.to_string()).await
}

// ------------------------------------------------------------------------------------------
// GET endpoints

#[tokio::test]
async fn health() {
    let s = studio();
    let r = get(&s.app, "/api/health").await;
    assert_eq!(r.status, 200);
    let v = r.json();
    assert_eq!(v["status"], "ok");
    assert_eq!(v["limits"]["max_body_bytes"], 1 << 20);
    assert_eq!(v["limits"]["max_n"], 64);
}

#[tokio::test]
async fn examples_are_valid_simulate_requests() {
    let s = studio();
    let r = get(&s.app, "/api/examples").await;
    assert_eq!(r.status, 200);
    let v = r.json();
    let list = v.as_array().unwrap();
    assert_eq!(list.len(), ftsmc_studio::examples::EXAMPLES.len());
    assert!(!list.is_empty(), "the studio should start with examples preloaded");
    let ids: Vec<&str> = list.iter().map(|e| e["id"].as_str().unwrap()).collect();
    assert_eq!(ids, ["matched", "mismatched", "tradeoff", "route_a_unrealizable", "infeasible"]);
    for e in list {
        let id = e["id"].as_str().unwrap();
        assert!(!e["title"].as_str().unwrap().is_empty(), "{id}");
        // Each example is the file examples/{id}.json, and a valid simulate request.
        let path = format!("{}/examples/{id}.json", env!("CARGO_MANIFEST_DIR"));
        let file: Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        assert_eq!(e["request"], file, "{id}");
        let dto: ftsmc_studio::sim::SimulateRequestDto = serde_json::from_value(e["request"].clone()).unwrap();
        ftsmc_studio::sim::SimulateRequest::try_from(dto).unwrap_or_else(|err| panic!("{id}: {err}"));
        // … whose design has the verdict the README's example table gives it.
        let r = post(&s.app, "/api/design", &e["request"]).await;
        assert_eq!(r.status, 200, "{id}: {}", String::from_utf8_lossy(&r.body));
        let d = r.json();
        let reasons: Vec<&str> = d["reasons"].as_array().unwrap().iter().map(|x| x["id"].as_str().unwrap()).collect();
        match id {
            "matched" => {
                assert_eq!(d["valid"], true, "{id}: {reasons:?}");
                assert_eq!(d["case"]["case"], "matched");
            }
            "mismatched" => {
                assert_eq!(d["valid"], true, "{id}: {reasons:?}");
                assert_eq!(d["case"]["case"], "mismatched");
            }
            "tradeoff" => {
                assert_eq!(d["valid"], true, "{id}: {reasons:?}");
                assert_eq!(d["surface"]["route_b"]["free_parameters"], 2);
            }
            "route_a_unrealizable" => {
                assert_eq!(d["valid"], false, "{id}");
                assert!(reasons.contains(&"surface.realizable"), "{id}: {reasons:?}");
            }
            "infeasible" => {
                assert_eq!(d["valid"], false, "{id}");
                for want in ["surface.hurwitz", "observer.rate"] {
                    assert!(reasons.contains(&want), "{id}: {want} not in {reasons:?}");
                }
            }
            _ => unreachable!(),
        }
    }
}

#[tokio::test]
async fn openapi_describes_every_route() {
    let s = studio();
    let r = get(&s.app, "/api/openapi.json").await;
    assert_eq!(r.status, 200);
    let doc = r.json();
    assert_eq!(doc["openapi"], "3.1.0");
    let paths = doc["paths"].as_object().unwrap();
    for (method, path) in api::ROUTES {
        let op = &paths.get(*path).unwrap_or_else(|| panic!("{path} is not in the OpenAPI document"))[*method];
        assert!(op.is_object(), "{method} {path} has no operation");
        assert!(op["responses"].is_object(), "{method} {path} has no responses");
    }
    // … and nothing is documented that is not routed.
    let mut documented = 0;
    for (path, item) in paths {
        for method in item.as_object().unwrap().keys() {
            assert!(
                api::ROUTES.contains(&(method.as_str(), path.as_str())),
                "{method} {path} is documented but not routed"
            );
            documented += 1;
        }
    }
    assert_eq!(documented, api::ROUTES.len());
    // The job's 202 links to the job routes by operationId, each of which exists.
    let links = &paths["/api/jobs"]["post"]["responses"]["202"]["links"];
    let ids: Vec<&str> = paths
        .values()
        .flat_map(|item| item.as_object().unwrap().values())
        .filter_map(|op| op["operationId"].as_str())
        .collect();
    for name in ["status", "events", "restart"] {
        let link = &links[name];
        assert_eq!(link["parameters"]["id"], "$response.body#/id", "{name}");
        let op = link["operationId"].as_str().unwrap();
        assert!(ids.contains(&op), "link {name} names {op}, which is no operation");
    }
    // Every $ref resolves.
    fn refs(v: &Value, out: &mut Vec<String>) {
        match v {
            Value::Object(m) => {
                for (k, x) in m {
                    if k == "$ref" {
                        out.push(x.as_str().unwrap().to_owned());
                    } else {
                        refs(x, out);
                    }
                }
            }
            Value::Array(a) => a.iter().for_each(|x| refs(x, out)),
            _ => {}
        }
    }
    let mut all = Vec::new();
    refs(&doc, &mut all);
    assert!(!all.is_empty());
    for r in all {
        let name = r.strip_prefix("#/components/schemas/").unwrap();
        assert!(doc["components"]["schemas"][name].is_object(), "dangling $ref {r}");
    }
    // Every routed path answers something other than "no such route".
    for (method, path) in api::ROUTES {
        let uri = path.replace("{id}", "00000000000000000000000000000000");
        let req = Request::builder().method(method.to_uppercase().as_str()).uri(&uri);
        let req = if *method == "post" {
            req.header(header::CONTENT_TYPE, "application/json").body(Body::from("{}"))
        } else {
            req.body(Body::empty())
        };
        let r = send(&s.app, req.unwrap()).await;
        if r.status == 404 {
            let p = r.json();
            assert!(!p["detail"].as_str().unwrap().contains("route"), "{method} {path} is not routed: {p}");
        }
        assert_ne!(r.status, 405, "{method} {path}");
    }
}

#[tokio::test]
async fn web_page_is_served() {
    let s = studio();
    let r = get(&s.app, "/").await;
    assert_eq!(r.status, 200);
    assert!(r.content_type().starts_with("text/html"));
    assert!(String::from_utf8_lossy(&r.body).contains("app.js"));
    for asset in ["/app.js", "/style.css"] {
        let r = get(&s.app, asset).await;
        assert_eq!(r.status, 200, "{asset}");
        let on_disk = std::fs::read(format!("{}/web{asset}", env!("CARGO_MANIFEST_DIR"))).unwrap();
        assert_eq!(r.body, on_disk, "{asset} is served as it is on disk");
    }
    // ServeDir does not leave its directory.
    for uri in ["/../Cargo.toml", "/%2e%2e/Cargo.toml", "/..%2fCargo.toml"] {
        let r = get(&s.app, uri).await;
        assert!(r.status == 404 || r.status == 400, "{uri}: {}", r.status);
    }
}

// ------------------------------------------------------------------------------------------
// POST /api/check, /api/design, /api/lmi

#[tokio::test]
async fn check_accepts_a_plant_or_a_whole_request() {
    let s = studio();
    let full = sim_request();
    let r = post(&s.app, "/api/check", &full).await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    let v = r.json();
    assert_eq!(v["dims"], json!({"n": 3, "m": 1, "p": 2}));
    assert_eq!(v["all_hold"], true);
    assert_eq!(v["case"], "matched");
    let ids: Vec<&str> = v["assumptions"].as_array().unwrap().iter().map(|a| a["id"].as_str().unwrap()).collect();
    // The README's list of assumption ids, less A5.T_invertible (T = [W B] needs the surface,
    // which /api/check does not compute; the design report has it).
    for want in [
        "A1.dims",
        "A1.rank_B",
        "A1.rank_C",
        "A1.rank_CB",
        "A2.controllable",
        "A2.observable",
        "A3.structure",
        "A4.disturbance",
        "matching",
    ] {
        assert!(ids.contains(&want), "{want} missing from {ids:?}");
    }
    // d̄ = 0.5 s, τD = 0 in examples/matched.json.
    assert_eq!(v["delay"], json!({"max_secs": 0.5, "rate_bound": 0.0}));
    // D = B = [0; 0; 1] and Dd = 0.5·B: both residuals ‖(I − BB⁺)D‖/‖D‖ are 0.
    assert!(v["matching_residual_d"].as_f64().unwrap().abs() < 1e-12);
    assert!(v["matching_residual_dd"].as_f64().unwrap().abs() < 1e-12);
    let only = post(&s.app, "/api/check", &json!({"plant": full["plant"]})).await;
    assert_eq!(only.status, 200);
    assert_eq!(only.json(), v);
    // A wrong shape names the field.
    let mut bad = json!({"plant": full["plant"]});
    bad["plant"]["C"] = json!("[1 0]");
    post(&s.app, "/api/check", &bad).await.problem(422, Some("plant.C"));
}

#[tokio::test]
async fn design_returns_the_report() {
    let s = studio();
    let r = post(&s.app, "/api/design", &design_request()).await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    let v = r.json();
    assert_eq!(v["valid"], true, "{}", v["reasons"]);
    assert_eq!(v["dims"], json!({"n": 3, "m": 1, "p": 2}));
    let ids: Vec<&str> = v["assumptions"].as_array().unwrap().iter().map(|a| a["id"].as_str().unwrap()).collect();
    for want in [
        "A1.dims",
        "A1.rank_B",
        "A1.rank_C",
        "A1.rank_CB",
        "A2.controllable",
        "A2.observable",
        "A3.structure",
        "A4.disturbance",
        "matching",
        "A5.T_invertible",
    ] {
        assert!(ids.contains(&want), "{want} missing from {ids:?}");
    }
    // By hand from examples/matched.json (Case 1, (23) with km_eff, margin 0.2):
    // - B⁺ = [0 0 1], so km_eff = km + max(‖B⁺D‖‖E‖, ‖B⁺Dd‖‖Ed‖)
    //   = 0.05 + max(1·√0.05, 0.5·√0.02) = 0.05 + √0.05;
    // - every output surface has S = F C = [f1, 3 f2, f2] and SB = f2 = 1, so S A B = S·[0; 1; 2]
    //   = 3 + 2 = 5 whatever f1: k1 > km_eff‖B‖ + ‖SAB‖ = km_eff + 5;
    // - k3 > kξ + α = 0.1 + 0.5;
    // - Ad B = 0 (the last column of Ad is 0): k4 > km_eff‖B‖ + ‖SAdB‖ = km_eff.
    let km_eff = 0.05 + 0.05f64.sqrt();
    let g = &v["gains"];
    let close = |got: &Value, want: f64, what: &str| {
        let got = got.as_f64().unwrap_or_else(|| panic!("{what}: {got}"));
        assert!((got - want).abs() <= 1e-9 * want.abs().max(1.0), "{what}: {got}, by hand {want}");
    };
    close(&g["k_m_effective"], km_eff, "k_m_effective");
    close(&g["bounds_derived"]["k1"], km_eff + 5.0, "bound k1");
    close(&g["bounds_derived"]["k3"], 0.6, "bound k3");
    close(&g["bounds_derived"]["k4"], km_eff, "bound k4");
    close(&g["k1"], (km_eff + 5.0) * 1.2, "k1");
    close(&g["k3"], 0.72, "k3");
    close(&g["k4"], km_eff * 1.2, "k4");
    // t_r ≤ ‖σ(0)‖/α with α = 0.5: 2 s per unit of ‖σ(0)‖.
    close(&v["reaching_time_bound"]["secs_per_unit_sigma"], 2.0, "reaching time bound");
    assert_eq!(v["observer"]["lmi"]["feasible"], true);
    assert!(v["observer"]["lmi"]["certificate_max_eig"].as_f64().unwrap() < 0.0);
    // A whole simulate request is accepted too (its simulation section is ignored) …
    let full = post(&s.app, "/api/design", &sim_request()).await;
    assert_eq!(full.status, 200);
    assert_eq!(full.json()["gains"], v["gains"]);
    // … but other unknown members are not.
    let mut typo = design_request();
    typo["constans"] = json!({});
    post(&s.app, "/api/design", &typo).await.problem(422, None);
}

#[tokio::test]
async fn lmi_criteria() {
    let s = studio();
    let stable = json!({"criterion": "delay_independent", "A": "[-2 0; 0 -0.9]", "Ad": [[-1, 0], [-1, -1]]});
    let r = post(&s.app, "/api/lmi", &stable).await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    let v = r.json();
    assert_eq!(v["criterion"], "lk_delay_independent");
    // By hand: x2' = −0.9 x2 − x2(t − d) − x1(t − d) has |−1| > 0.9, so the benchmark loses
    // stability at a finite delay (cos ωd = −0.9, ω = √(1 − 0.81): d* = arccos(−0.9)/√0.19
    // ≈ 6.17 s). No delay-independent certificate can exist.
    assert_eq!(v["feasible"], false, "{v}");
    // With A = −2I both diagonal subsystems x' = −2x − x(t − d) satisfy 2 > |−1| and the
    // coupling −x1(t − d) can be scaled away (x2 → x2/c): delay-independently stable, and the
    // (strict) LK condition holds.
    let di_stable = json!({"criterion": "delay_independent", "A": "[-2 0; 0 -2]", "Ad": "[-1 0; -1 -1]"});
    let v = post(&s.app, "/api/lmi", &di_stable).await.json();
    assert_eq!(v["feasible"], true, "{v}");
    assert_eq!(v["status"], "solved", "{v}");
    assert_eq!(v["certificate_agrees"], true, "{v}");
    assert!(v["certificate_max_eig"].as_f64().unwrap() < 0.0, "{v}");

    let unstable = json!({"criterion": "delay_independent", "A": "[1 0; 0 1]", "Ad": "[0 0; 0 0]"});
    let v = post(&s.app, "/api/lmi", &unstable).await.json();
    assert_eq!(v["feasible"], false);

    let obs = json!({"criterion": "observer_17", "J": "[-1]", "Jd": "[0.2]", "tau_d": 0.3});
    let v = post(&s.app, "/api/lmi", &obs).await.json();
    assert_eq!(v["feasible"], true, "{v}");

    let dd = json!({"criterion": "delay_dependent", "A": "[-2 0; 0 -0.9]", "Ad": "[-1 0; -1 -1]", "h": 1.0});
    assert_eq!(post(&s.app, "/api/lmi", &dd).await.json()["feasible"], true);

    let bound = json!({"criterion": "max_delay_jensen", "A": "[-2 0; 0 -0.9]", "Ad": "[-1 0; -1 -1]", "tol_secs": 0.01, "d_cap": 10});
    let v = post(&s.app, "/api/lmi", &bound).await.json();
    assert_eq!(v["certified"], true, "{v}");
    let h = v["h_max"].as_f64().unwrap();
    // The Jensen criterion's published bound for this benchmark is 4.47 s (4.472); a certified
    // delay is never above it, and the bisection (tol 0.01 s) comes within 0.07 s of it.
    assert!((4.40..=4.472).contains(&h), "Jensen h_max = {h}");
    // Beyond the published bound the Jensen LMI is infeasible.
    let beyond = json!({"criterion": "delay_dependent", "A": "[-2 0; 0 -0.9]", "Ad": "[-1 0; -1 -1]", "h": 4.6});
    assert_eq!(post(&s.app, "/api/lmi", &beyond).await.json()["feasible"], false);

    // Wirtinger (Seuret & Gouaisbaut 2013) is less conservative than Jensen: its published bound
    // for this benchmark is 6.059 s, and no criterion can certify beyond the exact delay margin
    // arccos(−0.9)/√0.19 ≈ 6.17 s (derived above). Bisection tolerance 0.05 s.
    let exact_margin = (-0.9f64).acos() / 0.19f64.sqrt();
    assert!((exact_margin - 6.1726).abs() < 1e-4, "{exact_margin}");
    let w = json!({"criterion": "max_delay_wirtinger", "A": "[-2 0; 0 -0.9]", "Ad": "[-1 0; -1 -1]", "tol_secs": 0.05});
    let v = post(&s.app, "/api/lmi", &w).await.json();
    assert_eq!(v["certified"], true, "{v}");
    let hw = v["h_max"].as_f64().unwrap();
    println!("max delay certified: Jensen {h} s, Wirtinger {hw} s (exact margin {exact_margin:.4} s)");
    assert!(hw < exact_margin, "Wirtinger h_max = {hw}");
    assert!((6.059 - 0.1..=6.059).contains(&hw), "Wirtinger h_max = {hw}, published 6.059");

    // Invalid input: 422 naming the field.
    post(&s.app, "/api/lmi", &json!({"criterion": "delay_independent", "A": "[1 2 3]", "Ad": "[1]"}))
        .await
        .problem(422, Some("A"));
    post(&s.app, "/api/lmi", &json!({"criterion": "delay_independent", "A": "[1 0; 0 1]", "Ad": "[1]"}))
        .await
        .problem(422, Some("Ad"));
    post(&s.app, "/api/lmi", &json!({"criterion": "observer_17", "J": "[1 x]", "Jd": "[1]"}))
        .await
        .problem(422, Some("J"));
    post(&s.app, "/api/lmi", &json!({"criterion": "delay_independent", "A": "[-1]", "Ad": "[0]", "tau_d": 1.0}))
        .await
        .problem(422, Some("tau_d"));
    post(&s.app, "/api/lmi", &json!({"criterion": "delay_dependent", "A": "[-1]", "Ad": "[0]", "h": -1}))
        .await
        .problem(422, Some("h"));
    post(&s.app, "/api/lmi", &json!({"criterion": "max_delay_jensen", "A": "[-1]", "Ad": "[0]", "d_cap": 1e9}))
        .await
        .problem(422, Some("d_cap"));
    post(
        &s.app,
        "/api/lmi",
        &json!({"criterion": "delay_independent", "A": "[-1]", "Ad": "[0]", "settings": {"max_iter": 0}}),
    )
    .await
    .problem(422, Some("settings.max_iter"));
    post(&s.app, "/api/lmi", &json!({"criterion": "nonsense", "A": "[-1]", "Ad": "[0]"})).await.problem(422, None);
    post(&s.app, "/api/lmi", &json!({"criterion": "delay_independent", "A": "[-1]", "Ad": "[0]", "extra": 1}))
        .await
        .problem(422, None);
}

// ------------------------------------------------------------------------------------------
// POST /api/simulate, recordings

#[tokio::test]
async fn simulate_returns_summary_traces_and_a_recording() {
    let s = studio();
    let r = post(&s.app, "/api/simulate", &sim_request()).await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    let v = r.json();
    let runs = v["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 3);
    for (i, run) in runs.iter().enumerate() {
        assert_eq!(run["index"], i);
        // T = 2 s at h = 1 ms: ⌈2/0.001⌉ = 2000 steps, ending at 2000·h = 2 s.
        assert!((run["final_state"]["t"].as_f64().unwrap() - 2.0).abs() < 1e-12);
        // At most max_trace_points = 500 points: every k-th step point from t = 0, plus the last.
        let t: Vec<f64> = run["traces"]["t"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
        let stride = run["traces"]["stride"].as_u64().unwrap() as usize;
        assert!(t.len() <= 500 && stride >= 5, "{} points with stride {stride}", t.len());
        let expected_points = 2000 / stride + 1 + usize::from(2000 % stride != 0);
        assert_eq!(t.len(), expected_points);
        assert_eq!(t[0], 0.0);
        assert!((t[t.len() - 1] - 2.0).abs() < 1e-12);
        assert!((t[1] - stride as f64 * 1e-3).abs() < 1e-12);
        assert_eq!(run["traces"]["x"].as_array().unwrap().len(), t.len());
        assert_eq!(run["scenario"]["seed"], i as u64 + 1, "examples/matched.json seeds 1, 2, 3");
    }
    assert_eq!(v["summary"]["runs"], 3);
    assert!(v["design"]["valid"].as_bool().unwrap());
    let id = v["recording_id"].as_str().unwrap();
    assert_eq!(id.len(), 32);
    let url = v["recording"].as_str().unwrap();
    assert_eq!(url, format!("/api/recordings/{id}"));

    let rec = get(&s.app, url).await;
    assert_eq!(rec.status, 200);
    // The download is the file DATA_DIR/recordings/{id}.rrd.
    let on_disk = std::fs::read(s._dir.path().join("recordings").join(format!("{id}.rrd"))).unwrap();
    assert!(!on_disk.is_empty());
    assert_eq!(rec.body, on_disk);
    assert_eq!(rec.content_type(), "application/octet-stream");
    let cd = rec.headers.get(header::CONTENT_DISPOSITION).unwrap().to_str().unwrap();
    assert_eq!(cd, format!("attachment; filename=\"ftsmc-{id}.rrd\""));
}

#[tokio::test]
async fn traces_are_kept_for_the_first_runs_only() {
    let s = studio_with(Limits { max_traced_runs: 1, ..Limits::default() });
    let v = post(&s.app, "/api/simulate", &sim_request()).await.json();
    let runs = v["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 3);
    assert!(!runs[0]["traces"]["t"].as_array().unwrap().is_empty());
    for r in &runs[1..] {
        assert!(r["traces"]["t"].as_array().unwrap().is_empty());
        assert!(r["metrics"]["final_x_norm"].is_number());
    }
    assert!(v["warnings"].as_array().unwrap().iter().any(|w| w.as_str().unwrap().contains("first 1 of 3 runs")));
}

#[tokio::test]
async fn recordings_reject_unknown_and_malformed_ids() {
    let s = studio();
    for id in [
        "00000000000000000000000000000000",
        "..%2F..%2F..%2Fetc%2Fpasswd",
        "..",
        "0123456789ABCDEF0123456789ABCDEF",
        "0123456789abcdef0123456789abcdef.rrd",
        "%00",
        "x",
    ] {
        let r = get(&s.app, &format!("/api/recordings/{id}")).await;
        r.problem(404, None);
    }
}

#[tokio::test]
async fn simulate_validates_the_simulation_section() {
    let s = studio();
    let mut v = sim_request();
    v["simulation"]["step"] = json!(-0.1);
    post(&s.app, "/api/simulate", &v).await.problem(422, Some("simulation.step"));
    let mut v = sim_request();
    v["simulation"]["history"]["x0"] = json!([1.0, 2.0]);
    post(&s.app, "/api/simulate", &v).await.problem(422, Some("simulation.history.x0"));
    // The README's examples of field paths, at full depth.
    let mut v = sim_request();
    v["simulation"]["scenarios"][1]["uncertainty"] = json!("cosmic_rays");
    post(&s.app, "/api/simulate", &v).await.problem(422, Some("simulation.scenarios[1].uncertainty"));
    for seed in [json!("x"), json!(-1), json!(1.5)] {
        let mut v = sim_request();
        v["simulation"]["scenarios"][1]["seed"] = seed.clone();
        let p = post(&s.app, "/api/simulate", &v).await.problem(422, Some("simulation.scenarios[1].seed"));
        assert!(p["detail"].as_str().unwrap().starts_with("simulation.scenarios[1].seed: "), "{seed}: {p}");
    }
    let mut v = sim_request();
    v["simulation"]["scenarios"][2]["switch_period"] = json!(-1.0);
    post(&s.app, "/api/simulate", &v).await.problem(422, Some("simulation.scenarios[2].switch_period"));
    let mut v = sim_request();
    v.as_object_mut().unwrap().remove("simulation");
    post(&s.app, "/api/simulate", &v).await.problem(422, None);
    // A batch too large for the synchronous endpoint: 422 pointing at jobs.
    let mut v = sim_request();
    v["simulation"]["monte_carlo"] = json!({"runs": 100});
    let p = post(&s.app, "/api/simulate", &v).await.problem(422, Some("simulation"));
    assert!(p["detail"].as_str().unwrap().contains("/api/jobs"), "{p}");
}

// ------------------------------------------------------------------------------------------
// Jobs

/// Remove members that legitimately differ between two identical computations.
fn strip_volatile(v: &mut Value) {
    match v {
        Value::Object(m) => {
            // Timings (solver, delay searches, charts) and the recording's id vary run to run.
            for k in ["solve_ms", "search_ms", "chart_ms", "recording", "recording_id"] {
                m.remove(k);
            }
            m.values_mut().for_each(strip_volatile);
        }
        Value::Array(a) => a.iter_mut().for_each(strip_volatile),
        _ => {}
    }
}

/// Parse an SSE body into (id, event, data).
fn sse_events(body: &str) -> Vec<(u64, String, Value)> {
    body.split("\n\n")
        .filter(|b| b.lines().any(|l| l.starts_with("event:")))
        .map(|block| {
            let mut id = None;
            let mut event = String::new();
            let mut data = String::new();
            for line in block.lines() {
                if let Some(x) = line.strip_prefix("id:") {
                    id = Some(x.trim().parse::<u64>().unwrap());
                } else if let Some(x) = line.strip_prefix("event:") {
                    event = x.trim().to_owned();
                } else if let Some(x) = line.strip_prefix("data:") {
                    data.push_str(x.strip_prefix(' ').unwrap_or(x));
                }
            }
            (id.unwrap(), event, serde_json::from_str(&data).unwrap())
        })
        .collect()
}

#[tokio::test]
async fn job_progress_events_arrive_in_order_and_the_result_matches_simulate() {
    let s = studio();
    let req = sim_request();
    let created = post(&s.app, "/api/jobs", &req).await;
    assert_eq!(created.status, 202, "{}", String::from_utf8_lossy(&created.body));
    let c = created.json();
    let id = c["id"].as_str().unwrap().to_owned();
    assert_eq!(created.headers.get(header::LOCATION).unwrap(), &format!("/api/jobs/{id}"));
    assert_eq!(c["total_runs"], 3);

    let res = s
        .app
        .clone()
        .oneshot(Request::get(format!("/api/jobs/{id}/events")).body(Body::empty()).unwrap())
        .await
        .unwrap();
    assert_eq!(res.status(), 200);
    assert!(res.headers()[header::CONTENT_TYPE].to_str().unwrap().starts_with("text/event-stream"));
    let body = tokio::time::timeout(Duration::from_secs(300), res.into_body().collect())
        .await
        .expect("the event stream ends")
        .unwrap()
        .to_bytes();
    let events = sse_events(&String::from_utf8_lossy(&body));
    assert!(events.len() >= 2, "{events:?}");
    let (last, progress) = events.split_last().unwrap();
    assert_eq!(last.1, "done", "{last:?}");
    let mut prev_id = None;
    let mut prev_done = 0;
    for (eid, name, data) in progress {
        assert_eq!(name, "progress");
        assert!(prev_id.is_none_or(|p| *eid > p), "ids in order");
        prev_id = Some(*eid);
        let done = data["done_runs"].as_u64().unwrap();
        assert!(done >= prev_done, "progress never goes back");
        assert_eq!(data["total_runs"], 3);
        let f = data["progress"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&f));
        prev_done = done;
    }
    assert!(last.0 > prev_id.unwrap_or(0) || progress.is_empty());
    // One event per change: no two consecutive progress events carry the same data.
    for w in progress.windows(2) {
        assert_ne!(w[0].2, w[1].2, "two consecutive progress events with the same data: {w:?}");
    }
    assert_eq!(last.2["state"], "succeeded");
    assert_eq!(last.2["progress"], 1.0);
    assert_eq!(last.2["done_runs"], 3);

    // The status endpoint agrees with the final event.
    let st = get(&s.app, &format!("/api/jobs/{id}")).await;
    assert_eq!(st.status, 200);
    let st = st.json();
    assert_eq!(st["state"], "succeeded");
    assert_eq!(st["done_runs"], 3);
    let mut job_result = st["result"].clone();
    let rid = job_result["recording_id"].as_str().unwrap().to_owned();
    assert_eq!(job_result["recording"], format!("/api/recordings/{rid}"));
    assert_eq!(get(&s.app, job_result["recording"].as_str().unwrap()).await.status, 200);

    // … and matches the synchronous endpoint (up to solver timings and the recording id).
    let mut sync = post(&s.app, "/api/simulate", &req).await.json();
    let mut final_result = last.2["result"].clone();
    strip_volatile(&mut job_result);
    strip_volatile(&mut final_result);
    strip_volatile(&mut sync);
    assert_eq!(job_result, final_result);
    assert_eq!(job_result, sync);
}

#[tokio::test]
async fn job_errors() {
    let s = studio();
    get(&s.app, "/api/jobs/00000000000000000000000000000000").await.problem(404, None);
    get(&s.app, "/api/jobs/not-a-job").await.problem(404, None);
    get(&s.app, "/api/jobs/00000000000000000000000000000000/events").await.problem(404, None);
    let mut v = sim_request();
    v["plant"]["B"] = json!("[0; 1]");
    post(&s.app, "/api/jobs", &v).await.problem(422, Some("plant.B"));
    let mut v = sim_request();
    v["simulation"]["monte_carlo"] = json!({"runs": 20_000});
    post(&s.app, "/api/jobs", &v).await.problem(422, Some("simulation"));
}

#[tokio::test]
async fn a_job_whose_design_is_invalid_fails_with_a_problem() {
    let s = studio();
    let mut v = sim_request();
    // Forcing Case 1 on mismatched uncertainty is refused by the design.
    v["plant"]["D"] = json!("[1; 0; 0]");
    v["case"] = json!("matched");
    let created = post(&s.app, "/api/jobs", &v).await;
    assert_eq!(created.status, 202);
    let id = created.json()["id"].as_str().unwrap().to_owned();
    let mut status = Value::Null;
    for _ in 0..600 {
        status = get(&s.app, &format!("/api/jobs/{id}")).await.json();
        if status["state"] == "failed" || status["state"] == "succeeded" {
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert_eq!(status["state"], "failed", "{status}");
    assert_eq!(status["error"]["status"], 422);
    assert_eq!(status["error"]["field"], "case");
    assert_eq!(status["error"]["type"], "urn:ftsmc-studio:problem:invalid-value");
    assert!(status.get("result").is_none(), "{status}");

    // The event stream of the failed job ends with one `failed` event carrying the problem.
    let res = s
        .app
        .clone()
        .oneshot(Request::get(format!("/api/jobs/{id}/events")).body(Body::empty()).unwrap())
        .await
        .unwrap();
    assert_eq!(res.status(), 200);
    let body = tokio::time::timeout(Duration::from_secs(60), res.into_body().collect())
        .await
        .expect("the event stream of a finished job ends")
        .unwrap()
        .to_bytes();
    let events = sse_events(&String::from_utf8_lossy(&body));
    let (last, before) = events.split_last().expect("at least the final event");
    assert_eq!(last.1, "failed", "{events:?}");
    assert!(before.iter().all(|e| e.1 == "progress"), "{events:?}");
    assert!(!events.iter().any(|e| e.1 == "done"), "{events:?}");
    assert_eq!(last.2["id"], id.as_str());
    assert_eq!(last.2["state"], "failed");
    assert_eq!(last.2["error"], status["error"]);
}

/// `serve --executor slurm` where Slurm refuses the job (no `sbatch`, no cluster configured,
/// or — with a cluster up — a partition that does not exist): the job fails with a 502
/// `cluster` problem naming the command, and its work directory keeps the request as posted
/// and the script, whose array has one task per run when the batch has fewer runs than
/// `--slurm-shards` (the real cluster is exercised by `.ci/check_slurm.sh`).
#[tokio::test]
async fn a_slurm_job_that_slurm_refuses_fails_with_a_cluster_problem_and_keeps_its_script() {
    let dir = tempfile::tempdir().unwrap();
    let web = concat!(env!("CARGO_MANIFEST_DIR"), "/web");
    let exec = ftsmc_studio::slurm::SlurmExecutor {
        shards: 4,
        partition: Some("no_such_partition_ftsmc_test".into()),
        ..Default::default()
    };
    let state = AppState::new(dir.path(), web, Limits::default()).unwrap().with_executor(api::Executor::Slurm(exec));
    let app = api::router(state);
    let mut v = sim_request();
    v["simulation"]["scenarios"] = json!([{"seed": 1}, {"seed": 2}]);
    let created = post(&app, "/api/jobs", &v).await;
    assert_eq!(created.status, 202);
    let created = created.json();
    let id = created["id"].as_str().unwrap().to_owned();
    assert_eq!(created["total_runs"], 2);
    let mut status = Value::Null;
    for _ in 0..1200 {
        status = get(&app, &format!("/api/jobs/{id}")).await.json();
        if status["state"] == "failed" || status["state"] == "succeeded" {
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert_eq!(status["state"], "failed", "{status}");
    assert_eq!(status["error"]["status"], 502, "{status}");
    assert_eq!(status["error"]["type"], "urn:ftsmc-studio:problem:cluster");
    let detail = status["error"]["detail"].as_str().unwrap();
    assert!(detail.contains("sbatch") && detail.contains("Slurm"), "{detail}");
    let work = dir.path().join("slurm").join(&id);
    let posted: Value = serde_json::from_slice(&std::fs::read(work.join("request.json")).unwrap()).unwrap();
    assert_eq!(posted, v);
    let script = std::fs::read_to_string(work.join("job.sh")).unwrap();
    // 2 runs, 4 shards asked: 2 tasks.
    assert!(script.lines().any(|l| l == "#SBATCH --array=0-1"), "{script}");
    assert!(script.lines().any(|l| l == "#SBATCH --partition=no_such_partition_ftsmc_test"), "{script}");
}

// ------------------------------------------------------------------------------------------
// Error classes

#[tokio::test]
async fn malformed_json_is_400() {
    let s = studio();
    for body in ["{not json", "", "{\"plant\": ", "[1, 2"] {
        for uri in ["/api/check", "/api/design", "/api/lmi", "/api/simulate", "/api/jobs"] {
            post_raw(&s.app, uri, Some("application/json"), body).await.problem(400, None);
        }
    }
}

#[tokio::test]
async fn missing_content_type_is_415() {
    let s = studio();
    post_raw(&s.app, "/api/design", None, design_request().to_string()).await.problem(415, None);
    post_raw(&s.app, "/api/design", Some("text/plain"), design_request().to_string()).await.problem(415, None);
}

#[tokio::test]
async fn too_large_is_413() {
    let s = studio_with(Limits { max_body_bytes: 4096, ..Limits::default() });
    let mut v = design_request();
    v["name"] = json!("x".repeat(5000));
    post(&s.app, "/api/design", &v).await.problem(413, None);
    // The default limit is 1 MiB.
    let s = studio();
    let big = format!("{{\"plant\": {{\"A\": \"{}\"}}}}", "0 ".repeat(600_000));
    post_raw(&s.app, "/api/check", Some("application/json"), big).await.problem(413, None);
}

#[tokio::test]
async fn invalid_values_are_422_with_the_field_path() {
    let s = studio();
    let cases: Vec<(&str, Box<dyn Fn(&mut Value)>)> = vec![
        ("plant.B", Box::new(|v| v["plant"]["B"] = json!("[0; 1]"))),
        ("plant.C", Box::new(|v| v["plant"]["C"] = json!("[1 0 x]"))),
        ("plant.A", Box::new(|v| v["plant"]["A"] = json!([[1, 2], [3]]))),
        ("plant.k_xi", Box::new(|v| v["plant"]["k_xi"] = json!("abc"))),
        ("plant.k_m", Box::new(|v| v["plant"]["k_m"] = json!(-1.0))),
        ("plant.delay.max", Box::new(|v| v["plant"]["delay"] = json!({"rate_bound": 0.1}))),
        ("plant.delay.max", Box::new(|v| v["plant"]["delay"]["max"] = json!(-1.0))),
        ("plant.delay.rate_bound", Box::new(|v| v["plant"]["delay"]["rate_bound"] = json!(1.0))),
        ("plant.Ad", Box::new(|v| v["plant"]["Ad"] = json!("[1 0; 0 1]"))),
        ("plant.Ed", Box::new(|v| v["plant"]["Ed"] = json!("[1 0]"))),
        ("constants.alpha", Box::new(|v| v["constants"]["alpha"] = json!(-1.0))),
        ("constants.beta", Box::new(|v| v["constants"]["beta"] = json!(true))),
        ("surface.eigenvalues", Box::new(|v| v["surface"] = json!({"route": "eigenstructure", "eigenvalues": [-1]}))),
        ("surface.F", Box::new(|v| v["surface"] = json!({"route": "given", "F": "[1 2 3]"}))),
        ("case", Box::new(|v| v["case"] = json!("sometimes"))),
    ];
    for (field, mutate) in cases {
        let mut v = design_request();
        mutate(&mut v);
        post(&s.app, "/api/design", &v).await.problem(422, Some(field));
    }
    // Forcing Case 1 on a mismatched plant is refused by the design itself.
    let mut v = design_request();
    v["plant"]["D"] = json!("[1; 0; 0]");
    v["case"] = json!("matched");
    post(&s.app, "/api/design", &v).await.problem(422, Some("case"));
}

#[tokio::test]
async fn the_order_of_the_plant_is_limited() {
    let s = studio_with(Limits { max_n: 2, ..Limits::default() });
    let p = post(&s.app, "/api/check", &design_request()).await.problem(422, Some("plant.A"));
    assert!(p["detail"].as_str().unwrap().contains("limit"), "{p}");
    post(
        &s.app,
        "/api/lmi",
        &json!({"criterion": "delay_independent", "A": "[-1 0 0; 0 -1 0; 0 0 -1]", "Ad": "[0 0 0; 0 0 0; 0 0 0]"}),
    )
    .await
    .problem(422, Some("A"));
    // The default limit is 64: a 65-state plant is refused before any computation.
    let s = studio();
    let n = 65;
    let eye: Vec<Vec<f64>> = (0..n).map(|i| (0..n).map(|j| if i == j { -1.0 } else { 0.0 }).collect()).collect();
    let v = json!({"plant": {"A": eye, "Ad": eye, "B": [[1.0]], "C": [[1.0]], "delay": {"max": 0.1}}});
    post(&s.app, "/api/check", &v).await.problem(422, Some("plant.A"));
}

#[tokio::test]
async fn unknown_routes_and_methods() {
    let s = studio();
    get(&s.app, "/api/nope").await.problem(404, None);
    post(&s.app, "/api/nope", &json!({})).await.problem(404, None);
    get(&s.app, "/api/design").await.problem(405, None);
    post(&s.app, "/api/health", &json!({})).await.problem(405, None);
    // Outside /api, a missing file of the web directory is a plain 404.
    assert_eq!(get(&s.app, "/no-such-file.html").await.status, 404);
}

#[tokio::test]
async fn too_many_jobs_is_429_and_a_full_cpu_is_503() {
    let dir = tempfile::tempdir().unwrap();
    let limits =
        Limits { max_active_jobs: 1, cpu_slots: 1, queue_wait: Duration::from_millis(50), ..Limits::default() };
    let state = AppState::new(dir.path(), concat!(env!("CARGO_MANIFEST_DIR"), "/web"), limits).unwrap();
    let app = api::router(state.clone());
    // Hold the only CPU slot: the server is busy.
    let slot = state.reserve_cpu_slot().await.unwrap();
    assert_eq!(state.cpu_in_use(), 1);
    let busy = post(&app, "/api/design", &design_request()).await;
    busy.problem(503, None);
    assert_eq!(busy.json()["type"], "urn:ftsmc-studio:problem:busy");
    retry_after_secs(&busy);
    post(&app, "/api/lmi", &json!({"criterion": "delay_independent", "A": "[-1]", "Ad": "[0]"}))
        .await
        .problem(503, None);
    // A job is accepted and waits in the queue …
    let created = post(&app, "/api/jobs", &sim_request()).await;
    assert_eq!(created.status, 202);
    let id = created.json()["id"].as_str().unwrap().to_owned();
    tokio::time::sleep(Duration::from_millis(100)).await;
    let st = get(&app, &format!("/api/jobs/{id}")).await.json();
    assert_eq!(st["state"], "queued");
    assert_eq!(st["progress"], 0.0);
    // … a second one exceeds the queue.
    let full = post(&app, "/api/jobs", &sim_request()).await;
    let p = full.problem(429, None);
    assert_eq!(p["type"], "urn:ftsmc-studio:problem:too-many-jobs");
    assert!(p["detail"].as_str().unwrap().contains("limit 1"));
    retry_after_secs(&full);
    assert!(get(&app, "/api/health").await.json()["jobs"]["queued"] == 1);
    // Health stays fast while the CPU is taken.
    let t0 = std::time::Instant::now();
    assert_eq!(get(&app, "/api/health").await.status, 200);
    assert!(t0.elapsed() < Duration::from_secs(1));
    // Free the slot: the job runs to the end, and the queue has room again.
    drop(slot);
    let mut state_now = Value::Null;
    for _ in 0..1200 {
        state_now = get(&app, &format!("/api/jobs/{id}")).await.json()["state"].clone();
        if state_now == "succeeded" || state_now == "failed" {
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert_eq!(state_now, "succeeded");
    assert_eq!(post(&app, "/api/jobs", &sim_request()).await.status, 202);
}

#[tokio::test]
async fn the_request_time_limit_is_503() {
    let s = studio_with(Limits { request_timeout: Duration::from_millis(1), ..Limits::default() });
    let r = post(&s.app, "/api/design", &design_request()).await;
    let p = r.problem(503, None);
    assert_eq!(p["type"], "urn:ftsmc-studio:problem:timeout");
    retry_after_secs(&r);
}

/// `Retry-After` as RFC 9110 delay-seconds (1*DIGIT), at least 1 s.
fn retry_after_secs(r: &Reply) -> u64 {
    let v = r.headers.get(header::RETRY_AFTER).expect("a Retry-After header").to_str().unwrap();
    assert!(!v.is_empty() && v.bytes().all(|b| b.is_ascii_digit()), "Retry-After: {v}");
    let secs: u64 = v.parse().unwrap();
    assert!(secs >= 1, "Retry-After: {v}");
    secs
}

/// Mutations of a valid request never produce a 5xx (nor a panic).
#[tokio::test]
async fn no_input_reaches_a_500() {
    let s = studio();
    let base = sim_request();
    let junk = [
        json!(null),
        json!(-1),
        json!(1e308),
        json!("x"),
        json!("[1 2; 3]"),
        json!([]),
        json!({}),
        json!([[1e308, -1e308]]),
        json!(true),
    ];
    let mut paths = Vec::new();
    fn leaves(v: &Value, path: Vec<String>, out: &mut Vec<Vec<String>>) {
        match v {
            Value::Object(m) => m.iter().for_each(|(k, x)| {
                let mut p = path.clone();
                p.push(k.clone());
                leaves(x, p, out);
            }),
            _ => out.push(path),
        }
    }
    leaves(&base["plant"], vec!["plant".into()], &mut paths);
    for path in &paths {
        for j in &junk {
            let mut v = json!({"plant": base["plant"].clone()});
            let mut cur = &mut v;
            for k in path {
                cur = &mut cur[k.as_str()];
            }
            *cur = j.clone();
            let r = post(&s.app, "/api/check", &v).await;
            assert!(r.status.as_u16() < 500, "{path:?} = {j}: {} {}", r.status, String::from_utf8_lossy(&r.body));
            assert!(r.status == 200 || r.content_type() == "application/problem+json");
        }
    }
    // Bad simulation sections are rejected before anything runs.
    for key in ["horizon", "step", "history", "delay", "scenarios", "monte_carlo", "controller"] {
        for j in [json!(null), json!(-1), json!("x"), json!({}), json!([[]])] {
            let mut v = base.clone();
            v["simulation"][key] = j.clone();
            let r = post(&s.app, "/api/simulate", &v).await;
            assert!(
                r.status.as_u16() < 500,
                "simulation.{key} = {j}: {} {}",
                r.status,
                String::from_utf8_lossy(&r.body)
            );
        }
    }
    for body in [json!([]), json!(1), json!("plant"), json!({"plant": []}), json!({"criterion": 5})] {
        for uri in ["/api/check", "/api/design", "/api/lmi", "/api/simulate", "/api/jobs"] {
            let r = post(&s.app, uri, &body).await;
            r.problem(422, None);
        }
    }
}

/// The same plant mutations sent as whole design requests to `/api/design` (which, unlike
/// `/api/check`, goes on to compute a design when the plant is accepted): never a 5xx.
#[tokio::test]
async fn no_mutated_plant_reaches_a_500_in_design() {
    let s = studio();
    let base = design_request();
    let junk = [
        json!(null),
        json!(-1),
        json!(0),
        json!(1e308),
        json!(1e12),
        json!("x"),
        json!("[1 2; 3]"),
        json!("[0 0 0; 0 0 0; 0 0 0]"),
        json!("[NaN]"),
        json!([]),
        json!({}),
        json!([[1e308, -1e308]]),
        json!(true),
    ];
    fn leaves(v: &Value, path: Vec<String>, out: &mut Vec<Vec<String>>) {
        match v {
            Value::Object(m) => m.iter().for_each(|(k, x)| {
                let mut p = path.clone();
                p.push(k.clone());
                leaves(x, p, out);
            }),
            _ => out.push(path),
        }
    }
    let mut paths = Vec::new();
    leaves(&base["plant"], vec!["plant".into()], &mut paths);
    assert!(paths.len() >= 12, "{paths:?}");
    let mut computed = 0;
    for path in &paths {
        for j in &junk {
            let mut v = base.clone();
            let mut cur = &mut v;
            for k in path {
                cur = &mut cur[k.as_str()];
            }
            *cur = j.clone();
            let r = post(&s.app, "/api/design", &v).await;
            assert!(r.status.as_u16() < 500, "{path:?} = {j}: {} {}", r.status, String::from_utf8_lossy(&r.body));
            if r.status == 200 {
                computed += 1;
                assert!(r.json()["valid"].is_boolean());
            } else {
                r.problem(r.status.as_u16(), None);
            }
        }
    }
    // Some mutations are accepted and designed (e.g. k_xi = 0, a zero Ad): the design path
    // itself was exercised, not only the validation.
    assert!(computed > 0);
}

// ------------------------------------------------------------------------------------------
// Batch limits

/// x1' = x1 from x1 = 1 (x2' = −x2 from 0), u = 0, h = 0.5, stopped as diverged once ‖x‖ > 1.5:
/// one RK4 step gives x1 = 1 + 0.5 + 0.5²/2 + 0.5³/6 + 0.5⁴/24 = 1.6484375, so every run stops
/// after its first step whatever its horizon, and a batch of any planned size is cheap.
fn diverging_batch(horizon: f64, scenarios: usize, mc_runs: Option<usize>) -> Value {
    let scen: Vec<Value> = (0..scenarios).map(|i| json!({"seed": i, "switch_period": 1000.0})).collect();
    let mut v = json!({
        "plant": {"A": [[1, 0], [0, -1]], "Ad": [[0, 0], [0, 0]], "B": [[0], [1]], "C": [[0, 1]], "delay": {"max": 1.0}},
        "simulation": {"horizon": horizon, "step": 0.5, "controller": "none", "history": {"x0": [1, 0]},
                       "divergence_bound": 1.5, "scenarios": scen}
    });
    if let Some(r) = mc_runs {
        v["simulation"]["monte_carlo"] = json!({"runs": r});
    }
    v
}

fn assert_all_diverged_after_one_step(result: &Value, runs: usize) {
    assert_eq!(result["summary"]["runs"], runs);
    assert_eq!(result["summary"]["diverged"], runs);
    let list = result["runs"].as_array().unwrap();
    assert_eq!(list.len(), runs);
    for r in list {
        assert_eq!(r["diverged_at"], 0.5);
        assert_eq!(r["final_state"]["x"][0], 1.6484375);
    }
}

#[tokio::test]
async fn synchronous_batch_limits_at_the_boundary() {
    let s = studio();
    // Defaults: at most 32 runs and 20 000 000 steps (runs × ⌈T/h⌉) per POST /api/simulate.
    // 1 run × ⌈10 000 000/0.5⌉ = 20 000 000 steps: at the limit, accepted.
    let r = post(&s.app, "/api/simulate", &diverging_batch(1.0e7, 1, None)).await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    assert_all_diverged_after_one_step(&r.json(), 1);
    // 1 run × ⌈10 000 000.5/0.5⌉ = 20 000 001 steps: one over.
    let p =
        post(&s.app, "/api/simulate", &diverging_batch(1.0e7 + 0.5, 1, None)).await.problem(422, Some("simulation"));
    let d = p["detail"].as_str().unwrap();
    assert!(d.contains("20000001") && d.contains("/api/jobs"), "{p}");
    // 32 runs × ⌈312 500/0.5⌉ = 32 × 625 000 = 20 000 000: both limits reached, accepted.
    let r = post(&s.app, "/api/simulate", &diverging_batch(312_500.0, 1, Some(32))).await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    assert_all_diverged_after_one_step(&r.json(), 32);
    // 32 runs × 625 001 = 20 000 032 steps: over, though each run alone is far below.
    let p =
        post(&s.app, "/api/simulate", &diverging_batch(312_500.5, 1, Some(32))).await.problem(422, Some("simulation"));
    assert!(p["detail"].as_str().unwrap().contains("20000032"), "{p}");
    // 3 scenarios × 11 Monte Carlo runs = 33 runs (of one step each): over the run limit.
    let p = post(&s.app, "/api/simulate", &diverging_batch(0.5, 3, Some(11))).await.problem(422, Some("simulation"));
    let d = p["detail"].as_str().unwrap();
    assert!(d.contains("33 runs") && d.contains("/api/jobs"), "{p}");
}

async fn wait_for_job(app: &Router, id: &str) -> Value {
    for _ in 0..2400 {
        let st = get(app, &format!("/api/jobs/{id}")).await.json();
        if st["state"] == "succeeded" || st["state"] == "failed" {
            return st;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    panic!("job {id} did not finish");
}

#[tokio::test]
async fn job_batch_limits_at_the_boundary() {
    let s = studio();
    // Defaults: at most 10 000 runs and 1 000 000 000 steps per job.
    // 10 runs × ⌈50 000 000/0.5⌉ = 10 × 100 000 000 = 10⁹ steps: at the limit, accepted.
    let created = post(&s.app, "/api/jobs", &diverging_batch(5.0e7, 1, Some(10))).await;
    assert_eq!(created.status, 202, "{}", String::from_utf8_lossy(&created.body));
    let steps_job = created.json()["id"].as_str().unwrap().to_owned();
    // 10 × 100 000 001 = 1 000 000 010 steps: over.
    let p =
        post(&s.app, "/api/jobs", &diverging_batch(5.0e7 + 0.5, 1, Some(10))).await.problem(422, Some("simulation"));
    assert!(p["detail"].as_str().unwrap().contains("1000000010"), "{p}");
    // 1 scenario × 10 000 runs of one step: at the run limit, accepted.
    let created = post(&s.app, "/api/jobs", &diverging_batch(0.5, 1, Some(10_000))).await;
    assert_eq!(created.status, 202, "{}", String::from_utf8_lossy(&created.body));
    assert_eq!(created.json()["total_runs"], 10_000);
    let runs_job = created.json()["id"].as_str().unwrap().to_owned();
    // 73 scenarios × 137 runs = 10 001 runs: over.
    let p = post(&s.app, "/api/jobs", &diverging_batch(0.5, 73, Some(137))).await.problem(422, Some("simulation"));
    assert!(p["detail"].as_str().unwrap().contains("10001 runs"), "{p}");
    // The accepted jobs really run to the end.
    let st = wait_for_job(&s.app, &steps_job).await;
    assert_eq!(st["state"], "succeeded", "{}", st["error"]);
    assert_all_diverged_after_one_step(&st["result"], 10);
    let st = wait_for_job(&s.app, &runs_job).await;
    assert_eq!(st["state"], "succeeded", "{}", st["error"]);
    assert_eq!(st["result"]["summary"]["runs"], 10_000);
    assert_eq!(st["result"]["summary"]["diverged"], 10_000);
}

// ------------------------------------------------------------------------------------------
// Request body receive time

#[tokio::test]
async fn a_stalled_request_body_is_cut_off_after_the_receive_time_limit() {
    use futures_util::StreamExt;
    let limit = Duration::from_millis(300);
    let s = studio_with(Limits { body_timeout: limit, ..Limits::default() });
    // Half a document, then nothing more (the client never finishes sending).
    let chunks =
        futures_util::stream::once(async { Ok::<_, std::io::Error>(axum::body::Bytes::from_static(b"{\"plant\": ")) })
            .chain(futures_util::stream::pending());
    let req = Request::post("/api/check")
        .header(header::CONTENT_TYPE, "application/json")
        .body(Body::from_stream(chunks))
        .unwrap();
    let t0 = std::time::Instant::now();
    let r =
        tokio::time::timeout(Duration::from_secs(30), send(&s.app, req)).await.expect("the server gave up on the body");
    let waited = t0.elapsed();
    println!("stalled body: {} after {waited:?}", r.status);
    assert!(r.status.is_client_error(), "{} {}", r.status, String::from_utf8_lossy(&r.body));
    r.problem(r.status.as_u16(), None);
    // Not before the limit, and not much after it (the request time limit is 120 s).
    assert!(waited >= limit, "gave up after {waited:?}, before the {limit:?} limit");
    assert!(waited < Duration::from_secs(10), "took {waited:?}");
}

// ------------------------------------------------------------------------------------------
// Recording atomicity

/// Watch `dir` from another thread until `stop`: every `{32 hex}.rrd` seen is read whole and
/// its (name, bytes) kept; every other name seen is kept too.
fn watch_dir(
    dir: std::path::PathBuf,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
) -> std::thread::JoinHandle<(Vec<(String, Vec<u8>)>, std::collections::BTreeSet<String>)> {
    std::thread::spawn(move || {
        let (mut finals, mut others) = (Vec::new(), std::collections::BTreeSet::new());
        while !stop.load(std::sync::atomic::Ordering::SeqCst) {
            for entry in std::fs::read_dir(&dir).unwrap().flatten() {
                let name = entry.file_name().to_string_lossy().into_owned();
                let is_final = name.strip_suffix(".rrd").is_some_and(|stem| {
                    stem.len() == 32 && stem.bytes().all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
                });
                if is_final {
                    if let Ok(bytes) = std::fs::read(entry.path()) {
                        finals.push((name, bytes));
                    }
                } else {
                    others.insert(name);
                }
            }
            std::thread::sleep(Duration::from_micros(200));
        }
        (finals, others)
    })
}

#[test]
fn a_recording_is_never_visible_half_written() {
    use ftsmc_studio::api::recordings::{RecordingStore, RetentionLimits, StoreError};
    use std::io::Write;
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering};
    let dir = tempfile::tempdir().unwrap();
    let rec_dir = dir.path().join("recordings");
    let store = RecordingStore::open(&rec_dir, RetentionLimits::default()).unwrap();
    let payload: Vec<u8> = (0..64 * 1024).map(|i| (i % 251) as u8).collect();

    // A slow writer (16 chunks, 5 ms apart) while another thread watches the directory.
    let stop = Arc::new(AtomicBool::new(false));
    let watcher = watch_dir(rec_dir.clone(), stop.clone());
    let id = store
        .store(|tmp: &std::path::Path| -> std::io::Result<()> {
            assert_eq!(tmp.parent(), Some(rec_dir.as_path()), "the temporary file is in the recording directory");
            let mut f = std::fs::File::create(tmp)?;
            for chunk in payload.chunks(4096) {
                f.write_all(chunk)?;
                f.flush()?;
                std::thread::sleep(Duration::from_millis(5));
            }
            f.sync_all()
        })
        .unwrap();
    std::thread::sleep(Duration::from_millis(20));
    stop.store(true, Ordering::SeqCst);
    let (finals, others) = watcher.join().unwrap();
    let name = format!("{id}.rrd");
    assert!(!finals.is_empty(), "the watcher never saw the finished recording");
    for (seen, bytes) in &finals {
        assert_eq!(seen, &name);
        assert!(bytes == &payload, "{seen} was visible with {} of {} bytes", bytes.len(), payload.len());
    }
    // The watcher did see the write in progress, under another name that is not an id.
    assert!(!others.is_empty(), "the temporary file was never seen");
    for o in &others {
        assert!(store.find(o).is_none() && store.find(o.trim_end_matches(".rrd")).is_none(), "{o}");
    }
    let left: Vec<String> =
        std::fs::read_dir(&rec_dir).unwrap().flatten().map(|e| e.file_name().to_string_lossy().into_owned()).collect();
    assert_eq!(left, vec![name]);
    assert_eq!(std::fs::read(store.find(&id.to_string()).unwrap()).unwrap(), payload);

    // A write that fails half-way leaves nothing behind.
    let failed = store.store(|tmp: &std::path::Path| -> std::io::Result<()> {
        let mut f = std::fs::File::create(tmp)?;
        f.write_all(&payload[..1000])?;
        Err(std::io::Error::other("disk full"))
    });
    assert!(matches!(failed, Err(StoreError::Write(_))));
    let left: Vec<String> =
        std::fs::read_dir(&rec_dir).unwrap().flatten().map(|e| e.file_name().to_string_lossy().into_owned()).collect();
    assert_eq!(left, vec![format!("{id}.rrd")]);
    assert_eq!(store.list().unwrap().len(), 1);
}

#[tokio::test]
async fn recordings_written_by_simulate_appear_only_complete() {
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering};
    let s = studio();
    let rec_dir = s._dir.path().join("recordings");
    let stop = Arc::new(AtomicBool::new(false));
    let watcher = watch_dir(rec_dir.clone(), stop.clone());
    let mut ids = Vec::new();
    for _ in 0..3 {
        let v = post(&s.app, "/api/simulate", &sim_request()).await.json();
        ids.push(v["recording_id"].as_str().unwrap().to_owned());
    }
    stop.store(true, Ordering::SeqCst);
    let (finals, _) = tokio::task::spawn_blocking(move || watcher.join().unwrap()).await.unwrap();
    let mut names: Vec<String> =
        std::fs::read_dir(&rec_dir).unwrap().flatten().map(|e| e.file_name().to_string_lossy().into_owned()).collect();
    names.sort();
    let mut want: Vec<String> = ids.iter().map(|id| format!("{id}.rrd")).collect();
    want.sort();
    assert_eq!(names, want, "only the three finished recordings are left");
    for (seen, bytes) in &finals {
        let full = std::fs::read(rec_dir.join(seen)).unwrap();
        assert!(bytes == &full, "{seen} was visible with {} of {} bytes", bytes.len(), full.len());
    }
}

// ------------------------------------------------------------------------------------------
// A real socket

async fn http(addr: std::net::SocketAddr, request: String) -> (u16, String, String) {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut stream = tokio::net::TcpStream::connect(addr).await.unwrap();
    stream.write_all(request.as_bytes()).await.unwrap();
    let mut buf = Vec::new();
    tokio::time::timeout(Duration::from_secs(60), stream.read_to_end(&mut buf)).await.unwrap().unwrap();
    let text = String::from_utf8_lossy(&buf).into_owned();
    let (head, body) = text.split_once("\r\n\r\n").unwrap();
    let status = head.split_whitespace().nth(1).unwrap().parse().unwrap();
    (status, head.to_owned(), body.to_owned())
}

#[tokio::test]
async fn over_a_real_socket() {
    let dir = tempfile::tempdir().unwrap();
    let state = AppState::new(dir.path(), concat!(env!("CARGO_MANIFEST_DIR"), "/web"), Limits::default()).unwrap();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(api::serve_on(listener, state, async {
        let _ = stopped.await;
    }));

    let (status, _, body) =
        http(addr, format!("GET /api/health HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n")).await;
    assert_eq!(status, 200);
    assert!(body.contains("\"status\":\"ok\""), "{body}");

    let payload = json!({"plant": sim_request()["plant"]}).to_string();
    let (status, head, body) = http(
        addr,
        format!(
            "POST /api/check HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{payload}",
            payload.len()
        ),
    )
    .await;
    assert_eq!(status, 200, "{head}\n{body}");
    assert!(body.contains("\"all_hold\":true"), "{body}");

    let (status, head, _) = http(addr, format!("POST /api/check HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\nContent-Length: 5\r\nConnection: close\r\n\r\n{{oops")).await;
    assert_eq!(status, 400);
    assert!(head.to_ascii_lowercase().contains("content-type: application/problem+json"), "{head}");

    let (status, _, body) = http(addr, format!("GET / HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n")).await;
    assert_eq!(status, 200);
    assert!(body.contains("ftsmc-studio"));

    stop.send(()).unwrap();
    tokio::time::timeout(Duration::from_secs(10), server).await.unwrap().unwrap().unwrap();
}

#[tokio::test]
async fn lmi_sliding_criteria_on_raw_data() {
    let s = studio();
    // Scalar (38): z' = (−1 + dσe) z + b z(t − d), |σ| ≤ 1. The LMI
    // [−2h + q + φe², hb, hd; hb, −q, 0; hd, 0, −φ] ≺ 0 reduces (Schur, then the best
    // q = h|b| and φ = h|d|/|e|) to −2h + 2h|b| + 2h|d||e| < 0: feasible iff |b| + |de| < 1.
    for (d, holds) in [(0.4, true), (0.6, false)] {
        let req = json!({"criterion": "sliding_lk", "A": -1.0, "Ad": 0.5, "D": d, "E": 1.0});
        let r = post(&s.app, "/api/lmi", &req).await;
        assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
        let v = r.json();
        assert_eq!(v["feasible"], holds, "d = {d}: {v}");
        assert_eq!(v["decided"], true, "{v}");
    }
    // Scalar (37) without uncertainty: −2a + 1/φ2d + μ1φ2d b² < 0, best at φ2d = 1/(|b|√μ1):
    // feasible iff |b|√μ1 < a. a = 1, μ1 = 1.1: b = 0.9 → 0.944 (holds), b = 0.97 → 1.017.
    for (b, holds) in [(0.9, true), (0.97, false)] {
        let req = json!({"criterion": "sliding_37", "A": "[-1]", "Ad": b, "mu1": 1.1, "mu2": 1.1});
        let v = post(&s.app, "/api/lmi", &req).await.json();
        assert_eq!(v["feasible"], holds, "b = {b}: {v}");
    }
    // Input errors name their member.
    let half = json!({"criterion": "sliding_lk", "A": -1.0, "Ad": 0.5, "D": 0.4});
    post(&s.app, "/api/lmi", &half).await.problem(422, Some("E"));
    let rows = json!({"criterion": "sliding_lk", "A": "[-1 0; 0 -1]", "Ad": "[0 0; 0 0]", "D": "[1]", "E": "[1 0]"});
    post(&s.app, "/api/lmi", &rows).await.problem(422, Some("D"));
    let mu = json!({"criterion": "sliding_37", "A": -1.0, "Ad": 0.5, "mu1": 1.0});
    post(&s.app, "/api/lmi", &mu).await.problem(422, Some("mu1"));
    let tol = json!({"criterion": "sliding_lk", "A": -1.0, "Ad": 0.5, "settings": {"margin_tol": 0}});
    post(&s.app, "/api/lmi", &tol).await.problem(422, Some("settings.margin_tol"));
}

#[tokio::test]
async fn delay_chart_of_the_classic_plant_and_its_errors() {
    let s = studio();
    let req = json!({"A": "[-2 0; 0 -0.9]", "Ad": "[-1 0; -1 -1]", "grid": 20});
    let r = post(&s.app, "/api/delay", &req).await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    let v = r.json();
    assert_eq!(v["tau_d"], 0.0);
    assert_eq!(v["exact"]["applies"], true, "{}", v["exact"]);
    // (s + 0.9 + e^{−sh}) crosses at h* = (π − arccos 0.9)/√0.19.
    let h_star = (std::f64::consts::PI - 0.9f64.acos()) / 0.19f64.sqrt();
    let hi = v["exact"]["stable_intervals"][0][1].as_f64().unwrap();
    assert!((hi - h_star).abs() < 1e-6 * h_star, "{hi}");
    let names: Vec<&str> =
        v["certified"].as_array().unwrap().iter().map(|c| c["criterion"].as_str().unwrap()).collect();
    assert_eq!(
        names,
        [
            "jensen_constant_delay",
            "wirtinger_constant_delay",
            "jensen_rcc_time_varying_delay",
            "wirtinger_rcc_time_varying_delay"
        ]
    );
    for c in v["certified"].as_array().unwrap() {
        let h = c["h_max"].as_f64().unwrap();
        assert!(h > 0.0 && h < h_star, "{c}");
        // A criterion that certifies [0, h] reports [0, h]; one that certifies single delays
        // starts at the smallest delay it tested (tol_secs = 1e-3 by default).
        let lo = if c["claim"] == "up_to" { 0.0 } else { 1e-3 };
        assert_eq!(c["intervals"][0][0], lo, "{c}");
    }
    // "unknown" rate: no exact map, the two time-varying criteria.
    let unknown = post(
        &s.app,
        "/api/delay",
        &json!({"A": "[-2 0; 0 -0.9]", "Ad": "[-1 0; -1 -1]", "tau_d": "unknown", "grid": 8}),
    )
    .await
    .json();
    assert_eq!(unknown["tau_d"], "unknown");
    assert_eq!(unknown["exact"]["applies"], false);
    assert_eq!(unknown["certified"].as_array().unwrap().len(), 2);
    for (body, field) in [
        (json!({"A": "[-1]", "Ad": "[0.5]", "tau_d": 1.0}), "tau_d"),
        (json!({"A": "[-1]", "Ad": "[0.5]", "tau_d": "sometimes"}), "tau_d"),
        (json!({"A": "[-1 0]", "Ad": "[0.5]"}), "A"),
        (json!({"A": "[-1]", "Ad": "[0.5 0]"}), "Ad"),
        (json!({"A": "[-1]", "Ad": "[0.5]", "d_cap": 0}), "d_cap"),
        (json!({"A": "[-1]", "Ad": "[0.5]", "tol_secs": 20}), "tol_secs"),
        (json!({"A": "[-1]", "Ad": "[0.5]", "grid": 1}), "grid"),
    ] {
        post(&s.app, "/api/delay", &body).await.problem(422, Some(field));
    }
}

#[tokio::test]
async fn max_delay_never_reads_an_interval_away_from_zero_as_starting_at_zero() {
    // Gu, Kharitonov & Chen (2003, p. 193): x' = [0 1; −2 0.1] x + [0 0; 1 0] x(t − h) has
    // characteristic function s² − 0.1s + 2 − e^{−sh}; at h = 0 the roots of s² − 0.1s + 1 lie
    // in Re s > 0, and the plant is stable only for h in (0.10017, 1.71785).
    let s = studio();
    let req = json!({"criterion": "max_delay_wirtinger", "A": "[0 1; -2 0.1]", "Ad": "[0 0; 1 0]", "d_cap": 3});
    let v = post(&s.app, "/api/lmi", &req).await.json();
    assert_eq!(v["h_max"], 0.0, "{v}");
    assert_eq!(v["certified"], false, "no delay in [0, h] is certified: {v}");
    let ivs = v["certified_intervals"].as_array().expect("intervals");
    assert!(!ivs.is_empty(), "Wirtinger certifies a window of the stable interval: {v}");
    for iv in ivs {
        let (lo, hi) = (iv[0].as_f64().unwrap(), iv[1].as_f64().unwrap());
        assert!(lo > 0.10017 && hi < 1.71785 && lo < hi, "{iv}");
    }
}

#[tokio::test]
async fn an_lmi_stopped_by_a_limit_is_undecided_on_every_path() {
    let s = studio();
    // x' = x + 0.5 x(t − d): unstable at every delay, so no returned point can certify it;
    // one interior-point iteration decides nothing.
    let lmi = json!({"criterion": "delay_independent", "A": 1.0, "Ad": 0.5, "settings": {"max_iter": 1}});
    let v = post(&s.app, "/api/lmi", &lmi).await.json();
    assert_eq!(v["status"], "max_iterations", "{v}");
    assert_eq!(v["feasible"], Value::Null, "{v}");
    assert_eq!(v["decided"], false, "{v}");
    // The design: the matched example is valid with the default limit; with one iteration per
    // solve its LMI conditions are undecided, never "infeasible". (clarabel's first iterate is
    // not feasible; the interior-point method's iterates are, and after one iteration its
    // points already pass the independent check here — certified, as the code below allows.)
    let mut req = design_request();
    req["options"] = json!({"lmi_max_iter": 1, "delay_chart": false, "delay_dependent": false, "lmi_solver": "ipm"});
    let r = post(&s.app, "/api/design", &req).await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    for f in r.json()["reasons"].as_array().unwrap() {
        assert_eq!(f["undecided"], true, "one iteration never decides infeasible: {f}");
    }
    req["options"]["lmi_solver"] = json!("clarabel");
    let r = post(&s.app, "/api/design", &req).await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    let d = r.json();
    assert_eq!(d["valid"], false, "{}", d["reasons"]);
    assert_eq!(d["verdict"], "undecided", "{}", d["reasons"]);
    let reasons = d["reasons"].as_array().unwrap();
    assert!(!reasons.is_empty());
    for f in reasons {
        assert_eq!(f["undecided"], true, "{f}");
        assert!(f["detail"].as_str().unwrap().contains("undecided"), "{f}");
    }
    // Only LMI conditions can be undecided (a single iteration may already certify one, e.g.
    // (17), whose iterate then passes the independent check).
    for f in reasons {
        let id = f["id"].as_str().unwrap();
        assert!(["observer.lmi17", "sliding.lmi37", "sliding.lk_delay_independent"].contains(&id), "{f}");
    }
    req["options"] = json!({"lmi_max_iter": 0});
    post(&s.app, "/api/design", &req).await.problem(422, Some("options.lmi_max_iter"));
}

// ------------------------------------------------------------------------------------------
// Response cache

/// `v` without the measured times (`*_ms`) and the `cached` mark: what a cache hit must
/// reproduce exactly.
fn without_times(v: &Value) -> Value {
    match v {
        Value::Object(m) => Value::Object(
            m.iter()
                .filter(|(k, _)| !k.ends_with("_ms") && k.as_str() != "cached")
                .map(|(k, x)| (k.clone(), without_times(x)))
                .collect(),
        ),
        Value::Array(a) => Value::Array(a.iter().map(without_times).collect()),
        x => x.clone(),
    }
}

/// A repeated request — here with its members in another order — is served from the cache
/// (`cached: true`) and equals both the first answer and the answer of a studio without a
/// cache, apart from the measured times.
#[tokio::test]
async fn a_cached_response_equals_the_uncached_one() {
    let on = studio();
    let off = studio_with(Limits {
        cache: api::cache::CacheLimits { entries: 0, ..Default::default() },
        ..Limits::default()
    });
    let design = design_request();
    let reordered: Value = {
        // The same object with its top-level members reversed.
        let m = design.as_object().unwrap();
        let mut pairs: Vec<_> = m.iter().map(|(k, v)| format!("{}:{}", Value::String(k.clone()), v)).collect();
        pairs.reverse();
        serde_json::from_str(&format!("{{{}}}", pairs.join(","))).unwrap()
    };
    let lmi = json!({"criterion": "observer_17", "J": [[-1.0, 2.0], [0.0, -3.0]], "Jd": [[0.2, 0.0], [0.1, 0.3]]});
    let delay = json!({"A": [[-2.0, 0.0], [0.0, -0.9]], "Ad": [[-1.0, 0.0], [-1.0, -1.0]], "grid": 8});
    for (uri, first, again) in
        [("/api/design", &design, &reordered), ("/api/lmi", &lmi, &lmi), ("/api/delay", &delay, &delay)]
    {
        let a = post(&on.app, uri, first).await;
        assert_eq!(a.status, 200, "{uri}: {}", String::from_utf8_lossy(&a.body));
        let b = post(&on.app, uri, again).await;
        let c = post(&off.app, uri, first).await;
        let (a, b, c) = (a.json(), b.json(), c.json());
        assert_eq!(a["cached"], false, "{uri}");
        assert_eq!(b["cached"], true, "{uri}");
        assert_eq!(c["cached"], false, "{uri}");
        assert_eq!(without_times(&a), without_times(&b), "{uri}: hit differs from the first answer");
        assert_eq!(without_times(&a), without_times(&c), "{uri}: differs from an uncached studio");
        // A hit carries the first computation's times verbatim.
        assert_eq!(a, {
            let mut b = b.clone();
            b["cached"] = json!(false);
            b
        });
    }
    let h = get(&on.app, "/api/health").await.json();
    assert_eq!(h["cache"]["hits"], 3);
    assert_eq!(h["cache"]["entries"], 3);
    assert_eq!(get(&off.app, "/api/health").await.json()["cache"]["entries"], 0);
}

/// Invalid requests are not cached: the second identical invalid request is rejected again.
#[tokio::test]
async fn errors_are_not_cached() {
    let s = studio();
    let bad = json!({"criterion": "observer_17", "J": [[-1.0, 2.0]], "Jd": [[0.2]]});
    post(&s.app, "/api/lmi", &bad).await.problem(422, None);
    post(&s.app, "/api/lmi", &bad).await.problem(422, None);
    assert_eq!(get(&s.app, "/api/health").await.json()["cache"]["entries"], 0);
}

/// `POST /api/surfaces`: the Pareto set for the design request, each candidate a full design
/// (its fields as the OpenAPI document lists them), the default choice among them; a bad
/// plant is a 422 like `/api/design`'s.
#[tokio::test]
async fn surfaces_endpoint() {
    let s = studio();
    let r = post(&s.app, "/api/surfaces", &design_request()).await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    let v = r.json();
    let c = v["candidates"].as_array().expect("candidates");
    assert!(c.len() >= 3);
    for x in c {
        for f in [
            "F",
            "S",
            "eig_J",
            "observer_rate",
            "min_damping",
            "f_norm",
            "gain_max",
            "gains",
            "certified_delay",
            "valid",
            "reasons",
            "on_box",
        ] {
            assert!(x.get(f).is_some(), "candidate without {f}: {x}");
        }
        assert!(x["eig_J"][0]["re"].is_number() && x["eig_J"][0]["im"].is_number());
    }
    let chosen = v["chosen"].as_u64().expect("chosen") as usize;
    assert!(chosen < c.len() && c[chosen]["valid"] == true);
    assert_eq!(v["cached"], false);
    let mut bad = design_request();
    bad["plant"]["B"] = json!([[0.0], [0.0], [0.0]]);
    post(&s.app, "/api/surfaces", &bad).await.problem(422, Some("plant.B"));
}

/// The Rerun web viewer at `/viewer/`: its page, script and wasm with their types (the wasm is
/// the crate's own file: it starts with the wasm magic `\0asm`); nothing else under
/// `/viewer/`, and no way out of it to the file system; `/viewer` goes to `/viewer/` with the
/// query kept; a recording is also reachable as `/api/recordings/{id}.rrd` (the viewer opens
/// only `.rrd` URLs).
#[tokio::test]
async fn the_viewer_is_served_and_nothing_else_under_it() {
    let s = studio();
    let page = get(&s.app, "/viewer/").await;
    assert_eq!(page.status, 200);
    assert!(page.content_type().starts_with("text/html"));
    assert!(String::from_utf8_lossy(&page.body).contains("re_viewer.js"));
    let csp = page.headers.get(header::CONTENT_SECURITY_POLICY).unwrap().to_str().unwrap();
    assert!(csp.contains("'wasm-unsafe-eval'") && !csp.contains("'unsafe-eval'"), "{csp}");
    let js = get(&s.app, "/viewer/re_viewer.js").await;
    assert_eq!((js.status.as_u16(), js.content_type()), (200, "text/javascript; charset=utf-8"));
    let wasm = get(&s.app, "/viewer/re_viewer_bg.wasm").await;
    assert_eq!((wasm.status.as_u16(), wasm.content_type()), (200, "application/wasm"));
    assert!(wasm.body.starts_with(b"\0asm"), "the wasm magic");
    for bad in [
        "/viewer/index.htm",
        "/viewer/sw.js",
        "/viewer/..%2fCargo.toml",
        "/viewer/%2e%2e%2f%2e%2e%2fetc%2fpasswd",
        "/viewer/..%5cCargo.toml",
        "/viewer/re_viewer.js%00.wasm",
    ] {
        assert_eq!(get(&s.app, bad).await.status, 404, "{bad}");
    }
    let r = get(&s.app, "/viewer?url=x.rrd").await;
    assert_eq!(r.status, 308);
    assert_eq!(r.headers.get(header::LOCATION).unwrap(), "/viewer/?url=x.rrd");

    let sim = post(&s.app, "/api/simulate", &sim_request()).await;
    assert_eq!(sim.status, 200);
    let rec = sim.json()["recording"].as_str().unwrap().to_owned();
    let plain = get(&s.app, &rec).await;
    let rrd = get(&s.app, &format!("{rec}.rrd")).await;
    assert_eq!(rrd.status, 200);
    assert_eq!(rrd.body, plain.body);
    assert_eq!(get(&s.app, &format!("{rec}.rrdx")).await.status, 404);
}

// ---------------------------------------------------------------------------------------
// Exports (POST /api/export/cvxpy, /api/export/yalmip)

/// The JSON value at a path such as `sliding.delay_chart.certified[1].result`.
fn at_path<'a>(doc: &'a Value, path: &str) -> &'a Value {
    let mut v = doc;
    for part in path.split('.') {
        match part.split_once('[') {
            Some((name, idx)) => v = &v[name][idx.trim_end_matches(']').parse::<usize>().unwrap()],
            None => v = &v[part],
        }
    }
    v
}

fn json_matrix(v: &Value) -> nalgebra::DMatrix<f64> {
    let rows: Vec<Vec<f64>> = serde_json::from_value(v.clone()).unwrap();
    let (r, c) = (rows.len(), rows.first().map_or(0, |x| x.len()));
    nalgebra::DMatrix::from_fn(r, c, |i, j| rows[i][j])
}

/// The exported data of a CVXPY script: one JSON document per criterion.
fn exported_problems(script: &str) -> Vec<Value> {
    script
        .split("json.loads(r\"\"\"")
        .skip(1)
        .map(|chunk| serde_json::from_str(chunk.split("\"\"\")").next().unwrap()).unwrap())
        .collect()
}

/// Every LMI of the exported data, assembled here from its terms (lower blocks mirrored,
/// diagonal blocks symmetrised — the convention the script follows) at the variables the
/// design reported, has the largest eigenvalue the studio's own certificate check reported
/// for it: the export carries exactly the certified problem.
#[tokio::test]
async fn the_cvxpy_export_carries_every_certified_lmi_of_the_design() {
    let s = studio();
    let req = design_request();
    let design = post(&s.app, "/api/design", &req).await.json();
    let r = post(&s.app, "/api/export/cvxpy", &req).await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    assert_eq!(r.content_type(), "text/x-python; charset=utf-8");
    let disposition = r.headers[header::CONTENT_DISPOSITION].to_str().unwrap();
    assert!(disposition.starts_with("attachment; filename=\"") && disposition.ends_with("_lmis.py\""), "{disposition}");
    let script = String::from_utf8(r.body.clone()).unwrap();
    assert!(script.starts_with("#!/usr/bin/env python3\n"));
    assert!(script.contains("print(json.dumps(out))"), "the last line is the JSON verdicts");
    let problems = exported_problems(&script);
    let keys: Vec<&str> = problems.iter().map(|p| p["key"].as_str().unwrap()).collect();
    // The three LMIs of the method under their criterion names, the delay criteria of each
    // motion qualified by their section (the matched example has both delay charts).
    for k in ["observer_lmi_17_corrected", "sliding_paper_37_corrected", "sliding_lk_delay_independent"] {
        assert!(keys.contains(&k), "{k} missing from {keys:?}");
    }
    let charted = design["observer"]["delay_chart"]["certified"].as_array().unwrap().len()
        + design["sliding"]["delay_chart"]["certified"].as_array().unwrap().len();
    assert_eq!(problems.len(), 3 + charted + 1, "{keys:?}");
    assert!(keys.contains(&"observer.delay_chart.wirtinger_constant_delay"), "{keys:?}");
    assert!(keys.contains(&"sliding.delay_dependent.jensen_constant_delay"), "{keys:?}");
    for p in &problems {
        let result = at_path(&design, p["path"].as_str().unwrap());
        assert_eq!(p["criterion"], result["criterion"]);
        assert_eq!(p["studio"]["feasible"], result["feasible"], "{}", p["key"]);
        assert_eq!(p["studio"]["margin"], result["margin"], "{}", p["key"]);
        let var = |kind: &str, k: usize| -> Value {
            let name = p[kind][k]["name"].as_str().unwrap();
            result["variables"][name].clone()
        };
        for lmi in p["lmis"].as_array().unwrap() {
            let sizes: Vec<usize> = serde_json::from_value(lmi["sizes"].clone()).unwrap();
            let off: Vec<usize> = sizes.iter().scan(0, |a, s| Some(std::mem::replace(a, *a + s))).collect();
            let n: usize = sizes.iter().sum();
            let mut m = nalgebra::DMatrix::<f64>::zeros(n, n);
            for t in lmi["terms"].as_array().unwrap() {
                let (i, j) = (t["i"].as_u64().unwrap() as usize, t["j"].as_u64().unwrap() as usize);
                let k = t["var"].as_u64().unwrap_or(0) as usize;
                let v = match t["kind"].as_str().unwrap() {
                    "var" => {
                        let x = json_matrix(&var("mat_vars", k));
                        let x = if t["transposed"] == true { x.transpose() } else { x };
                        json_matrix(&t["L"]) * x * json_matrix(&t["R"])
                    }
                    "scalar" => json_matrix(&t["C"]) * var("scalar_vars", k).as_f64().unwrap(),
                    _ => json_matrix(&t["C"]),
                };
                if i == j {
                    let sym = (&v + v.transpose()) * 0.5;
                    let mut view = m.view_mut((off[i], off[i]), (sizes[i], sizes[i]));
                    view += &sym;
                } else {
                    let mut view = m.view_mut((off[i], off[j]), (sizes[i], sizes[j]));
                    view += &v;
                    let mut view_t = m.view_mut((off[j], off[i]), (sizes[j], sizes[i]));
                    view_t += v.transpose();
                }
            }
            let max_eig = m.symmetric_eigen().eigenvalues.max();
            let check = result["checks"]
                .as_array()
                .unwrap()
                .iter()
                .find(|c| c["name"] == lmi["name"] && c["kind"] == "lmi_negative_definite")
                .unwrap_or_else(|| panic!("{}: no check for {}", p["key"], lmi["name"]));
            let reported = check["max_eig"].as_f64().unwrap();
            assert!(
                (max_eig - reported).abs() <= 1e-9 * (1.0 + reported.abs()) + 1e3 * check["rounding"].as_f64().unwrap(),
                "{} / {}: {max_eig} vs {reported}",
                p["key"],
                lmi["name"]
            );
        }
        // Every scale factor of the equilibration is a positive number.
        for kind in ["mat_vars", "scalar_vars"] {
            for v in p[kind].as_array().unwrap() {
                assert!(v["scale"].as_f64().unwrap() > 0.0, "{}", p["key"]);
            }
        }
    }
}

#[tokio::test]
async fn the_yalmip_export_is_a_matlab_script_with_the_same_criteria() {
    let s = studio();
    let mut req = design_request();
    req["name"] = json!("matched example");
    let cvxpy = String::from_utf8(post(&s.app, "/api/export/cvxpy", &req).await.body).unwrap();
    let r = post(&s.app, "/api/export/yalmip", &req).await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    assert_eq!(r.content_type(), "text/x-matlab; charset=utf-8");
    assert_eq!(
        r.headers[header::CONTENT_DISPOSITION].to_str().unwrap(),
        "attachment; filename=\"matched_example_lmis.m\""
    );
    let script = String::from_utf8(r.body.clone()).unwrap();
    let keys: Vec<String> = exported_problems(&cvxpy).iter().map(|p| p["key"].as_str().unwrap().to_owned()).collect();
    for (q, k) in keys.iter().enumerate() {
        assert!(script.contains(&format!("problems{{{}}}.key = '{k}';", q + 1)), "{k}");
    }
    assert!(script.contains("optimize(F, -t, ops)"));
    assert!(!script.lines().any(|l| l.trim_start().starts_with("function")), "no functions: MATLAB and Octave alike");
}

#[tokio::test]
async fn exports_refuse_bad_input_like_the_design() {
    let s = studio();
    let mut req = design_request();
    req["plant"]["B"] = json!([[1.0], [2.0]]);
    for route in ["/api/export/cvxpy", "/api/export/yalmip"] {
        post(&s.app, route, &req).await.problem(422, Some("plant.B"));
        post_raw(&s.app, route, Some("application/json"), "{").await.problem(400, None);
    }
}

/// A finished job's recording belongs to the job: synchronous simulations beyond the
/// recording directory's limits push out only their own, older recordings, never it.
#[tokio::test]
async fn a_jobs_recording_outlives_any_number_of_synchronous_simulations() {
    use ftsmc_studio::api::recordings::RetentionLimits;
    let s =
        studio_with(Limits { recordings: RetentionLimits { max_count: 2, max_bytes: 1 << 30 }, ..Limits::default() });
    let req = sim_request();
    let id = post(&s.app, "/api/jobs", &req).await.json()["id"].as_str().unwrap().to_owned();
    let mut job = Value::Null;
    for _ in 0..600 {
        job = get(&s.app, &format!("/api/jobs/{id}")).await.json();
        if job["state"] == "succeeded" || job["state"] == "failed" {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert_eq!(job["state"], "succeeded", "{job}");
    let job_rec = job["result"]["recording"].as_str().unwrap().to_owned();
    let mut sync = Vec::new();
    for _ in 0..4 {
        let r = post(&s.app, "/api/simulate", &req).await;
        assert_eq!(r.status, 200);
        sync.push(r.json()["recording"].as_str().unwrap().to_owned());
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert_eq!(get(&s.app, &job_rec).await.status, 200, "the job's recording is still served");
    // Of the four unowned ones only the newest two (max_count) are left.
    let kept: Vec<u16> = futures_status(&s.app, &sync).await;
    assert_eq!(kept, vec![404, 404, 200, 200]);
}

async fn futures_status(app: &Router, uris: &[String]) -> Vec<u16> {
    let mut out = Vec::new();
    for u in uris {
        out.push(get(app, u).await.status.as_u16());
    }
    out
}

/// What the OpenAPI document calls an integer is one (`200` and `200.0` alike, JSON Schema
/// 2020-12), and a query limit outside its documented range is refused, not clamped.
#[tokio::test]
async fn integers_and_ranges_are_what_the_openapi_document_says() {
    let s = studio();
    let lmi = |max_iter: Value| {
        // x' = −2x + 0.5 x(t − d) per state: stable for every delay (|0.5| < 2), so the
        // delay-independent LK condition holds.
        json!({"criterion": "delay_independent", "A": "[-2 0; 0 -2]", "Ad": "[0.5 0; 0 0.5]", "settings": {"max_iter": max_iter}})
    };
    let a = post(&s.app, "/api/lmi", &lmi(json!(200))).await.json();
    let b = post(&s.app, "/api/lmi", &lmi(json!(200.0))).await.json();
    assert_eq!(a["feasible"], true);
    assert_eq!((a["feasible"].clone(), a["margin"].clone()), (b["feasible"].clone(), b["margin"].clone()));
    // (An /api/lmi body is an internally tagged enum, whose members serde reads without their
    // path: the detail names the value, not `settings.max_iter`.)
    let p = post(&s.app, "/api/lmi", &lmi(json!(200.5))).await.problem(422, None);
    assert!(p["detail"].as_str().unwrap().contains("`200.5`, expected a non-negative integer"), "{p}");
    for limit in ["0", "501"] {
        get(&s.app, &format!("/api/history?limit={limit}")).await.problem(422, Some("limit"));
    }
    assert_eq!(get(&s.app, "/api/history?limit=500").await.status, 200);
}
