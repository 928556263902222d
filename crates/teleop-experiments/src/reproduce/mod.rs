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
mod beta;
mod calibrate;
mod joystick;
mod loso;
mod run_figures;
mod schemes;
mod setting;
mod train;

pub use beta::{BetaSource, DERIVED_BETA_QUANTILE, DerivedBeta};
pub use joystick::JoystickMapSummary;
pub use loso::{Loso, LosoRow, PidSetting};

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context as _, Result};
use conformal::{MethodKind, RunSummary};
use serde::Serialize;
use teleop_sim::{GenerateSpec, generate, render_svg};

use crate::compare::{CompareRow, CompareRun, compare, compared_methods, paper_compare_runs};
use crate::error_test::ErrorTest;
use crate::findings::{Evidence, Finding, findings};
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
    /// The web UI's labels folder, whose per-query timings fill our column
    /// of the Labeling Cost table, if any.
    pub labels: Option<PathBuf>,
}

/// One person's labelling cost, from the label mode's per-query timings.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LabelingCost {
    /// Who labelled.
    pub person: String,
    /// Queries answered.
    pub queries: u64,
    /// Mean seconds per query (the paper's measure).
    pub seconds_per_query: f64,
    /// Median seconds per query.
    pub median_seconds: f64,
}

/// The labelling cost of every person in `dir`.
fn labeling_cost(dir: &Path) -> Result<Vec<LabelingCost>> {
    let costs = teleop_data::read_query_costs(dir)
        .with_context(|| format!("reading the labels' timings in {}", dir.display()))?;
    Ok(teleop_data::cost_per_person(&costs)
        .into_iter()
        .map(|p| LabelingCost {
            person: p.person,
            queries: p.queries,
            seconds_per_query: p.seconds_per_query,
            median_seconds: p.median_seconds,
        })
        .collect())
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
    /// Which threshold the monitor used (`report.beta` is its value).
    pub beta_source: BetaSource,
    /// Our metrics (with the predictor kind). For a pooled setting the
    /// summary has no t-test: see `error_test`.
    pub report: ReplayReport,
    /// The flagged-vs-unflagged error test on the right unit (per network).
    pub error_test: ErrorTest,
    /// Each pooled network's own numbers (empty for a single network).
    pub per_network: Vec<NetworkSummary>,
    /// The paper's coverage and interval length for this cell, if it has one.
    pub paper: Option<PaperCell>,
}

/// One pooled network's run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NetworkSummary {
    /// Coverage.
    pub coverage: f64,
    /// Mean interval size over bounded steps.
    pub mean_interval_size: f64,
    /// Mean `lambda_t`, if the method has one.
    pub mean_lambda: Option<f64>,
}

impl NetworkSummary {
    /// A network's numbers from its run.
    pub fn of(s: &RunSummary) -> Self {
        Self {
            coverage: s.coverage,
            mean_interval_size: s.mean_interval_size,
            mean_lambda: s.mean_lambda,
        }
    }
}

impl RunResult {
    /// `env/context`.
    pub fn setting(&self) -> String {
        setting_label(self.env, self.context)
    }

    /// The paper's algorithm this run stands for, if it is one of its rows.
    pub fn paper_algorithm(&self) -> Option<PublishedMethod> {
        calibrate::paper_algorithm(self.method, self.report.predictor.kind)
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
    /// Monitor threshold (the paper's for the goal).
    pub beta: f64,
    /// The controller's derived beta, where one exists (our controller).
    pub derived_beta: Option<f64>,
    /// Fraction of steps flagged at the derived beta.
    pub fraction_flagged_at_derived_beta: Option<f64>,
    /// `U_t` per step, for the flag timelines (not written to results.json).
    #[serde(skip)]
    pub uncertainty: Vec<f64>,
}

impl SchemeResult {
    /// The fraction of steps flagged at `source`'s beta, if there is one.
    pub fn fraction_flagged_at(&self, source: BetaSource) -> Option<f64> {
        match source {
            BetaSource::Paper => Some(self.fraction_flagged),
            BetaSource::Derived => self.fraction_flagged_at_derived_beta,
        }
    }
}

/// One published run replayed paper-exactly.
#[derive(Debug, Clone, Serialize)]
pub struct ConformanceRow {
    /// `env/context/method/user`.
    pub run: String,
    /// Environment.
    pub env: Env,
    /// Uncertainty context.
    pub context: Context,
    /// Target user.
    pub user: Who,
    /// The published method.
    pub method: PublishedMethod,
    /// The run's beta (the paper's).
    pub beta: f64,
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
    /// Fraction of steps flagged at the run's beta.
    pub fraction_flagged: f64,
    /// Mean `alpha_t` (ACQR runs).
    pub mean_alpha: Option<f64>,
    /// Mean `lambda_t` (ACQR runs).
    pub mean_lambda: Option<f64>,
    /// Mean prediction error at flagged steps (NaN: none).
    pub mean_error_flagged: f64,
    /// Mean prediction error at unflagged steps.
    pub mean_error_unflagged: f64,
    /// Student's and Welch's tests of the two (ACQR runs).
    pub error_test: Option<ErrorTest>,
    /// Coverage of each trajectory.
    pub trajectory_coverage: Vec<f64>,
}

/// Where in the report a figure belongs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FigureGroup {
    /// The joystick uncertainty maps (paper fig. 1).
    JoystickMap,
    /// Training populations (the D_train panels of figs. 3, 4 and 9).
    TrainingData,
    /// Our simulated users' runs (figs. 3-9).
    OurRuns,
    /// The authors' published runs, replayed.
    AuthorsRuns,
    /// Input schemes: coverage bars and flag timelines (figs. 5 and 11).
    InputSchemes,
    /// Per-trajectory coverage (beyond the paper).
    TrajectoryCoverage,
}

impl FigureGroup {
    /// Every group, in report order.
    pub const ALL: [FigureGroup; 6] = [
        FigureGroup::JoystickMap,
        FigureGroup::TrainingData,
        FigureGroup::OurRuns,
        FigureGroup::AuthorsRuns,
        FigureGroup::InputSchemes,
        FigureGroup::TrajectoryCoverage,
    ];

    /// The report's heading for the group.
    pub fn heading(self) -> &'static str {
        match self {
            FigureGroup::JoystickMap => {
                "Figure 1: where in the joystick's input space the robot is unsure"
            }
            FigureGroup::TrainingData => {
                "D_train: the training populations (figs. 3, 4 and 9, left)"
            }
            FigureGroup::OurRuns => {
                "Our simulated users: calibration over time, intervals, flagged paths, rolling coverage (figs. 3-9)"
            }
            FigureGroup::AuthorsRuns => {
                "The authors' published runs, replayed (figs. 3-9 from their data)"
            }
            FigureGroup::InputSchemes => {
                "Input schemes: coverage and flag timelines (figs. 5 and 11)"
            }
            FigureGroup::TrajectoryCoverage => "Per-trajectory coverage (beyond the paper)",
        }
    }
}

/// A named SVG figure.
#[derive(Debug, Clone, Serialize)]
pub struct Figure {
    /// File stem under `figures/`.
    pub name: String,
    /// Caption.
    pub caption: String,
    /// Where in the report it belongs.
    pub group: FigureGroup,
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
    /// Each setting's paper beta and the beta derived from its controller's
    /// held-out training-population data.
    pub betas: Vec<DerivedBeta>,
    /// Every calibration run on the simulators, at the paper's beta.
    pub runs: Vec<RunResult>,
    /// The paper's ACQR on every simulated user at the derived beta.
    pub runs_at_derived_beta: Vec<RunResult>,
    /// Coverage per input scheme.
    pub schemes: Vec<SchemeResult>,
    /// The authors' published runs, replayed (when their data is present).
    pub conformance: Vec<ConformanceRow>,
    /// Every calibrator on every simulated run (issue 6's comparison).
    pub comparison_simulated: Vec<CompareRow>,
    /// Every calibrator on the authors' published runs and human labels.
    pub comparison_authors: Vec<CompareRow>,
    /// The method a live session starts with, measured on cold starts
    /// (`crate::live_default`).
    pub live_default: crate::live_default::LiveDefault,
    /// The joystick uncertainty maps (paper fig. 1), ours and the authors'.
    pub joystick_maps: Vec<JoystickMapSummary>,
    /// persistent-pid left one scheme out on the human labels (authors' data).
    pub leave_one_scheme_out: Option<Loso>,
    /// Our labelling cost per person (from `labels`; empty: not measured).
    pub labeling_cost: Vec<LabelingCost>,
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

/// Demonstrations per preference in a D_train panel.
const DTRAIN_PER_GROUP: usize = 8;

/// What stages 1 and 2 produced over every setting.
struct Simulated {
    training_rows: Vec<(String, usize)>,
    betas: Vec<DerivedBeta>,
    runs: Vec<RunResult>,
    derived_runs: Vec<RunResult>,
    figures: Vec<Figure>,
    compare_runs: Vec<CompareRun>,
    joystick_maps: Vec<JoystickMapSummary>,
    /// The goal-reaching latent-preference controller, for the input schemes.
    goal_model: Option<ReplayModel>,
}

/// Stages 1 and 2: train and calibrate every setting.
fn simulate(opts: &ReproduceOptions, out: &Path, progress: &mut dyn Progress) -> Result<Simulated> {
    let mut sim = Simulated {
        training_rows: Vec::new(),
        betas: Vec::new(),
        runs: Vec::new(),
        derived_runs: Vec::new(),
        figures: Vec::new(),
        compare_runs: Vec::new(),
        joystick_maps: Vec::new(),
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
        let population = generate(&spec)?;
        sim.figures.push(Figure {
            group: FigureGroup::TrainingData,
            name: format!("dtrain_{}", setting.label().replace('/', "_")),
            caption: format!(
                "D_train of {} (paper figs. 3, 4 and 9, left): {DTRAIN_PER_GROUP} demonstrations of each preference of our simulated training population.",
                setting.label()
            ),
            svg: render_svg(setting.env, setting.context, &population, DTRAIN_PER_GROUP)?,
        });
        let train_data = population.to_transitions()?;
        sim.training_rows.push((setting.label(), train_data.len()));
        let trained = train::train(setting, &train_data, opts, out, progress)?;
        let betas = beta::derive(setting, &calibrate::pool_of(&trained), opts, progress)?;
        let model_path = train::model_dir(out, setting).join("controller.safetensors");
        let done =
            calibrate::calibrate(setting, &trained, &betas, &model_path, opts, out, progress)?;
        sim.betas.push(betas);
        sim.runs.extend(done.runs);
        sim.derived_runs.extend(done.derived_runs);
        sim.figures.extend(done.figures);
        sim.compare_runs.extend(done.compare_runs);
        sim.joystick_maps.extend(done.joystick_maps);
        if setting.env == Env::Goal && setting.context == Context::LatentPreferences {
            sim.goal_model = trained
                .controllers
                .into_iter()
                .next()
                .map(ReplayModel::from);
        }
    }
    Ok(sim)
}

/// Each method's per-trajectory coverage on the runs of `source` that `keep` accepts.
fn trajectory_coverage_figure(
    rows: &[CompareRow],
    source: DataSource,
    keep: &dyn Fn(&CompareRow) -> bool,
) -> Result<Option<Figure>> {
    let methods = crate::report::first_appearance(rows.iter().map(|r| r.method));
    let groups: Vec<(String, Vec<f64>)> = methods
        .iter()
        .filter_map(|&m| {
            let p = crate::compare::pool(rows, m, keep)?;
            Some((m.to_string(), p.metrics.trajectory_coverage))
        })
        .collect();
    if groups.is_empty() {
        return Ok(None);
    }
    let runs = match source {
        DataSource::Simulated => "every simulated user",
        DataSource::Authors => "the authors' published Alice/Bob runs",
    };
    Ok(Some(Figure {
        group: FigureGroup::TrajectoryCoverage,
        name: format!("trajectory_coverage_{source}"),
        caption: format!(
            "Coverage of each trajectory, per method, over {runs} (dots: trajectories; bar: median; dashed: the 0.9 target)."
        ),
        svg: crate::figures::strip_svg(&format!("Per-trajectory coverage: {runs}"), &groups, 0.9)?,
    }))
}

/// The runs without their warm starts: a person opening a live session has
/// no held-out scores.
fn cold(runs: &[CompareRun]) -> Vec<CompareRun> {
    runs.iter()
        .cloned()
        .map(|r| CompareRun {
            warm_start: None,
            ..r
        })
        .collect()
}

/// Runs every experiment. Trained models are saved under `out/models`.
pub fn reproduce(
    opts: &ReproduceOptions,
    out: &Path,
    progress: &mut dyn Progress,
) -> Result<Results> {
    let started = Instant::now();
    // Read first: a bad labels folder fails before minutes of training.
    let labeling_cost = match &opts.labels {
        Some(dir) => labeling_cost(dir)?,
        None => Vec::new(),
    };
    let sim = simulate(opts, out, progress)?;
    let mut figures = sim.figures;
    let goal_beta = sim
        .betas
        .iter()
        .find(|b| b.env == Env::Goal && b.context == Context::LatentPreferences)
        .map(|b| b.derived);
    let mut scheme_rows = match (&sim.goal_model, goal_beta) {
        (Some(model), Some(beta)) => schemes::simulated(model, beta, opts, progress)?,
        _ => Vec::new(),
    };
    let mut conformance = Vec::new();
    let mut joystick_maps = sim.joystick_maps;
    if let Some(root) = &opts.paper_data {
        scheme_rows.extend(schemes::authors(root)?);
        let replayed = authors::conformance(root, progress)?;
        conformance = replayed.rows;
        figures.extend(replayed.figures);
        joystick_maps.extend(replayed.joystick_maps);
    }
    figures.extend(schemes::figures(&scheme_rows)?);
    progress.start("compare calibrators (simulators)", 1);
    let comparison_simulated = compare(&sim.compare_runs, &compared_methods())?;
    progress.finish();
    let mut comparison_authors = Vec::new();
    let mut leave_one_scheme_out = None;
    if let Some(root) = &opts.paper_data {
        progress.start("compare calibrators (authors' data)", 1);
        comparison_authors = compare(&paper_compare_runs(root), &compared_methods())?;
        progress.finish();
        leave_one_scheme_out = Some(loso::leave_one_scheme_out(root, progress)?);
    }
    progress.start("the live default method (cold starts)", 1);
    let mut live_sets = vec![(DataSource::Simulated, cold(&sim.compare_runs))];
    if let Some(root) = &opts.paper_data {
        live_sets.push((DataSource::Authors, cold(&paper_compare_runs(root))));
    }
    let live_default = crate::live_default::measure(&live_sets)?;
    progress.finish();
    figures.extend(trajectory_coverage_figure(
        &comparison_simulated,
        DataSource::Simulated,
        &|_| true,
    )?);
    figures.extend(trajectory_coverage_figure(
        &comparison_authors,
        DataSource::Authors,
        &|r| !r.key.is_human(),
    )?);
    let mut evidence = Vec::new();
    if opts.paper_data.is_some() {
        evidence.push(Evidence::authors(&conformance, &scheme_rows));
    }
    evidence.push(Evidence::simulated(
        &sim.runs,
        &sim.derived_runs,
        &scheme_rows,
    ));
    let findings = findings(&evidence);
    Ok(Results {
        options: opts.clone(),
        training_rows: sim.training_rows,
        betas: sim.betas,
        runs: sim.runs,
        runs_at_derived_beta: sim.derived_runs,
        schemes: scheme_rows,
        conformance,
        comparison_simulated,
        comparison_authors,
        live_default,
        joystick_maps,
        leave_one_scheme_out,
        labeling_cost,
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
