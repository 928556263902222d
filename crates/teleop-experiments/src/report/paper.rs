//! The counterparts of the paper's tables, under its captions, with the
//! paper's value beside ours where it printed one.

use anyhow::Result;
use conformal::MethodKind;

use super::Table;
use crate::distinct::first_appearance;
use crate::error_test::ErrorTest;
use crate::keys::{Context, DataSource, Env, Who};
use crate::order_stats::median;
use crate::paper_tables::paper_labeling_cost;
use crate::results::{BetaSource, ConformanceRow, Results, RunResult};

/// The captions of the paper's tables that the report reproduces, in order.
pub const PAPER_TABLES: [&str; 6] = [
    "Latent Preferences: Coverage and Interval Size for D_calib^A",
    "Latent Preferences: Coverage and Interval Size for D_calib^B",
    "Low-Control Precision: Coverage and Interval Size for D_calib^A",
    "Prediction Error in Contexts with Uncertainty Induced by Latent Preferences",
    "Prediction Error in Contexts with Uncertainty Induced by Low-Precision",
    "Labeling Cost",
];

/// The rows of the paper's coverage tables: its ACQR, ensemble and QR, then
/// our exact ACQR.
const COVERAGE_ROWS: [(MethodKind, &str); 4] = [
    (MethodKind::AcqrPaper, "ACQR"),
    (MethodKind::Qr, "Ensemble"),
    (MethodKind::QrPaper, "QR"),
    (MethodKind::Acqr, "ACQR, exact ACI (ours)"),
];

fn coverage_cell(r: &RunResult) -> String {
    let ours = r.report.summary.coverage;
    match &r.paper {
        Some(p) => format!("{ours:.3} ({})", p.coverage),
        None => format!("{ours:.3}"),
    }
}

/// The length cell: for the ensemble our 1-sigma half-width (the paper's
/// measure) beside the paper's, with our full 2-sigma width after it; for a
/// pooled setting the median over networks and the pooled mean.
fn length_cell(r: &RunResult) -> String {
    let s = &r.report.summary;
    let paper = r
        .paper
        .as_ref()
        .map(|p| format!(" ({})", p.length))
        .unwrap_or_default();
    if r.method == MethodKind::Qr {
        // The ensemble's interval is mean -+ 1 sigma: half its width is sigma.
        return format!(
            "{:.3}{paper}; 2-sigma width {:.3}",
            s.mean_interval_size / 2.0,
            s.mean_interval_size
        );
    }
    let sizes: Vec<f64> = r.per_network.iter().map(|n| n.mean_interval_size).collect();
    match median(&sizes) {
        Some(m) => format!("median {m:.3}, mean {:.3}{paper}", s.mean_interval_size),
        None => format!("{:.3}{paper}", s.mean_interval_size),
    }
}

pub(super) fn coverage_table(
    results: &Results,
    context: Context,
    user: Who,
    caption: &str,
) -> Table {
    let envs = [Env::GridWorld, Env::Goal, Env::Cup];
    let find = |env: Env, method: MethodKind| {
        results
            .runs
            .iter()
            .find(|r| r.env == env && r.context == context && r.user == user && r.method == method)
    };
    let mut rows = Vec::new();
    for (method, name) in COVERAGE_ROWS {
        let mut row = vec![name.to_string()];
        row.extend(
            envs.iter()
                .map(|&e| find(e, method).map_or("-".into(), coverage_cell)),
        );
        row.extend(
            envs.iter()
                .map(|&e| find(e, method).map_or("-".into(), length_cell)),
        );
        rows.push(row);
    }
    Table {
        caption: caption.into(),
        header: ["Algorithm", "Coverage Grid", "Coverage Goal", "Coverage Cup", "Length Grid", "Length Goal", "Length Cup"]
            .map(String::from)
            .to_vec(),
        rows,
        note: "Ours on the simulators, the paper's value in parentheses. ACQR is the paper's algorithm (its published loop); the last row is our exact \
               Gibbs-Candes calibrator, whose unbounded first steps per trajectory count as covered. Interval length is the mean over dimensions of upper - lower \
               over bounded steps (eq. 13). The ensemble's length is given as the paper measures it, the mean 1-sigma half-width (its interval is \
               mean -+ 1 sigma), followed by our full 2-sigma width. GridWorld rows pool networks: their length is the median over networks and the \
               pooled mean (see \"Pooled GridWorld networks\" for any network whose intervals blow up)."
            .into(),
    }
}

/// `0.0123 (0.0045)`, or `no flagged steps` for an empty group.
fn mean_std(mean: f64, std: f64, n: u64) -> String {
    if n == 0 || mean.is_nan() {
        "no flagged steps".into()
    } else {
        format!("{mean:.4} ({std:.4})")
    }
}

/// `0.0137 (0.0045) 151 vs 0.0063 (0.0015) 2042`: the error moments over
/// the distinct steps the tests count.
fn distinct_moments(t: &ErrorTest) -> String {
    match &t.moments {
        Some([f, u]) => format!(
            "{:.4} ({}) {} vs {:.4} ({}) {}",
            f.mean,
            f.sd_text(),
            f.n,
            u.mean,
            u.sd_text(),
            u.n
        ),
        None => "-".into(),
    }
}

/// Student's and Welch's cells of an error test.
fn test_cells(t: Option<&ErrorTest>) -> [String; 2] {
    let Some(t) = t else {
        return ["-".into(), "-".into()];
    };
    let why = t.why_untested().unwrap_or_default();
    let cell = |r: &Option<crate::error_test::ReplicateTest>| {
        r.as_ref()
            .map_or_else(|| format!("no test: {why}"), |r| r.describe())
    };
    [cell(&t.student), cell(&t.welch)]
}

pub(super) fn error_table(results: &Results, context: Context, caption: &str) -> Result<Table> {
    let mut rows = Vec::new();
    let acqr = |r: &&RunResult| r.context == context && r.method == MethodKind::AcqrPaper;
    let paper_runs: Vec<&RunResult> = results.runs.iter().filter(acqr).collect();
    for r in &paper_runs {
        let same = |x: &&RunResult| x.env == r.env && x.user == r.user;
        let derived = results.runs_at_derived_beta.iter().filter(acqr).find(same);
        for run in std::iter::once(*r).chain(derived) {
            let s = &run.report.summary;
            let [student, welch] = test_cells(Some(&run.error_test));
            let paper = if run.beta_source == BetaSource::Paper {
                run.paper_error()?.map_or("-".into(), |p| {
                    format!(
                        "beta {}: {} ({}) vs {} ({}), t({}) = {}, p {}{}",
                        p.beta,
                        p.uncertain.0,
                        p.uncertain.1,
                        p.certain.0,
                        p.certain.1,
                        p.df,
                        p.t,
                        p.p,
                        if p.beta.value != run.report.beta {
                            format!(
                                " (the paper prints beta {} where its runs used {})",
                                p.beta, run.report.beta
                            )
                        } else {
                            String::new()
                        }
                    )
                })
            } else {
                "-".into()
            };
            rows.push(vec![
                run.env.to_string(),
                run.user.to_string(),
                format!("{} {:.4}", run.beta_source, run.report.beta),
                mean_std(
                    s.mean_prediction_error_at_uncertain_states,
                    s.std_prediction_error_at_uncertain_states,
                    s.n_flagged,
                ),
                mean_std(
                    s.mean_prediction_error_at_certain_states,
                    s.std_prediction_error_at_certain_states,
                    s.n_steps - s.n_flagged,
                ),
                format!(
                    "{:.1}%",
                    100.0 * s.n_flagged as f64 / s.n_steps.max(1) as f64
                ),
                distinct_moments(&run.error_test),
                student,
                welch,
                paper,
            ]);
        }
    }
    Ok(Table {
        caption: caption.into(),
        header: ["Environment", "Target user", "beta", "Error at uncertain inputs: mean (std)", "Error at certain inputs", "Flagged", "The tests' unit, distinct steps: flagged vs unflagged, mean (SD) n", "T-test (Student)", "T-test (Welch)", "Paper"]
            .map(String::from)
            .to_vec(),
        rows,
        note: "Prediction error ||a_hat - a||_2 at steps flagged by the monitor (U > beta) against the others, the paper's ACQR on the simulators, \
               at the paper's beta and at the beta derived from the controller's held-out training-population data. Tests are two-sided \
               two-sample t-tests, Student's (pooled variance, as the paper's numbers were computed) and Welch's (the test its text names), with \
               one sample per distinct user step (a step that recurs verbatim, as a GridWorld user's 42 cells do on each of 18 \
               trajectories, counts once, flagged if most of its occurrences were): a pooled GridWorld row tests each network on its \
               own and reports the median network's test, the range of t over the networks and the share with p < 0.001, so no df \
               exceeds the distinct steps. The first two means and standard deviations are over every step, as the paper's; the column before the tests gives them \
               over the distinct steps the tests count (of the median network, on a pooled row). The paper prints beta 1 for GridWorld under \
               latent preferences where its runs (and ours) used 1.5."
            .into(),
    })
}

pub(super) fn labeling_cost_table(results: &Results) -> Result<Table> {
    let [.., caption] = PAPER_TABLES;
    let mut rows: Vec<Vec<String>> = paper_labeling_cost()?
        .iter()
        .map(|c| {
            let mut row = vec![
                c.operator.to_uppercase(),
                format!("{}", c.seconds_per_query),
                "-".into(),
            ];
            row.extend(super::labels::seconds_saved(
                &results.fewer_labels,
                c.seconds_per_query.value,
            ));
            row
        })
        .collect();
    let saved = super::labels::saved_policies().len();
    if results.labeling_cost.is_empty() {
        rows.push(vec![
            "ours".into(),
            "-".into(),
            "not measured (no per-query timings: pass --labels DIR, the web UI's labels folder)"
                .into(),
        ]);
        rows.last_mut()
            .into_iter()
            .for_each(|r| r.extend(std::iter::repeat_n("-".to_string(), saved)));
    }
    for p in &results.labeling_cost {
        let mut row = vec![
            p.person.clone(),
            "-".into(),
            format!(
                "{:.1} (median {:.1}, {} queries)",
                p.seconds_per_query, p.median_seconds, p.queries
            ),
        ];
        row.extend(super::labels::seconds_saved(
            &results.fewer_labels,
            p.seconds_per_query,
        ));
        rows.push(row);
    }
    let mut header: Vec<String> = [
        "Human operator",
        "Paper: avg. query respond time (s)",
        "Ours: avg. seconds per query",
    ]
    .map(String::from)
    .to_vec();
    header.extend(
        super::labels::saved_policies()
            .iter()
            .map(|q| format!("Saved per 100 steps, {q} (s)")),
    );
    Ok(Table {
        caption: caption.into(),
        header,
        rows,
        note: "The paper's operators H2-H4 timed whole annotation sessions (interface loading included) over the 35 + 100 steps of the two \
               calibration trajectories. Ours are the web UI's label mode: seconds from showing a motion to the click, per query, read from \
               the labels folder's *-cost.csv files. Saved: the seconds of labelling a policy saves per 100 steps at that person's cost \
               per query, (1 - labels used) x 100 x seconds, with the labels ACQR's budget runs used on H1-H4 (see \"Calibrating on a \
               fraction of the labels\"; the simulators' when the authors' data is absent)."
            .into(),
    })
}

pub(super) fn thresholds_table(results: &Results) -> Option<Table> {
    if results.betas.is_empty() {
        return None;
    }
    let flagged = |b: &crate::results::DerivedBeta, runs: &[RunResult], who: Who| {
        runs.iter()
            .find(|r| {
                r.env == b.env
                    && r.context == b.context
                    && r.user == who
                    && r.method == MethodKind::AcqrPaper
            })
            .map_or("-".into(), |r| {
                let s = &r.report.summary;
                format!(
                    "{:.1}%",
                    100.0 * s.n_flagged as f64 / s.n_steps.max(1) as f64
                )
            })
    };
    let rows = results
        .betas
        .iter()
        .map(|b| {
            let users = |runs: &[RunResult]| {
                [Who::Alice, Who::Bob]
                    .map(|w| flagged(b, runs, w))
                    .join(" / ")
            };
            vec![
                crate::keys::setting_label(b.env, b.context),
                format!("{}", b.paper),
                if b.per_network.is_empty() {
                    format!("{:.4}", b.derived)
                } else {
                    let lo = b.per_network.iter().copied().fold(f64::INFINITY, f64::min);
                    let hi = b
                        .per_network
                        .iter()
                        .copied()
                        .fold(f64::NEG_INFINITY, f64::max);
                    format!(
                        "{:.4} (median of {} networks' own, {lo:.4} to {hi:.4})",
                        b.derived,
                        b.per_network.len()
                    )
                },
                format!(
                    "{} steps ({} trajectories)",
                    b.held_out_steps, b.held_out_trajectories
                ),
                b.interval.map_or("- (one trajectory)".into(), |(lo, hi)| {
                    format!("{lo:.4} to {hi:.4} ({} resamples)", b.resamples)
                }),
                users(&results.runs),
                users(&results.runs_at_derived_beta),
            ]
        })
        .collect();
    Some(Table {
        caption: "Monitor thresholds: the paper's beta and the beta derived from our controllers"
            .into(),
        header: [
            "Setting",
            "Paper's beta",
            "Derived beta",
            "Held-out training-population data",
            "Derived beta: 95 % bootstrap interval over the held-out trajectories",
            "Flagged at the paper's beta (Alice / Bob)",
            "Flagged at the derived beta (Alice / Bob)",
        ]
        .map(String::from)
        .to_vec(),
        rows,
        note: format!(
            "The derived beta is the {} quantile of U_t when the paper's ACQR calibrates our controllers on a fresh draw of the \
             setting's training population (never the target users); a pooled GridWorld network gets its own, from its own U_t. Our converged intervals are narrower than the authors', so at \
             the paper's beta the monitor can stay silent for an in-distribution user; every finding that depends on beta is judged \
             at both. The level is ours (the paper gives none): a monitor that flags about 1 step \
             in 20 of an in-distribution user, the false-alarm rate of a test at the 5 % level. The interval resamples the held-out \
             trajectories with replacement (the trajectory is the unit: steps within one are autocorrelated) and takes the 2.5 % and \
             97.5 % quantiles of the derived beta; with a handful of trajectories it is wide, which is what it should say.",
            crate::results::DERIVED_BETA_QUANTILE
        ),
    })
}

pub(super) fn scheme_table(results: &Results, source: DataSource, caption: &str) -> Option<Table> {
    let rows: Vec<_> = results
        .schemes
        .iter()
        .filter(|s| s.source == source)
        .collect();
    if rows.is_empty() {
        return None;
    }
    let methods = first_appearance(rows.iter().map(|r| r.method));
    let derived = rows.iter().find_map(|r| r.derived_beta);
    let mut header = vec![
        "Scheme".to_string(),
        "Goal".into(),
        "Steps".into(),
        "beta".into(),
    ];
    header.extend(methods.iter().map(|m| format!("coverage {m}")));
    header.push("flagged (acqr-paper)".into());
    if let Some(b) = derived {
        header.push(format!("flagged (acqr-paper) at the derived beta {b:.4}"));
    }
    header.push("unbounded (acqr)".into());
    let mut out = Vec::new();
    for (scheme, fitted, goal) in
        first_appearance(rows.iter().map(|r| (r.scheme, r.fitted, r.goal)))
    {
        let of = |m: MethodKind| {
            rows.iter().find(|r| {
                r.scheme == scheme && r.fitted == fitted && r.goal == goal && r.method == m
            })
        };
        let first = of(methods[0]);
        let mut row = vec![
            scheme.name_fitted(fitted).to_string(),
            goal.label().to_string(),
            first.map_or("-".into(), |r| r.n_steps.to_string()),
            first.map_or("-".into(), |r| r.beta.to_string()),
        ];
        row.extend(
            methods
                .iter()
                .map(|&m| of(m).map_or("-".into(), |r| format!("{:.3}", r.coverage))),
        );
        let pct = |x: f64| format!("{:.0}%", 100.0 * x);
        row.push(of(MethodKind::AcqrPaper).map_or("-".into(), |r| pct(r.fraction_flagged)));
        if derived.is_some() {
            row.push(
                of(MethodKind::AcqrPaper)
                    .and_then(|r| r.fraction_flagged_at_derived_beta)
                    .map_or("-".into(), pct),
            );
        }
        row.push(of(MethodKind::Acqr).map_or("-".into(), |r| pct(r.fraction_unbounded)));
        out.push(row);
    }
    let mut note = "acqr-paper: the published ACQR loop; acqr: our exact calibrator; qr-paper: the published QR loop (uncalibrated). One trajectory \
               per goal, calibration reset per trajectory as in the paper; beta 0.2 to the blue goal and 0.4 to the red, as the paper's."
        .to_string();
    if rows.iter().any(|r| r.fitted) {
        note.push_str(
            " fitted:h1..fitted:h4: a person fitted to the authors' annotator of that name (its own fit, issue 31) in place of \
             our hand-set one, on the same simulator and controller; Takeaway 3 is judged on them as T3a-fitted and T3c-fitted.",
        );
    }
    Some(Table {
        caption: caption.into(),
        header,
        rows: out,
        note,
    })
}

pub(super) fn conformance_table(results: &Results) -> Option<Table> {
    if results.conformance.is_empty() {
        return None;
    }
    let rows = results
        .conformance
        .iter()
        .map(|c: &ConformanceRow| {
            let [student, welch] = test_cells(c.error_test.as_ref());
            vec![
                c.run.clone(),
                format!("{:.4}", c.published_coverage),
                format!("{:.4}", c.coverage),
                if c.published_coverage == c.coverage {
                    "exact".into()
                } else {
                    "DIFFERS".into()
                },
                format!("{:.5}", c.published_size),
                format!("{:.5}", c.size),
                c.published_t.map_or("-".into(), |t| format!("{t:.3}")),
                c.t.map_or("-".into(), |t| format!("{t:.3}")),
                student,
                welch,
                c.exact_aci_coverage
                    .map_or("-".into(), |v| format!("{v:.4}")),
                c.exact_aci_unbounded.map_or("-".into(), |v| v.to_string()),
                c.mixture
                    .map_or("-".into(), |(cov, size)| format!("{cov:.4} ({size:.5})")),
            ]
        })
        .collect();
    Some(Table {
        caption: "Reproduction of the authors' published runs (their weights and recordings)".into(),
        header: ["Run", "Published coverage", "Ours (paper-exact)", "", "Published size", "Ours", "Published t (Student)", "Ours, every step", "Ours, distinct steps: Student", "Ours, distinct steps: Welch", "Exact-ACI coverage", "Exact-ACI unbounded steps", "Ensemble as a per-joint mixture: coverage (size)"]
            .map(String::from)
            .to_vec(),
        rows,
        note: "`--paper-exact` replays every published run; the exact-ACI columns are our default exact Gibbs-Candes calibrator on the same data, and the last the ensemble's \
               five members combined as a per-joint Gaussian mixture (k = 1) instead of the published average of the variance \
               over every joint and member; its size is the mean interval length (eq. 13), twice a half-width, where the ensemble's \
               published size is the mean 1-sigma half-width. \
               Published t is Student's over every step, as the authors computed it; ours on the same unit reproduces it. A \
               sound test counts each distinct step once: the authors' GridWorld users repeat the same 42 steps on each of their \
               18 trajectories, so their t(754) counts 18 copies of each step."
            .into(),
    })
}
