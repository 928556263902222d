//! The PostgreSQL schema: its tables, its versions and the migrations
//! between them, and the rows every writer inserts.
//!
//! Version 5 (this build writes it) holds what SQLite's version 6 does
//! (`crate::schema`): a step with no label has `truth` and `err` NULL, each
//! step its `label_prob` and `asked`, and an adapting session its versions
//! (`adapted_versions`, the weights as a safetensors file's bytes) and its
//! refused rounds (`refused_rounds`), each written with its step.

/// The tables of the schema (the first is its marker); versions 1 to 4 had
/// all but the last [`ADAPT_TABLE_COUNT`].
pub(super) const TABLES: [&str; 7] = [
    "cteleop_schema",
    "sessions",
    "steps",
    "queries",
    "snapshots",
    "adapted_versions",
    "refused_rounds",
];

/// The adaptation tables at the end of [`TABLES`] (version 5).
pub(super) const ADAPT_TABLE_COUNT: usize = 2;

/// Any number that names the schema's creation lock (pg_advisory_xact_lock).
pub(super) const SCHEMA_LOCK: i64 = 0x6374_656c_656f_7001;

pub(super) const CREATE: &str = "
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
    truth BYTEA,
    err BOOLEAN,
    alpha DOUBLE PRECISION,
    lambda DOUBLE PRECISION,
    uncertainty DOUBLE PRECISION,
    flagged BOOLEAN NOT NULL,
    source TEXT,
    label_prob DOUBLE PRECISION NOT NULL,
    asked BOOLEAN NOT NULL,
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
    expires_at TIMESTAMPTZ NOT NULL,
    wanted_at TIMESTAMPTZ
);
";

/// The adaptation tables (version 5), created with the schema and by the
/// migration from 4 alike.
pub(super) const ADAPT_TABLES: &str = "
CREATE TABLE adapted_versions (
    session BIGINT NOT NULL REFERENCES sessions(id),
    version BIGINT NOT NULL,
    answers BIGINT NOT NULL,
    started_at BIGINT NOT NULL,
    took_over_at BIGINT NOT NULL,
    loss_before DOUBLE PRECISION NOT NULL,
    loss_after DOUBLE PRECISION NOT NULL,
    user_rows BIGINT NOT NULL,
    replay_rows BIGINT NOT NULL,
    weights BYTEA NOT NULL,
    PRIMARY KEY (session, version)
);
CREATE TABLE refused_rounds (
    session BIGINT NOT NULL REFERENCES sessions(id),
    round BIGINT NOT NULL,
    answers BIGINT NOT NULL,
    at BIGINT NOT NULL,
    reason TEXT NOT NULL,
    PRIMARY KEY (session, round)
);
";

/// Version 4 to 5: the adaptation tables.
pub(super) const MIGRATE_4_TO_5: &str = "UPDATE cteleop_schema SET version = 5;";

/// An adapted version's row.
pub(crate) const INSERT_VERSION: &str = "INSERT INTO adapted_versions (session, version, answers, started_at, \
     took_over_at, loss_before, loss_after, user_rows, replay_rows, weights) \
     VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10)";

/// A refused round's row.
pub(crate) const INSERT_REFUSED: &str =
    "INSERT INTO refused_rounds (session, round, answers, at, reason) VALUES ($1, $2, $3, $4, $5)";

/// Label mode's saves (version 3): what the labels folder holds on SQLite.
pub(super) const LABEL_TABLES: &str = "
CREATE TABLE labels (
    id BIGSERIAL PRIMARY KEY,
    name TEXT NOT NULL UNIQUE,
    person TEXT NOT NULL,
    created_ms BIGINT NOT NULL,
    queries BIGINT NOT NULL,
    seconds DOUBLE PRECISION NOT NULL,
    source TEXT NOT NULL,
    csv TEXT NOT NULL,
    cost TEXT NOT NULL
);
CREATE TABLE label_queries (
    label BIGINT NOT NULL REFERENCES labels(id),
    query BIGINT NOT NULL,
    person TEXT NOT NULL,
    grp TEXT NOT NULL,
    traj TEXT NOT NULL,
    t BIGINT NOT NULL,
    seconds DOUBLE PRECISION NOT NULL,
    PRIMARY KEY (label, query)
);
";

/// Version 1 to 2: a store refused a session marks it wanted, so that an
/// owner not using it gives it up at once.
pub(super) const MIGRATE_1_TO_2: &str = "ALTER TABLE leases ADD COLUMN wanted_at TIMESTAMPTZ;
UPDATE cteleop_schema SET version = 2;";

/// Version 2 to 3: label mode's labels and their costs in the database.
pub(super) const MIGRATE_2_TO_3: &str = "UPDATE cteleop_schema SET version = 3;";

/// Version 3 to 4: a step may end with no label (`truth` and `err` NULL),
/// and each records its `p_t` and whether it was asked; every old step was
/// asked with `p_t = 1`.
pub(super) const MIGRATE_3_TO_4: &str = "ALTER TABLE steps ALTER COLUMN truth DROP NOT NULL;
ALTER TABLE steps ALTER COLUMN err DROP NOT NULL;
ALTER TABLE steps ADD COLUMN label_prob DOUBLE PRECISION NOT NULL DEFAULT 1;
ALTER TABLE steps ALTER COLUMN label_prob DROP DEFAULT;
ALTER TABLE steps ADD COLUMN asked BOOLEAN NOT NULL DEFAULT TRUE;
ALTER TABLE steps ALTER COLUMN asked DROP DEFAULT;
UPDATE cteleop_schema SET version = 4;";

/// A step row: what `write_step` and the copy from SQLite insert.
pub(crate) const INSERT_STEP: &str = "INSERT INTO steps (session, n, state, input, lower, mean, upper, \
     truth, err, alpha, lambda, uncertainty, flagged, source, label_prob, asked) \
     VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14, $15, $16)";

/// An answered query's row.
pub(crate) const INSERT_QUERY: &str =
    "INSERT INTO queries (session, n, answer, seconds) VALUES ($1, $2, $3, $4)";
