//! Writes a reproduction's `report.md`, `report.html`, `results.json` and
//! `figures/*.svg`.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context as _, Result};
use conformal::MethodKind;

use crate::compare::{CompareRow, pool};
use crate::keys::{Context, DataSource, Env, SchemeKey, Who};
use crate::reproduce::{Results, RunResult};

fn cell(run: Option<&RunResult>, coverage: bool) -> String {
    let Some(r) = run else { return "-".into() };
    let ours = if coverage {
        r.report.summary.coverage
    } else {
        r.report.summary.mean_interval_size
    };
    let paper = r
        .paper
        .map(|p| if coverage { p.coverage } else { p.length });
    match paper {
        Some(p) => format!("{ours:.3} ({p:.3})"),
        None => format!("{ours:.3}"),
    }
}

/// A table as header + rows of cells.
struct Table {
    caption: String,
    header: Vec<String>,
    rows: Vec<Vec<String>>,
    note: String,
}

/// The rows of the paper's coverage tables: its ACQR, ensemble and QR, then
/// our exact ACQR.
const COVERAGE_ROWS: [(MethodKind, &str); 4] = [
    (MethodKind::AcqrPaper, "ACQR"),
    (MethodKind::Qr, "Ensemble"),
    (MethodKind::QrPaper, "QR"),
    (MethodKind::Acqr, "ACQR, exact ACI (ours)"),
];

fn coverage_table(results: &Results, context: Context, user: Who, caption: &str) -> Table {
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
        row.extend(envs.iter().map(|&e| cell(find(e, method), true)));
        row.extend(envs.iter().map(|&e| cell(find(e, method), false)));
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
               over bounded steps (the exact calibrator's unbounded steps are counted in results.json); the ensemble's is its full 2-sigma width \
               here, the paper printed a 1-sigma half-width."
            .into(),
    }
}

fn error_table(results: &Results, context: Context, caption: &str) -> Result<Table> {
    let mut rows = Vec::new();
    for r in results
        .runs
        .iter()
        .filter(|r| r.context == context && r.method == MethodKind::AcqrPaper)
    {
        let ours_t = r.report.summary.ttest.map_or("-".to_string(), |t| {
            format!("t({:.0}) = {:.2}, p = {:.1e}", t.df, t.statistic, t.pvalue)
        });
        let paper = r.paper_error()?;
        rows.push(vec![
            r.env.to_string(),
            r.user.to_string(),
            format!("{}", r.report.beta),
            format!(
                "{:.4} ({:.4})",
                r.report.summary.mean_prediction_error_at_uncertain_states,
                r.report.summary.std_prediction_error_at_uncertain_states
            ),
            format!(
                "{:.4} ({:.4})",
                r.report.summary.mean_prediction_error_at_certain_states,
                r.report.summary.std_prediction_error_at_certain_states
            ),
            ours_t,
            paper.map_or("-".into(), |p| {
                format!(
                    "beta {}: {:.3} ({:.3}) vs {:.3} ({:.3}), t({:.0}) = {:.2}",
                    p.beta, p.uncertain.0, p.uncertain.1, p.certain.0, p.certain.1, p.df, p.t
                )
            }),
        ]);
    }
    Ok(Table {
        caption: caption.into(),
        header: ["Environment", "Target user", "beta", "Error at uncertain inputs: mean (std)", "Error at certain inputs", "T-test (Student)", "Paper"]
            .map(String::from)
            .to_vec(),
        rows,
        note: "Prediction error ||a_hat - a||_2 at steps flagged by the monitor (U > beta) against the others, ACQR on the simulators.".into(),
    })
}

fn scheme_table(results: &Results, source: DataSource, caption: &str) -> Option<Table> {
    let rows: Vec<_> = results
        .schemes
        .iter()
        .filter(|s| s.source == source)
        .collect();
    if rows.is_empty() {
        return None;
    }
    let methods = first_appearance(rows.iter().map(|r| r.method));
    let mut header = vec![
        "Scheme".to_string(),
        "Goal".into(),
        "Steps".into(),
        "beta".into(),
    ];
    header.extend(methods.iter().map(|m| format!("coverage {m}")));
    header.push("flagged (acqr)".into());
    header.push("unbounded (acqr)".into());
    let mut out = Vec::new();
    for (scheme, goal) in first_appearance(rows.iter().map(|r| (r.scheme, r.goal))) {
        let of = |m: MethodKind| {
            rows.iter()
                .find(|r| r.scheme == scheme && r.goal == goal && r.method == m)
        };
        let first = of(methods[0]);
        let mut row = vec![
            scheme.to_string(),
            goal.label().to_string(),
            first.map_or("-".into(), |r| r.n_steps.to_string()),
            first.map_or("-".into(), |r| r.beta.to_string()),
        ];
        row.extend(
            methods
                .iter()
                .map(|&m| of(m).map_or("-".into(), |r| format!("{:.3}", r.coverage))),
        );
        row.push(of(MethodKind::Acqr).map_or("-".into(), |r| {
            format!("{:.0}%", 100.0 * r.fraction_flagged)
        }));
        row.push(of(MethodKind::Acqr).map_or("-".into(), |r| {
            format!("{:.0}%", 100.0 * r.fraction_unbounded)
        }));
        out.push(row);
    }
    Some(Table {
        caption: caption.into(),
        header,
        rows: out,
        note: "acqr: our exact calibrator; acqr-paper: the published ACQR loop; qr-paper: the published QR loop (uncalibrated). One trajectory per goal, calibration reset per trajectory as in the paper."
            .into(),
    })
}

fn conformance_table(results: &Results) -> Option<Table> {
    if results.conformance.is_empty() {
        return None;
    }
    let rows = results
        .conformance
        .iter()
        .map(|c| {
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
                c.exact_aci_coverage
                    .map_or("-".into(), |v| format!("{v:.4}")),
                c.exact_aci_unbounded.map_or("-".into(), |v| v.to_string()),
            ]
        })
        .collect();
    Some(Table {
        caption: "Reproduction of the authors' published runs (their weights and recordings)".into(),
        header: ["Run", "Published coverage", "Ours (paper-exact)", "", "Published size", "Ours", "Published t", "Ours", "Exact-ACI coverage", "Exact-ACI unbounded steps"]
            .map(String::from)
            .to_vec(),
        rows,
        note: "`--paper-exact` replays every published run; the last two columns are our default exact Gibbs-Candes calibrator on the same data.".into(),
    })
}

type RowFilter<'a> = (&'a str, &'a dyn Fn(&CompareRow) -> bool);

fn comparison_table(rows: &[CompareRow], caption: &str, groups: &[RowFilter<'_>]) -> Option<Table> {
    if rows.is_empty() {
        return None;
    }
    let methods = first_appearance(rows.iter().map(|r| r.method));
    let mut out = Vec::new();
    for (group, keep) in groups {
        for &m in &methods {
            if let Some(p) = pool(rows, m, keep).map(|p| p.metrics) {
                out.push(vec![
                    group.to_string(),
                    m.to_string(),
                    p.n_steps.to_string(),
                    format!("{:.3}", p.coverage),
                    format!("{:.4}", p.mean_interval_size),
                    p.longest_miss_streak.to_string(),
                    format!("{:.1}%", 100.0 * p.fraction_flagged),
                    format!("{:.1}% ({})", 100.0 * p.fraction_unbounded, p.n_unbounded),
                ]);
            }
        }
    }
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

/// The captions of the paper's tables that the report reproduces, in order.
pub const PAPER_TABLES: [&str; 5] = [
    "Latent Preferences: Coverage and Interval Size for D_calib^A",
    "Latent Preferences: Coverage and Interval Size for D_calib^B",
    "Low-Control Precision: Coverage and Interval Size for D_calib^A",
    "Prediction Error in Contexts with Uncertainty Induced by Latent Preferences",
    "Prediction Error in Contexts with Uncertainty Induced by Low-Precision",
];

fn tables(results: &Results) -> Result<Vec<Table>> {
    use Context::{ControlPrecision, LatentPreferences};
    let [cov_a, cov_b, cov_prec, err_latent, err_prec] = PAPER_TABLES;
    let mut t = vec![
        coverage_table(results, LatentPreferences, Who::Alice, cov_a),
        coverage_table(results, LatentPreferences, Who::Bob, cov_b),
        coverage_table(results, ControlPrecision, Who::Alice, cov_prec),
        error_table(results, LatentPreferences, err_latent)?,
        error_table(results, ControlPrecision, err_prec)?,
    ];
    t.extend(scheme_table(
        results,
        DataSource::Simulated,
        "Coverage per input scheme: simulated people (goal reaching)",
    ));
    t.extend(scheme_table(
        results,
        DataSource::Authors,
        "Coverage per input scheme: the authors' real human labels (published weights)",
    ));
    t.extend(conformance_table(results));
    let all: &dyn Fn(&CompareRow) -> bool = &|_| true;
    let alice: &dyn Fn(&CompareRow) -> bool = &|r| r.key.user() == Some(Who::Alice);
    let bob: &dyn Fn(&CompareRow) -> bool = &|r| r.key.user() == Some(Who::Bob);
    t.extend(comparison_table(
        &results.comparison_simulated,
        "Calibrators compared on the simulators",
        &[("all users", all), ("Alice", alice), ("Bob", bob)],
    ));
    let published: &dyn Fn(&CompareRow) -> bool = &|r| !r.key.is_human();
    let humans: &dyn Fn(&CompareRow) -> bool =
        &|r| r.key.scheme().is_some_and(|s| !s.in_distribution());
    let hstar: &dyn Fn(&CompareRow) -> bool = &|r| r.key.scheme() == Some(SchemeKey::HStar);
    t.extend(comparison_table(
        &results.comparison_authors,
        "Calibrators compared on the authors' data",
        &[
            ("published Alice/Bob runs", published),
            ("human labels h1-h4", humans),
            ("in-distribution labels hstar", hstar),
        ],
    ));
    Ok(t)
}

/// `Seed 0, quick run`.
fn run_line(results: &Results) -> String {
    let kind = if results.options.quick {
        "quick"
    } else {
        "full"
    };
    format!("Seed {}, {kind} run", results.options.seed)
}

/// The values of `items`, each once, in order of first appearance.
pub(crate) fn first_appearance<T: PartialEq>(items: impl IntoIterator<Item = T>) -> Vec<T> {
    let mut out = Vec::new();
    for x in items {
        if !out.contains(&x) {
            out.push(x);
        }
    }
    out
}

/// How the GridWorld rows were obtained (plain text, no markup).
fn pool_note(results: &Results) -> String {
    let pools = results
        .pooled_nets
        .iter()
        .map(|(setting, n)| format!("{n} for {setting}"))
        .collect::<Vec<_>>()
        .join(", ");
    format!(
        "GridWorld rows pool independently trained controllers ({pools}), each replaying \
         every trajectory of the user (a user's trajectories there are the same 42 steps, so \
         one network decides a row by a handful of steps); the 7-DoF rows use one controller; \
         figures show the first."
    )
}

fn markdown(results: &Results) -> Result<String> {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# conformal-teleop: reproduction of \"Conformalized Teleoperation\"\n"
    );
    let _ = writeln!(
        s,
        "{}. Alpha 0.1, gamma 0.005, the paper's beta per setting. Training rows: {}.\n",
        run_line(results),
        results
            .training_rows
            .iter()
            .map(|(k, n)| format!("{k} {n}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let _ = writeln!(s, "{}\n", pool_note(results));
    let _ = writeln!(s, "## Findings\n");
    for f in &results.findings {
        let _ = writeln!(
            s,
            "- {} **{}**: {}",
            if f.holds { "holds" } else { "DOES NOT HOLD" },
            f.claim,
            f.detail
        );
    }
    let _ = writeln!(s);
    for t in tables(results)? {
        let _ = writeln!(s, "## {}\n", t.caption);
        let _ = writeln!(s, "| {} |", t.header.join(" | "));
        let _ = writeln!(s, "|{}", "---|".repeat(t.header.len()));
        for r in &t.rows {
            let _ = writeln!(s, "| {} |", r.join(" | "));
        }
        let _ = writeln!(s, "\n{}\n", t.note);
    }
    let _ = writeln!(s, "## Figures\n");
    for f in &results.figures {
        let _ = writeln!(
            s,
            "![{}](figures/{}.svg)\n\n{}\n",
            f.name, f.name, f.caption
        );
    }
    Ok(s)
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

fn html(results: &Results) -> Result<String> {
    let mut s = String::new();
    s.push_str(
        "<!doctype html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>conformal-teleop reproduction</title>\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\"><style>\
         body{font-family:system-ui,-apple-system,Segoe UI,sans-serif;margin:2rem auto;max-width:1150px;padding:0 1rem;color:#222}\
         h1{font-size:1.6rem}h2{font-size:1.15rem;margin-top:2rem;border-bottom:1px solid #ddd;padding-bottom:.2rem}\
         table{border-collapse:collapse;font-size:.85rem;margin:.5rem 0}td,th{border:1px solid #ccc;padding:.25rem .5rem;text-align:right}\
         th{background:#f3f3f3}td:first-child,th:first-child{text-align:left}.note{color:#555;font-size:.85rem}\
         .ok{color:#1a7f37}.bad{color:#b42318}figure{display:inline-block;margin:.5rem;vertical-align:top;max-width:740px}\
         figcaption{font-size:.8rem;color:#444}svg{max-width:100%;height:auto}</style></head><body>",
    );
    let _ = write!(
        s,
        "<h1>Reproduction of &ldquo;Conformalized Teleoperation&rdquo;</h1><p>{}. &alpha; = 0.1, &gamma; = 0.005, the paper's &beta; per setting.</p>",
        run_line(results)
    );
    let _ = write!(s, "<p class=\"note\">{}</p>", pool_note(results));
    s.push_str("<h2>Findings</h2><ul>");
    for f in &results.findings {
        let _ = write!(
            s,
            "<li><span class=\"{}\">{}</span> <b>{}</b>: {}</li>",
            if f.holds { "ok" } else { "bad" },
            if f.holds { "holds" } else { "does not hold" },
            escape(&f.claim),
            escape(&f.detail)
        );
    }
    s.push_str("</ul>");
    for t in tables(results)? {
        let _ = write!(s, "<h2>{}</h2><table><tr>", escape(&t.caption));
        for h in &t.header {
            let _ = write!(s, "<th>{}</th>", escape(h));
        }
        s.push_str("</tr>");
        for r in &t.rows {
            s.push_str("<tr>");
            for c in r {
                let _ = write!(s, "<td>{}</td>", escape(c));
            }
            s.push_str("</tr>");
        }
        let _ = write!(s, "</table><p class=\"note\">{}</p>", escape(&t.note));
    }
    s.push_str("<h2>Figures</h2>");
    for f in &results.figures {
        // The SVG is inlined: the report opens from disk with no network.
        let svg = f.svg.trim_start_matches(|c| c != '<');
        let svg = match svg.find("<svg") {
            Some(i) => &svg[i..],
            None => svg,
        };
        let _ = write!(
            s,
            "<figure>{svg}<figcaption>{}</figcaption></figure>",
            escape(&f.caption)
        );
    }
    s.push_str("</body></html>\n");
    Ok(s)
}

/// Writes the report files into `dir` (created if needed), each atomically.
pub fn write_report(results: &Results, dir: &Path) -> Result<()> {
    let figs = dir.join("figures");
    std::fs::create_dir_all(&figs).with_context(|| format!("creating {}", figs.display()))?;
    let write = |path: &Path, text: &str| -> Result<()> {
        teleop_data::write_atomic(path, |w| w.write_all(text.as_bytes()))
            .with_context(|| format!("writing {}", path.display()))
    };
    for f in &results.figures {
        write(&figs.join(format!("{}.svg", f.name)), &f.svg)?;
    }
    write(
        &dir.join("results.json"),
        &(serde_json::to_string_pretty(results)? + "\n"),
    )?;
    write(&dir.join("report.md"), &markdown(results)?)?;
    write(&dir.join("report.html"), &html(results)?)?;
    Ok(())
}

/// A one-screen summary of the run, for the terminal.
pub fn summary(results: &Results) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "coverage (target 0.9):");
    let _ = writeln!(
        s,
        "{:<26} {:<6} {:>8} {:>8} {:>8} {:>10}",
        "setting", "user", "ACQR", "QR", "Ensemble", "exact ACI"
    );
    let mut seen = Vec::new();
    for r in &results.runs {
        let key = (r.env, r.context, r.user);
        if seen.contains(&key) {
            continue;
        }
        seen.push(key);
        let cov = |m: MethodKind| {
            results
                .runs
                .iter()
                .find(|x| (x.env, x.context, x.user) == key && x.method == m)
                .map_or("-".to_string(), |x| {
                    format!("{:.3}", x.report.summary.coverage)
                })
        };
        let _ = writeln!(
            s,
            "{:<26} {:<6} {:>8} {:>8} {:>8} {:>10}",
            r.setting(),
            r.user.to_string(),
            cov(MethodKind::AcqrPaper),
            cov(MethodKind::QrPaper),
            cov(MethodKind::Qr),
            cov(MethodKind::Acqr)
        );
    }
    if !results.conformance.is_empty() {
        let exact = results
            .conformance
            .iter()
            .filter(|c| c.coverage == c.published_coverage)
            .count();
        let _ = writeln!(
            s,
            "authors' published runs reproduced exactly: {exact}/{}",
            results.conformance.len()
        );
    }
    for f in &results.findings {
        let _ = writeln!(s, "[{}] {}", if f.holds { "ok" } else { "NO" }, f.claim);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::paper_tables::paper_coverage_cell;
    use crate::reproduce::{Figure, ReproduceOptions};
    use crate::testing::run;

    fn results() -> Results {
        let mut runs = Vec::new();
        for (method, cov) in [
            (MethodKind::AcqrPaper, 0.91),
            (MethodKind::Qr, 1.0),
            (MethodKind::QrPaper, 0.8),
            (MethodKind::Acqr, 0.92),
        ] {
            let mut r = run(
                Env::Goal,
                Context::LatentPreferences,
                Who::Alice,
                method,
                cov,
                (0.02, 0.01),
            );
            r.paper = r
                .paper_algorithm()
                .and_then(|a| paper_coverage_cell(r.env, r.context, r.user, a).unwrap());
            runs.push(r);
        }
        Results {
            options: ReproduceOptions {
                quick: true,
                seed: 3,
                paper_data: None,
            },
            training_rows: vec![("goal/latent_prefs".into(), 1234)],
            runs,
            schemes: Vec::new(),
            conformance: Vec::new(),
            comparison_simulated: Vec::new(),
            comparison_authors: Vec::new(),
            findings: Vec::new(),
            pooled_nets: vec![("gridworld/latent_prefs".into(), 64)],
            figures: vec![Figure {
                name: "goal_latent_prefs_alice_state".into(),
                caption: "A caption.".into(),
                svg: "<svg></svg>".into(),
            }],
            seconds: 1.0,
        }
    }

    #[test]
    fn coverage_table_rows_are_the_papers_algorithms_with_its_values() {
        let r = results();
        let t = coverage_table(&r, Context::LatentPreferences, Who::Alice, "cap");
        let names: Vec<&str> = t.rows.iter().map(|row| row[0].as_str()).collect();
        assert_eq!(names, ["ACQR", "Ensemble", "QR", "ACQR, exact ACI (ours)"]);
        // Goal column: ours with the paper's value beside it; the other
        // environments have no run here.
        assert_eq!(t.rows[0][2], "0.910 (0.919)");
        assert_eq!(t.rows[1][2], "1.000 (1.000)");
        assert_eq!(t.rows[2][2], "0.800 (0.821)");
        assert_eq!(t.rows[3][2], "0.920", "our exact ACQR has no paper value");
        assert_eq!(t.rows[0][1], "-");
        // Bob has no runs at all.
        let bob = coverage_table(&r, Context::LatentPreferences, Who::Bob, "cap");
        assert!(bob.rows.iter().all(|row| row[1..].iter().all(|c| c == "-")));
    }

    #[test]
    fn error_table_lists_the_papers_acqr_runs_with_its_row() {
        let t = error_table(&results(), Context::LatentPreferences, "cap").unwrap();
        assert_eq!(t.rows.len(), 1, "only the paper's ACQR");
        assert_eq!(&t.rows[0][..3], ["goal", "alice", "0.05"]);
        assert!(t.rows[0][6].contains("t(5627) = 26.55"), "{}", t.rows[0][6]);
    }

    #[test]
    fn the_report_has_every_table_and_figure() {
        let r = results();
        let md = markdown(&r).unwrap();
        for caption in PAPER_TABLES {
            assert!(md.contains(&format!("## {caption}")), "{caption}");
        }
        assert!(md.contains(
            "![goal_latent_prefs_alice_state](figures/goal_latent_prefs_alice_state.svg)"
        ));
        assert!(md.contains("64 for gridworld/latent_prefs"));
        let page = html(&r).unwrap();
        assert!(page.contains("<svg></svg>") && page.contains("A caption."));
        // No scheme, conformance or comparison rows: those tables are left out.
        assert_eq!(tables(&r).unwrap().len(), 5);
    }
}
