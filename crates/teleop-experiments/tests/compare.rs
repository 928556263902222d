//! Issue 6 targets on the authors' real data: the persistent conformal PID
//! tracker reaches the target coverage on the short, shifting human-annotation
//! sessions with few unbounded intervals, stays narrow in distribution and
//! keeps every published Alice/Bob run near 90 %.
//!
//! Reads `../shared/paper-data`; skipped, with a notice, where it is absent
//! (and failing where `CI` is set).

use conformal::{MethodKind, ValidMethodSpec};
use teleop_experiments::{CompareRow, SchemeKey, compare, paper_compare_runs, pool};

/// The human labels of the out-of-distribution schemes h1-h4.
fn human(r: &CompareRow) -> bool {
    r.key.scheme().is_some_and(|s| !s.in_distribution())
}

#[test]
fn persistent_pid_meets_the_issue_6_targets_on_the_authors_data() {
    let Some(root) = teleop_testkit::paper_data("the issue 6 targets") else {
        return;
    };
    let methods: Vec<ValidMethodSpec> = ["acqr-paper", "acqr", "persistent-pid"]
        .map(|m| m.parse().unwrap())
        .to_vec();
    let rows = compare(&paper_compare_runs(&root), &methods).unwrap();

    // The baselines of the issue, as quoted there.
    let paper = pool(&rows, MethodKind::AcqrPaper, human).unwrap().metrics;
    assert!(
        (paper.coverage - 0.755).abs() < 5e-4,
        "published ACQR: {}",
        paper.coverage
    );
    let exact = pool(&rows, MethodKind::Acqr, human).unwrap().metrics;
    assert_eq!(
        exact.n_unbounded, 72,
        "exact ACQR: 9 unbounded steps per fresh trajectory"
    );

    // Target 1: pooled coverage >= 0.85 on h1-h4 with at most 2 % unbounded.
    let best = pool(&rows, MethodKind::PersistentPid, human)
        .unwrap()
        .metrics;
    assert_eq!(best.n_steps, 534);
    assert!(
        best.coverage >= 0.85,
        "pooled h1-h4 coverage {}",
        best.coverage
    );
    assert!(
        best.fraction_unbounded <= 0.02,
        "unbounded {}",
        best.fraction_unbounded
    );
    assert!(
        best.longest_miss_streak <= 3,
        "longest miss streak {}",
        best.longest_miss_streak
    );

    // Target 2: in distribution (hstar) no wider than 1.5x the published ACQR.
    let hstar = |r: &CompareRow| r.key.scheme() == Some(SchemeKey::HStar);
    let (ours, theirs) = (
        pool(&rows, MethodKind::PersistentPid, hstar)
            .unwrap()
            .metrics,
        pool(&rows, MethodKind::AcqrPaper, hstar).unwrap().metrics,
    );
    assert!(
        ours.mean_interval_size <= 1.5 * theirs.mean_interval_size,
        "hstar width {} vs published ACQR {}",
        ours.mean_interval_size,
        theirs.mean_interval_size
    );

    // Target 3: every published Alice/Bob run within 0.90 +- 0.03.
    let published: Vec<&CompareRow> = rows
        .iter()
        .filter(|r| r.method == MethodKind::PersistentPid && !r.key.is_human())
        .collect();
    assert_eq!(published.len(), 9);
    for r in published {
        assert!(
            (r.metrics.coverage - 0.90).abs() <= 0.03,
            "{}: coverage {}",
            r.key,
            r.metrics.coverage
        );
        assert_eq!(r.metrics.n_unbounded, 0, "{}: unbounded steps", r.key);
    }
}
