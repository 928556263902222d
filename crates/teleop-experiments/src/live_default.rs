//! Which calibration method a live session starts with (the web UI's
//! default), chosen by measurement rather than by taste.
//!
//! A person who opens the page has no scores of their own yet and no
//! held-out data: every candidate is replayed from a cold start (no warm
//! start) on each recorded run, ours and the authors'. What they see first
//! is the start of their session, so the measurement is the share of
//! unbounded intervals among the first [`STARTUP_STEPS`] steps of each run
//! (exact ACQR cannot bound an interval until about `1/alpha` scores are in:
//! the conformal quantile of fewer scores is infinite), beside the run's
//! coverage and mean interval size (eq. 13).
//!
//! The rule: a candidate is eligible when it bounds every one of those first
//! steps on every run and its pooled coverage on each data set is at least
//! `1 - alpha - COVERAGE_SLACK`; the chosen method is the eligible one with
//! the smallest mean interval size, relative to the narrowest eligible one
//! on each data set and averaged over the data sets.

use anyhow::{Context as _, Result};
use conformal::{DEFAULT_ALPHA, MethodKind, RunSummary};
use serde::Serialize;
use teleop_model::AnyPredictor;
use teleop_model::QuantileController;
use teleop_session::SessionSettings;

use crate::compare::{CompareRun, read_data};
use crate::keys::DataSource;
use crate::replay::{ReplayOptions, replay};

/// The first steps of a session the measurement looks at.
pub const STARTUP_STEPS: usize = 20;

/// How far below `1 - alpha` a candidate's pooled coverage may fall.
pub const COVERAGE_SLACK: f64 = 0.05;

/// The methods a live session could start with, from the method table: every
/// method that calibrates online in exact arithmetic and needs no held-out
/// data (not `qr`, which does not calibrate; not the paper's arithmetic
/// `acqr-paper`; not `split-cqr`, which needs a calibration set).
pub fn candidates() -> Vec<MethodKind> {
    MethodKind::ALL
        .into_iter()
        .filter(|m| {
            let p = m.props();
            p.calibrates
                && p.live_candidate
                && !p.published
                && p.warm_start != conformal::WarmStart::Required
        })
        .collect()
}

/// One candidate on one data set, pooled over its runs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LiveDefaultRow {
    /// Whose data.
    pub source: DataSource,
    /// The candidate.
    pub method: MethodKind,
    /// Runs replayed.
    pub runs: usize,
    /// Steps replayed.
    pub steps: u64,
    /// The first steps looked at (up to [`STARTUP_STEPS`] per run).
    pub startup_steps: u64,
    /// Unbounded intervals among them.
    pub startup_unbounded: u64,
    /// Flagged steps among them (`U_t > beta`, beta of each run).
    pub startup_flagged: u64,
    /// Pooled coverage over every step.
    pub coverage: f64,
    /// Mean interval size over the bounded steps.
    pub mean_interval_size: f64,
    /// Unbounded intervals over every step.
    pub unbounded: u64,
    /// Whether the candidate meets the rule on this data set.
    pub eligible: bool,
}

/// The measurement and its verdict.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LiveDefault {
    /// One row per data set and candidate.
    pub rows: Vec<LiveDefaultRow>,
    /// The data sets measured.
    pub sources: Vec<DataSource>,
    /// The method the rule picks (`None`: no candidate is eligible on every data set).
    pub chosen: Option<MethodKind>,
    /// The rule applied leave one data set out: chosen on the others, scored
    /// on the one held out (empty with one data set).
    pub held_out: Vec<HeldOutChoice>,
}

/// The rule applied without one data set, and how its choice does there.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HeldOutChoice {
    /// The data set held out.
    pub scored_on: DataSource,
    /// What the rule picks on the others (`None`: nothing eligible there).
    pub chosen: Option<MethodKind>,
    /// Whether that choice meets the rule on the held-out data set.
    pub eligible_there: bool,
    /// Its pooled coverage there.
    pub coverage_there: Option<f64>,
    /// Its mean interval size there over the narrowest eligible one's there.
    pub relative_size_there: Option<f64>,
    /// What the rule picks on the held-out data set alone.
    pub best_there: Option<MethodKind>,
}

/// Leave one data set out: choose on the others, score on the one left.
fn held_out(rows: &[LiveDefaultRow], sources: &[DataSource]) -> Vec<HeldOutChoice> {
    if sources.len() < 2 {
        return Vec::new();
    }
    sources
        .iter()
        .map(|&s| {
            let others: Vec<DataSource> = sources.iter().copied().filter(|&o| o != s).collect();
            let chosen = choose(rows, &others);
            let there = chosen.and_then(|m| rows.iter().find(|r| r.source == s && r.method == m));
            let narrowest = rows
                .iter()
                .filter(|r| r.source == s && r.eligible)
                .map(|r| r.mean_interval_size)
                .fold(f64::INFINITY, f64::min);
            HeldOutChoice {
                scored_on: s,
                chosen,
                eligible_there: there.is_some_and(|r| r.eligible),
                coverage_there: there.map(|r| r.coverage),
                relative_size_there: there
                    .filter(|_| narrowest.is_finite())
                    .map(|r| r.mean_interval_size / narrowest),
                best_there: choose(rows, &[s]),
            }
        })
        .collect()
}

/// One run of one candidate: its summary and what its first steps showed.
#[derive(Debug, Clone)]
struct RunStart {
    summary: RunSummary,
    steps: u64,
    unbounded: u64,
    flagged: u64,
}

fn pooled(source: DataSource, method: MethodKind, runs: &[RunStart]) -> LiveDefaultRow {
    let steps: u64 = runs.iter().map(|r| r.summary.n_steps).sum();
    let covered: f64 = runs
        .iter()
        .map(|r| r.summary.coverage * r.summary.n_steps as f64)
        .sum();
    let bounded = |r: &RunSummary| (r.n_steps - r.n_unbounded) as f64;
    let nb: f64 = runs.iter().map(|r| bounded(&r.summary)).sum();
    let width: f64 = runs
        .iter()
        .filter(|r| r.summary.n_steps > r.summary.n_unbounded)
        .map(|r| r.summary.mean_interval_size * bounded(&r.summary))
        .sum();
    let startup_unbounded = runs.iter().map(|r| r.unbounded).sum();
    let coverage = covered / steps.max(1) as f64;
    LiveDefaultRow {
        source,
        method,
        runs: runs.len(),
        steps,
        startup_steps: runs.iter().map(|r| r.steps).sum(),
        startup_unbounded,
        startup_flagged: runs.iter().map(|r| r.flagged).sum(),
        coverage,
        mean_interval_size: if nb > 0.0 { width / nb } else { f64::INFINITY },
        unbounded: runs.iter().map(|r| r.summary.n_unbounded).sum(),
        eligible: startup_unbounded == 0 && coverage >= 1.0 - DEFAULT_ALPHA - COVERAGE_SLACK,
    }
}

/// Replays every candidate, cold, on each data set's runs and applies the rule.
pub fn measure(sets: &[(DataSource, Vec<CompareRun>)]) -> Result<LiveDefault> {
    let mut rows = Vec::new();
    let candidates = candidates();
    for (source, runs) in sets {
        let mut per_method: Vec<Vec<RunStart>> = vec![Vec::new(); candidates.len()];
        for run in runs {
            let [model_path] = run.models.as_slice() else {
                anyhow::bail!(
                    "{}: the measurement needs exactly one quantile model",
                    run.key
                );
            };
            let net = QuantileController::load(model_path)
                .with_context(|| format!("loading {}", model_path.display()))?;
            let data = read_data(&run.data, run.group.as_deref())?;
            let model = AnyPredictor::from(net);
            for (slot, kind) in per_method.iter_mut().zip(candidates.iter().copied()) {
                let settings = SessionSettings::new()
                    .method(kind.spec())
                    .beta(run.beta)
                    .check()?;
                let out = replay(&model, &data, &ReplayOptions::new(settings))
                    .with_context(|| format!("{}: replaying {}", run.key, kind.name()))?;
                let first = &out.trace[..out.trace.len().min(STARTUP_STEPS)];
                let unbounded = first
                    .iter()
                    .filter(|r| {
                        !r.uncertainty.is_finite()
                            || r.lower.iter().chain(&r.upper).any(|v| !v.is_finite())
                    })
                    .count() as u64;
                let flagged = first.iter().filter(|r| r.flagged).count() as u64;
                slot.push(RunStart {
                    summary: out.report.summary,
                    steps: first.len() as u64,
                    unbounded,
                    flagged,
                });
            }
        }
        if runs.is_empty() {
            continue;
        }
        for (runs, kind) in per_method.iter().zip(candidates.iter().copied()) {
            rows.push(pooled(*source, kind, runs));
        }
    }
    let sources: Vec<DataSource> = crate::distinct::first_appearance(rows.iter().map(|r| r.source));
    let chosen = choose(&rows, &sources);
    let held_out = held_out(&rows, &sources);
    Ok(LiveDefault {
        rows,
        sources,
        chosen,
        held_out,
    })
}

/// The rule of the module docs over measured rows.
fn choose(rows: &[LiveDefaultRow], sources: &[DataSource]) -> Option<MethodKind> {
    let row = |s: DataSource, m: MethodKind| rows.iter().find(|r| r.source == s && r.method == m);
    let eligible: Vec<MethodKind> = candidates()
        .into_iter()
        .filter(|&m| {
            sources
                .iter()
                .all(|&s| row(s, m).is_some_and(|r| r.eligible))
        })
        .collect();
    let narrowest = |s: DataSource| {
        eligible
            .iter()
            .filter_map(|&m| row(s, m).map(|r| r.mean_interval_size))
            .fold(f64::INFINITY, f64::min)
    };
    let relative = |m: MethodKind| {
        sources
            .iter()
            .filter_map(|&s| row(s, m).map(|r| r.mean_interval_size / narrowest(s)))
            .sum::<f64>()
            / sources.len().max(1) as f64
    };
    eligible
        .iter()
        .copied()
        .min_by(|&a, &b| relative(a).total_cmp(&relative(b)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(
        source: DataSource,
        method: MethodKind,
        unb: u64,
        cov: f64,
        width: f64,
    ) -> LiveDefaultRow {
        LiveDefaultRow {
            source,
            method,
            runs: 1,
            steps: 100,
            startup_steps: 20,
            startup_unbounded: unb,
            startup_flagged: 0,
            coverage: cov,
            mean_interval_size: width,
            unbounded: unb,
            eligible: unb == 0 && cov >= 1.0 - DEFAULT_ALPHA - COVERAGE_SLACK,
        }
    }

    #[test]
    fn the_rule_wants_bounded_starts_enough_coverage_then_narrow_intervals() {
        use DataSource::{Authors, Simulated};
        use MethodKind::{Acqr, PersistentPid, Pid};
        let sources = [Simulated, Authors];
        // Exact ACQR: narrowest but unbounded at the start; PID: bounded
        // but under-covers on the authors' data; persistent PID wins.
        let rows = [
            row(Simulated, Acqr, 9, 0.9, 0.5),
            row(Authors, Acqr, 9, 0.9, 0.5),
            row(Simulated, Pid, 0, 0.9, 0.8),
            row(Authors, Pid, 0, 0.7, 0.8),
            row(Simulated, PersistentPid, 0, 0.88, 1.0),
            row(Authors, PersistentPid, 0, 0.9, 1.0),
        ];
        assert_eq!(choose(&rows, &sources), Some(PersistentPid));
        // Without the authors' data, PID is eligible and narrower.
        let ours: Vec<LiveDefaultRow> = rows
            .iter()
            .filter(|r| r.source == Simulated)
            .cloned()
            .collect();
        assert_eq!(choose(&ours, &[Simulated]), Some(Pid));
        // Nothing eligible: no choice.
        assert_eq!(choose(&rows[..2], &sources), None);
        // Leave one data set out: chosen on the simulators alone (PID), it is
        // not eligible on the authors' data; chosen on theirs alone
        // (persistent PID, PID under-covers there), it is on ours.
        let h = held_out(&rows, &sources);
        assert_eq!(h.len(), 2);
        assert_eq!((h[1].scored_on, h[1].chosen), (Authors, Some(Pid)));
        assert!(!h[1].eligible_there);
        assert_eq!(h[1].coverage_there, Some(0.7));
        assert_eq!(h[1].best_there, Some(PersistentPid));
        assert_eq!(
            (h[0].scored_on, h[0].chosen),
            (Simulated, Some(PersistentPid))
        );
        assert!(h[0].eligible_there);
        assert_eq!(h[0].relative_size_there, Some(1.0 / 0.8));
        assert!(held_out(&ours, &[Simulated]).is_empty());
    }
}
