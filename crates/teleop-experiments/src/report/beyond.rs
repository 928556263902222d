//! Beyond the paper: what each trajectory's user lives through, persistent
//! PID scored out of sample, the pooled GridWorld networks, and every
//! calibrator side by side.

use super::Table;
use crate::compare::{CompareMetrics, CompareRow, pool};
use crate::distinct::first_appearance;
use conformal::MethodKind;

use crate::order_stats::{median, quantile};
use crate::reproduce::loso::Loso;
use crate::results::{Results, RunResult};

/// A GridWorld network whose mean interval exceeds this many times the
/// median network's is reported as collapsed.
const COLLAPSE_FACTOR: f64 = 5.0;

pub(super) type RowFilter<'a> = (&'a str, &'a dyn Fn(&CompareRow) -> bool);

/// One row per group and method (methods in order of first appearance),
/// built by `row` from the method's pooled metrics; `None` for no rows.
fn pooled_rows(
    rows: &[CompareRow],
    groups: &[RowFilter<'_>],
    row: impl Fn(&str, MethodKind, &CompareMetrics) -> Vec<String>,
) -> Option<Vec<Vec<String>>> {
    if rows.is_empty() {
        return None;
    }
    let methods = first_appearance(rows.iter().map(|r| r.method));
    let mut out = Vec::new();
    for (group, keep) in groups {
        for &m in &methods {
            if let Some(p) = pool(rows, m, keep) {
                out.push(row(group, m, &p.metrics));
            }
        }
    }
    Some(out)
}

pub(super) fn trajectory_coverage_table(
    rows: &[CompareRow],
    caption: &str,
    groups: &[RowFilter<'_>],
) -> Option<Table> {
    let out = pooled_rows(rows, groups, |group, m, p| {
        let v = &p.trajectory_coverage;
        let f = |x: Option<f64>| x.map_or("-".into(), |x| format!("{x:.3}"));
        let below = v.iter().filter(|c| **c < 0.8).count();
        vec![
            group.to_string(),
            m.to_string(),
            v.len().to_string(),
            f(quantile(v, 0.0)),
            f(quantile(v, 0.1)),
            f(median(v)),
            f(quantile(v, 0.9)),
            format!("{:.0}%", 100.0 * below as f64 / v.len().max(1) as f64),
        ]
    })?;
    Some(Table {
        caption: caption.into(),
        header: ["Runs", "Method", "Trajectories", "Min", "10th percentile", "Median", "90th percentile", "Below 0.8"]
            .map(String::from)
            .to_vec(),
        rows: out,
        note: "Coverage of each trajectory on its own. The guarantee of adaptive conformal prediction is long-run; a user lives each \
               trajectory, and a method can meet the target on average while leaving some trajectories far below it."
            .into(),
    })
}

pub(super) fn loso_table(loso: &Loso) -> Table {
    let m = |x: &CompareMetrics| format!("{:.3} (width {:.4})", x.coverage, x.mean_interval_size);
    let mut rows: Vec<Vec<String>> = loso
        .rows
        .iter()
        .map(|r| {
            vec![
                r.scheme.to_string(),
                r.chosen.to_string(),
                format!("{:.3}", r.training_coverage),
                m(&r.held_out),
                m(&r.in_sample),
            ]
        })
        .collect();
    if let (Some(h), Some(i)) = (&loso.pooled_held_out, &loso.pooled_in_sample) {
        rows.push(vec!["all four".into(), "-".into(), "-".into(), m(h), m(i)]);
    }
    Table {
        caption: "Leave one scheme out: persistent-pid on the authors' human labels".into(),
        header: [
            "Held-out scheme",
            "Setting chosen on the other three",
            "Its coverage there",
            "Held-out coverage",
            "Defaults, in-sample",
        ]
        .map(String::from)
        .to_vec(),
        rows,
        note: format!(
            "persistent-pid's defaults were chosen after seeing these labels, so their number here is in-sample. For each of H1-H4, the \
             setting closest to 0.9 coverage (then narrowest) among {} candidates (learning rate x window x log-scores x scorecaster, the \
             grid the defaults came from) is chosen on the other three schemes (both goals) and scored on the held-out one.",
            loso.n_candidates
        ),
    }
}

/// The pooled GridWorld runs: coverage per network, median and mean
/// length, and the networks whose intervals blow up.
pub(super) fn pooled_networks_table(results: &Results) -> Option<Table> {
    let pooled: Vec<&RunResult> = results
        .runs
        .iter()
        .filter(|r| !r.per_network.is_empty())
        .collect();
    if pooled.is_empty() {
        return None;
    }
    let rows = pooled
        .iter()
        .map(|r| {
            let sizes: Vec<f64> = r.per_network.iter().map(|n| n.mean_interval_size).collect();
            let covs: Vec<f64> = r.per_network.iter().map(|n| n.coverage).collect();
            let med = median(&sizes).unwrap_or(f64::NAN);
            let collapsed: Vec<_> = r
                .per_network
                .iter()
                .filter(|n| n.mean_interval_size > COLLAPSE_FACTOR * med)
                .collect();
            let lambdas = |keep: &dyn Fn(f64) -> bool| {
                let l: Vec<f64> = r
                    .per_network
                    .iter()
                    .filter(|n| keep(n.mean_interval_size))
                    .filter_map(|n| n.mean_lambda)
                    .collect();
                median(&l)
            };
            let explain = if collapsed.is_empty() {
                format!("none (every network within {COLLAPSE_FACTOR}x of the median)")
            } else {
                let largest = collapsed
                    .iter()
                    .map(|n| n.mean_interval_size)
                    .fold(f64::NAN, f64::max);
                let n = format!("{} of {}: lengths up to {largest:.3}", collapsed.len(), r.per_network.len());
                match (
                    lambdas(&|s| s > COLLAPSE_FACTOR * med),
                    lambdas(&|s| s <= COLLAPSE_FACTOR * med),
                ) {
                    (Some(lc), Some(lo)) if lc > 2.0 * lo => format!(
                        "{n}; their median mean lambda_t is {lc:.2} against {lo:.2} for the others: their quantile heads are far \
                         too narrow for this user's path, so the multiplicative lambda_t grows until it covers the misses, and these \
                         few networks carry the mean"
                    ),
                    (Some(lc), Some(lo)) => format!(
                        "{n}; their median mean lambda_t is {lc:.2} against {lo:.2} for the others: calibration does not widen \
                         them, their own quantile intervals are wide on this user's path (the networks disagree there)"
                    ),
                    _ => format!("{n} (the method has no lambda_t to show why)"),
                }
            };
            vec![
                format!("{} {}", r.setting(), r.user),
                r.method.to_string(),
                r.per_network.len().to_string(),
                format!(
                    "{:.3} (networks {:.3} to {:.3})",
                    r.report.summary.coverage,
                    covs.iter().copied().fold(f64::INFINITY, f64::min),
                    covs.iter().copied().fold(f64::NEG_INFINITY, f64::max)
                ),
                format!("{med:.3}"),
                format!("{:.3}", r.report.summary.mean_interval_size),
                explain,
            ]
        })
        .collect();
    Some(Table {
        caption: "Pooled GridWorld networks".into(),
        header: ["Run", "Method", "Networks", "Coverage (pooled; range over networks)", "Median length", "Mean length", "Networks over 5x the median length"]
            .map(String::from)
            .to_vec(),
        rows,
        note: "GridWorld rows pool independently trained controllers replaying the same user steps. The mean interval length of a pool \
               can be carried by a few networks whose intervals blow up; the median is what a typical network does."
            .into(),
    })
}

pub(super) fn comparison_table(
    rows: &[CompareRow],
    caption: &str,
    groups: &[RowFilter<'_>],
) -> Option<Table> {
    let out = pooled_rows(rows, groups, |group, m, p| {
        vec![
            group.to_string(),
            m.to_string(),
            p.n_steps.to_string(),
            format!("{:.3}", p.coverage),
            format!("{:.4}", p.mean_interval_size),
            p.longest_miss_streak.to_string(),
            format!("{:.1}%", 100.0 * p.fraction_flagged),
            format!("{:.1}% ({})", 100.0 * p.fraction_unbounded, p.n_unbounded),
        ]
    })?;
    Some(Table {
        caption: caption.into(),
        header: ["Runs", "Method", "Steps", "Coverage", "Mean width", "Longest miss streak", "Flagged", "Unbounded (steps)"]
            .map(String::from)
            .to_vec(),
        rows: out,
        note: "Pooled over the runs of each group. acqr-paper is the published loop; the others have exact semantics. The persistent-* methods keep \
               their state across the trajectories of a user (and, on the human labels, start from the model's scores on another user's data). \
               Width is the mean over bounded steps; unbounded intervals (the exact calibrators' answer when they cannot bound the action) are counted apart."
            .into(),
    })
}

/// The live default's measurement: every candidate's cold start per data set.
pub(super) fn live_default_table(l: &crate::live_default::LiveDefault) -> Option<Table> {
    use crate::live_default::{COVERAGE_SLACK, STARTUP_STEPS};
    if l.rows.is_empty() {
        return None;
    }
    let rows = l
        .rows
        .iter()
        .map(|r| {
            vec![
                r.source.to_string(),
                r.method.to_string(),
                r.runs.to_string(),
                format!("{} / {}", r.startup_unbounded, r.startup_steps),
                format!("{} / {}", r.startup_flagged, r.startup_steps),
                format!("{:.3}", r.coverage),
                format!("{:.4}", r.mean_interval_size),
                format!("{} / {}", r.unbounded, r.steps),
                if l.chosen == Some(r.method) {
                    "chosen".into()
                } else if r.eligible {
                    "yes".into()
                } else {
                    "no".into()
                },
            ]
        })
        .collect();
    let verdict = match l.chosen {
        Some(m) => format!("The rule picks {m}."),
        None => "No candidate meets the rule on every data set.".into(),
    };
    let sources: Vec<String> = l.sources.iter().map(ToString::to_string).collect();
    let name = |m: Option<MethodKind>| m.map_or("nothing".to_string(), |m| m.to_string());
    let held_out = l
        .held_out
        .iter()
        .map(|h| {
            let others: Vec<String> = l
                .sources
                .iter()
                .filter(|&&s| s != h.scored_on)
                .map(ToString::to_string)
                .collect();
            let score = match (h.coverage_there, h.relative_size_there) {
                (Some(c), Some(r)) => format!(
                    "; scored on {} it is {} there, coverage {c:.3}, {r:.2}x the narrowest eligible interval",
                    h.scored_on,
                    if h.eligible_there { "eligible" } else { "not eligible" }
                ),
                (Some(c), None) => format!(
                    "; scored on {} it is not eligible there, coverage {c:.3}",
                    h.scored_on
                ),
                _ => String::new(),
            };
            format!(
                "chosen on {} alone the rule picks {}{score} (on {} alone it would pick {})",
                others.join(" and "),
                name(h.chosen),
                h.scored_on,
                name(h.best_there)
            )
        })
        .collect::<Vec<_>>();
    let held_out = if held_out.is_empty() {
        String::new()
    } else {
        format!(
            " Leave one data set out, so the data a choice is scored on did not choose it: {}. The live server ships {}.",
            held_out.join("; "),
            teleop_session::LIVE_DEFAULT_METHOD
        )
    };
    Some(Table {
        caption: "The method a live session starts with (the web UI's default), from cold starts"
            .into(),
        header: [
            "Data",
            "Method",
            "Runs",
            &format!("Unbounded, first {STARTUP_STEPS} steps"),
            &format!("Flagged, first {STARTUP_STEPS} steps"),
            "Coverage",
            "Mean interval size",
            "Unbounded, all steps",
            "Eligible",
        ]
        .map(String::from)
        .to_vec(),
        rows,
        note: format!(
            "Each run replayed without a warm start (a new user has no scores of their own), on {}. Eligible: every one of \
             the first {STARTUP_STEPS} steps of every run bounded, and pooled coverage at least {:.2} on each data set; \
             the eligible method with the smallest mean interval size, relative to the narrowest per data set, is \
             chosen. {verdict}{held_out}",
            sources.join(" and "),
            1.0 - conformal::DEFAULT_ALPHA - COVERAGE_SLACK,
        ),
    })
}
