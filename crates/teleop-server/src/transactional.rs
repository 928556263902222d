//! A refused message changes nothing: for random interleavings of valid and
//! invalid decides and feedbacks, every method's session equals a session
//! that only ever saw the valid ones, in memory and after a restart from the
//! database (issue 14). With a query policy that leaves steps unasked, a
//! step may also end with no label, and a label for a step that was not
//! asked, or a second one, is refused (issue 30).

use std::path::Path;
use std::sync::Arc;

use conformal::MethodKind;
use proptest::prelude::*;
use teleop_model::{ControllerConfig, QuantileController};
use teleop_session::{Session, SessionSettings};

use crate::app::App;
use crate::config::ServeConfig;
use crate::protocol::{DecideRequest, FeedbackRequest, OpenRequest};
use teleop_store::{Durability, Store};

/// One message of a client.
#[derive(Debug, Clone)]
enum Op {
    /// A decide for step sample `k`.
    Decide(u64),
    /// A feedback for sample `k`, with the pending `t` named or not.
    Feedback(u64, bool),
    /// A decide that must be refused: (what, how).
    BadDecide(usize, usize),
    /// A feedback that must be refused.
    BadFeedback(usize),
    /// A feedback with no label (`action: null`).
    NoLabel,
}

fn sample(k: u64) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let k = k as f64;
    let s = (0..7).map(|i| (k * 0.37 + i as f64).sin()).collect();
    let u = (0..2)
        .map(|i| (k * 0.61 + i as f64 * 2.1).cos() * 0.5)
        .collect();
    let a = (0..7)
        .map(|i| (k * 0.29 + i as f64 * 0.9).sin() * 0.04)
        .collect();
    (s, u, a)
}

/// Values no session may accept: NaN, infinities, beyond f32, beyond f64's
/// useful range (a score that overflows), and lengths off by one.
const POISON: [f64; 5] = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1e39, 1e308];

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        4 => (0u64..40).prop_map(Op::Decide),
        3 => (0u64..40, any::<bool>()).prop_map(|(k, t)| Op::Feedback(k, t)),
        2 => (0usize..4, 0usize..POISON.len()).prop_map(|(w, p)| Op::BadDecide(w, p)),
        3 => (0usize..10).prop_map(Op::BadFeedback),
        2 => Just(Op::NoLabel),
    ]
}

fn bad_decide(what: usize, poison: usize) -> DecideRequest {
    let (mut s, mut u, _) = sample(1);
    match what {
        0 => s[2] = POISON[poison],
        1 => u[1] = POISON[poison],
        2 => s.push(0.0),
        _ => u.truncate(1),
    }
    DecideRequest {
        seq: None,
        state: s,
        input: u,
        ..DecideRequest::default()
    }
}

fn bad_feedback(how: usize, pending: Option<u64>) -> FeedbackRequest {
    let (_, _, mut a) = sample(2);
    let mut t = None;
    let mut query = None;
    let mut source = None;
    match how {
        0..5 => a[how % 7] = POISON[how],
        5 => a.push(0.0),
        6 => a.truncate(3),
        // An answer out of range, or one that contradicts its source.
        7 => {
            query = Some(teleop_store::query::QueryAnswer {
                answer: "goal:blue".into(),
                seconds: f64::NAN,
            });
        }
        8 => {
            source = Some(teleop_store::query::IntentSource::Decided);
            query = Some(teleop_store::query::QueryAnswer {
                answer: "goal:blue".into(),
                seconds: 1.0,
            });
        }
        // Stale: a `t` that is not the pending decision's (also refused when
        // there is none).
        _ => t = Some(pending.map_or(7, |p| p + 1)),
    }
    FeedbackRequest {
        seq: None,
        t,
        action: Some(a),
        source,
        query,
    }
}

fn app(dir: &Path) -> App {
    let config = ServeConfig {
        db: teleop_store::DbUrl::Sqlite(dir.join("db.sqlite")),
        models: vec![dir.to_path_buf()],
        snapshot_every: 7,
        ..ServeConfig::default()
    };
    let store = Store::connect(&config.db, Durability::Normal)
        .unwrap()
        .with_snapshot_every(config.snapshot_every);
    App::new(config, store)
}

fn run(method: MethodKind, query: &str, ops: &[Op]) -> std::result::Result<(), TestCaseError> {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("net.safetensors");
    let net = QuantileController::init(ControllerConfig::PAPER_7DOF, 4).unwrap();
    net.save(&model).unwrap();
    let settings = SessionSettings::new()
        .method(method.spec())
        .beta(0.05)
        .query(query.parse().unwrap())
        .label_seed(3)
        .check()
        .unwrap();
    let net = Arc::new(net);
    let mut reference = Session::new(net.clone(), settings.clone()).unwrap();
    // The acknowledged steps: (the decide answered, the feedback, if any).
    let mut committed: Vec<(u64, Option<u64>)> = Vec::new();
    let mut decided: Option<u64> = None;
    let open = OpenRequest {
        user: "ann".into(),
        model: model.to_string_lossy().into_owned(),
        method: Some(method.name().into()),
        alpha: None,
        gamma: None,
        epsilon: None,
        beta: Some(0.05),
        query: Some(query.into()),
        label_seed: Some(3),
        ..OpenRequest::default()
    };
    let server = app(dir.path());
    let id = server.open(&open).unwrap().session;
    let live = server.live(id).unwrap();
    for op in ops {
        match op {
            Op::Decide(k) => {
                let (s, u, _) = sample(*k);
                let req = DecideRequest {
                    seq: None,
                    state: s.clone(),
                    input: u.clone(),
                    ..DecideRequest::default()
                };
                let ours = server.decide(&live, &req).is_ok();
                prop_assert_eq!(ours, reference.decide(&s, &u).is_ok());
                if ours {
                    decided = Some(*k);
                }
            }
            Op::Feedback(k, with_t) => {
                let (_, _, a) = sample(*k);
                let pending = live.lock().unwrap().session.pending();
                let t = if *with_t { pending } else { None };
                let req = FeedbackRequest {
                    seq: None,
                    t,
                    action: Some(a.clone()),
                    source: None,
                    query: None,
                };
                let ours = server.feedback(&live, &req).is_ok();
                prop_assert_eq!(ours, reference.feedback(&a).is_ok());
                if ours && let Some(d) = decided.take() {
                    committed.push((d, Some(*k)));
                }
            }
            Op::NoLabel => {
                let req = FeedbackRequest {
                    seq: None,
                    t: None,
                    action: None,
                    source: None,
                    query: None,
                };
                let ours = server.feedback(&live, &req).is_ok();
                prop_assert_eq!(ours, reference.skip().is_ok());
                if ours && let Some(d) = decided.take() {
                    committed.push((d, None));
                }
            }
            Op::BadDecide(what, poison) => {
                prop_assert!(server.decide(&live, &bad_decide(*what, *poison)).is_err());
            }
            Op::BadFeedback(how) => {
                let pending = live.lock().unwrap().session.pending();
                prop_assert!(
                    server
                        .feedback(&live, &bad_feedback(*how, pending))
                        .is_err()
                );
            }
        }
        let l = live.lock().unwrap();
        prop_assert_eq!(l.session.steps(), reference.steps());
        prop_assert_eq!(l.session.pending(), reference.pending());
    }
    prop_assert_eq!(
        live.lock().unwrap().session.calibrator().state(),
        reference.calibrator().state(),
        "{} in memory",
        method
    );
    // Restart: a new server on the same database resumes the same calibrator.
    drop(live);
    drop(server);
    let server = app(dir.path());
    server.open(&open).unwrap();
    let live = server.live(id).unwrap();
    let l = live.lock().unwrap();
    prop_assert_eq!(l.session.steps(), reference.steps());
    // A decision awaiting its feedback lives in memory only: what a restart
    // resumes is the session of the acknowledged steps alone.
    let mut acknowledged = Session::new(net, settings).unwrap();
    for (d, f) in committed {
        let (s, u, _) = sample(d);
        acknowledged.decide(&s, &u).unwrap();
        match f {
            Some(f) => acknowledged.feedback(&sample(f).2).map(|_| ()),
            None => acknowledged.skip(),
        }
        .unwrap();
    }
    prop_assert_eq!(
        l.session.calibrator().state(),
        acknowledged.calibrator().state(),
        "{} after a restart",
        method
    );
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 32, ..ProptestConfig::default() })]

    #[test]
    fn refused_messages_change_nothing_for_every_method(
        ops in proptest::collection::vec(op(), 1..40),
    ) {
        for method in MethodKind::ALL {
            run(method, "always", &ops)?;
            if !method.props().published {
                run(method, "random:0.5", &ops)?;
            }
        }
    }
}
