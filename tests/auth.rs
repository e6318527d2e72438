//! Serving beyond loopback (README "Sharing the studio"): the access rule follows the bind
//! address; tokens, roles and signed links; start-up refusals; security headers.
//!
//! - the binary on a wildcard bind (`0.0.0.0:0`), reached over 127.0.0.1, prints a generated
//!   token URL and refuses every route without it; with `--allow-anonymous` it serves
//!   everyone and `/api/health` warns; a token file readable by group or world stops it;
//! - through the Router: every route of the OpenAPI document gives 401 without a token and,
//!   for every write, 403 with the read token — decided before the body is read; the signed
//!   recording link opens that recording only.

mod common;

use std::process::{Command, Stdio};

use common::{http, serve};

use axum::Router;
use axum::body::Body;
use axum::http::{Request, StatusCode, header};
use ftsmc_studio::api::{self, AppState, Limits, auth::Access};
use http_body_util::BodyExt;
use serde_json::{Value, json};
use tower::ServiceExt;

const BIN: &str = common::BIN;
const FULL: &str = "auth-test-full-token-0123456789abcdef0123";
const READ: &str = "auth-test-read-token-0123456789abcdef0123";

// ---------------------------------------------------------------------------------------
// The binary over a real socket.

/// The routes of the OpenAPI document, with `{id}` filled in: `(method, path)`.
fn routes_of(doc: &Value) -> Vec<(String, String)> {
    let mut out = Vec::new();
    for (path, item) in doc["paths"].as_object().expect("paths") {
        for method in item.as_object().expect("path item").keys() {
            out.push((method.to_uppercase(), path.replace("{id}", "0123456789abcdef0123456789abcdef")));
        }
    }
    out
}

/// The rule follows the bind address, not the client's: bound to 0.0.0.0 and reached over
/// 127.0.0.1, every route refuses a request without the printed token.
#[test]
fn a_wildcard_bind_prints_a_token_url_and_refuses_requests_without_it() {
    let data = tempfile::tempdir().unwrap();
    let s = serve(&["--addr", "0.0.0.0:0"], data.path());
    let token_of = |label: &str| -> String {
        let line =
            s.lines.iter().find(|l| l.contains(label)).unwrap_or_else(|| panic!("no {label} line: {:?}", s.lines));
        let url = line.split_whitespace().last().expect("a URL");
        assert!(url.starts_with("http://") && url.contains(&format!(":{}/?token=", s.port)), "{url}");
        url.split("?token=").nth(1).expect("token").to_owned()
    };
    let (full, read) = (token_of("full access"), token_of("read only"));
    // 256 bits from the OS, as hex; two different tokens.
    assert!(full.len() == 64 && full.chars().all(|c| c.is_ascii_hexdigit()) && full != read);

    let (status, body) = http(s.port, "GET", "/api/openapi.json", Some(&read), None);
    assert_eq!(status, 200, "{body}");
    let doc: Value = serde_json::from_str(&body).expect("OpenAPI JSON");
    let routes = routes_of(&doc);
    assert!(routes.len() >= 13, "{routes:?}");
    for (method, path) in &routes {
        let (status, body) = http(s.port, method, path, None, Some("{}"));
        assert_eq!(status, 401, "{method} {path} without a token: {body}");
        let (status, _) = http(s.port, method, path, Some("not-the-token-0123456789abcdef0123456789"), Some("{}"));
        assert_eq!(status, 401, "{method} {path} with a wrong token");
    }
    // The page's shell is public (it asks for the token).
    assert_eq!(http(s.port, "GET", "/", None, None).0, 200);
    assert_eq!(http(s.port, "GET", "/api/health", Some(&full), None).0, 200);
    assert_eq!(http(s.port, "POST", "/api/check", Some(&read), Some("{}")).0, 403);
}

/// An open loopback studio answers only loopback names: a Host of another name (a page that
/// rebinds its own name to 127.0.0.1) gets 403 from the API, while `localhost` and the IPs pass.
#[test]
fn an_open_studio_refuses_a_rebound_host() {
    use std::io::{Read, Write};
    let data = tempfile::tempdir().unwrap();
    let s = serve(&["--addr", "127.0.0.1:0"], data.path());
    let with_host = |host: &str| -> u16 {
        let mut c = std::net::TcpStream::connect(("127.0.0.1", s.port)).unwrap();
        c.write_all(format!("GET /api/health HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n").as_bytes())
            .unwrap();
        let mut out = String::new();
        let _ = c.read_to_string(&mut out);
        out.split(' ').nth(1).and_then(|c| c.parse().ok()).unwrap_or(0)
    };
    assert_eq!(with_host("evil.example:80"), 403);
    assert_eq!(with_host(&format!("localhost:{}", s.port)), 200);
    assert_eq!(with_host(&format!("127.0.0.1:{}", s.port)), 200);
    assert_eq!(with_host(&format!("[::1]:{}", s.port)), 200);
}

#[test]
fn allow_anonymous_serves_everyone_and_warns() {
    let data = tempfile::tempdir().unwrap();
    let s = serve(&["--addr", "0.0.0.0:0", "--allow-anonymous"], data.path());
    assert!(!s.lines.iter().any(|l| l.contains("?token=")), "{:?}", s.lines);
    let (status, body) = http(s.port, "GET", "/api/health", None, None);
    assert_eq!(status, 200, "{body}");
    let health: Value = serde_json::from_str(&body).unwrap();
    assert_eq!(health["access"], "anonymous");
    let w = health["warnings"].as_array().expect("warnings");
    assert!(w.iter().any(|x| x.as_str().is_some_and(|t| t.contains("without a token"))), "{w:?}");
    let (status, _) = http(s.port, "POST", "/api/check", None, Some(&check_body()));
    assert_eq!(status, 200);
}

#[cfg(unix)]
#[test]
fn a_token_file_readable_by_others_stops_the_start() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("token");
    std::fs::write(&file, FULL).unwrap();
    std::fs::set_permissions(&file, std::fs::Permissions::from_mode(0o640)).unwrap();
    let out = Command::new(BIN)
        .args(["serve", "--addr", "127.0.0.1:0", "--token-file"])
        .arg(&file)
        .arg("--data-dir")
        .arg(dir.path())
        .stdin(Stdio::null())
        .output()
        .expect("runs");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("readable by its group or by others") && err.contains("chmod 600"), "{err}");
    // chmod 600: it starts, and on loopback the token file's token is then required.
    std::fs::set_permissions(&file, std::fs::Permissions::from_mode(0o600)).unwrap();
    let s = serve(&["--addr", "127.0.0.1:0", "--token-file", file.to_str().unwrap()], dir.path());
    assert_eq!(http(s.port, "GET", "/api/health", None, None).0, 401);
    assert_eq!(http(s.port, "GET", "/api/health", Some(FULL), None).0, 200);
    assert!(s.lines.iter().any(|l| l.contains("full access: the token in")), "{:?}", s.lines);
}

// ---------------------------------------------------------------------------------------
// Through the Router.

fn protected() -> (Router, tempfile::TempDir) {
    let dir = tempfile::tempdir().unwrap();
    let web = concat!(env!("CARGO_MANIFEST_DIR"), "/web");
    let state =
        AppState::with_access(dir.path(), web, Limits::default(), Access::with_tokens(FULL, READ).unwrap()).unwrap();
    (api::router(state), dir)
}

async fn call(
    app: &Router,
    method: &str,
    uri: &str,
    token: Option<&str>,
    body: &str,
) -> (StatusCode, axum::http::HeaderMap, Vec<u8>) {
    let mut b = Request::builder().method(method).uri(uri);
    if let Some(t) = token {
        b = b.header(header::AUTHORIZATION, format!("Bearer {t}"));
    }
    if method != "GET" {
        b = b.header(header::CONTENT_TYPE, "application/json");
    }
    let r = app.clone().oneshot(b.body(Body::from(body.to_owned())).unwrap()).await.unwrap();
    let (parts, body) = r.into_parts();
    (parts.status, parts.headers, body.collect().await.unwrap().to_bytes().to_vec())
}

fn check_body() -> String {
    let v: Value = serde_json::from_str(include_str!("../examples/matched.json")).unwrap();
    json!({"plant": v["plant"]}).to_string()
}

/// Every route of the OpenAPI document (so a new endpoint cannot be forgotten): 401 without a
/// token, as a problem document with `WWW-Authenticate: Bearer`; with the read token, 403 on
/// every method but GET. Both are decided before the body is read: the body here is not even
/// JSON, which would otherwise be a 400 (or a 415 without a JSON content type).
#[tokio::test]
async fn every_route_needs_a_token_and_every_write_the_full_one() {
    let (app, _dir) = protected();
    let (_, _, body) = call(&app, "GET", "/api/openapi.json", Some(READ), "").await;
    let doc: Value = serde_json::from_slice(&body).unwrap();
    let routes = routes_of(&doc);
    assert!(routes.iter().any(|(m, _)| m == "POST") && routes.iter().any(|(m, _)| m == "GET"));
    for (method, path) in &routes {
        let (status, headers, body) = call(&app, method, path, None, "not json").await;
        assert_eq!(status, 401, "{method} {path}: {}", String::from_utf8_lossy(&body));
        let p: Value = serde_json::from_slice(&body).unwrap();
        assert_eq!(p["type"], "urn:ftsmc-studio:problem:unauthorized");
        assert_eq!(headers.get(header::CONTENT_TYPE).unwrap(), "application/problem+json");
        assert!(headers.get(header::WWW_AUTHENTICATE).is_some_and(|v| v.to_str().unwrap().starts_with("Bearer")));
        let (status, _, body) = call(&app, method, path, Some(READ), "not json").await;
        if method == "GET" {
            assert!(status != 401 && status != 403, "{method} {path} with the read token: {status}");
        } else {
            assert_eq!(status, 403, "{method} {path} with the read token: {}", String::from_utf8_lossy(&body));
            let p: Value = serde_json::from_slice(&body).unwrap();
            assert_eq!(p["type"], "urn:ftsmc-studio:problem:forbidden");
        }
        // The full token gets past the rule (and meets the body's own errors).
        let (status, _, _) = call(&app, method, path, Some(FULL), "not json").await;
        assert!(status != 401 && status != 403, "{method} {path} with the full token: {status}");
    }
}

/// The signed recording link of a result opens that recording without the token, and only
/// that one: changing the id (or dropping the signature) is refused.
#[tokio::test]
async fn a_signed_recording_link_opens_only_its_recording() {
    let (app, _dir) = protected();
    let mut req: Value = serde_json::from_str(include_str!("../examples/matched.json")).unwrap();
    req["simulation"]["horizon"] = json!(0.5);
    let (status, _, body) = call(&app, "POST", "/api/simulate", Some(FULL), &req.to_string()).await;
    assert_eq!(status, 200, "{}", String::from_utf8_lossy(&body));
    let result: Value = serde_json::from_slice(&body).unwrap();
    let plain = result["recording"].as_str().expect("recording");
    let signed = result["recording_signed_url"].as_str().expect("a signed link when a token is in force");
    assert!(signed.starts_with(&format!("{plain}.rrd?expires=")) && !signed.contains(FULL) && !signed.contains(READ));
    let (status, headers, rrd) = call(&app, "GET", signed, None, "").await;
    assert_eq!(status, 200);
    assert!(rrd.starts_with(b"RRF2"), "a Rerun file");
    assert_eq!(headers.get(header::REFERRER_POLICY).unwrap(), "no-referrer");
    // The plain path needs the token; another id with the same signature is refused.
    assert_eq!(call(&app, "GET", plain, None, "").await.0, 401);
    assert_eq!(call(&app, "GET", plain, Some(READ), "").await.0, 200);
    let id = plain.rsplit('/').next().unwrap();
    let other_id: String = id.chars().rev().collect();
    let forged = signed.replace(id, &other_id);
    assert_eq!(call(&app, "GET", &forged, None, "").await.0, 401);
    // A job's status carries a fresh signed link too, and its event stream URL is signed.
    let (status, _, body) = call(&app, "POST", "/api/jobs", Some(FULL), &req.to_string()).await;
    assert_eq!(status, 202);
    let created: Value = serde_json::from_slice(&body).unwrap();
    let events = created["events_url"].as_str().unwrap();
    assert!(events.contains("?expires=") && events.contains("&sig="), "{events}");
    let (status, headers, _) = call(&app, "GET", events, None, "").await;
    assert_eq!(status, 200);
    assert_eq!(headers.get(header::CONTENT_TYPE).unwrap(), "text/event-stream");
}

/// The page and the API carry the security headers; the page's policy allows only the
/// studio's own scripts.
#[tokio::test]
async fn security_headers_on_the_page_and_the_api() {
    let (app, _dir) = protected();
    for uri in ["/", "/app.js", "/api/health"] {
        let (_, h, _) = call(&app, "GET", uri, None, "").await;
        assert_eq!(h.get(header::X_CONTENT_TYPE_OPTIONS).unwrap(), "nosniff", "{uri}");
        assert_eq!(h.get(header::REFERRER_POLICY).unwrap(), "no-referrer", "{uri}");
        let csp = h.get(header::CONTENT_SECURITY_POLICY).unwrap().to_str().unwrap();
        assert!(csp.contains("script-src 'self'") && csp.contains("object-src 'none'"), "{uri}: {csp}");
        assert!(!csp.contains("'unsafe-eval'") && !csp.contains("script-src 'self' 'unsafe-inline'"), "{uri}: {csp}");
    }
    let (status, _, _) = call(&app, "GET", "/", None, "").await;
    assert_eq!(status, 200, "the page's shell needs no token");
}

/// The viewer's page needs a credential when a token is in force (its signed link from a
/// result, or the Bearer header); its code (script, wasm) is public like the page's own.
#[tokio::test]
async fn the_viewer_page_needs_a_credential() {
    let (app, _dir) = protected();
    assert_eq!(call(&app, "GET", "/viewer/", None, "").await.0, 401);
    assert_eq!(call(&app, "GET", "/viewer/", Some(READ), "").await.0, 200);
    assert_eq!(call(&app, "GET", "/viewer/re_viewer.js", None, "").await.0, 200);
    let mut req: Value = serde_json::from_str(include_str!("../examples/matched.json")).unwrap();
    req["simulation"]["horizon"] = json!(0.5);
    let (_, _, body) = call(&app, "POST", "/api/simulate", Some(FULL), &req.to_string()).await;
    let result: Value = serde_json::from_slice(&body).unwrap();
    let viewer = result["viewer_signed_url"].as_str().expect("a signed viewer link");
    let rrd = result["recording_signed_url"].as_str().unwrap();
    assert!(rrd.contains(".rrd?expires="), "{rrd}");
    // The page appends the recording's URL to the signed viewer link.
    let link = format!("{viewer}&url=http%3A%2F%2Fhost{}", rrd.replace('?', "%3F").replace('&', "%26"));
    assert_eq!(call(&app, "GET", &link, None, "").await.0, 200);
    assert_eq!(call(&app, "GET", "/viewer/?expires=1&sig=00", None, "").await.0, 401);
}
