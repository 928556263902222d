//! The report's section "Calibrating on a fraction of the labels": the
//! guarantee in words, the targets judged, and each group of runs per policy
//! and method.

use conformal::MethodKind;

use super::{Block, Table};
use crate::fewer_labels::{
    COVERAGE_BAND, COVERAGE_TOLERANCE, FLAGS_KEPT, FewerLabels, GROUPS, METHODS, TARGET_POLICY,
    UNCERTAINTY_POLICY, in_group, policies, pooled_of,
};
use crate::results::Results;

fn pct(x: f64) -> String {
    if x.is_nan() {
        "-".into()
    } else {
        format!("{:.1} %", 100.0 * x)
    }
}

fn size(x: f64) -> String {
    if !x.is_finite() {
        "-".into()
    } else if x.abs() >= 1e4 {
        format!("{x:.1e}")
    } else {
        format!("{x:.4}")
    }
}

/// The section's blocks (none when the experiment has no rows).
pub(super) fn blocks(results: &Results) -> Vec<Block<'static>> {
    let f = &results.fewer_labels;
    if f.rows.is_empty() {
        return Vec::new();
    }
    let mut b = vec![
        Block::H2("Calibrating on a fraction of the labels".into()),
        Block::Para(format!(
            "The paper needs the person's intended action after every step and names relaxing that as future work. Here a query \
             policy gives each step the probability p_t of asking, from the past and the current interval only, and the step is \
             asked when a seeded draw falls below it; ACQR, PID and IQT weight each labelled step's update by 1/p_t and learn \
             nothing from the others. What the guarantee says: while every p_t >= p_min > 0 (always, random, uncertainty, budget), \
             the long-run miscoverage over all steps, asked or not, is within the method's bound in expectation over the draws; the \
             bound grows like 1/p_min, and it says nothing about a short run. What it does not say: flagged asks only when \
             U_t > beta (p_t = 0 elsewhere), never sees the misses of the steps it does not flag, and is outside the guarantee. \
             Every run here is replayed over {} label seeds; coverage is over every step (the recordings know every intended \
             action). budget:B,100 asks where U_t is large ({}), random:P at a fixed rate. The policies' parameters were fixed \
             before any run on the authors' data (budget's shape 3 and gain 0.2 so that its asked fraction settles on the budget \
             on synthetic sequences, checked on the simulators; uncertainty:0.1,1 as the issue gives it); nothing is tuned on H1-H4.",
            f.label_seeds,
            "p_t = min(1, m_t (1 + 3 min(1, U_t/beta))), m_t adapted so the asked fraction stays at B %"
        )),
    ];
    b.extend(targets_table(f).map(Block::Table));
    for group in GROUPS {
        b.extend(group_table(f, group).map(Block::Table));
    }
    b
}

fn targets_table(f: &FewerLabels) -> Option<Table> {
    if f.targets.is_empty() {
        return None;
    }
    let verdict = |ok: bool| if ok { "holds" } else { "DOES NOT HOLD" };
    let rows = f
        .targets
        .iter()
        .map(|t| {
            let outside = if t.runs_outside.is_empty() {
                "none".to_string()
            } else {
                t.runs_outside
                    .iter()
                    .map(|(k, c)| {
                        let every = f
                            .rows
                            .iter()
                            .find(|r| {
                                r.method == t.method
                                    && r.policy == "always"
                                    && in_group(GROUPS[0], r)
                                    && r.key.to_string() == *k
                            })
                            .map_or(f64::NAN, |r| r.coverage.mean);
                        format!("{k} {c:.3} (every step {every:.3})")
                    })
                    .collect::<Vec<_>>()
                    .join("; ")
            };
            vec![
                t.method.to_string(),
                format!(
                    "{}: {:.3} vs every step {:.3} (off by {:+.3}); flagged-only {:.3}",
                    verdict(t.a_holds),
                    t.human_coverage_budget,
                    t.human_coverage_every_step,
                    t.human_coverage_budget - t.human_coverage_every_step,
                    t.human_coverage_flagged
                ),
                format!("{}: outside: {outside}", verdict(t.b_holds)),
                format!("{}: {}", verdict(t.c_holds), pct(t.flags_kept)),
                pct(t.label_fraction),
            ]
        })
        .collect();
    Some(Table {
        caption: format!("Fewer labels: the targets under {TARGET_POLICY}, on the authors' data"),
        header: [
            "Method",
            &format!("(a) pooled H1-H4 coverage within {COVERAGE_TOLERANCE} of every-step"),
            &format!(
                "(b) every Alice/Bob run in [{}, {}]",
                COVERAGE_BAND.0, COVERAGE_BAND.1
            ),
            &format!("(c) every-step flags still raised (>= {})", pct(FLAGS_KEPT)),
            "Labels used",
        ]
        .map(String::from)
        .to_vec(),
        rows,
        note: format!(
            "Means over {} label seeds. (a) pools H1-H4 on both goals (the flagged-only policy beside it: it never sees the misses it does \
             not flag, so its coverage falls far below the every-step run's); (b) lists the runs outside the band with the same \
             method's every-step coverage, which is sometimes outside it too; (c) pools every run of the authors' data.",
            f.label_seeds
        ),
    })
}

fn group_table(f: &FewerLabels, group: &'static str) -> Option<Table> {
    let methods: Vec<MethodKind> = METHODS
        .iter()
        .copied()
        .filter(|m| pooled_of(f, group, *m, "always").is_some())
        .collect();
    if methods.is_empty() {
        return None;
    }
    let mut header = vec!["Policy".to_string(), "Labels used".to_string()];
    for m in &methods {
        header.extend([
            format!("{m} coverage (sd)"),
            format!("{m} size"),
            format!("{m} flags kept"),
        ]);
    }
    let mut rows = Vec::new();
    let mut n_runs = 0;
    for (policy, _) in policies() {
        let name = policy.to_string();
        let Some(first) = pooled_of(f, group, methods[0], &name) else {
            continue;
        };
        n_runs = first.n_runs;
        let mut row = vec![
            if policy.within_guarantee() {
                name.clone()
            } else {
                format!("{name} (outside the guarantee)")
            },
            pct(first.label_fraction.mean),
        ];
        for m in &methods {
            match pooled_of(f, group, *m, &name) {
                Some(p) => row.extend([
                    format!("{:.3} ({:.3})", p.coverage.mean, p.coverage.sd),
                    size(p.mean_interval_size),
                    pct(p.flags_kept.mean),
                ]),
                None => row.extend(["-".into(), "-".into(), "-".into()]),
            }
        }
        rows.push(row);
    }
    Some(Table {
        caption: format!("Fewer labels: {group}"),
        header,
        rows,
        note: format!(
            "{n_runs} runs pooled (coverage weighted by steps), mean (sd) over {} label seeds. Size: the mean interval size over bounded \
             steps, the runs' means weighted by steps; a weighted update of 1/p_t makes PID's log-scale quantile jump at small budgets, \
             and one such run can carry the mean. Flags kept: of the steps the every-step run flags, the fraction this run flags too. \
             {UNCERTAINTY_POLICY} and flagged are not held to a budget: their labels used are what they asked.",
            f.label_seeds
        ),
    })
}

/// The labelling each budget saves at the paper's per-query costs: seconds
/// per 100 steps, from the fraction of steps the policy asked on the human
/// labels (or the simulators without the authors' data).
pub(super) fn seconds_saved(f: &FewerLabels, seconds_per_query: f64) -> Vec<String> {
    saved_policies()
        .iter()
        .map(|q| {
            let p = pooled_of(f, GROUPS[1], MethodKind::Acqr, q)
                .or_else(|| pooled_of(f, GROUPS[2], MethodKind::Acqr, q));
            p.map_or("-".into(), |p| {
                format!(
                    "{:.0}",
                    (1.0 - p.label_fraction.mean) * 100.0 * seconds_per_query
                )
            })
        })
        .collect()
}

/// The policies whose savings the Labeling Cost table shows.
pub(super) fn saved_policies() -> [&'static str; 7] {
    [
        "budget:5,100",
        "budget:10,100",
        "budget:25,100",
        "budget:50,100",
        "random:0.25",
        UNCERTAINTY_POLICY,
        "flagged",
    ]
}
