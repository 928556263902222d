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
//! A lost connection (the server restarted, the network cut) is opened
//! again by the next call; the call that saw it fails, and what it was
//! writing either committed or did not, as PostgreSQL decided.
//!
//! TLS: `sslmode` and `sslrootcert` as libpq reads them, through rustls
//! (`tls`).

use std::path::{Path, PathBuf};
use std::str::FromStr;

use conformal::AnyCalibrator;
use postgres::{Client, Config, NoTls};
use teleop_model::Predictor;
use teleop_session::ValidSessionSettings;

use crate::adapted::{AdaptRead, AdaptWrite, EncodedVersion, refused_of};
use crate::error::{Error, Result};
use crate::info::{SessionInfo, StepWrite, StoredModel, now_ms};
use crate::log::{EncodedStep, Logged, LoggedStep, replay_log, start_calibrator};
use crate::model::ModelHandle;
use crate::query::IntentSource;

mod export;
pub(crate) mod labels;
mod lease;
mod pgpass;
mod schema;
mod tls;

use schema::{
    ADAPT_TABLE_COUNT, ADAPT_TABLES, CREATE, LABEL_TABLES, MIGRATE_1_TO_2, MIGRATE_2_TO_3,
    MIGRATE_3_TO_4, MIGRATE_4_TO_5, SCHEMA_LOCK, TABLES,
};
pub(crate) use schema::{INSERT_QUERY, INSERT_REFUSED, INSERT_STEP, INSERT_VERSION};

/// The schema version this build reads and writes.
pub const PG_SCHEMA_VERSION: i32 = crate::schema::PG_VERSION as i32;

/// Inserts step `e` of session `id` ([`INSERT_STEP`]).
pub(crate) fn insert_step(
    tx: &mut postgres::Transaction<'_>,
    id: i64,
    statement: &(impl postgres::ToStatement + ?Sized),
    e: &EncodedStep,
) -> std::result::Result<u64, postgres::Error> {
    tx.execute(
        statement,
        &[
            &id,
            &e.n,
            &e.state,
            &e.input,
            &e.lower,
            &e.mean,
            &e.upper,
            &e.truth,
            &e.err,
            &e.alpha,
            &e.lambda,
            &e.uncertainty,
            &e.flagged,
            &e.source,
            &e.label_prob,
            &e.asked,
        ],
    )
}

/// Inserts what session `id`'s adaptation did at a step (`crate::adapted`).
pub(crate) fn insert_adapt(
    tx: &mut postgres::Transaction<'_>,
    id: i64,
    adapt: &AdaptWrite,
) -> std::result::Result<(), postgres::Error> {
    for v in &adapt.versions {
        insert_version(tx, id, v)?;
    }
    for r in &adapt.refused {
        tx.execute(
            INSERT_REFUSED,
            &[
                &id,
                &i64::from(r.round),
                &(r.answers as i64),
                &(r.at as i64),
                &r.reason,
            ],
        )?;
    }
    Ok(())
}

/// Inserts adapted version `v` of session `id` ([`INSERT_VERSION`]).
pub(crate) fn insert_version(
    tx: &mut postgres::Transaction<'_>,
    id: i64,
    v: &EncodedVersion,
) -> std::result::Result<u64, postgres::Error> {
    tx.execute(
        INSERT_VERSION,
        &[
            &id,
            &v.version,
            &v.answers,
            &v.started_at,
            &v.took_over_at,
            &v.loss_before,
            &v.loss_after,
            &v.user_rows,
            &v.replay_rows,
            &v.weights,
        ],
    )
}

/// How long a session stays its owner's without a commit or a renewal.
pub const DEFAULT_LEASE_TTL: std::time::Duration = std::time::Duration::from_millis(1500);

/// How to reach the database: its configuration (with the password), its
/// TLS (`None`: none at all, `sslmode=disable`) and what errors name.
#[derive(Clone)]
pub(crate) struct Connector {
    config: Config,
    tls: Option<tokio_postgres_rustls::MakeRustlsConnect>,
    /// `postgres://user@host:port/db`, without the password.
    target: String,
}

impl std::fmt::Debug for Connector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.target)
    }
}

impl Connector {
    fn connect(&self) -> Result<Client> {
        match &self.tls {
            Some(tls) => self.config.connect(tls.clone()),
            None => self.config.connect(NoTls),
        }
        .map_err(|source| Error::Postgres {
            target: self.target.clone(),
            source,
        })
    }
}

/// The PostgreSQL engine of a [`crate::Store`]: every user's sessions in one
/// database that several processes share.
pub(crate) struct PgStore {
    client: Client,
    connector: Connector,
    /// This process's name as a session's owner (unique per store).
    owner: String,
    lease_ttl: std::time::Duration,
    /// The sessions this store owns, with the epoch of its lease on each.
    leases: std::collections::HashMap<i64, i64>,
    /// `postgres://user@host:port/db`, without the password: what errors name.
    target: String,
    /// The schema version the database had when opened (`None`: created then).
    pub(crate) found_version: Option<i64>,
}

impl Drop for PgStore {
    /// Gives up every session it owns, so another store may take them at once
    /// (a killed process's leases expire after their TTL instead).
    fn drop(&mut self) {
        if self.leases.is_empty() {
            return;
        }
        // On a thread of its own: the synchronous client runs a runtime of
        // its own, which cannot start inside an async caller's (a server's
        // last handle may drop there).
        let (client, owner) = (&mut self.client, &self.owner);
        std::thread::scope(|s| {
            s.spawn(|| {
                let _ = client.execute("DELETE FROM leases WHERE owner = $1", &[owner]);
            });
        });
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
    /// the URL, else the `password_file`, else `$PGPASSWORD`, else the
    /// password file `$PGPASSFILE` or `~/.pgpass`, as libpq reads it) and
    /// brings its schema up: created in an empty database, refused (and left
    /// as it is) when foreign or newer. Errors name the user, host, port and
    /// database, never the password.
    pub(crate) fn open(url: &str, password_file: Option<&Path>) -> Result<Self> {
        let mut store = Self::reader(&Self::connector_of(url, password_file)?)?;
        store.found_version = store.bring_up()?;
        Ok(store)
    }

    fn connector_of(url: &str, password_file: Option<&Path>) -> Result<Connector> {
        let invalid = |reason: String| Error::InvalidDbUrl {
            url: crate::url::redact(url),
            reason,
        };
        let (driver_url, tls_params) = tls::split(url).map_err(invalid)?;
        let tls = tls::connector(&tls_params).map_err(invalid)?;
        let mut config = Config::from_str(&driver_url).map_err(|source| Error::Postgres {
            target: crate::url::redact(url),
            source,
        })?;
        if config.get_password().is_none()
            && let Some(file) = password_file
        {
            let text = std::fs::read_to_string(file).map_err(|source| Error::Io {
                path: file.to_path_buf(),
                source,
            })?;
            config.password(text.lines().next().unwrap_or(""));
        }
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
        // A dead server or a cut link is noticed in about two seconds, not
        // the minutes of the operating system's defaults.
        config
            .connect_timeout(std::time::Duration::from_secs(2))
            .keepalives(true)
            .keepalives_idle(std::time::Duration::from_secs(1))
            .keepalives_interval(std::time::Duration::from_secs(1))
            .keepalives_retries(1)
            .tcp_user_timeout(std::time::Duration::from_millis(1500));
        let target = target_of(&config);
        Ok(Connector {
            config,
            tls,
            target,
        })
    }

    /// A store on a new connection to an existing schema (a reader: it owns
    /// no session until it claims one).
    pub(crate) fn reader(connector: &Connector) -> Result<Self> {
        let client = connector.connect()?;
        static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
        // The machine's name, read once (a reader opens per long request).
        static HOST: std::sync::OnceLock<String> = std::sync::OnceLock::new();
        let host = HOST.get_or_init(|| {
            std::fs::read_to_string("/etc/hostname")
                .unwrap_or_default()
                .trim()
                .to_owned()
        });
        let owner = format!(
            "{}:{}:{}:{}",
            host,
            std::process::id(),
            now_ms(),
            NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
        );
        Ok(Self {
            client,
            connector: connector.clone(),
            owner,
            lease_ttl: DEFAULT_LEASE_TTL,
            leases: std::collections::HashMap::new(),
            target: connector.target.clone(),
            found_version: None,
        })
    }

    /// How to open more connections to the same database.
    pub(crate) fn connector(&self) -> &Connector {
        &self.connector
    }

    /// Opens the connection again when it was lost (a restarted server):
    /// the call that saw it go failed; this one goes on.
    pub(crate) fn connected(&mut self) -> Result<()> {
        if self.client.is_closed() {
            self.client = self.connector.connect()?;
        }
        Ok(())
    }

    /// See [`crate::Store::with_lease_ttl`].
    pub(crate) fn set_lease_ttl(&mut self, ttl: std::time::Duration) {
        self.lease_ttl = ttl.max(std::time::Duration::from_millis(100));
    }

    /// This store's name as a session's owner.
    pub(crate) fn owner(&self) -> &str {
        &self.owner
    }

    pub(crate) fn ttl_ms(&self) -> f64 {
        self.lease_ttl.as_secs_f64() * 1000.0
    }

    /// The connection (for the copy from another engine).
    pub(crate) fn client(&mut self) -> Result<&mut Client> {
        self.connected()?;
        Ok(&mut self.client)
    }

    /// `postgres://user@host:port/db` (no password).
    pub(crate) fn target(&self) -> &str {
        &self.target
    }

    /// Creates the schema in an empty database, or checks it; returns the
    /// version found (`None` when created).
    fn bring_up(&mut self) -> Result<Option<i64>> {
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
        let mut had = None;
        if found.is_empty() {
            tx.batch_execute(CREATE).map_err(pg)?;
            tx.batch_execute(LABEL_TABLES).map_err(pg)?;
            tx.batch_execute(ADAPT_TABLES).map_err(pg)?;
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
            // Versions 1 to 4 had every table but the adaptation ones.
            let old = TABLES.len() - ADAPT_TABLE_COUNT;
            let has_old =
                found.len() == old && found.iter().all(|t| TABLES[..old].contains(&t.as_str()));
            match version {
                Some(PG_SCHEMA_VERSION) if found.len() == TABLES.len() => {
                    had = Some(i64::from(PG_SCHEMA_VERSION));
                }
                Some(v @ 1..=4) if has_old => {
                    if v == 1 {
                        tx.batch_execute(MIGRATE_1_TO_2).map_err(pg)?;
                    }
                    if v <= 2 {
                        tx.batch_execute(LABEL_TABLES).map_err(pg)?;
                        tx.batch_execute(MIGRATE_2_TO_3).map_err(pg)?;
                    }
                    if v <= 3 {
                        tx.batch_execute(MIGRATE_3_TO_4).map_err(pg)?;
                    }
                    tx.batch_execute(ADAPT_TABLES).map_err(pg)?;
                    tx.batch_execute(MIGRATE_4_TO_5).map_err(pg)?;
                    had = Some(i64::from(v));
                }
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
        // A role that may read but not write (a read-only role, a replica
        // of the database) would fail at the first step: say so now.
        let writable: bool = tx
            .query_one(
                "SELECT bool_and(has_table_privilege(t, 'INSERT, UPDATE, DELETE')) \
                 FROM unnest($1::TEXT[]) AS t",
                &[&[
                    "sessions",
                    "steps",
                    "queries",
                    "snapshots",
                    "leases",
                    "labels",
                    "label_queries",
                    "adapted_versions",
                    "refused_rounds",
                ]
                .as_slice()],
            )
            .map_err(pg)?
            .get(0);
        let read_only: String = tx
            .query_one("SHOW transaction_read_only", &[])
            .map_err(pg)?
            .get(0);
        if !writable || read_only == "on" {
            return Err(Error::ReadOnly {
                target: target.clone(),
            });
        }
        tx.commit().map_err(pg)?;
        Ok(had)
    }

    pub(crate) fn stored_model(&mut self, id: i64) -> Result<StoredModel> {
        self.connected()?;
        let pg = on(&self.target);
        let row = self
            .client
            .query_opt(
                "SELECT \"user\", model, model_hash, action_dim, settings, created_ms \
                 FROM sessions WHERE id = $1",
                &[&id],
            )
            .map_err(&pg)?
            .ok_or(Error::SessionNotFound { id })?;
        Ok(StoredModel {
            user: row.get(0),
            path: row.get(1),
            hash: row.get(2),
            dim: row.get::<_, i64>(3) as usize,
            settings: row.get(4),
            created_ms: row.get(5),
        })
    }

    pub(crate) fn info(&mut self, id: i64) -> Result<SessionInfo> {
        let row = self.stored_model(id)?;
        let pg = on(&self.target);
        let steps: i64 = self
            .client
            .query_one(
                "SELECT COALESCE(MAX(n) + 1, 0) FROM steps WHERE session = $1",
                &[&id],
            )
            .map_err(&pg)?
            .get(0);
        row.info(id, steps as u64)
    }

    pub(crate) fn find_id(&mut self, user: &str, model: &Path) -> Result<Option<i64>> {
        self.connected()?;
        let pg = on(&self.target);
        Ok(self
            .client
            .query_opt(
                "SELECT id FROM sessions WHERE \"user\" = $1 AND model = $2",
                &[&user, &model.to_string_lossy().as_ref()],
            )
            .map_err(pg)?
            .map(|r| r.get(0)))
    }

    pub(crate) fn session_ids(&mut self) -> Result<Vec<i64>> {
        self.connected()?;
        let pg = on(&self.target);
        Ok(self
            .client
            .query("SELECT id FROM sessions ORDER BY id", &[])
            .map_err(pg)?
            .iter()
            .map(|r| r.get(0))
            .collect())
    }

    /// Creates `user`'s session with `model`; `None` when it exists (another
    /// process may have created it a moment ago: the unique key decides).
    pub(crate) fn insert_session(
        &mut self,
        user: &str,
        model: &ModelHandle,
        settings: &str,
    ) -> Result<Option<i64>> {
        self.connected()?;
        let pg = on(&self.target);
        Ok(self
            .client
            .query_opt(
                "INSERT INTO sessions (\"user\", model, model_hash, action_dim, settings, created_ms) \
                 VALUES ($1, $2, $3, $4, $5, $6) ON CONFLICT (\"user\", model) DO NOTHING RETURNING id",
                &[
                    &user,
                    &model.path().to_string_lossy().as_ref(),
                    &(model.hash() as i64),
                    &(model.predictor().dims().action as i64),
                    &settings,
                    &now_ms(),
                ],
            )
            .map_err(pg)?
            .map(|r| r.get(0)))
    }

    pub(crate) fn update_settings(&mut self, id: i64, settings: &str) -> Result<()> {
        self.connected()?;
        let pg = on(&self.target);
        self.client
            .execute(
                "UPDATE sessions SET settings = $2 WHERE id = $1",
                &[&id, &settings],
            )
            .map_err(pg)?;
        Ok(())
    }

    /// A read-only transaction that sees one commit throughout.
    pub(crate) fn snapshot_read(&mut self) -> Result<postgres::Transaction<'_>> {
        self.connected()?;
        self.client
            .build_transaction()
            .isolation_level(postgres::IsolationLevel::RepeatableRead)
            .read_only(true)
            .start()
            .map_err(on(&self.target))
    }

    /// As the SQLite engine's, reading the snapshot and the log after it in
    /// one read transaction.
    pub(crate) fn replay(
        &mut self,
        id: i64,
        settings: &ValidSessionSettings,
        dim: usize,
    ) -> Result<(u64, u64, AnyCalibrator)> {
        let target = self.target.clone();
        let pg = on(&target);
        let mut tx = self.snapshot_read()?;
        let snapshot = tx
            .query_opt("SELECT n, state FROM snapshots WHERE session = $1", &[&id])
            .map_err(&pg)?
            .map(|r| (r.get::<_, i64>(0) as u64, r.get::<_, String>(1)));
        let (n, mut calibrator) = start_calibrator(id, settings, dim, snapshot)?;
        let real = |r: &postgres::Row, i: usize| {
            r.get::<_, Option<f64>>(i)
                .map_or(Logged::Null, Logged::Real)
        };
        let asked: i64 = tx
            .query_one(
                "SELECT COUNT(*) FROM steps WHERE session = $1 AND asked",
                &[&id],
            )
            .map_err(&pg)?
            .get(0);
        let rows = tx
            .query(
                "SELECT n, lower, mean, upper, truth, err, alpha, lambda, uncertainty, label_prob, asked \
                 FROM steps WHERE session = $1 AND n >= $2 ORDER BY n",
                &[&id, &(n as i64)],
            )
            .map_err(&pg)?;
        tx.commit().map_err(&pg)?;
        let steps = rows.iter().map(|r| {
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
                label_prob: real(r, 9),
                asked: r.get(10),
            })
        });
        let n = replay_log(id, dim, n, &mut calibrator, steps)?;
        Ok((n, asked as u64, calibrator))
    }

    /// Session `id`'s adaptation: its answered steps (the last `window`),
    /// versions and refused rounds, in one read transaction.
    pub(crate) fn adaptation(&mut self, id: i64, window: usize) -> Result<AdaptRead> {
        let target = self.target.clone();
        let pg = on(&target);
        let mut tx = self.snapshot_read()?;
        let answers: i64 = tx
            .query_one(
                "SELECT COUNT(*) FROM steps WHERE session = $1 AND truth IS NOT NULL",
                &[&id],
            )
            .map_err(&pg)?
            .get(0);
        let recent = tx
            .query(
                "SELECT n, state, input, truth FROM steps WHERE session = $1 AND truth IS NOT NULL \
                 ORDER BY n DESC LIMIT $2",
                &[&id, &i64::try_from(window).unwrap_or(i64::MAX)],
            )
            .map_err(&pg)?
            .iter()
            .map(|r| (r.get::<_, i64>(0) as u64, r.get(1), r.get(2), r.get(3)))
            .collect();
        let versions = tx
            .query(
                "SELECT version, answers, started_at, took_over_at, loss_before, loss_after, \
                 user_rows, replay_rows, weights FROM adapted_versions WHERE session = $1 ORDER BY version",
                &[&id],
            )
            .map_err(&pg)?
            .iter()
            .map(|r| EncodedVersion {
                version: r.get(0),
                answers: r.get(1),
                started_at: r.get(2),
                took_over_at: r.get(3),
                loss_before: r.get(4),
                loss_after: r.get(5),
                user_rows: r.get(6),
                replay_rows: r.get(7),
                weights: r.get(8),
            })
            .collect();
        let refused = tx
            .query(
                "SELECT round, answers, at, reason FROM refused_rounds WHERE session = $1 ORDER BY round",
                &[&id],
            )
            .map_err(&pg)?
            .iter()
            .map(|r| refused_of(id, r.get(0), r.get(1), r.get(2), r.get(3)))
            .collect::<Result<_>>()?;
        tx.commit().map_err(&pg)?;
        Ok(AdaptRead {
            answers: answers as u64,
            recent,
            versions,
            refused,
        })
    }

    /// The step count and size of session `id`'s snapshot, if it has one.
    pub(crate) fn last_snapshot(&mut self, id: i64) -> Result<Option<(u64, u64)>> {
        self.connected()?;
        let pg = on(&self.target);
        Ok(self
            .client
            .query_opt(
                "SELECT n, octet_length(state) FROM snapshots WHERE session = $1",
                &[&id],
            )
            .map_err(pg)?
            .map(|r| (r.get::<_, i64>(0) as u64, r.get::<_, i32>(1) as u64)))
    }

    /// Writes step `rec` of session `id` (its query, the snapshot after it
    /// when given) in one transaction that first checks this store still
    /// owns the session at the epoch it claimed, and renews that lease: a
    /// store that lost it writes nothing ([`Error::SessionElsewhere`]).
    pub(crate) fn write_step(&mut self, step: &StepWrite<'_>) -> Result<()> {
        let StepWrite {
            id,
            rec,
            origin,
            snapshot,
            adapt,
        } = *step;
        let Some(&epoch) = self.leases.get(&id) else {
            return Err(Error::lease_lost(id));
        };
        self.connected()?;
        let pg = on(&self.target);
        let ttl = self.ttl_ms();
        let mut tx = self.client.transaction().map_err(&pg)?;
        // Still this store's at the epoch it claimed: nobody claimed it
        // since, even if its time ran out meanwhile (a claim would have
        // moved the epoch on), so this store's memory is the session's.
        let held = tx
            .execute(
                "UPDATE leases SET expires_at = clock_timestamp() + make_interval(secs => $4::FLOAT8 / 1000) \
                 WHERE session = $1 AND owner = $2 AND epoch = $3",
                &[&id, &self.owner, &epoch, &ttl],
            )
            .map_err(&pg)?;
        if held == 0 {
            drop(tx);
            self.leases.remove(&id);
            return Err(Error::lease_lost(id));
        }
        insert_step(
            &mut tx,
            id,
            INSERT_STEP,
            &EncodedStep::of(rec, origin.source().map(IntentSource::name)),
        )
        .map_err(&pg)?;
        if let Some(q) = origin.query() {
            tx.execute(INSERT_QUERY, &[&id, &(rec.n as i64), &q.answer, &q.seconds])
                .map_err(&pg)?;
        }
        insert_adapt(&mut tx, id, adapt).map_err(&pg)?;
        if let Some(json) = snapshot {
            tx.execute(
                "INSERT INTO snapshots (session, n, state) VALUES ($1, $2, $3) \
                 ON CONFLICT (session) DO UPDATE SET n = excluded.n, state = excluded.state",
                &[&id, &((rec.n + 1) as i64), &json],
            )
            .map_err(&pg)?;
        }
        tx.commit().map_err(&pg)?;
        Ok(())
    }
}
