//! The store's tables, their versions, and how an old file is brought up to
//! date.
//!
//! Version 6 (this build writes it):
//!
//! - `sessions(id, user, model, model_hash, action_dim, settings, created_ms)`,
//!   unique on `(user, model)`: one session per user and controller.
//! - `steps(session, n, state, input, lower, mean, upper, truth, err, alpha,
//!   lambda, uncertainty, flagged, source, label_prob, asked)`: one row per
//!   acknowledged step; `source` is where the intended action came from
//!   ([`crate::query::IntentSource`], `NULL` when the client did not say).
//!   A step that ended with no label has `truth`, `err`, `alpha` and
//!   `lambda` `NULL`; `label_prob` is the `p_t` with which the query policy
//!   was going to ask, `asked` whether it did (`teleop_session::QueryPolicy`).
//!   Vectors are little-endian `f64` blobs; `alpha`, `lambda` and
//!   `uncertainty` are declared without a type, so that SQLite keeps each
//!   REAL exactly as it was given (see [`SCHEMA`]).
//! - `queries(session, n, answer, seconds)`: the ask-for-help query answered
//!   at step `n` ([`crate::query`]; `seconds` without a type too).
//! - `snapshots(session, n, state)`: the calibrator's serde state (JSON)
//!   after `n` steps, rewritten as [`crate::snapshot`] spaces them.
//! - `adapted_versions(session, version, answers, started_at, took_over_at,
//!   loss_before, loss_after, user_rows, replay_rows, weights)`: each version
//!   of the controller an adapting session fine-tuned on its answers
//!   (`teleop_session::AdaptedVersion`), written in the transaction of step
//!   `took_over_at`, the first it decided; `weights` is the controller as a
//!   safetensors file's bytes, the losses without a type (as the steps' reals).
//! - `refused_rounds(session, round, answers, at, reason)`: the adaptation
//!   rounds refused (`teleop_session::RefusedRound`), written with step `at`.
//!   A round's number fixes its seed, so a resumed session needs both tables
//!   to number its next round as the uninterrupted one did.
//!
//! Version 5 had no adaptation tables; version 4 needed a label at every step (no `label_prob`, `asked`; `truth`
//! and `err` `NOT NULL`), version 3 declared the reals `REAL`, version 2 had
//! no `steps.source` and no `queries`; each is migrated on open, in one
//! transaction. A file is
//! inspected before anything is written to it: another program's database,
//! or one of a newer version, is refused unchanged ([`inspect`]).

use std::path::Path;

use rusqlite::Connection;

use crate::error::{Error, Result};

/// The schema this build writes.
pub(crate) const SCHEMA_VERSION: i64 = 6;

/// The PostgreSQL schema's version (`crate::postgres`, behind the feature
/// `postgres`; [`crate::migrate`] reports it either way): 1 the sessions'
/// tables and leases, 2 wanted leases, 3 label mode's saves, 4 steps with
/// no label (`label_prob`, `asked`), 5 the adaptation tables.
pub(crate) const PG_VERSION: i64 = 5;

/// The oldest schema this build migrates.
const OLDEST: i64 = 2;

/// Version 5's `steps` table under the name `$name` (the schema's, and
/// the migrations' new table): one definition for all.
macro_rules! steps_table {
    ($name:literal) => {
        concat!(
            "CREATE TABLE ",
            $name,
            " (
    session INTEGER NOT NULL REFERENCES sessions(id),
    n INTEGER NOT NULL,
    state BLOB NOT NULL,
    input BLOB NOT NULL,
    lower BLOB NOT NULL,
    mean BLOB NOT NULL,
    upper BLOB NOT NULL,
    truth BLOB,
    err INTEGER,
    alpha,
    lambda,
    uncertainty,
    flagged INTEGER NOT NULL,
    source TEXT,
    label_prob NOT NULL,
    asked INTEGER NOT NULL,
    PRIMARY KEY (session, n)
) WITHOUT ROWID;
"
        )
    };
}

/// Version 4's `queries` table under the name `$name`.
macro_rules! queries_table {
    ($name:literal) => {
        concat!(
            "CREATE TABLE ",
            $name,
            " (
    session INTEGER NOT NULL REFERENCES sessions(id),
    n INTEGER NOT NULL,
    answer TEXT NOT NULL,
    seconds NOT NULL,
    PRIMARY KEY (session, n)
) WITHOUT ROWID;
"
        )
    };
}

/// The adaptation tables (version 6), created by the schema and by the
/// migration from 5 alike.
const ADAPT_TABLES: &str = "CREATE TABLE adapted_versions (
    session INTEGER NOT NULL REFERENCES sessions(id),
    version INTEGER NOT NULL,
    answers INTEGER NOT NULL,
    started_at INTEGER NOT NULL,
    took_over_at INTEGER NOT NULL,
    loss_before NOT NULL,
    loss_after NOT NULL,
    user_rows INTEGER NOT NULL,
    replay_rows INTEGER NOT NULL,
    weights BLOB NOT NULL,
    PRIMARY KEY (session, version)
) WITHOUT ROWID;
CREATE TABLE refused_rounds (
    session INTEGER NOT NULL REFERENCES sessions(id),
    round INTEGER NOT NULL,
    answers INTEGER NOT NULL,
    at INTEGER NOT NULL,
    reason TEXT NOT NULL,
    PRIMARY KEY (session, round)
) WITHOUT ROWID;
";

/// Version 6's tables. `alpha`, `lambda`, `uncertainty` and `seconds` have no
/// declared type, hence BLOB affinity: SQLite stores a REAL as given. A
/// column with REAL affinity stores a REAL that has no fractional part as an
/// integer on disk and loses the sign of a zero: a `-0.0` lambda came back
/// `+0.0` and the bit-for-bit resume check refused the session for ever
/// (issue 27).
const SCHEMA: &str = concat!(
    "
CREATE TABLE sessions (
    id INTEGER PRIMARY KEY,
    user TEXT NOT NULL,
    model TEXT NOT NULL,
    model_hash INTEGER NOT NULL,
    action_dim INTEGER NOT NULL,
    settings TEXT NOT NULL,
    created_ms INTEGER NOT NULL,
    UNIQUE (user, model)
);
",
    steps_table!("steps"),
    "",
    queries_table!("queries"),
    "CREATE TABLE snapshots (
    session INTEGER PRIMARY KEY REFERENCES sessions(id),
    n INTEGER NOT NULL,
    state TEXT NOT NULL
);
"
);

/// Version 2 to 3: where each intended action came from (`NULL`, not stated,
/// for the old steps), and the query log.
const MIGRATE_2_TO_3: &str = "
ALTER TABLE steps ADD COLUMN source TEXT;
CREATE TABLE queries (
    session INTEGER NOT NULL REFERENCES sessions(id),
    n INTEGER NOT NULL,
    answer TEXT NOT NULL,
    seconds REAL NOT NULL,
    PRIMARY KEY (session, n)
) WITHOUT ROWID;
";

/// Version 3 to 5: the reals' columns lose their REAL type (version 4's
/// change), and the steps gain `label_prob` and `asked` (every old step was
/// asked with `p_t = 1`). SQLite cannot change a column's type, so both
/// tables are rebuilt. A zero the old file holds may have been a `-0.0`
/// whose sign SQLite dropped: it is written as the INTEGER 0, which the
/// resume check takes for either zero (every other value, read back as the
/// REAL it was, is compared bit for bit).
const MIGRATE_3_TO_5: &str = concat!(
    "
",
    steps_table!("steps_v5"),
    "INSERT INTO steps_v5 SELECT session, n, state, input, lower, mean, upper, truth, err,
    CASE WHEN alpha = 0 THEN 0 ELSE alpha END,
    CASE WHEN lambda = 0 THEN 0 ELSE lambda END,
    CASE WHEN uncertainty = 0 THEN 0 ELSE uncertainty END,
    flagged, source, 1.0, 1 FROM steps;
DROP TABLE steps;
ALTER TABLE steps_v5 RENAME TO steps;
",
    queries_table!("queries_v4"),
    "INSERT INTO queries_v4 SELECT session, n, answer,
    CASE WHEN seconds = 0 THEN 0 ELSE seconds END FROM queries;
DROP TABLE queries;
ALTER TABLE queries_v4 RENAME TO queries;
"
);

/// Version 4 to 5: a step may end with no label (`truth` and `err` lose
/// `NOT NULL`, which needs a rebuild), and each records its `p_t` and
/// whether it was asked; every old step was asked with `p_t = 1`.
const MIGRATE_4_TO_5: &str = concat!(
    "
",
    steps_table!("steps_v5"),
    "INSERT INTO steps_v5 SELECT session, n, state, input, lower, mean, upper, truth, err,
    alpha, lambda, uncertainty, flagged, source, 1.0, 1 FROM steps;
DROP TABLE steps;
ALTER TABLE steps_v5 RENAME TO steps;
"
);

/// Version 5 to 6: the adaptation tables.
const MIGRATE_5_TO_6: &str = ADAPT_TABLES;

const SESSIONS: (&str, &[&str]) = (
    "sessions",
    &[
        "id",
        "user",
        "model",
        "model_hash",
        "action_dim",
        "settings",
        "created_ms",
    ],
);
/// The steps' columns in order; version 2 had every one but the last three,
/// versions 3 and 4 every one but the last two.
const STEP_COLUMNS: &[&str] = &[
    "session",
    "n",
    "state",
    "input",
    "lower",
    "mean",
    "upper",
    "truth",
    "err",
    "alpha",
    "lambda",
    "uncertainty",
    "flagged",
    "source",
    "label_prob",
    "asked",
];
const STEPS_2: (&str, &[&str]) = ("steps", STEP_COLUMNS.split_at(STEP_COLUMNS.len() - 3).0);
const STEPS_3: (&str, &[&str]) = ("steps", STEP_COLUMNS.split_at(STEP_COLUMNS.len() - 2).0);
const STEPS_5: (&str, &[&str]) = ("steps", STEP_COLUMNS);
const QUERIES: (&str, &[&str]) = ("queries", &["session", "n", "answer", "seconds"]);
const SNAPSHOTS: (&str, &[&str]) = ("snapshots", &["session", "n", "state"]);
const ADAPTED_VERSIONS: (&str, &[&str]) = (
    "adapted_versions",
    &[
        "session",
        "version",
        "answers",
        "started_at",
        "took_over_at",
        "loss_before",
        "loss_after",
        "user_rows",
        "replay_rows",
        "weights",
    ],
);
const REFUSED_ROUNDS: (&str, &[&str]) = (
    "refused_rounds",
    &["session", "round", "answers", "at", "reason"],
);

/// The tables of `version` (sorted by name) with their columns in order.
fn tables_of(version: i64) -> &'static [(&'static str, &'static [&'static str])] {
    match version {
        2 => &[SESSIONS, SNAPSHOTS, STEPS_2],
        3 | 4 => &[QUERIES, SESSIONS, SNAPSHOTS, STEPS_3],
        5 => &[QUERIES, SESSIONS, SNAPSHOTS, STEPS_5],
        _ => &[
            ADAPTED_VERSIONS,
            QUERIES,
            REFUSED_ROUNDS,
            SESSIONS,
            SNAPSHOTS,
            STEPS_5,
        ],
    }
}

/// What [`inspect`] found: a file to create the tables in, or one of ours at
/// a version this build reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Found {
    /// No tables at all (a new or empty file).
    Empty,
    /// This store's tables at this version (2 to [`SCHEMA_VERSION`]).
    Version(i64),
}

/// Reads what the file at `path` holds, without writing to it: its
/// `user_version` and its tables with their columns. Refuses a newer or
/// unknown version ([`Error::SchemaVersion`]) and tables that are not this
/// store's ([`Error::ForeignDatabase`]); an unreadable file fails with the
/// database's error.
pub(crate) fn inspect(conn: &Connection, path: &Path) -> Result<Found> {
    let version: i64 = conn.query_row("PRAGMA user_version", [], |r| r.get(0))?;
    let names: Vec<String> = conn
        .prepare(
            "SELECT name FROM sqlite_schema WHERE type = 'table' AND name NOT LIKE 'sqlite\\_%' ESCAPE '\\' ORDER BY name",
        )?
        .query_map([], |r| r.get(0))?
        .collect::<rusqlite::Result<_>>()?;
    let foreign = |reason: String| Error::ForeignDatabase {
        path: path.to_path_buf(),
        reason,
    };
    if names.is_empty() && version == 0 {
        return Ok(Found::Empty);
    }
    if !(OLDEST..=SCHEMA_VERSION).contains(&version) {
        if version == 0 {
            return Err(foreign(format!(
                "it has tables ({}) and no cteleop schema version",
                names.join(", ")
            )));
        }
        return Err(Error::SchemaVersion {
            path: path.to_path_buf(),
            found: version,
            expected: SCHEMA_VERSION,
        });
    }
    let expected = tables_of(version);
    let wanted: Vec<&str> = expected.iter().map(|t| t.0).collect();
    if names != wanted {
        return Err(foreign(format!(
            "its tables are ({}), version {version} has ({})",
            names.join(", "),
            wanted.join(", ")
        )));
    }
    for (table, columns) in expected {
        let got: Vec<String> = conn
            .prepare("SELECT name FROM pragma_table_info(?1) ORDER BY cid")?
            .query_map([table], |r| r.get(0))?
            .collect::<rusqlite::Result<_>>()?;
        if got != *columns {
            return Err(foreign(format!(
                "table {table} has columns ({}), version {version} has ({})",
                got.join(", "),
                columns.join(", ")
            )));
        }
    }
    Ok(Found::Version(version))
}

/// Creates the tables in an empty file, or migrates this store's tables from
/// `found` to [`SCHEMA_VERSION`]: one transaction, so that a file is either
/// as it was or fully up to date.
pub(crate) fn bring_up_to_date(conn: &mut Connection, found: Found) -> Result<()> {
    let steps: &[&str] = match found {
        Found::Empty => &[SCHEMA, ADAPT_TABLES],
        Found::Version(2) => &[MIGRATE_2_TO_3, MIGRATE_3_TO_5, MIGRATE_5_TO_6],
        Found::Version(3) => &[MIGRATE_3_TO_5, MIGRATE_5_TO_6],
        Found::Version(4) => &[MIGRATE_4_TO_5, MIGRATE_5_TO_6],
        Found::Version(5) => &[MIGRATE_5_TO_6],
        Found::Version(_) => return Ok(()),
    };
    let tx = conn.transaction()?;
    for sql in steps {
        tx.execute_batch(sql)?;
    }
    tx.pragma_update(None, "user_version", SCHEMA_VERSION)?;
    tx.commit()?;
    Ok(())
}

/// Turns a version 6 file back into what version 5 wrote (no adaptation
/// tables), for the tests of the migration.
#[cfg(test)]
pub(crate) fn downgrade_to_5(conn: &Connection) {
    conn.execute_batch(
        "BEGIN;
        DROP TABLE adapted_versions;
        DROP TABLE refused_rounds;
        PRAGMA user_version = 5;
        COMMIT;",
    )
    .unwrap_or_else(|e| panic!("{e}"));
}

/// Turns a version 6 file whose every step was labelled back into what
/// version 4 wrote, for the tests of the migration.
#[cfg(test)]
pub(crate) fn downgrade_to_4(conn: &Connection) {
    downgrade_to_5(conn);
    conn.execute_batch(
        "BEGIN;
        ALTER TABLE steps DROP COLUMN label_prob;
        ALTER TABLE steps DROP COLUMN asked;
        PRAGMA user_version = 4;
        COMMIT;",
    )
    .unwrap_or_else(|e| panic!("{e}"));
}

/// Turns a version 6 file back into what version 3 wrote (its reals in
/// `REAL` columns, losing the sign of their zeros as version 3 did), for the
/// tests of the migration.
#[cfg(test)]
pub(crate) fn downgrade_to_3(conn: &Connection) {
    downgrade_to_5(conn);
    conn.execute_batch(
        "BEGIN;
        ALTER TABLE steps RENAME TO steps_4;
        ALTER TABLE queries RENAME TO queries_4;
        CREATE TABLE steps (
            session INTEGER NOT NULL REFERENCES sessions(id),
            n INTEGER NOT NULL,
            state BLOB NOT NULL,
            input BLOB NOT NULL,
            lower BLOB NOT NULL,
            mean BLOB NOT NULL,
            upper BLOB NOT NULL,
            truth BLOB NOT NULL,
            err INTEGER NOT NULL,
            alpha REAL,
            lambda REAL,
            uncertainty REAL,
            flagged INTEGER NOT NULL,
            source TEXT,
            PRIMARY KEY (session, n)
        ) WITHOUT ROWID;
        CREATE TABLE queries (
            session INTEGER NOT NULL REFERENCES sessions(id),
            n INTEGER NOT NULL,
            answer TEXT NOT NULL,
            seconds REAL NOT NULL,
            PRIMARY KEY (session, n)
        ) WITHOUT ROWID;
        INSERT INTO steps SELECT session, n, state, input, lower, mean, upper, truth, err,
            alpha, lambda, uncertainty, flagged, source FROM steps_4;
        INSERT INTO queries SELECT * FROM queries_4;
        DROP TABLE steps_4;
        DROP TABLE queries_4;
        PRAGMA user_version = 3;
        COMMIT;",
    )
    .unwrap_or_else(|e| panic!("{e}"));
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bits(conn: &Connection, table: &str, column: &str) -> (String, u64) {
        conn.query_row(
            &format!("SELECT typeof({column}), {column} FROM {table}"),
            [],
            |r| Ok((r.get(0)?, r.get::<_, f64>(1)?.to_bits())),
        )
        .unwrap()
    }

    #[test]
    fn a_real_column_loses_the_sign_of_zero_and_an_untyped_one_keeps_every_bit() {
        let conn = Connection::open_in_memory().unwrap();
        conn.execute_batch("CREATE TABLE typed (x REAL); CREATE TABLE untyped (x);")
            .unwrap();
        for v in [
            -0.0,
            0.0,
            3.0,
            -7.0,
            f64::MIN_POSITIVE / 4.0,
            f64::MAX,
            1e-300,
        ] {
            for t in ["typed", "untyped"] {
                conn.execute(&format!("DELETE FROM {t}"), []).unwrap();
                conn.execute(&format!("INSERT INTO {t} VALUES (?1)"), [v])
                    .unwrap();
            }
            let (class, got) = bits(&conn, "untyped", "x");
            assert_eq!((class.as_str(), got), ("real", v.to_bits()), "{v:e}");
            let (_, typed) = bits(&conn, "typed", "x");
            if v.to_bits() == (-0.0f64).to_bits() {
                assert_eq!(typed, 0.0f64.to_bits(), "the bug this schema avoids");
            }
        }
    }

    #[test]
    fn inspecting_an_empty_or_current_file_writes_nothing_and_finds_its_version() {
        let mut conn = Connection::open_in_memory().unwrap();
        let path = Path::new(":memory:");
        assert_eq!(inspect(&conn, path).unwrap(), Found::Empty);
        bring_up_to_date(&mut conn, Found::Empty).unwrap();
        assert_eq!(
            inspect(&conn, path).unwrap(),
            Found::Version(SCHEMA_VERSION)
        );
        // A column renamed: not ours.
        conn.execute_batch("ALTER TABLE snapshots RENAME COLUMN state TO blob")
            .unwrap();
        assert!(matches!(
            inspect(&conn, path),
            Err(Error::ForeignDatabase { .. })
        ));
    }

    #[test]
    fn a_version_5_file_gains_the_adaptation_tables() {
        let mut conn = Connection::open_in_memory().unwrap();
        let path = Path::new("old");
        bring_up_to_date(&mut conn, Found::Empty).unwrap();
        downgrade_to_5(&conn);
        assert_eq!(inspect(&conn, path).unwrap(), Found::Version(5));
        bring_up_to_date(&mut conn, Found::Version(5)).unwrap();
        assert_eq!(inspect(&conn, path).unwrap(), Found::Version(6));
        // A version 5 file that has one of the new tables is not ours.
        downgrade_to_5(&conn);
        conn.execute_batch("CREATE TABLE refused_rounds (x)")
            .unwrap();
        assert!(matches!(
            inspect(&conn, path),
            Err(Error::ForeignDatabase { .. })
        ));
    }

    #[test]
    fn a_version_3_file_is_migrated_keeping_its_reals_and_marking_its_zeros() {
        let mut conn = Connection::open_in_memory().unwrap();
        bring_up_to_date(&mut conn, Found::Empty).unwrap();
        downgrade_to_3(&conn);
        conn.execute_batch(
            "INSERT INTO sessions VALUES (1, 'ann', 'm', 0, 1, '{}', 0);
             INSERT INTO queries VALUES (1, 0, 'goal', 0.0), (1, 1, 'goal', 2.5);",
        )
        .unwrap();
        let step = "INSERT INTO steps VALUES (1, ?1, x'', x'', x'', x'', x'', x'', 0, ?2, ?3, NULL, 0, NULL)";
        let step5 = "INSERT INTO steps VALUES (1, ?1, x'', x'', x'', x'', x'', x'', 0, ?2, ?3, NULL, 0, NULL, 1.0, 1)";
        conn.execute(step, rusqlite::params![0, -0.0, 0.1]).unwrap();
        conn.execute(step, rusqlite::params![1, 3.0, 1e-310])
            .unwrap();
        assert_eq!(inspect(&conn, Path::new("old")).unwrap(), Found::Version(3));
        bring_up_to_date(&mut conn, Found::Version(3)).unwrap();
        type Row = (String, Option<f64>, String, Option<f64>, Option<f64>);
        let rows: Vec<Row> = conn
            .prepare("SELECT typeof(alpha), alpha, typeof(lambda), lambda, uncertainty FROM steps ORDER BY n")
            .unwrap()
            .query_map([], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?, r.get(4)?)))
            .unwrap()
            .collect::<rusqlite::Result<_>>()
            .unwrap();
        assert_eq!(rows[0].0, "integer", "a zero whose sign may be lost");
        assert_eq!(rows[0].3.map(f64::to_bits), Some(0.1f64.to_bits()));
        assert_eq!((rows[1].0.as_str(), rows[1].1), ("real", Some(3.0)));
        assert_eq!(rows[1].3.map(f64::to_bits), Some(1e-310f64.to_bits()));
        assert_eq!(rows[0].4, None);
        let seconds: Vec<String> = conn
            .prepare("SELECT typeof(seconds) FROM queries ORDER BY n")
            .unwrap()
            .query_map([], |r| r.get(0))
            .unwrap()
            .collect::<rusqlite::Result<_>>()
            .unwrap();
        assert_eq!(seconds, ["integer", "real"]);
        assert_eq!(
            inspect(&conn, Path::new("old")).unwrap(),
            Found::Version(SCHEMA_VERSION)
        );
        // The new columns keep a -0.0 now.
        conn.execute(step5, rusqlite::params![2, -0.0, -0.0])
            .unwrap();
        let (class, b) = bits(&conn, "(SELECT alpha FROM steps WHERE n = 2)", "alpha");
        assert_eq!((class.as_str(), b), ("real", (-0.0f64).to_bits()));
    }
}
