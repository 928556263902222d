//! An adapting session kept in a store (issue 32, item 2): stopped at any
//! step and resumed from the store, it goes on with the same weights and
//! the same numbers, bit for bit, as the session that was never stopped;
//! on SQLite, and on PostgreSQL (a throwaway cluster, `teleop_testkit::Postgres`).
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers

use std::sync::Arc;

use teleop_model::{ControllerConfig, QuantileController, TrainingData};
use teleop_session::{AdaptSettings, SessionSettings, ValidSessionSettings};
use teleop_store::{DbUrl, Durability, ModelHandle, Session, Store};

const STEPS: u64 = 90;

fn sample(k: u64) -> ([f64; 7], [f64; 2], [f64; 7]) {
    let f = |i: u64| ((k * 13 + i) as f64 * 0.37).sin();
    let (state, input): ([f64; 7], [f64; 2]) =
        (std::array::from_fn(|i| f(i as u64) * 0.5), [f(20), f(21)]);
    // A user who means the opposite of what the population did.
    (state, input, std::array::from_fn(|j| -0.1 * input[j % 2]))
}

/// A fresh controller saved in `dir`, with a replay population (or none:
/// then every round is refused, counted and stored).
fn controller(dir: &std::path::Path, replay: bool) -> ModelHandle {
    let file = dir.join("net.safetensors");
    QuantileController::init(ControllerConfig::PAPER_7DOF, 11)
        .unwrap()
        .save(&file)
        .unwrap();
    let model = ModelHandle::load(&file).unwrap();
    if !replay {
        return model;
    }
    let (x, y): (Vec<f64>, Vec<f64>) = (0..200u64)
        .map(|k| {
            let (s, u, _) = sample(1000 + k);
            let a: [f64; 7] = std::array::from_fn(|j| 0.1 * u[j % 2]);
            (s.iter().chain(&u).copied().collect::<Vec<_>>(), a.to_vec())
        })
        .fold((Vec::new(), Vec::new()), |(mut x, mut y), (a, b)| {
            x.extend(a);
            y.extend(b);
            (x, y)
        });
    let rows = TrainingData::from_f64(&x, &y, 9, 7).unwrap();
    model.with_replay_population(Arc::new(rows)).unwrap()
}

fn settings() -> ValidSessionSettings {
    SessionSettings::new()
        .method(conformal::MethodKind::Pid.spec())
        .query("random:0.6".parse().unwrap())
        .label_seed(3)
        .adapt(Some(AdaptSettings {
            every: 6,
            epochs: 3,
            batch_size: 16,
            // Fewer answers than the session has: the resume rebuilds the
            // last window only.
            window: 15,
            // Six times the default rate: some rounds then end no lower than
            // they began, and the test needs a refused round between versions.
            lr: 0.003,
            wait: true,
            ..Default::default()
        }))
        .check()
        .unwrap()
}

/// A version's took over at, answers, losses (bits) and rows.
type Numbers = (u64, u64, u64, u64, usize, usize);

/// A version's numbers and weights.
type Version = (Numbers, Vec<u8>);

fn numbers(v: &teleop_session::AdaptedVersion) -> Numbers {
    (
        v.took_over_at,
        v.answers,
        v.loss_before.to_bits(),
        v.loss_after.to_bits(),
        v.user_rows,
        v.replay_rows,
    )
}

/// What a run decided, as bits: per step the action, the interval, `U`,
/// the flag, whether it asked and the version deciding; and the versions
/// (took over at, answers, losses, rows, weights) and refused rounds.
#[derive(Debug, PartialEq)]
struct Run {
    steps: Vec<Vec<u64>>,
    versions: Vec<Version>,
    refused: Vec<(u32, u64, u64)>,
}

fn step(session: &mut Session, k: u64, run: &mut Run) {
    let (state, input, truth) = sample(k);
    let d = session.decide(&state, &input).unwrap();
    let mut bits: Vec<u64> = d
        .action
        .iter()
        .chain(d.lower)
        .chain(d.upper)
        .chain([&d.uncertainty])
        .map(|v| v.to_bits())
        .collect();
    bits.extend([u64::from(d.flagged), u64::from(d.ask)]);
    let ask = d.ask;
    bits.push(u64::from(session.controller_version()));
    run.steps.push(bits);
    if ask {
        session.feedback(&truth).unwrap();
    } else {
        session.skip().unwrap();
    }
    // A version's weights as it took over (a store writes them with this
    // step; the session gives them up once a later one takes over).
    let a = session.adaptation().unwrap();
    for v in &a.versions()[run.versions.len()..] {
        let m = v.model.as_ref().expect("a new version holds its weights");
        run.versions.push((
            numbers(v),
            teleop_model::io::to_safetensors_bytes(m.mlp(), m.metadata()),
        ));
    }
}

/// The versions `session` holds (after a resume, what the store gave back):
/// each one's numbers, and the weights of the last, the only ones it keeps.
fn held(session: &Session) -> (Vec<Numbers>, Option<Vec<u8>>) {
    let a = session.adaptation().unwrap();
    let all = a.versions().iter().map(numbers).collect();
    let kept: Vec<bool> = a.versions().iter().map(|v| v.model.is_some()).collect();
    assert!(
        kept.iter().rev().skip(1).all(|k| !k) && kept.last().copied().unwrap_or(true),
        "only the last version keeps its weights: {kept:?}"
    );
    let last = a.versions().last().map(|v| {
        let m = v.model.as_ref().expect("the last version decides");
        teleop_model::io::to_safetensors_bytes(m.mlp(), m.metadata())
    });
    (all, last)
}

/// What `held` should read after `run`.
fn expected(run: &Run) -> (Vec<Numbers>, Option<Vec<u8>>) {
    let numbers = run.versions.iter().map(|v| v.0).collect();
    (numbers, run.versions.last().map(|v| v.1.clone()))
}

fn finish(session: &Session, mut run: Run) -> Run {
    let a = session.adaptation().unwrap();
    assert_eq!(held(session), expected(&run));
    run.refused = a
        .refused()
        .iter()
        .map(|r| (r.round, r.answers, r.at))
        .collect();
    run
}

fn empty() -> Run {
    Run {
        steps: Vec::new(),
        versions: Vec::new(),
        refused: Vec::new(),
    }
}

/// The session that is never stopped, in memory.
fn uninterrupted(model: &ModelHandle) -> Run {
    let mut session = model.new_session(settings()).unwrap();
    let mut run = empty();
    for k in 0..STEPS {
        step(&mut session, k, &mut run);
    }
    finish(&session, run)
}

/// The same steps through the store `db` as `user`, stopped after each of
/// `stops` steps (the session and its store dropped) and resumed from a
/// store opened afresh.
fn stopped_and_resumed(db: &DbUrl, model: &ModelHandle, user: &str, stops: &[u64]) -> Run {
    let mut store = Store::connect(db, Durability::Normal).unwrap();
    let (id, mut session) = store.open_session(user, model, settings()).unwrap();
    let mut run = empty();
    for k in 0..STEPS {
        if stops.contains(&k) {
            let version = session.controller_version();
            drop(session);
            store.release(id).unwrap();
            drop(store);
            store = Store::connect(db, Durability::Normal).unwrap();
            session = store.resume(id, model).unwrap();
            assert_eq!(session.steps(), k);
            assert_eq!(session.controller_version(), version, "resumed at {k}");
        }
        step(&mut session, k, &mut run);
        store.commit_step(id, &session).unwrap();
    }
    finish(&session, run)
}

/// Every stop the test makes: a few at random, and for each round the step
/// right after its answer came (the round trained but not yet taken over:
/// the resume trains it again) and the step it took over at.
fn stops(reference: &Run) -> Vec<u64> {
    let mut s: Vec<u64> = vec![1, 17, 40];
    for v in &reference.versions {
        s.push(v.0.0);
        s.push(v.0.0 + 1);
    }
    s.extend(reference.refused.iter().map(|r| r.2 + 1));
    s.retain(|&k| k < STEPS);
    s.sort_unstable();
    s.dedup();
    s
}

fn check(db: &DbUrl, dir: &std::path::Path) {
    for replay in [true, false] {
        let model = controller(dir, replay);
        let reference = uninterrupted(&model);
        if replay {
            assert!(reference.versions.len() >= 4, "{:?}", reference.refused);
            // A round between versions is refused (its loss did not fall):
            // a resumed session must number the rounds after it as the
            // uninterrupted one did, or its seeds differ.
            let refused_at = reference.refused.first().map(|r| r.2).unwrap_or(0);
            assert!(
                reference.versions.iter().any(|v| v.0.0 > refused_at) && refused_at > 0,
                "{:?}",
                reference.refused
            );
        } else {
            assert!(reference.versions.is_empty());
            assert!(reference.refused.len() >= 4);
        }
        // The weights change the decisions: the test can fail.
        let last = reference.steps.last().unwrap();
        assert_eq!(last[last.len() - 1] > 0, replay);
        let user = format!("ana-{replay}");
        let stored = stopped_and_resumed(db, &model, &user, &[]);
        assert_eq!(stored, reference, "stored, never stopped");
        let cut = stopped_and_resumed(db, &model, &format!("bob-{replay}"), &stops(&reference));
        assert_eq!(cut.steps.len(), reference.steps.len());
        for (k, (a, b)) in cut.steps.iter().zip(&reference.steps).enumerate() {
            assert_eq!(a, b, "step {k} (replay population: {replay})");
        }
        assert_eq!(cut, reference);
    }
}

#[test]
fn an_adapting_session_resumes_from_sqlite_with_the_same_weights_and_numbers() {
    let dir = tempfile::tempdir().unwrap();
    let db = DbUrl::Sqlite(dir.path().join("db.sqlite"));
    check(&db, dir.path());
    // The versions are in the file: a session resumed by another store of
    // it decides with the last one.
    let model = controller(dir.path(), true);
    let mut store = Store::connect(&db, Durability::Normal).unwrap();
    let info = store
        .find("bob-true", model.path())
        .unwrap()
        .expect("stored");
    let session = store.resume(info.id, &model).unwrap();
    let a = session.adaptation().unwrap();
    assert_eq!(
        session.controller_version(),
        a.versions().last().unwrap().version
    );
    // Other adaptation settings would not reproduce the stored versions:
    // refused, the session unchanged.
    let other = SessionSettings::from(settings())
        .adapt(Some(AdaptSettings {
            every: 7,
            ..settings().adapt().unwrap().clone()
        }))
        .check()
        .unwrap();
    let err = store.open_session("bob-true", &model, other).unwrap_err();
    assert!(
        matches!(err, teleop_store::Error::SettingsConflict { field, .. } if field.starts_with("adapt"))
    );
    let off = SessionSettings::from(settings())
        .adapt(None)
        .check()
        .unwrap();
    assert!(store.open_session("bob-true", &model, off).is_err());
    assert_eq!(store.info(info.id).unwrap().settings, settings());
}

#[cfg(feature = "postgres")]
#[test]
fn an_adapting_session_resumes_from_postgres_with_the_same_weights_and_numbers() {
    let Some(pg) = teleop_testkit::postgres("adaptation on the PostgreSQL engine") else {
        return;
    };
    pg.psql("postgres", "CREATE ROLE teleop LOGIN PASSWORD 'adapt-pw'")
        .unwrap();
    pg.psql("postgres", "CREATE DATABASE calib OWNER teleop")
        .unwrap();
    let db: DbUrl = pg.url("teleop", Some("adapt-pw"), "calib").parse().unwrap();
    let dir = tempfile::tempdir().unwrap();
    check(&db, dir.path());
    let versions = pg
        .psql("calib", "SELECT COUNT(*) FROM adapted_versions")
        .unwrap();
    assert!(versions.trim().parse::<u64>().unwrap() >= 8, "{versions}");
    // A lab's SQLite file copied into PostgreSQL brings its versions and
    // refused rounds: the copy resumes deciding as the file did.
    let model = controller(dir.path(), true);
    let file = DbUrl::Sqlite(dir.path().join("lab.sqlite"));
    let reference = stopped_and_resumed(&file, &model, "cy", &[]);
    pg.psql("postgres", "CREATE DATABASE copied OWNER teleop")
        .unwrap();
    let copied: DbUrl = pg
        .url("teleop", Some("adapt-pw"), "copied")
        .parse()
        .unwrap();
    let mut target = Store::connect(&copied, Durability::Normal).unwrap();
    let DbUrl::Sqlite(path) = &file else {
        unreachable!()
    };
    let report = teleop_store::copy_to_postgres(path, None, &mut target).unwrap();
    assert_eq!(report.adapted_versions, reference.versions.len() as u64);
    let info = target.find("cy", model.path()).unwrap().expect("copied");
    let session = target.resume(info.id, &model).unwrap();
    assert_eq!(held(&session), expected(&reference));
    let refused: Vec<_> = session
        .adaptation()
        .unwrap()
        .refused()
        .iter()
        .map(|r| (r.round, r.answers, r.at))
        .collect();
    assert_eq!(refused, reference.refused);
}
