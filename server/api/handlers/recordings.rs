//! `GET /api/recordings/{id}` (and its `.rrd` alias): a recording file as an attachment.

use super::*;

// ---------------------------------------------------------------------------------------
// GET /api/recordings/{id}

pub(in crate::api) async fn recording(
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
