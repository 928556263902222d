//! `cteleop reproduce`: every experiment of the paper on our simulators,
//! plus the authors' own data when it is at hand, as named stages:
//!
//! 1. [`train`]: each setting's quantile controllers and ensemble, on a
//!    simulated training population;
//! 2. [`calibrate`]: each setting's target users with the paper's methods
//!    (the coverage and prediction-error tables), with their figures;
//! 3. [`schemes`]: coverage per input scheme, simulated and the authors' human labels;
//! 4. [`authors`]: the authors' published runs, replayed;
//! 5. the calibrator comparison ([`crate::compare`]) on both;
//! 6. the paper's findings ([`crate::findings`]).

mod authors;
mod calibrate;
mod schemes;
mod setting;
mod train;

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Result;
use conformal::MethodKind;
use serde::Serialize;
use teleop_sim::{GenerateSpec, generate};

use crate::compare::{CompareRow, CompareRun, compare, compared_methods, paper_compare_runs};
use crate::findings::{Finding, findings};
use crate::keys::{Context, DataSource, Env, Goal, SchemeKey, Who, setting_label};
use crate::paper_data::PublishedMethod;
use crate::paper_tables::{PaperCell, PaperErrorRow, paper_error_row};
use crate::replay::{ReplayModel, ReplayReport};
use setting::{SETTINGS, SeedKey};

/// Settings of a reproduction.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReproduceOptions {
    /// Smaller datasets and fewer epochs, same pipeline.
    pub quick: bool,
    /// Seed of every random choice.
    pub seed: u64,
    /// The authors' data folder, if any.
    pub paper_data: Option<PathBuf>,
}

/// Where a reproduction reports its progress (the binary draws bars).
pub trait Progress {
    /// A new stage with `total` units of work.
    fn start(&mut self, label: &str, total: u64);
    /// `n` units done; `message` is a short status (e.g. the loss).
    fn advance(&mut self, n: u64, message: &str);
    /// The stage is over.
    fn finish(&mut self);
}

/// Progress that goes nowhere.
#[derive(Debug, Default)]
pub struct NoProgress;

impl Progress for NoProgress {
    fn start(&mut self, _: &str, _: u64) {}
    fn advance(&mut self, _: u64, _: &str) {}
    fn finish(&mut self) {}
}

/// One calibration run: a method on a simulated user's data.
#[derive(Debug, Clone, Serialize)]
pub struct RunResult {
    /// Environment.
    pub env: Env,
    /// Uncertainty context.
    pub context: Context,
    /// Target user.
    pub user: Who,
    /// The method (`acqr-paper` and `qr-paper` are the paper's ACQR and QR,
    /// `qr` on the ensemble predictor its ensemble baseline, `acqr` our exact ACQR).
    pub method: MethodKind,
    /// Our metrics (with the predictor kind).
    pub report: ReplayReport,
    /// The paper's coverage and interval length for this cell, if it has one.
    pub paper: Option<PaperCell>,
}

impl RunResult {
    /// `env/context`.
    pub fn setting(&self) -> String {
        setting_label(self.env, self.context)
    }

    /// The paper's algorithm this run stands for, if it is one of its rows.
    pub fn paper_algorithm(&self) -> Option<PublishedMethod> {
        calibrate::paper_algorithm(self.method, self.report.predictor)
    }

    /// The paper's prediction-error row for this run's user and setting.
    pub fn paper_error(&self) -> Result<Option<PaperErrorRow>> {
        paper_error_row(self.env, self.context, self.user)
    }
}

/// Coverage of one input scheme on one goal.
#[derive(Debug, Clone, Serialize)]
pub struct SchemeResult {
    /// Data source.
    pub source: DataSource,
    /// Input scheme.
    pub scheme: SchemeKey,
    /// Goal.
    pub goal: Goal,
    /// Calibration method.
    pub method: MethodKind,
    /// Steps in the trajectory.
    pub n_steps: u64,
    /// Coverage.
    pub coverage: f64,
    /// Fraction of steps flagged.
    pub fraction_flagged: f64,
    /// Fraction of steps whose interval was unbounded.
    pub fraction_unbounded: f64,
    /// Monitor threshold.
    pub beta: f64,
}

/// One published run replayed paper-exactly.
#[derive(Debug, Clone, Serialize)]
pub struct ConformanceRow {
    /// `env/context/method/user`.
    pub run: String,
    /// Published coverage.
    pub published_coverage: f64,
    /// Ours.
    pub coverage: f64,
    /// Published mean interval size.
    pub published_size: f64,
    /// Ours.
    pub size: f64,
    /// Published t statistic, if any.
    pub published_t: Option<f64>,
    /// Ours.
    pub t: Option<f64>,
    /// Our default (exact ACI) coverage on the same data, for ACQR runs.
    pub exact_aci_coverage: Option<f64>,
    /// Steps whose exact-ACI interval was unbounded.
    pub exact_aci_unbounded: Option<u64>,
}

/// A named SVG figure.
#[derive(Debug, Clone, Serialize)]
pub struct Figure {
    /// File stem under `figures/`.
    pub name: String,
    /// Caption.
    pub caption: String,
    /// SVG text (not serialised into results.json).
    #[serde(skip)]
    pub svg: String,
}

/// Everything a reproduction measured.
#[derive(Debug, Clone, Serialize)]
pub struct Results {
    /// The options it ran with.
    pub options: ReproduceOptions,
    /// Training rows per setting.
    pub training_rows: Vec<(String, usize)>,
    /// Every calibration run on the simulators.
    pub runs: Vec<RunResult>,
    /// Coverage per input scheme.
    pub schemes: Vec<SchemeResult>,
    /// The authors' published runs, replayed (when their data is present).
    pub conformance: Vec<ConformanceRow>,
    /// Every calibrator on every simulated run (issue 6's comparison).
    pub comparison_simulated: Vec<CompareRow>,
    /// Every calibrator on the authors' published runs and human labels.
    pub comparison_authors: Vec<CompareRow>,
    /// The paper's findings, checked.
    pub findings: Vec<Finding>,
    /// Controllers pooled per setting, for the settings that pool more than one
    /// (GridWorld; see `replay_pooled`).
    pub pooled_nets: Vec<(String, u64)>,
    /// Figures.
    pub figures: Vec<Figure>,
    /// Wall time in seconds (printed, not written: the files depend only on
    /// the code, the options and the seed).
    #[serde(skip)]
    pub seconds: f64,
}

/// What stages 1 and 2 produced over every setting.
struct Simulated {
    training_rows: Vec<(String, usize)>,
    runs: Vec<RunResult>,
    figures: Vec<Figure>,
    compare_runs: Vec<CompareRun>,
    /// The goal-reaching latent-preference controller, for the input schemes.
    goal_model: Option<ReplayModel>,
}

/// Stages 1 and 2: train and calibrate every setting.
fn simulate(opts: &ReproduceOptions, out: &Path, progress: &mut dyn Progress) -> Result<Simulated> {
    let mut sim = Simulated {
        training_rows: Vec::new(),
        runs: Vec::new(),
        figures: Vec::new(),
        compare_runs: Vec::new(),
        goal_model: None,
    };
    for setting in &SETTINGS {
        let mut spec = GenerateSpec::new(
            setting.env,
            setting.context,
            Who::Train,
            SeedKey::TrainingData(*setting).seed(opts.seed),
        );
        spec.counts = Some(setting.counts(spec.counts(), opts.quick));
        let train_data = generate(&spec)?.to_transitions()?;
        sim.training_rows.push((setting.label(), train_data.len()));
        let trained = train::train(setting, &train_data, opts, out, progress)?;
        let model_path = train::model_dir(out, setting).join("controller.safetensors");
        let done = calibrate::calibrate(setting, &trained, &model_path, opts, out, progress)?;
        sim.runs.extend(done.runs);
        sim.figures.extend(done.figures);
        sim.compare_runs.extend(done.compare_runs);
        if setting.env == Env::Goal && setting.context == Context::LatentPreferences {
            sim.goal_model = trained
                .controllers
                .into_iter()
                .next()
                .map(ReplayModel::Quantile);
        }
    }
    Ok(sim)
}

/// Runs every experiment. Trained models are saved under `out/models`.
pub fn reproduce(
    opts: &ReproduceOptions,
    out: &Path,
    progress: &mut dyn Progress,
) -> Result<Results> {
    let started = Instant::now();
    let sim = simulate(opts, out, progress)?;
    let mut figures = sim.figures;
    let mut scheme_rows = match &sim.goal_model {
        Some(model) => schemes::simulated(model, opts, progress)?,
        None => Vec::new(),
    };
    let mut conformance = Vec::new();
    if let Some(root) = &opts.paper_data {
        scheme_rows.extend(schemes::authors(root)?);
        conformance = authors::conformance(root, progress)?;
    }
    figures.extend(schemes::figures(&scheme_rows)?);
    progress.start("compare calibrators (simulators)", 1);
    let comparison_simulated = compare(&sim.compare_runs, &compared_methods())?;
    progress.finish();
    let mut comparison_authors = Vec::new();
    if let Some(root) = &opts.paper_data {
        progress.start("compare calibrators (authors' data)", 1);
        comparison_authors = compare(&paper_compare_runs(root), &compared_methods())?;
        progress.finish();
    }
    let findings = findings(&sim.runs);
    Ok(Results {
        options: opts.clone(),
        training_rows: sim.training_rows,
        runs: sim.runs,
        schemes: scheme_rows,
        conformance,
        comparison_simulated,
        comparison_authors,
        findings,
        pooled_nets: SETTINGS
            .iter()
            .filter(|s| s.pooled_nets() > 1)
            .map(|s| (s.label(), s.pooled_nets()))
            .collect(),
        figures,
        seconds: started.elapsed().as_secs_f64(),
    })
}
