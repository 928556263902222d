//! The HTTP + WebSocket server (axum) over [`Store`] and [`Session`].

use std::collections::HashMap;
use std::future::Future;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Instant;

use axum::Router;
use axum::body::Bytes;
use axum::extract::ws::{CloseFrame, Message, WebSocket, WebSocketUpgrade};
use axum::extract::{DefaultBodyLimit, Path as UrlPath, Request, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::serve::ListenerExt;
use serde::Serialize;

use teleop_session::{Error as SessionError, SessionSettings};

use crate::error::{Error, Result};
use crate::protocol::{
    ClientMessage, DecideRequest, DecisionReply, ErrorReply, FeedbackRequest, OpenRequest,
    SessionReply, StepReply,
};
use crate::store::{Checkpointer, DEFAULT_SNAPSHOT_EVERY, Durability, ModelHandle, Session, Store};

/// Environment variable read for the access token when `--token` is absent.
pub const TOKEN_ENV: &str = "CTELEOP_TOKEN";

/// Shortest access token accepted, in bytes.
pub const MIN_TOKEN_LEN: usize = 16;

/// Unchecked server settings; [`ServeConfig::check`] validates them.
#[derive(Debug, Clone, PartialEq)]
pub struct ServeConfig {
    /// Address to bind (default `127.0.0.1:8787`; port 0 picks a free one).
    pub addr: SocketAddr,
    /// SQLite database file (default `cteleop.db`).
    pub db: PathBuf,
    /// Allow a non-loopback address (default false; needs a token too).
    pub allow_remote: bool,
    /// Access token, checked on every request when set (default none;
    /// required for a non-loopback address). At least 16 characters from
    /// `A-Z a-z 0-9 - . _ ~`.
    pub token: Option<String>,
    /// Commit durability (default [`Durability::Normal`]).
    pub durability: Durability,
    /// Largest HTTP request body, bytes (default 64 KiB).
    pub max_body_bytes: usize,
    /// Largest WebSocket message, bytes (default 64 KiB).
    pub max_message_bytes: usize,
    /// Sustained WebSocket messages per second per connection (default 5000:
    /// a decide and a feedback per step at 1 kHz is 2000).
    pub max_messages_per_second: f64,
    /// Messages a connection may send in a burst above that rate (default 1000).
    pub message_burst: f64,
    /// Steps between calibrator snapshots (default 1000).
    pub snapshot_every: u64,
}

impl Default for ServeConfig {
    fn default() -> Self {
        Self {
            addr: SocketAddr::from(([127, 0, 0, 1], 8787)),
            db: PathBuf::from("cteleop.db"),
            allow_remote: false,
            token: None,
            durability: Durability::Normal,
            max_body_bytes: 64 * 1024,
            max_message_bytes: 64 * 1024,
            max_messages_per_second: 5000.0,
            message_burst: 1000.0,
            snapshot_every: DEFAULT_SNAPSHOT_EVERY,
        }
    }
}

/// Checked [`ServeConfig`].
#[derive(Debug, Clone, PartialEq)]
pub struct ValidServeConfig(ServeConfig);

impl ValidServeConfig {
    /// The settings.
    pub fn config(&self) -> &ServeConfig {
        &self.0
    }
}

impl ServeConfig {
    /// Checks the settings: a non-loopback address needs `allow_remote` and
    /// a token; limits must be positive.
    pub fn check(self) -> Result<ValidServeConfig> {
        if !self.addr.ip().is_loopback() {
            if !self.allow_remote {
                return Err(Error::RemoteNotAllowed { addr: self.addr });
            }
            if self.token.is_none() {
                return Err(Error::TokenRequired { addr: self.addr });
            }
        }
        if let Some(t) = &self.token {
            if t.len() < MIN_TOKEN_LEN {
                return Err(Error::InvalidConfig {
                    reason: "the access token must be at least 16 characters",
                });
            }
            if !t
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b"-._~".contains(&b))
            {
                return Err(Error::InvalidConfig {
                    reason: "the access token may only use A-Z a-z 0-9 - . _ ~",
                });
            }
        }
        if self.max_body_bytes == 0 || self.max_message_bytes == 0 {
            return Err(Error::InvalidConfig {
                reason: "size limits must be positive",
            });
        }
        let rate_ok =
            self.max_messages_per_second.is_finite() && self.max_messages_per_second > 0.0;
        let burst_ok = self.message_burst.is_finite() && self.message_burst >= 1.0;
        if !(rate_ok && burst_ok) {
            return Err(Error::InvalidConfig {
                reason: "the message rate must be positive and the burst at least 1",
            });
        }
        if self.snapshot_every == 0 {
            return Err(Error::InvalidConfig {
                reason: "snapshot_every must be at least 1",
            });
        }
        Ok(ValidServeConfig(self))
    }
}

struct Live {
    id: i64,
    user: String,
    model: ModelHandle,
    session: Session,
    broken: bool,
}

struct App {
    config: ServeConfig,
    store: Mutex<Store>,
    sessions: Mutex<HashMap<i64, Arc<Mutex<Live>>>>,
}

fn lock<T>(m: &Mutex<T>) -> std::result::Result<MutexGuard<'_, T>, ApiError> {
    m.lock().map_err(|_| ApiError::from(Error::Poisoned))
}

/// An error as the client sees it.
#[derive(Debug)]
struct ApiError {
    status: StatusCode,
    code: &'static str,
    message: String,
    seq: Option<u64>,
}

impl ApiError {
    fn new(status: StatusCode, code: &'static str, message: impl Into<String>) -> Self {
        Self {
            status,
            code,
            message: message.into(),
            seq: None,
        }
    }

    fn seq(mut self, seq: Option<u64>) -> Self {
        self.seq = seq;
        self
    }

    fn json(&self) -> String {
        serde_json::to_string(&ErrorReply {
            kind_tag: "error",
            seq: self.seq,
            code: self.code,
            message: self.message.clone(),
        })
        .unwrap_or_else(|_| String::from(r#"{"type":"error","code":"internal"}"#))
    }
}

/// The status and code of a calibration-core error.
fn calibration_code(e: &conformal::Error) -> (StatusCode, &'static str) {
    match e {
        conformal::Error::UnknownMethod { .. } => (StatusCode::BAD_REQUEST, "unknown_method"),
        conformal::Error::NotAParameter { .. } => (StatusCode::BAD_REQUEST, "not_a_parameter"),
        _ => (StatusCode::UNPROCESSABLE_ENTITY, "calibration"),
    }
}

impl From<Error> for ApiError {
    fn from(e: Error) -> Self {
        use StatusCode as S;
        let (status, code) = match &e {
            Error::Session { source } => match source {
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
                _ => (S::INTERNAL_SERVER_ERROR, "internal"),
            },
            Error::StaleFeedback { .. } => (S::CONFLICT, "stale_feedback"),
            Error::SessionNotFound { .. } => (S::NOT_FOUND, "not_found"),
            Error::SettingsConflict { .. } => (S::CONFLICT, "settings_conflict"),
            Error::ModelChanged { .. } => (S::CONFLICT, "model_changed"),
            Error::InvalidUser { .. } => (S::BAD_REQUEST, "invalid_user"),
            Error::Calibration { source } => calibration_code(source),
            Error::Model { .. } => (S::BAD_REQUEST, "model"),
            Error::Io { .. } => (S::BAD_REQUEST, "io"),
            _ => (S::INTERNAL_SERVER_ERROR, "internal"),
        };
        ApiError::new(status, code, e.to_string())
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        json_response(self.status, self.json())
    }
}

fn json_response(status: StatusCode, body: String) -> Response {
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
) -> Result<teleop_session::ValidSessionSettings> {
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
    /// The live session `id`, resumed from the database if not in memory.
    fn live(&self, id: i64) -> std::result::Result<Arc<Mutex<Live>>, ApiError> {
        let mut sessions = lock(&self.sessions)?;
        if let Some(l) = sessions.get(&id) {
            if !lock(l)?.broken {
                return Ok(l.clone());
            }
            // Its memory is ahead of the database: resume it afresh.
            sessions.remove(&id);
        }
        let mut store = lock(&self.store)?;
        let info = store.info(id)?;
        let model = ModelHandle::load(&info.model)?;
        let session = store.resume(id, &model)?;
        let live = Arc::new(Mutex::new(Live {
            id,
            user: info.user,
            model,
            session,
            broken: false,
        }));
        sessions.insert(id, live.clone());
        Ok(live)
    }

    fn open(&self, req: &OpenRequest) -> std::result::Result<SessionReply, ApiError> {
        let model = ModelHandle::load(Path::new(&req.model))?;
        // Lock order everywhere: sessions map, then a session, then the store.
        let mut sessions = lock(&self.sessions)?;
        let stored = lock(&self.store)?.find(&req.user, model.path())?;
        let stored_settings = stored
            .as_ref()
            .map(|i| SessionSettings::from(i.settings.clone()));
        let settings = requested_settings(req, stored_settings.as_ref())?;
        if let Some(info) = &stored
            && let Some(live) = sessions.get(&info.id)
            && !lock(live)?.broken
        {
            // Already live: the in-memory session is the authority.
            let mut l = lock(live)?;
            if l.model.hash() != model.hash() {
                return Err(Error::ModelChanged {
                    path: model.path().to_path_buf(),
                }
                .into());
            }
            crate::store::check_compatible(&req.user, &info.settings, &settings)?;
            lock(&self.store)?.update_settings(info.id, &settings)?;
            l.session.set_beta(settings.beta()).map_err(Error::from)?;
            return Ok(reply_of(&l));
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
        sessions.insert(id, Arc::new(Mutex::new(live)));
        Ok(reply)
    }

    fn decide(
        &self,
        live: &Mutex<Live>,
        req: &DecideRequest,
    ) -> std::result::Result<String, ApiError> {
        let mut l = lock(live)?;
        if l.broken {
            return Err(broken());
        }
        let d = l
            .session
            .decide(&req.state, &req.input)
            .map_err(|e| ApiError::from(Error::from(e)).seq(req.seq))?;
        to_json(&DecisionReply::new(req.seq, &d))
    }

    fn feedback(
        &self,
        live: &Mutex<Live>,
        req: &FeedbackRequest,
    ) -> std::result::Result<String, ApiError> {
        let mut guard = lock(live)?;
        let l = &mut *guard;
        if l.broken {
            return Err(broken());
        }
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
        let mut store = match lock(&self.store) {
            Ok(store) => store,
            Err(e) => {
                l.broken = true;
                return Err(e.seq(req.seq));
            }
        };
        if let Err(e) = store.commit_step(l.id, &l.session) {
            // Not acknowledged: return to the last committed state.
            match store.resume(l.id, &l.model) {
                Ok(s) => l.session = s,
                Err(_) => l.broken = true,
            }
            return Err(ApiError::from(e).seq(req.seq));
        }
        drop(store);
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

    fn message(&self, live: &Mutex<Live>, text: &str) -> String {
        let result = match serde_json::from_str::<ClientMessage>(text) {
            Err(e) => Err(bad_request(e, seq_of(text))),
            Ok(ClientMessage::Decide(r)) => self.decide(live, &r),
            Ok(ClientMessage::Feedback(r)) => self.blocking(|| self.feedback(live, &r)),
        };
        result.unwrap_or_else(|e| e.json())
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

async fn health(State(app): State<Arc<App>>) -> ApiResult {
    let open = lock(&app.sessions)?.len();
    ok_json(to_json(&serde_json::json!({
        "status": "ok",
        "version": env!("CARGO_PKG_VERSION"),
        "live_sessions": open,
        "durability": app.config.durability,
    }))?)
}

async fn open_session(State(app): State<Arc<App>>, body: Bytes) -> ApiResult {
    let req: OpenRequest = parse(&body)?;
    ok_json(to_json(&app.open(&req)?)?)
}

async fn list_sessions(State(app): State<Arc<App>>) -> ApiResult {
    let list = lock(&app.store)?.sessions()?;
    ok_json(to_json(&list)?)
}

async fn session_info(State(app): State<Arc<App>>, UrlPath(id): UrlPath<i64>) -> ApiResult {
    let live = app.live(id)?;
    let l = lock(&live)?;
    ok_json(to_json(&reply_of(&l))?)
}

async fn session_state(State(app): State<Arc<App>>, UrlPath(id): UrlPath<i64>) -> ApiResult {
    let live = app.live(id)?;
    let l = lock(&live)?;
    ok_json(to_json(&serde_json::json!({
        "session": l.id,
        "steps": l.session.steps(),
        "pending": l.session.pending(),
        "settings": l.session.settings(),
        "calibrator": l.session.calibrator().state(),
    }))?)
}

async fn decide(State(app): State<Arc<App>>, UrlPath(id): UrlPath<i64>, body: Bytes) -> ApiResult {
    let req: DecideRequest = parse(&body)?;
    let live = app.live(id)?;
    ok_json(app.decide(&live, &req)?)
}

async fn feedback(
    State(app): State<Arc<App>>,
    UrlPath(id): UrlPath<i64>,
    body: Bytes,
) -> ApiResult {
    let req: FeedbackRequest = parse(&body)?;
    let live = app.live(id)?;
    ok_json(app.blocking(|| app.feedback(&live, &req))?)
}

async fn transitions(State(app): State<Arc<App>>, UrlPath(id): UrlPath<i64>) -> ApiResult {
    let table = lock(&app.store)?.transitions(id)?;
    let mut csv = Vec::new();
    table.write_to(&mut csv).map_err(|source| {
        ApiError::from(Error::Io {
            path: PathBuf::from(format!("session {id} transitions")),
            source,
        })
    })?;
    Ok((
        StatusCode::OK,
        [(header::CONTENT_TYPE, HeaderValue::from_static("text/csv"))],
        csv,
    )
        .into_response())
}

async fn stream(
    State(app): State<Arc<App>>,
    UrlPath(id): UrlPath<i64>,
    ws: WebSocketUpgrade,
) -> ApiResult {
    let live = app.live(id)?;
    let max = app.config.max_message_bytes;
    Ok(ws
        .max_message_size(max)
        .max_frame_size(max)
        .on_upgrade(move |socket| run_stream(socket, app, live)))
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

async fn run_stream(mut socket: WebSocket, app: Arc<App>, live: Arc<Mutex<Live>>) {
    let mut bucket = Bucket::new(app.config.max_messages_per_second, app.config.message_burst);
    while let Some(msg) = socket.recv().await {
        let reply = match msg {
            Err(_) => {
                // Oversized or broken frame: the connection cannot continue.
                let _ = socket
                    .send(Message::Close(Some(CloseFrame {
                        code: 1009,
                        reason: "message rejected".into(),
                    })))
                    .await;
                break;
            }
            Ok(Message::Text(text)) => {
                if bucket.take() {
                    app.message(&live, text.as_str())
                } else {
                    ApiError::new(
                        StatusCode::TOO_MANY_REQUESTS,
                        "rate_limited",
                        "message rate above the connection's bound; message dropped",
                    )
                    .seq(seq_of(text.as_str()))
                    .json()
                }
            }
            Ok(Message::Binary(_)) => ApiError::new(
                StatusCode::BAD_REQUEST,
                "bad_request",
                "binary messages are not supported: send JSON text",
            )
            .json(),
            Ok(Message::Close(_)) => break,
            Ok(_) => continue,
        };
        if socket.send(Message::Text(reply.into())).await.is_err() {
            break;
        }
    }
}

pub(crate) fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

pub(crate) fn presented_token(req: &Request) -> Option<&str> {
    if let Some(v) = req.headers().get(header::AUTHORIZATION)
        && let Ok(v) = v.to_str()
        && let Some(t) = v.strip_prefix("Bearer ")
    {
        return Some(t.trim());
    }
    req.uri()
        .query()?
        .split('&')
        .find_map(|kv| kv.strip_prefix("token="))
}

async fn auth(State(app): State<Arc<App>>, req: Request, next: Next) -> Response {
    if let Some(token) = &app.config.token {
        let ok =
            presented_token(&req).is_some_and(|t| constant_time_eq(t.as_bytes(), token.as_bytes()));
        if !ok {
            return ApiError::new(
                StatusCode::UNAUTHORIZED,
                "unauthorized",
                "missing or wrong access token (Authorization: Bearer TOKEN, or ?token=TOKEN)",
            )
            .into_response();
        }
    }
    next.run(req).await
}

fn router(app: Arc<App>) -> Router {
    let limit = app.config.max_body_bytes;
    Router::new()
        .route("/v1/health", get(health))
        .route("/v1/sessions", post(open_session).get(list_sessions))
        .route("/v1/sessions/{id}", get(session_info))
        .route("/v1/sessions/{id}/state", get(session_state))
        .route("/v1/sessions/{id}/decide", post(decide))
        .route("/v1/sessions/{id}/feedback", post(feedback))
        .route("/v1/sessions/{id}/transitions.csv", get(transitions))
        .route("/v1/sessions/{id}/stream", get(stream))
        .fallback(|| async {
            ApiError::new(StatusCode::NOT_FOUND, "not_found", "no such endpoint")
        })
        .layer(DefaultBodyLimit::max(limit))
        .layer(middleware::from_fn_with_state(app.clone(), auth))
        .with_state(app)
}

/// A bound server, not yet serving.
pub struct Server {
    checkpointer: Checkpointer,
    listener: tokio::net::TcpListener,
    router: Router,
    addr: SocketAddr,
}

impl std::fmt::Debug for Server {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Server").field("addr", &self.addr).finish()
    }
}

impl Server {
    /// Opens the database and binds the address.
    pub async fn bind(config: ValidServeConfig) -> Result<Self> {
        let config = config.0;
        let mut store =
            Store::open(&config.db, config.durability)?.with_snapshot_every(config.snapshot_every);
        let checkpointer = store.checkpointer(std::time::Duration::from_millis(500))?;
        let listener = tokio::net::TcpListener::bind(config.addr)
            .await
            .map_err(|source| Error::Io {
                path: PathBuf::from(config.addr.to_string()),
                source,
            })?;
        let addr = listener.local_addr().map_err(|source| Error::Io {
            path: PathBuf::from(config.addr.to_string()),
            source,
        })?;
        let app = Arc::new(App {
            config,
            store: Mutex::new(store),
            sessions: Mutex::new(HashMap::new()),
        });
        Ok(Self {
            checkpointer,
            listener,
            router: router(app),
            addr,
        })
    }

    /// The bound address (the real port when 0 was asked for).
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// The routes, to merge more (e.g. a web UI) into.
    pub fn router(&self) -> &Router {
        &self.router
    }

    /// Replaces the routes (e.g. after merging a UI into [`Server::router`]).
    pub fn with_router(mut self, router: Router) -> Self {
        self.router = router;
        self
    }

    /// Serves until `shutdown` completes.
    pub async fn run_until(
        self,
        shutdown: impl Future<Output = ()> + Send + 'static,
    ) -> Result<()> {
        let addr = self.addr;
        // Control-rate replies are small: send each at once (no Nagle).
        let listener = self.listener.tap_io(|tcp| {
            let _ = tcp.set_nodelay(true);
        });
        let served = axum::serve(listener, self.router)
            .with_graceful_shutdown(shutdown)
            .await;
        drop(self.checkpointer);
        served.map_err(|source| Error::Io {
            path: PathBuf::from(addr.to_string()),
            source,
        })
    }

    /// Serves until Ctrl-C.
    pub async fn run(self) -> Result<()> {
        self.run_until(async {
            let _ = tokio::signal::ctrl_c().await;
        })
        .await
    }
}

/// Binds `config.addr` and serves until Ctrl-C.
pub async fn serve(config: ValidServeConfig) -> Result<()> {
    Server::bind(config).await?.run().await
}

/// Builds a multi-threaded runtime, binds, merges the web UI when `ui` is
/// given, calls `on_bound` with the real address, and serves until Ctrl-C
/// (for binaries without their own runtime).
pub fn serve_blocking(
    config: ValidServeConfig,
    ui: Option<crate::UiConfig>,
    on_bound: impl FnOnce(SocketAddr),
) -> Result<()> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|source| Error::Io {
            path: PathBuf::from("tokio runtime"),
            source,
        })?;
    let token = config.config().token.clone();
    rt.block_on(async {
        let mut server = Server::bind(config).await?;
        if let Some(ui) = ui {
            let router = server.router().clone().merge(crate::ui_router(ui, token));
            server = server.with_router(router);
        }
        on_bound(server.local_addr());
        server.run().await
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn non_loopback_needs_the_flag_and_a_token() {
        let remote = ServeConfig {
            addr: "0.0.0.0:0".parse().unwrap(),
            ..ServeConfig::default()
        };
        assert!(matches!(
            remote.clone().check(),
            Err(Error::RemoteNotAllowed { .. })
        ));
        let flagged = ServeConfig {
            allow_remote: true,
            ..remote.clone()
        };
        assert!(matches!(
            flagged.clone().check(),
            Err(Error::TokenRequired { .. })
        ));
        let short = ServeConfig {
            token: Some("short".into()),
            ..flagged.clone()
        };
        assert!(matches!(short.check(), Err(Error::InvalidConfig { .. })));
        let ok = ServeConfig {
            token: Some("0123456789abcdef-XYZ".into()),
            ..flagged
        };
        assert!(ok.check().is_ok());
        assert!(
            ServeConfig::default().check().is_ok(),
            "loopback needs no token"
        );
    }

    #[test]
    fn bucket_bounds_the_rate() {
        let mut b = Bucket::new(10.0, 5.0);
        let granted = (0..100).filter(|_| b.take()).count();
        assert!((5..=6).contains(&granted), "{granted}");
    }

    #[test]
    fn token_comparison() {
        assert!(constant_time_eq(b"abc", b"abc"));
        assert!(!constant_time_eq(b"abc", b"abd"));
        assert!(!constant_time_eq(b"abc", b"abcd"));
    }
}
