//! The server's state shared by every request ([`App`]) and what its
//! handlers and its stream share: parsing a request, answering it.

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use axum::http::StatusCode;
use serde::Serialize;
use teleop_model::{Predictor, PredictorDims, TrainingData};
use teleop_session::{Error as SessionError, SessionSettings, ValidSessionSettings};
use tokio::sync::Semaphore;

use crate::api_error::{ApiError, lock};
use crate::config::ServeConfig;
use crate::error::{Error, Result};
use crate::protocol::{
    ClientMessage, DecideRequest, DecisionReply, FeedbackRequest, OpenRequest, PredictorSource,
    SessionReply, StepReply,
};
use crate::sessions::{Live, LiveSessions};
use teleop_store::Folders;
use teleop_store::query::StepOrigin;
use teleop_store::{Durability, ModelHandle, Readers, Store};

/// The server's state shared by every request.
pub(crate) struct App {
    pub(crate) config: ServeConfig,
    pub(crate) store: Mutex<Store>,
    /// Read-only connections for long reads, holding the writer's file lock.
    pub(crate) readers: Readers,
    /// Whether the store is shared by other processes (PostgreSQL).
    pub(crate) shared: bool,
    pub(crate) sessions: Mutex<LiveSessions>,
    pub(crate) models: Folders,
    /// One permit per open WebSocket (HTTP connections are capped by the
    /// accept loop; an upgraded connection leaves it).
    pub(crate) websockets: Arc<Semaphore>,
    /// The replay population cut to each controller width seen so far, or
    /// why it could not be (too few columns, a value no controller can
    /// train on), so opening a session copies no rows and a refusal says
    /// the cut's own reason.
    replay_rows: Mutex<HashMap<PredictorDims, ReplayCut>>,
}

/// The replay population cut to one controller width, or why it could not be.
type ReplayCut = std::result::Result<Arc<TrainingData>, String>;

pub(crate) fn to_json(v: &impl Serialize) -> std::result::Result<String, ApiError> {
    serde_json::to_string(v).map_err(|e| ApiError::from(Error::from(e)))
}

pub(crate) fn bad_request(e: serde_json::Error, seq: Option<u64>) -> ApiError {
    ApiError::new(
        StatusCode::BAD_REQUEST,
        "bad_request",
        format!("malformed message: {e}"),
    )
    .seq(seq)
}

/// `seq` of a message that did not parse, if it has one.
pub(crate) fn seq_of(text: &str) -> Option<u64> {
    serde_json::from_str::<serde_json::Value>(text)
        .ok()?
        .get("seq")?
        .as_u64()
}

pub(crate) fn parse<T: serde::de::DeserializeOwned>(
    body: &[u8],
) -> std::result::Result<T, ApiError> {
    serde_json::from_slice(body)
        .map_err(|e| bad_request(e, std::str::from_utf8(body).ok().and_then(seq_of)))
}

pub(crate) fn reply_of(live: &Live) -> SessionReply {
    SessionReply {
        adaptation: live.session.adaptation().map(|a| a.summary()),
        ..reply_from(
            live.id,
            &live.user,
            &live.model,
            live.session.settings(),
            live.session.steps(),
        )
    }
}

/// The reply describing session `id` of `user` with `model`.
pub(crate) fn reply_from(
    id: i64,
    user: &str,
    model: &ModelHandle,
    settings: &ValidSessionSettings,
    steps: u64,
) -> SessionReply {
    let dims = model.predictor().dims();
    SessionReply {
        session: id,
        user: user.to_owned(),
        model: model.path().to_string_lossy().into_owned(),
        predictor: model.predictor().kind().name(),
        engine: model.predictor().engine().name(),
        method: settings.method().name(),
        settings: settings.clone().into(),
        steps,
        state_dim: dims.state,
        input_dim: dims.input,
        action_dim: dims.action,
        adaptation: None,
    }
}

/// The settings an open request asks for: a named method takes its defaults
/// (the stored spec when it is the same method), then the given alpha, gamma
/// and epsilon; omitted values keep the stored session's, or the defaults.
pub(crate) fn requested_settings(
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
    let query = match &req.query {
        Some(q) => q.parse().map_err(teleop_store::Error::from)?,
        None => base.query,
    };
    let settings = SessionSettings::new()
        .method(method)
        .beta(req.beta.unwrap_or(base.beta))
        .query(query)
        .label_seed(req.label_seed.unwrap_or(base.label_seed))
        .adapt(req.adapt.clone().or(base.adapt));
    Ok(settings.check()?)
}

impl App {
    pub(crate) fn new(config: ServeConfig, store: Store) -> Self {
        Self {
            sessions: Mutex::new(LiveSessions::new(config.max_sessions)),
            models: Folders::new("model", &config.models),
            websockets: Arc::new(Semaphore::new(config.max_connections)),
            replay_rows: Mutex::new(HashMap::new()),
            readers: store.readers(),
            shared: store.is_shared(),
            store: Mutex::new(store),
            config,
        }
    }

    pub(crate) fn open_model(&self, given: &str) -> Result<ModelHandle> {
        let model = ModelHandle::open(&self.models, given, self.config.max_model_bytes)?;
        Ok(self.with_replay(model))
    }

    /// `model` with the server's replay population, when it has one, the
    /// controller can adapt and the population holds its columns.
    fn with_replay(&self, model: ModelHandle) -> ModelHandle {
        if self.config.adapt_replay.is_none() || model.predictor().quantile_controller().is_none() {
            return model;
        }
        match self.replay_rows_for(model.predictor().dims()) {
            Some(Ok(rows)) => model.clone().with_replay_population(rows).unwrap_or(model),
            _ => model,
        }
    }

    /// The replay population as a controller of `dims` takes it, cut once
    /// (`None`: the server has no population).
    fn replay_rows_for(&self, dims: PredictorDims) -> Option<ReplayCut> {
        let population = self.config.adapt_replay.as_ref()?;
        let cut = || {
            teleop_store::replay_rows_for(population, dims)
                .map(Arc::new)
                .map_err(|e| match e {
                    // The cut's reason names the file already.
                    teleop_store::Error::Session {
                        source: teleop_session::Error::ReplayPopulation { reason },
                    } => reason,
                    other => other.to_string(),
                })
        };
        // A poisoned cache (a panic elsewhere) only costs the copy.
        let Ok(mut cache) = self.replay_rows.lock() else {
            return Some(cut());
        };
        Some(cache.entry(dims).or_insert_with(cut).clone())
    }

    /// Refuses adapting `settings` that would replay a population `model`
    /// was not given: every round would be refused.
    fn check_replay(&self, model: &ModelHandle, settings: &ValidSessionSettings) -> Result<()> {
        let wants = settings.adapt().is_some_and(|a| a.replay_share > 0.0);
        let adaptable = model.predictor().quantile_controller().is_some();
        if wants && adaptable && model.replay_population().is_none() {
            let reason = match &self.config.adapt_replay {
                None => "adapt.replay_share is above 0 and this server has no replay population: start it with --adapt-replay FILE, or ask replay_share 0".to_string(),
                Some(population) => {
                    let (have, need) = (population.dims(), model.predictor().dims());
                    // The cut's reason names the file.
                    let why = match self.replay_rows_for(need) {
                        Some(Err(reason)) => reason,
                        _ => format!(
                            "{}: the controller did not take its rows",
                            population.source().display()
                        ),
                    };
                    format!(
                        "adapt.replay_share is above 0 and the server's replay population ({} state, {} input, {} action columns) cannot be replayed to this controller ({}, {}, {}): {why}",
                        have.state,
                        have.input,
                        have.action,
                        need.state,
                        need.input,
                        need.action
                    )
                }
            };
            return Err(teleop_session::Error::ReplayPopulation { reason }.into());
        }
        Ok(())
    }

    /// The predictor an open request names: a controller file, or the
    /// client's own predictions of the declared widths.
    pub(crate) fn requested_predictor(&self, req: &OpenRequest) -> Result<ModelHandle> {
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
                Ok(ModelHandle::client(PredictorDims {
                    state: req.state_dim.unwrap_or(0),
                    input: req.input_dim.unwrap_or(0),
                    action,
                })?)
            }
        }
    }

    /// The live session `id`, resumed from the database if not in memory.
    pub(crate) fn live(&self, id: i64) -> std::result::Result<Arc<Mutex<Live>>, ApiError> {
        let mut sessions = lock(&self.sessions)?;
        if let Some(l) = sessions.get(id) {
            let mut guard = lock(&l)?;
            if !guard.broken && lock(&self.store)?.holds(id) {
                drop(guard);
                return Ok(l);
            }
            // Its memory is ahead of the database, or (a shared store)
            // another process took the session over since: resume it afresh
            // (a WebSocket still holding this copy is refused from now on).
            if !guard.broken {
                guard.lost = true;
            }
            guard.broken = true;
            drop(guard);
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
        let model = self.with_replay(ModelHandle::reopen(
            &self.models,
            &info.model.to_string_lossy(),
            self.config.max_model_bytes,
        )?);
        let session = store.resume(id, &model)?;
        Ok(sessions.insert(Live {
            id,
            user: info.user,
            model,
            session,
            broken: false,
            lost: false,
            stepped: std::time::Instant::now(),
        }))
    }

    pub(crate) fn open(&self, req: &OpenRequest) -> std::result::Result<SessionReply, ApiError> {
        teleop_store::check_user(&req.user)?;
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
        self.check_replay(&model, &settings)?;
        if let Some(info) = &stored
            && let Some(live) = sessions.get(info.id)
            && !lock(&live)?.broken
            && lock(&self.store)?.holds(info.id)
        {
            // Already live: the in-memory session is the authority.
            let mut l = lock(&live)?;
            if l.model.hash() != model.hash() {
                return Err(teleop_store::Error::ModelChanged {
                    path: PathBuf::from(&req.model),
                }
                .into());
            }
            teleop_store::check_compatible(&req.user, &info.settings, &settings)?;
            // Check the new beta before storing anything.
            l.session.set_beta(settings.beta()).map_err(Error::from)?;
            lock(&self.store)?.update_settings(info.id, &settings)?;
            return Ok(reply_of(&l));
        }
        let mut store = lock(&self.store)?;
        if self.shared && stored.as_ref().is_none_or(|i| i.settings == settings) {
            // A shared store's front door: found or created, not taken.
            // Whichever replica is asked to step the session claims it then,
            // so that a proxy may route this request anywhere. (A change of
            // beta takes the session, below, so that no other replica's
            // memory keeps the old one.)
            let (info, _) = store.register(&req.user, &model, &settings)?;
            return Ok(reply_from(
                info.id,
                &info.user,
                &model,
                &info.settings,
                info.steps,
            ));
        }
        if !sessions.make_room() {
            return Err(Error::TooManySessions {
                max: self.config.max_sessions,
            }
            .into());
        }
        let (id, session) = store.open_session(&req.user, &model, settings)?;
        drop(store);
        let live = Live {
            id,
            user: req.user.clone(),
            model,
            session,
            broken: false,
            lost: false,
            stepped: std::time::Instant::now(),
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
            return Err(broken(l.id, l.lost));
        }
        l.stepped = std::time::Instant::now();
        let client = l.model.is_client();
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
            return Err(broken(l.id, l.lost));
        }
        l.stepped = std::time::Instant::now();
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
        match &req.action {
            Some(action) => l.session.feedback(action).map(|_| ()),
            None => l.session.skip(),
        }
        .map_err(|e| ApiError::from(Error::from(e)).seq(req.seq))?;
        l.commit(&self.store, &origin).map_err(|e| e.seq(req.seq))?;
        let Some(rec) = l.session.last_step() else {
            return Err(ApiError::from(Error::from(SessionError::NoPendingDecision)).seq(req.seq));
        };
        to_json(&StepReply::new(req.seq, &rec, l.session.asked()))
    }

    /// Runs `f`, which waits for a SQLite commit. With `Durability::Full`
    /// (an fsync per commit) a multi-threaded tokio runtime is told to move
    /// its other tasks (other sessions' decisions) to another worker
    /// meanwhile; a `Normal` commit (tens of microseconds) runs inline,
    /// which is faster than that hand-over.
    pub(crate) fn blocking<T>(&self, f: impl FnOnce() -> T) -> T {
        // A PostgreSQL commit waits for a network round trip and the
        // server's fsync: as long as a `Full` one.
        if (self.config.durability == Durability::Full || self.shared)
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
    pub(crate) fn reader(&self) -> Result<Store> {
        Ok(self.readers.open()?)
    }
}

/// Why a session in memory refuses: another process took it over (`lost`),
/// or it could not be restored after a failed commit.
pub(crate) fn broken(id: i64, lost: bool) -> ApiError {
    if lost {
        return teleop_store::Error::lease_lost(id).into();
    }
    ApiError::new(
        StatusCode::INTERNAL_SERVER_ERROR,
        "internal",
        "the session could not be restored after a failed commit; reopen it",
    )
}
