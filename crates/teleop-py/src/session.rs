//! `Session`: the live control loop from Python (decide, act, feedback), on
//! a controller file or on the caller's own predictions, optionally persisted
//! in the same SQLite file as `cteleop serve`.

use std::path::PathBuf;
use std::sync::Mutex;

use numpy::PyArray1;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use teleop_model::{Predictor, PredictorDims};
use teleop_session::{AdaptSettings, OwnedDecision, QueryPolicy, SessionSettings};
use teleop_store::query::{IntentSource, QueryAnswer, StepOrigin};
use teleop_store::{Durability, LocalSession, ModelHandle, StoredSession};

use crate::arrays::{out1, vector};
use crate::calibrator::{Step, kind_name, method_spec};
use crate::controller::Controller;
use crate::errors::{CalibrationError, raise};

/// What the session decided for one step: the `action` to execute (the
/// controller's mean), the calibrated `lower` and `upper` bounds, `uncertainty`
/// U_t, `flagged` (U_t > beta: stop, or ask the person for help), the
/// interval's `kind`, the step index `t`, and whether the query policy asks
/// for the intended action, `ask` (then `feedback(intended)`; otherwise
/// `feedback(None)`), with probability `label_prob` (p_t).
#[pyclass(module = "conformal_teleop", frozen)]
pub struct Decision(OwnedDecision);

#[pymethods]
impl Decision {
    /// The step index.
    #[getter]
    fn t(&self) -> u64 {
        self.0.t
    }
    /// U_t = ||upper - lower||_2.
    #[getter]
    fn uncertainty(&self) -> f64 {
        self.0.uncertainty
    }
    /// U_t > beta: stop, or ask the person for help.
    #[getter]
    fn flagged(&self) -> bool {
        self.0.flagged
    }
    /// `Bounded`, `Unbounded` or `Empty`.
    #[getter]
    fn kind(&self) -> &'static str {
        kind_name(self.0.kind)
    }
    /// Whether the query policy asks for this step's intended action: give it
    /// with `feedback(intended)`; a step not asked ends with `feedback(None)`.
    #[getter]
    fn ask(&self) -> bool {
        self.0.ask
    }
    /// p_t: the probability with which this step was going to be asked (1
    /// under `query="always"`).
    #[getter]
    fn label_prob(&self) -> f64 {
        self.0.label_prob
    }
    /// The action to execute, per dimension.
    #[getter]
    fn action<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        out1(py, self.0.action.clone())
    }
    /// Calibrated lower bound per dimension.
    #[getter]
    fn lower<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        out1(py, self.0.lower.clone())
    }
    /// Calibrated upper bound per dimension.
    #[getter]
    fn upper<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        out1(py, self.0.upper.clone())
    }
    fn __repr__(&self) -> String {
        format!(
            "Decision(t={}, flagged={}, uncertainty={}, ask={}, label_prob={})",
            self.0.t, self.0.flagged, self.0.uncertainty, self.0.ask, self.0.label_prob
        )
    }
}

/// One user's live session with one controller: per control step
/// `decide(state, input)` gives the action and its calibrated interval, and
/// once the person's intended action is known `feedback(intended)` calibrates.
///
///     Session(controller, method="acqr", alpha=None, gamma=None, beta=0.05,
///             query="always", label_seed=0, db=None, user=None,
///             adapt=None, adapt_replay=None, **params)
///     Session(None, action_dim=A, state_dim=0, input_dim=0, ...)   # your own predictions
///
/// `controller` is a `Controller` or a controller file. With `None` and
/// `action_dim`, the predictions are yours: `decide(state, input, lower=...,
/// mean=..., upper=...)` (state and input may be empty, or `state_dim` and
/// `input_dim` wide, for the log). With `db` (and `user`), the session is kept
/// in that SQLite file exactly as `cteleop serve` keeps it (the same file works
/// for both): reopening continues the user's calibration bit for bit, and
/// every feedback is committed before it returns. A point predictor is
/// calibrated with the additive score whatever method is named.
///
/// `query` says which steps ask the person for the intended action:
/// `"always"` (every step, the paper), `"random:P"`, `"flagged"` (only
/// U_t > beta; outside the coverage guarantee), `"uncertainty:PMIN,PMAX"` or
/// `"budget:LABELS,STEPS"`; `label_seed` seeds its draws (the same seed asks
/// the same steps, and a stored session keeps both). Each decision says
/// whether it `ask`s; a step not asked ends with `feedback(None)` (or
/// `skip()`), and the calibrator learns from the asked ones weighted by
/// 1 / p_t. Any policy but `"always"` needs a method that calibrates on a
/// fraction of the labels (not a published loop).
///
/// `adapt` makes the controller learn its user from the answers: `True`
/// (the defaults) or a dict of `every` (20), `epochs` (30), `lr` (0.0005),
/// `batch_size` (64), `replay_share` (0.5), `window` (2000), `seed` (0) and
/// `wait` (False); after every `every` answers a copy of the controller is
/// fine-tuned on them and takes over at a step boundary. `adapt_replay`
/// names the transitions CSV of the controller's training population, of
/// which each round replays `replay_share` (needed when it is above 0; its
/// first state, input and action columns, as many as the controller takes).
/// A persisted session keeps its versions: reopened, it decides with the
/// same weights. `adaptation` says what it has learnt.
#[pyclass(module = "conformal_teleop")]
pub struct Session {
    inner: Mutex<LocalSession>,
    client: bool,
    action_dim: usize,
    /// The session's id in the database, when persisted.
    id: Option<i64>,
}

/// `adapt=` as settings: `None`/`False` off, `True` the defaults, or a dict
/// (unknown keys refused), read through its JSON.
fn adapt_settings(v: &Bound<'_, PyAny>) -> PyResult<Option<AdaptSettings>> {
    if let Ok(on) = v.extract::<bool>() {
        return Ok(on.then(AdaptSettings::default));
    }
    if !v.is_instance_of::<PyDict>() {
        return Err(CalibrationError::new_err(
            "adapt: True, False, None or a dict of adaptation settings",
        ));
    }
    let json: String = v
        .py()
        .import("json")?
        .call_method1("dumps", (v,))?
        .extract()?;
    serde_json::from_str(&json)
        .map(Some)
        .map_err(|e| raise(format!("adapt: {e}")))
}

/// The session, locked: an SQLite connection may move between threads but
/// not be shared by them.
fn locked(inner: &Mutex<LocalSession>) -> PyResult<std::sync::MutexGuard<'_, LocalSession>> {
    inner
        .lock()
        .map_err(|_| CalibrationError::new_err("the session's store is poisoned"))
}

#[pymethods]
impl Session {
    #[new]
    #[pyo3(signature = (controller = None, *, action_dim = None, state_dim = 0, input_dim = 0,
        method = "acqr", alpha = None, gamma = None, beta = 0.05, query = "always", label_seed = 0,
        db = None, user = None, db_password_file = None, adapt = None, adapt_replay = None,
        **params))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        controller: Option<&Bound<'_, PyAny>>,
        action_dim: Option<usize>,
        state_dim: usize,
        input_dim: usize,
        method: &str,
        alpha: Option<f64>,
        gamma: Option<f64>,
        beta: f64,
        query: &str,
        label_seed: u64,
        db: Option<PathBuf>,
        user: Option<String>,
        db_password_file: Option<PathBuf>,
        adapt: Option<&Bound<'_, PyAny>>,
        adapt_replay: Option<PathBuf>,
        params: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let adapt = adapt.map(adapt_settings).transpose()?.flatten();
        let policy: QueryPolicy = query
            .parse()
            .map_err(|e| raise(format!("query={query:?}: {e}")))?;
        // A file path, sqlite:FILE or postgres://...: one string names the store.
        let db = db
            .map(|d| {
                d.to_str()
                    .ok_or_else(|| CalibrationError::new_err("db: not valid UTF-8"))?
                    .parse::<teleop_store::DbUrl>()
                    .and_then(|u| u.with_password_file(db_password_file.clone()))
                    .map_err(raise)
            })
            .transpose()?;
        if db.is_none() && db_password_file.is_some() {
            return Err(CalibrationError::new_err(
                "db_password_file: give the db it is the password of",
            ));
        }
        let handle = match (controller, action_dim) {
            (Some(_), Some(_)) => {
                return Err(CalibrationError::new_err(
                    "give a controller or action_dim (your own predictions), not both",
                ));
            }
            (None, None) => {
                return Err(CalibrationError::new_err(
                    "give a controller, or action_dim for your own predictions",
                ));
            }
            (None, Some(a)) => ModelHandle::client(PredictorDims {
                state: state_dim,
                input: input_dim,
                action: a,
            })
            .map_err(raise)?,
            (Some(c), None) => {
                let path = match c.downcast::<Controller>() {
                    Ok(c) => c.get().path.clone(),
                    Err(_) => c.extract::<PathBuf>().map_err(|_| {
                        CalibrationError::new_err("controller: a Controller or a file path")
                    })?,
                };
                ModelHandle::load(&path).map_err(raise)?
            }
        };
        let handle = match adapt_replay {
            Some(file) => {
                if adapt.is_none() {
                    return Err(CalibrationError::new_err(
                        "adapt_replay: the population of an adapting session; give adapt too",
                    ));
                }
                let t = teleop_data::Transitions::read_csv(&file)
                    .map_err(|e| raise(format!("adapt_replay: {e}")))?;
                // Its first columns, as many as the controller takes (as
                // `cteleop replay`, `ros2` and `serve` read a population).
                let rows =
                    teleop_store::replay_rows_for(&t, handle.predictor().dims()).map_err(raise)?;
                handle
                    .with_replay_population(std::sync::Arc::new(rows))
                    .map_err(raise)?
            }
            None => handle,
        };
        if let Some(a) = &adapt
            && a.replay_share > 0.0
            && handle.replay_population().is_none()
            && handle.predictor().quantile_controller().is_some()
        {
            return Err(CalibrationError::new_err(
                "adapt: replay_share is above 0 (default 0.5): give adapt_replay, the transitions CSV \
                 of the controller's training population, or adapt={\"replay_share\": 0}",
            ));
        }
        let client = handle.is_client();
        let action_dim = handle.predictor().dims().action;
        let settings = SessionSettings::new()
            .method(method_spec(method, alpha, gamma, params)?)
            .beta(beta)
            .query(policy)
            .label_seed(label_seed)
            .adapt(adapt)
            .check()
            .and_then(|s| s.for_kind(handle.predictor().kind()))
            .map_err(raise)?;
        match (db, user) {
            (Some(db), Some(user)) => {
                let stored = StoredSession::open(&db, Durability::Normal, &user, handle, settings)
                    .map_err(raise)?;
                Ok(Self {
                    id: Some(stored.id()),
                    inner: Mutex::new(LocalSession::Stored(stored)),
                    client,
                    action_dim,
                })
            }
            (None, None) => Ok(Self {
                inner: Mutex::new(LocalSession::Memory(
                    handle.new_session(settings).map_err(raise)?,
                )),
                client,
                action_dim,
                id: None,
            }),
            _ => Err(CalibrationError::new_err("db and user go together")),
        }
    }

    /// The action and its calibrated interval for `state` and `input` (and,
    /// in a session on your own predictions, your `lower`, `mean`, `upper`).
    #[pyo3(signature = (state = None, input = None, lower = None, mean = None, upper = None))]
    fn decide(
        &mut self,
        state: Option<&Bound<'_, PyAny>>,
        input: Option<&Bound<'_, PyAny>>,
        lower: Option<&Bound<'_, PyAny>>,
        mean: Option<&Bound<'_, PyAny>>,
        upper: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Decision> {
        let read = |v: Option<&Bound<'_, PyAny>>, name| match v {
            Some(x) => vector(x, name, None),
            None => Ok(Vec::new()),
        };
        let (s, u) = (read(state, "state")?, read(input, "input")?);
        let mut inner = locked(&self.inner)?;
        let d = match (lower, mean, upper, self.client) {
            (None, None, None, false) => inner.session_mut().decide(&s, &u),
            (Some(l), Some(m), Some(h), true) => {
                let a = Some(self.action_dim);
                let (l, m, h) = (vector(l, "lower", a)?, vector(m, "mean", a)?, vector(h, "upper", a)?);
                inner.session_mut().decide_with(&s, &u, &l, &m, &h)
            }
            (.., true) => {
                return Err(CalibrationError::new_err(
                    "a session on your own predictions takes lower, mean and upper with each decide",
                ));
            }
            (.., false) => {
                return Err(CalibrationError::new_err(
                    "a session on a controller computes lower, mean and upper itself: give state and input only",
                ));
            }
        }
        .map_err(raise)?;
        Ok(Decision(d.into()))
    }

    /// What the person intended at the pending decision: calibrates (and, when
    /// persisted, commits the step before returning). A persisted session
    /// logs where it came from, `source` (`"decided"`, `"person"` or
    /// `"query"`), and, when the step asked the person for help, their
    /// `answer` (e.g. `"goal:blue"`) and the `seconds` it took: the query log
    /// `queries()` reads back, as the server's.
    ///
    /// `intended=None` ends the step with no label (returns `None`): a step
    /// the query policy did not ask (`decision.ask` false), or one the person
    /// did not answer. A label for a step not asked is refused, and nothing
    /// changes.
    #[pyo3(signature = (intended, *, source=None, answer=None, seconds=None))]
    fn feedback(
        &mut self,
        intended: Option<&Bound<'_, PyAny>>,
        source: Option<&str>,
        answer: Option<String>,
        seconds: Option<f64>,
    ) -> PyResult<Option<Step>> {
        let y = intended
            .map(|y| vector(y, "intended", Some(self.action_dim)))
            .transpose()?;
        let source = source
            .map(|s| {
                IntentSource::from_name(s).ok_or_else(|| {
                    CalibrationError::new_err(format!(
                        "source must be \"decided\", \"person\" or \"query\", not {s:?}"
                    ))
                })
            })
            .transpose()?;
        let query = match (answer, seconds) {
            (None, None) => None,
            (Some(answer), Some(seconds)) => Some(QueryAnswer { answer, seconds }),
            _ => {
                return Err(CalibrationError::new_err(
                    "answer and seconds come together (the query this step answers)",
                ));
            }
        };
        let origin = StepOrigin::new(source, query).map_err(raise)?;
        let mut inner = locked(&self.inner)?;
        let Some(y) = y else {
            inner.skip_from(&origin).map_err(raise)?;
            return Ok(None);
        };
        let step = inner.feedback_from(&y, &origin).map_err(|e| match e {
            // The session's refusal, with the Python way to end the step.
            teleop_store::Error::Session {
                source: teleop_session::Error::NotAsked { t, label_prob },
            } => CalibrationError::new_err(format!(
                "step {t} was not asked (label_prob = {label_prob}): the query policy takes no label for it; \
                 end it with feedback(None)"
            )),
            e => raise(e),
        })?;
        Ok(Some(step.into()))
    }

    /// Ends the pending step with no label: `feedback(None)`.
    fn skip(&mut self) -> PyResult<()> {
        locked(&self.inner)?
            .skip_from(&StepOrigin::default())
            .map_err(raise)
    }

    /// A persisted session's ask-for-help queries as JSON (`count`, `rate`,
    /// `seconds_per_query`, `sources`, `queries`, as
    /// `GET /v1/sessions/{id}/queries`); `None` in memory.
    fn queries(&self) -> PyResult<Option<String>> {
        match locked(&self.inner)?.queries().map_err(raise)? {
            None => Ok(None),
            Some(q) => serde_json::to_string(&q).map(Some).map_err(raise),
        }
    }

    /// Steps ended so far, with a label or without (across restarts).
    #[getter]
    fn steps(&self) -> PyResult<u64> {
        Ok(locked(&self.inner)?.session().steps())
    }

    /// Of `steps`, those the query policy asked for the intended action
    /// (labels asked; all of them under `query="always"`).
    #[getter]
    fn asked(&self) -> PyResult<u64> {
        Ok(locked(&self.inner)?.session().asked())
    }

    /// The method, beta and query policy in force, as JSON (`{"method": {...},
    /// "beta": ..., "query": ..., "label_seed": ...}`; `query` and
    /// `label_seed` are left out at their defaults).
    #[getter]
    fn settings(&self) -> PyResult<String> {
        serde_json::to_string(locked(&self.inner)?.session().settings()).map_err(raise)
    }

    /// What the controller has learnt of its user, as JSON (`version`
    /// deciding now, 0 for the controller given; `answers` kept;
    /// `took_over_at`, the step each version took over; `training`;
    /// `refused` rounds and why); `None` when the session does not adapt.
    #[getter]
    fn adaptation(&self) -> PyResult<Option<String>> {
        match locked(&self.inner)?.session().adaptation() {
            None => Ok(None),
            Some(a) => serde_json::to_string(&a.summary()).map(Some).map_err(raise),
        }
    }

    /// The version of the controller deciding now (0: the one given).
    #[getter]
    fn controller_version(&self) -> PyResult<u32> {
        Ok(locked(&self.inner)?.session().controller_version())
    }

    /// The calibrator's state as JSON (what `Calibrator.from_state` resumes).
    fn state(&self) -> PyResult<String> {
        serde_json::to_string(&locked(&self.inner)?.session().calibrator().state()).map_err(raise)
    }

    /// The session's id in the database, when persisted.
    #[getter]
    fn id(&self) -> Option<i64> {
        self.id
    }

    fn __repr__(&self) -> String {
        locked(&self.inner)
            .map(|s| {
                let s = s.session();
                format!(
                    "Session(method={:?}, query={:?}, steps={}, asked={}, persisted={})",
                    s.settings().method().name(),
                    s.settings().query().to_string(),
                    s.steps(),
                    s.asked(),
                    self.id.is_some()
                )
            })
            .unwrap_or_else(|e| format!("Session(<{e}>)"))
    }
}
