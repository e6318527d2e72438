//! The request handlers. Each one validates its input completely (422 with the field path)
//! before any CPU-heavy work, which then runs on the blocking pool behind the CPU semaphore.

use std::sync::Arc;

use axum::Json;
use axum::body::Body;
use axum::extract::{FromRequest, OriginalUri, Path, Request, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use nalgebra::DMatrix;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};
use tower::ServiceExt;
use tower_http::services::ServeFile;

use super::error::ApiError;
use super::jobs;
use super::{AppState, Limits};
use crate::assumptions::{self, AssumptionCheck};
use crate::design::Dims;
use crate::lmi::{self, LmiSettings};
use crate::request::{DesignRequest, DesignRequestDto, JsonError, MatrixInput, PlantDto, check_size, parse_json};
use crate::sim::{self, BatchProgress, SimulateRequest, SimulateRequestDto};

/// A JSON body whose rejections are [`ApiError`]s (400/413/415/422 problem documents).
pub(super) struct ApiJson<T>(pub T);

/// `Content-Type: application/json` (or any `+json` type), parameters allowed.
fn is_json(req: &Request) -> bool {
    let Some(ct) = req.headers().get(header::CONTENT_TYPE).and_then(|v| v.to_str().ok()) else { return false };
    let essence = ct.split(';').next().unwrap_or("").trim().to_ascii_lowercase();
    essence == "application/json" || (essence.starts_with("application/") && essence.ends_with("+json"))
}

/// Read a JSON body once with [`crate::request::parse_json`] (the same reader as the command
/// line): 415 without a JSON content type, 413 past the limit, 400 if it is not JSON, 422
/// naming the deepest member if it has the wrong shape. Returns the value and the bytes.
async fn read_json<T: DeserializeOwned>(req: Request, state: &AppState) -> Result<(T, axum::body::Bytes), ApiError> {
    let limit = state.limits().max_body_bytes;
    if !is_json(&req) {
        return Err(ApiError::UnsupportedMediaType);
    }
    let bytes = axum::body::Bytes::from_request(req, state).await.map_err(|e| {
        if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
            ApiError::PayloadTooLarge { limit }
        } else {
            ApiError::MalformedJson { detail: format!("the body could not be read: {}", e.body_text()) }
        }
    })?;
    match parse_json(&bytes) {
        Ok(v) => Ok((v, bytes)),
        Err(e @ JsonError::Syntax { .. }) => Err(ApiError::MalformedJson { detail: format!("the body is {e}") }),
        Err(e @ JsonError::Shape { .. }) => Err(ApiError::invalid(e.field(), e.to_string())),
    }
}

impl<T: DeserializeOwned> FromRequest<AppState> for ApiJson<T> {
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &AppState) -> Result<Self, Self::Rejection> {
        Ok(ApiJson(read_json(req, state).await?.0))
    }
}

/// A JSON body like [`ApiJson`] plus its response-cache key ([`super::cache::key`]: the
/// route and the canonical request).
pub(super) struct Keyed<T>(pub T, pub String);

impl<T: DeserializeOwned> FromRequest<AppState> for Keyed<T> {
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &AppState) -> Result<Self, Self::Rejection> {
        let route = req.uri().path().to_owned();
        let (v, bytes) = read_json(req, state).await?;
        let key = super::cache::key(&route, &bytes).unwrap_or_default();
        Ok(Keyed(v, key))
    }
}

/// Serialise a computed response, keep it in the cache under `key`, answer with it
/// (`"cached": false`).
fn cache_and_respond<T: Serialize>(state: &AppState, key: String, body: &T) -> Result<Response, ApiError> {
    let value = serde_json::to_value(body).map_err(|e| ApiError::Internal(format!("serialising a response: {e}")))?;
    Ok(Json(state.cache().insert(key, value)).into_response())
}

/// Run `f` on the blocking pool once a CPU slot is free (waiting at most
/// [`Limits::queue_wait`], else 503). A panic in `f` is an internal error (500).
async fn on_cpu<T: Send + 'static>(state: &AppState, f: impl FnOnce() -> T + Send + 'static) -> Result<T, ApiError> {
    let permit = tokio::time::timeout(state.limits().queue_wait, state.cpu().acquire_owned())
        .await
        .map_err(|_| ApiError::Busy)?
        .map_err(|_| ApiError::Internal("the CPU semaphore was closed".into()))?;
    tokio::task::spawn_blocking(move || {
        let _permit = permit;
        f()
    })
    .await
    .map_err(|e| ApiError::Internal(format!("a worker failed: {e}")))
}

// ---------------------------------------------------------------------------------------
// Validation shared by the endpoints.

fn check_dims(field: &str, m: &DMatrix<f64>, max_n: usize) -> Result<(), ApiError> {
    Ok(check_size(field, m, max_n)?)
}

/// Whether a batch is for the synchronous endpoint or for a job.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Mode {
    Sync,
    Job,
}

fn simulate_request(dto: SimulateRequestDto, limits: &Limits, mode: Mode) -> Result<SimulateRequest, ApiError> {
    let req = SimulateRequest::from_dto(dto, limits.max_n).map_err(|e| ApiError::invalid(e.field(), e.to_string()))?;
    let runs = req.simulation.total_runs();
    let steps = req.simulation.total_steps();
    let (max_runs, max_steps, hint) = match mode {
        Mode::Sync => (limits.max_sync_runs, limits.max_sync_steps, "; submit it with POST /api/jobs instead"),
        Mode::Job => (limits.max_job_runs, limits.max_job_steps, ""),
    };
    if runs > max_runs {
        return Err(ApiError::invalid(
            "simulation",
            format!("simulation: the batch has {runs} runs, more than the limit of {max_runs}{hint}"),
        ));
    }
    if steps > max_steps {
        return Err(ApiError::invalid(
            "simulation",
            format!(
                "simulation: the batch needs {steps} integration steps (runs × horizon/step), more than the limit of {max_steps}{hint}"
            ),
        ));
    }
    Ok(req)
}

/// Simulate, store the recording, and build the result document (JSON text): the
/// simulator's outcome with `recording` set to the download URL and `recording_id` added.
/// Runs after the first [`Limits::max_traced_runs`] keep their metrics but no traces.
fn run_simulation(
    state: &AppState,
    req: &SimulateRequest,
    progress: &(dyn Fn(BatchProgress) + Sync),
) -> Result<String, ApiError> {
    let mut outcome = sim::simulate(req, progress)
        .map_err(|e| ApiError::invalid(e.field().unwrap_or("simulation"), e.to_string()))?;
    let bytes = crate::record::rrd_bytes(&outcome)
        .map_err(|e| ApiError::Internal(format!("cannot build the recording: {e}")))?;
    let id = state.recordings().store_bytes(&bytes).map_err(|e| ApiError::Internal(e.to_string()))?;
    drop(bytes);
    outcome.recorded = Vec::new();
    let keep = state.limits().max_traced_runs;
    if outcome.batch.runs.len() > keep {
        for run in outcome.batch.runs.iter_mut().skip(keep) {
            let stride = run.traces.stride;
            run.traces = sim::closed_loop::Traces {
                stride,
                t: Vec::new(),
                x: Default::default(),
                sigma: Default::default(),
                u: Default::default(),
                e_norm: Vec::new(),
                eta: Vec::new(),
            };
        }
        outcome.warnings.push(format!(
            "traces are included for the first {keep} of {} runs only (every run's metrics are; the recording has the first simulation.record_runs runs)",
            outcome.batch.runs.len()
        ));
    }
    outcome.recording = Some(format!("/api/recordings/{id}"));
    let mut text =
        serde_json::to_string(&outcome).map_err(|e| ApiError::Internal(format!("cannot serialise the result: {e}")))?;
    if text.starts_with('{') {
        text.insert_str(1, &format!("\"recording_id\":\"{id}\","));
    }
    Ok(text)
}

/// With a token in force, a result document's recording also gets a short-lived signed link
/// (`recording_signed_url`, to its `.rrd` path, [`super::auth::Access::sign`]) and so does the
/// viewer's page (`viewer_signed_url`), made fresh for each response: the
/// page's download link (a plain `<a href>`, which cannot send the Bearer header) and any link
/// a user shares then carry no token. `text` holds `"recording_id":"<id>"` (from
/// [`run_simulation`]); without a token the text is returned as it is.
fn with_signed_recording(state: &AppState, text: String) -> String {
    const KEY: &str = "\"recording_id\":\"";
    let Some(at) = text.find(KEY) else { return text };
    let id_start = at + KEY.len();
    let Some(id_len) = text[id_start..].find('"') else { return text };
    let id = &text[id_start..id_start + id_len];
    // The `.rrd` form of the path: the Rerun web viewer opens only URLs ending in `.rrd`.
    let ttl = super::auth::SIGNED_LINK_TTL;
    let (Some(link), Some(viewer)) =
        (state.access().sign(&format!("/api/recordings/{id}.rrd"), ttl), state.access().sign("/viewer/", ttl))
    else {
        return text;
    };
    let mut out = String::with_capacity(text.len() + link.len() + viewer.len() + 64);
    out.push_str(&text[..at]);
    out.push_str(&format!("\"recording_signed_url\":\"{link}\",\"viewer_signed_url\":\"{viewer}\","));
    out.push_str(&text[at..]);
    out
}

/// A JSON text as a 200 response.
fn json_text(text: String) -> Response {
    ([(header::CONTENT_TYPE, HeaderValue::from_static("application/json"))], text).into_response()
}

// ---------------------------------------------------------------------------------------
// GET endpoints.

pub(super) async fn health(State(state): State<AppState>) -> Json<Value> {
    let (queued, running) = state.jobs().counts();
    let l = state.limits();
    Json(json!({
        "status": "ok",
        "version": env!("CARGO_PKG_VERSION"),
        "uptime_secs": state.uptime().as_secs_f64(),
        "cpu_slots": l.cpu_slots.max(1),
        "cpu_in_use": state.cpu_in_use(),
        "jobs": { "queued": queued, "running": running },
        "cache": state.cache().stats(),
        "limits": limits_json(l),
        "access": match state.access() {
            super::auth::Access::Open => "open (loopback)",
            super::auth::Access::Anonymous => "anonymous",
            super::auth::Access::Tokens(_) => "tokens",
        },
        "warnings": match state.access() {
            super::auth::Access::Anonymous => vec![super::ANONYMOUS_WARNING],
            _ => Vec::new(),
        },
    }))
}

fn limits_json(l: &Limits) -> Value {
    json!({
        "max_body_bytes": l.max_body_bytes,
        "max_n": l.max_n,
        "max_sync_runs": l.max_sync_runs,
        "max_sync_steps": l.max_sync_steps,
        "max_job_runs": l.max_job_runs,
        "max_job_steps": l.max_job_steps,
        "max_traced_runs": l.max_traced_runs,
        "request_timeout_secs": l.request_timeout.as_secs_f64(),
        "queue_wait_secs": l.queue_wait.as_secs_f64(),
        "max_active_jobs": l.max_active_jobs,
        "max_finished_jobs": l.max_finished_jobs,
        "max_recordings": l.recordings.max_count,
        "max_recording_bytes": l.recordings.max_bytes,
        "cache_entries": l.cache.entries,
        "cache_bytes": l.cache.bytes,
    })
}

pub(super) async fn examples(State(state): State<AppState>) -> Json<Vec<super::ExampleEntry>> {
    Json(state.examples().to_vec())
}

pub(super) async fn openapi() -> Response {
    let mut r = Json(super::openapi::document()).into_response();
    r.headers_mut().insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    r
}

pub(super) async fn api_not_found(OriginalUri(uri): OriginalUri) -> ApiError {
    ApiError::not_found(format!("route {}", uri.path()))
}

pub(super) async fn method_not_allowed() -> ApiError {
    ApiError::MethodNotAllowed
}

// ---------------------------------------------------------------------------------------
// POST /api/check

/// `POST /api/check` body: `{ "plant": {...} }`; every other member (a whole design or
/// simulation request) is ignored.
#[derive(Debug, Deserialize)]
pub(super) struct CheckRequestDto {
    plant: PlantDto,
}

/// `POST /api/check` response.
#[derive(Debug, Serialize)]
pub(super) struct CheckResponse {
    /// {n, m, p}.
    dims: Dims,
    /// The delay bound.
    delay: crate::plant::DelayBound,
    /// Every assumption with its margin.
    assumptions: Vec<AssumptionCheck>,
    /// Whether all of them hold.
    all_hold: bool,
    /// Relative residuals ‖(I − BB⁺)D‖/‖D‖, ‖(I − BB⁺)Dd‖/‖Dd‖ deciding Case 1 or 2.
    matching_residual_d: f64,
    /// See `matching_residual_d`.
    matching_residual_dd: f64,
    /// `matched` (Case 1) or `mismatched` (Case 2), as `case: "auto"` would decide.
    case: &'static str,
}

pub(super) async fn check(
    State(state): State<AppState>,
    ApiJson(dto): ApiJson<CheckRequestDto>,
) -> Result<Json<CheckResponse>, ApiError> {
    let plant = dto.plant.to_plant(state.limits().max_n)?;
    let response = on_cpu(&state, move || {
        let checks = assumptions::check(&plant);
        let (rd, rdd) = assumptions::matching_residuals(&plant);
        let matched = rd <= assumptions::MATCHING_TOL && rdd <= assumptions::MATCHING_TOL;
        CheckResponse {
            dims: Dims { n: plant.n(), m: plant.m(), p: plant.p() },
            delay: plant.delay,
            all_hold: checks.iter().all(|c| c.ok),
            assumptions: checks,
            matching_residual_d: rd,
            matching_residual_dd: rdd,
            case: if matched { "matched" } else { "mismatched" },
        }
    })
    .await?;
    Ok(Json(response))
}

// ---------------------------------------------------------------------------------------
// POST /api/surfaces and POST /api/design: a design request in, a cached computation out.

/// Answer a design request with `compute` (from the cache when it holds the same request).
async fn design_request<T: Serialize + Send + 'static>(
    state: AppState,
    dto: DesignRequestDto,
    key: String,
    compute: fn(&DesignRequest) -> Result<T, crate::design::DesignError>,
) -> Result<Response, ApiError> {
    if let Some(hit) = state.cache().get(&key) {
        return Ok(Json(hit).into_response());
    }
    let req = DesignRequest::from_dto(dto, state.limits().max_n)?;
    let out = on_cpu(&state, move || compute(&req)).await??;
    cache_and_respond(&state, key, &out)
}

pub(super) async fn surfaces(
    State(state): State<AppState>,
    Keyed(dto, key): Keyed<DesignRequestDto>,
) -> Result<Response, ApiError> {
    design_request(state, dto, key, crate::surfaces::surfaces).await
}

pub(super) async fn design(
    State(state): State<AppState>,
    Keyed(dto, key): Keyed<DesignRequestDto>,
) -> Result<Response, ApiError> {
    design_request(state, dto, key, crate::design::design).await
}

// ---------------------------------------------------------------------------------------
// POST /api/lmi

fn default_tol_secs() -> f64 {
    1e-3
}
fn default_d_cap() -> f64 {
    10.0
}
fn default_mu() -> f64 {
    1.1
}

/// One uncertainty pair (D n×q, E q'×n) of the sliding data; absent when both are missing.
fn uncertainty_pair(
    names: (&str, &str),
    d: &Option<MatrixInput>,
    e: &Option<MatrixInput>,
    n: usize,
    max_n: usize,
) -> Result<(DMatrix<f64>, DMatrix<f64>), ApiError> {
    let (dn, en) = names;
    let to = |name: &str, m: &MatrixInput| -> Result<DMatrix<f64>, ApiError> {
        let m = m.to_matrix(name).map_err(|err| ApiError::invalid(name, err.to_string()))?;
        check_dims(name, &m, max_n)?;
        if let Some(v) = m.iter().find(|v| !v.is_finite()) {
            return Err(ApiError::invalid(name, format!("{name}: entries must be finite, got {v}")));
        }
        Ok(m)
    };
    match (d, e) {
        (None, None) => Ok((DMatrix::zeros(n, 0), DMatrix::zeros(0, n))),
        (Some(d), Some(e)) => {
            let (d, e) = (to(dn, d)?, to(en, e)?);
            if d.nrows() != n {
                return Err(ApiError::invalid(
                    dn,
                    format!("{dn}: expected {n} rows (the order of A), got {}", d.nrows()),
                ));
            }
            if e.ncols() != n {
                return Err(ApiError::invalid(
                    en,
                    format!("{en}: expected {n} columns (the order of A), got {}", e.ncols()),
                ));
            }
            Ok((d, e))
        }
        (Some(_), None) => Err(ApiError::invalid(en, format!("{en}: required with {dn} (give both or neither)"))),
        (None, Some(_)) => Err(ApiError::invalid(dn, format!("{dn}: required with {en} (give both or neither)"))),
    }
}

#[allow(clippy::too_many_arguments, non_snake_case)]
fn sliding_data(
    A: &MatrixInput,
    Ad: &MatrixInput,
    D: &Option<MatrixInput>,
    E: &Option<MatrixInput>,
    Dd: &Option<MatrixInput>,
    Ed: &Option<MatrixInput>,
    max_n: usize,
) -> Result<lmi::SlidingData, ApiError> {
    let (a, ad) = square_pair(("A", "Ad"), A, Ad, max_n)?;
    let n = a.nrows();
    let (d, e) = uncertainty_pair(("D", "E"), D, E, n, max_n)?;
    let (dd, ed) = uncertainty_pair(("Dd", "Ed"), Dd, Ed, n, max_n)?;
    Ok(lmi::SlidingData { a, ad, d, dd, e, ed })
}

/// `POST /api/lmi` body: one named criterion with its data.
#[derive(Debug, Deserialize)]
#[serde(tag = "criterion", rename_all = "snake_case", deny_unknown_fields)]
#[allow(non_snake_case)]
pub(super) enum LmiRequestDto {
    /// Delay-independent LK stability of x' = A x + Ad x(t − d(t)), |d'| ≤ τD.
    DelayIndependent {
        A: MatrixInput,
        Ad: MatrixInput,
        #[serde(default)]
        tau_d: f64,
        #[serde(default)]
        settings: Option<LmiSettings>,
    },
    /// The observer-error LMI (17), corrected, on J, Jd.
    #[serde(rename = "observer_17")]
    Observer17 {
        J: MatrixInput,
        Jd: MatrixInput,
        #[serde(default)]
        tau_d: f64,
        #[serde(default)]
        settings: Option<LmiSettings>,
    },
    /// Delay-dependent (Jensen) criterion for the delay bound h.
    DelayDependent {
        A: MatrixInput,
        Ad: MatrixInput,
        h: f64,
        #[serde(default)]
        tau_d: f64,
        #[serde(default)]
        settings: Option<LmiSettings>,
    },
    /// Largest delay certified by the Jensen criterion (bisection).
    MaxDelayJensen {
        A: MatrixInput,
        Ad: MatrixInput,
        #[serde(default)]
        tau_d: f64,
        #[serde(default = "default_tol_secs")]
        tol_secs: f64,
        #[serde(default = "default_d_cap")]
        d_cap: f64,
        #[serde(default)]
        settings: Option<LmiSettings>,
    },
    /// The design's delay-independent LK condition (38) for the uncertain sliding motion
    /// z' = (A + DΣE) z + (Ad + DdΣdEd) z(t − d(t)), on raw data (D, E and Dd, Ed optional,
    /// each pair both or neither).
    SlidingLk {
        A: MatrixInput,
        Ad: MatrixInput,
        #[serde(default)]
        D: Option<MatrixInput>,
        #[serde(default)]
        E: Option<MatrixInput>,
        #[serde(default)]
        Dd: Option<MatrixInput>,
        #[serde(default)]
        Ed: Option<MatrixInput>,
        #[serde(default)]
        tau_d: f64,
        #[serde(default)]
        settings: Option<LmiSettings>,
    },
    /// The paper's LMI (37), corrected, with the φ2d search, on raw data.
    #[serde(rename = "sliding_37")]
    Sliding37 {
        A: MatrixInput,
        Ad: MatrixInput,
        #[serde(default)]
        D: Option<MatrixInput>,
        #[serde(default)]
        E: Option<MatrixInput>,
        #[serde(default)]
        Dd: Option<MatrixInput>,
        #[serde(default)]
        Ed: Option<MatrixInput>,
        #[serde(default = "default_mu")]
        mu1: f64,
        #[serde(default = "default_mu")]
        mu2: f64,
        #[serde(default)]
        settings: Option<LmiSettings>,
    },
    /// Largest constant delay certified by the Wirtinger criterion (bisection).
    MaxDelayWirtinger {
        A: MatrixInput,
        Ad: MatrixInput,
        #[serde(default = "default_tol_secs")]
        tol_secs: f64,
        #[serde(default = "default_d_cap")]
        d_cap: f64,
        #[serde(default)]
        settings: Option<LmiSettings>,
    },
}

/// Largest accepted per-solve time limit, iteration limit and bisection cap.
const MAX_SOLVE_SECS: f64 = 60.0;
const MAX_SOLVER_ITERS: u32 = 1000;
const MAX_D_CAP: f64 = 1e4;

fn lmi_settings(s: Option<LmiSettings>) -> Result<LmiSettings, ApiError> {
    let mut s = s.unwrap_or_default();
    s.verbose = false;
    s.validate().map_err(|e| ApiError::invalid(e.field.clone(), e.to_string()))?;
    if !(s.time_limit_s <= MAX_SOLVE_SECS) {
        return Err(ApiError::invalid(
            "settings.time_limit_s",
            format!("settings.time_limit_s must be ≤ {MAX_SOLVE_SECS}"),
        ));
    }
    if s.max_iter > MAX_SOLVER_ITERS {
        return Err(ApiError::invalid("settings.max_iter", format!("settings.max_iter must be ≤ {MAX_SOLVER_ITERS}")));
    }
    if s.phi2d_grid_points > 200 || s.phi2d_refine_iters > 100 {
        return Err(ApiError::invalid(
            "settings",
            "settings: at most 200 φ2d grid points and 100 refinement iterations",
        ));
    }
    Ok(s)
}

/// Parse a square pair (X n×n, Xd n×n), finite, n ≤ max_n.
fn square_pair(
    names: (&str, &str),
    x: &MatrixInput,
    xd: &MatrixInput,
    max_n: usize,
) -> Result<(DMatrix<f64>, DMatrix<f64>), ApiError> {
    let (xn, xdn) = names;
    let to = |name: &str, m: &MatrixInput| -> Result<DMatrix<f64>, ApiError> {
        m.to_matrix(name).map_err(|e| ApiError::invalid(name, e.to_string()))
    };
    let a = to(xn, x)?;
    let ad = to(xdn, xd)?;
    check_dims(xn, &a, max_n)?;
    check_dims(xdn, &ad, max_n)?;
    if a.nrows() == 0 || a.nrows() != a.ncols() {
        return Err(ApiError::invalid(
            xn,
            format!("{xn}: expected a non-empty square matrix, got {}×{}", a.nrows(), a.ncols()),
        ));
    }
    if ad.shape() != a.shape() {
        return Err(ApiError::invalid(
            xdn,
            format!(
                "{xdn}: expected a {n}×{n} matrix (the shape of {xn}), got {}×{}",
                ad.nrows(),
                ad.ncols(),
                n = a.nrows()
            ),
        ));
    }
    for (name, m) in [(xn, &a), (xdn, &ad)] {
        if let Some((k, v)) = m.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            let (r, c) = (k % m.nrows() + 1, k / m.nrows() + 1);
            return Err(ApiError::invalid(name, format!("{name}: entry ({r}, {c}) is not finite ({v})")));
        }
    }
    Ok((a, ad))
}

fn check_tau(tau_d: f64) -> Result<(), ApiError> {
    if tau_d.is_finite() && (0.0..1.0).contains(&tau_d) {
        Ok(())
    } else {
        Err(ApiError::invalid("tau_d", format!("tau_d: must be in [0, 1) (|d'(t)| ≤ τD < 1), got {tau_d}")))
    }
}

fn check_bisection(tol_secs: f64, d_cap: f64) -> Result<(), ApiError> {
    if !(d_cap.is_finite() && d_cap > 0.0 && d_cap <= MAX_D_CAP) {
        return Err(ApiError::invalid("d_cap", format!("d_cap: must be in (0, {MAX_D_CAP}] seconds, got {d_cap}")));
    }
    if !(tol_secs.is_finite() && tol_secs > 0.0 && tol_secs <= d_cap && d_cap / tol_secs <= 1e12) {
        return Err(ApiError::invalid(
            "tol_secs",
            format!("tol_secs: must be in (0, d_cap] and ≥ d_cap·1e-12, got {tol_secs}"),
        ));
    }
    Ok(())
}

pub(super) async fn lmi(
    State(state): State<AppState>,
    Keyed(dto, key): Keyed<LmiRequestDto>,
) -> Result<Response, ApiError> {
    if let Some(hit) = state.cache().get(&key) {
        return Ok(Json(hit).into_response());
    }
    let max_n = state.limits().max_n;
    let response = match dto {
        LmiRequestDto::DelayIndependent { A, Ad, tau_d, settings } => {
            let (a, ad) = square_pair(("A", "Ad"), &A, &Ad, max_n)?;
            check_tau(tau_d)?;
            let s = lmi_settings(settings)?;
            serde_json::to_value(on_cpu(&state, move || lmi::lk_delay_independent(&a, &ad, tau_d, &s)).await?)
        }
        LmiRequestDto::Observer17 { J, Jd, tau_d, settings } => {
            let (j, jd) = square_pair(("J", "Jd"), &J, &Jd, max_n)?;
            check_tau(tau_d)?;
            let s = lmi_settings(settings)?;
            serde_json::to_value(on_cpu(&state, move || lmi::observer_lmi(&j, &jd, tau_d, &s)).await?)
        }
        LmiRequestDto::DelayDependent { A, Ad, h, tau_d, settings } => {
            let (a, ad) = square_pair(("A", "Ad"), &A, &Ad, max_n)?;
            check_tau(tau_d)?;
            if !(h.is_finite() && h > 0.0 && h <= MAX_D_CAP) {
                return Err(ApiError::invalid(
                    "h",
                    format!("h: the delay bound must be in (0, {MAX_D_CAP}] seconds, got {h}"),
                ));
            }
            let s = lmi_settings(settings)?;
            serde_json::to_value(on_cpu(&state, move || lmi::delay_dependent(&a, &ad, h, tau_d, &s)).await?)
        }
        LmiRequestDto::MaxDelayJensen { A, Ad, tau_d, tol_secs, d_cap, settings } => {
            let (a, ad) = square_pair(("A", "Ad"), &A, &Ad, max_n)?;
            check_tau(tau_d)?;
            check_bisection(tol_secs, d_cap)?;
            let s = lmi_settings(settings)?;
            serde_json::to_value(
                on_cpu(&state, move || lmi::max_delay_jensen(&a, &ad, tau_d, &s, tol_secs, d_cap)).await?,
            )
        }
        LmiRequestDto::SlidingLk { A, Ad, D, E, Dd, Ed, tau_d, settings } => {
            let data = sliding_data(&A, &Ad, &D, &E, &Dd, &Ed, max_n)?;
            check_tau(tau_d)?;
            let s = lmi_settings(settings)?;
            serde_json::to_value(on_cpu(&state, move || lmi::sliding_lk_delay_independent(&data, tau_d, &s)).await?)
        }
        LmiRequestDto::Sliding37 { A, Ad, D, E, Dd, Ed, mu1, mu2, settings } => {
            let data = sliding_data(&A, &Ad, &D, &E, &Dd, &Ed, max_n)?;
            for (name, mu) in [("mu1", mu1), ("mu2", mu2)] {
                if !(mu.is_finite() && mu > 1.0) {
                    return Err(ApiError::invalid(name, format!("{name}: must be > 1 (Theorem 3), got {mu}")));
                }
            }
            let s = lmi_settings(settings)?;
            serde_json::to_value(on_cpu(&state, move || lmi::sliding_paper(&data, mu1, mu2, &s)).await?)
        }
        LmiRequestDto::MaxDelayWirtinger { A, Ad, tol_secs, d_cap, settings } => {
            let (a, ad) = square_pair(("A", "Ad"), &A, &Ad, max_n)?;
            check_bisection(tol_secs, d_cap)?;
            let s = lmi_settings(settings)?;
            serde_json::to_value(on_cpu(&state, move || lmi::max_delay_wirtinger(&a, &ad, &s, tol_secs, d_cap)).await?)
        }
    };
    let value = response.map_err(|e| ApiError::Internal(format!("serialising a response: {e}")))?;
    cache_and_respond(&state, key, &value)
}

// ---------------------------------------------------------------------------------------
// POST /api/delay

pub(super) async fn delay(
    State(state): State<AppState>,
    Keyed(dto, key): Keyed<crate::delay::DelayRequestDto>,
) -> Result<Response, ApiError> {
    if let Some(hit) = state.cache().get(&key) {
        return Ok(Json(hit).into_response());
    }
    let req = crate::delay::DelayRequest::try_from(dto)?;
    check_dims("A", &req.a, state.limits().max_n)?;
    if req.spec.lmi.time_limit_s > MAX_SOLVE_SECS || req.spec.lmi.max_iter > MAX_SOLVER_ITERS {
        return Err(ApiError::invalid(
            "settings",
            format!("settings: time_limit_s ≤ {MAX_SOLVE_SECS} and max_iter ≤ {MAX_SOLVER_ITERS}"),
        ));
    }
    let chart = on_cpu(&state, move || crate::delay::delay_chart(&req.a, &req.ad, None, &req.spec)).await?;
    cache_and_respond(&state, key, &chart)
}

// ---------------------------------------------------------------------------------------
// POST /api/simulate, jobs

pub(super) async fn simulate(
    State(state): State<AppState>,
    ApiJson(dto): ApiJson<SimulateRequestDto>,
) -> Result<Response, ApiError> {
    let req = simulate_request(dto, state.limits(), Mode::Sync)?;
    let st = state.clone();
    let text = on_cpu(&state, move || run_simulation(&st, &req, &|_| {})).await??;
    Ok(json_text(with_signed_recording(&state, text)))
}

pub(super) async fn create_job(
    State(state): State<AppState>,
    ApiJson(dto): ApiJson<SimulateRequestDto>,
) -> Result<Response, ApiError> {
    let req = simulate_request(dto, state.limits(), Mode::Job)?;
    let job = state.jobs().create(req.simulation.total_runs())?;
    let status = job.status();
    let st = state.clone();
    let runner = job.clone();
    tokio::spawn(async move {
        let permit = match st.cpu().acquire_owned().await {
            Ok(p) => p,
            Err(_) => {
                runner.fail(&ApiError::Internal("the CPU semaphore was closed".into()));
                return;
            }
        };
        runner.set_running();
        let worker = runner.clone();
        let st2 = st.clone();
        let result = tokio::task::spawn_blocking(move || {
            let _permit = permit;
            let report = |p: BatchProgress| worker.set_progress(p.done_runs);
            st2.in_batch_pool(|| run_simulation(&st2, &req, &report))
        })
        .await;
        match result {
            Ok(Ok(value)) => runner.succeed(value),
            Ok(Err(e)) => runner.fail(&e),
            Err(e) => runner.fail(&ApiError::Internal(format!("the job's worker failed: {e}"))),
        }
    });
    let location = format!("/api/jobs/{}", job.id());
    let body = json!({
        "id": job.id(),
        "state": status.state,
        "total_runs": status.total_runs,
        "status_url": location,
        // A browser's EventSource cannot send the Bearer header: with a token in force the
        // event stream's URL is a signed link.
        "events_url": state.access().sign(&format!("{location}/events"), super::auth::SIGNED_LINK_TTL)
            .unwrap_or_else(|| format!("{location}/events")),
    });
    let mut response = (StatusCode::ACCEPTED, Json(body)).into_response();
    if let Ok(v) = HeaderValue::from_str(&location) {
        response.headers_mut().insert(header::LOCATION, v);
    }
    Ok(response)
}

fn find_job(state: &AppState, id: &str) -> Result<Arc<jobs::Job>, ApiError> {
    state.jobs().get(id).ok_or_else(|| ApiError::not_found(format!("job {id}")))
}

pub(super) async fn job_status(State(state): State<AppState>, Path(id): Path<String>) -> Result<Response, ApiError> {
    Ok(json_text(with_signed_recording(&state, find_job(&state, &id)?.status().to_json())))
}

pub(super) async fn job_events(State(state): State<AppState>, Path(id): Path<String>) -> Result<Response, ApiError> {
    let job = find_job(&state, &id)?;
    Ok(jobs::events(&job).into_response())
}

// ---------------------------------------------------------------------------------------
// GET /api/recordings/{id}

pub(super) async fn recording(
    State(state): State<AppState>,
    Path(id): Path<String>,
    request: Request,
) -> Result<Response, ApiError> {
    let not_found = || ApiError::not_found(format!("recording {id}"));
    // `/api/recordings/{id}.rrd` is the same file (the web viewer opens only `.rrd` URLs).
    let path = state.recordings().find(id.strip_suffix(".rrd").unwrap_or(&id)).ok_or_else(not_found)?;
    let response = ServeFile::new(&path)
        .oneshot(request)
        .await
        .map_err(|e| ApiError::Internal(format!("cannot read the recording: {e}")))?;
    if response.status() == StatusCode::NOT_FOUND {
        return Err(not_found());
    }
    let mut response = response.map(Body::new);
    let headers = response.headers_mut();
    headers.insert(header::CONTENT_TYPE, HeaderValue::from_static("application/octet-stream"));
    if let Ok(v) = HeaderValue::from_str(&format!("attachment; filename=\"ftsmc-{id}.rrd\"")) {
        headers.insert(header::CONTENT_DISPOSITION, v);
    }
    Ok(response)
}
