//! Background simulation jobs: the registry, their progress and their server-sent events.
//!
//! A job is created by `POST /api/jobs` (after its request has been fully validated), waits
//! for a CPU slot, runs, and ends `succeeded` (with the same result document
//! `POST /api/simulate` returns) or `failed` (with a problem document). Its status is a
//! [`tokio::sync::watch`] value: `GET /api/jobs/{id}` reads it, and `GET /api/jobs/{id}/events`
//! streams every change as an SSE `progress` event (numbered with `id:`; the run count never
//! decreases, so events arrive in order), then one final `done` or `failed` event, then ends.
//!
//! At most `max_active` jobs are queued or running (more → 429); at most `max_finished`
//! finished jobs are kept, the oldest forgotten first.

use std::collections::VecDeque;
use std::convert::Infallible;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use axum::response::sse::{Event, KeepAlive, Sse};
use futures_util::Stream;
use serde::Serialize;
use tokio::sync::watch;

use super::error::{ApiError, Problem};
use super::recordings::parse_hex128;

/// Where a job is in its life.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum JobState {
    /// Waiting for a CPU slot.
    Queued,
    /// Running.
    Running,
    /// Finished with a result.
    Succeeded,
    /// Finished with an error.
    Failed,
}

impl JobState {
    /// `succeeded` or `failed`.
    pub fn is_terminal(self) -> bool {
        matches!(self, JobState::Succeeded | JobState::Failed)
    }
}

/// The status of a job, as `GET /api/jobs/{id}` returns it.
#[derive(Debug, Clone, Serialize)]
pub struct JobStatus {
    /// The job id (32 hex digits).
    pub id: String,
    /// State.
    pub state: JobState,
    /// Runs finished.
    pub done_runs: usize,
    /// Runs in the batch.
    pub total_runs: usize,
    /// done_runs / total_runs (1 when finished).
    pub progress: f64,
    /// Creation time, seconds since the Unix epoch.
    pub created_at: f64,
    /// Seconds from start of running to the end (or to now), if it has started.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub elapsed_secs: Option<f64>,
    /// The result (as `POST /api/simulate` returns it, JSON text) once succeeded; spliced
    /// into the document by [`JobStatus::to_json`] (kept as text: a large batch's result is
    /// several times smaller than as a `serde_json::Value`).
    #[serde(skip)]
    pub result: Option<Arc<str>>,
    /// The problem once failed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<Problem>,
}

/// One progress event (`event: progress` on the SSE stream).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ProgressEvent {
    /// State.
    pub state: JobState,
    /// Runs finished.
    pub done_runs: usize,
    /// Runs in the batch.
    pub total_runs: usize,
    /// done_runs / total_runs.
    pub progress: f64,
}

impl JobStatus {
    /// The status as JSON, with `result` when there is one.
    pub fn to_json(&self) -> String {
        let mut out = serde_json::to_string(self).unwrap_or_else(|_| "{}".to_owned());
        if let Some(result) = &self.result
            && out.ends_with('}')
        {
            out.pop();
            out.push_str(if out.len() > 1 { ",\"result\":" } else { "\"result\":" });
            out.push_str(result);
            out.push('}');
        }
        out
    }
}

fn now_secs() -> f64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64())
}

/// One job.
#[derive(Debug)]
pub struct Job {
    id: String,
    tx: watch::Sender<JobStatus>,
    started: Mutex<Option<std::time::Instant>>,
}

impl Job {
    /// The id.
    pub fn id(&self) -> &str {
        &self.id
    }

    /// The current status.
    pub fn status(&self) -> JobStatus {
        let mut s = self.tx.borrow().clone();
        if !s.state.is_terminal()
            && let Some(t0) = *self.started.lock().unwrap_or_else(PoisonError::into_inner)
        {
            s.elapsed_secs = Some(t0.elapsed().as_secs_f64());
        }
        s
    }

    /// A receiver of status changes.
    pub fn subscribe(&self) -> watch::Receiver<JobStatus> {
        self.tx.subscribe()
    }

    /// Mark as running.
    pub fn set_running(&self) {
        *self.started.lock().unwrap_or_else(PoisonError::into_inner) = Some(std::time::Instant::now());
        self.tx.send_modify(|s| s.state = JobState::Running);
    }

    /// Record that `done` runs of the batch have finished (never moves backwards).
    pub fn set_progress(&self, done: usize) {
        self.tx.send_if_modified(|s| {
            if done > s.done_runs && !s.state.is_terminal() {
                s.done_runs = done.min(s.total_runs);
                s.progress = fraction(s.done_runs, s.total_runs);
                true
            } else {
                false
            }
        });
    }

    fn elapsed(&self) -> Option<f64> {
        self.started.lock().unwrap_or_else(PoisonError::into_inner).map(|t| t.elapsed().as_secs_f64())
    }

    /// Finish with a result.
    pub fn succeed(&self, result: String) {
        let elapsed = self.elapsed();
        self.tx.send_modify(|s| {
            s.state = JobState::Succeeded;
            s.done_runs = s.total_runs;
            s.progress = 1.0;
            s.elapsed_secs = elapsed;
            s.result = Some(Arc::from(result));
        });
    }

    /// Finish with an error.
    pub fn fail(&self, error: &ApiError) {
        let elapsed = self.elapsed();
        let problem = error.problem();
        self.tx.send_modify(|s| {
            s.state = JobState::Failed;
            s.elapsed_secs = elapsed;
            s.error = Some(problem);
        });
    }
}

fn fraction(done: usize, total: usize) -> f64 {
    if total == 0 { 1.0 } else { done as f64 / total as f64 }
}

/// All jobs of this server.
#[derive(Debug)]
pub struct JobRegistry {
    jobs: Mutex<VecDeque<Arc<Job>>>,
    max_active: usize,
    max_finished: usize,
}

impl JobRegistry {
    /// A registry admitting `max_active` queued or running jobs and keeping `max_finished`
    /// finished ones.
    pub fn new(max_active: usize, max_finished: usize) -> Self {
        Self { jobs: Mutex::new(VecDeque::new()), max_active: max_active.max(1), max_finished }
    }

    /// Register a new queued job of `total_runs` runs, or 429 if too many are active.
    pub fn create(&self, total_runs: usize) -> Result<Arc<Job>, ApiError> {
        let id = super::recordings::RecordingId::random().map_err(|e| ApiError::Internal(e.to_string()))?.to_string();
        let mut jobs = self.jobs.lock().unwrap_or_else(PoisonError::into_inner);
        let active = jobs.iter().filter(|j| !j.tx.borrow().state.is_terminal()).count();
        if active >= self.max_active {
            return Err(ApiError::TooManyJobs { queued: active, limit: self.max_active });
        }
        let status = JobStatus {
            id: id.clone(),
            state: JobState::Queued,
            done_runs: 0,
            total_runs,
            progress: 0.0,
            created_at: now_secs(),
            elapsed_secs: None,
            result: None,
            error: None,
        };
        let (tx, _rx) = watch::channel(status);
        let job = Arc::new(Job { id, tx, started: Mutex::new(None) });
        jobs.push_back(job.clone());
        // Forget the oldest finished jobs beyond the limit.
        let mut finished = jobs.iter().filter(|j| j.tx.borrow().state.is_terminal()).count();
        while finished > self.max_finished {
            let Some(pos) = jobs.iter().position(|j| j.tx.borrow().state.is_terminal()) else { break };
            jobs.remove(pos);
            finished -= 1;
        }
        Ok(job)
    }

    /// Look up a job by the id a client sent (`None` if malformed or unknown).
    pub fn get(&self, raw_id: &str) -> Option<Arc<Job>> {
        parse_hex128(raw_id)?;
        let jobs = self.jobs.lock().unwrap_or_else(PoisonError::into_inner);
        jobs.iter().find(|j| j.id == raw_id).cloned()
    }

    /// Forget a finished job (history's delete).
    pub fn forget(&self, raw_id: &str) {
        let mut jobs = self.jobs.lock().unwrap_or_else(PoisonError::into_inner);
        jobs.retain(|j| j.id != raw_id || !j.tx.borrow().state.is_terminal());
    }

    /// (queued, running) counts.
    pub fn counts(&self) -> (usize, usize) {
        let jobs = self.jobs.lock().unwrap_or_else(PoisonError::into_inner);
        let mut q = 0;
        let mut r = 0;
        for j in jobs.iter() {
            match j.tx.borrow().state {
                JobState::Queued => q += 1,
                JobState::Running => r += 1,
                _ => {}
            }
        }
        (q, r)
    }
}

fn progress_of(s: &JobStatus) -> ProgressEvent {
    ProgressEvent { state: s.state, done_runs: s.done_runs, total_runs: s.total_runs, progress: s.progress }
}

/// The SSE stream of a job: the current status as a `progress` event, one `progress` event
/// per change, then a final `done` (data: the job status with its result) or `failed`
/// (data: the job status with its problem) event, then the end of the stream.
pub fn events(job: &Job) -> Sse<impl Stream<Item = Result<Event, Infallible>> + use<>> {
    let rx = job.subscribe();
    let stream = futures_util::stream::unfold((rx, 0u64, false), |(mut rx, seq, finished)| async move {
        if finished {
            return None;
        }
        if seq > 0 && rx.changed().await.is_err() {
            // The job was forgotten; report what we last saw and end.
            let s = rx.borrow().clone();
            let ev = Event::default().event("failed").id(seq.to_string()).data(s.to_json());
            return Some((Ok(ev), (rx, seq + 1, true)));
        }
        let s = rx.borrow_and_update().clone();
        let terminal = s.state.is_terminal();
        let (name, data) = if terminal {
            (if s.state == JobState::Succeeded { "done" } else { "failed" }, Ok(s.to_json()))
        } else {
            ("progress", serde_json::to_string(&progress_of(&s)))
        };
        let ev = Event::default().event(name).id(seq.to_string()).data(data.unwrap_or_else(|_| "{}".to_owned()));
        Some((Ok(ev), (rx, seq + 1, terminal)))
    });
    Sse::new(stream).keep_alive(KeepAlive::new().interval(Duration::from_secs(15)))
}

/// The stream of a job known only from the store (finished before a restart): its one final
/// `done` or `failed` event.
pub fn final_event(succeeded: bool, status_json: String) -> Sse<impl Stream<Item = Result<Event, Infallible>> + use<>> {
    let ev = Event::default().event(if succeeded { "done" } else { "failed" }).id("0").data(status_json);
    Sse::new(futures_util::stream::iter([Ok(ev)]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn registry_limits_active_jobs_and_forgets_the_oldest_finished() {
        let reg = JobRegistry::new(2, 1);
        let a = reg.create(3).unwrap();
        let b = reg.create(3).unwrap();
        assert!(matches!(reg.create(3), Err(ApiError::TooManyJobs { queued: 2, limit: 2 })));
        a.set_running();
        a.set_progress(2);
        a.set_progress(1); // never backwards
        assert_eq!(a.status().done_runs, 2);
        assert!((a.status().progress - 2.0 / 3.0).abs() < 1e-12);
        a.succeed(r#"{"ok":true}"#.to_owned());
        assert_eq!(a.status().progress, 1.0);
        let doc: serde_json::Value = serde_json::from_str(&a.status().to_json()).unwrap();
        assert_eq!(doc["result"]["ok"], true);
        assert_eq!(doc["state"], "succeeded");
        b.fail(&ApiError::invalid("x", "bad"));
        assert_eq!(b.status().error.unwrap().field.as_deref(), Some("x"));
        let c = reg.create(1).unwrap();
        // Only one finished job is remembered: a (the oldest) is forgotten.
        assert!(reg.get(a.id()).is_none());
        assert!(reg.get(b.id()).is_some());
        assert!(reg.get(c.id()).is_some());
        assert!(reg.get("nope").is_none());
        assert_eq!(reg.counts(), (1, 0));
    }
}
