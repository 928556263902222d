//! Stage 2: calibrate each setting's controllers on its simulated target
//! users with the paper's methods, and draw the per-user figures.

use std::path::Path;
use teleop_model::AnyPredictor;

use anyhow::{Context as _, Result};
use conformal::MethodKind;
use teleop_model::PredictorKind;
use teleop_sim::{GenerateSpec, generate};

use super::beta::replay_opts;
use super::joystick::{JoystickMapSummary, calibrated_lambda, has_joystick_map, joystick_map};
use super::run_figures::{GLANCE_SETTING, RunFigures, glance_figure, glance_row};
use super::setting::{SeedKey, Setting};
use super::train::Trained;
use crate::compare::CompareRun;
use crate::error_test::ErrorTest;
use crate::figures::BetaLine;
use crate::figures::{Figure, FigureGroup};
use crate::keys::{RunKey, Who};
use crate::paper_data::{PublishedMethod, paper_algorithm};
use crate::paper_tables::paper_coverage_cell;
use crate::replay::{ReplayOutcome, replay_pooled, replay_pooled_at};
use crate::reproduce::options::ReproduceOptions;
use crate::reproduce::progress::Progress;
use crate::results::{BetaSource, DerivedBeta};
use crate::results::{NetworkSummary, RunResult};

/// The runs of the paper's coverage tables, per user: its ACQR and QR (the
/// published loops, on the setting's pool of controllers), its ensemble
/// baseline (the ensemble's own interval), and our exact ACQR.
const RUNS: [(MethodKind, PredictorKind); 4] = [
    (MethodKind::AcqrPaper, PredictorKind::Quantile),
    (MethodKind::QrPaper, PredictorKind::Quantile),
    (MethodKind::Qr, PredictorKind::Ensemble),
    (MethodKind::Acqr, PredictorKind::Quantile),
];

/// How the report names a run of [`RUNS`].
pub(crate) fn run_name(method: MethodKind, predictor: PredictorKind) -> &'static str {
    match paper_algorithm(method, predictor) {
        Some(PublishedMethod::Acqr) => "ACQR",
        Some(PublishedMethod::Qr) => "QR",
        Some(PublishedMethod::Ensemble) => "Ensemble",
        None => "ACQR, exact ACI",
    }
}

/// What calibrating one setting produced.
pub(crate) struct Calibrated {
    pub runs: Vec<RunResult>,
    /// The paper's ACQR per user at the derived beta.
    pub derived_runs: Vec<RunResult>,
    pub figures: Vec<Figure>,
    /// Each user's data, as a comparison run of the setting's first controller.
    pub compare_runs: Vec<CompareRun>,
    /// The joystick uncertainty maps drawn (goal and cup, latent preferences, Alice).
    pub joystick_maps: Vec<JoystickMapSummary>,
}

/// A setting's pool of controllers as replay models.
pub(crate) fn pool_of(trained: &Trained) -> Vec<AnyPredictor> {
    trained
        .controllers
        .iter()
        .cloned()
        .map(AnyPredictor::from)
        .collect()
}

/// One run's result from its replay.
fn run_result(
    setting: &Setting,
    user: Who,
    method: MethodKind,
    beta_source: BetaSource,
    outcome: &ReplayOutcome,
) -> Result<RunResult> {
    let predictor = outcome.report.predictor.kind;
    let paper = match (beta_source, paper_algorithm(method, predictor)) {
        (BetaSource::Paper, Some(a)) => paper_coverage_cell(setting.env, setting.context, user, a)?,
        _ => None,
    };
    let per_network = if outcome.per_model.len() > 1 {
        outcome.per_model.iter().map(NetworkSummary::of).collect()
    } else {
        Vec::new()
    };
    Ok(RunResult {
        env: setting.env,
        context: setting.context,
        user,
        method,
        beta_source,
        report: outcome.report.clone(),
        error_test: ErrorTest::of(&outcome.per_model_tests),
        per_network,
        paper,
    })
}

/// Generates each target user's data (saved under `out/data`), replays it
/// with every method of [`RUNS`] (and the paper's ACQR at the derived beta)
/// and draws the user's figures.
pub(crate) fn calibrate(
    setting: &Setting,
    trained: &Trained,
    betas: &DerivedBeta,
    model_path: &Path,
    opts: &ReproduceOptions,
    out: &Path,
    progress: &mut dyn Progress,
) -> Result<Calibrated> {
    let pool = pool_of(trained);
    let ensemble = [AnyPredictor::Ensemble(trained.ensemble.clone())];
    let mut done = Calibrated {
        runs: Vec::new(),
        derived_runs: Vec::new(),
        figures: Vec::new(),
        compare_runs: Vec::new(),
        joystick_maps: Vec::new(),
    };
    progress.start(
        &format!("calibrate {}", setting.label()),
        (setting.users().len() * (RUNS.len() + 1)) as u64,
    );
    // Alice's and Bob's rows of the first screen's figure, at the paper's beta.
    let mut glance = Vec::new();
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
            done.runs.push(run_result(
                setting,
                user,
                method,
                BetaSource::Paper,
                &outcome,
            )?);
            traces.push(outcome.trace);
            progress.advance(1, method.name());
        }
        let opts = replay_opts(MethodKind::AcqrPaper, betas.derived)?;
        let derived = if betas.per_network.is_empty() {
            replay_pooled(&pool, &data, &opts)?
        } else {
            replay_pooled_at(&pool, &data, &opts, &betas.per_network)?
        };
        done.derived_runs.push(run_result(
            setting,
            user,
            MethodKind::AcqrPaper,
            BetaSource::Derived,
            &derived,
        )?);
        progress.advance(1, "acqr-paper at the derived beta");
        let stem = format!("{}_{user}", setting.label().replace('/', "_"));
        if (setting.env, setting.context) == GLANCE_SETTING && matches!(user, Who::Alice | Who::Bob)
        {
            // The paper's ACQR at the paper's beta, the first network.
            glance.push(glance_row(user, setting.env, &data, &traces[0])?);
        }
        if has_joystick_map(setting.env, setting.context, user)
            && let (Some(net), Some(lambda)) =
                (trained.controllers.first(), calibrated_lambda(&traces[0]))
        {
            let (figure, summary) = joystick_map(
                &format!("{} {user} (ours)", setting.label()),
                &format!("{stem}_ours"),
                net,
                &data,
                lambda,
            )?;
            done.figures.push(figure);
            done.joystick_maps.push(summary);
        }
        done.figures.extend(
            RunFigures {
                label: format!("{} {user}", setting.label()),
                stem,
                env: setting.env,
                context: setting.context,
                data: &data,
                acqr: &derived.trace,
                qr: &traces[1],
                lines: vec![
                    BetaLine {
                        name: BetaSource::Derived.label().into(),
                        // The figures show the first network.
                        value: betas.for_network(0),
                    },
                    BetaLine {
                        name: BetaSource::Paper.label().into(),
                        value: betas.paper,
                    },
                ],
                group: FigureGroup::OurRuns,
                rolling: RUNS
                    .iter()
                    .zip(&traces)
                    .map(|(&(m, p), t)| (run_name(m, p).to_string(), t.as_slice()))
                    .collect(),
            }
            .draw()?,
        );
    }
    progress.finish();
    glance.sort_by(|a, b| a.name.cmp(&b.name));
    done.figures.extend(glance_figure(
        "our simulators",
        "ours",
        &glance,
        setting.beta,
    )?);
    Ok(done)
}
