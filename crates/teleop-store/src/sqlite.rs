//! The SQLite engine: every user's sessions in one file (WAL), one writer at
//! a time (the tables: [`crate::schema`]).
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
//! ([`crate::Store::checkpointer`]) so they do not stall a commit, and keeps
//! the WAL under a cap (`crate::wal`).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use conformal::AnyCalibrator;
use rusqlite::types::ValueRef;
use rusqlite::{Connection, OptionalExtension, params};
use teleop_data::Transitions;
use teleop_model::Predictor;
use teleop_session::ValidSessionSettings;

use crate::adapted::{AdaptRead, AdaptWrite, EncodedVersion, refused_of};
use crate::db_lock::DbLock;
use crate::error::{Error, Result};
use crate::info::{Durability, SessionInfo, StepWrite, StoredModel, now_ms};
use crate::log::{EncodedStep, Logged, LoggedStep, replay_log, start_calibrator, transitions_of};
use crate::model::ModelHandle;
use crate::query::{
    IntentSource, LoggedQuery, MAX_LISTED_QUERIES, QueriesReply, SourceCounts, summarize,
};
pub use crate::wal::Checkpointer;

/// Inserts step `e` of session `id`.
pub(crate) fn insert_step(conn: &Connection, id: i64, e: &EncodedStep) -> Result<()> {
    conn.prepare_cached(
        "INSERT INTO steps (session, n, state, input, lower, mean, upper, truth, err, alpha, lambda, uncertainty, flagged, source, label_prob, asked) \
         VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16)",
    )?
    .execute(params![
        id,
        e.n,
        e.state,
        e.input,
        e.lower,
        e.mean,
        e.upper,
        e.truth,
        e.err,
        e.alpha,
        e.lambda,
        e.uncertainty,
        e.flagged,
        e.source,
        e.label_prob,
        e.asked,
    ])?;
    Ok(())
}

/// Writes what session `id`'s adaptation did at a step (`crate::adapted`).
pub(crate) fn insert_adapt(conn: &Connection, id: i64, adapt: &AdaptWrite) -> Result<()> {
    for v in &adapt.versions {
        insert_version(conn, id, v)?;
    }
    for r in &adapt.refused {
        conn.prepare_cached(
            "INSERT INTO refused_rounds (session, round, answers, at, reason) VALUES (?1, ?2, ?3, ?4, ?5)",
        )?
        .execute(params![
            id,
            i64::from(r.round),
            r.answers as i64,
            r.at as i64,
            r.reason
        ])?;
    }
    Ok(())
}

/// Inserts adapted version `v` of session `id`.
pub(crate) fn insert_version(conn: &Connection, id: i64, v: &EncodedVersion) -> Result<()> {
    conn.prepare_cached(
        "INSERT INTO adapted_versions (session, version, answers, started_at, took_over_at, loss_before, loss_after, user_rows, replay_rows, weights) \
         VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10)",
    )?
    .execute(params![
        id,
        v.version,
        v.answers,
        v.started_at,
        v.took_over_at,
        v.loss_before,
        v.loss_after,
        v.user_rows,
        v.replay_rows,
        v.weights,
    ])?;
    Ok(())
}

/// Session `id`'s adaptation as `conn` holds it: its answered steps (the
/// last `window`), versions and refused rounds.
pub(crate) fn read_adaptation(conn: &Connection, id: i64, window: usize) -> Result<AdaptRead> {
    let answers: i64 = conn.query_row(
        "SELECT COUNT(*) FROM steps WHERE session = ?1 AND truth IS NOT NULL",
        [id],
        |r| r.get(0),
    )?;
    let recent = conn
        .prepare(
            "SELECT n, state, input, truth FROM steps WHERE session = ?1 AND truth IS NOT NULL ORDER BY n DESC LIMIT ?2",
        )?
        .query_map(params![id, i64::try_from(window).unwrap_or(i64::MAX)], |r| {
            Ok((r.get::<_, i64>(0)? as u64, r.get(1)?, r.get(2)?, r.get(3)?))
        })?
        .collect::<rusqlite::Result<_>>()?;
    let versions = conn
        .prepare(
            "SELECT version, answers, started_at, took_over_at, loss_before, loss_after, user_rows, replay_rows, weights \
             FROM adapted_versions WHERE session = ?1 ORDER BY version",
        )?
        .query_map([id], |r| {
            Ok(EncodedVersion {
                version: r.get(0)?,
                answers: r.get(1)?,
                started_at: r.get(2)?,
                took_over_at: r.get(3)?,
                loss_before: r.get(4)?,
                loss_after: r.get(5)?,
                user_rows: r.get(6)?,
                replay_rows: r.get(7)?,
                weights: r.get(8)?,
            })
        })?
        .collect::<rusqlite::Result<_>>()?;
    let refused: Vec<(i64, i64, i64, String)> = conn
        .prepare("SELECT round, answers, at, reason FROM refused_rounds WHERE session = ?1 ORDER BY round")?
        .query_map([id], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?)))?
        .collect::<rusqlite::Result<_>>()?;
    Ok(AdaptRead {
        answers: answers as u64,
        recent,
        versions,
        refused: refused
            .into_iter()
            .map(|(round, answers, at, reason)| refused_of(id, round, answers, at, reason))
            .collect::<Result<_>>()?,
    })
}

/// How long a statement waits for another connection's lock.
const BUSY_TIMEOUT: Duration = Duration::from_secs(5);

/// The SQLite engine of a [`crate::Store`].
#[derive(Debug)]
pub(crate) struct Sqlite {
    // Declared before `lock`, so closed before it (see `crate::db_lock`).
    conn: Connection,
    path: PathBuf,
    /// The writer's exclusive lock on the database file, held while the
    /// store, its checkpointer or a reader it opened lives (`None` for a
    /// reader opened on its own).
    pub(crate) lock: Option<Arc<DbLock>>,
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

/// The columns [`logged_step`] reads, first in a query, in order.
pub(crate) const LOGGED_COLUMNS: &str =
    "n, lower, mean, upper, truth, err, alpha, lambda, uncertainty, label_prob, asked";

/// The step a SQLite row gives whose first columns are [`LOGGED_COLUMNS`].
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
        label_prob: logged(r.get_ref(9)?),
        asked: r.get(10)?,
    })
}

impl Sqlite {
    /// See [`crate::Store::open`].
    pub(crate) fn open(path: &Path, durability: Durability) -> Result<Self> {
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
            lock: Some(lock),
            wal_backstop: None,
        })
    }

    /// See [`crate::Store::open_reader`].
    pub(crate) fn open_reader(path: &Path) -> Result<Self> {
        let conn = Connection::open_with_flags(
            path,
            rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY | rusqlite::OpenFlags::SQLITE_OPEN_NO_MUTEX,
        )?;
        conn.busy_timeout(BUSY_TIMEOUT)?;
        Ok(Self {
            conn,
            path: path.to_path_buf(),
            lock: None,
            wal_backstop: None,
        })
    }

    /// The connection (for the copy into another engine).
    #[cfg(feature = "postgres")]
    pub(crate) fn connection(&self) -> &Connection {
        &self.conn
    }

    pub(crate) fn path(&self) -> &Path {
        &self.path
    }

    /// See [`crate::Store::checkpointer`].
    pub(crate) fn checkpointer(
        &mut self,
        every: Duration,
        max_wal_bytes: u64,
    ) -> Result<Checkpointer> {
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

    pub(crate) fn stored_model(&mut self, id: i64) -> Result<StoredModel> {
        self.conn
            .query_row(
                "SELECT user, model, model_hash, action_dim, settings, created_ms FROM sessions WHERE id = ?1",
                [id],
                |r| {
                    Ok(StoredModel {
                        user: r.get(0)?,
                        path: r.get(1)?,
                        hash: r.get(2)?,
                        dim: r.get::<_, i64>(3)? as usize,
                        settings: r.get(4)?,
                        created_ms: r.get(5)?,
                    })
                },
            )
            .optional()?
            .ok_or(Error::SessionNotFound { id })
    }

    pub(crate) fn info(&mut self, id: i64) -> Result<SessionInfo> {
        let row = self.stored_model(id)?;
        let n: Option<i64> =
            self.conn
                .query_row("SELECT MAX(n) FROM steps WHERE session = ?1", [id], |r| {
                    r.get(0)
                })?;
        row.info(id, n.map_or(0, |n| n as u64 + 1))
    }

    pub(crate) fn find_id(&mut self, user: &str, model: &Path) -> Result<Option<i64>> {
        Ok(self
            .conn
            .query_row(
                "SELECT id FROM sessions WHERE user = ?1 AND model = ?2",
                params![user, model.to_string_lossy()],
                |r| r.get(0),
            )
            .optional()?)
    }

    pub(crate) fn session_ids(&mut self) -> Result<Vec<i64>> {
        Ok(self
            .conn
            .prepare("SELECT id FROM sessions ORDER BY id")?
            .query_map([], |r| r.get(0))?
            .collect::<rusqlite::Result<_>>()?)
    }

    /// Creates `user`'s session with `model`; `None` when it exists.
    pub(crate) fn insert_session(
        &mut self,
        user: &str,
        model: &ModelHandle,
        settings: &str,
    ) -> Result<Option<i64>> {
        let n = self.conn.execute(
            "INSERT INTO sessions (user, model, model_hash, action_dim, settings, created_ms) VALUES (?1, ?2, ?3, ?4, ?5, ?6) ON CONFLICT DO NOTHING",
            params![
                user,
                model.path().to_string_lossy(),
                model.hash() as i64,
                model.predictor().dims().action as i64,
                settings,
                now_ms()
            ],
        )?;
        Ok((n == 1).then(|| self.conn.last_insert_rowid()))
    }

    pub(crate) fn update_settings(&mut self, id: i64, settings: &str) -> Result<()> {
        self.conn.execute(
            "UPDATE sessions SET settings = ?2 WHERE id = ?1",
            params![id, settings],
        )?;
        Ok(())
    }

    /// Session `id`'s calibrator: its snapshot, then every logged step after
    /// it re-applied and checked. Returns the steps it has and the calibrator.
    pub(crate) fn replay(
        &mut self,
        id: i64,
        settings: &ValidSessionSettings,
        dim: usize,
    ) -> Result<(u64, u64, AnyCalibrator)> {
        let asked: i64 = self.conn.query_row(
            "SELECT COUNT(*) FROM steps WHERE session = ?1 AND asked",
            [id],
            |r| r.get(0),
        )?;
        let snap: Option<(i64, String)> = self
            .conn
            .query_row(
                "SELECT n, state FROM snapshots WHERE session = ?1",
                [id],
                |r| Ok((r.get(0)?, r.get(1)?)),
            )
            .optional()?;
        let (n, mut calibrator) =
            start_calibrator(id, settings, dim, snap.map(|(n, json)| (n as u64, json)))?;
        let mut stmt = self.conn.prepare(&format!(
            "SELECT {LOGGED_COLUMNS} FROM steps WHERE session = ?1 AND n >= ?2 ORDER BY n"
        ))?;
        let rows = stmt.query_map(params![id, n as i64], logged_step)?;
        let n = replay_log(
            id,
            dim,
            n,
            &mut calibrator,
            rows.map(|r| r.map_err(Error::from)),
        )?;
        Ok((n, asked as u64, calibrator))
    }

    /// Session `id`'s adaptation: its answered steps (the last `window`),
    /// versions and refused rounds (one read transaction).
    pub(crate) fn adaptation(&mut self, id: i64, window: usize) -> Result<AdaptRead> {
        let tx = self.conn.unchecked_transaction()?;
        let read = read_adaptation(&tx, id, window)?;
        tx.commit()?;
        Ok(read)
    }

    /// The step count and size of session `id`'s snapshot, if it has one.
    pub(crate) fn last_snapshot(&mut self, id: i64) -> Result<Option<(u64, u64)>> {
        let last: Option<(i64, i64)> = self
            .conn
            .query_row(
                "SELECT n, length(state) FROM snapshots WHERE session = ?1",
                [id],
                |r| Ok((r.get(0)?, r.get(1)?)),
            )
            .optional()?;
        Ok(last.map(|(n, b)| (n as u64, b as u64)))
    }

    /// Writes step `rec` of session `id` (and its query, and the snapshot
    /// after it when given) in one transaction.
    pub(crate) fn write_step(&mut self, step: &StepWrite<'_>) -> Result<()> {
        let StepWrite {
            id,
            rec,
            origin,
            snapshot,
            adapt,
        } = *step;
        let tx = self.conn.transaction()?;
        insert_adapt(&tx, id, adapt)?;
        {
            insert_step(
                &tx,
                id,
                &EncodedStep::of(rec, origin.source().map(IntentSource::name)),
            )?;
            if let Some(q) = origin.query() {
                tx.prepare_cached(
                    "INSERT INTO queries (session, n, answer, seconds) VALUES (?1, ?2, ?3, ?4)",
                )?
                .execute(params![id, rec.n as i64, q.answer, q.seconds])?;
            }
        }
        if let Some(json) = snapshot {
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
        Ok(())
    }

    pub(crate) fn transitions(&mut self, id: i64) -> Result<Transitions> {
        let row = self.stored_model(id)?;
        let mut stmt = self
            .conn
            .prepare("SELECT n, state, input, truth FROM steps WHERE session = ?1 ORDER BY n")?;
        let steps = stmt.query_map([id], |r| {
            Ok((r.get::<_, i64>(0)? as u64, r.get(1)?, r.get(2)?, r.get(3)?))
        })?;
        transitions_of(
            id,
            &row.user,
            row.dim,
            steps.map(|r| r.map_err(Error::from)),
        )
    }

    pub(crate) fn queries(&mut self, id: i64) -> Result<QueriesReply> {
        // One read transaction: the counts and the list from the same commit.
        let tx = self.conn.unchecked_transaction()?;
        let exists: Option<i64> = tx
            .query_row("SELECT 1 FROM sessions WHERE id = ?1", [id], |r| r.get(0))
            .optional()?;
        if exists.is_none() {
            return Err(Error::SessionNotFound { id });
        }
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
}
