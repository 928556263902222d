//! Errors of a session.

/// What can go wrong configuring or stepping a session. A call that returns
/// an error has changed nothing.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The calibration core refused a setting or a value.
    #[error("calibration: {source}")]
    Calibration {
        /// The calibrator's error.
        #[from]
        source: conformal::Error,
    },
    /// The controller refused its input or failed.
    #[error("controller: {source}")]
    Model {
        /// The model's error.
        #[from]
        source: teleop_model::Error,
    },
    /// A vector has the wrong length.
    #[error("{what} has {got} values, expected {expected}")]
    DimensionMismatch {
        /// Which vector (`state`, `input`, `action`, `lower`, ...).
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Given length.
        got: usize,
    },
    /// A value is NaN, infinite, or beyond the `f32` range the controllers
    /// compute in (`|x| > 3.4e38`).
    #[error("{what}[{index}] = {value} is not a finite f32 value")]
    NonFinite {
        /// Which vector.
        what: &'static str,
        /// Index within it.
        index: usize,
        /// The value.
        value: f64,
    },
    /// `feedback` was called without a pending decision.
    #[error("feedback needs a decision first: call decide before feedback")]
    NoPendingDecision,
    /// A saved calibrator has another action width than the controller.
    #[error("the saved calibrator has {stored} action dimensions, the controller {model}")]
    ModelDimensions {
        /// The saved calibrator's width.
        stored: usize,
        /// The controller's width.
        model: usize,
    },
    /// A point predictor's zero-width interval cannot be scaled: it takes the
    /// additive score (see `ValidSessionSettings::for_kind`).
    #[error(
        "a point predictor is calibrated with the additive score (mean -+ lambda), not the multiplicative one"
    )]
    PointNeedsAdditiveScore,
    /// A setting is outside the range a live session accepts.
    #[error("{name} = {value} is outside the range a session accepts ({range})")]
    SettingOutOfRange {
        /// The setting.
        name: &'static str,
        /// The value given.
        value: f64,
        /// The accepted range, in words.
        range: &'static str,
    },
    /// A query policy that does not parse or is out of range.
    #[error("query policy: {reason}")]
    InvalidQueryPolicy {
        /// What is wrong, naming the value.
        reason: String,
    },
    /// A label for a step the policy did not ask.
    #[error("step {t} was not asked (p_t = {label_prob}): end it with no label")]
    NotAsked {
        /// The pending step.
        t: u64,
        /// Its probability of being asked.
        label_prob: f64,
    },
    /// Adaptation asked of a controller whose weights we cannot fine-tune.
    #[error(
        "adapt needs the paper's quantile controller (its weights are fine-tuned on the answers); this controller is {kind}"
    )]
    NotAdaptable {
        /// The controller's kind (`chain`, `onnx`, `ensemble`, `client`).
        kind: &'static str,
    },
    /// A replay population for a session that does not adapt, or of the
    /// wrong widths.
    #[error("replay population: {reason}")]
    ReplayPopulation {
        /// What is wrong.
        reason: String,
    },
    /// Stored answers that do not fit this session's controller or window.
    #[error("stored answers: {reason}")]
    StoredAnswers {
        /// What is wrong.
        reason: String,
    },
    /// Stored adapted versions that do not fit this session.
    #[error("adapted version {version}: {reason}")]
    AdaptedVersion {
        /// The version.
        version: u32,
        /// What is wrong.
        reason: String,
    },
    /// A query policy other than `always` with a method that needs every
    /// label (the published loops).
    #[error(
        "query policy {policy} needs a method that calibrates on a fraction of the labels; {method} needs every one"
    )]
    PolicyNeedsIntermittent {
        /// The policy.
        policy: String,
        /// The method.
        method: &'static str,
    },
}

/// Result with this crate's [`Error`].
pub type Result<T> = std::result::Result<T, Error>;
