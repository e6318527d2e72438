//! The one place where failures become HTTP responses.
//!
//! Every error the API can return is an [`ApiError`], rendered as an RFC 9457
//! `application/problem+json` document:
//!
//! ```json
//! { "type": "urn:ftsmc-studio:problem:invalid-value", "title": "Invalid value",
//!   "status": 422, "detail": "plant.B: expected a 3×1 (n×m) matrix, got 2×1",
//!   "field": "plant.B" }
//! ```
//!
//! | variant | status | when |
//! |---|---|---|
//! | [`ApiError::MalformedJson`] | 400 | the body is not JSON |
//! | [`ApiError::Unauthorized`] | 401 | a token is in force and the request has none, a wrong one, or a bad / expired signed link |
//! | [`ApiError::Forbidden`] | 403 | the read-only token on a method that needs the full token |
//! | [`ApiError::PayloadTooLarge`] | 413 | the body exceeds [`super::Limits::max_body_bytes`] |
//! | [`ApiError::UnsupportedMediaType`] | 415 | no `Content-Type: application/json` |
//! | [`ApiError::Invalid`] | 422 | JSON of the wrong shape, or values out of range (with the field path) |
//! | [`ApiError::NotFound`] | 404 | unknown job, recording or route |
//! | [`ApiError::MethodNotAllowed`] | 405 | a known path with the wrong method |
//! | [`ApiError::Conflict`] | 409 | the job is in the wrong state for this (restart an unfinished job, delete a running one) |
//! | [`ApiError::TooManyJobs`] | 429 | the job queue is full |
//! | [`ApiError::Busy`] | 503 | no CPU slot became free in time |
//! | [`ApiError::Timeout`] | 503 | the request time limit passed |
//! | [`ApiError::Internal`] | 500 | a genuine fault of the server (a panic in a worker, a disk error) |
//! | [`ApiError::Cluster`] | 502 | `serve --executor slurm`: Slurm refused the job, a task or the merge failed, or it timed out (a job's stored problem) |
//!
//! Input never reaches `Internal`: every rejection of input maps to a 4xx above.

use axum::Json;
use axum::extract::rejection::PathRejection;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};

/// The media type of every error body.
pub const PROBLEM_JSON: &str = "application/problem+json";

/// An RFC 9457 problem document (the body of every error response).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Problem {
    /// A URI identifying the problem type (`urn:ftsmc-studio:problem:…`).
    #[serde(rename = "type")]
    pub kind: String,
    /// Short, human-readable summary of the problem type.
    pub title: String,
    /// The HTTP status code.
    pub status: u16,
    /// What happened in this occurrence, and what to do about it.
    pub detail: String,
    /// JSON path of the request field the problem concerns (`plant.B`,
    /// `simulation.scenarios[0].seed`), when there is one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
}

/// Every failure the API reports. See the module documentation for the status of each.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ApiError {
    /// The body could not be parsed as JSON at all.
    #[error("{detail}")]
    MalformedJson {
        /// Parser message (with line and column).
        detail: String,
    },
    /// No valid credentials ([`super::auth`]).
    #[error("{detail}")]
    Unauthorized {
        /// Why, and what to send.
        detail: String,
    },
    /// The caller's role may not do this ([`super::auth`]).
    #[error("{detail}")]
    Forbidden {
        /// What was refused.
        detail: String,
    },
    /// The body exceeds the size limit.
    #[error("the request body exceeds the limit of {limit} bytes")]
    PayloadTooLarge {
        /// The limit in bytes.
        limit: usize,
    },
    /// The request did not declare a JSON body.
    #[error("expected a request with `Content-Type: application/json`")]
    UnsupportedMediaType,
    /// A field has a wrong type or an invalid value.
    #[error("{detail}")]
    Invalid {
        /// JSON path of the field (empty for the body as a whole).
        field: String,
        /// What is wrong and what to do.
        detail: String,
    },
    /// No such job, recording or route.
    #[error("{what} was not found")]
    NotFound {
        /// What was looked for.
        what: String,
    },
    /// The path exists but not with this method.
    #[error("method not allowed on this path")]
    MethodNotAllowed,
    /// The job's state does not allow this now.
    #[error("{detail}")]
    Conflict {
        /// What, and when it will be possible.
        detail: String,
    },
    /// The job queue is full.
    #[error("{queued} jobs are already queued or running (limit {limit}); retry when one has finished")]
    TooManyJobs {
        /// Jobs queued or running.
        queued: usize,
        /// The limit.
        limit: usize,
    },
    /// Every CPU slot stayed busy for the whole wait.
    #[error("the server is busy with other computations; retry in a few seconds")]
    Busy,
    /// The request time limit passed before a result was ready.
    #[error("the request did not finish within the time limit of {secs} s; submit large batches with POST /api/jobs")]
    Timeout {
        /// The limit in seconds.
        secs: u64,
    },
    /// A fault of the server itself, never of the input. Its text is for the server's log
    /// only: the response says that the fault is the studio's and gives a reference to the
    /// log line ([`ApiError::problem`]), never the internal message.
    #[error("internal error: {0}")]
    Internal(String),
    /// The cluster a job was sent to (`serve --executor slurm`) did not return its result.
    #[error("{detail}")]
    Cluster {
        /// What Slurm said (job id, state, log file).
        detail: String,
    },
}

impl ApiError {
    /// A 422 for `field` with `detail`.
    pub fn invalid(field: impl Into<String>, detail: impl Into<String>) -> Self {
        ApiError::Invalid { field: field.into(), detail: detail.into() }
    }

    /// A 404 for `what`.
    pub fn not_found(what: impl Into<String>) -> Self {
        ApiError::NotFound { what: what.into() }
    }

    /// The HTTP status of this error.
    pub fn status(&self) -> StatusCode {
        match self {
            ApiError::MalformedJson { .. } => StatusCode::BAD_REQUEST,
            ApiError::Unauthorized { .. } => StatusCode::UNAUTHORIZED,
            ApiError::Forbidden { .. } => StatusCode::FORBIDDEN,
            ApiError::PayloadTooLarge { .. } => StatusCode::PAYLOAD_TOO_LARGE,
            ApiError::UnsupportedMediaType => StatusCode::UNSUPPORTED_MEDIA_TYPE,
            ApiError::Invalid { .. } => StatusCode::UNPROCESSABLE_ENTITY,
            ApiError::NotFound { .. } => StatusCode::NOT_FOUND,
            ApiError::MethodNotAllowed => StatusCode::METHOD_NOT_ALLOWED,
            ApiError::Conflict { .. } => StatusCode::CONFLICT,
            ApiError::TooManyJobs { .. } => StatusCode::TOO_MANY_REQUESTS,
            ApiError::Busy | ApiError::Timeout { .. } => StatusCode::SERVICE_UNAVAILABLE,
            ApiError::Internal(_) => StatusCode::INTERNAL_SERVER_ERROR,
            ApiError::Cluster { .. } => StatusCode::BAD_GATEWAY,
        }
    }

    fn slug_and_title(&self) -> (&'static str, &'static str) {
        match self {
            ApiError::MalformedJson { .. } => ("malformed-json", "Malformed JSON"),
            ApiError::Unauthorized { .. } => ("unauthorized", "Unauthorized"),
            ApiError::Forbidden { .. } => ("forbidden", "Forbidden"),
            ApiError::PayloadTooLarge { .. } => ("payload-too-large", "Request body too large"),
            ApiError::UnsupportedMediaType => ("unsupported-media-type", "Unsupported media type"),
            ApiError::Invalid { .. } => ("invalid-value", "Invalid value"),
            ApiError::NotFound { .. } => ("not-found", "Not found"),
            ApiError::MethodNotAllowed => ("method-not-allowed", "Method not allowed"),
            ApiError::Conflict { .. } => ("conflict", "Conflict"),
            ApiError::TooManyJobs { .. } => ("too-many-jobs", "Too many jobs"),
            ApiError::Busy => ("busy", "Server busy"),
            ApiError::Timeout { .. } => ("timeout", "Request time limit exceeded"),
            ApiError::Internal(_) => ("internal", "Internal server error"),
            ApiError::Cluster { .. } => ("cluster", "The cluster did not return the result"),
        }
    }

    /// The problem document of this error.
    pub fn problem(&self) -> Problem {
        let (slug, title) = self.slug_and_title();
        let field = match self {
            ApiError::Invalid { field, .. } if !field.is_empty() => Some(field.clone()),
            _ => None,
        };
        let detail = match self {
            ApiError::Internal(_) => format!(
                "the studio failed while answering; nothing is wrong with the request. The cause is in the server's log under reference {}",
                self.reference()
            ),
            _ => self.to_string(),
        };
        Problem {
            kind: format!("urn:ftsmc-studio:problem:{slug}"),
            title: title.to_owned(),
            status: self.status().as_u16(),
            detail,
            field,
        }
    }

    /// A short reference tying a response to its log line: the first 8 hex digits of the
    /// SHA-256 of the error's text (the same text gives the same reference).
    pub fn reference(&self) -> String {
        use sha2::{Digest, Sha256};
        let digest = Sha256::digest(self.to_string().as_bytes());
        digest.iter().take(4).map(|b| format!("{b:02x}")).collect()
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let status = self.status();
        if status.is_server_error() && !matches!(self, ApiError::Busy | ApiError::Timeout { .. }) {
            tracing::error!(error = %self, reference = %self.reference(), "internal error");
        }
        let mut response = (status, Json(self.problem())).into_response();
        let headers = response.headers_mut();
        headers.insert(header::CONTENT_TYPE, HeaderValue::from_static(PROBLEM_JSON));
        if matches!(self, ApiError::Unauthorized { .. }) {
            headers.insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer realm=\"ftsmc-studio\""));
        }
        if matches!(self, ApiError::Busy | ApiError::Timeout { .. } | ApiError::TooManyJobs { .. }) {
            headers.insert(header::RETRY_AFTER, HeaderValue::from_static("5"));
        }
        response
    }
}

impl From<PathRejection> for ApiError {
    fn from(rejection: PathRejection) -> Self {
        ApiError::not_found(format!("the path ({})", rejection.body_text()))
    }
}

impl From<crate::request::RequestError> for ApiError {
    fn from(e: crate::request::RequestError) -> Self {
        ApiError::invalid(e.field(), e.to_string())
    }
}

impl From<crate::design::DesignError> for ApiError {
    fn from(e: crate::design::DesignError) -> Self {
        ApiError::invalid(e.field(), e.to_string())
    }
}

impl From<crate::sim::SimRequestError> for ApiError {
    fn from(e: crate::sim::SimRequestError) -> Self {
        ApiError::invalid(e.field(), e.to_string())
    }
}

impl From<crate::sim::SimError> for ApiError {
    fn from(e: crate::sim::SimError) -> Self {
        ApiError::invalid(e.field().unwrap_or("simulation"), e.to_string())
    }
}

impl From<crate::lmi::criteria::InputError> for ApiError {
    fn from(e: crate::lmi::criteria::InputError) -> Self {
        ApiError::invalid(e.field, e.message)
    }
}

impl From<crate::lmi::SettingsError> for ApiError {
    fn from(e: crate::lmi::SettingsError) -> Self {
        let message = e.to_string();
        ApiError::invalid(e.field, message)
    }
}

/// A batch that did not come back from Slurm (`serve --executor slurm`).
impl From<crate::slurm::SlurmRunError> for ApiError {
    fn from(e: crate::slurm::SlurmRunError) -> Self {
        ApiError::Cluster { detail: format!("the batch did not come back from Slurm: {e}") }
    }
}

/// The store failing is the studio's fault, never the request's.
impl From<crate::store::StoreError> for ApiError {
    fn from(e: crate::store::StoreError) -> Self {
        ApiError::Internal(format!("the store: {e}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn statuses() {
        assert_eq!(ApiError::invalid("a", "b").status(), 422);
        assert_eq!(ApiError::invalid("a", "b").problem().field.as_deref(), Some("a"));
        assert_eq!(ApiError::Busy.status(), 503);
        assert_eq!(ApiError::TooManyJobs { queued: 1, limit: 1 }.status(), 429);
    }

    /// A 500 tells the client that the fault is the studio's and how to find it in the log,
    /// never the internal message (a path, a SQLite error, a panic's text).
    #[test]
    fn a_500_carries_a_reference_not_the_internal_text() {
        let e = ApiError::Internal("the store: disk I/O error at /srv/data/studio.db".into());
        let p = e.problem();
        assert_eq!(p.status, 500);
        assert!(!p.detail.contains("studio.db") && !p.detail.contains("disk"), "{}", p.detail);
        let reference = e.reference();
        assert_eq!(reference.len(), 8);
        assert!(reference.chars().all(|c| c.is_ascii_hexdigit()));
        assert!(p.detail.ends_with(&format!("reference {reference}")), "{}", p.detail);
        assert_eq!(
            ApiError::Internal("the store: disk I/O error at /srv/data/studio.db".into()).reference(),
            reference
        );
        assert_ne!(ApiError::Internal("another fault".into()).reference(), reference);
        // Every other error keeps its own words.
        assert_eq!(ApiError::invalid("plant.B", "plant.B: expected 3×1").problem().detail, "plant.B: expected 3×1");
    }
}
