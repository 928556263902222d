//! Stage 4: replay every run the authors published, in their arithmetic and
//! with our exact calibrator, beside their numbers; keep what the takeaways
//! need (flags, alpha_t, lambda_t, the error test) and draw each ACQR run's
//! figures from the replay.

use std::path::Path;

use anyhow::{Context as _, Result};
use conformal::MethodKind;
use teleop_data::Transitions;

use super::joystick::{JoystickMapSummary, calibrated_lambda, has_joystick_map, joystick_map};
use super::run_figures::{GLANCE_SETTING, RunFigures, glance_figure, glance_row, walls};
use crate::error_test::ErrorTest;
use crate::figure_claims::ReplayedRun;
use crate::figures::{self, BetaLine};
use crate::figures::{Figure, FigureGroup};
use crate::keys::{Context, Env, Who, setting_label};
use crate::paper_data::{PublishedMethod, published_runs, read_published};
use crate::replay::replay;
use crate::reproduce::progress::Progress;
use crate::results::BetaSource;
use crate::results::ConformanceRow;

/// What replaying the authors' runs produced.
pub(crate) struct Replayed {
    pub rows: Vec<ConformanceRow>,
    pub figures: Vec<Figure>,
    pub joystick_maps: Vec<JoystickMapSummary>,
    /// Every ACQR and QR run's trace (with its map, if drawn), for the
    /// figure claims.
    pub runs: Vec<ReplayedRun>,
}

/// Every published run under `root`, replayed paper-exactly (and, for ACQR,
/// with the exact calibrator too).
pub(crate) fn conformance(root: &Path, progress: &mut dyn Progress) -> Result<Replayed> {
    let runs = published_runs();
    progress.start("replay the authors' published runs", runs.len() as u64);
    let mut rows = Vec::new();
    let mut traces: Vec<ReplayedRun> = Vec::new();
    for run in &runs {
        let published = read_published(&root.join(&run.results))?;
        let data = run.load_data(root)?;
        let model = run.load_model(root)?;
        let outcome = replay(&model, &data, &run.options(run.method.paper_method())?)?;
        let r = &outcome.report.summary;
        let exact = (run.method == PublishedMethod::Acqr)
            .then(|| replay(&model, &data, &run.options(MethodKind::Acqr)?))
            .transpose()?
            .map(|o| o.report.summary);
        // The same members as a correct per-joint mixture (the non-paper
        // replay of an ensemble: `CombineMode::Mixture`), their own interval.
        let mixture = (run.method == PublishedMethod::Ensemble)
            .then(|| replay(&model, &data, &run.options(MethodKind::Qr)?))
            .transpose()?
            .map(|o| {
                (
                    o.report.summary.coverage,
                    o.report.summary.mean_interval_size,
                )
            });
        let n = r.n_steps.max(1) as f64;
        rows.push(ConformanceRow {
            run: run.label(),
            env: run.env,
            context: run.context,
            user: run.user,
            method: run.method,
            beta: run.beta,
            published_coverage: published.coverage,
            coverage: r.coverage,
            published_size: published.mean_interval_size,
            size: r.mean_interval_size,
            published_t: published.t_statistic,
            t: published.t_statistic.and(r.ttest.map(|t| t.statistic)),
            exact_aci_coverage: exact.as_ref().map(|d| d.coverage),
            exact_aci_unbounded: exact.as_ref().map(|d| d.n_unbounded),
            mixture,
            fraction_flagged: r.n_flagged as f64 / n,
            mean_alpha: r.mean_alpha,
            mean_lambda: r.mean_lambda,
            mean_error_flagged: r.mean_prediction_error_at_uncertain_states,
            mean_error_unflagged: r.mean_prediction_error_at_certain_states,
            error_test: (run.method == PublishedMethod::Acqr)
                .then(|| ErrorTest::of(&outcome.per_model_tests)),
            trajectory_coverage: r.trajectory_coverage.clone(),
        });
        if run.method != PublishedMethod::Ensemble {
            // The GridWorld cells, for the claims about where on the map a
            // step is (figs. 6 and 9).
            let cells = if run.env == Env::GridWorld {
                (0..data.len())
                    .map(|i| (data.state(i)[0], data.state(i)[1]))
                    .collect()
            } else {
                Vec::new()
            };
            traces.push(ReplayedRun {
                env: run.env,
                context: run.context,
                user: run.user,
                method: run.method,
                beta: run.beta,
                model_dir: run.model_dir.clone(),
                trace: outcome.trace,
                cells,
                joystick: None,
            });
        }
        progress.advance(1, &run.label());
    }
    progress.finish();
    let mut figures = Vec::new();
    let mut joystick_maps = Vec::new();
    // Each map with the index of the ACQR run it was drawn from.
    let mut maps_of: Vec<(usize, JoystickMapSummary)> = Vec::new();
    // Alice's and Bob's rows of the first screen's figure, at their beta.
    let mut glance = Vec::new();
    let mut glance_beta = f64::NAN;
    for run in runs.iter().filter(|r| r.method == PublishedMethod::Acqr) {
        let key = run.key().to_string();
        let index_of = |m: PublishedMethod| {
            traces.iter().position(|t| {
                (t.env, t.context, t.user, t.method) == (run.env, run.context, run.user, m)
            })
        };
        let (Some(acqr_at), Some(qr_at)) = (
            index_of(PublishedMethod::Acqr),
            index_of(PublishedMethod::Qr),
        ) else {
            continue;
        };
        let (acqr, qr) = (&traces[acqr_at].trace, &traces[qr_at].trace);
        let data = run.load_data(root)?;
        let stem = format!("authors_{}", key.replace('/', "_"));
        if (run.env, run.context) == GLANCE_SETTING && matches!(run.user, Who::Alice | Who::Bob) {
            glance.push(glance_row(run.user, run.env, &data, acqr)?);
            glance_beta = run.beta;
        }
        if has_joystick_map(run.env, run.context, run.user)
            && let (Some(net), Some(lambda)) = (
                run.load_model(root)?.as_paper().cloned(),
                calibrated_lambda(acqr),
            )
        {
            let (figure, summary) = joystick_map(
                &format!(
                    "{} {} (authors')",
                    setting_label(run.env, run.context),
                    run.user
                ),
                &stem,
                &net,
                &data,
                lambda,
            )?;
            figures.push(figure);
            maps_of.push((acqr_at, summary.clone()));
            joystick_maps.push(summary);
        }
        figures.extend(
            RunFigures {
                label: format!(
                    "authors' {} {}",
                    setting_label(run.env, run.context),
                    run.user
                ),
                stem,
                env: run.env,
                context: run.context,
                data: &data,
                acqr,
                qr,
                lines: vec![BetaLine {
                    name: BetaSource::Paper.label().into(),
                    value: run.beta,
                }],
                group: FigureGroup::AuthorsRuns,
                rolling: vec![("ACQR".into(), acqr), ("QR".into(), qr)],
            }
            .draw()?,
        );
    }
    glance.sort_by(|a, b| a.name.cmp(&b.name));
    figures.extend(glance_figure(
        "the authors' data",
        "authors",
        &glance,
        glance_beta,
    )?);
    figures.extend(training_panels(root)?);
    for (i, map) in maps_of {
        traces[i].joystick = Some(map);
    }
    Ok(Replayed {
        rows,
        figures,
        joystick_maps,
        runs: traces,
    })
}

/// The demonstrations of a GridWorld training file as cell paths. The
/// authors' `train.csv` numbers its rows straight through (`t` never
/// restarts), so a demonstration ends where the agent jumps: consecutive
/// cells more than one move apart.
fn demonstrations(data: &Transitions) -> Vec<Vec<(f64, f64)>> {
    let mut out: Vec<Vec<(f64, f64)>> = Vec::new();
    for i in 0..data.len() {
        let p = (data.state(i)[0], data.state(i)[1]);
        match out.last_mut() {
            Some(path)
                if path
                    .last()
                    .is_some_and(|q| (p.0 - q.0).abs() + (p.1 - q.1).abs() <= 1.0) =>
            {
                path.push(p)
            }
            _ => out.push(vec![p]),
        }
    }
    out
}

/// The authors' GridWorld training sets (the only D_train they published),
/// each demonstration coloured by the side of the obstacle it passes (latent
/// preferences) or in one colour (control precision).
fn training_panels(root: &Path) -> Result<Vec<Figure>> {
    let mut out = Vec::new();
    for context in [Context::LatentPreferences, Context::ControlPrecision] {
        let path = root
            .join("gridworld")
            .join(context.name())
            .join("train.csv");
        let data =
            Transitions::read_csv(&path).with_context(|| format!("reading {}", path.display()))?;
        let paths: Vec<(usize, Vec<(f64, f64)>)> = demonstrations(&data)
            .into_iter()
            .map(|pts| {
                let above = pts.iter().any(|p| p.1 > 12.5);
                let group = usize::from(context == Context::LatentPreferences && !above);
                (group, pts)
            })
            .collect();
        let label = setting_label(Env::GridWorld, context);
        out.push(Figure {
            group: FigureGroup::TrainingData,
            name: format!("authors_dtrain_{}", label.replace('/', "_")),
            caption: format!(
                "D_train of {label} from the authors' data ({} demonstrations of their train.csv{}). They published no 7-DoF training trajectories. What to look at: the paths the controller learns from, against which a user's path is in or out of distribution.",
                paths.len(),
                if context == Context::LatentPreferences {
                    "; blue above the obstacle, red below"
                } else {
                    ""
                }
            ),
            svg: figures::grid_paths_svg(
                &format!("authors' D_train, {label}"),
                &paths,
                &walls(context),
            )?,
        });
    }
    Ok(out)
}
