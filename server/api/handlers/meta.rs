//! `GET /api/health`, `/api/examples`, `/api/openapi.json`, and the API's answers to an unknown
//! path or method.

use super::*;

// ---------------------------------------------------------------------------------------
// GET endpoints.

pub(in crate::api) async fn health(State(state): State<AppState>) -> Json<Value> {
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
            crate::api::auth::Access::Open => "open (loopback)",
            crate::api::auth::Access::Anonymous => "anonymous",
            crate::api::auth::Access::Tokens(_) => "tokens",
        },
        "warnings": match state.access() {
            crate::api::auth::Access::Anonymous => vec![crate::api::ANONYMOUS_WARNING],
            _ => Vec::new(),
        },
    }))
}

pub(super) fn limits_json(l: &Limits) -> Value {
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

pub(in crate::api) async fn examples(State(state): State<AppState>) -> Json<Vec<crate::api::ExampleEntry>> {
    Json(state.examples().to_vec())
}

pub(in crate::api) async fn openapi() -> Response {
    let mut r = Json(crate::api::openapi::document()).into_response();
    r.headers_mut().insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    r
}

pub(in crate::api) async fn api_not_found(OriginalUri(uri): OriginalUri) -> ApiError {
    ApiError::not_found(format!("route {}", uri.path()))
}

pub(in crate::api) async fn method_not_allowed() -> ApiError {
    ApiError::MethodNotAllowed
}
