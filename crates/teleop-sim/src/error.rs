//! Errors of the simulators.

use std::path::PathBuf;

/// What can go wrong configuring a simulator or writing its output.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A slice had the wrong length.
    #[error("{what}: expected {expected} values, got {got}")]
    DimensionMismatch {
        /// What was being checked.
        what: &'static str,
        /// The required length.
        expected: usize,
        /// The length supplied.
        got: usize,
    },
    /// A parameter is outside its valid range.
    #[error("invalid {name} = {value}: {reason}")]
    InvalidParameter {
        /// The parameter.
        name: &'static str,
        /// The value supplied.
        value: f64,
        /// The accepted range.
        reason: &'static str,
    },
    /// The input scheme does not apply to the environment.
    #[error("input scheme `{scheme}` does not apply to environment `{env}`")]
    UnsupportedScheme {
        /// The environment.
        env: &'static str,
        /// The scheme.
        scheme: String,
    },
    /// A name on the command line or in a spec is not known.
    #[error("unknown {what} `{value}` (expected one of: {expected})")]
    UnknownName {
        /// What kind of name.
        what: &'static str,
        /// The name given.
        value: String,
        /// The accepted names.
        expected: &'static str,
    },
    /// The controller did not bring a demonstration to its goal.
    #[error(
        "trajectory {traj} did not reach its goal within {steps} steps (distance {distance} m)"
    )]
    GoalNotReached {
        /// Index of the trajectory.
        traj: usize,
        /// The step budget.
        steps: usize,
        /// Remaining end-effector distance to the goal, metres.
        distance: f64,
    },
    /// An annotation file lacks a column a label file needs, or has one too
    /// many (`cteleop fit-annotator`: a label file has inputs `u0`, `u1`).
    #[error("{path}: row {row}, column `{column}`: {reason}")]
    AnnotationColumn {
        /// The file.
        path: PathBuf,
        /// 1-based data row (0 = the header).
        row: usize,
        /// The column.
        column: String,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// Too few rows of a label file match a step of its reference to fit a
    /// model of the annotator.
    #[error(
        "{path}: {got} rows match a step of {reference} with a previous step (row {row} is the last), \
         fitting needs at least {need}"
    )]
    TooFewSteps {
        /// The label file.
        path: PathBuf,
        /// The reference (H*) file.
        reference: PathBuf,
        /// 1-based data row of the last row read (0 if none).
        row: usize,
        /// Usable steps found.
        got: usize,
        /// Steps needed.
        need: usize,
    },
    /// A least-squares system of the annotator fit has no unique solution
    /// (the reference inputs do not vary, or the data has too few steps).
    #[error("annotator fit: the least-squares system for label axis {axis} is singular")]
    SingularFit {
        /// The label axis (0 = `u0`, 1 = `u1`).
        axis: usize,
    },
    /// A fitted input scheme was named but no annotations were given.
    #[error(
        "input scheme `{name}` is fitted to the authors' annotations at run time: give their \
         folder (`human_annotations/`, e.g. `cteleop generate --annotations DIR`)"
    )]
    AnnotationsRequired {
        /// The scheme's name.
        name: String,
    },
    /// The transitions table rejected a row.
    #[error("transitions table: {source}")]
    Data {
        /// The underlying error.
        #[from]
        source: teleop_data::Error,
    },
    /// A picture could not be written.
    #[error("{path}: {source}")]
    Plot {
        /// The file.
        path: PathBuf,
        /// The drawing backend's error.
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}

/// Result of the simulators.
pub type Result<T> = std::result::Result<T, Error>;
