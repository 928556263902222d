//! The store: a resumed session continues bit for bit; settings and model changes are refused; a session is recorded as a transitions CSV.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers

use conformal::MethodKind as Method;
use teleop_model::{ControllerConfig, QuantileController};
use teleop_server::{Durability, ModelHandle, Store};
use teleop_session::SessionSettings;
use teleop_store::Error;

use crate::support::sample;
use crate::{bits, model};

#[test]
fn resumed_sessions_continue_bit_identically_for_every_method() {
    let dir = tempfile::tempdir().unwrap();
    let handle = ModelHandle::load(&model(dir.path(), 1)).unwrap();
    let db = dir.path().join("sessions.db");
    for (i, method) in Method::ALL.into_iter().enumerate() {
        let user = format!("user-{i}");
        let settings = SessionSettings::new()
            .method(method.spec())
            .check()
            .unwrap();
        let (id, mut live) = {
            let mut store = Store::open(&db, Durability::Normal)
                .unwrap()
                .with_snapshot_every(300);
            let (id, mut s) = store
                .open_session(&user, &handle, settings.clone())
                .unwrap();
            // 700 steps: two snapshots (300, 600) and 100 logged steps after.
            for k in 0..700 {
                let (st, u, a) = sample(k);
                s.decide(&st, &u).unwrap();
                s.feedback(&a).unwrap();
                store.commit_step(id, &s).unwrap();
            }
            (id, s)
        }; // the store is closed here, as by a restart
        let mut store = Store::open(&db, Durability::Normal).unwrap();
        let mut resumed = store.resume(id, &handle).unwrap();
        assert_eq!(resumed.steps(), 700);
        assert_eq!(
            resumed.calibrator().state(),
            live.calibrator().state(),
            "{method}: resumed state differs"
        );
        for k in 700..1000 {
            let (st, u, a) = sample(k);
            let d1 = live.decide(&st, &u).unwrap();
            let (lo1, hi1) = (d1.lower.to_vec(), d1.upper.to_vec());
            let d2 = resumed.decide(&st, &u).unwrap();
            assert!(lo1.iter().zip(d2.lower).all(|(a, b)| bits(*a) == bits(*b)));
            assert!(hi1.iter().zip(d2.upper).all(|(a, b)| bits(*a) == bits(*b)));
            let (s1, s2) = (live.feedback(&a).unwrap(), resumed.feedback(&a).unwrap());
            assert_eq!(
                (s1.err, bits(s1.alpha), bits(s1.lambda), bits(s1.score)),
                (s2.err, bits(s2.alpha), bits(s2.lambda), bits(s2.score)),
                "{method} step {k}"
            );
        }
        assert_eq!(resumed.calibrator().state(), live.calibrator().state());
        // Opening by user again resumes, with the same id.
        let (again, s) = store.open_session(&user, &handle, settings).unwrap();
        assert_eq!((again, s.steps()), (id, 700));
    }
}

#[test]
fn settings_and_model_changes_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = model(dir.path(), 2);
    let handle = ModelHandle::load(&path).unwrap();
    let mut store = Store::open(&dir.path().join("db"), Durability::Full).unwrap();
    let acqr = SessionSettings::new().check().unwrap();
    store.open_session("bob", &handle, acqr.clone()).unwrap();
    let pid = SessionSettings::new()
        .method(Method::Pid.spec())
        .check()
        .unwrap();
    assert!(matches!(
        store.open_session("bob", &handle, pid),
        Err(Error::SettingsConflict {
            field: "method",
            ..
        })
    ));
    // beta only sets the flag: it may change.
    let beta = SessionSettings::new().beta(0.7).check().unwrap();
    let (id, s) = store.open_session("bob", &handle, beta.clone()).unwrap();
    assert_eq!(s.settings().beta(), 0.7);
    assert_eq!(store.info(id).unwrap().settings, beta);
    assert!(matches!(
        store.open_session("", &handle, acqr),
        Err(Error::InvalidUser { .. })
    ));
    // New weights at the same path: the old calibration does not apply.
    QuantileController::init(ControllerConfig::PAPER_7DOF, 99)
        .unwrap()
        .save(&path)
        .unwrap();
    let changed = ModelHandle::load(&path).unwrap();
    assert!(matches!(
        store.open_session("bob", &changed, beta),
        Err(Error::ModelChanged { .. })
    ));
}

#[test]
fn a_session_is_recorded_as_a_transitions_csv() {
    let dir = tempfile::tempdir().unwrap();
    let handle = ModelHandle::load(&model(dir.path(), 3)).unwrap();
    let mut store = Store::open(&dir.path().join("db"), Durability::Normal).unwrap();
    let settings = SessionSettings::new()
        .method(Method::PersistentPid.spec())
        .check()
        .unwrap();
    let (id, mut s) = store.open_session("carol", &handle, settings).unwrap();
    for k in 0..40 {
        let (st, u, a) = sample(k);
        s.decide(&st, &u).unwrap();
        s.feedback(&a).unwrap();
        store.commit_step(id, &s).unwrap();
    }
    // A decision without feedback is not part of the record.
    s.decide(&sample(40).0, &sample(40).1).unwrap();
    let csv = dir.path().join("carol.csv");
    store.write_transitions(id, &csv).unwrap();
    let t = teleop_data::Transitions::read_csv(&csv).unwrap();
    assert_eq!(t.len(), 40);
    assert_eq!((t.dims().state, t.dims().input, t.dims().action), (7, 2, 7));
    assert_eq!(t.id(5, "user"), Some("carol"));
    for k in [0usize, 17, 39] {
        let (st, u, a) = sample(k as u64);
        assert_eq!(t.t(k), k as u64);
        assert_eq!(
            (t.state(k), t.input(k), t.action(k)),
            (&st[..], &u[..], &a[..])
        );
    }
}
