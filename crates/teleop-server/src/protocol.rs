//! JSON messages of the server, over HTTP and the WebSocket stream.
//!
//! Non-finite numbers (an unbounded interval's `inf` bounds and `U`, PID's
//! `NaN` alpha) are sent as `null`.

use serde::{Deserialize, Serialize};
use teleop_session::{Decision, SessionSettings, StepRecord};

use teleop_store::query::{IntentSource, QueryAnswer};

/// `POST /v1/sessions`: create or open the session of `user` with the
/// controller at `model`, or (`"predictor": "client"`) with the client's own
/// predictions of `action_dim` values. Omitted settings take the stored
/// session's values, or the defaults for a new session.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, utoipa::ToSchema)]
pub struct OpenRequest {
    /// User name (1 to 256 bytes).
    pub user: String,
    /// Controller path (safetensors, `.pt` or `.pth`, with a `<name>.json`
    /// sidecar for your own chain MLP; `.onnx` in a build with the `onnx`
    /// feature) inside the server's model folders; empty or absent with `"predictor": "client"`.
    #[serde(default)]
    pub model: String,
    /// Where the predictions come from: `model` (default) or `client`.
    #[serde(default)]
    pub predictor: PredictorSource,
    /// Action width `A` of a client predictor's predictions (required with
    /// `"predictor": "client"`, 1 to 4096).
    #[serde(default)]
    pub action_dim: Option<usize>,
    /// State width a client sends with each decision for the log (default 0).
    #[serde(default)]
    pub state_dim: Option<usize>,
    /// Input width a client sends with each decision for the log (default 0).
    #[serde(default)]
    pub input_dim: Option<usize>,
    /// Calibration method name (`acqr`, `pid`, `dtaci`, `persistent-*`, ...;
    /// the names of [`conformal::MethodKind`]).
    #[serde(default)]
    pub method: Option<String>,
    /// Target miscoverage.
    #[serde(default)]
    pub alpha: Option<f64>,
    /// ACI step size (only the methods that have one: `acqr`, `acqr-paper`,
    /// `persistent-acqr`).
    #[serde(default)]
    pub gamma: Option<f64>,
    /// Score floor.
    #[serde(default)]
    pub epsilon: Option<f64>,
    /// Uncertainty threshold (may change between openings).
    #[serde(default)]
    pub beta: Option<f64>,
    /// When to ask for the intended action: `always` (default), `random:P`,
    /// `flagged`, `uncertainty:PMIN,PMAX` or `budget:LABELS,STEPS`
    /// ([`teleop_session::QueryPolicy`]); each decision says whether it asks
    /// (`ask`) and with which probability (`label_prob`). Fixed for the
    /// session, like the method.
    #[serde(default)]
    #[schema(example = "budget:25,100")]
    pub query: Option<String>,
    /// Seed of the query policy's draws (default 0); fixed for the session.
    #[serde(default)]
    pub label_seed: Option<u64>,
    /// Whether, and how, the controller learns this user from the answers
    /// (`{"every": 20}` takes the rest as defaults; unknown fields and
    /// values out of range are refused). A `replay_share` above 0 (the
    /// default 0.5) needs the server's `--adapt-replay` population. Fixed for
    /// the session, like the method: omitted, a stored session keeps its own.
    #[serde(default)]
    pub adapt: Option<teleop_session::AdaptSettings>,
}

/// Where a session's predictions come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum PredictorSource {
    /// The controller file named by `model`.
    #[default]
    Model,
    /// The client's own controller: `lower`, `mean` and `upper` come with
    /// each decide.
    Client,
}

/// The reply to [`OpenRequest`] and `GET /v1/sessions/{id}`.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct SessionReply {
    /// Session id, used in every other path.
    pub session: i64,
    /// User name.
    pub user: String,
    /// Controller path (canonical), or `client:SxLxA` for a client predictor.
    pub model: String,
    /// What kind of predictor: `quantile` or `point` (a controller file), or
    /// `client`.
    pub predictor: &'static str,
    /// What computes the predictions: `paper-network`, `chain`,
    /// `onnx-fast-path`, `onnx-tract` or `client`.
    pub engine: &'static str,
    /// The calibration method's name.
    pub method: &'static str,
    /// Calibration settings in force: the method with every parameter, and beta.
    pub settings: SessionSettings,
    /// Acknowledged steps so far (the next decision is step `steps`).
    pub steps: u64,
    /// Robot state dimension `S`.
    pub state_dim: usize,
    /// Input dimension `L`.
    pub input_dim: usize,
    /// Action dimension `A`.
    pub action_dim: usize,
    /// What the controller has learnt of its user, when the session adapts
    /// (`settings.adapt`): the version deciding now, the answers kept, the
    /// step each version took over, refused rounds.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub adaptation: Option<teleop_session::AdaptationSummary>,
}

/// A message from the client: over the WebSocket tagged by `type`; over
/// HTTP the body of `/decide` or `/feedback` without `type`.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize, utoipa::ToSchema)]
#[serde(tag = "type", rename_all = "lowercase")]
pub enum ClientMessage {
    /// Decide for this state and input.
    Decide(DecideRequest),
    /// The intended action for the pending decision.
    Feedback(FeedbackRequest),
}

/// Body of a decide request.
#[derive(Debug, Clone, PartialEq, Default, Deserialize, Serialize, utoipa::ToSchema)]
pub struct DecideRequest {
    /// Echoed in the reply, to match replies to requests.
    #[serde(default)]
    pub seq: Option<u64>,
    /// Robot state, `S` values (for a client predictor, what it declared;
    /// default none).
    #[serde(default)]
    pub state: Vec<f64>,
    /// Low-dimensional input, `L` values (likewise).
    #[serde(default)]
    pub input: Vec<f64>,
    /// A client predictor's prediction: lower bound, `A` values.
    #[serde(default)]
    pub lower: Option<Vec<f64>>,
    /// A client predictor's point prediction, `A` values.
    #[serde(default)]
    pub mean: Option<Vec<f64>>,
    /// A client predictor's upper bound, `A` values.
    #[serde(default)]
    pub upper: Option<Vec<f64>>,
}

/// Body of a feedback request.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize, utoipa::ToSchema)]
pub struct FeedbackRequest {
    /// Echoed in the reply.
    #[serde(default)]
    pub seq: Option<u64>,
    /// If given, must equal the pending decision's `t` (else `stale_feedback`).
    #[serde(default)]
    pub t: Option<u64>,
    /// The action the person intended, `A` values; `null` ends the step
    /// with no label (the query policy did not ask, or the person did not
    /// answer). Required: a missing `action` is refused, not taken for no
    /// label. A label for a step the policy did not ask is `not_asked`.
    #[serde(deserialize_with = "present")]
    #[schema(value_type = Option<Vec<f64>>)]
    pub action: Option<Vec<f64>>,
    /// Where `action` came from, kept in the step log (`decided`, `person`
    /// or `query`; omitted: not stated).
    #[serde(default)]
    pub source: Option<IntentSource>,
    /// The answer to the ask-for-help query this step raised, and its cost
    /// in seconds; implies the source `query`.
    #[serde(default)]
    pub query: Option<QueryAnswer>,
}

/// `action`: required, and `null` for no label.
fn present<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Option<Vec<f64>>, D::Error> {
    Option::<Vec<f64>>::deserialize(d)
}

/// Reply to a decide request: `{"type": "decision", "seq": .., "t": ..,
/// "action": [..], "lower": [..], "upper": [..], "uncertainty": .., "flagged":
/// .., "kind": .., "ask": .., "label_prob": ..}` (the fields of [`Decision`];
/// `null` bounds and `U` when unbounded).
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct DecisionReply<'a> {
    /// Always `"decision"`.
    #[serde(rename = "type")]
    pub kind_tag: &'static str,
    /// The request's `seq`.
    pub seq: Option<u64>,
    /// The decision.
    #[serde(flatten)]
    pub decision: Decision<'a>,
}

impl<'a> DecisionReply<'a> {
    /// The reply for `d`.
    pub fn new(seq: Option<u64>, d: &Decision<'a>) -> Self {
        Self {
            kind_tag: "decision",
            seq,
            decision: *d,
        }
    }
}

/// Reply to a feedback request, sent after the step is committed.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct StepReply {
    /// Always `"step"`.
    #[serde(rename = "type")]
    pub kind_tag: &'static str,
    /// The request's `seq`.
    pub seq: Option<u64>,
    /// Step index (the decision's `t`).
    pub t: u64,
    /// Whether the step ended with the intended action (`false`: no label;
    /// `err`, `score`, `alpha` and `lambda` are then `null`).
    pub labelled: bool,
    /// Whether the intended action fell outside the interval.
    pub err: Option<bool>,
    /// Nonconformity score of the intended action.
    #[schema(value_type = Option<f64>)]
    pub score: f64,
    /// `alpha_t` used (`null` for PID).
    #[schema(value_type = Option<f64>)]
    pub alpha: f64,
    /// `lambda_t` used (`null` if unbounded or empty).
    #[schema(value_type = Option<f64>)]
    pub lambda: f64,
    /// `U_t`.
    #[schema(value_type = Option<f64>)]
    pub uncertainty: f64,
    /// Whether the decision was flagged.
    pub flagged: bool,
    /// Steps acknowledged so far, this one included.
    pub steps: u64,
    /// Of `steps`, those the query policy asked.
    pub asked: u64,
}

impl StepReply {
    /// The reply for step `rec` of a session that has asked `asked` steps.
    pub fn new(seq: Option<u64>, rec: &StepRecord<'_>, asked: u64) -> Self {
        Self {
            kind_tag: "step",
            seq,
            t: rec.n,
            labelled: rec.step.is_some(),
            err: rec.step.map(|s| s.err),
            score: rec.step.map_or(f64::NAN, |s| s.score),
            alpha: rec.step.map_or(f64::NAN, |s| s.alpha),
            lambda: rec.step.map_or(f64::NAN, |s| s.lambda),
            uncertainty: rec.uncertainty,
            flagged: rec.flagged,
            steps: rec.n + 1,
            asked,
        }
    }
}

/// An error reply: `{"type":"error","seq":..,"code":..,"message":..}`.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct ErrorReply {
    /// Always `"error"`.
    #[serde(rename = "type")]
    pub kind_tag: &'static str,
    /// The request's `seq`, when it could be read.
    pub seq: Option<u64>,
    /// Machine-readable code (`bad_request`, `dimension_mismatch`, ...).
    pub code: &'static str,
    /// Human-readable explanation.
    pub message: String,
    /// When the same request may succeed if tried again after this many
    /// milliseconds (`session_elsewhere`: the owner's lease has this long
    /// left; `store_unavailable`), else absent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub retry_after_ms: Option<u64>,
}
