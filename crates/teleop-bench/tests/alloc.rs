//! The whole decision per control step (forward + calibrate + monitor, then the update)
//! does not touch the heap in the steady state (issue 7).
//!
//! "Steady state" means once the calibrator's window has turned over a few times: the
//! score store is a B+tree with contiguous node storage (`wabi_tree`), whose node arena
//! grows by doubling until it covers the most nodes a full window ever needs. Counted
//! right after a warm start, a 50 000-score window reallocates that arena a handful of
//! times in the first 100 000 steps (measured: 5); after 3 windows of steps, never.
//!
//! This file is its own test binary so that the counting allocator below is the global
//! allocator of this binary only. The counter is process-wide, so the whole check is one
//! `#[test]`: no other test thread allocates while it measures.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code

use std::alloc::System;
use std::hint::black_box;

use stats_alloc::{INSTRUMENTED_SYSTEM, Region, StatsAlloc};
use teleop_bench::{Workload, control_session, scores_held, synthetic_scores};
use teleop_model::QuantileController;
use teleop_session::Session;

#[global_allocator]
static GLOBAL: &StatsAlloc<System> = &INSTRUMENTED_SYSTEM;

/// Allocations plus reallocations made by `steps` control steps of `control` on `w`, after
/// `warm_up` steps that are not counted.
fn allocations(
    control: &mut Session<QuantileController>,
    w: &Workload,
    warm_up: usize,
    steps: usize,
) -> usize {
    let mut k = 0usize;
    let mut run = |control: &mut Session<QuantileController>, n: usize| {
        for _ in 0..n {
            k = (k + 1) % w.rows.len();
            let r = &w.rows[k];
            let d = control
                .decide(black_box(&r.state), black_box(&r.input))
                .unwrap();
            black_box(d.flagged);
            black_box(control.feedback(&r.action).unwrap());
        }
    };
    run(control, warm_up);
    let region = Region::new(GLOBAL);
    run(control, steps);
    let change = region.change();
    change.allocations + change.reallocations
}

#[test]
fn steady_state_control_step_does_not_allocate() {
    // The authors' controller and recordings where present, else a random controller.
    let mut workloads = vec![Workload::synthetic(1).unwrap()];
    if let Some(root) = teleop_testkit::paper_data("the authors' controller in the allocation test")
    {
        workloads.push(Workload::paper(&root).unwrap());
    }
    for w in &workloads {
        for window in [1_000usize, 50_000] {
            let mut control = control_session(
                w.controller.clone(),
                window,
                0.05,
                &synthetic_scores(window),
            )
            .unwrap();
            let n = allocations(&mut control, w, 3 * window, 20_000);
            assert_eq!(
                n, 0,
                "{}: window {window}: 20000 control steps allocated {n} times",
                w.source
            );
            assert_eq!(scores_held(&control), window);
        }
    }

    // The counter does see allocations.
    let region = Region::new(GLOBAL);
    for i in 0..10 {
        drop(black_box(vec![i; 4]));
    }
    assert_eq!(region.change().allocations, 10);
}
