//! Errors as a client sees them: an HTTP status, a stable code and a message.

use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use teleop_session::Error as SessionError;

use crate::error::Error;
use crate::labels::problem::LabelProblem;
use crate::protocol::ErrorReply;
use teleop_store::{Error as StoreError, FileProblem};

/// An error as the client sees it.
#[derive(Debug)]
pub(crate) struct ApiError {
    pub status: StatusCode,
    pub code: &'static str,
    pub message: String,
    pub seq: Option<u64>,
    /// Try again after this long (also a `Retry-After` header).
    pub retry_after_ms: Option<u64>,
}

impl ApiError {
    pub(crate) fn new(status: StatusCode, code: &'static str, message: impl Into<String>) -> Self {
        Self {
            status,
            code,
            message: message.into(),
            seq: None,
            retry_after_ms: None,
        }
    }

    /// The same error echoing the request's `seq`.
    pub(crate) fn seq(mut self, seq: Option<u64>) -> Self {
        self.seq = seq;
        self
    }

    /// `{"type":"error","seq":..,"code":..,"message":..}`.
    pub(crate) fn json(&self) -> String {
        serde_json::to_string(&ErrorReply {
            kind_tag: "error",
            seq: self.seq,
            code: self.code,
            message: self.message.clone(),
            retry_after_ms: self.retry_after_ms,
        })
        .unwrap_or_else(|_| String::from(r#"{"type":"error","code":"internal"}"#))
    }
}

/// How long a client is told to wait when the store cannot be reached (a
/// PostgreSQL restart takes about this long).
const STORE_RETRY_MS: u64 = 500;

/// The status and code of a calibration-core error.
fn calibration_code(e: &conformal::Error) -> (StatusCode, &'static str) {
    match e {
        conformal::Error::UnknownMethod { .. } => (StatusCode::BAD_REQUEST, "unknown_method"),
        conformal::Error::NotAParameter { .. } => (StatusCode::BAD_REQUEST, "not_a_parameter"),
        _ => (StatusCode::UNPROCESSABLE_ENTITY, "calibration"),
    }
}

fn file_code(p: FileProblem) -> (StatusCode, &'static str) {
    use StatusCode as S;
    match p {
        FileProblem::NotFound => (S::NOT_FOUND, "file_not_found"),
        FileProblem::OutsideFolders => (S::FORBIDDEN, "file_outside_folders"),
        FileProblem::TooLarge { .. } => (S::PAYLOAD_TOO_LARGE, "file_too_large"),
        FileProblem::NotRegular | FileProblem::WrongExtension { .. } => {
            (S::BAD_REQUEST, "file_not_allowed")
        }
        _ => (S::UNPROCESSABLE_ENTITY, "file_malformed"),
    }
}

/// The status and code of a store error.
fn store_code(e: &StoreError) -> (StatusCode, &'static str) {
    use StatusCode as S;
    match e {
        StoreError::Session { source } => match source {
            SessionError::DimensionMismatch { .. } => {
                (S::UNPROCESSABLE_ENTITY, "dimension_mismatch")
            }
            SessionError::NonFinite { .. } => (S::UNPROCESSABLE_ENTITY, "non_finite"),
            SessionError::NoPendingDecision => (S::CONFLICT, "no_pending_decision"),
            SessionError::ModelDimensions { .. } => (S::CONFLICT, "model_changed"),
            SessionError::SettingOutOfRange { .. } => {
                (S::UNPROCESSABLE_ENTITY, "setting_out_of_range")
            }
            SessionError::Calibration { source } => calibration_code(source),
            SessionError::Model { .. } => (S::UNPROCESSABLE_ENTITY, "model"),
            SessionError::PointNeedsAdditiveScore => (S::UNPROCESSABLE_ENTITY, "invalid_request"),
            SessionError::NotAsked { .. } => (S::CONFLICT, "not_asked"),
            SessionError::InvalidQueryPolicy { .. }
            | SessionError::PolicyNeedsIntermittent { .. } => {
                (S::UNPROCESSABLE_ENTITY, "invalid_query_policy")
            }
            SessionError::NotAdaptable { .. } => (S::UNPROCESSABLE_ENTITY, "not_adaptable"),
            SessionError::ReplayPopulation { .. } => (S::UNPROCESSABLE_ENTITY, "replay_population"),
            _ => (S::INTERNAL_SERVER_ERROR, "internal"),
        },
        StoreError::SessionNotFound { .. } => (S::NOT_FOUND, "not_found"),
        StoreError::SessionElsewhere { .. } => (S::CONFLICT, "session_elsewhere"),
        StoreError::SettingsConflict { .. } => (S::CONFLICT, "settings_conflict"),
        StoreError::ModelChanged { .. } => (S::CONFLICT, "model_changed"),
        StoreError::InvalidUser { .. } => (S::BAD_REQUEST, "invalid_user"),
        StoreError::File { problem, .. } => file_code(*problem),
        StoreError::InvalidRequest { .. } => (S::UNPROCESSABLE_ENTITY, "invalid_request"),
        e if e.is_unavailable() => (S::SERVICE_UNAVAILABLE, "store_unavailable"),
        _ => (S::INTERNAL_SERVER_ERROR, "internal"),
    }
}

impl From<Error> for ApiError {
    fn from(e: Error) -> Self {
        use StatusCode as S;
        let (status, code) = match &e {
            Error::Store(source) => store_code(source),
            Error::InvalidRequest { .. } => (S::UNPROCESSABLE_ENTITY, "invalid_request"),
            Error::StaleFeedback { .. } => (S::CONFLICT, "stale_feedback"),
            Error::InvalidData { .. } => (S::UNPROCESSABLE_ENTITY, "data_malformed"),
            Error::InvalidConfig { .. } => (S::BAD_REQUEST, "bad_request"),
            Error::TooManySessions { .. } => (S::SERVICE_UNAVAILABLE, "too_many_sessions"),
            Error::InvalidLabels { problem } => match problem {
                LabelProblem::TooLarge { .. } => (S::PAYLOAD_TOO_LARGE, "body_too_large"),
                _ => (S::BAD_REQUEST, "invalid_labels"),
            },
            Error::LabelsQuota { .. } => (S::INSUFFICIENT_STORAGE, "labels_quota"),
            Error::LabelsBusy { .. } => (S::SERVICE_UNAVAILABLE, "labels_busy"),
            _ => (S::INTERNAL_SERVER_ERROR, "internal"),
        };
        // Internal failures (the database, a snapshot) can name server-side
        // paths, an unreachable store its host: the client gets the code and
        // a generic message.
        let retry_after_ms = match &e {
            Error::Store(StoreError::SessionElsewhere { retry_after_ms, .. }) => {
                Some(*retry_after_ms)
            }
            _ if code == "store_unavailable" => Some(STORE_RETRY_MS),
            _ => None,
        };
        let message = if status == S::INTERNAL_SERVER_ERROR {
            "internal error; see the server's log".to_string()
        } else if code == "store_unavailable" {
            "the calibration store cannot be reached: reopen the session (its steps say what was stored) and go on".to_string()
        } else {
            e.to_string()
        };
        if status == S::INTERNAL_SERVER_ERROR || code == "store_unavailable" {
            eprintln!("error: {e}");
        }
        let mut api = ApiError::new(status, code, message);
        api.retry_after_ms = retry_after_ms;
        api
    }
}

impl From<StoreError> for ApiError {
    fn from(e: StoreError) -> Self {
        Error::Store(e).into()
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let mut r = json_response(self.status, self.json());
        if let Some(ms) = self.retry_after_ms
            && let Ok(v) = HeaderValue::from_str(&ms.div_ceil(1000).max(1).to_string())
        {
            r.headers_mut().insert(header::RETRY_AFTER, v);
        }
        r
    }
}

/// A JSON body with `status`.
pub(crate) fn json_response(status: StatusCode, body: String) -> Response {
    (
        status,
        [(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/json"),
        )],
        body,
    )
        .into_response()
}

/// Locks `m`; a poisoned lock (a panic while it was held) is the generic
/// internal error.
pub(crate) fn lock<T>(
    m: &std::sync::Mutex<T>,
) -> std::result::Result<std::sync::MutexGuard<'_, T>, ApiError> {
    m.lock().map_err(|_| ApiError::from(Error::Poisoned))
}
