//! `POST /api/check`, `/api/design`, `/api/surfaces` and the exports `/api/export/cvxpy`,
//! `/api/export/yalmip`: a plant or a design request in, a (cached) design computation out.

use super::*;

// ---------------------------------------------------------------------------------------
// POST /api/check

/// `POST /api/check` body: `{ "plant": {...} }`; every other member (a whole design or
/// simulation request) is ignored.
#[derive(Debug, Deserialize)]
pub(in crate::api) struct CheckRequestDto {
    plant: PlantDto,
}

/// `POST /api/check` response.
#[derive(Debug, Serialize)]
pub(in crate::api) struct CheckResponse {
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

pub(in crate::api) async fn check(
    State(state): State<AppState>,
    ApiJson(dto): ApiJson<CheckRequestDto>,
) -> Result<Json<CheckResponse>, ApiError> {
    let plant = dto.plant.to_plant(state.limits().max_n)?;
    let response = on_pool(&state, move || {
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
pub(super) async fn design_request<T: Serialize + Send + 'static>(
    state: AppState,
    dto: DesignRequestDto,
    key: String,
    compute: fn(&DesignRequest) -> Result<T, crate::design::DesignError>,
) -> Result<Response, ApiError> {
    Ok(json_text(design_text(&state, dto, key, compute).await?))
}

/// The response document of a design request, as served (the cache's copy on a hit).
pub(super) async fn design_text<T: Serialize + Send + 'static>(
    state: &AppState,
    dto: DesignRequestDto,
    key: String,
    compute: fn(&DesignRequest) -> Result<T, crate::design::DesignError>,
) -> Result<String, ApiError> {
    if let Some(hit) = state.cache().get(&key) {
        return Ok(hit);
    }
    let req = DesignRequest::from_dto(dto, state.limits().max_n)?;
    let out = on_pool(state, move || compute(&req)).await??;
    cache_text(state, key, &out)
}

pub(in crate::api) async fn surfaces(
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
pub(in crate::api) async fn design(
    State(state): State<AppState>,
    Keyed(dto, key): Keyed<DesignRequestDto>,
) -> Result<Response, ApiError> {
    if !dto.keep {
        return design_request(state, dto, key, crate::design::design).await;
    }
    let name = dto.name.clone();
    let request =
        serde_json::to_string(&dto).map_err(|e| ApiError::Internal(format!("serialising the request: {e}")))?;
    let text = design_text(&state, dto, key, crate::design::design).await?;
    let mut report: Value =
        serde_json::from_str(&text).map_err(|e| ApiError::Internal(format!("reading a report back: {e}")))?;
    // A design id has the form of every other id (32 hex digits).
    let id = crate::api::recordings::RecordingId::random().map_err(|e| ApiError::Internal(e.to_string()))?.to_string();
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
pub(in crate::api) async fn export_cvxpy(
    state: State<AppState>,
    body: ApiJson<DesignRequestDto>,
) -> Result<Response, ApiError> {
    export(state, body, crate::export::Format::Cvxpy).await
}

/// `POST /api/export/yalmip`: the design's LMIs as a stand-alone YALMIP script.
pub(in crate::api) async fn export_yalmip(
    state: State<AppState>,
    body: ApiJson<DesignRequestDto>,
) -> Result<Response, ApiError> {
    export(state, body, crate::export::Format::Yalmip).await
}

/// Design (never from the cache: the export needs the solved problems, which the cached
/// document does not hold), then write every LMI as a script ([`crate::export`]). `keep` is
/// ignored: an export keeps nothing.
pub(super) async fn export(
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
