//! The store's history: `GET /api/history`, `GET /api/history/{id}`, `DELETE /api/history/{id}`.

use super::*;

// ---------------------------------------------------------------------------------------
// History.

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(in crate::api) struct HistoryQuery {
    kind: Option<String>,
    limit: Option<usize>,
    before: Option<f64>,
}

/// `GET /api/history?kind=&limit=&before=`: newest first.
pub(in crate::api) async fn history(
    State(state): State<AppState>,
    query: Result<axum::extract::Query<HistoryQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<Response, ApiError> {
    let axum::extract::Query(q) = query.map_err(|e| ApiError::invalid("query", e.body_text()))?;
    if let Some(k) = q.kind.as_deref().filter(|k| !matches!(*k, "job" | "design")) {
        return Err(ApiError::invalid("kind", format!("kind must be \"job\" or \"design\", got {k:?}")));
    }
    let limit = q.limit.unwrap_or(50);
    if !(1..=500).contains(&limit) {
        return Err(ApiError::invalid("limit", format!("limit must be in 1..=500, got {limit}")));
    }
    let (items, more) = state.store().history(q.kind.as_deref(), limit, q.before)?;
    let next = if more { items.last().map(|i| i.created_at) } else { None };
    Ok(Json(json!({ "items": items, "next_before": next })).into_response())
}

/// `GET /api/history/{id}`: the request and the result of one item.
pub(in crate::api) async fn history_item(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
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
pub(in crate::api) async fn delete_history_item(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    if state.jobs().get(&id).is_some_and(|j| !j.status().state.is_terminal()) {
        return Err(ApiError::Conflict {
            detail: format!("job {id} is still queued or running: delete it once it has finished"),
        });
    }
    if crate::api::recordings::parse_hex128(&id).is_none() {
        return Err(ApiError::not_found(format!("history item {id}")));
    }
    let rec = state.store().delete(&id)?;
    let Some(rec) = rec else { return Err(ApiError::not_found(format!("history item {id}"))) };
    let recording_deleted = rec.as_deref().is_some_and(|r| state.recordings().delete(r));
    state.jobs().forget(&id);
    Ok(Json(json!({ "deleted": id, "recording_deleted": recording_deleted })).into_response())
}
