//! What a store records of a session, whichever engine keeps it: its
//! identity and settings ([`SessionInfo`]), the row of the sessions table,
//! and how hard a commit is pushed to disk ([`Durability`]).

use std::path::PathBuf;
use std::time::{SystemTime, UNIX_EPOCH};

use serde::Serialize;
use teleop_session::ValidSessionSettings;

use crate::error::Result;

/// How hard each commit is pushed to disk (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Durability {
    /// WAL + `synchronous=NORMAL`: survives a killed server, not power loss (default).
    #[default]
    Normal,
    /// WAL + `synchronous=FULL`: an fsync per feedback; survives power loss.
    Full,
}

/// A stored session's identity and settings.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SessionInfo {
    /// Database id.
    pub id: i64,
    /// User name.
    pub user: String,
    /// Controller path (canonical).
    pub model: PathBuf,
    /// Calibration settings.
    pub settings: ValidSessionSettings,
    /// Acknowledged steps.
    pub steps: u64,
    /// Creation time, milliseconds since the Unix epoch.
    pub created_ms: i64,
}

pub(crate) fn now_ms() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| i64::try_from(d.as_millis()).unwrap_or(i64::MAX))
}

/// What the sessions table holds of a session.
pub(crate) struct StoredModel {
    pub user: String,
    /// The controller's canonical path.
    pub path: String,
    pub hash: i64,
    pub dim: usize,
    /// The settings, as JSON.
    pub settings: String,
    pub created_ms: i64,
}

impl StoredModel {
    pub(crate) fn info(&self, id: i64, steps: u64) -> Result<SessionInfo> {
        Ok(SessionInfo {
            id,
            user: self.user.clone(),
            model: PathBuf::from(&self.path),
            settings: serde_json::from_str(&self.settings)?,
            steps,
            created_ms: self.created_ms,
        })
    }
}

/// One step to write, with what it came from and the snapshot after it
/// (its JSON) when one is due: what an engine commits in one transaction.
#[derive(Clone, Copy)]
pub(crate) struct StepWrite<'a> {
    pub id: i64,
    pub rec: &'a teleop_session::StepRecord<'a>,
    pub origin: &'a crate::query::StepOrigin,
    pub snapshot: Option<&'a str>,
    /// The adapted versions that took over at this step and the rounds
    /// refused at it (`crate::adapted`).
    pub adapt: &'a crate::adapted::AdaptWrite,
}
