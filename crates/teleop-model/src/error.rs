//! The crate's error type.

use std::path::PathBuf;

/// A reader's own error, kept as the [`Error`]'s source.
pub type Cause = Box<dyn std::error::Error + Send + Sync + 'static>;

/// Result alias used throughout `teleop-model`.
pub type Result<T> = std::result::Result<T, Error>;

/// Everything that can go wrong when loading, running or training a network.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// Reading or writing a file failed.
    #[error("I/O error on {path}")]
    Io {
        /// The file involved.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The file is not a valid safetensors file, or serialising failed.
    #[error("invalid safetensors data in {path}")]
    SafeTensors {
        /// The file involved.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: safetensors::SafeTensorError,
    },
    /// tract cannot read, optimise or run an ONNX graph.
    #[error("{path}: {stage}: {source:#}")]
    OnnxGraph {
        /// The file involved.
        path: PathBuf,
        /// What was being done: "not a readable ONNX model", "running the graph".
        stage: &'static str,
        /// tract's error.
        #[source]
        source: Cause,
    },
    /// An ONNX graph's metadata does not say how its input splits into state
    /// and joystick widths, and the caller did not either
    /// ([`crate::LoadOptions`]).
    #[error(
        "{path}: the input is {width} wide (S + L) but the model's metadata gives no state_dim and input_dim: pass --state-dim or --input-dim (cteleop replay otherwise takes them from the recording's columns), or add them to the model (onnx.helper.set_model_props)"
    )]
    OnnxSplitUnknown {
        /// The file involved.
        path: PathBuf,
        /// The input's width, S + L.
        width: usize,
    },
    /// An ONNX model does not follow a controller's conventions.
    #[error("{path}: {reason}")]
    Onnx {
        /// The file involved.
        path: PathBuf,
        /// What is wrong: names the graph's inputs and outputs and their shapes, or the op.
        reason: String,
    },
    /// A chain MLP's sidecar is missing, malformed, or does not fit its tensors.
    #[error("{path}: {reason}")]
    Sidecar {
        /// The sidecar or weight file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A client predictor was asked to predict: its predictions come with
    /// each decision.
    #[error("this controller runs in the client: send lower, mean and upper with each decision")]
    ClientPredictions,
    /// A declared width is out of range.
    #[error("{what} = {value} is out of range (1 to {max} for action_dim, 0 to {max} otherwise)")]
    InvalidWidth {
        /// Which width.
        what: &'static str,
        /// The value given.
        value: usize,
        /// The largest allowed.
        max: usize,
    },
    /// A PyTorch checkpoint could not be read (not a zip or pickle torch
    /// wrote, a truncated or corrupted storage).
    #[error("{path}: not a readable PyTorch checkpoint ({reading}): {source}")]
    Checkpoint {
        /// The file involved.
        path: PathBuf,
        /// What was being read: "the file", "tensor `enc.0.weight`".
        reading: String,
        /// The reader's error.
        #[source]
        source: Cause,
    },
    /// A required tensor is absent from the file.
    #[error("{path}: missing tensor `{key}`")]
    MissingTensor {
        /// The file involved.
        path: PathBuf,
        /// The tensor name, e.g. `enc.4.weight`.
        key: String,
    },
    /// A tensor has a dtype other than `F32`.
    #[error("{path}: tensor `{key}` has dtype {got}, expected {expected}")]
    WrongDtype {
        /// The file involved.
        path: PathBuf,
        /// The tensor name.
        key: String,
        /// The dtype required.
        expected: &'static str,
        /// The dtype found (debug rendering of the safetensors dtype).
        got: String,
    },
    /// A tensor has an unexpected shape.
    #[error("{path}: tensor `{key}` has shape {got:?}, expected {expected:?}")]
    ShapeMismatch {
        /// The file involved.
        path: PathBuf,
        /// The tensor name.
        key: String,
        /// The shape required (from the metadata or from the other layers).
        expected: Vec<usize>,
        /// The shape found.
        got: Vec<usize>,
    },
    /// A `__metadata__` entry could not be parsed.
    #[error("{path}: metadata entry `{key}` has invalid value {value:?}")]
    InvalidMetadata {
        /// The file involved.
        path: PathBuf,
        /// The metadata key.
        key: String,
        /// The offending value.
        value: String,
    },
    /// The file holds a network of another kind than the one requested.
    #[error("{path}: file holds a {got} network, expected {expected}")]
    KindMismatch {
        /// The file involved.
        path: PathBuf,
        /// The kind requested.
        expected: &'static str,
        /// The kind found.
        got: &'static str,
    },
    /// A slice or buffer has the wrong length.
    #[error("{what}: expected length {expected}, got {got}")]
    DimensionMismatch {
        /// What was being checked, e.g. `"state"`.
        what: &'static str,
        /// The length required.
        expected: usize,
        /// The length given.
        got: usize,
    },
    /// An input value is NaN, infinite or too large for the network's `f32`.
    #[error("{what}[{index}] = {value} is not a finite f32 (|x| <= 3.4e38)")]
    OutOfF32Range {
        /// Which vector (`"state"`, `"input"`).
        what: &'static str,
        /// Index within it.
        index: usize,
        /// The value.
        value: f64,
    },
    /// A flat row-major buffer is not a whole number of rows.
    #[error("{what}: length {len} is not a multiple of the row width {width}")]
    RaggedRows {
        /// Which buffer.
        what: &'static str,
        /// Its length.
        len: usize,
        /// The row width.
        width: usize,
    },
    /// Training data holds a NaN or infinite value.
    #[error("{what}: non-finite value {value} at row {row}, column {column}")]
    NonFinite {
        /// Which buffer (`"x"` or `"y"`).
        what: &'static str,
        /// Row index.
        row: usize,
        /// Column index.
        column: usize,
        /// The value found.
        value: f64,
    },
    /// A network dimension is invalid (zero, or inconsistent with the others).
    #[error("invalid network dimension {field} = {value}")]
    InvalidDimension {
        /// The field, e.g. `"hidden_dim"`.
        field: &'static str,
        /// The value given.
        value: usize,
    },
    /// A numeric parameter is out of range.
    #[error("parameter {name} = {value} is out of range ({range})")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// Value given.
        value: f64,
        /// The accepted range, in words.
        range: &'static str,
    },
    /// Not enough data to do the requested operation.
    #[error("{what}: need at least {needed} rows, got {got}")]
    NotEnoughData {
        /// What was attempted.
        what: &'static str,
        /// Rows required.
        needed: usize,
        /// Rows available.
        got: usize,
    },
    /// An ensemble needs at least one member, all with the same dimensions.
    #[error("ensemble member {index} is incompatible: {reason}")]
    IncompatibleMember {
        /// Member index.
        index: usize,
        /// Why.
        reason: &'static str,
    },
    /// A fine-tuning round did not lower the loss on its own rows, or left a non-finite
    /// loss or weight: its weights are refused.
    #[error("fine-tuning diverged: the loss went from {loss_before} to {loss_after}")]
    Diverged {
        /// The loss of the starting weights.
        loss_before: f64,
        /// The loss after the round (NaN, infinite or not lower).
        loss_after: f64,
    },
    /// A worker thread panicked during training (a bug).
    #[error("a training worker thread panicked")]
    WorkerPanicked,
}
