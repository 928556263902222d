//! Errors of the live system.

use std::path::PathBuf;

/// What can go wrong running, persisting or serving a session.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The calibration core rejected a parameter or a value.
    #[error("calibration: {source}")]
    Calibration {
        /// The underlying error.
        #[from]
        source: conformal::Error,
    },
    /// The controller could not be loaded or run.
    #[error("controller: {source}")]
    Model {
        /// The underlying error.
        #[from]
        source: teleop_model::Error,
    },
    /// A transitions table could not be built or written.
    #[error("transitions: {source}")]
    Data {
        /// The underlying error.
        #[from]
        source: teleop_data::Error,
    },
    /// The SQLite database failed.
    #[error("database: {source}")]
    Database {
        /// The underlying error.
        #[from]
        source: rusqlite::Error,
    },
    /// A saved calibrator state could not be encoded or decoded.
    #[error("calibrator snapshot: {source}")]
    Snapshot {
        /// The underlying error.
        #[from]
        source: serde_json::Error,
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
    /// No session has this id.
    #[error("no session {id}")]
    SessionNotFound {
        /// The id asked for.
        id: i64,
    },
    /// The session exists with different calibration settings.
    #[error(
        "user {user:?} already has a session for this controller with a different {field}; use the stored settings or another controller path"
    )]
    SettingsConflict {
        /// The user.
        user: String,
        /// The setting that differs.
        field: &'static str,
    },
    /// The controller file changed since the session was created.
    #[error(
        "{}: the controller changed since this user's session was created (its calibration belongs to the old weights)",
        path.display()
    )]
    ModelChanged {
        /// The controller path.
        path: PathBuf,
    },
    /// The step log does not replay to the values it recorded.
    #[error("session {id}: the step log is inconsistent at step {step}: {reason}")]
    CorruptLog {
        /// Session id.
        id: i64,
        /// Step index.
        step: u64,
        /// What disagrees.
        reason: &'static str,
    },
    /// A user name that does not print as itself ([`crate::names`]).
    #[error("invalid user name: {problem}")]
    InvalidUser {
        /// What is wrong with it.
        problem: crate::names::NameProblem,
    },
    /// A request asks for something its session cannot do (a prediction
    /// sent to a session whose controller predicts, or none to one whose
    /// client predicts).
    #[error("invalid request: {reason}")]
    InvalidRequest {
        /// What is wrong.
        reason: &'static str,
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
    /// The database was written by another version of the schema (a newer
    /// one, or one too old to migrate); it was left unchanged.
    #[error("{}: database schema version {found}, this server reads versions 2 to {expected} and writes {expected}; the file was left unchanged: use a new --db file", path.display())]
    SchemaVersion {
        /// The database file.
        path: PathBuf,
        /// The version found.
        found: i64,
        /// The version this server writes.
        expected: i64,
    },
    /// The file is another program's SQLite database (tables that are not
    /// this store's); it was left unchanged.
    #[error("{}: not a cteleop database ({reason}); the file was left unchanged: use a new --db file", path.display())]
    ForeignDatabase {
        /// The database file.
        path: PathBuf,
        /// What differs from this store's tables.
        reason: String,
    },
    /// A session could not be stepped or configured.
    #[error("{source}")]
    Session {
        /// The session's error.
        #[from]
        source: teleop_session::Error,
    },
    /// Another server (or store) holds the database.
    #[error("{}: the database is in use by another writer (a cteleop serve or a Python ct.Session; one writer per database file)", path.display())]
    DatabaseInUse {
        /// The database file.
        path: PathBuf,
    },
    /// A file a client named was refused.
    #[error("{kind} file {given:?}: {problem}")]
    File {
        /// What the file is (`model`, `data`).
        kind: &'static str,
        /// The path as the client gave it.
        given: String,
        /// What is wrong.
        problem: crate::file_problem::FileProblem,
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
