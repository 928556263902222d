//! One user's session kept in a [`Store`] by a front end that drives it
//! itself (the Python package, the ROS 2 bridge): every step, with a label
//! or without one, is committed before it is acknowledged, and a step the
//! database refuses is taken back.

use conformal::Step;

use crate::error::Result;
use crate::query::{QueriesReply, StepOrigin};
use crate::store::{DbUrl, Durability, ModelHandle, Session, Store};
use teleop_session::ValidSessionSettings;

/// A session in the store `cteleop serve` keeps: an SQLite file (one writer
/// at a time: [`Store::open`] takes the file's lock) or a PostgreSQL
/// database, where this session is this process's while it lives (a lease,
/// renewed by every feedback and by [`StoredSession::renew`]).
///
/// [`StoredSession::feedback`] calibrates and commits in one step: when the
/// commit fails the session returns to its last committed state, so memory
/// and file never disagree about what was acknowledged.
#[derive(Debug)]
pub struct StoredSession {
    store: Store,
    id: i64,
    model: ModelHandle,
    session: Session,
}

impl StoredSession {
    /// Opens (or creates) `user`'s session with `model` in the store `db`
    /// names; an existing one keeps its calibration ([`Store::open_session`]).
    pub fn open(
        db: &DbUrl,
        durability: Durability,
        user: &str,
        model: ModelHandle,
        settings: ValidSessionSettings,
    ) -> Result<Self> {
        let mut store = Store::connect(db, durability)?;
        let (id, session) = store.open_session(user, &model, settings)?;
        Ok(Self {
            store,
            id,
            model,
            session,
        })
    }

    /// The session's id in the database.
    pub fn id(&self) -> i64 {
        self.id
    }

    /// The live session (read).
    pub fn session(&self) -> &Session {
        &self.session
    }

    /// The live session, to decide with. Feedback goes through
    /// [`StoredSession::feedback`], which commits it.
    pub fn session_mut(&mut self) -> &mut Session {
        &mut self.session
    }

    /// Calibrates with the intended action of the pending decision and
    /// commits the step. A refused feedback changes nothing; a failed commit
    /// returns the session to the last committed step and reports the error.
    pub fn feedback(&mut self, intended: &[f64]) -> Result<Step> {
        self.feedback_from(intended, &StepOrigin::default())
    }

    /// [`StoredSession::feedback`], logging where the intended action came
    /// from and the ask-for-help query it answers ([`crate::query`]).
    pub fn feedback_from(&mut self, intended: &[f64], origin: &StepOrigin) -> Result<Step> {
        let step = self.session.feedback(intended)?;
        self.commit(origin)?;
        Ok(step)
    }

    /// Ends the pending step with no label (the query policy did not ask, or
    /// the person did not answer: `teleop_session::Session::skip`) and
    /// commits it, as [`StoredSession::feedback`] does.
    pub fn skip(&mut self) -> Result<()> {
        self.skip_from(&StepOrigin::default())
    }

    /// [`StoredSession::skip`], logging the step's origin (an ask-for-help
    /// query answered at a step that is not a label).
    pub fn skip_from(&mut self, origin: &StepOrigin) -> Result<()> {
        self.session.skip()?;
        self.commit(origin)
    }

    /// Commits the step just ended; on failure, back to the last committed.
    fn commit(&mut self, origin: &StepOrigin) -> Result<()> {
        if let Err(e) = self.store.commit_step_from(self.id, &self.session, origin) {
            self.session = self.store.resume(self.id, &self.model)?;
            return Err(e);
        }
        Ok(())
    }

    /// This session's ask-for-help queries, read from the database.
    pub fn queries(&mut self) -> Result<QueriesReply> {
        self.store.queries(self.id)
    }

    /// Keeps this session this process's while it waits between steps (on
    /// PostgreSQL its lease runs out 1.5 s (`DEFAULT_LEASE_TTL`) after the
    /// last feedback or renewal; nothing to do on SQLite). `false` when it
    /// was lost to another process: reopen it.
    pub fn renew(&mut self) -> Result<bool> {
        let id = self.id;
        Ok(self.store.renew(|s, _| s == id)?.is_empty())
    }
}

/// A session run in this process by the front end that drives it: in memory
/// only, or kept in an SQLite file ([`StoredSession`]).
#[derive(Debug)]
// Held one per front end; the variants' sizes (1.7 and 2 kB) do not matter.
#[allow(clippy::large_enum_variant)]
pub enum LocalSession {
    /// In memory: gone with the process.
    Memory(Session),
    /// In a database file: resumed bit for bit by the next open.
    Stored(StoredSession),
}

impl LocalSession {
    /// The live session (read).
    pub fn session(&self) -> &Session {
        match self {
            Self::Memory(s) => s,
            Self::Stored(s) => s.session(),
        }
    }

    /// The live session, to decide with.
    pub fn session_mut(&mut self) -> &mut Session {
        match self {
            Self::Memory(s) => s,
            Self::Stored(s) => s.session_mut(),
        }
    }

    /// Calibrates with the intended action of the pending decision (and,
    /// when stored, commits it: [`StoredSession::feedback`]).
    pub fn feedback(&mut self, intended: &[f64]) -> Result<Step> {
        self.feedback_from(intended, &StepOrigin::default())
    }

    /// [`LocalSession::feedback`] with the intended action's origin, which
    /// a stored session logs (a session in memory keeps no log).
    pub fn feedback_from(&mut self, intended: &[f64], origin: &StepOrigin) -> Result<Step> {
        match self {
            Self::Memory(s) => Ok(s.feedback(intended)?),
            Self::Stored(s) => s.feedback_from(intended, origin),
        }
    }

    /// Ends the pending step with no label (and, when stored, commits it:
    /// [`StoredSession::skip`]).
    pub fn skip(&mut self) -> Result<()> {
        self.skip_from(&StepOrigin::default())
    }

    /// [`LocalSession::skip`] with the step's origin, which a stored session
    /// logs.
    pub fn skip_from(&mut self, origin: &StepOrigin) -> Result<()> {
        match self {
            Self::Memory(s) => Ok(s.skip()?),
            Self::Stored(s) => s.skip_from(origin),
        }
    }

    /// The stored session's ask-for-help queries; `None` in memory.
    pub fn queries(&mut self) -> Result<Option<QueriesReply>> {
        match self {
            Self::Memory(_) => Ok(None),
            Self::Stored(s) => s.queries().map(Some),
        }
    }

    /// The session's id in the database, when stored.
    pub fn id(&self) -> Option<i64> {
        match self {
            Self::Memory(_) => None,
            Self::Stored(s) => Some(s.id()),
        }
    }
}

#[cfg(test)]
mod tests {
    use teleop_model::PredictorDims;
    use teleop_session::SessionSettings;

    use super::*;

    fn settings() -> ValidSessionSettings {
        SessionSettings::new()
            .method(
                "persistent-acqr"
                    .parse()
                    .unwrap_or_else(|e| panic!("{e:?}")),
            )
            .check()
            .unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn steps_are_committed_and_resumed_and_a_refused_feedback_changes_nothing() {
        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let db = dir.path().join("s.db");
        let model = ModelHandle::client(PredictorDims {
            state: 0,
            input: 0,
            action: 2,
        })
        .unwrap_or_else(|e| panic!("{e}"));
        let db = DbUrl::Sqlite(db);
        let mut s = StoredSession::open(&db, Durability::Normal, "ana", model.clone(), settings())
            .unwrap_or_else(|e| panic!("{e}"));
        for k in 0..5 {
            let m = [k as f64 * 0.01, 0.0];
            s.session_mut()
                .decide_with(&[], &[], &[m[0] - 0.1, -0.1], &m, &[m[0] + 0.1, 0.1])
                .unwrap_or_else(|e| panic!("{e}"));
            assert!(s.feedback(&[f64::NAN, 0.0]).is_err());
            s.feedback(&[m[0], 0.05]).unwrap_or_else(|e| panic!("{e}"));
        }
        let state = serde_json::to_string(&s.session().calibrator().state()).ok();
        let id = s.id();
        drop(s);
        let again = StoredSession::open(&db, Durability::Normal, "ana", model, settings())
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!((again.id(), again.session().steps()), (id, 5));
        assert_eq!(
            serde_json::to_string(&again.session().calibrator().state()).ok(),
            state
        );
    }

    #[test]
    fn steps_with_no_label_are_committed_and_resumed_and_an_unasked_label_is_refused() {
        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let db = DbUrl::Sqlite(dir.path().join("s.db"));
        let model = ModelHandle::client(PredictorDims {
            state: 0,
            input: 0,
            action: 2,
        })
        .unwrap_or_else(|e| panic!("{e}"));
        let settings = SessionSettings::new()
            .method(conformal::MethodKind::Pid.spec())
            .query("random:0.4".parse().unwrap_or_else(|e| panic!("{e}")))
            .label_seed(8)
            .check()
            .unwrap_or_else(|e| panic!("{e}"));
        let open = || {
            let stored = StoredSession::open(
                &db,
                Durability::Normal,
                "ana",
                model.clone(),
                settings.clone(),
            );
            LocalSession::Stored(stored.unwrap_or_else(|e| panic!("{e}")))
        };
        let mut s = open();
        for k in 0..30 {
            let m = [k as f64 * 0.01, 0.0];
            let ask = s
                .session_mut()
                .decide_with(&[], &[], &[m[0] - 0.1, -0.1], &m, &[m[0] + 0.1, 0.1])
                .unwrap_or_else(|e| panic!("{e}"))
                .ask;
            if ask {
                s.feedback(&[m[0], 0.05]).unwrap_or_else(|e| panic!("{e}"));
            } else {
                assert!(s.feedback(&[m[0], 0.05]).is_err(), "not asked");
                s.skip().unwrap_or_else(|e| panic!("{e}"));
            }
            assert!(s.skip().is_err(), "nothing pending");
        }
        let (asked, state) = (
            s.session().asked(),
            serde_json::to_string(&s.session().calibrator().state()).ok(),
        );
        assert!((4..26).contains(&asked), "{asked} of 30");
        drop(s);
        let again = open();
        assert_eq!(
            (again.session().steps(), again.session().asked()),
            (30, asked)
        );
        assert_eq!(
            serde_json::to_string(&again.session().calibrator().state()).ok(),
            state
        );
    }
}
