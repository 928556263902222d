//! The report of one replay (`cteleop replay --report DIR`, Python's
//! `replay(..., report=DIR)`; issue 33, item 5): the same kind of
//! self-contained page as the reproduction's, for any controller and
//! recording. It draws with the reproduction's figure code: the summary
//! numbers, coverage over time (rolling and per trajectory), the calibrated
//! interval of each action dimension over time with the truth, and U_t
//! against beta with the flagged steps beside alpha_t and lambda_t.

use std::path::{Path, PathBuf};

use anyhow::{Context as _, Result};

use super::{Block, Later, Table, page};
use crate::figures::{self, BetaLine, Figure, FigureGroup};
use crate::replay::{ReplayOutcome, TraceRow};
use crate::reproduce::ROLLING_WINDOW;

/// What the page says the replay was of.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayAbout {
    /// The controller, as given (a path, or several for an ensemble).
    pub model: String,
    /// The recording, as given.
    pub data: String,
    /// The target miscoverage alpha (coverage target `1 - alpha`).
    pub alpha: f64,
}

/// The page's section headings, in order: what a reader (and the tests)
/// can find on every replay report.
pub const REPLAY_SECTIONS: [&str; 4] = [
    "Summary",
    "Coverage over time",
    "Intervals per action dimension",
    "Calibration state: U_t against beta, alpha_t and lambda_t",
];

fn number(x: f64, digits: usize) -> String {
    if x.is_finite() {
        format!("{x:.digits$}")
    } else {
        "-".into()
    }
}

/// A figure of the page (group and file name are not used on this page).
fn figure(name: &str, caption: String, svg: String) -> Figure {
    Figure {
        name: name.into(),
        caption,
        group: FigureGroup::OurRuns,
        svg,
    }
}

/// The figures of the page, in section order (index 0 and 1 coverage, then
/// one per action dimension, then the calibration state).
fn replay_figures(outcome: &ReplayOutcome, target: f64) -> Result<Vec<Figure>> {
    let r = &outcome.report;
    let rows: Vec<&TraceRow> = outcome.trace.iter().collect();
    let errs: Vec<bool> = rows.iter().map(|r| r.err).collect();
    let window = ROLLING_WINDOW.min(errs.len().max(1));
    let rolling = conformal::rolling_coverage(&errs, window)?;
    let mut out = vec![
        figure(
            "rolling_coverage",
            format!(
                "Coverage over the last {window} steps, step by step over the whole recording (every trajectory in \
                 order), against the target {target} (dashed). What to look at: stretches well below the line are \
                 where the intervals missed the intended action many times in a row; the guarantee is long-run."
            ),
            figures::rolling_coverage_svg(
                &format!("{}: rolling coverage ({window} steps)", r.method),
                &[(r.method.to_string(), rolling)],
                target,
            )?,
        ),
        figure(
            "trajectory_coverage",
            format!(
                "Each trajectory's coverage (one dot per trajectory, {} in all; the black bar the median) against the \
                 target {target} (dashed). What to look at: trajectories far below the line, whose user the \
                 calibration failed although the run as a whole may cover.",
                r.summary.trajectory_coverage.len()
            ),
            figures::strip_svg(
                &format!("{}: coverage per trajectory", r.method),
                &[(
                    "every trajectory".into(),
                    r.summary.trajectory_coverage.clone(),
                )],
                target,
            )?,
        ),
    ];
    let dims = rows.first().map_or(0, |r| r.truth.len());
    for d in 0..dims {
        out.push(figure(
            &format!("interval_{d}"),
            format!(
                "The calibrated interval of action dimension {d} (orange band) at every step against the intended \
                 action (black), in the recording's units for it (a joint velocity in rad/s for a 7-DoF arm). What to \
                 look at: where the black line leaves the band (a miss) and where the band widens (the calibrator \
                 raising lambda_t after misses)."
            ),
            figures::intervals_svg(
                &format!("{}: interval of action {d}", r.method),
                &rows,
                &[],
                d,
                &format!("action {d} (recording's units)"),
            )?,
        ));
    }
    out.push(figure(
        "calibration_state",
        format!(
            "alpha_t, lambda_t and U_t (action units) at every step, with beta = {} (black line on U_t); steps with \
             U_t above beta, the ones the monitor flags ({} of {}), in the orange band along each panel's bottom. What \
             to look at: where the flags cluster, and whether alpha_t and lambda_t settle.",
            r.beta, r.summary.n_flagged, r.summary.n_steps
        ),
        figures::calibration_state_svg(
            &format!("{}: calibration over time", r.method),
            &rows,
            &[BetaLine {
                name: "beta".into(),
                value: r.beta,
            }],
        )?,
    ));
    Ok(out)
}

/// The summary numbers of the replay.
fn summary_table(outcome: &ReplayOutcome, about: &ReplayAbout) -> Table {
    let r = &outcome.report;
    let m = &r.summary;
    let p = &r.predictor;
    let test = match (&m.ttest, &m.welch_ttest) {
        (Some(t), Some(w)) => format!(
            "flagged {} vs unflagged {}: Student t({}) = {:.3}, p {}; Welch t({:.1}) = {:.3}, p {}",
            number(m.mean_prediction_error_at_uncertain_states, 5),
            number(m.mean_prediction_error_at_certain_states, 5),
            t.df,
            t.statistic,
            crate::format_p(t.pvalue),
            w.df,
            w.statistic,
            crate::format_p(w.pvalue)
        ),
        _ => "none (fewer than two flagged or unflagged steps)".into(),
    };
    let rows = [
        ("controller", about.model.clone()),
        (
            "predictor",
            format!(
                "{} ({}; state {}, input {}, action {})",
                p.engine.name(),
                p.kind.name(),
                p.state_dim,
                p.input_dim,
                p.action_dim
            ),
        ),
        ("recording", about.data.clone()),
        (
            "method",
            format!(
                "{}{}",
                r.method,
                if r.paper_exact { " (paper-exact)" } else { "" }
            ),
        ),
        (
            "steps, trajectories",
            format!("{}, {}", m.n_steps, m.n_trajectories),
        ),
        (
            "coverage (target)",
            format!("{} ({})", number(m.coverage, 4), 1.0 - about.alpha),
        ),
        (
            "mean interval size (std)",
            format!(
                "{} ({})",
                number(m.mean_interval_size, 6),
                number(m.std_interval_size, 6)
            ),
        ),
        ("unbounded steps", m.n_unbounded.to_string()),
        (
            "flagged steps (U_t > beta)",
            format!("{} of {} at beta = {}", m.n_flagged, m.n_steps, r.beta),
        ),
        ("longest miss streak", m.longest_miss_streak.to_string()),
        (
            "labels (query policy)",
            format!("{} of {} ({})", r.labels, m.n_steps, r.query),
        ),
        ("prediction error test", test),
    ];
    Table {
        caption: "The replay's numbers".into(),
        header: vec!["".into(), "value".into()],
        rows: rows.into_iter().map(|(k, v)| vec![k.into(), v]).collect(),
        note: "Coverage is over every step (the recording knows every intended action), whatever the query policy \
               asked; the error test compares the prediction error at flagged and unflagged steps."
            .into(),
    }
}

/// The page's HTML.
fn replay_html(outcome: &ReplayOutcome, about: &ReplayAbout) -> Result<String> {
    let figures = replay_figures(outcome, 1.0 - about.alpha)?;
    let [summary, coverage, intervals, state] = REPLAY_SECTIONS;
    let dims = figures.len().saturating_sub(3);
    let mut b = vec![
        Block::H2(summary.into()),
        Block::Table(summary_table(outcome, about)),
        Block::H2(coverage.into()),
    ];
    b.extend(figures[..2].iter().map(Block::Figure));
    b.push(Block::H2(intervals.into()));
    b.extend(figures[2..2 + dims].iter().map(Block::Figure));
    b.push(Block::H2(state.into()));
    b.extend(figures[2 + dims..].iter().map(Block::Figure));
    Ok(page(
        "conformal-teleop replay",
        &format!(
            "Replay of {} on {}",
            super::escape(&about.model),
            super::escape(&about.data)
        ),
        b,
        Later::Open,
    ))
}

/// Writes `dir/report.html` (creating `dir`), atomically, and returns its
/// path: one self-contained page (figures inlined, nothing fetched).
pub fn write_replay_report(
    outcome: &ReplayOutcome,
    about: &ReplayAbout,
    dir: &Path,
) -> Result<PathBuf> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let html = replay_html(outcome, about)?;
    let path = dir.join("report.html");
    teleop_data::write_atomic(&path, |w| w.write_all(html.as_bytes()))
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::replay::{ReplayOptions, replay};
    use teleop_model::{AnyPredictor, ControllerConfig, QuantileController};
    use teleop_session::SessionSettings;
    use teleop_sim::{Context, Env, GenerateSpec, Who, generate};

    #[test]
    fn a_replay_report_has_every_section_and_a_figure_per_action_dimension() {
        let spec = GenerateSpec::new(Env::GridWorld, Context::LatentPreferences, Who::Alice, 0);
        let data = generate(&spec).unwrap().to_transitions().unwrap();
        let net =
            AnyPredictor::from(QuantileController::init(ControllerConfig::GRIDWORLD, 1).unwrap());
        let settings = SessionSettings::new()
            .method("acqr".parse().unwrap())
            .beta(0.5)
            .check()
            .unwrap();
        let outcome = replay(&net, &data, &ReplayOptions::new(settings)).unwrap();
        let about = ReplayAbout {
            model: "net <1>.safetensors".into(),
            data: "alice.csv".into(),
            alpha: 0.1,
        };
        let dir = tempfile::tempdir().unwrap();
        let path = write_replay_report(&outcome, &about, &dir.path().join("rep")).unwrap();
        assert_eq!(path, dir.path().join("rep/report.html"));
        let html = std::fs::read_to_string(&path).unwrap();
        assert!(html.contains("Replay of net &lt;1&gt;.safetensors on alice.csv"));
        let mut at = 0;
        for section in REPLAY_SECTIONS {
            let found = html[at..]
                .find(&format!(">{}</h2>", super::super::escape(section)))
                .unwrap_or_else(|| panic!("{section} missing or out of order"));
            at += found;
        }
        // Two coverage figures, one per action dimension (GridWorld: 2), the state.
        assert_eq!(html.matches("<figure>").count(), 2 + 2 + 1);
        assert_eq!(html.matches("What to look at").count(), 5);
        assert!(html.contains("time (steps)") && html.contains("U_t (action units)"));
        // Later sections stay open on this short page; nothing is fetched.
        assert!(
            html.contains("<details id=\"coverage-over-time\" open>"),
            "{html}"
        );
        for needle in ["<script", "<link", "src=\"http", "href=\"http"] {
            assert!(!html.contains(needle), "{needle}");
        }
        let steps = outcome.report.summary.n_steps;
        assert!(html.contains(&format!("{steps}, ")), "the step count");
    }
}
