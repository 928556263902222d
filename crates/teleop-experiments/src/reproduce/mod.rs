//! `cteleop reproduce`: every experiment of the paper on our simulators,
//! plus the authors' own data when it is at hand, as named stages:
//!
//! 1. [`train`]: each setting's quantile controllers and ensemble, on a
//!    simulated training population;
//! 2. [`calibrate`]: each setting's target users with the paper's methods
//!    (the coverage and prediction-error tables), with their figures;
//! 3. [`schemes`]: coverage per input scheme, simulated (our people and,
//!    given the authors' annotations, people fitted to them) and the
//!    authors' human labels;
//!    [`fitted`]: people fitted to the authors' annotators, predicting them
//!    leave one out;
//! 4. [`authors`]: the authors' published runs, replayed;
//! 5. the calibrator comparison ([`crate::compare`]) on both;
//! 6. the paper's findings ([`crate::findings`]);
//! 7. [`adapt`]: the controller learns its user (beyond the paper; run in
//!    stage 2's loop, on each latent-preference setting's Bob).

pub(crate) mod adapt;
mod authors;
mod beta;
mod calibrate;
pub(crate) mod fitted;
pub(crate) mod joystick;
pub(crate) mod loso;
pub(crate) mod options;
pub(crate) mod progress;
mod run_figures;
pub(crate) use run_figures::ROLLING_WINDOW;
mod schemes;
mod setting;
mod train;

pub use adapt::{AdaptationResults, AdaptedUser, ArmResult, QueryArm};
pub use joystick::JoystickMapSummary;
pub use loso::{Loso, LosoRow, PidSetting};
pub use options::ReproduceOptions;
pub use progress::{NoProgress, Progress};

use std::path::Path;
use std::time::Instant;
use teleop_model::AnyPredictor;

use anyhow::{Context as _, Result};
use teleop_sim::annotator::FittedPeople;
use teleop_sim::{GenerateSpec, generate, render_svg};

use crate::compare::{CompareRow, CompareRun, compare, compared_methods, paper_compare_runs};
use crate::figures::{Figure, FigureGroup};
use crate::findings::{Evidence, findings};
use crate::keys::{Context, DataSource, Env, Who};
use crate::results::{DerivedBeta, Results, RunResult};
use setting::{SETTINGS, SeedKey};

/// The labelling cost of every person in `dir`.
fn labeling_cost(dir: &Path) -> Result<Vec<teleop_data::PersonCost>> {
    let costs = teleop_data::read_query_costs(dir)
        .with_context(|| format!("reading the labels' timings in {}", dir.display()))?;
    Ok(teleop_data::cost_per_person(&costs))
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
    goal_model: Option<AnyPredictor>,
    /// The controller learning each latent-preference setting's Bob.
    adaptation: AdaptationResults,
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
        adaptation: AdaptationResults::new(opts.quick),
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
                "D_train of {} (paper figs. 3, 4 and 9, left): {DTRAIN_PER_GROUP} demonstrations of each preference of our simulated training population. What to look at: the paths the controller learns from; a user whose path leaves them (Bob) is out of distribution.",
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
        if setting.context == Context::LatentPreferences
            && let Some(controller) = trained.controllers.first()
        {
            let setup = adapt::UserSetup {
                controller,
                ensemble: &trained.ensemble,
                population: std::sync::Arc::new(train::training_data(
                    [&train_data],
                    &setting.config(),
                )?),
                beta: setting.beta,
                adapt: sim.adaptation.settings.clone(),
            };
            let seeds = sim.adaptation.seeds;
            sim.adaptation
                .users
                .push(adapt::measure(setting, &setup, seeds, opts, progress)?);
        }
        if setting.env == Env::Goal && setting.context == Context::LatentPreferences {
            sim.goal_model = trained
                .controllers
                .into_iter()
                .next()
                .map(AnyPredictor::from);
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
    let methods = crate::distinct::first_appearance(rows.iter().map(|r| r.method));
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
            "Coverage of each trajectory, per method, over {runs} (dots: trajectories; bar: median; dashed: the 0.9 target). What to look at: the spread below the line, trajectories whose user a method failed although its overall coverage meets the target."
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
    let mut sim = simulate(opts, out, progress)?;
    if let Some(root) = &opts.paper_data {
        let seeds = sim.adaptation.seeds;
        let annotators = adapt::authors(root, seeds, opts.seed, progress)?;
        sim.adaptation.users.extend(annotators);
    }
    let mut figures = sim.figures;
    figures.extend(adapt::figures(&sim.adaptation)?);
    let goal_beta = sim
        .betas
        .iter()
        .find(|b| b.env == Env::Goal && b.context == Context::LatentPreferences)
        .map(|b| b.derived);
    // Fitted once: the simulated input schemes and the leave-one-out
    // validation on the authors' trajectories draw from the same fits.
    let people = match opts.annotations_dir() {
        Some(dir) => {
            let people = FittedPeople::from_dir(&dir)
                .with_context(|| format!("fitting the annotators in {}", dir.display()))?;
            figures.extend(fitted::residual_figures(&dir, &people)?);
            Some(people)
        }
        None => None,
    };
    let mut scheme_rows = match (&sim.goal_model, goal_beta) {
        (Some(model), Some(beta)) => {
            schemes::simulated(model, beta, people.as_ref(), opts, progress)?
        }
        _ => Vec::new(),
    };
    let data_notes = match &opts.paper_data {
        Some(root) => crate::data_notes::data_notes(root)?,
        None => Default::default(),
    };
    let mut conformance = Vec::new();
    let mut joystick_maps = sim.joystick_maps;
    let mut figure_claims = Vec::new();
    let mut fitted_people = None;
    if let Some(root) = &opts.paper_data {
        scheme_rows.extend(schemes::authors(root)?);
        if let Some(people) = &people {
            progress.start("fitted people, leave one annotator out", 1);
            fitted_people = Some(fitted::fitted_people(
                root,
                people,
                &scheme_rows,
                opts.seed,
            )?);
            progress.finish();
        }
        let replayed = authors::conformance(root, progress)?;
        figure_claims = crate::figure_claims::judge(&replayed.runs, &scheme_rows);
        conformance = replayed.rows;
        figures.extend(replayed.figures);
        joystick_maps.extend(replayed.joystick_maps);
    }
    // One figure on the first screen: the authors' Alice and Bob when their
    // data was read, else ours.
    if figures
        .iter()
        .any(|f| f.group == FigureGroup::Glance && f.name == "glance_authors")
    {
        figures.retain(|f| f.group != FigureGroup::Glance || f.name == "glance_authors");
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
    progress.start("calibrating on a fraction of the labels", 1);
    let mut label_runs: Vec<(CompareRun, DataSource)> = sim
        .compare_runs
        .iter()
        .map(|r| (r.clone(), DataSource::Simulated))
        .collect();
    if let Some(root) = &opts.paper_data {
        label_runs.extend(
            paper_compare_runs(root)
                .into_iter()
                .map(|r| (r, DataSource::Authors)),
        );
    }
    let fewer_labels =
        crate::fewer_labels::fewer_labels(&label_runs, crate::fewer_labels::LABEL_SEEDS)?;
    figures.extend(crate::fewer_labels::figures(&fewer_labels)?);
    progress.finish();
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
    if let Some(fitted) = &fitted_people {
        evidence.push(Evidence::fitted(fitted, &scheme_rows));
    }
    evidence.push(Evidence::simulated(
        &sim.runs,
        &sim.derived_runs,
        &scheme_rows,
    ));
    if people.is_some() {
        evidence.push(Evidence::simulated_fitted(&scheme_rows));
    }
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
        fitted_people,
        leave_one_scheme_out,
        labeling_cost,
        fewer_labels,
        adaptation: sim.adaptation,
        data_notes,
        takeaways: crate::findings::TAKEAWAYS.to_vec(),
        findings,
        figure_claims,
        pooled_nets: SETTINGS
            .iter()
            .filter(|s| s.pooled_nets() > 1)
            .map(|s| (s.label(), s.pooled_nets()))
            .collect(),
        figures,
        seconds: started.elapsed().as_secs_f64(),
    })
}
