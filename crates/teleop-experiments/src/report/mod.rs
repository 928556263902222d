//! Writes a reproduction's `report.md`, `report.html`, `results.json` and
//! `figures/*.svg`.
//!
//! The report is one list of [`Block`]s (headings, paragraphs, the
//! findings, tables, figures) rendered twice: as Markdown and as a
//! self-contained HTML page.

mod adaptation;
mod beyond;
mod figure_claims;
mod fitted;
mod glance;
mod labels;
mod paper;
mod replay;

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context as _, Result};
use conformal::MethodKind;

use crate::compare::CompareRow;
use crate::figures::{Figure, FigureGroup};
use crate::findings::{ALPHA_TOLERANCE, COVERAGE_TOLERANCE, FLAGGED_TOLERANCE, LAMBDA_TOLERANCE};
use crate::keys::{Context, DataSource, SchemeKey, Who};
use crate::results::Results;
use crate::results::{Finding, Scope, Verdict};
pub use paper::PAPER_TABLES;
pub use replay::{REPLAY_SECTIONS, ReplayAbout, write_replay_report};

/// A table as header + rows of cells.
pub(crate) struct Table {
    caption: String,
    header: Vec<String>,
    rows: Vec<Vec<String>>,
    note: String,
}

/// One row of the "At a glance" scorecard: a claim in the paper's scope and
/// its verdict on each source (the authors' data, our simulators), with the
/// row that decides it.
pub(crate) struct ScoreRow {
    id: &'static str,
    claim: String,
    /// The anchor of the takeaway's detail.
    anchor: String,
    cells: [Option<(Verdict, String)>; 2],
}

/// One piece of the report.
enum Block<'a> {
    H2(String),
    H3(String),
    Para(String),
    Findings(Vec<&'a Finding>),
    Table(Table),
    Figure(&'a Figure),
    Scorecard(Vec<ScoreRow>),
    /// Two columns side by side in the HTML (one after the other in
    /// Markdown): the first screen's table beside its figure.
    Beside(Vec<Block<'a>>, Vec<Block<'a>>),
}

/// A scorecard cell: `holds: 0.527 < 0.926`, or `-` for a source not judged.
fn score_cell(c: &Option<(Verdict, String)>) -> (Option<Verdict>, String) {
    match c {
        Some((v, row)) => (Some(*v), format!("{}: {row}", v.label().to_lowercase())),
        None => (None, "-".into()),
    }
}

/// The HTML id of a section heading: lower case, words joined by `-`.
fn slug(h: &str) -> String {
    let mut out = String::new();
    for w in h
        .split(|c: char| !c.is_ascii_alphanumeric())
        .filter(|w| !w.is_empty())
    {
        if !out.is_empty() {
            out.push('-');
        }
        out.push_str(&w.to_ascii_lowercase());
    }
    out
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

/// How the GridWorld rows were obtained, and the unit of the tests.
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
         figures show the first. Statistics: the unit of every step-level test is a distinct user step. The pooled \
         (network, step) pairs are replicates of the same steps, not independent samples, so each \
         network is tested on its own and a pooled row reports how many networks were testable, the median \
         network's test, the range of t over the networks and the share with p < 0.001. Within a network a step that \
         recurs verbatim (the same state, input and intended action) counts once, flagged if most of its occurrences \
         were: a GridWorld user walks the same 42 cells on each of 18 trajectories{}. No test's degrees of freedom \
         exceed the distinct steps, and the means and SDs beside a test are over the same distinct steps. Steps \
         within a trajectory are still autocorrelated, so beside the step-level tests stands a trajectory-level one \
         (per trajectory, mean error at flagged minus unflagged steps; a one-sample t-test over trajectories). \
         Student's test (as the paper's numbers were computed) and Welch's (the test its text names) are shown side by side.",
        dedup_share(&results.data_notes)
    )
}

/// `; on the authors' 7-DoF recordings it removes 7.8 % to 29.5 % of the
/// rows (…)`, from the data notes' row counts.
fn dedup_share(n: &crate::data_notes::DataNotes) -> String {
    let seven: Vec<&crate::data_notes::Recording> = n
        .recordings
        .iter()
        .filter(|r| !r.file.starts_with("gridworld") && r.rows > 0)
        .collect();
    let share = |r: &crate::data_notes::Recording| r.repeated as f64 / r.rows as f64;
    let (Some(lo), Some(hi)) = (
        seven.iter().map(|r| share(r)).min_by(f64::total_cmp),
        seven.iter().map(|r| share(r)).max_by(f64::total_cmp),
    ) else {
        return String::new();
    };
    let rest: u64 = seven.iter().map(|r| r.repeated_at_rest).sum();
    let repeated: u64 = seven.iter().map(|r| r.repeated).sum();
    format!(
        "; on the authors' 7-DoF recordings the same rule removes {:.1} % to {:.1} % of a recording's rows, \
         {:.0} % of them rows at rest (zero action, repeated while the arm stands still; see the notes on the authors' data)",
        100.0 * lo,
        100.0 * hi,
        100.0 * rest as f64 / repeated.max(1) as f64
    )
}

/// A finding's line: verdict, id, source, threshold, claim, numbers.
fn finding_line(f: &Finding) -> (Verdict, String, String) {
    let at = f.beta.map(|b| format!(", at {b}")).unwrap_or_default();
    let on = match f.source {
        DataSource::Authors => "the authors' data",
        DataSource::Simulated => "our simulators",
    };
    (
        f.verdict,
        format!("{} (on {on}{at}): {}", f.id, f.claim),
        f.detail.clone(),
    )
}

/// "Notes on the authors' data": the recordings that are the same rows, and
/// the rows that repeat, found by comparing rows (`crate::data_notes`).
fn data_notes_blocks(n: &crate::data_notes::DataNotes) -> Vec<Block<'static>> {
    if n.recordings.is_empty() {
        return Vec::new();
    }
    let name = |i: usize| {
        let r = &n.recordings[i];
        match &r.group {
            Some(g) => format!("{} (group {g})", r.file),
            None => r.file.clone(),
        }
    };
    let mut notes: Vec<String> = n
        .same_files
        .iter()
        .map(|(a, b)| format!("{a} and {b} are the same file, byte for byte"))
        .collect();
    for s in &n.shared {
        let (ra, rb) = (&n.recordings[s.a], &n.recordings[s.b]);
        notes.push(if s.identical {
            format!(
                "{} (used by {}) and {} (used by {}) hold the same {} rows in the same order",
                name(s.a),
                ra.runs.join(", "),
                name(s.b),
                rb.runs.join(", "),
                ra.rows
            )
        } else {
            format!(
                "{:.1} % of the {} rows of {} (used by {}) are rows of {} (used by {})",
                100.0 * s.share_of_a_in_b,
                ra.rows,
                name(s.a),
                ra.runs.join(", "),
                name(s.b),
                rb.runs.join(", ")
            )
        });
    }
    if notes.is_empty() {
        notes.push("no two recordings share more than half their rows".into());
    }
    let rows = n
        .recordings
        .iter()
        .enumerate()
        .map(|(i, r)| {
            vec![
                name(i),
                r.runs.join(", "),
                r.rows.to_string(),
                format!(
                    "{} ({:.1} %)",
                    r.repeated,
                    100.0 * r.repeated as f64 / r.rows.max(1) as f64
                ),
                r.repeated_at_rest.to_string(),
            ]
        })
        .collect();
    vec![
        Block::H2("Notes on the authors' data".into()),
        Block::Para(format!(
            "Found by comparing rows (state, input and intended action, bit for bit) of every recording a published run \
             calibrates on: {}. Where these rows are used, the runs that share them are not independent evidence.",
            notes.join("; ")
        )),
        Block::Table(Table {
            caption: "The authors' recordings: rows and verbatim repeats".into(),
            header: [
                "Recording",
                "Used by",
                "Rows",
                "Rows repeating an earlier row",
                "Of those, at rest (zero action)",
            ]
            .map(String::from)
            .to_vec(),
            rows,
            note: "A repeated row is the same state, input and intended action as an earlier row of the same recording. The \
                   step-level error tests count each distinct (state, input, action) once (the de-duplication this column measures)."
                .into(),
        }),
    ]
}

fn blocks(results: &Results) -> Result<Vec<Block<'_>>> {
    use Context::{ControlPrecision, LatentPreferences};
    let [cov_a, ..] = PAPER_TABLES;
    let mut b = glance::blocks(
        results,
        paper::coverage_table(results, LatentPreferences, Who::Alice, cov_a),
    );
    b.extend([
        Block::H2("How the runs were made".into()),
        Block::Para(format!(
            "{}. Alpha 0.1, gamma 0.005; the paper's beta per setting and a beta derived from each controller's own \
             in-distribution data. Training rows: {}.",
            run_line(results),
            results
                .training_rows
                .iter()
                .map(|(k, n)| format!("{k} {n}"))
                .collect::<Vec<_>>()
                .join(", ")
        )),
        Block::Para(pool_note(results)),
        Block::H2("Findings: the paper's five takeaways".into()),
        Block::Para(format!(
            "Each takeaway opens with the paper's sentence and where it highlights it. Under \"In the paper's scope\" is \
             the verdict on exactly what it claims, at the paper's beta; a setting the claim does not cover is named and left \
             out, with the reason. Under \"Ours\" are wider readings (every setting, the derived beta, a stricter test), each \
             with its own verdict. A verdict is one of three: holds (no row contradicts it and at least one supports it), does \
             not hold (a row contradicts it), cannot be judged here (no row can be: no flagged step, one distinct flagged step, \
             nothing flagged at this beta, or a tie). Two numbers compared are a tie within a stated tolerance: coverage \
             {COVERAGE_TOLERANCE}, flagged fraction {FLAGGED_TOLERANCE}, mean alpha_t {ALPHA_TOLERANCE}, mean lambda_t \
             {:.0} % of the larger; on a pooled GridWorld row the median network's mean lambda_t decides, since a few \
             networks whose intervals blew up carry the pooled mean. The authors' data are their weights, recordings and \
             human labels: a claim that does not hold there is one their own data do not support as the paper states it.",
            100.0 * LAMBDA_TOLERANCE
        )),
    ]);
    b.push(Block::Para(format!(
        "Where the paper disagrees with itself, on points that bear on a verdict: {}",
        crate::findings::PAPER_INCONSISTENCIES
            .iter()
            .enumerate()
            .map(|(i, x)| format!("({}) {x}", i + 1))
            .collect::<Vec<_>>()
            .join(" ")
    )));
    if !results
        .findings
        .iter()
        .any(|f| f.source == DataSource::Authors)
    {
        b.push(Block::Para(
            "Not checked: the authors' data was not found (pass --paper-data DIR).".into(),
        ));
    }
    for t in &results.takeaways {
        let of = |scope: Scope| -> Vec<&Finding> {
            results
                .findings
                .iter()
                .filter(|f| f.takeaway == t.number && f.scope == scope)
                .collect()
        };
        b.push(Block::H3(format!("Takeaway {}", t.number)));
        b.push(Block::Para(format!(
            "The paper: \"{}\" Highlighted on {}.",
            t.quote, t.highlighted_on
        )));
        for (scope, heading) in [
            (Scope::Paper, "In the paper's scope:"),
            (Scope::Ours, "Ours (wider readings):"),
        ] {
            let fs = of(scope);
            if !fs.is_empty() {
                b.push(Block::Para(heading.into()));
                b.push(Block::Findings(fs));
            }
        }
    }
    b.extend(data_notes_blocks(&results.data_notes));
    b.extend(paper::thresholds_table(results).map(Block::Table));
    let [cov_a, cov_b, cov_prec, err_latent, err_prec, _] = PAPER_TABLES;
    b.push(Block::H2("The paper's tables".into()));
    for t in [
        paper::coverage_table(results, LatentPreferences, Who::Alice, cov_a),
        paper::coverage_table(results, LatentPreferences, Who::Bob, cov_b),
        paper::coverage_table(results, ControlPrecision, Who::Alice, cov_prec),
        paper::error_table(results, LatentPreferences, err_latent)?,
        paper::error_table(results, ControlPrecision, err_prec)?,
        paper::labeling_cost_table(results)?,
    ] {
        b.push(Block::Table(t));
    }
    for (source, caption) in [
        (
            DataSource::Simulated,
            "Coverage per input scheme: simulated people (goal reaching)",
        ),
        (
            DataSource::Authors,
            "Coverage per input scheme: the authors' real human labels (published weights)",
        ),
    ] {
        b.extend(paper::scheme_table(results, source, caption).map(Block::Table));
    }
    b.extend(paper::conformance_table(results).map(Block::Table));
    b.extend(figure_claims::blocks(results));
    b.push(Block::H2("Beyond the paper".into()));
    b.push(Block::Para(format!(
        "Choices made after seeing data, disclosed: pid's defaults (and persistent-pid's, the same) were chosen by scanning its \
         learning rate and window on the nine published Alice/Bob runs, and its log-scores and scorecaster after seeing the \
         human-annotation scores, so its numbers on those runs and on H1-H4 are in-sample (the leave-one-scheme-out table scores \
         it held out). The live default is chosen by the rule of its table on cold starts of our runs and the authors' and scored \
         on the same runs; its table also chooses it leave one data set out (on the simulators alone, scored on the authors' \
         data, and the reverse). The derived beta is the {} quantile of U_t on held-out trajectories of the training population, a \
         level we set (the paper gives none; why, in the thresholds table's note), with a bootstrap interval over those trajectories in the thresholds table. The query policies' parameters were \
         fixed before any run on the authors' data.",
        crate::results::DERIVED_BETA_QUANTILE
    )));
    let all: &dyn Fn(&CompareRow) -> bool = &|_| true;
    let alice: &dyn Fn(&CompareRow) -> bool = &|r| r.key.user() == Some(Who::Alice);
    let bob: &dyn Fn(&CompareRow) -> bool = &|r| r.key.user() == Some(Who::Bob);
    let published: &dyn Fn(&CompareRow) -> bool = &|r| !r.key.is_human();
    let humans: &dyn Fn(&CompareRow) -> bool =
        &|r| r.key.scheme().is_some_and(|s| !s.in_distribution());
    let hstar: &dyn Fn(&CompareRow) -> bool = &|r| r.key.scheme() == Some(SchemeKey::HStar);
    let sim_groups = [("all users", all), ("Alice", alice), ("Bob", bob)];
    let authors_groups = [
        ("published Alice/Bob runs", published),
        ("human labels h1-h4", humans),
        ("in-distribution labels hstar", hstar),
    ];
    b.extend(
        beyond::trajectory_coverage_table(
            &results.comparison_simulated,
            "Per-trajectory coverage on the simulators",
            &sim_groups,
        )
        .map(Block::Table),
    );
    b.extend(
        beyond::trajectory_coverage_table(
            &results.comparison_authors,
            "Per-trajectory coverage on the authors' data",
            &authors_groups,
        )
        .map(Block::Table),
    );
    b.extend(
        results
            .leave_one_scheme_out
            .as_ref()
            .map(|l| Block::Table(beyond::loso_table(l))),
    );
    b.extend(fitted::tables(results).into_iter().map(Block::Table));
    let residuals: Vec<&Figure> = results
        .figures
        .iter()
        .filter(|f| f.group == FigureGroup::FittedPeople)
        .collect();
    if !residuals.is_empty() {
        b.push(Block::H3(FigureGroup::FittedPeople.heading().into()));
        b.extend(residuals.into_iter().map(Block::Figure));
    }
    b.extend(beyond::pooled_networks_table(results).map(Block::Table));
    b.extend(
        beyond::comparison_table(
            &results.comparison_simulated,
            "Calibrators compared on the simulators",
            &sim_groups,
        )
        .map(Block::Table),
    );
    b.extend(
        beyond::comparison_table(
            &results.comparison_authors,
            "Calibrators compared on the authors' data",
            &authors_groups,
        )
        .map(Block::Table),
    );
    b.extend(beyond::live_default_table(&results.live_default).map(Block::Table));
    b.extend(labels::blocks(results));
    b.extend(adaptation::blocks(results));
    b.push(Block::H2("Figures".into()));
    for group in FigureGroup::ALL {
        let figs: Vec<&Figure> = results
            .figures
            .iter()
            .filter(|f| f.group == group)
            .collect();
        if figs.is_empty() {
            continue;
        }
        b.push(Block::H3(group.heading().into()));
        b.extend(figs.into_iter().map(Block::Figure));
    }
    Ok(b)
}

fn markdown(results: &Results) -> Result<String> {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# conformal-teleop: reproduction of \"Conformalized Teleoperation\"\n"
    );
    for block in blocks(results)? {
        markdown_block(&mut s, block);
    }
    Ok(s)
}

fn markdown_block(s: &mut String, block: Block<'_>) {
    match block {
        Block::Beside(left, right) => {
            for b in left.into_iter().chain(right) {
                markdown_block(s, b);
            }
        }
        Block::H2(h) => {
            let _ = writeln!(s, "## {h}\n");
        }
        Block::H3(h) => {
            let _ = writeln!(s, "### {h}\n");
        }
        Block::Para(p) => {
            let _ = writeln!(s, "{p}\n");
        }
        Block::Findings(fs) => {
            for f in fs {
                let (verdict, claim, detail) = finding_line(f);
                let _ = writeln!(s, "- {} **{claim}**: {detail}", verdict.label());
            }
            let _ = writeln!(s);
        }
        Block::Table(t) => {
            let _ = writeln!(s, "### {}\n", t.caption);
            let _ = writeln!(s, "| {} |", t.header.join(" | "));
            let _ = writeln!(s, "|{}", "---|".repeat(t.header.len()));
            for r in &t.rows {
                let _ = writeln!(s, "| {} |", r.join(" | "));
            }
            let _ = writeln!(s, "\n{}\n", t.note);
        }
        Block::Figure(f) => {
            let _ = writeln!(
                s,
                "![{}](figures/{}.svg)\n\n{}\n",
                f.name, f.name, f.caption
            );
        }
        Block::Scorecard(rows) => {
            let _ = writeln!(
                s,
                "| Claim, in the paper's scope | The authors' data | Our simulators |"
            );
            let _ = writeln!(s, "|---|---|---|");
            for r in &rows {
                let [a, o] = &r.cells;
                let _ = writeln!(
                    s,
                    "| [{}](#{}) {} | {} | {} |",
                    r.id,
                    r.anchor,
                    r.claim,
                    score_cell(a).1,
                    score_cell(o).1
                );
            }
            let _ = writeln!(s);
        }
    }
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

fn html(results: &Results) -> Result<String> {
    Ok(page(
        "conformal-teleop reproduction",
        "Reproduction of &ldquo;Conformalized Teleoperation&rdquo;",
        blocks(results)?,
        Later::Folded,
    ))
}

/// How the sections after the first show on a [`page`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Later {
    /// Folded under their headings (the reproduction's long report).
    Folded,
    /// Open, still foldable (a replay's short page).
    Open,
}

/// A self-contained HTML page of `blocks` (`h1` is HTML already): the
/// first section as it is, every later one under a foldable heading
/// ([`Later`]), listed in a table of contents after the first section.
fn page(title: &str, h1: &str, blocks: Vec<Block<'_>>, later: Later) -> String {
    let mut s = format!(
        "<!doctype html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>{title}</title>\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\"><style>\
         body{{font-family:system-ui,-apple-system,Segoe UI,sans-serif;margin:.8rem auto;max-width:1400px;padding:0 1rem;color:#222}}\
         h1{{font-size:1.4rem;margin:.3rem 0}}h2{{font-size:1.2rem;margin-top:2rem;border-bottom:1px solid #ddd;padding-bottom:.2rem}}h3{{font-size:1rem;margin-top:1.4rem}}\
         table{{border-collapse:collapse;font-size:.85rem;margin:.5rem 0}}td,th{{border:1px solid #ccc;padding:.25rem .5rem;text-align:right}}\
         th{{background:#f3f3f3}}td:first-child,th:first-child{{text-align:left}}.note{{color:#555;font-size:.85rem}}\
         .ok{{color:#1a7f37}}.bad{{color:#b42318}}.open{{color:#9a6700}}figure{{display:inline-block;margin:.5rem;vertical-align:top;max-width:740px}}\
         figcaption{{font-size:.8rem;color:#444}}svg{{max-width:100%;height:auto}}li{{margin:.3rem 0}}\
         summary{{cursor:pointer}}summary h2{{display:inline-block;border:none;margin:1rem 0 .3rem}}\
         table.score{{font-size:.75rem;margin:.3rem 0}}table.score td,table.score th{{text-align:left;padding:.1rem .35rem}}\
         body>h2:first-of-type{{margin-top:.4rem}}body>h2:first-of-type+p.note{{font-size:.78rem;margin:.2rem 0}}\
         .beside{{display:flex;gap:.8rem;align-items:flex-start}}.beside>div{{flex:1 1 0;min-width:0}}\
         .beside figure{{margin:0}}.beside h3{{margin:.3rem 0;font-size:.85rem}}.beside table{{font-size:.72rem}}\
         .beside td,.beside th{{padding:.1rem .3rem}}.beside .note{{font-size:.7rem}}</style></head><body>\
         <h1>{h1}</h1>",
        title = escape(title),
    );
    let sections: Vec<String> = blocks
        .iter()
        .filter_map(|b| match b {
            Block::H2(h) => Some(h.clone()),
            _ => None,
        })
        .collect();
    let mut open = false;
    let mut seen_h2 = 0;
    for block in blocks {
        match block {
            Block::H2(h) => {
                seen_h2 += 1;
                if open {
                    s.push_str("</details>");
                }
                if seen_h2 == 1 {
                    let _ = write!(s, "<h2 id=\"{}\">{}</h2>", slug(&h), escape(&h));
                    open = false;
                } else {
                    if seen_h2 == 2 {
                        s.push_str("<nav><h2>Contents</h2><ol>");
                        for t in &sections[1..] {
                            let _ =
                                write!(s, "<li><a href=\"#{}\">{}</a></li>", slug(t), escape(t));
                        }
                        s.push_str("</ol></nav>");
                    }
                    let _ = write!(
                        s,
                        "<details id=\"{}\"{}><summary><h2>{}</h2></summary>",
                        slug(&h),
                        if later == Later::Open { " open" } else { "" },
                        escape(&h)
                    );
                    open = true;
                }
            }
            other => html_block(&mut s, other),
        }
    }
    if open {
        s.push_str("</details>");
    }
    s.push_str("</body></html>\n");
    s
}

/// One block other than a section heading, as HTML.
fn html_block(s: &mut String, block: Block<'_>) {
    match block {
        Block::H2(h) => {
            let _ = write!(s, "<h2 id=\"{}\">{}</h2>", slug(&h), escape(&h));
        }
        Block::Beside(left, right) => {
            s.push_str("<div class=\"beside\">");
            for column in [left, right] {
                s.push_str("<div>");
                for b in column {
                    html_block(s, b);
                }
                s.push_str("</div>");
            }
            s.push_str("</div>");
        }
        Block::H3(h) => {
            let _ = write!(s, "<h3 id=\"{}\">{}</h3>", slug(&h), escape(&h));
        }
        Block::Para(p) => {
            let _ = write!(s, "<p class=\"note\">{}</p>", escape(&p));
        }
        Block::Scorecard(rows) => {
            s.push_str("<table class=\"score\"><tr><th>Claim, in the paper's scope</th><th>The authors' data</th><th>Our simulators</th></tr>");
            for r in &rows {
                let _ = write!(
                    s,
                    "<tr><td><a href=\"#{}\">{}</a> {}</td>",
                    r.anchor,
                    r.id,
                    escape(&r.claim)
                );
                for c in &r.cells {
                    let (v, text) = score_cell(c);
                    let class = match v {
                        Some(Verdict::Holds) => "ok",
                        Some(Verdict::DoesNotHold) => "bad",
                        Some(Verdict::CannotBeJudged) | None => "open",
                    };
                    let _ = write!(s, "<td class=\"{class}\">{}</td>", escape(&text));
                }
                s.push_str("</tr>");
            }
            s.push_str("</table>");
        }
        Block::Findings(fs) => {
            s.push_str("<ul>");
            for f in fs {
                let (verdict, claim, detail) = finding_line(f);
                let _ = write!(
                    s,
                    "<li><span class=\"{}\">{}</span> <b>{}</b>: {}</li>",
                    match verdict {
                        Verdict::Holds => "ok",
                        Verdict::DoesNotHold => "bad",
                        Verdict::CannotBeJudged => "open",
                    },
                    verdict.label().to_lowercase(),
                    escape(&claim),
                    escape(&detail)
                );
            }
            s.push_str("</ul>");
        }
        Block::Table(t) => {
            let _ = write!(s, "<h3>{}</h3><table><tr>", escape(&t.caption));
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
        Block::Figure(f) => {
            // The SVG is inlined: the report opens from disk with no network.
            let svg = match f.svg.find("<svg") {
                Some(i) => &f.svg[i..],
                None => f.svg.as_str(),
            };
            let svg = crate::figures::compact_svg(svg);
            let _ = write!(
                s,
                "<figure>{svg}<figcaption>{}</figcaption></figure>",
                escape(&f.caption)
            );
        }
    }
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
        write(
            &figs.join(format!("{}.svg", f.name)),
            &crate::figures::compact_svg(&f.svg),
        )?;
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
        let at = f.beta.map(|b| format!(" at {b}")).unwrap_or_default();
        let _ = writeln!(
            s,
            "[{}] {} {} data{at} ({})",
            match f.verdict {
                Verdict::Holds => "ok",
                Verdict::DoesNotHold => "NO",
                Verdict::CannotBeJudged => "--",
            },
            f.id,
            f.source,
            f.scope.label()
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error_test::ErrorTest;
    use crate::keys::Env;
    use crate::paper_tables::paper_coverage_cell;
    use crate::reproduce::options::ReproduceOptions;
    use crate::results::{BetaSource, DerivedBeta};
    use crate::testing::run;
    use conformal::TTest;
    use paper::{coverage_table, error_table, labeling_cost_table};
    use teleop_data::PersonCost;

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
        // The same user at the derived beta, where the monitor speaks and the
        // test is significant; at the paper's beta it flags nothing.
        let mut derived = runs[0].clone();
        derived.beta_source = BetaSource::Derived;
        derived.report.beta = 0.0123;
        let t = |df| TTest {
            statistic: 12.5,
            df,
            pvalue: 1e-30,
        };
        derived.error_test = ErrorTest {
            distinct_steps: 100,
            n_networks: 1,
            n_untested: 0,
            max_flagged_steps: 10,
            student: crate::error_test::ReplicateTest::of(&[t(98.0)], 1),
            welch: crate::error_test::ReplicateTest::of(&[t(40.2)], 1),
            moments: None,
            trajectory: None,
            max_trajectories: 0,
        };
        let silent = &mut runs[0].report.summary;
        silent.n_flagged = 0;
        silent.mean_prediction_error_at_uncertain_states = f64::NAN;
        Results {
            options: ReproduceOptions {
                quick: true,
                seed: 3,
                paper_data: None,
                annotations: None,
                labels: None,
            },
            training_rows: vec![("goal/latent_prefs".into(), 1234)],
            betas: vec![DerivedBeta {
                env: Env::Goal,
                context: Context::LatentPreferences,
                paper: 0.05,
                derived: 0.0123,
                per_network: Vec::new(),
                quantile: 0.95,
                held_out_trajectories: 8,
                held_out_steps: 800,
                interval: Some((0.01, 0.02)),
                resamples: 1000,
            }],
            runs,
            runs_at_derived_beta: vec![derived],
            schemes: Vec::new(),
            conformance: Vec::new(),
            comparison_simulated: Vec::new(),
            comparison_authors: Vec::new(),
            live_default: crate::live_default::LiveDefault {
                rows: Vec::new(),
                sources: Vec::new(),
                chosen: None,
                held_out: Vec::new(),
            },
            joystick_maps: Vec::new(),
            fitted_people: None,
            leave_one_scheme_out: None,
            labeling_cost: Vec::new(),
            fewer_labels: Default::default(),
            adaptation: crate::reproduce::AdaptationResults::new(true),
            data_notes: Default::default(),
            takeaways: crate::findings::TAKEAWAYS.to_vec(),
            findings: Vec::new(),
            figure_claims: Vec::new(),
            pooled_nets: vec![("gridworld/latent_prefs".into(), 64)],
            figures: vec![Figure {
                name: "goal_latent_prefs_alice_state".into(),
                caption: "A caption.".into(),
                group: FigureGroup::OurRuns,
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
        assert_eq!(
            t.rows[1][2], "1.000 (1.0)",
            "the paper's value to its own digits"
        );
        assert_eq!(t.rows[2][2], "0.800 (0.821)");
        assert_eq!(t.rows[3][2], "0.920", "our exact ACQR has no paper value");
        assert_eq!(t.rows[0][1], "-");
        // The ensemble's length: our 1-sigma half-width beside the paper's, then our width.
        assert_eq!(t.rows[1][5], "0.010 (1.675); 2-sigma width 0.020");
        // Bob has no runs at all.
        let bob = coverage_table(&r, Context::LatentPreferences, Who::Bob, "cap");
        assert!(bob.rows.iter().all(|row| row[1..].iter().all(|c| c == "-")));
    }

    #[test]
    fn error_table_shows_both_betas_both_tests_and_never_nan() {
        let t = error_table(&results(), Context::LatentPreferences, "cap").unwrap();
        assert_eq!(t.rows.len(), 2, "the paper's ACQR at each beta");
        assert_eq!(&t.rows[0][..2], ["goal", "alice"]);
        assert!(
            t.rows[0][2].starts_with("the paper's beta 0.05"),
            "{}",
            t.rows[0][2]
        );
        assert_eq!(t.rows[0][3], "no flagged steps");
        assert!(
            t.rows[0][9].contains("t(5627) = 26.55, p <0.001"),
            "{}",
            t.rows[0][9]
        );
        assert!(t.rows[1][2].starts_with("derived beta 0.0123"));
        assert!(
            t.rows[1][7].starts_with("t(98) = 12.50"),
            "{}",
            t.rows[1][7]
        );
        assert!(
            t.rows[1][8].starts_with("t(40) = 12.50"),
            "{}",
            t.rows[1][8]
        );
        for row in &t.rows {
            assert!(row.iter().all(|c| !c.contains("NaN")), "{row:?}");
        }
    }

    #[test]
    fn the_labeling_cost_table_has_the_papers_operators_and_ours() {
        let mut r = results();
        let t = labeling_cost_table(&r).unwrap();
        let ops: Vec<&str> = t.rows.iter().map(|x| x[0].as_str()).collect();
        assert_eq!(ops, ["H2", "H3", "H4", "ours"]);
        assert_eq!(t.rows[0][1], "10");
        assert!(t.rows[3][2].starts_with("not measured"));
        r.labeling_cost = vec![PersonCost {
            person: "ann".into(),
            queries: 12,
            seconds: 51.0,
            seconds_per_query: 4.25,
            median_seconds: 4.0,
        }];
        let t = labeling_cost_table(&r).unwrap();
        // Without the fewer-labels experiment, nothing is saved to show.
        assert_eq!(
            t.rows[3],
            [
                "ann",
                "-",
                "4.2 (median 4.0, 12 queries)",
                "-",
                "-",
                "-",
                "-",
                "-",
                "-",
                "-"
            ]
        );
        assert_eq!(t.header.len(), 10);
    }

    #[test]
    fn the_first_screen_is_the_scorecard_and_the_rest_folds() {
        let mut r = results();
        let f = |source, verdict, detail: &str| Finding {
            id: "T3a",
            takeaway: 3,
            scope: Scope::Paper,
            source,
            beta: None,
            claim: "QR covers under 10% on H1-H4".into(),
            verdict,
            detail: detail.into(),
        };
        r.findings = vec![
            f(
                DataSource::Authors,
                Verdict::DoesNotHold,
                "3 of 4 judged rows support it: FAILS h1: QR 0.457 > 0.100; h2: QR 0.029 < 0.100",
            ),
            f(
                DataSource::Simulated,
                Verdict::Holds,
                "1 of 1 judged rows support it: h1: QR 0.050 < 0.100",
            ),
        ];
        let md = markdown(&r).unwrap();
        let first = md.lines().find(|l| l.starts_with("## ")).unwrap();
        assert_eq!(first, "## At a glance");
        assert!(
            md.contains("| [T3a](#takeaway-3) QR covers under 10% on H1-H4 | does not hold: h1: QR 0.457 > 0.100 | holds: h1: QR 0.050 < 0.100 |"),
            "{md}"
        );
        let page = html(&r).unwrap();
        let glance = page
            .find("<h2 id=\"at-a-glance\">At a glance</h2>")
            .unwrap();
        let nav = page.find("<nav><h2>Contents</h2>").unwrap();
        let folded = page
            .find("<details id=\"findings-the-paper-s-five-takeaways\">")
            .unwrap();
        assert!(glance < nav && nav < folded);
        assert!(
            !page.contains("class=\"beside\""),
            "no figure drawn, none beside"
        );
        // With the figure of Alice against Bob, it sits beside the headline table
        // (issue 33, item 1), on the first screen and not again among the figures.
        r.figures.push(Figure {
            group: FigureGroup::Glance,
            name: "glance_ours".into(),
            caption: "Alice against Bob.".into(),
            svg: "<svg id=\"pair\"></svg>".into(),
        });
        let page = html(&r).unwrap();
        let beside = page.find("<div class=\"beside\"><div><h3>").unwrap();
        let pair = page.find("<svg id=\"pair\">").unwrap();
        assert!(glance < beside && beside < pair && pair < page.find("<nav>").unwrap());
        assert_eq!(page.matches("<svg id=\"pair\">").count(), 1);
        assert!(
            markdown(&r)
                .unwrap()
                .contains("![glance_ours](figures/glance_ours.svg)")
        );
        assert!(page.contains("<h3 id=\"takeaway-3\">Takeaway 3</h3>"));
        assert_eq!(
            page.matches("<details").count(),
            page.matches("</details>").count()
        );
    }

    #[test]
    fn the_report_has_every_table_and_figure() {
        let r = results();
        let md = markdown(&r).unwrap();
        for caption in PAPER_TABLES {
            assert!(md.contains(&format!("### {caption}")), "{caption}");
        }
        assert!(md.contains(
            "![goal_latent_prefs_alice_state](figures/goal_latent_prefs_alice_state.svg)"
        ));
        assert!(md.contains("64 for gridworld/latent_prefs"));
        assert!(md.contains("Monitor thresholds"));
        assert!(md.contains("Not checked: the authors' data was not found"));
        assert!(md.contains(&format!("## {}", figure_claims::TITLE)));
        assert!(!md.contains("NaN"));
        let page = html(&r).unwrap();
        assert!(page.contains("<svg></svg>") && page.contains("A caption."));
    }
}
