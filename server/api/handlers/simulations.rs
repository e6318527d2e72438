//! `POST /api/simulate` (a small batch, synchronously) and the jobs: `POST /api/jobs`,
//! `GET /api/jobs/{id}`, its event stream, and `POST /api/jobs/{id}/restart`.

use super::*;

// ---------------------------------------------------------------------------------------
// The simulation run shared by the synchronous endpoint and the jobs.

/// Whether a batch is for the synchronous endpoint or for a job.
#[derive(Clone, Copy, PartialEq, Eq)]
pub(super) enum Mode {
    Sync,
    Job,
}

pub(super) fn simulate_request(
    dto: SimulateRequestDto,
    limits: &Limits,
    mode: Mode,
) -> Result<SimulateRequest, ApiError> {
    let req = SimulateRequest::from_dto(dto, limits.max_n)?;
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

/// Simulate, store the recording, and build the result document (JSON text): the
/// simulator's outcome with `recording` set to the download URL and `recording_id` added.
/// Runs after the first [`Limits::max_traced_runs`] keep their metrics but no traces.
/// `for_job`: the recording is owned by the job about to be stored
/// (outside the recording directory's own retention, see [`crate::api::recordings`]).
pub(super) fn run_simulation(
    state: &AppState,
    for_job: bool,
    req: &SimulateRequest,
    progress: &(dyn Fn(BatchProgress) + Sync),
) -> Result<SimulationDoc, ApiError> {
    let mut outcome = sim::simulate(req, progress)?;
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

/// The result document of a batch merged on Slurm ([`crate::slurm::run_on_slurm`]), as
/// [`run_simulation`] builds it for a local batch: the merged recording stored (owned by the
/// job), `recording` its URL, `recording_id` added, traces kept for the first
/// [`Limits::max_traced_runs`] runs only.
pub(super) fn slurm_doc(state: &AppState, out: &crate::slurm::SlurmOutput) -> Result<SimulationDoc, ApiError> {
    let bytes = std::fs::read(&out.recording)
        .map_err(|e| ApiError::Cluster { detail: format!("the merged recording {}: {e}", out.recording.display()) })?;
    let id = state.recordings().store_bytes(true, &bytes).map_err(|e| ApiError::Internal(e.to_string()))?;
    drop(bytes);
    let mut v: Value = serde_json::from_str(&out.result_json).map_err(|e| ApiError::Cluster {
        detail: format!("the merged result of Slurm job {} is not JSON: {e}", out.array_job),
    })?;
    let keep = state.limits().max_traced_runs;
    let total = v["runs"].as_array().map_or(0, Vec::len);
    if total > keep {
        if let Some(runs) = v["runs"].as_array_mut() {
            for run in runs.iter_mut().skip(keep) {
                let stride = run["traces"]["stride"].clone();
                run["traces"] =
                    json!({"stride": stride, "t": [], "x": [], "sigma": [], "u": [], "e_norm": [], "eta": []});
            }
        }
        if let Some(w) = v["warnings"].as_array_mut() {
            w.push(json!(format!(
                "traces are included for the first {keep} of {total} runs only (every run's metrics are; the recording has the first simulation.record_runs runs)"
            )));
        }
    }
    v["recording"] = json!(format!("/api/recordings/{id}"));
    let sm = &v["summary"];
    let summary = json!({
        "runs": sm["runs"],
        "diverged": sm["diverged"],
        "outside_theory": sm["outside_theory"],
        "reached_fraction": sm["reached_fraction"],
    });
    let valid = v["design"]["valid"].as_bool();
    let mut text =
        serde_json::to_string(&v).map_err(|e| ApiError::Internal(format!("cannot serialise the result: {e}")))?;
    if text.starts_with('{') {
        text.insert_str(1, &format!("\"recording_id\":\"{id}\","));
    }
    Ok(SimulationDoc { text, recording_id: id.to_string(), valid, summary })
}

/// With a token in force, a result document's recording also gets a short-lived signed link
/// (`recording_signed_url`, to its `.rrd` path, [`crate::api::auth::Access::sign`]) and so does the
/// viewer's page (`viewer_signed_url`), made fresh for each response: the
/// page's download link (a plain `<a href>`, which cannot send the Bearer header) and any link
/// a user shares then carry no token. `text` holds `"recording_id":"<id>"` (from
/// [`run_simulation`]); without a token the text is returned as it is.
pub(super) fn with_signed_recording(state: &AppState, text: String) -> String {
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

// ---------------------------------------------------------------------------------------
// POST /api/simulate, jobs

pub(in crate::api) async fn simulate(
    State(state): State<AppState>,
    ApiJson(dto): ApiJson<SimulateRequestDto>,
) -> Result<Response, ApiError> {
    let req = simulate_request(dto, state.limits(), Mode::Sync)?;
    let st = state.clone();
    let doc = on_cpu(&state, move || run_simulation(&st, false, &req, &|_| {})).await??;
    Ok(json_text(with_signed_recording(&state, doc.text)))
}

pub(in crate::api) async fn create_job(
    State(state): State<AppState>,
    WithBody(dto, body): WithBody<SimulateRequestDto>,
) -> Result<Response, ApiError> {
    let req = simulate_request(dto, state.limits(), Mode::Job)?;
    submit_job(&state, req, &body)
}

/// Queue `req` as a job (its request text `body` kept in the store), run it on a CPU slot in
/// the batch pool, and answer 202 with its URLs. The store follows the job: queued, running,
/// then succeeded (result, recording, verdict) or failed (the problem), each one transaction.
pub(super) fn submit_job(state: &AppState, req: SimulateRequest, body: &str) -> Result<Response, ApiError> {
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
    let body = body.to_owned();
    tokio::spawn(async move {
        let result = match st.executor().clone() {
            crate::api::Executor::Local => {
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
                tokio::task::spawn_blocking(move || {
                    let _permit = permit;
                    let report = |p: BatchProgress| worker.set_progress(p.done_runs);
                    st2.in_batch_pool(|| run_simulation(&st2, true, &req, &report))
                })
                .await
            }
            // The cluster does the work: no CPU slot here, only a thread that waits for it.
            crate::api::Executor::Slurm(exec) => {
                runner.set_running();
                if let Err(e) = st.store().set_running(runner.id()) {
                    tracing::warn!(job = runner.id(), error = %e, "cannot record that the job runs");
                }
                let worker = runner.clone();
                let st2 = st.clone();
                let total = req.simulation.total_runs();
                tokio::task::spawn_blocking(move || {
                    let dir = st2.data_dir().join("slurm").join(worker.id());
                    let out = crate::slurm::run_on_slurm(&exec, &body, total, &dir, &|done| worker.set_progress(done))?;
                    let doc = slurm_doc(&st2, &out)?;
                    // The shards, the logs and the merged files are in the job's result and
                    // recording now; a failed job's directory is kept for its logs.
                    if let Err(e) = std::fs::remove_dir_all(&dir) {
                        tracing::warn!(job = worker.id(), error = %e, "cannot remove the Slurm work directory");
                    }
                    Ok::<SimulationDoc, ApiError>(doc)
                })
                .await
            }
        };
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
        "events_url": state.access().sign(&format!("{location}/events"), crate::api::auth::SIGNED_LINK_TTL)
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

pub(super) fn fail_job(state: &AppState, job: &jobs::Job, e: &ApiError) {
    // A job's failure is never an HTTP response, so the studio's own faults are logged here,
    // under the reference the stored problem gives the client.
    if e.status().is_server_error() {
        tracing::error!(job = job.id(), error = %e, reference = %e.reference(), "a job failed");
    }
    let problem = serde_json::to_string(&e.problem()).unwrap_or_else(|_| "{}".into());
    if let Err(err) = state.store().fail_job(job.id(), &problem) {
        tracing::error!(job = job.id(), error = %err, "cannot store the job's failure");
    }
    job.fail(e);
}

/// `POST /api/jobs/{id}/restart`: the stored request of a finished (or interrupted) job,
/// submitted again as a new job.
pub(in crate::api) async fn restart_job(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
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
pub(super) fn stored(state: &AppState, id: &str) -> Result<Option<crate::store::StoredItem>, ApiError> {
    if crate::api::recordings::parse_hex128(id).is_none() {
        return Ok(None);
    }
    Ok(state.store().get(id)?)
}

/// A stored job's status document, as `GET /api/jobs/{id}` gives a live one.
pub(super) fn stored_status(item: &crate::store::StoredItem) -> String {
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
pub(in crate::api) async fn job_status(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    if let Some(job) = state.jobs().get(&id) {
        return Ok(json_text(with_signed_recording(&state, job.status().to_json())));
    }
    let item = stored(&state, &id)?
        .filter(|i| i.item.kind == "job")
        .ok_or_else(|| ApiError::not_found(format!("job {id}")))?;
    Ok(json_text(with_signed_recording(&state, stored_status(&item))))
}

/// `GET /api/jobs/{id}/events`: a live job's stream, or a stored job's final event.
pub(in crate::api) async fn job_events(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    if let Some(job) = state.jobs().get(&id) {
        return Ok(jobs::events(&job).into_response());
    }
    let item = stored(&state, &id)?
        .filter(|i| i.item.kind == "job")
        .ok_or_else(|| ApiError::not_found(format!("job {id}")))?;
    Ok(jobs::final_event(item.item.state == "succeeded", stored_status(&item)).into_response())
}
