//! Every f64 round-trips through the store (issue 27): for every method and
//! every class of value a session accepts (`-0.0`, subnormals, the largest
//! finite `f32` values, the values a long session accumulates), the session
//! the server resumes from the database, after an eviction and after a
//! restart, is the live one bit for bit.

use std::path::Path;

use conformal::MethodKind;
use proptest::prelude::*;

use crate::app::App;
use crate::config::ServeConfig;
use crate::protocol::{DecideRequest, FeedbackRequest, OpenRequest, PredictorSource};
use teleop_store::{Durability, Store};

/// Action width of the sessions.
const DIM: usize = 2;

/// The largest magnitude a session accepts (its values are `f32`).
use teleop_testkit::F32_MAX;

/// A class of values.
#[derive(Debug, Clone, Copy)]
enum Class {
    /// Signed zeros around a zero mean.
    Zeros,
    /// Subnormal and near-subnormal values.
    Subnormal,
    /// The largest finite values a session accepts.
    Largest,
    /// Ordinary values over a long session.
    Long,
}

/// splitmix64: the test's seeded values.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    fn pick(&mut self, from: &[f64]) -> f64 {
        from[(self.next() % from.len() as u64) as usize]
    }

    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// One step's (lower, mean, upper, truth) of `class`.
fn values(class: Class, rng: &mut Rng) -> [Vec<f64>; 4] {
    let mut v: [Vec<f64>; 4] = Default::default();
    for _ in 0..DIM {
        let (lo, mean, hi, truth) = match class {
            Class::Zeros => {
                // Mostly a `-0.0` truth for a `+0.0` mean: a `-0.0` score,
                // and so a `-0.0` lambda once they are the quantile.
                let rare = |rng: &mut Rng| rng.unit() < 0.03;
                let mean = if rare(rng) { -0.0 } else { 0.0 };
                let truth = if rare(rng) {
                    rng.pick(&[0.0, 1e-4])
                } else {
                    -0.0
                };
                let w = if rare(rng) {
                    rng.pick(&[0.5, 0.0, -0.0])
                } else {
                    1.0
                };
                (-w, mean, w, truth)
            }
            Class::Subnormal => {
                let tiny = teleop_testkit::TINY;
                let mean = rng.pick(&tiny);
                let w = rng.pick(&tiny).abs();
                (mean - w, mean, mean + w, rng.pick(&tiny))
            }
            Class::Largest => {
                let big = teleop_testkit::LARGEST;
                let mean = rng.pick(&big);
                (-F32_MAX, mean, F32_MAX, rng.pick(&big))
            }
            Class::Long => {
                let mean = (rng.unit() - 0.5) * 2.0;
                let w = rng.unit() * 0.3;
                (mean - w, mean, mean + w, mean + (rng.unit() - 0.5) * 0.7)
            }
        };
        for (slot, x) in v.iter_mut().zip([lo, mean, hi, truth]) {
            slot.push(x);
        }
    }
    v
}

fn app(dir: &Path) -> App {
    let config = ServeConfig {
        db: teleop_store::DbUrl::Sqlite(dir.join("db.sqlite")),
        models: vec![dir.to_path_buf()],
        // Snapshots and the log after them are both resumed from.
        snapshot_every: 7,
        // One live session: opening another evicts it.
        max_sessions: 1,
        ..ServeConfig::default()
    };
    let store = Store::connect(&config.db, Durability::Normal)
        .unwrap()
        .with_snapshot_every(config.snapshot_every);
    App::new(config, store)
}

fn open_request(user: &str, method: MethodKind) -> OpenRequest {
    OpenRequest {
        user: user.into(),
        predictor: PredictorSource::Client,
        action_dim: Some(DIM),
        method: Some(method.name().into()),
        ..OpenRequest::default()
    }
}

/// The session's step count and its calibrator's state as `Debug` text,
/// which prints every f64 so that it reads back to the same bits (`-0.0`,
/// subnormals), unlike `==` on the state (`-0.0 == 0.0`).
/// A client decision of these bounds.
fn decision(lower: Vec<f64>, mean: Vec<f64>, upper: Vec<f64>) -> DecideRequest {
    DecideRequest {
        lower: Some(lower),
        mean: Some(mean),
        upper: Some(upper),
        ..DecideRequest::default()
    }
}

/// Feedback of this intended action, nothing else said.
fn feedback_of(action: Vec<f64>) -> FeedbackRequest {
    FeedbackRequest {
        seq: None,
        t: None,
        action: Some(action),
        source: None,
        query: None,
    }
}

fn bits(app: &App, id: i64) -> (u64, String, conformal::CalibratorState) {
    let live = app.live(id).unwrap();
    let l = live.lock().unwrap();
    let state = l.session.calibrator().state();
    (l.session.steps(), format!("{state:?}"), state)
}

/// Drives a session of `method` with `steps` steps of `class` and checks
/// its resumes; the steps it took.
fn check(method: MethodKind, class: Class, seed: u64, steps: u64) -> Result<u64, TestCaseError> {
    let dir = tempfile::tempdir().unwrap();
    let mut rng = Rng(seed);
    let server = app(dir.path());
    let id = server.open(&open_request("ann", method)).unwrap().session;
    let live = server.live(id).unwrap();
    for _ in 0..steps {
        let [lower, mean, upper, truth] = values(class, &mut rng);
        let decide = decision(lower, mean, upper);
        // A prediction or a truth a method refuses (crossed bounds, a score
        // beyond its scale) changes nothing and is skipped.
        if server.decide(&live, &decide).is_ok() {
            let feedback = feedback_of(truth);
            let _ = server.feedback(&live, &feedback);
        }
    }
    // A decision whose feedback was refused stays pending in memory only
    // (a resume starts after the last acknowledged step): end on an
    // acknowledged step.
    if live.lock().unwrap().session.pending().is_some() {
        let decide = decision(vec![-1.0; DIM], vec![0.0; DIM], vec![1.0; DIM]);
        server.decide(&live, &decide).unwrap();
        let feedback = feedback_of(vec![0.25; DIM]);
        server.feedback(&live, &feedback).unwrap();
    }
    drop(live);
    let (n, text, state) = bits(&server, id);
    // Evicted by another user's session, then resumed from the database.
    server.open(&open_request("bob", method)).unwrap();
    let (n2, text2, state2) = bits(&server, id);
    prop_assert_eq!(n2, n, "{} {:?}: steps after an eviction", method, class);
    prop_assert_eq!(&text2, &text, "{} {:?} after an eviction", method, class);
    prop_assert!(state2 == state || text.contains("NaN"));
    // A new server on the same file.
    drop(server);
    let server = app(dir.path());
    let (n3, text3, _) = bits(&server, id);
    prop_assert_eq!(n3, n, "{} {:?}: steps after a restart", method, class);
    prop_assert_eq!(&text3, &text, "{} {:?} after a restart", method, class);
    Ok(n)
}

fn class() -> impl Strategy<Value = Class> {
    prop_oneof![
        Just(Class::Zeros),
        Just(Class::Subnormal),
        Just(Class::Largest),
        Just(Class::Long),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    #[test]
    fn every_method_resumes_bit_for_bit_after_an_eviction_and_a_restart(
        class in class(),
        seed in any::<u64>(),
        steps in 1u64..60,
    ) {
        // A long session's values come from thousands of steps.
        let steps = if matches!(class, Class::Long) { 1500 + steps * 10 } else { steps };
        let mut taken = 0;
        for method in MethodKind::ALL {
            taken += check(method, class, seed, steps)?;
        }
        prop_assert!(taken > 0, "{:?}: every step was refused", class);
    }
}

/// Issue 27's repro, for each method that keeps a lambda: a `-0.0` intended
/// action where the mean is `0.0`.
#[test]
fn a_negative_zero_truth_resumes_for_every_method() {
    for method in MethodKind::ALL {
        let dir = tempfile::tempdir().unwrap();
        let server = app(dir.path());
        let id = server.open(&open_request("z", method)).unwrap().session;
        let live = server.live(id).unwrap();
        for _ in 0..30 {
            let decide = decision(vec![-1.0; DIM], vec![0.0; DIM], vec![1.0; DIM]);
            server.decide(&live, &decide).unwrap();
            let feedback = feedback_of(vec![-0.0; DIM]);
            server.feedback(&live, &feedback).unwrap();
        }
        drop(live);
        let (n, text, _) = bits(&server, id);
        assert_eq!(n, 30, "{method}");
        drop(server);
        let server = app(dir.path());
        assert_eq!(bits(&server, id).1, text, "{method} after a restart");
    }
}
