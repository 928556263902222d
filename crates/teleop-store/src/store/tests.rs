//! The store's own tests: resuming bit for bit, the migrations, refused
//! files left as they were, one writer per file.

use super::*;
use crate::log::{blob, unblob};
use crate::query::{IntentSource, SourceCounts};
use rusqlite::Connection;

#[test]
fn blobs_round_trip_bit_for_bit() {
    let v = [0.1, -0.0, f64::MIN_POSITIVE, 1e308, -3.5];
    let back = unblob(&blob(&v), 5, 1, 0).unwrap();
    assert!(v.iter().zip(&back).all(|(a, b)| a.to_bits() == b.to_bits()));
    assert!(unblob(&[0u8; 7], 1, 1, 0).is_err());
}

fn model(dir: &Path) -> ModelHandle {
    let path = dir.join("net.safetensors");
    teleop_model::QuantileController::init(teleop_model::ControllerConfig::PAPER_7DOF, 7)
        .unwrap()
        .save(&path)
        .unwrap();
    ModelHandle::load(&path).unwrap()
}

#[test]
fn steps_log_their_source_and_queries_are_summarized() {
    use crate::query::QueryAnswer;
    let dir = tempfile::tempdir().unwrap();
    let model = model(dir.path());
    let mut store = Store::open(&dir.path().join("db.sqlite"), Durability::Normal).unwrap();
    let settings = teleop_session::SessionSettings::new().check().unwrap();
    let (id, mut session) = store.open_session("ann", &model, settings).unwrap();
    let answer = |a: &str, s| {
        Some(QueryAnswer {
            answer: a.into(),
            seconds: s,
        })
    };
    let origins = [
        StepOrigin::new(Some(IntentSource::Decided), None).unwrap(),
        StepOrigin::new(None, answer("goal:blue", 3.0)).unwrap(),
        StepOrigin::new(Some(IntentSource::Query), None).unwrap(),
        StepOrigin::default(),
        StepOrigin::new(Some(IntentSource::Query), answer("show-me", 5.0)).unwrap(),
    ];
    for o in &origins {
        session.decide(&[0.0; 7], &[0.01, 0.0]).unwrap();
        session.feedback(&[0.001; 7]).unwrap();
        store.commit_step_from(id, &session, o).unwrap();
    }
    let q = store.queries(id).unwrap();
    assert_eq!((q.steps, q.count), (5, 2));
    assert_eq!(q.rate, Some(0.4));
    assert_eq!(
        (q.seconds_per_query, q.median_seconds),
        (Some(4.0), Some(4.0))
    );
    assert_eq!(
        q.sources,
        SourceCounts {
            decided: 1,
            person: 0,
            query: 3,
            unstated: 1
        }
    );
    assert_eq!(q.queries[0].t, 1);
    assert_eq!(q.queries[1].answer, "show-me");
    // The log still resumes bit for bit.
    let resumed = store.resume(id, &model).unwrap();
    assert_eq!(resumed.calibrator().state(), session.calibrator().state());
    assert!(matches!(
        store.queries(id + 1),
        Err(Error::SessionNotFound { .. })
    ));
}

/// The bits of a calibrator's state: its JSON (`float_roundtrip` prints every
/// finite value uniquely, `-0.0` included, unlike `==` on the state).
fn state_bits(s: &Session) -> String {
    serde_json::to_string(&s.calibrator().state()).unwrap()
}

/// Opens `db` again and checks that session `id` resumes as `live`, bit for bit.
fn assert_reopens_as(db: &Path, id: i64, model: &ModelHandle, live: &Session) {
    let mut store = Store::open(db, Durability::Normal).unwrap();
    assert_eq!(
        state_bits(&store.resume(id, model).unwrap()),
        state_bits(live)
    );
}

fn client(action: usize) -> ModelHandle {
    ModelHandle::client(teleop_model::PredictorDims {
        state: 0,
        input: 0,
        action,
    })
    .unwrap()
}

/// Issue 27's repro: a client session whose intended action is `-0.0`
/// where the mean is `0.0` scores `-0.0`, so lambda is `-0.0`.
fn negative_zero_session(store: &mut Store, model: &ModelHandle) -> (i64, Session) {
    let settings = teleop_session::SessionSettings::new().check().unwrap();
    let (id, mut session) = store.open_session("z", model, settings).unwrap();
    for _ in 0..30 {
        session
            .decide_with(&[], &[], &[-1.0], &[0.0], &[1.0])
            .unwrap();
        session.feedback(&[-0.0]).unwrap();
        store.commit_step(id, &session).unwrap();
    }
    (id, session)
}

#[test]
fn a_negative_zero_lambda_resumes_bit_for_bit_after_a_reopen() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("db.sqlite");
    let model = client(1);
    let (id, live) = {
        let mut store = Store::open(&db, Durability::Normal).unwrap();
        negative_zero_session(&mut store, &model)
    };
    let mut store = Store::open(&db, Durability::Normal).unwrap();
    let resumed = store.resume(id, &model).unwrap();
    assert_eq!(resumed.steps(), 30);
    assert_eq!(state_bits(&resumed), state_bits(&live));
}

/// Rebuilds `db`'s tables as version 3 did (REAL columns), which turns every
/// logged `-0.0` into `+0.0`.
fn downgrade_file_to_3(db: &Path) {
    let conn = Connection::open(db).unwrap();
    crate::schema::downgrade_to_3(&conn);
}

#[test]
fn a_version_3_file_whose_zeros_lost_their_sign_opens_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("old.sqlite");
    let model = client(1);
    let (id, mut live) = {
        let mut store = Store::open(&db, Durability::Normal).unwrap();
        negative_zero_session(&mut store, &model)
    };
    downgrade_file_to_3(&db);
    let lambdas: i64 = Connection::open(&db)
        .unwrap()
        .query_row(
            "SELECT COUNT(*) FROM steps WHERE lambda = 0 AND typeof(lambda) = 'real'",
            [],
            |r| r.get(0),
        )
        .unwrap();
    assert!(lambdas > 0, "the old file holds zeros read back as +0.0");
    let mut store = Store::open(&db, Durability::Normal).unwrap();
    let mut resumed = store.resume(id, &model).unwrap();
    assert_eq!(state_bits(&resumed), state_bits(&live));
    // The session goes on, and its new steps keep their bits.
    for s in [&mut resumed, &mut live] {
        s.decide_with(&[], &[], &[-1.0], &[0.0], &[1.0]).unwrap();
        s.feedback(&[-0.0]).unwrap();
    }
    store.commit_step(id, &resumed).unwrap();
    drop(store);
    assert_reopens_as(&db, id, &model, &live);
}

/// Writes `steps` labelled steps of a fresh session of `ann` to `db`;
/// returns its state's bits.
fn labelled_session(db: &Path, model: &ModelHandle, steps: u32) -> String {
    let mut store = Store::open(db, Durability::Normal).unwrap();
    let settings = teleop_session::SessionSettings::new().check().unwrap();
    let (id, mut session) = store.open_session("ann", model, settings).unwrap();
    for k in 0..steps {
        session
            .decide(&[0.0; 7], &[0.01 * f64::from(k + 1), 0.0])
            .unwrap();
        session.feedback(&[0.001; 7]).unwrap();
        store.commit_step(id, &session).unwrap();
    }
    state_bits(&session)
}

#[test]
fn versions_2_and_3_are_migrated_and_keep_their_steps_and_others_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("old.sqlite");
    let model = model(dir.path());
    let live = labelled_session(&db, &model, 1);
    // Back to what version 2 wrote.
    downgrade_file_to_3(&db);
    Connection::open(&db)
        .unwrap()
        .execute_batch(
            "DROP TABLE queries; ALTER TABLE steps DROP COLUMN source; PRAGMA user_version = 2;",
        )
        .unwrap();
    let mut store = Store::open(&db, Durability::Normal).unwrap();
    let version: i64 = Connection::open(&db)
        .unwrap()
        .query_row("PRAGMA user_version", [], |r| r.get(0))
        .unwrap();
    assert_eq!(version, crate::schema::SCHEMA_VERSION);
    let q = store.queries(1).unwrap();
    assert_eq!((q.steps, q.count, q.sources.unstated), (1, 0, 1));
    assert_eq!(state_bits(&store.resume(1, &model).unwrap()), live);
    drop(store);
    // Any other version is refused.
    for v in [1, crate::schema::SCHEMA_VERSION + 1] {
        let conn = Connection::open(&db).unwrap();
        conn.execute_batch(&format!("PRAGMA user_version = {v};"))
            .unwrap();
        drop(conn);
        assert!(
            matches!(
                Store::open(&db, Durability::Normal),
                Err(Error::SchemaVersion { found, .. }) if found == v
            ),
            "{v}"
        );
    }
}

/// Every file in `dir` with its bytes.
fn folder(dir: &Path) -> Vec<(std::ffi::OsString, Vec<u8>)> {
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            (e.file_name(), std::fs::read(e.path()).unwrap())
        })
        .collect();
    v.sort();
    v
}

#[test]
fn a_foreign_or_newer_database_is_refused_and_left_exactly_as_it_was() {
    let dir = tempfile::tempdir().unwrap();
    let foreign = dir.path().join("foreign.db");
    let newer = dir.path().join("newer.db");
    {
        // Another program's file, in rollback-journal mode.
        let conn = Connection::open(&foreign).unwrap();
        conn.execute_batch(
            "CREATE TABLE people (name TEXT, born INTEGER); INSERT INTO people VALUES ('ada', 1815);",
        )
        .unwrap();
        // One of ours from a newer version (same tables; a version from the future).
        let mut conn = Connection::open(&newer).unwrap();
        crate::schema::bring_up_to_date(&mut conn, crate::schema::Found::Empty).unwrap();
        conn.execute_batch("PRAGMA user_version = 99;").unwrap();
    }
    let before = folder(dir.path());
    assert!(matches!(
        Store::open(&foreign, Durability::Normal),
        Err(Error::ForeignDatabase { .. })
    ));
    assert!(matches!(
        Store::open(&newer, Durability::Normal),
        Err(Error::SchemaVersion { found: 99, .. })
    ));
    // Same files (no -wal, -shm or lock file), same bytes.
    assert_eq!(folder(dir.path()), before);
    for db in [&foreign, &newer] {
        let mode: String = Connection::open(db)
            .unwrap()
            .query_row("PRAGMA journal_mode", [], |r| r.get(0))
            .unwrap();
        assert_eq!(mode, "delete", "{}", db.display());
    }
}

#[test]
fn a_second_writer_is_refused_through_a_symlink_or_a_hard_link() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("a.db");
    let model = client(1);
    let mut store = Store::open(&db, Durability::Normal).unwrap();
    let sym = dir.path().join("sym.db");
    std::os::unix::fs::symlink(&db, &sym).unwrap();
    let hard = dir.path().join("hard.db");
    std::fs::hard_link(&db, &hard).unwrap();
    for other in [&db, &sym, &hard] {
        assert!(
            matches!(
                Store::open(other, Durability::Normal),
                Err(Error::DatabaseInUse { .. })
            ),
            "{}",
            other.display()
        );
    }
    // The first writer carries on.
    let (id, live) = negative_zero_session(&mut store, &model);
    drop(store);
    assert_reopens_as(&hard, id, &model, &live);
}

#[test]
fn a_large_state_is_snapshotted_less_often_and_resumes_from_its_snapshot() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("db.sqlite");
    let model = client(1);
    let mut store = Store::open(&db, Durability::Normal)
        .unwrap()
        .with_snapshot_every(10);
    let settings = teleop_session::SessionSettings::new().check().unwrap();
    let (id, mut session) = store.open_session("big", &model, settings).unwrap();
    let mut taken = Vec::new();
    for k in 0..3000u64 {
        let m = (k as f64 * 0.37).sin();
        session
            .decide_with(&[], &[], &[m - 0.5], &[m], &[m + 0.5])
            .unwrap();
        session.feedback(&[m + (k as f64 * 0.11).cos()]).unwrap();
        store.commit_step(id, &session).unwrap();
        let n = engine!(store, e => e.last_snapshot(id))
            .unwrap()
            .map_or(0, |(n, _)| n);
        if taken.last() != Some(&n) && n > 0 {
            taken.push(n);
        }
    }
    // Every 10 steps while the state is small (acqr keeps every score), then
    // spaced by its size.
    assert_eq!(&taken[..3], &[10, 20, 30]);
    let gaps: Vec<u64> = taken.windows(2).map(|w| w[1] - w[0]).collect();
    assert!(gaps.last().unwrap() > &10, "{taken:?}");
    assert_eq!(
        state_bits(&store.resume(id, &model).unwrap()),
        state_bits(&session)
    );
}

/// Steps `session` `n` times, labelling the asked steps and committing each.
fn drive_asking(store: &mut Store, id: i64, session: &mut Session, from: u64, n: u64) -> Vec<bool> {
    (from..from + n)
        .map(|k| {
            let x = k as f64 * 0.003;
            let d = session.decide(&[x; 7], &[0.01, -x]).unwrap();
            let ask = d.ask;
            if ask {
                session.feedback(&[0.001 * x; 7]).unwrap();
            } else {
                session.skip().unwrap();
            }
            store.commit_step(id, session).unwrap();
            ask
        })
        .collect()
}

#[test]
fn a_session_with_unlabelled_steps_resumes_bit_for_bit_and_asks_the_same_questions() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("db.sqlite");
    let model = model(dir.path());
    let settings = teleop_session::SessionSettings::new()
        .method(conformal::MethodKind::Pid.spec())
        .beta(0.5)
        .query("budget:25,100".parse().unwrap())
        .label_seed(4)
        .check()
        .unwrap();
    // The same session run through without a restart.
    let whole = {
        let mut store = Store::open(&dir.path().join("whole.sqlite"), Durability::Normal).unwrap();
        let (id, mut s) = store.open_session("ann", &model, settings.clone()).unwrap();
        let asks = drive_asking(&mut store, id, &mut s, 0, 260);
        (asks, state_bits(&s))
    };
    let (id, head) = {
        let mut store = Store::open(&db, Durability::Normal)
            .unwrap()
            .with_snapshot_every(50);
        let (id, mut s) = store.open_session("ann", &model, settings.clone()).unwrap();
        (id, drive_asking(&mut store, id, &mut s, 0, 130))
    };
    let unlabelled: i64 = Connection::open(&db)
        .unwrap()
        .query_row(
            "SELECT COUNT(*) FROM steps WHERE truth IS NULL AND err IS NULL AND NOT asked",
            [],
            |r| r.get(0),
        )
        .unwrap();
    assert_eq!(unlabelled as usize, head.iter().filter(|a| !**a).count());
    assert!(unlabelled > 50, "{unlabelled} of 130 not asked");
    let mut store = Store::open(&db, Durability::Normal).unwrap();
    let mut resumed = store.resume(id, &model).unwrap();
    assert_eq!(resumed.steps(), 130);
    assert_eq!(resumed.asked(), head.iter().filter(|a| **a).count() as u64);
    let tail = drive_asking(&mut store, id, &mut resumed, 130, 130);
    assert_eq!([head, tail].concat(), whole.0);
    assert_eq!(state_bits(&resumed), whole.1);
    // Only the labelled steps are exported as transitions.
    let t = store.transitions(id).unwrap();
    assert_eq!(t.len() as u64, resumed.asked());
}

#[test]
fn a_version_4_file_is_migrated_to_steps_asked_with_p_one() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("old.sqlite");
    let model = model(dir.path());
    let live = labelled_session(&db, &model, 5);
    crate::schema::downgrade_to_4(&Connection::open(&db).unwrap());
    let mut store = Store::open(&db, Durability::Normal).unwrap();
    let conn = Connection::open(&db).unwrap();
    let (version, asked, p): (i64, i64, f64) = (
        conn.query_row("PRAGMA user_version", [], |r| r.get(0))
            .unwrap(),
        conn.query_row("SELECT COUNT(*) FROM steps WHERE asked", [], |r| r.get(0))
            .unwrap(),
        conn.query_row("SELECT MIN(label_prob) FROM steps", [], |r| r.get(0))
            .unwrap(),
    );
    assert_eq!((version, asked, p), (crate::schema::SCHEMA_VERSION, 5, 1.0));
    let resumed = store.resume(1, &model).unwrap();
    assert_eq!((resumed.steps(), resumed.asked()), (5, 5));
    assert_eq!(state_bits(&resumed), live);
}
