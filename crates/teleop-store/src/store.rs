//! Per-user calibration persisted in SQLite: a step log plus periodic
//! calibrator snapshots (the tables: [`crate::schema`]).
//!
//! Resuming loads the snapshot and re-applies the logged predictions and
//! truths after it, checking that each re-applied step reports the `err`,
//! `alpha`, `lambda` and `U` that were logged, bit for bit: the resumed
//! calibrator is bit-identical to the one that acknowledged the last step,
//! or opening fails with [`Error::CorruptLog`].
//!
//! Durability: every feedback is one transaction, committed before it is
//! acknowledged. The journal is in WAL mode. [`Durability::Normal`]
//! (`synchronous=NORMAL`, the default) does not fsync at each commit: a
//! committed step survives the server process being killed at any point
//! (the WAL is in the OS page cache), but an operating-system crash or
//! power loss can roll back the last commits. [`Durability::Full`]
//! (`synchronous=FULL`) fsyncs the WAL at every commit and survives power
//! loss too, at the price of one fsync per control step. The server moves
//! WAL checkpoints (which fsync the database file) to a background thread
//! ([`Store::checkpointer`]) so they do not stall a commit, and keeps the WAL
//! under a cap (`crate::wal`).

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use rusqlite::types::ValueRef;
use rusqlite::{Connection, OptionalExtension, params};
use serde::Serialize;
use teleop_data::Transitions;
use teleop_model::Predictor;
use teleop_session::ValidSessionSettings;

use crate::db_lock::DbLock;
use crate::error::{Error, Result};
use crate::log::{Logged, LoggedStep, blob, real, replay_log, start_calibrator, transitions_of};
pub use crate::model::{CONTROLLER_EXTENSIONS, ModelHandle, Session};
use crate::query::{
    IntentSource, LoggedQuery, MAX_LISTED_QUERIES, QueriesReply, SourceCounts, StepOrigin,
    summarize,
};
use crate::snapshot::{Snapshot, interval};
pub use crate::wal::Checkpointer;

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

/// Default steps between calibrator snapshots.
pub const DEFAULT_SNAPSHOT_EVERY: u64 = 1000;

/// Longest user name accepted, in bytes.
pub const MAX_USER_LEN: usize = 256;

/// Checks a user name: 1 to [`MAX_USER_LEN`] bytes that print as themselves
/// ([`crate::names`]), so that it is stored, exported and read back exactly and no two
/// users look alike.
pub fn check_user(user: &str) -> Result<()> {
    crate::names::check_name(user, MAX_USER_LEN).map_err(|problem| Error::InvalidUser { problem })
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

/// How long a statement waits for another connection's lock.
const BUSY_TIMEOUT: Duration = Duration::from_secs(5);

/// The SQLite store of every user's sessions.
#[derive(Debug)]
pub struct Store {
    // Declared before `lock`, so closed before it (see `crate::db_lock`).
    conn: Connection,
    path: PathBuf,
    snapshot_every: u64,
    /// Per session, the step count at which its next snapshot is due (read
    /// from the snapshots table the first time it is asked).
    next_snapshot: HashMap<i64, u64>,
    /// The writer's exclusive lock on the database file, held while the
    /// store, its checkpointer or a reader it opened lives (`None` for a
    /// reader opened on its own).
    lock: Option<Arc<DbLock>>,
    /// With a [`Checkpointer`]: the WAL file and the size at which a commit
    /// empties it itself, should the checkpoint thread fall behind (a
    /// starved thread on a loaded machine).
    wal_backstop: Option<(PathBuf, u64)>,
}

/// A logged real of SQLite as the log replay reads it ([`Logged`]).
pub(crate) fn logged(v: ValueRef<'_>) -> Logged {
    match v {
        ValueRef::Real(r) => Logged::Real(r),
        ValueRef::Integer(i) => Logged::Integer(i),
        ValueRef::Text(_) | ValueRef::Blob(_) => Logged::Other,
        ValueRef::Null => Logged::Null,
    }
}

/// The step a SQLite row gives whose first columns are `n, lower, mean,
/// upper, truth, err, alpha, lambda, uncertainty`.
pub(crate) fn logged_step(r: &rusqlite::Row<'_>) -> rusqlite::Result<LoggedStep> {
    Ok(LoggedStep {
        n: r.get::<_, i64>(0)? as u64,
        lower: r.get(1)?,
        mean: r.get(2)?,
        upper: r.get(3)?,
        truth: r.get(4)?,
        err: r.get(5)?,
        alpha: logged(r.get_ref(6)?),
        lambda: logged(r.get_ref(7)?),
        uncertainty: logged(r.get_ref(8)?),
    })
}

pub(crate) fn now_ms() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| i64::try_from(d.as_millis()).unwrap_or(i64::MAX))
}

/// Checks that `new` keeps the calibration of a session stored with
/// `stored`: the same method with the same parameters (beta, which only sets
/// the flag, may differ).
pub fn check_compatible(
    user: &str,
    stored: &ValidSessionSettings,
    new: &ValidSessionSettings,
) -> Result<()> {
    let field = if stored.method().kind() != new.method().kind() {
        "method"
    } else if stored.method() != new.method() {
        "method parameters (alpha, gamma, epsilon, ...)"
    } else {
        return Ok(());
    };
    Err(Error::SettingsConflict {
        user: user.to_owned(),
        field,
    })
}

struct Row {
    id: i64,
    user: String,
    model: String,
    hash: i64,
    action_dim: i64,
    settings: String,
    created_ms: i64,
}

/// Opens read-only views of a writer's database ([`Store::readers`]).
#[derive(Debug, Clone)]
pub struct Readers {
    path: PathBuf,
    lock: Option<Arc<DbLock>>,
}

impl Readers {
    /// A read-only store on its own connection ([`Store::open_reader`]) that
    /// keeps the writer's lock alive while it lives.
    pub fn open(&self) -> Result<Store> {
        let mut store = Store::open_reader(&self.path)?;
        store.lock = self.lock.clone();
        Ok(store)
    }
}

impl Store {
    /// Opens (creating if needed) the database at `path` as its one writer:
    /// while this store lives, another [`Store::open`] of the same file, by
    /// whatever path (a symlink, a hard link), in this process or another,
    /// fails with [`Error::DatabaseInUse`] (an exclusive lock on the file
    /// itself, `crate::db_lock`). Readers ([`Store::open_reader`]) are not
    /// excluded.
    ///
    /// The file is inspected before anything is written to it: another
    /// program's database ([`Error::ForeignDatabase`]) or one of a newer
    /// schema ([`Error::SchemaVersion`]) is refused and left as it was (its
    /// journal mode too). Only then is it switched to WAL, and an older
    /// schema migrated in one transaction.
    pub fn open(path: &Path, durability: Durability) -> Result<Self> {
        let lock = DbLock::acquire(path)?;
        let mut conn = Connection::open(path)?;
        conn.busy_timeout(BUSY_TIMEOUT)?;
        let found = crate::schema::inspect(&conn, path)?;
        let mode: String = conn.query_row("PRAGMA journal_mode = WAL", [], |r| r.get(0))?;
        if !mode.eq_ignore_ascii_case("wal") {
            return Err(Error::Unsupported {
                path: path.to_path_buf(),
                reason: "the database does not support WAL mode",
            });
        }
        conn.pragma_update(
            None,
            "synchronous",
            match durability {
                Durability::Normal => "NORMAL",
                Durability::Full => "FULL",
            },
        )?;
        crate::schema::bring_up_to_date(&mut conn, found)?;
        // Not inside the migration's transaction, where it cannot change.
        conn.pragma_update(None, "foreign_keys", "ON")?;
        Ok(Self {
            conn,
            path: path.to_path_buf(),
            snapshot_every: DEFAULT_SNAPSHOT_EVERY,
            next_snapshot: HashMap::new(),
            lock: Some(lock),
            wal_backstop: None,
        })
    }

    /// A read-only view of the database at `path` on its own connection (WAL:
    /// it reads a consistent snapshot while the writer commits), for long
    /// reads such as a CSV export or the session list, so that they never
    /// hold up a commit.
    pub fn open_reader(path: &Path) -> Result<Self> {
        let conn = Connection::open_with_flags(
            path,
            rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY | rusqlite::OpenFlags::SQLITE_OPEN_NO_MUTEX,
        )?;
        conn.busy_timeout(BUSY_TIMEOUT)?;
        Ok(Self {
            conn,
            path: path.to_path_buf(),
            snapshot_every: DEFAULT_SNAPSHOT_EVERY,
            next_snapshot: HashMap::new(),
            lock: None,
            wal_backstop: None,
        })
    }

    /// Opens readers of this store's file later, from any thread, keeping
    /// the writer's lock alive as long as one of them lives
    /// (`crate::db_lock`).
    pub fn readers(&self) -> Readers {
        Readers {
            path: self.path.clone(),
            lock: self.lock.clone(),
        }
    }

    /// Steps between snapshots, >= 1 (default [`DEFAULT_SNAPSHOT_EVERY`]).
    pub fn with_snapshot_every(mut self, steps: u64) -> Self {
        self.snapshot_every = steps.max(1);
        self
    }

    /// Steps between snapshots.
    pub fn snapshot_every(&self) -> u64 {
        self.snapshot_every
    }

    /// The connection (for the copy into another engine).
    #[cfg(feature = "postgres")]
    pub(crate) fn connection(&self) -> &Connection {
        &self.conn
    }

    /// The database file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn row(&self, id: i64) -> Result<Row> {
        self.conn
            .query_row(
                "SELECT id, user, model, model_hash, action_dim, settings, created_ms FROM sessions WHERE id = ?1",
                [id],
                |r| {
                    Ok(Row {
                        id: r.get(0)?,
                        user: r.get(1)?,
                        model: r.get(2)?,
                        hash: r.get(3)?,
                        action_dim: r.get(4)?,
                        settings: r.get(5)?,
                        created_ms: r.get(6)?,
                    })
                },
            )
            .optional()?
            .ok_or(Error::SessionNotFound { id })
    }

    fn step_count(&self, id: i64) -> Result<u64> {
        let n: Option<i64> =
            self.conn
                .query_row("SELECT MAX(n) FROM steps WHERE session = ?1", [id], |r| {
                    r.get(0)
                })?;
        Ok(n.map_or(0, |n| n as u64 + 1))
    }

    fn info_of(&self, row: &Row) -> Result<SessionInfo> {
        Ok(SessionInfo {
            id: row.id,
            user: row.user.clone(),
            model: PathBuf::from(&row.model),
            settings: serde_json::from_str(&row.settings)?,
            steps: self.step_count(row.id)?,
            created_ms: row.created_ms,
        })
    }

    /// The stored session `id`.
    pub fn info(&self, id: i64) -> Result<SessionInfo> {
        let row = self.row(id)?;
        self.info_of(&row)
    }

    /// The session of `user` with the controller at `model` (canonical), if any.
    pub fn find(&self, user: &str, model: &Path) -> Result<Option<SessionInfo>> {
        let id: Option<i64> = self
            .conn
            .query_row(
                "SELECT id FROM sessions WHERE user = ?1 AND model = ?2",
                params![user, model.to_string_lossy()],
                |r| r.get(0),
            )
            .optional()?;
        id.map(|id| self.info(id)).transpose()
    }

    /// Every stored session.
    pub fn sessions(&self) -> Result<Vec<SessionInfo>> {
        let ids: Vec<i64> = self
            .conn
            .prepare("SELECT id FROM sessions ORDER BY id")?
            .query_map([], |r| r.get(0))?
            .collect::<rusqlite::Result<_>>()?;
        ids.into_iter().map(|id| self.info(id)).collect()
    }

    /// Opens the session of `user` with `model`, creating it with `settings`
    /// if it does not exist. An existing session keeps its calibration: its
    /// method, alpha, gamma and epsilon must equal `settings` (else
    /// [`Error::SettingsConflict`]); beta, which only sets the flag, is
    /// updated.
    pub fn open_session(
        &mut self,
        user: &str,
        model: &ModelHandle,
        settings: ValidSessionSettings,
    ) -> Result<(i64, Session)> {
        check_user(user)?;
        if let Some(info) = self.find(user, model.path())? {
            check_compatible(user, &info.settings, &settings)?;
            if settings != info.settings {
                self.update_settings(info.id, &settings)?;
            }
            let session = self.resume(info.id, model)?;
            return Ok((info.id, session));
        }
        let json = serde_json::to_string(&settings)?;
        let session = Session::new(model.predictor().clone(), settings)?;
        self.conn.execute(
            "INSERT INTO sessions (user, model, model_hash, action_dim, settings, created_ms) VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
            params![
                user,
                model.path().to_string_lossy(),
                model.hash() as i64,
                model.predictor().dims().action as i64,
                json,
                now_ms()
            ],
        )?;
        Ok((self.conn.last_insert_rowid(), session))
    }

    /// Moves WAL checkpoints off the commit path and keeps the WAL under
    /// `max_wal_bytes`: disables SQLite's automatic checkpoint on this
    /// connection (which would run, with its fsync, inside whichever commit
    /// crosses 1000 WAL pages) and starts a thread that checkpoints
    /// passively every `every` from its own connection, and empties the WAL
    /// (a TRUNCATE checkpoint, which a commit waits for) whenever it passes
    /// a quarter of `max_wal_bytes` (`crate::wal`). Stopped (after a last
    /// checkpoint) when the returned [`Checkpointer`] is dropped.
    pub fn checkpointer(&mut self, every: Duration, max_wal_bytes: u64) -> Result<Checkpointer> {
        self.conn.pragma_update(None, "wal_autocheckpoint", 0)?;
        // When this connection rewinds the WAL by itself, it cuts it down too.
        let limit = i64::try_from(crate::wal::truncate_at(max_wal_bytes)).unwrap_or(i64::MAX);
        self.conn.pragma_update(None, "journal_size_limit", limit)?;
        let checkpointer = crate::wal::start(&self.path, self.lock.clone(), every, max_wal_bytes)?;
        self.wal_backstop = Some((
            crate::wal::wal_path(&self.conn, &self.path),
            crate::wal::backstop_at(max_wal_bytes),
        ));
        Ok(checkpointer)
    }

    /// Stores new settings for session `id` (after [`check_compatible`]).
    pub fn update_settings(&mut self, id: i64, settings: &ValidSessionSettings) -> Result<()> {
        self.conn.execute(
            "UPDATE sessions SET settings = ?2 WHERE id = ?1",
            params![id, serde_json::to_string(settings)?],
        )?;
        Ok(())
    }

    /// Rebuilds session `id` from its snapshot and step log, bit-identical
    /// to the calibrator that acknowledged its last step.
    pub fn resume(&mut self, id: i64, model: &ModelHandle) -> Result<Session> {
        let row = self.row(id)?;
        if row.hash != model.hash() as i64 || Path::new(&row.model) != model.path() {
            return Err(Error::ModelChanged {
                path: model.path().to_path_buf(),
            });
        }
        let settings: ValidSessionSettings = serde_json::from_str(&row.settings)?;
        let dim = row.action_dim as usize;
        let snap: Option<(i64, String)> = self
            .conn
            .query_row(
                "SELECT n, state FROM snapshots WHERE session = ?1",
                [id],
                |r| Ok((r.get(0)?, r.get(1)?)),
            )
            .optional()?;
        let (n, mut calibrator) =
            start_calibrator(id, &settings, dim, snap.map(|(n, json)| (n as u64, json)))?;
        let mut stmt = self.conn.prepare(
            "SELECT n, lower, mean, upper, truth, err, alpha, lambda, uncertainty FROM steps WHERE session = ?1 AND n >= ?2 ORDER BY n",
        )?;
        let rows = stmt.query_map(params![id, n as i64], logged_step)?;
        let n = replay_log(
            id,
            dim,
            n,
            &mut calibrator,
            rows.map(|r| r.map_err(Error::from)),
        )?;
        Ok(Session::resume(
            model.predictor().clone(),
            settings,
            calibrator,
            n,
        )?)
    }

    /// Commits the step just completed by `session.feedback` (one
    /// transaction; with a snapshot when one is due, [`Store::snapshot_due`]).
    /// Returns once the commit is done: only then acknowledge the step.
    pub fn commit_step(&mut self, id: i64, session: &Session) -> Result<()> {
        self.commit_step_from(id, session, &StepOrigin::default())
    }

    /// [`Store::commit_step`], logging where the intended action came from
    /// and the query answered at this step, if any (in the same transaction).
    pub fn commit_step_from(
        &mut self,
        id: i64,
        session: &Session,
        origin: &StepOrigin,
    ) -> Result<()> {
        let snapshot = self
            .snapshot_due(id, session.steps())?
            .then(|| Snapshot::of(session));
        self.commit_step_with(id, session, origin, snapshot.as_ref())
    }

    /// Whether session `id`, after `steps` steps, is due a snapshot: at least
    /// [`Store::snapshot_every`] steps after the last one, and more for a
    /// large state (`crate::snapshot`).
    pub fn snapshot_due(&mut self, id: i64, steps: u64) -> Result<bool> {
        let next = match self.next_snapshot.get(&id) {
            Some(&next) => next,
            None => {
                let last: Option<(i64, i64)> = self
                    .conn
                    .query_row(
                        "SELECT n, length(state) FROM snapshots WHERE session = ?1",
                        [id],
                        |r| Ok((r.get(0)?, r.get(1)?)),
                    )
                    .optional()?;
                let (n, bytes) = last.map_or((0, 0), |(n, b)| (n as u64, b as u64));
                let next = n.saturating_add(interval(self.snapshot_every, bytes));
                self.next_snapshot.insert(id, next);
                next
            }
        };
        Ok(steps >= next)
    }

    /// [`Store::commit_step_from`] with the snapshot, if any, made beforehand
    /// ([`Snapshot::of`], outside any lock the store's callers share: its
    /// cost grows with the state); only its bytes are written here.
    pub fn commit_step_with(
        &mut self,
        id: i64,
        session: &Session,
        origin: &StepOrigin,
        snapshot: Option<&Snapshot>,
    ) -> Result<()> {
        let Some(rec) = session.last_step() else {
            return Err(teleop_session::Error::NoPendingDecision.into());
        };
        let tx = self.conn.transaction()?;
        {
            let mut stmt = tx.prepare_cached(
                "INSERT INTO steps (session, n, state, input, lower, mean, upper, truth, err, alpha, lambda, uncertainty, flagged, source) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14)",
            )?;
            stmt.execute(params![
                id,
                rec.n as i64,
                blob(rec.state),
                blob(rec.input),
                blob(rec.pred_lower),
                blob(rec.pred_mean),
                blob(rec.pred_upper),
                blob(rec.truth),
                rec.step.err,
                real(rec.step.alpha),
                real(rec.step.lambda),
                real(rec.step.uncertainty),
                rec.flagged,
                origin.source().map(IntentSource::name),
            ])?;
            if let Some(q) = origin.query() {
                tx.prepare_cached(
                    "INSERT INTO queries (session, n, answer, seconds) VALUES (?1, ?2, ?3, ?4)",
                )?
                .execute(params![id, rec.n as i64, q.answer, q.seconds])?;
            }
        }
        // Only a snapshot of this very step is written (one made for another
        // is ignored); the log alone is authoritative without it.
        let snapshot = snapshot.filter(|s| s.steps() == rec.n + 1);
        if let Some(json) = snapshot.and_then(Snapshot::json) {
            tx.prepare_cached(
                "INSERT INTO snapshots (session, n, state) VALUES (?1, ?2, ?3) ON CONFLICT(session) DO UPDATE SET n = excluded.n, state = excluded.state",
            )?
            .execute(params![id, (rec.n + 1) as i64, json])?;
        }
        tx.commit()?;
        if let Some((wal, at)) = &self.wal_backstop {
            // At the cap, the commit waits for the WAL to be emptied (the busy
            // timeout at most: a reader on an old frame for that long, a long
            // export, lets the WAL pass the cap until it ends). A checkpoint
            // the thread is running makes this one busy at once, without
            // waiting (SQLite's rule for a second checkpointer): it is tried
            // again, with this connection not writing meanwhile, so that the
            // thread's TRUNCATE, which needs no writer, can finish.
            let size = |w: &Path| std::fs::metadata(w).map_or(0, |m| m.len());
            let deadline = std::time::Instant::now() + BUSY_TIMEOUT;
            while size(wal) >= *at && std::time::Instant::now() < deadline {
                let done = self
                    .conn
                    .query_row("PRAGMA wal_checkpoint(TRUNCATE)", [], |r| {
                        r.get::<_, i64>(0)
                    });
                let busy = !matches!(done, Ok(0));
                if busy {
                    std::thread::sleep(Duration::from_millis(1));
                }
            }
        }
        if let Some(s) = snapshot {
            // A state that does not round-trip is tried again a setting's
            // worth of steps later, not at every step.
            let bytes = s.json().map_or(0, |j| j.len() as u64);
            self.next_snapshot.insert(
                id,
                s.steps()
                    .saturating_add(interval(self.snapshot_every, bytes)),
            );
        }
        Ok(())
    }

    /// Session `id` as a transitions table in the project's schema: id
    /// columns `user` and `session`, `t`, `s*`, `u*` and the intended
    /// actions `a*`.
    pub fn transitions(&self, id: i64) -> Result<Transitions> {
        let row = self.row(id)?;
        let dim = row.action_dim as usize;
        let mut stmt = self
            .conn
            .prepare("SELECT n, state, input, truth FROM steps WHERE session = ?1 ORDER BY n")?;
        let steps = stmt.query_map([id], |r| {
            Ok((r.get::<_, i64>(0)? as u64, r.get(1)?, r.get(2)?, r.get(3)?))
        })?;
        transitions_of(id, &row.user, dim, steps.map(|r| r.map_err(Error::from)))
    }

    /// Session `id`'s ask-for-help queries: counts, rate and cost, and the
    /// last [`MAX_LISTED_QUERIES`] queries.
    pub fn queries(&self, id: i64) -> Result<QueriesReply> {
        // One read transaction: the counts and the list from the same commit.
        let tx = self.conn.unchecked_transaction()?;
        let _ = self.row(id)?;
        let (steps, flagged): (i64, Option<i64>) = tx.query_row(
            "SELECT COUNT(*), SUM(flagged) FROM steps WHERE session = ?1",
            [id],
            |r| Ok((r.get(0)?, r.get(1)?)),
        )?;
        let mut sources = SourceCounts::default();
        let mut stmt =
            tx.prepare("SELECT source, COUNT(*) FROM steps WHERE session = ?1 GROUP BY source")?;
        let mut rows = stmt.query([id])?;
        while let Some(r) = rows.next()? {
            let (name, n): (Option<String>, i64) = (r.get(0)?, r.get(1)?);
            sources.add(name.as_deref(), n as u64);
        }
        let mut stmt = tx.prepare(
            "SELECT q.n, q.answer, q.seconds, s.flagged FROM queries q JOIN steps s \
             ON s.session = q.session AND s.n = q.n WHERE q.session = ?1 ORDER BY q.n",
        )?;
        let all: Vec<LoggedQuery> = stmt
            .query_map([id], |r| {
                Ok(LoggedQuery {
                    t: r.get::<_, i64>(0)? as u64,
                    answer: r.get(1)?,
                    seconds: r.get(2)?,
                    flagged: r.get(3)?,
                })
            })?
            .collect::<rusqlite::Result<_>>()?;
        let seconds: Vec<f64> = all.iter().map(|q| q.seconds).collect();
        let listed = all[all.len().saturating_sub(MAX_LISTED_QUERIES)..].to_vec();
        Ok(summarize(
            id,
            steps as u64,
            flagged.unwrap_or(0) as u64,
            sources,
            &seconds,
            listed,
        ))
    }

    /// Writes session `id` as a transitions CSV, atomically.
    pub fn write_transitions(&self, id: i64, path: &Path) -> Result<()> {
        Ok(self.transitions(id)?.write_csv(path)?)
    }
}

#[cfg(test)]
mod tests;
