//! Errors of the calibration core.

/// What can go wrong configuring or feeding a calibrator.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The target miscoverage `alpha` is outside (0, 1).
    #[error("alpha must be in (0, 1), got {value}")]
    InvalidAlpha {
        /// The value given.
        value: f64,
    },
    /// The initial miscoverage `alpha_1` is outside (0, 1).
    #[error("initial alpha_1 must be in (0, 1), got {value}")]
    InvalidInitialAlpha {
        /// The value given.
        value: f64,
    },
    /// The step size `gamma` is not a positive finite number.
    #[error("gamma must be a positive finite number, got {value}")]
    InvalidGamma {
        /// The value given.
        value: f64,
    },
    /// The half-width floor `epsilon` is not a positive finite number.
    #[error("epsilon must be a positive finite number, got {value}")]
    InvalidEpsilon {
        /// The value given.
        value: f64,
    },
    /// A sliding window of zero scores was asked for.
    #[error("the score window must hold at least 1 score, got {value}")]
    InvalidWindow {
        /// The value given.
        value: usize,
    },
    /// The uncertainty threshold `beta` is negative or not finite.
    #[error("beta must be a finite number >= 0, got {value}")]
    InvalidBeta {
        /// The value given.
        value: f64,
    },
    /// A rolling-coverage window of zero steps was asked for.
    #[error("the rolling window must span at least 1 step, got {value}")]
    InvalidRollingWindow {
        /// The value given.
        value: usize,
    },
    /// The output dimension is zero.
    #[error("the output dimension must be at least 1")]
    ZeroDimension,
    /// A vector has the wrong length.
    #[error("{what} has {got} values, expected {expected}")]
    DimensionMismatch {
        /// Which vector (`lower`, `mean`, `upper`, `truth`).
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Given length.
        got: usize,
    },
    /// A value is NaN or infinite.
    #[error("{what}[{index}] is not finite ({value})")]
    NonFinite {
        /// Which vector.
        what: &'static str,
        /// Index within it.
        index: usize,
        /// The value.
        value: f64,
    },
    /// The predicted lower quantile lies above the upper one.
    #[error("predicted quantiles cross in dimension {index}: lower {lower} > upper {upper}")]
    QuantilesCrossed {
        /// The dimension.
        index: usize,
        /// Predicted lower quantile.
        lower: f64,
        /// Predicted upper quantile.
        upper: f64,
    },
    /// `observe` was called without a pending `interval`.
    #[error("observe() needs a prediction first: call interval() before observe()")]
    NoPendingPrediction,
    /// A label's probability of being asked is not in (0, 1].
    #[error(
        "label_prob must be in (0, 1] (the probability, known before the answer, that this step was going to be asked), got {value}"
    )]
    InvalidLabelProb {
        /// The value given.
        value: f64,
    },
    /// The method learns from every step's truth and cannot take a step
    /// without a label, nor weight one by its probability.
    #[error(
        "{method} takes a label at every step (the published loops reproduce the paper's arithmetic); a step without one, or a label asked with probability below 1, needs iqt, acqr, pid, dtaci or a persistent method"
    )]
    NoIntermittent {
        /// The method.
        method: &'static str,
    },
    /// Saved state is inconsistent (for instance, edited by hand).
    #[error("saved calibrator state is invalid: {reason}")]
    InvalidState {
        /// What is wrong.
        reason: &'static str,
    },
    /// A statistic needs more data than it was given.
    #[error("{what} needs at least {needed} values per group, got {got}")]
    NotEnoughData {
        /// Which statistic.
        what: &'static str,
        /// Minimum count.
        needed: usize,
        /// Count given.
        got: usize,
    },
    /// Every value of a sample is the same: a t statistic is undefined.
    #[error("{what}: every value is the same, no variance to test against")]
    NoVariation {
        /// Which statistic.
        what: &'static str,
    },
    /// The DtACI grid of step sizes is empty.
    #[error("the DtACI step-size grid must hold at least one gamma")]
    EmptyGammaGrid,
    /// The DtACI mixing weight `sigma` is outside [0, 1).
    #[error("sigma must be in [0, 1), got {value}")]
    InvalidSigma {
        /// The value given.
        value: f64,
    },
    /// The DtACI learning rate `eta` is not a positive finite number.
    #[error("eta must be a positive finite number, got {value}")]
    InvalidEta {
        /// The value given.
        value: f64,
    },
    /// The DtACI local interval length `I` is below 2.
    #[error("the DtACI interval length must be at least 2 steps, got {value}")]
    InvalidIntervalLength {
        /// The value given.
        value: usize,
    },
    /// The tracker's learning rate is not a positive finite number.
    #[error("the learning rate must be a positive finite number, got {value}")]
    InvalidLearningRate {
        /// The value given.
        value: f64,
    },
    /// The integrator gain `K_I` is negative or not finite.
    #[error("the integrator gain K_I must be a finite number >= 0, got {value}")]
    InvalidIntegratorGain {
        /// The value given.
        value: f64,
    },
    /// The saturation constant `C_sat` is not a positive finite number.
    #[error("the saturation constant C_sat must be a positive finite number, got {value}")]
    InvalidSaturation {
        /// The value given.
        value: f64,
    },
    /// No calibration method has this name.
    #[error(
        "unknown calibration method `{name}` (one of: {})",
        crate::MethodKind::names()
    )]
    UnknownMethod {
        /// The name given.
        name: String,
    },
    /// A parameter was set on a method that does not have it.
    #[error("{method} has no parameter `{parameter}`")]
    NotAParameter {
        /// The method.
        method: &'static str,
        /// The parameter.
        parameter: &'static str,
    },
    /// The published-code arithmetic was asked for a method the authors did
    /// not publish.
    #[error("the published code has no loop for {method} (only acqr and qr)")]
    NoPaperLoop {
        /// The method.
        method: &'static str,
    },
    /// A setting the published loop does not have was asked of it.
    #[error(
        "the published loop has no `{setting}` setting (it uses alpha, gamma and the multiplicative score's epsilon)"
    )]
    NotInPaperLoop {
        /// The setting.
        setting: &'static str,
    },
    /// Warm-start scores were given to a method that does not take them.
    #[error("{method} takes no warm start (only split-cqr and the persistent-* methods do)")]
    NoWarmStart {
        /// The method.
        method: &'static str,
    },
    /// A saved state is for another method or dimension than expected.
    #[error(
        "the saved state is for {saved} with {saved_dim} outputs, not {expected} with {expected_dim}"
    )]
    StateMismatch {
        /// The saved method.
        saved: &'static str,
        /// The saved output dimension.
        saved_dim: usize,
        /// The method expected.
        expected: &'static str,
        /// The output dimension expected.
        expected_dim: usize,
    },
    /// The initial quantile `q_1` is not finite.
    #[error("the initial quantile q_1 must be finite, got {value}")]
    InvalidInitialQuantile {
        /// The value given.
        value: f64,
    },
    /// A score scale (the fallback of the adaptive learning rate) is not a
    /// positive finite number.
    #[error("the score scale must be a positive finite number, got {value}")]
    InvalidScale {
        /// The value given.
        value: f64,
    },
    /// A window of zero steps was asked for where one is needed (the
    /// tracker's learning-rate window).
    #[error("the {what} window must span at least 1 step, got {value}")]
    InvalidStepWindow {
        /// Which window.
        what: &'static str,
        /// The value given.
        value: usize,
    },
}

/// Result with this crate's [`Error`].
pub type Result<T> = std::result::Result<T, Error>;
