//! Steady-state decide + feedback does not touch the heap (issues 7 and 8).
//!
//! Its own test binary, so the counting allocator is global here only; one
//! test function, so no other test thread allocates while it measures.
//! Persistence (the SQLite commit) is outside the measured region.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::alloc::System;
use std::hint::black_box;

use conformal::MethodKind as Method;
use stats_alloc::{INSTRUMENTED_SYSTEM, Region, StatsAlloc};
use teleop_model::{ControllerConfig, QuantileController};
use teleop_session::{Session, SessionSettings};

#[global_allocator]
static GLOBAL: &StatsAlloc<System> = &INSTRUMENTED_SYSTEM;

fn sample(k: usize) -> ([f64; 7], [f64; 2], [f64; 7]) {
    let s = std::array::from_fn(|i| ((k * 7 + i) as f64 * 0.731).sin() * 1.5);
    let u = std::array::from_fn(|i| ((k * 2 + i) as f64 * 1.37).cos() * 0.3);
    let a = std::array::from_fn(|i| ((k * 3 + i) as f64 * 0.51).sin() * 0.02);
    (s, u, a)
}

/// Allocations (plus reallocations) during `measured` decide + feedback
/// steps after `warm` ones.
fn allocations(method: Method, warm: usize, measured: usize) -> usize {
    let net = QuantileController::init(ControllerConfig::PAPER_7DOF, 5).unwrap();
    let settings = SessionSettings::new()
        .method(method.spec())
        .check()
        .unwrap();
    let mut session = Session::new(net, settings).unwrap();
    let inputs: Vec<_> = (0..warm + measured).map(sample).collect();
    for (s, u, a) in &inputs[..warm] {
        session.decide(s, u).unwrap();
        session.feedback(a).unwrap();
    }
    let region = Region::new(GLOBAL);
    for (s, u, a) in &inputs[warm..] {
        let d = session.decide(black_box(s), black_box(u)).unwrap();
        black_box(d.flagged);
        black_box(session.feedback(black_box(a)).unwrap());
    }
    let change = region.change();
    change.allocations + change.reallocations
}

/// Methods whose memory is bounded: a sliding score window (the persistent
/// methods), PID's learning-rate window, or no scores at all.
const BOUNDED: [Method; 7] = [
    Method::Qr,
    Method::QrPaper,
    Method::SplitCqr,
    Method::Pid,
    Method::PersistentAcqr,
    Method::PersistentPid,
    Method::PersistentDtaci,
];

#[test]
fn steady_state_decide_and_feedback_do_not_allocate() {
    for method in BOUNDED {
        let n = allocations(method, 5000, 5000);
        assert_eq!(n, 0, "{method}: {n} allocations in 5000 steady-state steps");
    }
    // Exact ACQR and DtACI keep every score (memory O(T), which their
    // guarantee needs), so their containers double now and then: a constant
    // number of reallocations per doubling of T, O(log T) in all, an
    // amortised per-step rate that goes to zero.
    for method in [Method::Acqr, Method::AcqrPaper, Method::Dtaci] {
        for warm in [2000, 16000] {
            let n = allocations(method, warm, warm);
            eprintln!("{method}: {n} allocations in steps {warm}..{}", 2 * warm);
            assert!(
                n <= 6,
                "{method}: {n} allocations while T doubled from {warm}"
            );
        }
    }
    // The counter does see allocations.
    let region = Region::new(GLOBAL);
    drop(black_box(vec![0u8; 10]));
    assert_eq!(region.change().allocations, 1);
}
