//! Moving a lab's SQLite file into PostgreSQL ([`copy_to_postgres`]): every
//! session, its steps, its queries and its snapshot, in one transaction.
//!
//! Each session's log is replayed on the way (as a resume would), and the
//! values the replay reports are what is written: the copy resumes to the
//! same calibrator bit for bit, even where a file of an old schema kept a
//! zero without its sign. A log that does not replay is not copied
//! ([`Error::CorruptLog`]); neither is anything else then.

use std::path::{Path, PathBuf};

use serde::Serialize;
use teleop_session::ValidSessionSettings;

use crate::error::{Error, Result};
use crate::log::{EncodedStep, LoggedStep, real, replay_log_with, start_calibrator};
use crate::query::IntentSource;
use crate::schema::{Found, SCHEMA_VERSION, inspect};
use crate::sqlite::{LOGGED_COLUMNS, Sqlite, logged_step};
use crate::store::Store;

/// What a copy moved.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct CopyReport {
    /// Sessions copied.
    pub sessions: u64,
    /// Steps copied.
    pub steps: u64,
    /// Answered queries copied.
    pub queries: u64,
    /// Snapshots copied.
    pub snapshots: u64,
    /// Adapted versions of the controller copied, and refused rounds.
    pub adapted_versions: u64,
    /// Label saves copied (from the labels folder, when given).
    pub labels: u64,
}

/// A step row's columns the replay does not read.
struct Rest {
    state: Vec<u8>,
    input: Vec<u8>,
    flagged: bool,
    source: Option<String>,
}

/// Copies every session of the SQLite file `from` (of the current schema:
/// open it once with `cteleop serve` to migrate an older one), and every
/// label save of the server's labels folder `labels` when given, into `to`,
/// in one transaction: a session the target already holds (the same user and
/// controller) or a label save of the same name refuses the whole copy
/// ([`Error::CopyConflict`]), and nothing is written. The file and the folder
/// are only read; `to` must be a PostgreSQL store.
pub fn copy_to_postgres(from: &Path, labels: Option<&Path>, to: &mut Store) -> Result<CopyReport> {
    let shown = to.target();
    let Some(to) = to.postgres() else {
        return Err(Error::InvalidDbUrl {
            url: shown,
            reason: "a copy goes into a postgres:// database".into(),
        });
    };
    if !from.is_file() {
        return Err(Error::Io {
            path: from.to_path_buf(),
            source: std::io::Error::from(std::io::ErrorKind::NotFound),
        });
    }
    let source = Sqlite::open_reader(from)?;
    let conn = source.connection();
    match inspect(conn, from)? {
        Found::Version(SCHEMA_VERSION) => {}
        Found::Empty => {
            return Err(Error::ForeignDatabase {
                path: from.to_path_buf(),
                reason: "it holds no sessions table".into(),
            });
        }
        Found::Version(found) => {
            return Err(Error::SchemaVersion {
                path: from.to_path_buf(),
                found,
                expected: SCHEMA_VERSION,
            });
        }
    }
    // One read transaction: the file as of one commit, should a server write it.
    let read = conn.unchecked_transaction()?;
    let sessions: Vec<(i64, String, String, i64, i64, String, i64)> = read
        .prepare(
            "SELECT id, user, model, model_hash, action_dim, settings, created_ms FROM sessions ORDER BY id",
        )?
        .query_map([], |r| {
            Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?, r.get(4)?, r.get(5)?, r.get(6)?))
        })?
        .collect::<rusqlite::Result<_>>()?;
    let target = to.target().to_owned();
    let label_target = target.clone();
    let pg = move |source| Error::Postgres {
        target: target.clone(),
        source,
    };
    let mut tx = to.client()?.transaction().map_err(&pg)?;
    let mut report = CopyReport {
        sessions: 0,
        steps: 0,
        queries: 0,
        snapshots: 0,
        adapted_versions: 0,
        labels: 0,
    };
    for (old_id, user, model, hash, action_dim, settings_json, created_ms) in sessions {
        let new_id: i64 = tx
            .query_opt(
                "INSERT INTO sessions (\"user\", model, model_hash, action_dim, settings, created_ms) \
                 VALUES ($1, $2, $3, $4, $5, $6) ON CONFLICT (\"user\", model) DO NOTHING RETURNING id",
                &[&user, &model, &hash, &action_dim, &settings_json, &created_ms],
            )
            .map_err(&pg)?
            .map(|r| r.get(0))
            .ok_or_else(|| Error::CopyConflict {
                user: user.clone(),
                model: PathBuf::from(&model),
            })?;
        let settings: ValidSessionSettings = serde_json::from_str(&settings_json)?;
        let dim = action_dim as usize;
        let (n, mut calibrator) = start_calibrator(old_id, &settings, dim, None)?;
        let mut rest = Vec::new();
        let steps: Vec<Result<LoggedStep>> = read
            .prepare(&format!(
                "SELECT {LOGGED_COLUMNS}, state, input, flagged, source \
                 FROM steps WHERE session = ?1 ORDER BY n"
            ))?
            .query_map([old_id], |r| {
                rest.push(Rest {
                    state: r.get(11)?,
                    input: r.get(12)?,
                    flagged: r.get(13)?,
                    source: r.get(14)?,
                });
                logged_step(r)
            })?
            .map(|r| r.map_err(Error::from))
            .collect();
        let mut k = 0;
        let insert = tx.prepare(crate::postgres::INSERT_STEP).map_err(&pg)?;
        let copied = replay_log_with(
            old_id,
            dim,
            n,
            &mut calibrator,
            steps,
            |logged, replayed| {
                let r = &rest[k];
                k += 1;
                let source = match r.source.as_deref() {
                    None => None,
                    Some(name) => Some(IntentSource::from_name(name).ok_or(Error::CorruptLog {
                        id: old_id,
                        step: logged.n,
                        reason: "a step's source is not decided, person or query",
                    })?),
                };
                let step = EncodedStep {
                    n: logged.n as i64,
                    state: r.state.clone(),
                    input: r.input.clone(),
                    lower: logged.lower.clone(),
                    mean: logged.mean.clone(),
                    upper: logged.upper.clone(),
                    truth: logged.truth.clone(),
                    err: replayed.step.map(|s| s.err),
                    alpha: replayed.step.and_then(|s| real(s.alpha)),
                    lambda: replayed.step.and_then(|s| real(s.lambda)),
                    uncertainty: real(replayed.uncertainty),
                    flagged: r.flagged,
                    source: source.map(IntentSource::name),
                    label_prob: logged.label_prob_value(),
                    asked: logged.asked,
                };
                crate::postgres::insert_step(&mut tx, new_id, &insert, &step).map_err(&pg)?;
                Ok(())
            },
        )?;
        report.steps += copied;
        let queries: Vec<(i64, String, f64)> = read
            .prepare("SELECT n, answer, seconds FROM queries WHERE session = ?1 ORDER BY n")?
            .query_map([old_id], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))?
            .collect::<rusqlite::Result<_>>()?;
        for (n, answer, seconds) in queries {
            tx.execute(
                crate::postgres::INSERT_QUERY,
                &[&new_id, &n, &answer, &seconds],
            )
            .map_err(&pg)?;
            report.queries += 1;
        }
        let snapshot: Option<(i64, String)> =
            rusqlite::OptionalExtension::optional(read.query_row(
                "SELECT n, state FROM snapshots WHERE session = ?1",
                [old_id],
                |r| Ok((r.get(0)?, r.get(1)?)),
            ))?;
        if let Some((n, state)) = snapshot {
            tx.execute(
                "INSERT INTO snapshots (session, n, state) VALUES ($1, $2, $3)",
                &[&new_id, &n, &state],
            )
            .map_err(&pg)?;
            report.snapshots += 1;
        }
        // The adaptation, as it is: its steps were copied above.
        let adapt = crate::sqlite::read_adaptation(&read, old_id, 0)?;
        report.adapted_versions += adapt.versions.len() as u64;
        crate::postgres::insert_adapt(
            &mut tx,
            new_id,
            &crate::adapted::AdaptWrite {
                versions: adapt.versions,
                refused: adapt.refused,
            },
        )
        .map_err(&pg)?;
        report.sessions += 1;
    }
    if let Some(dir) = labels {
        for save in crate::labels::read_folder(dir)? {
            let named = crate::postgres::labels::insert_save(
                &mut tx,
                &label_target,
                &save.as_save(),
                Some(&save.name),
            )?;
            if named.is_none() {
                return Err(Error::LabelsConflict { name: save.name });
            }
            report.labels += 1;
        }
    }
    tx.commit().map_err(&pg)?;
    Ok(report)
}
