//! What a live session holds in memory per step, for each method (issue 27:
//! the methods that keep every score grow with the session, the windowed
//! ones do not), and what its snapshot writes per step.
//!
//! Its own test binary, so the counting allocator is global here only; one
//! test function, so no other test thread allocates while it measures.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::alloc::System;

use conformal::MethodKind;
use stats_alloc::{INSTRUMENTED_SYSTEM, Region, StatsAlloc};
use teleop_model::PredictorDims;
use teleop_server::{ModelHandle, Session, Snapshot};
use teleop_session::SessionSettings;

#[global_allocator]
static GLOBAL: &StatsAlloc<System> = &INSTRUMENTED_SYSTEM;

const STEPS: u64 = 100_000;

/// Heap bytes held per step over `STEPS` steps after the first thousand,
/// and the snapshot's JSON bytes per step at the end.
fn per_step(method: MethodKind) -> (f64, f64) {
    let model = ModelHandle::client(PredictorDims {
        state: 0,
        input: 0,
        action: 7,
    })
    .unwrap();
    let settings = SessionSettings::new()
        .method(method.spec())
        .check()
        .unwrap();
    let mut session = Session::new(model.predictor().clone(), settings).unwrap();
    if method == MethodKind::SplitCqr {
        session.warm_start(&[0.5, 1.0, 1.5, 2.0]).unwrap();
    }
    let mut step = |k: u64| {
        let m: Vec<f64> = (0..7).map(|i| ((k * 7 + i) as f64 * 0.731).sin()).collect();
        let lo: Vec<f64> = m.iter().map(|x| x - 0.3).collect();
        let hi: Vec<f64> = m.iter().map(|x| x + 0.3).collect();
        let truth: Vec<f64> = m
            .iter()
            .enumerate()
            .map(|(i, x)| x + ((k * 3 + i as u64) as f64 * 0.51).sin() * 0.4)
            .collect();
        session.decide_with(&[], &[], &lo, &m, &hi).unwrap();
        session.feedback(&truth).unwrap();
    };
    for k in 0..1000 {
        step(k);
    }
    let region = Region::new(GLOBAL);
    for k in 1000..1000 + STEPS {
        step(k);
    }
    let stats = region.change();
    let held = stats.bytes_allocated as f64 + stats.bytes_reallocated as f64
        - stats.bytes_deallocated as f64;

    let json = Snapshot::of(&session).json().map_or(0, str::len);
    (held / STEPS as f64, json as f64 / (STEPS + 1000) as f64)
}

#[test]
fn only_the_methods_without_a_window_grow_with_the_session_and_by_a_bounded_amount() {
    for method in MethodKind::ALL {
        let (heap, snapshot) = per_step(method);
        eprintln!(
            "{method}: {heap:.1} heap bytes and {snapshot:.1} snapshot bytes per step after {STEPS} steps"
        );
        // acqr, dtaci and the published acqr keep every score, one a step
        // (eq. 5, the largest over the joints): in arrival order and in the
        // order-statistics tree, measured at 172 heap bytes a step; its
        // snapshot writes the f64 once, about 19 bytes of JSON.
        let grows = matches!(
            method,
            MethodKind::Acqr | MethodKind::Dtaci | MethodKind::AcqrPaper
        );
        if grows {
            assert!(heap < 256.0, "{method}: {heap} bytes per step");
            assert!(
                snapshot < 32.0,
                "{method}: {snapshot} snapshot bytes per step"
            );
        } else {
            assert!(heap < 0.5, "{method} holds {heap} bytes per step");
            assert!(
                snapshot < 0.5,
                "{method} writes {snapshot} snapshot bytes per step"
            );
        }
    }
}
