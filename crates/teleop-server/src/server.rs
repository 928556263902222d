//! The HTTP + WebSocket server (axum over hyper) of [`Store`] and its live
//! sessions.

use std::future::Future;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Instant;

use axum::Router;
use axum::body::Bytes;
use axum::extract::ws::{CloseFrame, Message, WebSocket, WebSocketUpgrade};
use axum::extract::{DefaultBodyLimit, Path as UrlPath, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::middleware;
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use serde::Serialize;
use teleop_model::{Predictor, PredictorDims};
use teleop_session::{Error as SessionError, SessionSettings, ValidSessionSettings};
use tokio::sync::{OwnedSemaphorePermit, Semaphore};

pub(crate) use crate::api_error::ApiError;
use crate::api_error::json_response;
use crate::config::{ServeConfig, ValidServeConfig};
use crate::error::{Error, Result};
use crate::files::Folders;
use crate::guard::{Guard, guard};
use crate::listener::{ConnLimits, serve_connections};
use crate::protocol::{
    ClientMessage, DecideRequest, DecisionReply, ErrorReply, FeedbackRequest, OpenRequest,
    PredictorSource, SessionReply, StepReply,
};
use crate::query::{QueriesReply, StepOrigin};
use crate::sessions::{Live, LiveSessions};
use crate::store::{Checkpointer, Durability, ModelHandle, Readers, Store};

/// The server's state shared by every request.
pub(crate) struct App {
    pub(crate) config: ServeConfig,
    pub(crate) store: Mutex<Store>,
    /// Read-only connections for long reads, holding the writer's file lock.
    readers: Readers,
    sessions: Mutex<LiveSessions>,
    pub(crate) models: Folders,
    /// One permit per open WebSocket (HTTP connections are capped by the
    /// accept loop; an upgraded connection leaves it).
    websockets: Arc<Semaphore>,
}

pub(crate) fn lock<T>(m: &Mutex<T>) -> std::result::Result<MutexGuard<'_, T>, ApiError> {
    m.lock().map_err(|_| ApiError::from(Error::Poisoned))
}

fn to_json(v: &impl Serialize) -> std::result::Result<String, ApiError> {
    serde_json::to_string(v).map_err(|e| ApiError::from(Error::from(e)))
}

fn bad_request(e: serde_json::Error, seq: Option<u64>) -> ApiError {
    ApiError::new(
        StatusCode::BAD_REQUEST,
        "bad_request",
        format!("malformed message: {e}"),
    )
    .seq(seq)
}

/// `seq` of a message that did not parse, if it has one.
fn seq_of(text: &str) -> Option<u64> {
    serde_json::from_str::<serde_json::Value>(text)
        .ok()?
        .get("seq")?
        .as_u64()
}

fn parse<T: serde::de::DeserializeOwned>(body: &[u8]) -> std::result::Result<T, ApiError> {
    serde_json::from_slice(body)
        .map_err(|e| bad_request(e, std::str::from_utf8(body).ok().and_then(seq_of)))
}

fn reply_of(live: &Live) -> SessionReply {
    let dims = live.session.dims();
    let settings = live.session.settings();
    SessionReply {
        session: live.id,
        user: live.user.clone(),
        model: live.model.path().to_string_lossy().into_owned(),
        predictor: live.session.predictor().kind().name(),
        engine: live.session.predictor().engine().name(),
        method: settings.method().name(),
        settings: settings.clone().into(),
        steps: live.session.steps(),
        state_dim: dims.state,
        input_dim: dims.input,
        action_dim: dims.action,
    }
}

/// The settings an open request asks for: a named method takes its defaults
/// (the stored spec when it is the same method), then the given alpha, gamma
/// and epsilon; omitted values keep the stored session's, or the defaults.
fn requested_settings(
    req: &OpenRequest,
    stored: Option<&SessionSettings>,
) -> Result<ValidSessionSettings> {
    let base = stored.cloned().unwrap_or_default();
    let mut method = match &req.method {
        Some(name) => {
            let kind: conformal::MethodKind = name.parse()?;
            if kind == base.method.kind() {
                base.method
            } else {
                kind.spec()
            }
        }
        None => base.method,
    };
    if let Some(v) = req.alpha {
        method = method.alpha(v);
    }
    if let Some(v) = req.gamma {
        method = method.gamma(v)?;
    }
    if let Some(v) = req.epsilon {
        method = method.epsilon(v);
    }
    let settings = SessionSettings::new()
        .method(method)
        .beta(req.beta.unwrap_or(base.beta));
    Ok(settings.check()?)
}

impl App {
    pub(crate) fn new(config: ServeConfig, store: Store) -> Self {
        Self {
            sessions: Mutex::new(LiveSessions::new(config.max_sessions)),
            models: Folders::new("model", &config.models),
            websockets: Arc::new(Semaphore::new(config.max_connections)),
            readers: store.readers(),
            store: Mutex::new(store),
            config,
        }
    }

    fn open_model(&self, given: &str) -> Result<ModelHandle> {
        ModelHandle::open(&self.models, given, self.config.max_model_bytes)
    }

    /// The predictor an open request names: a controller file, or the
    /// client's own predictions of the declared widths.
    fn requested_predictor(&self, req: &OpenRequest) -> Result<ModelHandle> {
        let widths = [req.action_dim, req.state_dim, req.input_dim];
        match req.predictor {
            PredictorSource::Model => {
                if widths.iter().any(Option::is_some) {
                    return Err(Error::InvalidRequest {
                        reason: "action_dim, state_dim and input_dim are for \"predictor\": \"client\"; a model file has its own",
                    });
                }
                self.open_model(&req.model)
            }
            PredictorSource::Client => {
                if !req.model.is_empty() {
                    return Err(Error::InvalidRequest {
                        reason: "a \"predictor\": \"client\" session names no model file",
                    });
                }
                let Some(action) = req.action_dim else {
                    return Err(Error::InvalidRequest {
                        reason: "\"predictor\": \"client\" needs action_dim (the width of lower, mean and upper)",
                    });
                };
                ModelHandle::client(PredictorDims {
                    state: req.state_dim.unwrap_or(0),
                    input: req.input_dim.unwrap_or(0),
                    action,
                })
            }
        }
    }

    /// The live session `id`, resumed from the database if not in memory.
    pub(crate) fn live(&self, id: i64) -> std::result::Result<Arc<Mutex<Live>>, ApiError> {
        let mut sessions = lock(&self.sessions)?;
        if let Some(l) = sessions.get(id) {
            if !lock(&l)?.broken {
                return Ok(l);
            }
            // Its memory is ahead of the database: resume it afresh.
            sessions.remove(id);
        }
        if !sessions.make_room() {
            return Err(Error::TooManySessions {
                max: self.config.max_sessions,
            }
            .into());
        }
        let mut store = lock(&self.store)?;
        let info = store.info(id)?;
        let model = ModelHandle::reopen(
            &self.models,
            &info.model.to_string_lossy(),
            self.config.max_model_bytes,
        )?;
        let session = store.resume(id, &model)?;
        Ok(sessions.insert(Live {
            id,
            user: info.user,
            model,
            session,
            broken: false,
        }))
    }

    pub(crate) fn open(&self, req: &OpenRequest) -> std::result::Result<SessionReply, ApiError> {
        crate::store::check_user(&req.user)?;
        let model = self.requested_predictor(req)?;
        // Lock order everywhere: sessions map, then a session, then the store.
        let mut sessions = lock(&self.sessions)?;
        let stored = lock(&self.store)?.find(&req.user, model.path())?;
        let stored_settings = stored
            .as_ref()
            .map(|i| SessionSettings::from(i.settings.clone()));
        let settings = requested_settings(req, stored_settings.as_ref())?
            .for_kind(model.predictor().kind())
            .map_err(Error::from)?;
        if let Some(info) = &stored
            && let Some(live) = sessions.get(info.id)
            && !lock(&live)?.broken
        {
            // Already live: the in-memory session is the authority.
            let mut l = lock(&live)?;
            if l.model.hash() != model.hash() {
                return Err(Error::ModelChanged {
                    path: PathBuf::from(&req.model),
                }
                .into());
            }
            crate::store::check_compatible(&req.user, &info.settings, &settings)?;
            // Check the new beta before storing anything.
            l.session.set_beta(settings.beta()).map_err(Error::from)?;
            lock(&self.store)?.update_settings(info.id, &settings)?;
            return Ok(reply_of(&l));
        }
        if !sessions.make_room() {
            return Err(Error::TooManySessions {
                max: self.config.max_sessions,
            }
            .into());
        }
        let (id, session) = lock(&self.store)?.open_session(&req.user, &model, settings)?;
        let live = Live {
            id,
            user: req.user.clone(),
            model,
            session,
            broken: false,
        };
        let reply = reply_of(&live);
        sessions.insert(live);
        Ok(reply)
    }

    pub(crate) fn decide(
        &self,
        live: &Mutex<Live>,
        req: &DecideRequest,
    ) -> std::result::Result<String, ApiError> {
        let mut l = lock(live)?;
        if l.broken {
            return Err(broken());
        }
        let client = l.model.controller().is_none();
        let d = match (&req.lower, &req.mean, &req.upper) {
            (None, None, None) if !client => l.session.decide(&req.state, &req.input),
            (Some(lower), Some(mean), Some(upper)) if client => {
                l.session
                    .decide_with(&req.state, &req.input, lower, mean, upper)
            }
            _ => {
                return Err(ApiError::from(Error::InvalidRequest {
                    reason: if client {
                        "this session's controller runs in the client: send lower, mean and upper"
                    } else {
                        "this session's controller predicts: send state and input, not lower, mean or upper"
                    },
                })
                .seq(req.seq));
            }
        }
        .map_err(|e| ApiError::from(Error::from(e)).seq(req.seq))?;
        to_json(&DecisionReply::new(req.seq, &d))
    }

    pub(crate) fn feedback(
        &self,
        live: &Mutex<Live>,
        req: &FeedbackRequest,
    ) -> std::result::Result<String, ApiError> {
        let mut guard = lock(live)?;
        let l = &mut *guard;
        if l.broken {
            return Err(broken());
        }
        let origin = StepOrigin::new(req.source, req.query.clone())
            .map_err(|e| ApiError::from(e).seq(req.seq))?;
        if let Some(t) = req.t {
            match l.session.pending() {
                None => {
                    return Err(
                        ApiError::from(Error::from(SessionError::NoPendingDecision)).seq(req.seq)
                    );
                }
                Some(p) if p != t => {
                    return Err(ApiError::from(Error::StaleFeedback {
                        expected: p,
                        got: t,
                    })
                    .seq(req.seq));
                }
                Some(_) => {}
            }
        }
        let step = l
            .session
            .feedback(&req.action)
            .map_err(|e| ApiError::from(Error::from(e)).seq(req.seq))?;
        let flagged = l.session.last_step().is_some_and(|r| r.flagged);
        let n = l.session.steps() - 1;
        l.commit(&self.store, &origin).map_err(|e| e.seq(req.seq))?;
        to_json(&StepReply::new(req.seq, n, &step, flagged))
    }

    /// Runs `f`, which waits for a SQLite commit. With `Durability::Full`
    /// (an fsync per commit) a multi-threaded tokio runtime is told to move
    /// its other tasks (other sessions' decisions) to another worker
    /// meanwhile; a `Normal` commit (tens of microseconds) runs inline,
    /// which is faster than that hand-over.
    fn blocking<T>(&self, f: impl FnOnce() -> T) -> T {
        if self.config.durability == Durability::Full
            && let Ok(h) = tokio::runtime::Handle::try_current()
            && h.runtime_flavor() == tokio::runtime::RuntimeFlavor::MultiThread
        {
            return tokio::task::block_in_place(f);
        }
        f()
    }

    pub(crate) fn message(&self, live: &Mutex<Live>, text: &str) -> String {
        let result = match serde_json::from_str::<ClientMessage>(text) {
            Err(e) => Err(bad_request(e, seq_of(text))),
            Ok(ClientMessage::Decide(r)) => self.decide(live, &r),
            Ok(ClientMessage::Feedback(r)) => self.blocking(|| self.feedback(live, &r)),
        };
        result.unwrap_or_else(|e| e.json())
    }

    /// A read-only store on its own connection, for long reads.
    fn reader(&self) -> Result<Store> {
        self.readers.open()
    }
}

fn broken() -> ApiError {
    ApiError::new(
        StatusCode::INTERNAL_SERVER_ERROR,
        "internal",
        "the session could not be restored after a failed commit; reopen it",
    )
}

type ApiResult = std::result::Result<Response, ApiError>;

fn ok_json(body: String) -> ApiResult {
    Ok(json_response(StatusCode::OK, body))
}

/// Runs a long read on a blocking thread with its own database connection.
async fn read_db<T: Send + 'static>(
    app: &Arc<App>,
    f: impl FnOnce(Store) -> Result<T> + Send + 'static,
) -> std::result::Result<T, ApiError> {
    let app = app.clone();
    tokio::task::spawn_blocking(move || app.reader().and_then(f))
        .await
        .map_err(|_| ApiError::from(Error::Poisoned))?
        .map_err(ApiError::from)
}

/// Liveness, version and the number of live sessions.
#[utoipa::path(get, path = "/v1/health", tag = "server",
    responses((status = 200, description = "`{\"status\": \"ok\", \"version\", \"live_sessions\", \"durability\"}`", body = Object)))]
pub(crate) async fn health(State(app): State<Arc<App>>) -> ApiResult {
    let open = lock(&app.sessions)?.len();
    ok_json(to_json(&serde_json::json!({
        "status": "ok",
        "version": env!("CARGO_PKG_VERSION"),
        "live_sessions": open,
        "durability": app.config.durability,
    }))?)
}

/// Creates or opens the session of a user with a controller (or the client's own predictions).
#[utoipa::path(post, path = "/v1/sessions", tag = "sessions", request_body = OpenRequest,
    responses((status = 200, body = SessionReply),
        (status = 400, description = "malformed JSON, an invalid user name, an unknown method or parameter, a file that is not a controller", body = ErrorReply),
        (status = 403, description = "the file lies outside the model folders", body = ErrorReply),
        (status = 404, description = "no such file", body = ErrorReply),
        (status = 409, description = "the stored session's settings or model differ", body = ErrorReply),
        (status = 413, description = "the file is too large", body = ErrorReply),
        (status = 422, description = "a malformed file, or a setting or request out of range", body = ErrorReply),
        (status = 503, description = "too many live sessions", body = ErrorReply)))]
pub(crate) async fn open_session(State(app): State<Arc<App>>, body: Bytes) -> ApiResult {
    let req: OpenRequest = parse(&body)?;
    // Opening reads the model file and may replay a step log: off the runtime.
    let app2 = app.clone();
    let reply = tokio::task::spawn_blocking(move || app2.open(&req))
        .await
        .map_err(|_| ApiError::from(Error::Poisoned))??;
    ok_json(to_json(&reply)?)
}

/// Every stored session.
#[utoipa::path(get, path = "/v1/sessions", tag = "sessions",
    responses((status = 200, description = "one entry per stored session: `id`, `user`, `model`, `settings`, `steps`, `created_ms`", body = Vec<Object>)))]
pub(crate) async fn list_sessions(State(app): State<Arc<App>>) -> ApiResult {
    let list = read_db(&app, |s| s.sessions()).await?;
    ok_json(to_json(&list)?)
}

async fn live_of(app: &Arc<App>, id: i64) -> std::result::Result<Arc<Mutex<Live>>, ApiError> {
    let app = app.clone();
    tokio::task::spawn_blocking(move || app.live(id))
        .await
        .map_err(|_| ApiError::from(Error::Poisoned))?
}

/// One session.
#[utoipa::path(get, path = "/v1/sessions/{id}", tag = "sessions", params(("id" = i64, Path, description = "session id")),
    responses((status = 200, body = SessionReply), (status = 404, body = ErrorReply)))]
pub(crate) async fn session_info(
    State(app): State<Arc<App>>,
    UrlPath(id): UrlPath<i64>,
) -> ApiResult {
    let live = live_of(&app, id).await?;
    let l = lock(&live)?;
    ok_json(to_json(&reply_of(&l))?)
}

/// A session's calibrator state (the JSON a persistent method resumes from).
#[utoipa::path(get, path = "/v1/sessions/{id}/state", tag = "sessions", params(("id" = i64, Path, description = "session id")),
    responses((status = 200, description = "`session`, `steps`, `pending`, `settings` and `calibrator` (the calibrator's saved state)", body = Object), (status = 404, body = ErrorReply)))]
pub(crate) async fn session_state(
    State(app): State<Arc<App>>,
    UrlPath(id): UrlPath<i64>,
) -> ApiResult {
    let live = live_of(&app, id).await?;
    let l = lock(&live)?;
    ok_json(to_json(&serde_json::json!({
        "session": l.id,
        "steps": l.session.steps(),
        "pending": l.session.pending(),
        "settings": l.session.settings(),
        "calibrator": l.session.calibrator().state(),
    }))?)
}

/// One control step: the calibrated interval of the action for a state and an input.
#[utoipa::path(post, path = "/v1/sessions/{id}/decide", tag = "control", params(("id" = i64, Path, description = "session id")),
    request_body = DecideRequest,
    responses((status = 200, body = DecisionReply),
        (status = 404, description = "no such session", body = ErrorReply),
        (status = 422, description = "wrong widths, non-finite values, or predictions a session does not take", body = ErrorReply)))]
pub(crate) async fn decide(
    State(app): State<Arc<App>>,
    UrlPath(id): UrlPath<i64>,
    body: Bytes,
) -> ApiResult {
    let req: DecideRequest = parse(&body)?;
    let live = live_of(&app, id).await?;
    ok_json(app.decide(&live, &req)?)
}

/// What the person intended at the pending decision: calibrates, persists, replies with the step.
#[utoipa::path(post, path = "/v1/sessions/{id}/feedback", tag = "control", params(("id" = i64, Path, description = "session id")),
    request_body = FeedbackRequest,
    responses((status = 200, body = StepReply),
        (status = 404, description = "no such session", body = ErrorReply),
        (status = 409, description = "no pending decision, or another step's t", body = ErrorReply),
        (status = 422, description = "wrong width or non-finite values", body = ErrorReply)))]
pub(crate) async fn feedback(
    State(app): State<Arc<App>>,
    UrlPath(id): UrlPath<i64>,
    body: Bytes,
) -> ApiResult {
    let req: FeedbackRequest = parse(&body)?;
    let live = live_of(&app, id).await?;
    ok_json(app.blocking(|| app.feedback(&live, &req))?)
}

/// The session's steps as a transitions CSV (the format `cteleop replay` and `train` read).
#[utoipa::path(get, path = "/v1/sessions/{id}/transitions.csv", tag = "sessions", params(("id" = i64, Path, description = "session id")),
    responses((status = 200, description = "CSV: ids, t, s*, u*, a*, and the step's calibration columns", content_type = "text/csv", body = String),
        (status = 404, body = ErrorReply)))]
pub(crate) async fn transitions(
    State(app): State<Arc<App>>,
    UrlPath(id): UrlPath<i64>,
) -> ApiResult {
    let csv = read_db(&app, move |s| {
        let table = s.transitions(id)?;
        let mut csv = Vec::new();
        table.write_to(&mut csv).map_err(|source| Error::Io {
            path: PathBuf::from(format!("session {id} transitions")),
            source,
        })?;
        Ok(csv)
    })
    .await?;
    Ok((
        StatusCode::OK,
        [(header::CONTENT_TYPE, HeaderValue::from_static("text/csv"))],
        csv,
    )
        .into_response())
}

/// The session's ask-for-help queries: how many, per step, their cost in seconds, and where every step's intended action came from.
#[utoipa::path(get, path = "/v1/sessions/{id}/queries", tag = "sessions", params(("id" = i64, Path, description = "session id")),
    responses((status = 200, body = QueriesReply), (status = 404, body = ErrorReply)))]
pub(crate) async fn queries(State(app): State<Arc<App>>, UrlPath(id): UrlPath<i64>) -> ApiResult {
    let reply = read_db(&app, move |s| s.queries(id)).await?;
    Ok(json_response(StatusCode::OK, to_json(&reply)?))
}

/// The WebSocket stream: `ClientMessage`s in (decide, feedback), `DecisionReply`, `StepReply` or `ErrorReply` out.
#[utoipa::path(get, path = "/v1/sessions/{id}/stream", tag = "control", params(("id" = i64, Path, description = "session id")),
    responses((status = 101, description = "WebSocket upgrade; text messages are `ClientMessage` in, `DecisionReply` / `StepReply` / `ErrorReply` out"),
        (status = 503, description = "too many connections", body = ErrorReply)))]
pub(crate) async fn stream(
    State(app): State<Arc<App>>,
    UrlPath(id): UrlPath<i64>,
    ws: WebSocketUpgrade,
) -> ApiResult {
    let Ok(permit) = app.websockets.clone().try_acquire_owned() else {
        return Err(ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "too_many_connections",
            "the server holds as many WebSocket connections as it accepts",
        ));
    };
    let live = live_of(&app, id).await?;
    let max = app.config.max_message_bytes;
    Ok(ws
        .max_message_size(max)
        .max_frame_size(max)
        .on_upgrade(move |socket| run_stream(socket, app, live, permit)))
}

/// A token bucket: `rate` per second, at most `burst` saved up.
struct Bucket {
    rate: f64,
    burst: f64,
    tokens: f64,
    last: Instant,
}

impl Bucket {
    fn new(rate: f64, burst: f64) -> Self {
        Self {
            rate,
            burst,
            tokens: burst,
            last: Instant::now(),
        }
    }

    fn take(&mut self) -> bool {
        let now = Instant::now();
        let dt = now.duration_since(self.last).as_secs_f64();
        self.last = now;
        self.tokens = (self.tokens + dt * self.rate).min(self.burst);
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            true
        } else {
            false
        }
    }
}

async fn close(socket: &mut WebSocket, code: u16, reason: &'static str) {
    let _ = socket
        .send(Message::Close(Some(CloseFrame {
            code,
            reason: reason.into(),
        })))
        .await;
}

/// How long a WebSocket whose idle timer has fired is still given to deliver a
/// message: after the process was paused (a suspended laptop or VM, SIGSTOP)
/// the timer and a message that arrived meanwhile are both ready at once, and
/// the message must win (issue 27, item 9).
const IDLE_GRACE: std::time::Duration = std::time::Duration::from_millis(200);

/// The next message, or `None` once the client has gone or stayed silent for
/// the idle timeout (then it is told so).
async fn next_message(
    socket: &mut WebSocket,
    idle: std::time::Duration,
) -> Option<std::result::Result<Message, axum::Error>> {
    if let Ok(msg) = tokio::time::timeout(idle, socket.recv()).await {
        return msg;
    }
    match tokio::time::timeout(IDLE_GRACE, socket.recv()).await {
        Ok(msg) => msg,
        Err(_) => {
            close(socket, 1001, "idle timeout").await;
            None
        }
    }
}

async fn run_stream(
    mut socket: WebSocket,
    app: Arc<App>,
    live: Arc<Mutex<Live>>,
    _permit: OwnedSemaphorePermit,
) {
    let mut bucket = Bucket::new(app.config.max_messages_per_second, app.config.message_burst);
    let rate_limited = |seq| {
        ApiError::new(
            StatusCode::TOO_MANY_REQUESTS,
            "rate_limited",
            "message rate above the connection's bound; message dropped",
        )
        .seq(seq)
        .json()
    };
    while let Some(msg) = next_message(&mut socket, app.config.idle_timeout).await {
        let reply = match msg {
            Err(_) => {
                // Oversized or broken frame: the connection cannot continue.
                close(&mut socket, 1009, "message rejected").await;
                break;
            }
            Ok(Message::Close(_)) => break,
            // Every data message counts against the rate, whatever its kind.
            Ok(Message::Text(text)) if !bucket.take() => rate_limited(seq_of(text.as_str())),
            Ok(Message::Binary(_)) if !bucket.take() => rate_limited(None),
            Ok(Message::Text(text)) => app.message(&live, text.as_str()),
            Ok(Message::Binary(_)) => ApiError::new(
                StatusCode::BAD_REQUEST,
                "bad_request",
                "binary messages are not supported: send JSON text",
            )
            .json(),
            Ok(_) => continue,
        };
        // A client that does not read is dropped by the connection's send
        // timeout (listener.rs): this send then fails.
        if socket.send(Message::Text(reply.into())).await.is_err() {
            break;
        }
    }
}

fn router(app: Arc<App>, guard_state: Arc<Guard>) -> Router {
    let limit = app.config.max_body_bytes;
    let mut router = Router::new()
        .route("/v1/health", get(health))
        .route("/v1/openapi.json", get(crate::openapi::openapi))
        .route("/v1/sessions", post(open_session).get(list_sessions))
        .route("/v1/sessions/{id}", get(session_info))
        .route("/v1/sessions/{id}/state", get(session_state))
        .route("/v1/sessions/{id}/decide", post(decide))
        .route("/v1/sessions/{id}/feedback", post(feedback))
        .route("/v1/sessions/{id}/transitions.csv", get(transitions))
        .route("/v1/sessions/{id}/queries", get(queries))
        .route("/v1/sessions/{id}/stream", get(stream))
        .layer(DefaultBodyLimit::max(limit))
        .with_state(app.clone());
    if app.config.ui {
        router = router.merge(crate::ui::ui_router(&app.config));
    }
    router
        .fallback(|| async {
            ApiError::new(StatusCode::NOT_FOUND, "not_found", "no such endpoint")
        })
        .layer(middleware::from_fn_with_state(guard_state, guard))
}

/// A bound server, not yet serving.
pub struct Server {
    checkpointer: Checkpointer,
    listener: tokio::net::TcpListener,
    router: Router,
    addr: SocketAddr,
    limits: ConnLimits,
}

impl std::fmt::Debug for Server {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Server").field("addr", &self.addr).finish()
    }
}

impl Server {
    /// Opens the database (as its one writer) and binds the address.
    pub async fn bind(config: ValidServeConfig) -> Result<Self> {
        let config = config.config().clone();
        let mut store =
            Store::open(&config.db, config.durability)?.with_snapshot_every(config.snapshot_every);
        let checkpointer =
            store.checkpointer(std::time::Duration::from_millis(500), config.max_wal_bytes)?;
        let io = |source| Error::Io {
            path: PathBuf::from(config.addr.to_string()),
            source,
        };
        let listener = tokio::net::TcpListener::bind(config.addr)
            .await
            .map_err(io)?;
        let addr = listener.local_addr().map_err(io)?;
        let guard_state = Arc::new(Guard::new(
            addr,
            &config.allowed_hosts,
            config.token.clone(),
        ));
        let limits = ConnLimits {
            max_connections: config.max_connections,
            header_timeout: config.header_timeout,
            send_timeout: config.send_timeout,
        };
        let app = Arc::new(App::new(config, store));
        Ok(Self {
            checkpointer,
            listener,
            router: router(app, guard_state),
            addr,
            limits,
        })
    }

    /// The bound address (the real port when 0 was asked for).
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// Serves until `shutdown` completes.
    pub async fn run_until(
        self,
        shutdown: impl Future<Output = ()> + Send + 'static,
    ) -> Result<()> {
        serve_connections(self.listener, self.router, self.limits, shutdown).await;
        drop(self.checkpointer);
        Ok(())
    }

    /// Serves until Ctrl-C or SIGTERM.
    pub async fn run(self) -> Result<()> {
        self.run_until(async {
            let ctrl_c = tokio::signal::ctrl_c();
            #[cfg(unix)]
            {
                let term =
                    tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate());
                match term {
                    Ok(mut term) => {
                        tokio::select! {
                            _ = ctrl_c => {}
                            _ = term.recv() => {}
                        }
                    }
                    Err(_) => {
                        let _ = ctrl_c.await;
                    }
                }
            }
            #[cfg(not(unix))]
            {
                let _ = ctrl_c.await;
            }
        })
        .await
    }
}

/// Binds `config.addr` and serves until Ctrl-C.
pub async fn serve(config: ValidServeConfig) -> Result<()> {
    Server::bind(config).await?.run().await
}

/// Builds a multi-threaded runtime, binds, calls `on_bound` with the real
/// address, and serves until Ctrl-C or SIGTERM (for binaries without their
/// own runtime).
pub fn serve_blocking(config: ValidServeConfig, on_bound: impl FnOnce(SocketAddr)) -> Result<()> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|source| Error::Io {
            path: PathBuf::from("tokio runtime"),
            source,
        })?;
    rt.block_on(async {
        let server = Server::bind(config).await?;
        on_bound(server.local_addr());
        server.run().await
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bucket_bounds_the_rate() {
        let mut b = Bucket::new(10.0, 5.0);
        let granted = (0..100).filter(|_| b.take()).count();
        assert!((5..=6).contains(&granted), "{granted}");
    }
}
