//! The request handlers. Each one validates its input completely (422 with the field path)
//! before any CPU-heavy work, which then runs on the blocking pool behind the CPU semaphore.
//!
//! One file per resource: [`meta`], [`designs`], [`certificates`], [`simulations`], [`history`],
//! [`recordings`]; this module holds what they share (the JSON extractors, the response cache
//! helpers, the CPU slots, the simulation run and its signed links).

mod certificates;
mod designs;
mod history;
mod meta;
mod recordings;
mod simulations;

pub(super) use certificates::*;
pub(super) use designs::*;
pub(super) use history::*;
pub(super) use meta::*;
pub(super) use recordings::*;
pub(super) use simulations::*;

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

use crate::api::error::ApiError;
use crate::api::jobs;
use crate::api::{AppState, Limits};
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

/// A JSON body like [`ApiJson`] plus its response-cache key ([`crate::api::cache::key`]: the
/// route and the canonical request).
pub(super) struct Keyed<T>(pub T, pub String);

impl<T: DeserializeOwned> FromRequest<AppState> for Keyed<T> {
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &AppState) -> Result<Self, Self::Rejection> {
        let route = req.uri().path().to_owned();
        let (v, bytes) = read_json(req, state).await?;
        let key = crate::api::cache::key(&route, &bytes).unwrap_or_default();
        Ok(Keyed(v, key))
    }
}

/// Serialise a computed response, keep it in the cache under `key`, answer with it
/// (`"cached": false`).
fn cache_and_respond<T: Serialize>(state: &AppState, key: String, body: &T) -> Result<Response, ApiError> {
    Ok(json_text(cache_text(state, key, body)?))
}

/// Serialise a computed response (once, straight to its JSON text) and keep it in the cache
/// under `key`: the document as served.
fn cache_text<T: Serialize>(state: &AppState, key: String, body: &T) -> Result<String, ApiError> {
    let text = serde_json::to_string(body).map_err(|e| ApiError::Internal(format!("serialising a response: {e}")))?;
    Ok(state.cache().insert(key, text))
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

/// [`on_cpu`] for a pure computation (no I/O, no waiting on another thread): `f` runs on
/// rayon's pool itself — where the parallel parts of every design, chart and scan run anyway
/// — instead of on a blocking thread that would hand it to the pool and wait for it. Two
/// thread hand-offs fewer per request (each a wake-up of a sleeping thread), and at most the
/// pool's threads busy. A panic in `f` is an internal error (500), as in [`on_cpu`].
async fn on_pool<T: Send + 'static>(state: &AppState, f: impl FnOnce() -> T + Send + 'static) -> Result<T, ApiError> {
    let permit = tokio::time::timeout(state.limits().queue_wait, state.cpu().acquire_owned())
        .await
        .map_err(|_| ApiError::Busy)?
        .map_err(|_| ApiError::Internal("the CPU semaphore was closed".into()))?;
    let (tx, rx) = tokio::sync::oneshot::channel();
    rayon::spawn(move || {
        // A panic must not reach rayon's handler (which aborts the process). The slot is
        // free before the answer is sent, so the next request can take it at once.
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
        drop(permit);
        let _ = tx.send(r);
    });
    match rx.await {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(panic)) => {
            let what = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "a panic".into());
            Err(ApiError::Internal(format!("a worker failed: {what}")))
        }
        Err(_) => Err(ApiError::Internal("a worker failed: its result was lost".into())),
    }
}

// ---------------------------------------------------------------------------------------
// Validation shared by the endpoints, and the signed links of a result.

fn check_dims(field: &str, m: &DMatrix<f64>, max_n: usize) -> Result<(), ApiError> {
    Ok(check_size(field, m, max_n)?)
}

/// `"recording_signed_url":…,"viewer_signed_url":…` for recording `id` (a checked 32-hex id:
/// nothing else is ever signed), or `None` without a token in force.
fn signed_fields(state: &AppState, id: &str) -> Option<String> {
    crate::api::recordings::parse_hex128(id)?;
    // The `.rrd` form of the path: the Rerun web viewer opens only URLs ending in `.rrd`.
    let ttl = crate::api::auth::SIGNED_LINK_TTL;
    let link = state.access().sign(&format!("/api/recordings/{id}.rrd"), ttl)?;
    let viewer = state.access().sign("/viewer/", ttl)?;
    Some(format!("\"recording_signed_url\":\"{link}\",\"viewer_signed_url\":\"{viewer}\""))
}

/// A JSON text as a 200 response.
fn json_text(text: String) -> Response {
    ([(header::CONTENT_TYPE, HeaderValue::from_static("application/json"))], text).into_response()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state() -> (AppState, tempfile::TempDir) {
        let dir = tempfile::tempdir().expect("temp dir");
        let st = AppState::new(dir.path().join("data"), dir.path().join("web"), Limits::default()).expect("state");
        (st, dir)
    }

    /// A computation on the pool returns its value; one that panics is a 500 that names the
    /// panic, and the server (and the pool) carry on.
    #[tokio::test]
    async fn a_panic_on_the_pool_is_an_internal_error() {
        let (st, _dir) = state();
        assert_eq!(on_pool(&st, || rayon::join(|| 2, || 3)).await.expect("value"), (2, 3));
        match on_pool(&st, || -> u32 { panic!("boom") }).await {
            Err(ApiError::Internal(msg)) => assert!(msg.contains("boom"), "{msg}"),
            other => panic!("expected an internal error, got {other:?}"),
        }
        assert_eq!(on_pool(&st, || 7).await.expect("the pool still works"), 7);
        assert_eq!(st.cpu().available_permits(), st.limits().cpu_slots.max(1), "every permit returned");
    }
}
