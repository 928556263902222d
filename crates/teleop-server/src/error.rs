//! Errors of the live system.

use std::path::PathBuf;

/// What can go wrong running, persisting or serving a session.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The store refused or failed (see [`teleop_store::Error`]).
    #[error(transparent)]
    Store(#[from] teleop_store::Error),
    /// A request asks for something its session cannot do.
    #[error("invalid request: {reason}")]
    InvalidRequest {
        /// What is wrong with it.
        reason: &'static str,
    },
    /// A file or socket operation failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or address concerned.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The feedback names a step other than the pending decision.
    #[error("feedback is for step {got}, but the pending decision is step {expected}")]
    StaleFeedback {
        /// The pending decision's step.
        expected: u64,
        /// The step the feedback named.
        got: u64,
    },
    /// A server setting is invalid.
    #[error("invalid server setting: {reason}")]
    InvalidConfig {
        /// What is wrong.
        reason: &'static str,
    },
    /// A non-loopback address was asked for without `--allow-remote`.
    #[error(
        "{addr} is not a loopback address: pass --allow-remote and an access token (--token or CTELEOP_TOKEN) to serve beyond this machine"
    )]
    RemoteNotAllowed {
        /// The address.
        addr: std::net::SocketAddr,
    },
    /// A non-loopback address was asked for without an access token.
    #[error("serving on {addr} needs an access token (--token or CTELEOP_TOKEN)")]
    TokenRequired {
        /// The address.
        addr: std::net::SocketAddr,
    },
    /// A data file a client named is not a transitions CSV (the reason says
    /// where, never what the file holds).
    #[error("data file {given:?}: {reason}")]
    InvalidData {
        /// The path as the client gave it.
        given: String,
        /// What is wrong, without the file's contents.
        reason: String,
    },
    /// A label save was refused: the body is not a save the server takes (the problem
    /// names what the client sent, never the server's files).
    #[error("invalid labels: {problem}")]
    InvalidLabels {
        /// What is wrong with it.
        problem: crate::labels::problem::LabelProblem,
    },
    /// A label save would take the labels folder over its quota; nothing was written.
    #[error(
        "saving these labels would take the labels folder over its quota of {quota} bytes (--labels-quota); nothing was saved"
    )]
    LabelsQuota {
        /// The quota, bytes.
        quota: u64,
    },
    /// Another process sharing the labels folder held its lock for too long.
    #[error("the labels folder stayed locked by another process for {seconds} s; try again")]
    LabelsBusy {
        /// How long the save waited.
        seconds: u64,
    },
    /// Every live session is in use and none can be evicted.
    #[error("too many live sessions ({max}) and all are in use; close one or raise --max-sessions")]
    TooManySessions {
        /// The cap.
        max: usize,
    },
    /// A lock was poisoned by a panicking thread (a bug).
    #[error("internal state lock poisoned")]
    Poisoned,
}

/// Result with this crate's [`Error`].
pub type Result<T> = std::result::Result<T, Error>;

/// The errors the store wraps arrive here through it (so that `?` works on
/// a session, a model or a calibrator call in a handler).
macro_rules! through_the_store {
    ($($source:ty),+) => {$(
        impl From<$source> for Error {
            fn from(e: $source) -> Self {
                Error::Store(e.into())
            }
        }
    )+};
}

through_the_store!(
    conformal::Error,
    teleop_model::Error,
    teleop_data::Error,
    teleop_session::Error,
    serde_json::Error
);
