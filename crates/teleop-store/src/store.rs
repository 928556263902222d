//! Every user's calibration in one store, whichever engine keeps it
//! ([`Store`]): an SQLite file (the embedded default, `crate::sqlite`) or a
//! shared PostgreSQL database (cargo feature `postgres`), named by one
//! [`DbUrl`].
//!
//! Both keep a step log plus periodic calibrator snapshots. Resuming loads
//! the snapshot and re-applies the logged predictions and truths after it,
//! checking that each re-applied step reports the `err`, `alpha`, `lambda`
//! and `U` that were logged, bit for bit (`crate::log`): the resumed
//! calibrator is bit-identical to the one that acknowledged the last step,
//! or opening fails with [`Error::CorruptLog`]. A step is one transaction,
//! committed before [`Store::commit_step`] returns: only then acknowledge it.
//!
//! What differs between the engines is who may write. An SQLite file has one
//! writer (its lock, [`Error::DatabaseInUse`]); a PostgreSQL database has any
//! number of stores, each session owned by one of them at a time (a lease:
//! [`Store::claim`], [`Store::renew`], [`Error::SessionElsewhere`]). On SQLite
//! the ownership calls are no-ops: the one writer owns everything.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use teleop_data::Transitions;
use teleop_session::ValidSessionSettings;

use crate::error::{Error, Result};
pub use crate::info::{Durability, SessionInfo};
pub use crate::model::{CONTROLLER_EXTENSIONS, ModelHandle, Session, replay_rows_for};
#[cfg(feature = "postgres")]
use crate::postgres::PgStore;
use crate::query::{QueriesReply, StepOrigin};
use crate::snapshot::{Snapshot, interval};
use crate::sqlite::Sqlite;
pub use crate::url::DbUrl;
pub use crate::wal::Checkpointer;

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
    } else if stored.query() != new.query() || stored.label_seed() != new.label_seed() {
        // Which steps were asked, and with what p_t, is part of the log.
        "query policy (query, label_seed)"
    } else if !same_adaptation(stored, new) {
        // The stored versions were trained with these settings, and the
        // next round's rows and seed follow from them.
        "adapt (every, epochs, lr, batch_size, replay_share, window, seed)"
    } else {
        return Ok(());
    };
    Err(Error::SettingsConflict {
        user: user.to_owned(),
        field,
    })
}

/// Whether two settings adapt alike: both not at all, or with the same
/// settings but for `wait` (which says when a round takes over, not what
/// it trains).
fn same_adaptation(a: &ValidSessionSettings, b: &ValidSessionSettings) -> bool {
    let norm = |s: &ValidSessionSettings| {
        s.adapt().map(|a| teleop_session::AdaptSettings {
            wait: false,
            ..a.clone()
        })
    };
    norm(a) == norm(b)
}

// One engine per store; a store is held one per process (or per reader).
#[allow(clippy::large_enum_variant)]
enum Engine {
    Sqlite(Sqlite),
    #[cfg(feature = "postgres")]
    Postgres(PgStore),
}

/// The same call on whichever engine: each has the same primitives
/// (`info`, `find_id`, `insert_session`, `replay`, `write_step`, ...).
macro_rules! engine {
    ($store:expr, $e:ident => $body:expr) => {
        match &mut $store.engine {
            Engine::Sqlite($e) => $body,
            #[cfg(feature = "postgres")]
            Engine::Postgres($e) => $body,
        }
    };
}

/// Every user's sessions, in an SQLite file or a PostgreSQL database.
pub struct Store {
    engine: Engine,
    snapshot_every: u64,
    /// Per session, the step count at which its next snapshot is due (read
    /// from the snapshots table the first time it is asked).
    next_snapshot: HashMap<i64, u64>,
}

impl std::fmt::Debug for Store {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Store")
            .field("target", &self.target())
            .finish_non_exhaustive()
    }
}

/// Opens read-only views of a writer's database ([`Store::readers`]), from
/// any thread.
#[derive(Debug, Clone)]
pub struct Readers {
    of: ReadersOf,
}

#[derive(Debug, Clone)]
// One per server; the sizes (40 bytes and a PostgreSQL configuration) do not matter.
#[allow(clippy::large_enum_variant)]
enum ReadersOf {
    Sqlite {
        path: PathBuf,
        lock: Option<std::sync::Arc<crate::db_lock::DbLock>>,
    },
    #[cfg(feature = "postgres")]
    Postgres(crate::postgres::Connector),
}

impl Readers {
    /// A read-only store on its own connection ([`Store::open_reader`] on
    /// SQLite, which keeps the writer's lock alive while it lives; a new
    /// connection on PostgreSQL, owning no session).
    pub fn open(&self) -> Result<Store> {
        let engine = match &self.of {
            ReadersOf::Sqlite { path, lock } => {
                let mut s = Sqlite::open_reader(path)?;
                s.lock = lock.clone();
                Engine::Sqlite(s)
            }
            #[cfg(feature = "postgres")]
            ReadersOf::Postgres(c) => Engine::Postgres(PgStore::reader(c)?),
        };
        Ok(Store::of(engine))
    }
}

impl Store {
    fn of(engine: Engine) -> Self {
        Self {
            engine,
            snapshot_every: DEFAULT_SNAPSHOT_EVERY,
            next_snapshot: HashMap::new(),
        }
    }

    /// Opens (creating if needed) the SQLite database at `path` as its one
    /// writer: while this store lives, another [`Store::open`] of the same
    /// file, by whatever path (a symlink, a hard link), in this process or
    /// another, fails with [`Error::DatabaseInUse`] (an exclusive lock on the
    /// file itself, `crate::db_lock`). Readers ([`Store::open_reader`]) are
    /// not excluded.
    ///
    /// The file is inspected before anything is written to it: another
    /// program's database ([`Error::ForeignDatabase`]) or one of a newer
    /// schema ([`Error::SchemaVersion`]) is refused and left as it was (its
    /// journal mode too). Only then is it switched to WAL, and an older
    /// schema migrated in one transaction.
    pub fn open(path: &Path, durability: Durability) -> Result<Self> {
        Ok(Self::of(Engine::Sqlite(Sqlite::open(path, durability)?)))
    }

    /// Opens the store `db` names: an SQLite file as [`Store::open`] (with
    /// `durability`), or a PostgreSQL database (its durability is the
    /// server's `synchronous_commit`, on by default), whose schema is created
    /// in an empty database and refused, untouched, when foreign or newer.
    pub fn connect(db: &DbUrl, durability: Durability) -> Result<Self> {
        match db {
            DbUrl::Sqlite(path) => Self::open(path, durability),
            #[cfg(feature = "postgres")]
            DbUrl::Postgres { url, password_file } => Ok(Self::of(Engine::Postgres(
                PgStore::open(url, password_file.as_deref())?,
            ))),
            #[cfg(not(feature = "postgres"))]
            DbUrl::Postgres { .. } => Err(Error::InvalidDbUrl {
                url: db.to_string(),
                reason: "this build has no PostgreSQL engine: build with --features postgres"
                    .into(),
            }),
        }
    }

    /// A read-only view of the SQLite database at `path` on its own
    /// connection (WAL: it reads a consistent snapshot while the writer
    /// commits), for long reads such as a CSV export or the session list, so
    /// that they never hold up a commit.
    pub fn open_reader(path: &Path) -> Result<Self> {
        Ok(Self::of(Engine::Sqlite(Sqlite::open_reader(path)?)))
    }

    /// Opens readers of this store's database later, from any thread (on
    /// SQLite keeping the writer's lock alive as long as one of them lives,
    /// `crate::db_lock`).
    pub fn readers(&self) -> Readers {
        let of = match &self.engine {
            Engine::Sqlite(s) => ReadersOf::Sqlite {
                path: s.path().to_path_buf(),
                lock: s.lock.clone(),
            },
            #[cfg(feature = "postgres")]
            Engine::Postgres(p) => ReadersOf::Postgres(p.connector().clone()),
        };
        Readers { of }
    }

    /// Steps between snapshots, >= 1 (default [`DEFAULT_SNAPSHOT_EVERY`]).
    pub fn with_snapshot_every(mut self, steps: u64) -> Self {
        self.snapshot_every = steps.max(1);
        self
    }

    /// How long a session stays this store's without a commit or a
    /// [`Store::renew`] (PostgreSQL; default 1.5 s, `DEFAULT_LEASE_TTL` of the feature `postgres`, at
    /// least 100 ms). No effect on SQLite, whose one writer owns everything.
    #[cfg_attr(not(feature = "postgres"), allow(unused_mut))]
    pub fn with_lease_ttl(mut self, ttl: Duration) -> Self {
        #[cfg(feature = "postgres")]
        if let Engine::Postgres(p) = &mut self.engine {
            p.set_lease_ttl(ttl);
        }
        #[cfg(not(feature = "postgres"))]
        let _ = ttl;
        self
    }

    /// Steps between snapshots.
    pub fn snapshot_every(&self) -> u64 {
        self.snapshot_every
    }

    /// The SQLite file, or `None` on PostgreSQL.
    pub fn path(&self) -> Option<&Path> {
        match &self.engine {
            Engine::Sqlite(s) => Some(s.path()),
            #[cfg(feature = "postgres")]
            Engine::Postgres(_) => None,
        }
    }

    /// What this store is, for messages: the file, or
    /// `postgres://user@host:port/db` (never a password).
    pub fn target(&self) -> String {
        match &self.engine {
            Engine::Sqlite(s) => s.path().display().to_string(),
            #[cfg(feature = "postgres")]
            Engine::Postgres(p) => p.target().to_owned(),
        }
    }

    /// Whether other processes may use the same database at once
    /// (PostgreSQL), so that a session must be owned ([`Store::claim`])
    /// before it is stepped.
    pub fn is_shared(&self) -> bool {
        !matches!(self.engine, Engine::Sqlite(_))
    }

    /// The PostgreSQL engine (for the copy into it).
    #[cfg(feature = "postgres")]
    pub(crate) fn postgres(&mut self) -> Option<&mut PgStore> {
        match &mut self.engine {
            Engine::Postgres(p) => Some(p),
            Engine::Sqlite(_) => None,
        }
    }

    /// Moves SQLite's WAL checkpoints off the commit path and keeps the WAL
    /// under `max_wal_bytes`: disables SQLite's automatic checkpoint on this
    /// connection (which would run, with its fsync, inside whichever commit
    /// crosses 1000 WAL pages) and starts a thread that checkpoints
    /// passively every `every` from its own connection, and empties the WAL
    /// (a TRUNCATE checkpoint, which a commit waits for) whenever it passes
    /// a quarter of `max_wal_bytes` (`crate::wal`). Stopped (after a last
    /// checkpoint) when the returned [`Checkpointer`] is dropped. `None` on
    /// PostgreSQL, whose server checkpoints itself.
    pub fn checkpointer(
        &mut self,
        every: Duration,
        max_wal_bytes: u64,
    ) -> Result<Option<Checkpointer>> {
        match &mut self.engine {
            Engine::Sqlite(s) => s.checkpointer(every, max_wal_bytes).map(Some),
            #[cfg(feature = "postgres")]
            Engine::Postgres(_) => Ok(None),
        }
    }

    /// The stored session `id`.
    pub fn info(&mut self, id: i64) -> Result<SessionInfo> {
        engine!(self, e => e.info(id))
    }

    /// The session of `user` with the controller at `model` (canonical), if any.
    pub fn find(&mut self, user: &str, model: &Path) -> Result<Option<SessionInfo>> {
        let id = engine!(self, e => e.find_id(user, model))?;
        id.map(|id| self.info(id)).transpose()
    }

    /// Every stored session.
    pub fn sessions(&mut self) -> Result<Vec<SessionInfo>> {
        let ids = engine!(self, e => e.session_ids())?;
        ids.into_iter().map(|id| self.info(id)).collect()
    }

    /// Finds the session of `user` with `model`, or creates it with
    /// `settings`, without taking it (a shared store's front door: whichever
    /// process steps the session claims it then). An existing session keeps
    /// its calibration: its method, alpha, gamma and epsilon must equal
    /// `settings` (else [`Error::SettingsConflict`]); beta, which only sets
    /// the flag, is updated. Returns the session and whether it is new.
    pub fn register(
        &mut self,
        user: &str,
        model: &ModelHandle,
        settings: &ValidSessionSettings,
    ) -> Result<(SessionInfo, bool)> {
        check_user(user)?;
        for _ in 0..2 {
            if let Some(info) = self.find(user, model.path())? {
                // Its calibration belongs to the weights it was made with.
                if engine!(self, e => e.stored_model(info.id))?.hash != model.hash() as i64 {
                    return Err(Error::ModelChanged {
                        path: model.path().to_path_buf(),
                    });
                }
                check_compatible(user, &info.settings, settings)?;
                if *settings != info.settings {
                    self.update_settings(info.id, settings)?;
                    return Ok((self.info(info.id)?, false));
                }
                return Ok((info, false));
            }
            // Refused settings are refused before anything is written.
            Session::new(model.predictor().clone(), settings.clone())?;
            let json = serde_json::to_string(settings)?;
            // Two processes creating the same user's session at once: the
            // unique key lets one insert it and the other find it.
            if let Some(id) = engine!(self, e => e.insert_session(user, model, &json))? {
                return Ok((self.info(id)?, true));
            }
        }
        Err(Error::SessionNotFound { id: -1 })
    }

    /// Opens the session of `user` with `model`, creating it with `settings`
    /// if it does not exist, and takes it ([`Store::claim`]; as
    /// [`Store::register`] for the settings).
    pub fn open_session(
        &mut self,
        user: &str,
        model: &ModelHandle,
        settings: ValidSessionSettings,
    ) -> Result<(i64, Session)> {
        let (info, new) = self.register(user, model, &settings)?;
        if new {
            self.claim(info.id)?;
            return Ok((info.id, model.new_session(settings)?));
        }
        Ok((info.id, self.resume(info.id, model)?))
    }

    /// Stores new settings for session `id` (after [`check_compatible`]).
    pub fn update_settings(&mut self, id: i64, settings: &ValidSessionSettings) -> Result<()> {
        let json = serde_json::to_string(settings)?;
        engine!(self, e => e.update_settings(id, &json))
    }

    /// Takes session `id` and rebuilds it from its snapshot and step log,
    /// bit-identical to the calibrator that acknowledged its last step.
    pub fn resume(&mut self, id: i64, model: &ModelHandle) -> Result<Session> {
        self.claim(id)?;
        let row = engine!(self, e => e.stored_model(id))?;
        if row.hash != model.hash() as i64 || Path::new(&row.path) != model.path() {
            return Err(Error::ModelChanged {
                path: model.path().to_path_buf(),
            });
        }
        let settings: ValidSessionSettings = serde_json::from_str(&row.settings)?;
        let (n, asked, calibrator) = engine!(self, e => e.replay(id, &settings, row.dim))?;
        let window = settings.adapt().map(|a| a.window);
        let mut session =
            Session::resume(model.predictor().clone(), settings, calibrator, n, asked)?;
        if let Some(window) = window {
            model.give_replay_population(&mut session)?;
            let read = engine!(self, e => e.adaptation(id, window))?;
            read.restore(id, &mut session)?;
        }
        Ok(session)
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
                let (n, bytes) = engine!(self, e => e.last_snapshot(id))?.unwrap_or((0, 0));
                let next = n.saturating_add(interval(self.snapshot_every, bytes));
                self.next_snapshot.insert(id, next);
                next
            }
        };
        Ok(steps >= next)
    }

    /// [`Store::commit_step_from`] with the snapshot, if any, made beforehand
    /// ([`Snapshot::of`], outside any lock the store's callers share: its
    /// cost grows with the state); only its bytes are written here. On
    /// PostgreSQL the commit checks, in its own transaction, that this store
    /// still owns the session ([`Error::SessionElsewhere`] when not: then
    /// nothing is written).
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
        // Only a snapshot of this very step is written (one made for another
        // is ignored); the log alone is authoritative without it.
        let snapshot = snapshot.filter(|s| s.steps() == rec.n + 1);
        let json = snapshot.and_then(Snapshot::json);
        // The versions that took over at this step, and the rounds refused
        // at it, are in the log exactly when the step is.
        let adapt = crate::adapted::AdaptWrite::of(session, rec.n)?;
        let step = crate::info::StepWrite {
            id,
            rec: &rec,
            origin,
            snapshot: json,
            adapt: &adapt,
        };
        engine!(self, e => e.write_step(&step))?;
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
    pub fn transitions(&mut self, id: i64) -> Result<Transitions> {
        engine!(self, e => e.transitions(id))
    }

    /// Session `id`'s ask-for-help queries: counts, rate and cost, and the
    /// last [`crate::query::MAX_LISTED_QUERIES`] queries (one read
    /// transaction).
    pub fn queries(&mut self, id: i64) -> Result<QueriesReply> {
        engine!(self, e => e.queries(id))
    }

    /// Writes session `id` as a transitions CSV, atomically.
    pub fn write_transitions(&mut self, id: i64, path: &Path) -> Result<()> {
        Ok(self.transitions(id)?.write_csv(path)?)
    }

    /// Takes session `id` for this store. On PostgreSQL: free, expired or
    /// already this store's, it is leased for the TTL (a new epoch, so that
    /// a former owner's late commits are refused); another live owner's
    /// lease is [`Error::SessionElsewhere`], with how long it has left. On
    /// SQLite, whose one writer owns every session: nothing to do.
    pub fn claim(&mut self, id: i64) -> Result<()> {
        let _ = id; // the one writer of an SQLite file owns every session
        match &mut self.engine {
            Engine::Sqlite(_) => Ok(()),
            #[cfg(feature = "postgres")]
            Engine::Postgres(p) => p.claim(id),
        }
    }

    /// Whether this store owns session `id`, as of its last commit, claim or
    /// renewal (always on SQLite).
    pub fn holds(&self, id: i64) -> bool {
        let _ = id; // the one writer of an SQLite file owns every session
        match &self.engine {
            Engine::Sqlite(_) => true,
            #[cfg(feature = "postgres")]
            Engine::Postgres(p) => p.holds(id),
        }
    }

    /// Renews this store's lease on every session it owns that `keep(id,
    /// wanted)` says is still in use, and gives up the others; `wanted` says
    /// another store asked for the session since the last renewal (its
    /// claim was refused), so that an owner not using it may give it up at
    /// once. Call it well within the TTL. Returns the sessions it no longer
    /// owns (given up, or lost to another store after its lease ran out).
    /// Nothing on SQLite.
    pub fn renew(&mut self, keep: impl Fn(i64, bool) -> bool) -> Result<Vec<i64>> {
        match &mut self.engine {
            Engine::Sqlite(_) => {
                let _ = keep;
                Ok(Vec::new())
            }
            #[cfg(feature = "postgres")]
            Engine::Postgres(p) => p.renew(keep),
        }
    }

    /// Gives session `id` up (another store may claim it at once).
    pub fn release(&mut self, id: i64) -> Result<()> {
        let _ = id; // the one writer of an SQLite file owns every session
        match &mut self.engine {
            Engine::Sqlite(_) => Ok(()),
            #[cfg(feature = "postgres")]
            Engine::Postgres(p) => p.release(id),
        }
    }

    /// This store's name as a session's owner (PostgreSQL), `None` on SQLite.
    pub fn owner(&self) -> Option<&str> {
        match &self.engine {
            Engine::Sqlite(_) => None,
            #[cfg(feature = "postgres")]
            Engine::Postgres(p) => Some(p.owner()),
        }
    }
}

#[cfg(test)]
mod tests;
