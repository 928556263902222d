//! The PostgreSQL engine (cargo feature `postgres`): the same sessions, step
//! logs, queries and snapshots as the SQLite file, in one shared database
//! that several processes use at once ([`PgStore`]).
//!
//! A session resumes exactly as from SQLite: the snapshot, then every logged
//! step re-applied and checked bit for bit (`crate::log`). A step is one
//! transaction, committed (with `synchronous_commit` as the server has it, on
//! by default) before [`PgStore::commit_step`] returns, so an acknowledged
//! step is never lost; its primary key `(session, n)` refuses a second write
//! of the same step.
//!
//! The schema is recognised by its `cteleop_schema` table: a database holding
//! tables of our names without it is another program's
//! ([`Error::ForeignDatabase`]), one of a newer version is refused
//! ([`Error::SchemaVersion`]); neither is altered. Concurrent first opens
//! create the tables once (a transaction-level advisory lock).
//!
//! One owner per session: a store owns the sessions it opened through a
//! lease row (owner, epoch, expiry; [`PgStore::claim`]), renewed by each
//! commit and by [`PgStore::renew`], given up on drop, and expiring
//! [`DEFAULT_LEASE_TTL`] after its owner stopped (killed, cut off, hung);
//! another store asking for the session meanwhile gets
//! [`Error::SessionElsewhere`] with how long to wait. A commit checks the lease
//! in its own transaction, at the epoch claimed, so a former owner that lost
//! its lease writes nothing (a lease survives a PostgreSQL restart, unlike an
//! advisory lock held on a connection).
//!
//! What this engine does not do yet (issue 29): TLS (`sslmode=require` is refused by the connection);
//! `cteleop serve` still runs on SQLite only.

use std::path::PathBuf;
use std::str::FromStr;

use postgres::{Client, Config, NoTls};
use teleop_model::Predictor;
use teleop_session::ValidSessionSettings;

use crate::error::{Error, Result};
use crate::log::{Logged, LoggedStep, blob, real, replay_log, start_calibrator};
use crate::query::{IntentSource, StepOrigin};
use crate::snapshot::{Snapshot, interval};
use crate::store::{DEFAULT_SNAPSHOT_EVERY, ModelHandle, Session, SessionInfo};
use crate::store::{check_compatible, check_user, now_ms};

mod export;
mod lease;
mod pgpass;

/// The schema version this build reads and writes.
pub const PG_SCHEMA_VERSION: i32 = 1;

/// The tables of the schema (the first is its marker).
const TABLES: [&str; 5] = [
    "cteleop_schema",
    "sessions",
    "steps",
    "queries",
    "snapshots",
];

/// Any number that names the schema's creation lock (pg_advisory_xact_lock).
const SCHEMA_LOCK: i64 = 0x6374_656c_656f_7001;

const CREATE: &str = "
CREATE TABLE cteleop_schema (version INTEGER NOT NULL);
CREATE TABLE sessions (
    id BIGSERIAL PRIMARY KEY,
    \"user\" TEXT NOT NULL,
    model TEXT NOT NULL,
    model_hash BIGINT NOT NULL,
    action_dim BIGINT NOT NULL,
    settings TEXT NOT NULL,
    created_ms BIGINT NOT NULL,
    UNIQUE (\"user\", model)
);
CREATE TABLE steps (
    session BIGINT NOT NULL REFERENCES sessions(id),
    n BIGINT NOT NULL,
    state BYTEA NOT NULL,
    input BYTEA NOT NULL,
    lower BYTEA NOT NULL,
    mean BYTEA NOT NULL,
    upper BYTEA NOT NULL,
    truth BYTEA NOT NULL,
    err BOOLEAN NOT NULL,
    alpha DOUBLE PRECISION,
    lambda DOUBLE PRECISION,
    uncertainty DOUBLE PRECISION,
    flagged BOOLEAN NOT NULL,
    source TEXT,
    PRIMARY KEY (session, n)
);
CREATE TABLE queries (
    session BIGINT NOT NULL REFERENCES sessions(id),
    n BIGINT NOT NULL,
    answer TEXT NOT NULL,
    seconds DOUBLE PRECISION NOT NULL,
    PRIMARY KEY (session, n)
);
CREATE TABLE snapshots (
    session BIGINT PRIMARY KEY REFERENCES sessions(id),
    n BIGINT NOT NULL,
    state TEXT NOT NULL
);
CREATE TABLE leases (
    session BIGINT PRIMARY KEY REFERENCES sessions(id),
    owner TEXT NOT NULL,
    epoch BIGINT NOT NULL,
    expires_at TIMESTAMPTZ NOT NULL
);
";

/// How long a session stays its owner's without a commit or a renewal.
pub const DEFAULT_LEASE_TTL: std::time::Duration = std::time::Duration::from_millis(1500);

/// Every user's sessions in one PostgreSQL database.
pub struct PgStore {
    client: Client,
    /// This process's name as a session's owner (unique per store).
    owner: String,
    lease_ttl: std::time::Duration,
    /// The sessions this store owns, with the epoch of its lease on each.
    leases: std::collections::HashMap<i64, i64>,
    /// `postgres://user@host:port/db`, without the password: what errors name.
    target: String,
    snapshot_every: u64,
    next_snapshot: std::collections::HashMap<i64, u64>,
}

impl Drop for PgStore {
    /// Gives up every session it owns, so another store may take them at once
    /// (a killed process's leases expire after their TTL instead).
    fn drop(&mut self) {
        let _ = self
            .client
            .execute("DELETE FROM leases WHERE owner = $1", &[&self.owner]);
    }
}

impl std::fmt::Debug for PgStore {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PgStore")
            .field("target", &self.target)
            .finish_non_exhaustive()
    }
}

/// The first host a configuration names (`localhost` when none).
fn host_of(config: &Config) -> String {
    match config.get_hosts().first() {
        Some(postgres::config::Host::Tcp(h)) => h.clone(),
        Some(postgres::config::Host::Unix(p)) => p.display().to_string(),
        None => "localhost".into(),
    }
}

/// The first port a configuration names (5432 when none).
fn port_of(config: &Config) -> u16 {
    config.get_ports().first().copied().unwrap_or(5432)
}

/// Where a configuration connects, without its password.
fn target_of(config: &Config) -> String {
    let (host, port) = (host_of(config), port_of(config));
    format!(
        "postgres://{}@{host}:{port}/{}",
        config.get_user().unwrap_or("?"),
        config.get_dbname().unwrap_or("?")
    )
}

/// The error of a failed call to the database at `target`.
pub(crate) fn on(target: &str) -> impl Fn(postgres::Error) -> Error + '_ {
    move |source| Error::Postgres {
        target: target.to_owned(),
        source,
    }
}

impl PgStore {
    /// Connects to the database a `postgres://` URL names (the password from
    /// the URL, else `$PGPASSWORD`, else the password file `$PGPASSFILE` or
    /// `~/.pgpass`, as libpq reads it) and brings its schema up: created in an
    /// empty database, refused (and left as it is) when foreign or newer.
    /// Errors name the user, host, port and database, never the password.
    pub fn open(url: &str) -> Result<Self> {
        let mut config = Config::from_str(url).map_err(|source| Error::Postgres {
            target: "the database URL".into(),
            source,
        })?;
        if config.get_password().is_none()
            && let Some(pw) = std::env::var_os("PGPASSWORD")
        {
            config.password(pw.as_encoded_bytes());
        }
        if config.get_password().is_none()
            && let Some(file) = pgpass::default_path()
            && let Some(pw) = pgpass::lookup(
                &file,
                &host_of(&config),
                port_of(&config),
                config.get_dbname().unwrap_or(""),
                config.get_user().unwrap_or(""),
            )
        {
            config.password(pw);
        }
        let target = target_of(&config);
        let client = config.connect(NoTls).map_err(|source| Error::Postgres {
            target: target.clone(),
            source,
        })?;
        static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
        let host = std::fs::read_to_string("/etc/hostname").unwrap_or_default();
        let owner = format!(
            "{}:{}:{}:{}",
            host.trim(),
            std::process::id(),
            now_ms(),
            NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
        );
        let mut store = Self {
            client,
            owner,
            lease_ttl: DEFAULT_LEASE_TTL,
            leases: std::collections::HashMap::new(),
            target,
            snapshot_every: DEFAULT_SNAPSHOT_EVERY,
            next_snapshot: std::collections::HashMap::new(),
        };
        store.bring_up()?;
        Ok(store)
    }

    /// Steps between snapshots, >= 1 (default [`DEFAULT_SNAPSHOT_EVERY`]).
    pub fn with_snapshot_every(mut self, steps: u64) -> Self {
        self.snapshot_every = steps.max(1);
        self
    }

    /// How long a session stays this store's without a commit or a
    /// [`Self::renew`] (default [`DEFAULT_LEASE_TTL`]; at least 100 ms).
    pub fn with_lease_ttl(mut self, ttl: std::time::Duration) -> Self {
        self.lease_ttl = ttl.max(std::time::Duration::from_millis(100));
        self
    }

    /// This store's name as a session's owner.
    pub fn owner(&self) -> &str {
        &self.owner
    }

    pub(crate) fn ttl_ms(&self) -> f64 {
        self.lease_ttl.as_secs_f64() * 1000.0
    }

    /// The connection (for the copy from another engine).
    pub(crate) fn client(&mut self) -> &mut Client {
        &mut self.client
    }

    /// `postgres://user@host:port/db` (no password).
    pub fn target(&self) -> &str {
        &self.target
    }

    fn bring_up(&mut self) -> Result<()> {
        let target = self.target.clone();
        let pg = |source| Error::Postgres {
            target: target.clone(),
            source,
        };
        let mut tx = self.client.transaction().map_err(pg)?;
        tx.execute("SELECT pg_advisory_xact_lock($1)", &[&SCHEMA_LOCK])
            .map_err(pg)?;
        let found: Vec<String> = tx
            .query(
                // pg_class, not information_schema: it lists tables this role
                // may not read too (another program's are foreign all the same).
                "SELECT c.relname::TEXT FROM pg_class c JOIN pg_namespace s ON s.oid = c.relnamespace \
                 WHERE s.nspname = current_schema() AND c.relname = ANY($1)",
                &[&TABLES.as_slice()],
            )
            .map_err(pg)?
            .iter()
            .map(|r| r.get(0))
            .collect();
        let shown = PathBuf::from(&target);
        if found.is_empty() {
            tx.batch_execute(CREATE).map_err(pg)?;
            tx.execute(
                "INSERT INTO cteleop_schema (version) VALUES ($1)",
                &[&PG_SCHEMA_VERSION],
            )
            .map_err(pg)?;
        } else if !found.iter().any(|t| t == TABLES[0]) {
            return Err(Error::ForeignDatabase {
                path: shown,
                reason: format!(
                    "it has tables named {} but no cteleop_schema",
                    found.join(", ")
                ),
            });
        } else {
            let version: Option<i32> = tx
                .query_opt("SELECT MAX(version) FROM cteleop_schema", &[])
                .map_err(pg)?
                .and_then(|r| r.get(0));
            match version {
                Some(PG_SCHEMA_VERSION) if found.len() == TABLES.len() => {}
                Some(v) if v > PG_SCHEMA_VERSION => {
                    return Err(Error::SchemaVersion {
                        path: shown,
                        found: i64::from(v),
                        expected: i64::from(PG_SCHEMA_VERSION),
                    });
                }
                _ => {
                    return Err(Error::ForeignDatabase {
                        path: shown,
                        reason: "its cteleop_schema does not describe its tables".into(),
                    });
                }
            }
        }
        tx.commit().map_err(pg)?;
        Ok(())
    }

    /// The stored session `id`.
    pub fn info(&mut self, id: i64) -> Result<SessionInfo> {
        let pg = on(&self.target);
        let row = self
            .client
            .query_opt(
                "SELECT id, \"user\", model, settings, created_ms, \
                 (SELECT COALESCE(MAX(n) + 1, 0) FROM steps WHERE session = $1) \
                 FROM sessions WHERE id = $1",
                &[&id],
            )
            .map_err(&pg)?
            .ok_or(Error::SessionNotFound { id })?;
        let settings: String = row.get(3);
        Ok(SessionInfo {
            id: row.get(0),
            user: row.get(1),
            model: PathBuf::from(row.get::<_, String>(2)),
            settings: serde_json::from_str(&settings)?,
            steps: row.get::<_, i64>(5) as u64,
            created_ms: row.get(4),
        })
    }

    /// The session of `user` with the controller at `model` (canonical), if any.
    pub fn find(&mut self, user: &str, model: &std::path::Path) -> Result<Option<SessionInfo>> {
        let pg = on(&self.target);
        let id: Option<i64> = self
            .client
            .query_opt(
                "SELECT id FROM sessions WHERE \"user\" = $1 AND model = $2",
                &[&user, &model.to_string_lossy().as_ref()],
            )
            .map_err(pg)?
            .map(|r| r.get(0));
        id.map(|id| self.info(id)).transpose()
    }

    /// Every stored session.
    pub fn sessions(&mut self) -> Result<Vec<SessionInfo>> {
        let pg = on(&self.target);
        let ids: Vec<i64> = self
            .client
            .query("SELECT id FROM sessions ORDER BY id", &[])
            .map_err(pg)?
            .iter()
            .map(|r| r.get(0))
            .collect();
        ids.into_iter().map(|id| self.info(id)).collect()
    }

    /// Opens the session of `user` with `model`, creating it with `settings`
    /// if it does not exist (as [`crate::Store::open_session`]).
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
        let pg = on(&self.target);
        // Two processes creating the same user's session at once: the unique
        // key lets one insert it and the other find it.
        let id: Option<i64> = self
            .client
            .query_opt(
                "INSERT INTO sessions (\"user\", model, model_hash, action_dim, settings, created_ms) \
                 VALUES ($1, $2, $3, $4, $5, $6) ON CONFLICT (\"user\", model) DO NOTHING RETURNING id",
                &[
                    &user,
                    &model.path().to_string_lossy().as_ref(),
                    &(model.hash() as i64),
                    &(model.predictor().dims().action as i64),
                    &json,
                    &now_ms(),
                ],
            )
            .map_err(pg)?
            .map(|r| r.get(0));
        match id {
            Some(id) => {
                self.claim(id)?;
                Ok((id, session))
            }
            None => self.open_session(user, model, serde_json::from_str(&json)?),
        }
    }

    /// Stores new settings for session `id` (after [`check_compatible`]).
    pub fn update_settings(&mut self, id: i64, settings: &ValidSessionSettings) -> Result<()> {
        let json = serde_json::to_string(settings)?;
        let pg = on(&self.target);
        self.client
            .execute(
                "UPDATE sessions SET settings = $2 WHERE id = $1",
                &[&id, &json],
            )
            .map_err(pg)?;
        Ok(())
    }

    /// Rebuilds session `id` from its snapshot and step log, bit-identical
    /// to the calibrator that acknowledged its last step.
    pub fn resume(&mut self, id: i64, model: &ModelHandle) -> Result<Session> {
        self.claim(id)?;
        let pg = on(&self.target);
        let row = self
            .client
            .query_opt(
                "SELECT model, model_hash, action_dim, settings FROM sessions WHERE id = $1",
                &[&id],
            )
            .map_err(&pg)?
            .ok_or(Error::SessionNotFound { id })?;
        let (path, hash): (String, i64) = (row.get(0), row.get(1));
        if hash != model.hash() as i64 || std::path::Path::new(&path) != model.path() {
            return Err(Error::ModelChanged {
                path: model.path().to_path_buf(),
            });
        }
        let dim = row.get::<_, i64>(2) as usize;
        let settings: ValidSessionSettings = serde_json::from_str(&row.get::<_, String>(3))?;
        let snapshot = self
            .client
            .query_opt("SELECT n, state FROM snapshots WHERE session = $1", &[&id])
            .map_err(&pg)?
            .map(|r| (r.get::<_, i64>(0) as u64, r.get::<_, String>(1)));
        let (n, mut calibrator) = start_calibrator(id, &settings, dim, snapshot)?;
        let real = |r: &postgres::Row, i: usize| {
            r.get::<_, Option<f64>>(i)
                .map_or(Logged::Null, Logged::Real)
        };
        let steps: Vec<Result<LoggedStep>> = self
            .client
            .query(
                "SELECT n, lower, mean, upper, truth, err, alpha, lambda, uncertainty \
                 FROM steps WHERE session = $1 AND n >= $2 ORDER BY n",
                &[&id, &(n as i64)],
            )
            .map_err(&pg)?
            .iter()
            .map(|r| {
                Ok(LoggedStep {
                    n: r.get::<_, i64>(0) as u64,
                    lower: r.get(1),
                    mean: r.get(2),
                    upper: r.get(3),
                    truth: r.get(4),
                    err: r.get(5),
                    alpha: real(r, 6),
                    lambda: real(r, 7),
                    uncertainty: real(r, 8),
                })
            })
            .collect();
        let n = replay_log(id, dim, n, &mut calibrator, steps)?;
        Ok(Session::resume(
            model.predictor().clone(),
            settings,
            calibrator,
            n,
        )?)
    }

    /// Commits the step just completed by `session.feedback` (one
    /// transaction, with a snapshot when one is due). Returns once the
    /// commit is done: only then acknowledge the step.
    pub fn commit_step(&mut self, id: i64, session: &Session) -> Result<()> {
        self.commit_step_from(id, session, &StepOrigin::default())
    }

    /// [`Self::commit_step`], logging where the intended action came from
    /// and the query answered at this step, if any.
    pub fn commit_step_from(
        &mut self,
        id: i64,
        session: &Session,
        origin: &StepOrigin,
    ) -> Result<()> {
        let snapshot = self
            .snapshot_due(id, session.steps())?
            .then(|| Snapshot::of(session));
        let Some(rec) = session.last_step() else {
            return Err(teleop_session::Error::NoPendingDecision.into());
        };
        let target = self.target.clone();
        let pg = |source| Error::Postgres {
            target: target.clone(),
            source,
        };
        let Some(&epoch) = self.leases.get(&id) else {
            return Err(Error::SessionElsewhere {
                id,
                owner: String::new(),
                retry_after_ms: 0,
            });
        };
        let ttl = self.ttl_ms();
        let mut tx = self.client.transaction().map_err(pg)?;
        // The lease first: still this store's, at the epoch it claimed (a
        // store whose lease expired and was taken writes nothing), renewed.
        let held = tx
            .execute(
                "UPDATE leases SET expires_at = clock_timestamp() + make_interval(secs => $4::FLOAT8 / 1000) \
                 WHERE session = $1 AND owner = $2 AND epoch = $3 AND expires_at > clock_timestamp()",
                &[&id, &self.owner, &epoch, &ttl],
            )
            .map_err(pg)?;
        if held == 0 {
            drop(tx);
            self.leases.remove(&id);
            return Err(Error::SessionElsewhere {
                id,
                owner: String::new(),
                retry_after_ms: 0,
            });
        }
        tx.execute(
            "INSERT INTO steps (session, n, state, input, lower, mean, upper, truth, err, alpha, \
             lambda, uncertainty, flagged, source) \
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14)",
            &[
                &id,
                &(rec.n as i64),
                &blob(rec.state),
                &blob(rec.input),
                &blob(rec.pred_lower),
                &blob(rec.pred_mean),
                &blob(rec.pred_upper),
                &blob(rec.truth),
                &rec.step.err,
                &real(rec.step.alpha),
                &real(rec.step.lambda),
                &real(rec.step.uncertainty),
                &rec.flagged,
                &origin.source().map(IntentSource::name),
            ],
        )
        .map_err(pg)?;
        if let Some(q) = origin.query() {
            tx.execute(
                "INSERT INTO queries (session, n, answer, seconds) VALUES ($1, $2, $3, $4)",
                &[&id, &(rec.n as i64), &q.answer, &q.seconds],
            )
            .map_err(pg)?;
        }
        let snapshot = snapshot.filter(|s| s.steps() == rec.n + 1);
        if let Some(json) = snapshot.as_ref().and_then(Snapshot::json) {
            tx.execute(
                "INSERT INTO snapshots (session, n, state) VALUES ($1, $2, $3) \
                 ON CONFLICT (session) DO UPDATE SET n = excluded.n, state = excluded.state",
                &[&id, &((rec.n + 1) as i64), &json],
            )
            .map_err(pg)?;
        }
        tx.commit().map_err(pg)?;
        if let Some(s) = snapshot {
            let bytes = s.json().map_or(0, |j| j.len() as u64);
            self.next_snapshot.insert(
                id,
                s.steps()
                    .saturating_add(interval(self.snapshot_every, bytes)),
            );
        }
        Ok(())
    }

    /// Whether session `id`, after `steps` steps, is due a snapshot.
    fn snapshot_due(&mut self, id: i64, steps: u64) -> Result<bool> {
        let next = match self.next_snapshot.get(&id) {
            Some(&next) => next,
            None => {
                let pg = on(&self.target);
                let last = self
                    .client
                    .query_opt(
                        "SELECT n, octet_length(state) FROM snapshots WHERE session = $1",
                        &[&id],
                    )
                    .map_err(pg)?
                    .map(|r| (r.get::<_, i64>(0) as u64, r.get::<_, i32>(1) as u64));
                let (n, bytes) = last.unwrap_or((0, 0));
                let next = n.saturating_add(interval(self.snapshot_every, bytes));
                self.next_snapshot.insert(id, next);
                next
            }
        };
        Ok(steps >= next)
    }
}
