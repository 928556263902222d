//! Every user's calibration, durable: the store that `cteleop serve`, the
//! ROS 2 bridge and the Python package keep their sessions in.
//!
//! A session itself ([`teleop_session::Session`]: decide, then feedback) lives
//! in `teleop-session`; this crate persists it, and nothing here speaks HTTP.
//!
//! - [`Store`]: every user's sessions, in an SQLite file (WAL; the embedded
//!   default) or, with the cargo feature `postgres`, a PostgreSQL database
//!   that several processes share, named by one [`DbUrl`]
//!   ([`Store::connect`]): a step log committed before each feedback is
//!   acknowledged, plus periodic snapshots, so a killed process resumes every
//!   calibrator bit for bit by replaying the log; sessions export as
//!   transitions CSV ([`Store::write_transitions`]). [`Session`] is a session
//!   over a shared predictor ([`ModelHandle`]).
//! - An adapting session's versions of its controller (issue 32): each is
//!   written with the step it first decided, each refused round with the
//!   step it was refused at, and a resume rebuilds the session's answers from
//!   its labelled steps, so it decides with the same weights and numbers its
//!   next round as the uninterrupted session would; [`ModelHandle`] carries
//!   the training population a round replays
//!   ([`ModelHandle::with_replay_population`], [`replay_rows_for`]).
//! - The schema, its migrations (versions 2 to the current one) and the
//!   refusal of a newer or foreign file, unchanged.
//! - One writer per file ([`Error::DatabaseInUse`]), and the WAL kept under a
//!   cap by a checkpoint thread ([`Checkpointer`]).
//! - [`StoredSession`] / [`LocalSession`]: a session and its store as one
//!   value, for a front end that steps one user (the ROS 2 bridge, Python).
//! - On PostgreSQL each session has one owner at a time, a lease
//!   ([`Store::claim`], [`Store::renew`]); another store asking gets
//!   [`Error::SessionElsewhere`] until it is given up or runs out.
//! - Controller files opened only inside given folders ([`ModelHandle`],
//!   [`FileProblem`]), user names checked ([`names`]), what a step's intended
//!   action came from ([`query`]).
//!
//! ```
//! use teleop_store::{Durability, ModelHandle, Store};
//! use teleop_session::SessionSettings;
//!
//! let dir = tempfile::tempdir()?;
//! let net = teleop_model::QuantileController::init(teleop_model::ControllerConfig::PAPER_7DOF, 7)?;
//! net.save(dir.path().join("net.safetensors"))?;
//! let model = ModelHandle::load(&dir.path().join("net.safetensors"))?;
//! let mut store = Store::open(&dir.path().join("db.sqlite"), Durability::Normal)?;
//! let settings = SessionSettings::new().method("persistent-pid".parse()?).check()?;
//! let (id, mut session) = store.open_session("alice", &model, settings.clone())?;
//! session.decide(&[0.0; 7], &[0.3, -0.1])?;
//! session.feedback(&[0.001; 7])?;
//! store.commit_step(id, &session)?; // acknowledged only once committed
//! let resumed = store.resume(id, &model)?;
//! assert_eq!(resumed.calibrator().state(), session.calibrator().state());
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

mod adapted;
#[cfg(feature = "postgres")]
mod copy;
mod db_lock;
mod error;
mod file_problem;
mod files;
mod info;
mod labels;
mod log;
mod migrate;
mod model;
pub mod names;
#[cfg(feature = "postgres")]
mod postgres;
pub mod query;
mod schema;
mod snapshot;
mod sqlite;
mod store;
mod stored;
mod url;
mod wal;

#[cfg(feature = "postgres")]
pub use copy::{CopyReport, copy_to_postgres};
pub use error::{Error, Result};
pub use file_problem::FileProblem;
pub use files::Folders;
pub use labels::LabelSave;
pub use migrate::{Migration, migrate};
#[cfg(feature = "postgres")]
pub use postgres::{DEFAULT_LEASE_TTL, PG_SCHEMA_VERSION};
pub use snapshot::{SNAPSHOT_BYTES_PER_STEP, Snapshot};
pub use store::{
    CONTROLLER_EXTENSIONS, Checkpointer, DEFAULT_SNAPSHOT_EVERY, Durability, MAX_USER_LEN,
    ModelHandle, Readers, Session, SessionInfo, Store, check_compatible, check_user,
    replay_rows_for,
};
pub use stored::{LocalSession, StoredSession};
pub use url::{DB_ENV, DbUrl};
pub use wal::{DEFAULT_MAX_WAL_BYTES, MIN_MAX_WAL_BYTES};

#[cfg(test)]
mod tests {
    fn assert_send_sync<T: Send + Sync>() {}

    #[test]
    fn sessions_are_send_and_sync() {
        assert_send_sync::<super::Session>();
        assert_send_sync::<super::Error>();
    }
}
