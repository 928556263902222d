//! Stage 2: calibrate each setting's controllers on its simulated target
//! users with the paper's methods, and draw the per-user figures.

use std::path::Path;

use anyhow::{Context as _, Result};
use conformal::MethodKind;
use teleop_data::Transitions;
use teleop_model::PredictorKind;
use teleop_session::SessionSettings;
use teleop_sim::{Gen3, GenerateSpec, generate, joints_from_slice};

use super::setting::{SeedKey, Setting};
use super::train::Trained;
use super::{Figure, Progress, ReproduceOptions, RunResult};
use crate::compare::CompareRun;
use crate::figures;
use crate::keys::{Env, RunKey, Who};
use crate::paper_data::PublishedMethod;
use crate::paper_tables::paper_coverage_cell;
use crate::replay::{ReplayModel, ReplayOptions, TraceRow, replay_pooled};

/// The runs of the paper's coverage tables, per user: its ACQR and QR (the
/// published loops, on the setting's pool of controllers), its ensemble
/// baseline (the ensemble's own interval), and our exact ACQR.
const RUNS: [(MethodKind, PredictorKind); 4] = [
    (MethodKind::AcqrPaper, PredictorKind::Quantile),
    (MethodKind::QrPaper, PredictorKind::Quantile),
    (MethodKind::Qr, PredictorKind::Ensemble),
    (MethodKind::Acqr, PredictorKind::Quantile),
];

/// The paper's algorithm a run stands for, if it is one of the paper's rows.
pub(crate) fn paper_algorithm(
    method: MethodKind,
    predictor: PredictorKind,
) -> Option<PublishedMethod> {
    match (method, predictor) {
        (MethodKind::AcqrPaper, PredictorKind::Quantile) => Some(PublishedMethod::Acqr),
        (MethodKind::QrPaper, PredictorKind::Quantile) => Some(PublishedMethod::Qr),
        (MethodKind::Qr | MethodKind::QrPaper, PredictorKind::Ensemble) => {
            Some(PublishedMethod::Ensemble)
        }
        _ => None,
    }
}

/// Replay options of `method` at `beta`.
pub(crate) fn replay_opts(method: MethodKind, beta: f64) -> Result<ReplayOptions> {
    let settings = SessionSettings::new()
        .method(method.spec())
        .beta(beta)
        .check()?;
    Ok(ReplayOptions::new(settings))
}

/// What calibrating one setting produced.
pub(crate) struct Calibrated {
    pub runs: Vec<RunResult>,
    pub figures: Vec<Figure>,
    /// Each user's data, as a comparison run of the setting's first controller.
    pub compare_runs: Vec<CompareRun>,
}

/// Generates each target user's data (saved under `out/data`), replays it
/// with every method of [`RUNS`] and draws the user's figures.
pub(crate) fn calibrate(
    setting: &Setting,
    trained: &Trained,
    model_path: &Path,
    opts: &ReproduceOptions,
    out: &Path,
    progress: &mut dyn Progress,
) -> Result<Calibrated> {
    let pool: Vec<ReplayModel> = trained
        .controllers
        .iter()
        .cloned()
        .map(ReplayModel::Quantile)
        .collect();
    let ensemble = [ReplayModel::Ensemble(trained.ensemble.clone())];
    let mut done = Calibrated {
        runs: Vec::new(),
        figures: Vec::new(),
        compare_runs: Vec::new(),
    };
    progress.start(
        &format!("calibrate {}", setting.label()),
        (setting.users().len() * RUNS.len()) as u64,
    );
    for &user in setting.users() {
        let mut spec = GenerateSpec::new(
            setting.env,
            setting.context,
            user,
            SeedKey::UserData(*setting, user).seed(opts.seed),
        );
        spec.counts = Some(setting.counts(spec.counts(), opts.quick));
        let data = generate(&spec)?.to_transitions()?;
        let data_path = out
            .join("data")
            .join(format!("{}_{user}.csv", setting.label().replace('/', "_")));
        if let Some(dir) = data_path.parent() {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        data.write_csv(&data_path)?;
        let key = RunKey::User {
            env: setting.env,
            context: setting.context,
            user,
        };
        done.compare_runs.push(CompareRun {
            key,
            models: vec![model_path.to_path_buf()],
            data: data_path,
            group: None,
            beta: setting.beta,
            warm_start: None,
        });
        let mut traces = Vec::new();
        for (method, predictor) in RUNS {
            let models = match predictor {
                PredictorKind::Ensemble => ensemble.as_slice(),
                _ => pool.as_slice(),
            };
            let outcome = replay_pooled(models, &data, &replay_opts(method, setting.beta)?)?;
            let paper = match paper_algorithm(method, predictor) {
                Some(a) => paper_coverage_cell(setting.env, setting.context, user, a)?,
                None => None,
            };
            done.runs.push(RunResult {
                env: setting.env,
                context: setting.context,
                user,
                method,
                report: outcome.report,
                paper,
            });
            traces.push(outcome.trace);
            progress.advance(1, method.name());
        }
        done.figures
            .extend(figures_for(setting, user, &data, &traces[0], &traces[1])?);
    }
    progress.finish();
    Ok(done)
}

fn first_trajectory(trace: &[TraceRow]) -> Vec<&TraceRow> {
    match trace.first() {
        Some(f) => trace
            .iter()
            .take_while(|r| r.trajectory == f.trajectory)
            .collect(),
        None => Vec::new(),
    }
}

/// The joint whose intended action varies most over `rows`.
fn busiest_joint(rows: &[&TraceRow]) -> usize {
    let dim = rows.first().map_or(0, |r| r.truth.len());
    (0..dim)
        .max_by(|&a, &b| {
            let var = |d: usize| {
                let m = rows.iter().map(|r| r.truth[d]).sum::<f64>() / rows.len() as f64;
                rows.iter().map(|r| (r.truth[d] - m).powi(2)).sum::<f64>()
            };
            var(a).total_cmp(&var(b))
        })
        .unwrap_or(0)
}

fn path_points(env: Env, data: &Transitions, rows: usize) -> Result<Vec<(f64, f64)>> {
    let arm = Gen3::new();
    (0..rows)
        .map(|i| match env {
            Env::GridWorld => Ok((data.state(i)[0], data.state(i)[1])),
            _ => {
                let q = joints_from_slice(&data.state(i)[..7])?;
                let p = arm.position(&q);
                Ok((p.x, p.y))
            }
        })
        .collect()
}

/// A user's three figures: ACQR's calibration state, ACQR's against QR's
/// intervals, the path with flagged steps.
fn figures_for(
    setting: &Setting,
    user: Who,
    data: &Transitions,
    acqr: &[TraceRow],
    qr: &[TraceRow],
) -> Result<Vec<Figure>> {
    let label = format!("{} {user}", setting.label());
    let stem = format!("{}_{user}", setting.label().replace('/', "_"));
    let a = first_trajectory(acqr);
    let q = first_trajectory(qr);
    let joint = busiest_joint(&a);
    let flagged: Vec<bool> = a.iter().map(|r| r.flagged).collect();
    let pts = path_points(setting.env, data, a.len())?;
    let (x_desc, y_desc, square) = match setting.env {
        Env::GridWorld => ("x (cell)", "y (cell)", Some((-0.5, 24.5))),
        _ => ("x (m)", "y (m)", None),
    };
    Ok(vec![
        Figure {
            name: format!("{stem}_state"),
            caption: format!(
                "{label}: ACQR's alpha_t, lambda_t and U_t over the first trajectory; beta = {} and flagged steps (orange band) marked.",
                setting.beta
            ),
            svg: figures::calibration_state_svg(
                &format!("{label}: calibration over time"),
                &a,
                setting.beta,
            )?,
        },
        Figure {
            name: format!("{stem}_intervals"),
            caption: format!(
                "{label}: calibrated (ACQR) and uncalibrated (QR) intervals of action {joint} against the intended action."
            ),
            svg: figures::intervals_svg(
                &format!("{label}: intervals, action {joint}"),
                &a,
                &q,
                joint,
            )?,
        },
        Figure {
            name: format!("{stem}_path"),
            caption: format!(
                "{label}: the first trajectory ({}), flagged steps (U > {}) in orange.",
                if setting.env == Env::GridWorld {
                    "GridWorld cells"
                } else {
                    "end effector seen from above"
                },
                setting.beta
            ),
            svg: figures::path_svg(
                &format!("{label}: flagged steps"),
                &pts,
                &flagged,
                x_desc,
                y_desc,
                square,
            )?,
        },
    ])
}
