//! Criterion benches of the paths `bench/compare.sh` times beside Python, so regressions
//! show without Python: the whole decision per control step (forward + calibrate +
//! monitor + update) and the end-to-end replay of every published run. The calibration
//! step alone is `conformal`'s `calibrator_step`; the forward pass and training step are
//! `teleop-model`'s `forward` and `train_step`.
#![allow(missing_docs)] // criterion's macros generate undocumented items

use std::hint::black_box;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use teleop_bench::{Workload, control_session, replay_all, synthetic_scores};

fn decision(c: &mut Criterion) {
    let root = teleop_testkit::paper_data("the decision bench on the authors' controller");
    let w = Workload::load(root.as_deref()).unwrap_or_else(|e| panic!("{e:#}"));
    let mut group = c.benchmark_group("decision");
    for n in [1_000usize, 1_000_000] {
        let mut control = control_session(w.controller.clone(), n, 0.05, &synthetic_scores(n))
            .unwrap_or_else(|e| panic!("{e:#}"));
        let mut k = 0usize;
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| {
                k = (k + 1) % w.rows.len();
                let r = &w.rows[k];
                let d = control
                    .decide(&r.state, &r.input)
                    .unwrap_or_else(|e| panic!("{e:#}"));
                black_box(d.flagged);
                black_box(
                    control
                        .feedback(&r.action)
                        .unwrap_or_else(|e| panic!("{e:#}")),
                )
            })
        });
    }
    group.finish();
}

fn replay(c: &mut Criterion) {
    let Some(root) = teleop_testkit::paper_data("the replay bench") else {
        return;
    };
    let mut group = c.benchmark_group("replay");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(10));
    group.bench_function("all_published_runs_paper_exact", |b| {
        b.iter(|| black_box(replay_all(&root).unwrap_or_else(|e| panic!("{e:#}"))))
    });
    group.finish();
}

criterion_group!(benches, decision, replay);
criterion_main!(benches);
