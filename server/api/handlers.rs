//! The request handlers. Each one validates its input completely (422 with the field path)
//! before any CPU-heavy work, which then runs on the blocking pool behind the CPU semaphore.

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

/// A JSON body like [`ApiJson`] plus the body's text (a job's request, kept in the store so
/// the job can be rerun after a restart).
pub(super) struct WithBody<T>(pub T, pub String);

impl<T: DeserializeOwned> FromRequest<AppState> for WithBody<T> {
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &AppState) -> Result<Self, Self::Rejection> {
        let (v, bytes) = read_json(req, state).await?;
        Ok(WithBody(v, String::from_utf8_lossy(&bytes).into_owned()))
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
    Ok(Json(cache_value(state, key, body)?).into_response())
}

/// Serialise a computed response and keep it in the cache under `key`: the document as served.
fn cache_value<T: Serialize>(state: &AppState, key: String, body: &T) -> Result<Value, ApiError> {
    let value = serde_json::to_value(body).map_err(|e| ApiError::Internal(format!("serialising a response: {e}")))?;
    Ok(state.cache().insert(key, value))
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
/// A simulation's result document and what the store lists about it.
pub(super) struct SimulationDoc {
    /// The JSON text.
    pub text: String,
    /// The recording's id.
    pub recording_id: String,
    /// The design's verdict (`None` without a design).
    pub valid: Option<bool>,
    /// History's summary: runs, diverged, outside the theory, reached fraction.
    pub summary: Value,
}

/// Simulate and record; `for_job`: the recording is owned by the job about to be stored
/// (outside the recording directory's own retention, see [`super::recordings`]).
fn run_simulation(
    state: &AppState,
    for_job: bool,
    req: &SimulateRequest,
    progress: &(dyn Fn(BatchProgress) + Sync),
) -> Result<SimulationDoc, ApiError> {
    let mut outcome = sim::simulate(req, progress)
        .map_err(|e| ApiError::invalid(e.field().unwrap_or("simulation"), e.to_string()))?;
    let bytes = crate::record::rrd_bytes(&outcome)
        .map_err(|e| ApiError::Internal(format!("cannot build the recording: {e}")))?;
    let id = state.recordings().store_bytes(for_job, &bytes).map_err(|e| ApiError::Internal(e.to_string()))?;
    drop(bytes);
    outcome.recorded = Vec::new();
    let keep = state.limits().max_traced_runs;
    if outcome.batch.runs.len() > keep {
        for run in outcome.batch.runs.iter_mut().skip(keep) {
            let stride = run.traces.stride;
            run.traces = sim::trace::Traces {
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
    let sm = &outcome.batch.summary;
    let summary = json!({
        "runs": sm.runs,
        "diverged": sm.diverged,
        "outside_theory": sm.outside_theory,
        "reached_fraction": sm.reached_fraction,
    });
    Ok(SimulationDoc { text, recording_id: id.to_string(), valid: outcome.design.as_ref().map(|d| d.valid), summary })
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
    let Some(fields) = signed_fields(state, id) else { return text };
    let mut out = String::with_capacity(text.len() + fields.len() + 1);
    out.push_str(&text[..at]);
    out.push_str(&fields);
    out.push(',');
    out.push_str(&text[at..]);
    out
}

/// `"recording_signed_url":…,"viewer_signed_url":…` for recording `id` (a checked 32-hex id:
/// nothing else is ever signed), or `None` without a token in force.
fn signed_fields(state: &AppState, id: &str) -> Option<String> {
    super::recordings::parse_hex128(id)?;
    // The `.rrd` form of the path: the Rerun web viewer opens only URLs ending in `.rrd`.
    let ttl = super::auth::SIGNED_LINK_TTL;
    let link = state.access().sign(&format!("/api/recordings/{id}.rrd"), ttl)?;
    let viewer = state.access().sign("/viewer/", ttl)?;
    Some(format!("\"recording_signed_url\":\"{link}\",\"viewer_signed_url\":\"{viewer}\""))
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
    Ok(Json(design_value(&state, dto, key, compute).await?).into_response())
}

/// The response document of a design request (the cache's copy on a hit).
async fn design_value<T: Serialize + Send + 'static>(
    state: &AppState,
    dto: DesignRequestDto,
    key: String,
    compute: fn(&DesignRequest) -> Result<T, crate::design::DesignError>,
) -> Result<Value, ApiError> {
    if let Some(hit) = state.cache().get(&key) {
        return Ok(hit);
    }
    let req = DesignRequest::from_dto(dto, state.limits().max_n)?;
    let out = on_cpu(state, move || compute(&req)).await??;
    cache_value(state, key, &out)
}

pub(super) async fn surfaces(
    State(state): State<AppState>,
    Keyed(dto, key): Keyed<DesignRequestDto>,
) -> Result<Response, ApiError> {
    if dto.keep {
        return Err(ApiError::invalid(
            "keep",
            "keep: true keeps a design (POST /api/design); a set of surfaces is not kept",
        ));
    }
    design_request(state, dto, key, crate::surfaces::surfaces).await
}

/// `POST /api/design`; with `keep: true` the request and the report go to the store's history
/// and the response carries their `design_id`.
pub(super) async fn design(
    State(state): State<AppState>,
    Keyed(dto, key): Keyed<DesignRequestDto>,
) -> Result<Response, ApiError> {
    if !dto.keep {
        return design_request(state, dto, key, crate::design::design).await;
    }
    let name = dto.name.clone();
    let request =
        serde_json::to_string(&dto).map_err(|e| ApiError::Internal(format!("serialising the request: {e}")))?;
    let mut report = design_value(&state, dto, key, crate::design::design).await?;
    // A design id has the form of every other id (32 hex digits).
    let id = super::recordings::RecordingId::random().map_err(|e| ApiError::Internal(e.to_string()))?.to_string();
    let valid = report["valid"].as_bool().unwrap_or(false);
    let g = &report["gains"];
    let summary = json!({
        "case": report["case"]["case"],
        "route": report["surface"]["route"],
        "gains": [g["k1"], g["k2"], g["k3"], g["k4"]],
        "observer_rate": report["observer"]["rate"],
    });
    let stored_report = report.to_string();
    state
        .store()
        .insert_design(&id, name.as_deref(), &request, &stored_report, valid, &summary)
        .map_err(|e| ApiError::Internal(e.to_string()))?;
    if let Some(obj) = report.as_object_mut() {
        obj.insert("design_id".into(), json!(id));
    }
    Ok(Json(report).into_response())
}

// ---------------------------------------------------------------------------------------
// POST /api/export/cvxpy and POST /api/export/yalmip

/// `POST /api/export/cvxpy`: the design's LMIs as a stand-alone CVXPY script.
pub(super) async fn export_cvxpy(
    state: State<AppState>,
    body: ApiJson<DesignRequestDto>,
) -> Result<Response, ApiError> {
    export(state, body, crate::export::Format::Cvxpy).await
}

/// `POST /api/export/yalmip`: the design's LMIs as a stand-alone YALMIP script.
pub(super) async fn export_yalmip(
    state: State<AppState>,
    body: ApiJson<DesignRequestDto>,
) -> Result<Response, ApiError> {
    export(state, body, crate::export::Format::Yalmip).await
}

/// Design (never from the cache: the export needs the solved problems, which the cached
/// document does not hold), then write every LMI as a script ([`crate::export`]). `keep` is
/// ignored: an export keeps nothing.
async fn export(
    State(state): State<AppState>,
    ApiJson(dto): ApiJson<DesignRequestDto>,
    format: crate::export::Format,
) -> Result<Response, ApiError> {
    use axum::http::header;
    let request =
        serde_json::to_string_pretty(&dto).map_err(|e| ApiError::Internal(format!("serialising the request: {e}")))?;
    let req = DesignRequest::from_dto(dto, state.limits().max_n)?;
    let (text, file) = on_cpu(&state, move || {
        let report = crate::design::design(&req)?;
        let lmis = crate::export::collect(&report, &req.lmi);
        let text = crate::export::script(format, &lmis, &request);
        Ok::<_, crate::design::DesignError>((text, format.file_name(req.name.as_deref())))
    })
    .await??;
    Ok((
        [
            (header::CONTENT_TYPE, format.media_type().to_owned()),
            (header::CONTENT_DISPOSITION, format!("attachment; filename=\"{file}\"")),
        ],
        text,
    )
        .into_response())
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
    let doc = on_cpu(&state, move || run_simulation(&st, false, &req, &|_| {})).await??;
    Ok(json_text(with_signed_recording(&state, doc.text)))
}

pub(super) async fn create_job(
    State(state): State<AppState>,
    WithBody(dto, body): WithBody<SimulateRequestDto>,
) -> Result<Response, ApiError> {
    let req = simulate_request(dto, state.limits(), Mode::Job)?;
    submit_job(&state, req, &body)
}

/// Queue `req` as a job (its request text `body` kept in the store), run it on a CPU slot in
/// the batch pool, and answer 202 with its URLs. The store follows the job: queued, running,
/// then succeeded (result, recording, verdict) or failed (the problem), each one transaction.
fn submit_job(state: &AppState, req: SimulateRequest, body: &str) -> Result<Response, ApiError> {
    let job = state.jobs().create(req.simulation.total_runs())?;
    let status = job.status();
    let store_err = |e: crate::store::StoreError| ApiError::Internal(e.to_string());
    if let Err(e) =
        state.store().insert_job(job.id(), req.design.name.as_deref(), body, status.total_runs, status.created_at)
    {
        // Not left queued in memory (it would hold a slot of max_active_jobs for good).
        let e = store_err(e);
        job.fail(&e);
        return Err(e);
    }
    let st = state.clone();
    let runner = job.clone();
    tokio::spawn(async move {
        let permit = match st.cpu().acquire_owned().await {
            Ok(p) => p,
            Err(_) => {
                fail_job(&st, &runner, &ApiError::Internal("the CPU semaphore was closed".into()));
                return;
            }
        };
        runner.set_running();
        if let Err(e) = st.store().set_running(runner.id()) {
            tracing::warn!(job = runner.id(), error = %e, "cannot record that the job runs");
        }
        let worker = runner.clone();
        let st2 = st.clone();
        let result = tokio::task::spawn_blocking(move || {
            let _permit = permit;
            let report = |p: BatchProgress| worker.set_progress(p.done_runs);
            st2.in_batch_pool(|| run_simulation(&st2, true, &req, &report))
        })
        .await;
        match result {
            Ok(Ok(doc)) => {
                // A result can be megabytes: written off the async workers.
                let (st3, id) = (st.clone(), runner.id().to_owned());
                let doc = tokio::task::spawn_blocking(move || {
                    let stored =
                        st3.store().finish_job(&id, &doc.text, Some(&doc.recording_id), doc.valid, &doc.summary);
                    if let Err(e) = stored {
                        tracing::error!(job = %id, error = %e, "cannot store the job's result");
                    }
                    match st3.store().retain_finished_jobs(st3.limits().max_finished_jobs) {
                        Ok(dropped) => {
                            for rec in dropped.into_iter().flatten() {
                                st3.recordings().delete(&rec);
                            }
                        }
                        Err(e) => tracing::warn!(error = %e, "cannot apply the retention of finished jobs"),
                    }
                    doc
                })
                .await;
                match doc {
                    Ok(doc) => runner.succeed(doc.text),
                    Err(e) => {
                        fail_job(&st, &runner, &ApiError::Internal(format!("storing the job's result failed: {e}")))
                    }
                }
            }
            Ok(Err(e)) => fail_job(&st, &runner, &e),
            Err(e) => fail_job(&st, &runner, &ApiError::Internal(format!("the job's worker failed: {e}"))),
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
        "restart_url": format!("{location}/restart"),
        "history_url": format!("/api/history/{}", job.id()),
    });
    let mut response = (StatusCode::ACCEPTED, Json(body)).into_response();
    if let Ok(v) = HeaderValue::from_str(&location) {
        response.headers_mut().insert(header::LOCATION, v);
    }
    Ok(response)
}

fn fail_job(state: &AppState, job: &jobs::Job, e: &ApiError) {
    let problem = serde_json::to_string(&e.problem()).unwrap_or_else(|_| "{}".into());
    if let Err(err) = state.store().fail_job(job.id(), &problem) {
        tracing::error!(job = job.id(), error = %err, "cannot store the job's failure");
    }
    job.fail(e);
}

/// `POST /api/jobs/{id}/restart`: the stored request of a finished (or interrupted) job,
/// submitted again as a new job.
pub(super) async fn restart_job(State(state): State<AppState>, Path(id): Path<String>) -> Result<Response, ApiError> {
    let item = stored(&state, &id)?
        .filter(|i| i.item.kind == "job")
        .ok_or_else(|| ApiError::not_found(format!("job {id}")))?;
    if !matches!(item.item.state.as_str(), "succeeded" | "failed") {
        return Err(ApiError::Conflict {
            detail: format!("job {id} is {}: only a finished job can be restarted", item.item.state),
        });
    }
    let dto: SimulateRequestDto = serde_json::from_str(&item.request)
        .map_err(|e| ApiError::Internal(format!("the stored request of job {id} does not parse: {e}")))?;
    let req = simulate_request(dto, state.limits(), Mode::Job)?;
    submit_job(&state, req, &item.request)
}

/// A stored item by a client's id (`None` when malformed or unknown).
fn stored(state: &AppState, id: &str) -> Result<Option<crate::store::StoredItem>, ApiError> {
    if super::recordings::parse_hex128(id).is_none() {
        return Ok(None);
    }
    state.store().get(id).map_err(|e| ApiError::Internal(e.to_string()))
}

/// A stored job's status document, as `GET /api/jobs/{id}` gives a live one.
fn stored_status(item: &crate::store::StoredItem) -> String {
    let mut v = json!({
        "id": item.item.id,
        "state": item.item.state,
        "done_runs": if item.item.state == "succeeded" { item.total_runs } else { item.done_runs },
        "total_runs": item.total_runs,
        "progress": if item.item.state == "succeeded" { 1.0 } else if item.total_runs > 0 { item.done_runs as f64 / item.total_runs as f64 } else { 0.0 },
        "created_at": item.item.created_at,
        "from_store": true,
    });
    if let (Some(t), Some(obj)) = (item.finished_at, v.as_object_mut()) {
        obj.insert("finished_at".into(), json!(t));
        if let Some(err) = item.error.as_deref().and_then(|e| serde_json::from_str::<Value>(e).ok()) {
            obj.insert("error".into(), err);
        }
    }
    let mut text = v.to_string();
    if let Some(result) = &item.result {
        text.pop();
        text.push_str(",\"result\":");
        text.push_str(result);
        text.push('}');
    }
    text
}

/// `GET /api/jobs/{id}`: a live job from the registry, else a finished one from the store
/// (after a restart; `from_store: true`).
pub(super) async fn job_status(State(state): State<AppState>, Path(id): Path<String>) -> Result<Response, ApiError> {
    if let Some(job) = state.jobs().get(&id) {
        return Ok(json_text(with_signed_recording(&state, job.status().to_json())));
    }
    let item = stored(&state, &id)?
        .filter(|i| i.item.kind == "job")
        .ok_or_else(|| ApiError::not_found(format!("job {id}")))?;
    Ok(json_text(with_signed_recording(&state, stored_status(&item))))
}

/// `GET /api/jobs/{id}/events`: a live job's stream, or a stored job's final event.
pub(super) async fn job_events(State(state): State<AppState>, Path(id): Path<String>) -> Result<Response, ApiError> {
    if let Some(job) = state.jobs().get(&id) {
        return Ok(jobs::events(&job).into_response());
    }
    let item = stored(&state, &id)?
        .filter(|i| i.item.kind == "job")
        .ok_or_else(|| ApiError::not_found(format!("job {id}")))?;
    Ok(jobs::final_event(item.item.state == "succeeded", stored_status(&item)).into_response())
}

// ---------------------------------------------------------------------------------------
// History.

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct HistoryQuery {
    kind: Option<String>,
    limit: Option<usize>,
    before: Option<f64>,
}

/// `GET /api/history?kind=&limit=&before=`: newest first.
pub(super) async fn history(
    State(state): State<AppState>,
    query: Result<axum::extract::Query<HistoryQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<Response, ApiError> {
    let axum::extract::Query(q) = query.map_err(|e| ApiError::invalid("query", e.body_text()))?;
    if let Some(k) = q.kind.as_deref().filter(|k| !matches!(*k, "job" | "design")) {
        return Err(ApiError::invalid("kind", format!("kind must be \"job\" or \"design\", got {k:?}")));
    }
    let limit = q.limit.unwrap_or(50).clamp(1, 500);
    let (items, more) =
        state.store().history(q.kind.as_deref(), limit, q.before).map_err(|e| ApiError::Internal(e.to_string()))?;
    let next = if more { items.last().map(|i| i.created_at) } else { None };
    Ok(Json(json!({ "items": items, "next_before": next })).into_response())
}

/// `GET /api/history/{id}`: the request and the result of one item.
pub(super) async fn history_item(State(state): State<AppState>, Path(id): Path<String>) -> Result<Response, ApiError> {
    let item = stored(&state, &id)?.ok_or_else(|| ApiError::not_found(format!("history item {id}")))?;
    let mut text = serde_json::to_string(&item.item).map_err(|e| ApiError::Internal(e.to_string()))?;
    text.pop();
    text.push_str(",\"request\":");
    text.push_str(&item.request);
    for (key, v) in [("result", &item.result), ("error", &item.error)] {
        if let Some(v) = v {
            text.push_str(&format!(",\"{key}\":"));
            text.push_str(v);
        }
    }
    // The links of the item's own recording (from the store's column, never from the request
    // text, which is the client's), at the top level.
    if let Some(fields) = item.recording_id.as_deref().and_then(|r| signed_fields(&state, r)) {
        text.push(',');
        text.push_str(&fields);
    }
    text.push('}');
    Ok(json_text(text))
}

/// `DELETE /api/history/{id}`: the item and its recording (a running job cannot be deleted).
pub(super) async fn delete_history_item(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    if state.jobs().get(&id).is_some_and(|j| !j.status().state.is_terminal()) {
        return Err(ApiError::Conflict {
            detail: format!("job {id} is still queued or running: delete it once it has finished"),
        });
    }
    if super::recordings::parse_hex128(&id).is_none() {
        return Err(ApiError::not_found(format!("history item {id}")));
    }
    let rec = state.store().delete(&id).map_err(|e| ApiError::Internal(e.to_string()))?;
    let Some(rec) = rec else { return Err(ApiError::not_found(format!("history item {id}"))) };
    let recording_deleted = rec.as_deref().is_some_and(|r| state.recordings().delete(r));
    state.jobs().forget(&id);
    Ok(Json(json!({ "deleted": id, "recording_deleted": recording_deleted })).into_response())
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
    let stem = id.strip_suffix(".rrd").unwrap_or(&id);
    if let Ok(v) = HeaderValue::from_str(&format!("attachment; filename=\"ftsmc-{stem}.rrd\"")) {
        headers.insert(header::CONTENT_DISPOSITION, v);
    }
    Ok(response)
}
