//! `cteleop reproduce`: every experiment of the paper on our simulators,
//! plus the authors' own data when it is at hand.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context as _, Result};
use conformal::MethodKind;
use serde::Serialize;
use teleop_data::Transitions;
use teleop_model::{
    ControllerConfig, QuantileController, TrainOptions, TrainingData, ValidTrainOptions,
    train_controller, train_ensemble,
};
use teleop_session::SessionSettings;
use teleop_sim::{
    Context, Counts, Env, Gen3, GenerateSpec, Scheme, Who, generate, joints_from_slice,
};

use crate::compare::{CompareRow, CompareRun, compare, compared_methods, paper_compare_runs};
use crate::figures;
use crate::paper_data::{PublishedMethod, published_runs, read_published};
use crate::paper_tables::{PaperCell, paper_coverage_cell, paper_error_row};
use crate::replay::{ReplayModel, ReplayOptions, ReplayReport, TraceRow, replay, replay_pooled};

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

/// Adam steps of a full run's training (at least the authors' epochs).
const FULL_STEPS: usize = 2000;
/// Adam steps of a quick run's training.
const QUICK_STEPS: usize = 400;
/// Initial Adam learning rate (divided by 10 halfway through; see [`train`]).
const TRAIN_LR: f64 = 0.003;

/// One experiment setting: an environment under an uncertainty context.
#[derive(Debug, Clone, Copy)]
struct Setting {
    env: Env,
    context: Context,
    beta: f64,
}

impl Setting {
    fn label(&self) -> String {
        format!("{}/{}", env_key(self.env), context_key(self.context))
    }
    fn users(&self) -> &'static [Who] {
        match self.context {
            Context::LatentPreferences => &[Who::Alice, Who::Bob],
            Context::ControlPrecision => &[Who::Alice],
        }
    }
    fn config(&self) -> ControllerConfig {
        match self.env {
            Env::GridWorld => ControllerConfig::GRIDWORLD,
            _ => ControllerConfig::PAPER_7DOF,
        }
    }
    /// Independently trained controllers whose replays are pooled ([`replay_pooled`]).
    /// Every GridWorld trajectory of a user is the same 42 steps, so one network decides a
    /// row by a handful of steps: on the GridWorld data (the authors' paths) QR < ACQR held
    /// for 12 of 24 single networks on Alice, and pooled over 16 the two differed by 0.018
    /// on average with a spread of 0.017 over seeds, hence 64 there. Under low control
    /// precision the finding at stake is ACQR's coverage band, which 16 already keep (ACQR
    /// 0.90-0.93 over quick seeds 0-15). The 7-DoF rows, thousands of steps each, use one.
    fn pooled_nets(&self) -> u64 {
        match (self.env, self.context) {
            (Env::GridWorld, Context::LatentPreferences) => 64,
            (Env::GridWorld, Context::ControlPrecision) => 16,
            _ => 1,
        }
    }

    /// Epochs and batch size of the authors' configs (`experiment_configs/`).
    fn training(&self) -> (usize, usize) {
        match (self.env, self.context) {
            (Env::GridWorld, Context::LatentPreferences) => (700, 1024),
            (Env::GridWorld, Context::ControlPrecision) => (700, 2048),
            (Env::Goal, Context::ControlPrecision) => (20, 1024),
            _ => (20, 4064),
        }
    }
}

/// The paper's six settings with its thresholds beta (section V).
fn settings() -> [Setting; 6] {
    let s = |env, context, beta| Setting { env, context, beta };
    [
        s(Env::GridWorld, Context::LatentPreferences, 1.5),
        s(Env::GridWorld, Context::ControlPrecision, 1.0),
        s(Env::Goal, Context::LatentPreferences, 0.05),
        s(Env::Goal, Context::ControlPrecision, 0.05),
        s(Env::Cup, Context::LatentPreferences, 0.15),
        s(Env::Cup, Context::ControlPrecision, 0.12),
    ]
}

/// `gridworld`, `goal`, `cup`.
pub fn env_key(env: Env) -> &'static str {
    match env {
        Env::GridWorld => "gridworld",
        Env::Goal => "goal",
        Env::Cup => "cup",
    }
}

/// `latent_prefs`, `control_prec` (the data folders' names).
pub fn context_key(context: Context) -> &'static str {
    match context {
        Context::LatentPreferences => "latent_prefs",
        Context::ControlPrecision => "control_prec",
    }
}

fn who_key(who: Who) -> &'static str {
    match who {
        Who::Train => "train",
        Who::Alice => "alice",
        Who::Bob => "bob",
    }
}

/// One calibration run: a method on a user's data.
#[derive(Debug, Clone, Serialize)]
pub struct RunResult {
    /// `env/context`.
    pub setting: String,
    /// Environment key.
    pub env: String,
    /// Context key.
    pub context: String,
    /// `alice` or `bob`.
    pub user: String,
    /// `acqr`, `qr` or `ensemble`.
    pub method: String,
    /// Our metrics.
    pub report: ReplayReport,
    /// The paper's coverage and interval length for this cell, if it has one.
    pub paper: Option<PaperCell>,
}

/// Coverage of one input scheme on one goal.
#[derive(Debug, Clone, Serialize)]
pub struct SchemeResult {
    /// Data source (`simulated` or `authors`).
    pub source: String,
    /// Scheme name (`hstar`, `h1`, `h2`...).
    pub scheme: String,
    /// `blue` or `red`.
    pub goal: String,
    /// `acqr`, `acqr-paper` or `qr`.
    pub method: String,
    /// Steps in the trajectory.
    pub n_steps: u64,
    /// Coverage.
    pub coverage: f64,
    /// Fraction of steps flagged.
    pub flagged_fraction: f64,
    /// Fraction of steps whose interval was unbounded.
    pub unbounded_fraction: f64,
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

/// A finding of the paper, checked on this run.
#[derive(Debug, Clone, Serialize)]
pub struct Finding {
    /// What is claimed.
    pub claim: String,
    /// Whether it held.
    pub holds: bool,
    /// The numbers behind it.
    pub detail: String,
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
    /// (GridWorld; see [`replay_pooled`]).
    pub pooled_nets: Vec<(String, u64)>,
    /// Figures.
    pub figures: Vec<Figure>,
    /// Wall time in seconds (printed, not written: the files depend only on
    /// the code, the options and the seed).
    #[serde(skip)]
    pub seconds: f64,
}

fn split(seed: u64, k: u64) -> u64 {
    // SplitMix64 step: distinct, well-mixed seeds per experiment.
    let mut z = seed.wrapping_add(k.wrapping_mul(0x9E37_79B9_7F4A_7C15));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn scaled(counts: Counts, quick: bool, env: Env) -> Counts {
    // GridWorld and cup grasping are small already; only goal reaching
    // (120 demonstrations) shrinks in a quick run.
    if !quick || env != Env::Goal {
        return counts;
    }
    let f = |n: usize| n.div_ceil(4);
    Counts {
        first: f(counts.first),
        second: f(counts.second),
    }
}

fn training_data(t: &Transitions, c: &ControllerConfig) -> Result<TrainingData> {
    let (s, l, a) = (c.state_dim, c.input_dim, c.action_dim);
    let mut x = Vec::with_capacity(t.len() * (s + l));
    let mut y = Vec::with_capacity(t.len() * a);
    for i in 0..t.len() {
        x.extend_from_slice(&t.state(i)[..s]);
        x.extend_from_slice(&t.input(i)[..l]);
        y.extend_from_slice(&t.action(i)[..a]);
    }
    Ok(TrainingData::from_f64(&x, &y, s + l, a)?)
}

struct Trained {
    /// The setting's pool of controllers (one on 7-DoF; the first is saved as
    /// `controller.safetensors`, the others as `controller_NN.safetensors`).
    controllers: Vec<QuantileController>,
    ensemble: teleop_model::GaussianEnsemble,
}

fn train(
    setting: &Setting,
    data: &Transitions,
    opts: &ReproduceOptions,
    out: &Path,
    progress: &mut dyn Progress,
) -> Result<Trained> {
    let config = setting.config();
    let td = training_data(data, &config)?;
    let (paper_epochs, batch) = setting.training();
    // The authors' epochs were sized for their datasets; ours differ in
    // size, so train for at least a fixed number of Adam steps.
    let batches = td.rows().div_ceil(batch).max(1);
    // GridWorld's net is tiny: it trains fully even in a quick run.
    let min_steps = if opts.quick && setting.env != Env::GridWorld {
        QUICK_STEPS
    } else {
        FULL_STEPS
    };
    let epochs = min_steps
        .div_ceil(batches)
        .max(if opts.quick { 1 } else { paper_epochs });
    let seed = split(
        opts.seed,
        1000 + setting.label().len() as u64 * 31 + setting.beta.to_bits() % 997,
    );
    // Not the authors' recipe (constant lr 0.01 on raw inputs): on our simulated data it
    // leaves the quantile heads far from converged (7-DoF training loss ~1e-3 against ~1e-4),
    // their intervals wide or input-independent, and the QR baseline's coverage a matter of
    // chance (0.004 to 0.997 across runs and seeds). Inputs are standardised (folded back into the first
    // layer), and the rate starts at 0.003 and drops by the authors' lr_gamma = 0.1 halfway
    // (their configs name a step schedule that their loop never applied). Measurements: README,
    // "Set up and run".
    let options_on = |threads: usize| {
        TrainOptions::default()
            .epochs(epochs)
            .batch_size(batch)
            .lr(TRAIN_LR)
            .lr_step_size(epochs.div_ceil(2).max(1))
            .lr_gamma(0.1)
            .standardize_inputs(true)
            .threads(threads)
            .seed(seed)
            .check()
    };
    let options = options_on(2)?;
    let controllers = if setting.pooled_nets() > 1 {
        train_pool(setting, config, &td, &options_on(1)?, seed, progress)?
    } else {
        progress.start(
            &format!("train QR controller {}", setting.label()),
            epochs as u64,
        );
        let trained =
            train_controller(config, &td, &options.with_seed(split(seed, 0)), &mut |e| {
                progress.advance(1, &format!("loss {:.4}", e.train_loss));
            })?;
        progress.finish();
        vec![trained.model]
    };
    let members = teleop_model::DEFAULT_MEMBERS;
    progress.start(
        &format!("train 5-member ensemble {}", setting.label()),
        (epochs * members) as u64,
    );
    let ensemble = train_ensemble(config, &td, &options, members, &mut |_, r| {
        progress.advance(1, &format!("nll {:.3}", r.train_loss));
    })?;
    progress.finish();
    let dir = model_dir(out, setting);
    std::fs::create_dir_all(dir.join("ensemble"))
        .with_context(|| format!("creating {}", dir.display()))?;
    for (r, c) in controllers.iter().enumerate() {
        let name = if r == 0 {
            "controller.safetensors".to_string()
        } else {
            format!("controller_{r:02}.safetensors")
        };
        c.save(dir.join(name))?;
    }
    ensemble.model.save_dir(dir.join("ensemble"))?;
    Ok(Trained {
        controllers,
        ensemble: ensemble.model,
    })
}

/// Trains the setting's [`Setting::pooled_nets`] controllers, a few at a time on separate threads (each net
/// single-threaded: the tiny GridWorld net gains nothing from splitting its batches). Net `r`
/// has seed `split(seed, r)`; the result does not depend on the number of workers, since a
/// trainer's result does not depend on its thread count.
fn train_pool(
    setting: &Setting,
    config: ControllerConfig,
    td: &TrainingData,
    options: &ValidTrainOptions,
    seed: u64,
    progress: &mut dyn Progress,
) -> Result<Vec<QuantileController>> {
    let workers = std::thread::available_parallelism().map_or(1, |n| n.get().clamp(1, 8));
    let nets = setting.pooled_nets();
    progress.start(
        &format!("train {nets} QR controllers {}", setting.label()),
        nets,
    );
    let seeds: Vec<u64> = (0..nets).map(|r| split(seed, r)).collect();
    let mut controllers = Vec::with_capacity(seeds.len());
    for group in seeds.chunks(workers) {
        let results: Vec<Option<teleop_model::Result<QuantileController>>> =
            std::thread::scope(|s| {
                let handles: Vec<_> = group
                    .iter()
                    .map(|&net_seed| {
                        s.spawn(move || {
                            train_controller(config, td, &options.with_seed(net_seed), &mut |_| {})
                                .map(|t| t.model)
                        })
                    })
                    .collect();
                handles.into_iter().map(|h| h.join().ok()).collect()
            });
        for r in results {
            let Some(r) = r else {
                anyhow::bail!("a GridWorld training thread panicked");
            };
            controllers.push(r?);
            progress.advance(1, "");
        }
    }
    progress.finish();
    Ok(controllers)
}

fn model_dir(out: &Path, setting: &Setting) -> PathBuf {
    out.join("models").join(setting.label().replace('/', "_"))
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

fn figures_for(
    setting: &Setting,
    user: Who,
    data: &Transitions,
    acqr: &[TraceRow],
    qr: &[TraceRow],
) -> Result<Vec<Figure>> {
    let label = format!("{} {}", setting.label(), who_key(user));
    let stem = format!("{}_{}", setting.label().replace('/', "_"), who_key(user));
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

fn replay_opts(method: MethodKind, beta: f64) -> Result<ReplayOptions> {
    let settings = SessionSettings::new()
        .method(method.spec())
        .beta(beta)
        .check()?;
    Ok(ReplayOptions::new(settings))
}

fn scheme_rows(
    source: &str,
    scheme: &str,
    goal: &str,
    beta: f64,
    model: &ReplayModel,
    data: &Transitions,
    methods: &[(MethodKind, &str)],
) -> Result<Vec<SchemeResult>> {
    methods
        .iter()
        .map(|&(method, name)| {
            let r = replay(model, data, &replay_opts(method, beta)?)?
                .report
                .summary;
            let n = r.n_steps.max(1) as f64;
            Ok(SchemeResult {
                source: source.into(),
                scheme: scheme.into(),
                goal: goal.into(),
                method: name.into(),
                n_steps: r.n_steps,
                coverage: r.coverage,
                flagged_fraction: r.n_flagged as f64 / n,
                unbounded_fraction: r.n_unbounded as f64 / n,
                beta,
            })
        })
        .collect()
}

/// Which goal a simulated goal-reaching row belongs to (`group` column).
fn split_by_goal(data: &Transitions) -> Result<Vec<(String, Transitions)>> {
    let mut out = Vec::new();
    for goal in ["blue", "red"] {
        out.push((goal.to_string(), data.filter_id("group", goal)?));
    }
    Ok(out)
}

fn authors_schemes(root: &Path) -> Result<Vec<SchemeResult>> {
    let model_path = root.join("models/7dof_goal_latent_prefs_acqr/epoch_final.safetensors");
    let model = ReplayModel::Quantile(
        QuantileController::load(&model_path)
            .with_context(|| format!("loading {}", model_path.display()))?,
    );
    let mut rows = Vec::new();
    for scheme in ["hstar", "h1", "h2", "h3", "h4"] {
        for (goal, beta) in [("blue", 0.2), ("red", 0.4)] {
            let data =
                Transitions::read_csv(root.join(format!("human_annotations/{scheme}_{goal}.csv")))?;
            rows.extend(scheme_rows(
                "authors",
                scheme,
                goal,
                beta,
                &model,
                &data,
                &[
                    (MethodKind::Acqr, "acqr"),
                    (MethodKind::AcqrPaper, "acqr-paper"),
                    (MethodKind::QrPaper, "qr"),
                ],
            )?);
        }
    }
    Ok(rows)
}

fn conformance(root: &Path, progress: &mut dyn Progress) -> Result<Vec<ConformanceRow>> {
    let runs = published_runs();
    progress.start("replay the authors' published runs", runs.len() as u64);
    let mut rows = Vec::new();
    for run in runs {
        let published = read_published(&root.join(&run.results))?;
        let data = run.load_data(root)?;
        let model = run.load_model(root)?;
        let r = replay(&model, &data, &run.options(run.method.paper_method())?)?
            .report
            .summary;
        let default = (run.method == PublishedMethod::Acqr)
            .then(|| replay(&model, &data, &run.options(MethodKind::Acqr)?))
            .transpose()?
            .map(|o| o.report.summary);
        rows.push(ConformanceRow {
            run: run.label(),
            published_coverage: published.coverage,
            coverage: r.coverage,
            published_size: published.mean_interval_size,
            size: r.mean_interval_size,
            published_t: published.t_statistic,
            t: published.t_statistic.and(r.ttest.map(|t| t.statistic)),
            exact_aci_coverage: default.as_ref().map(|d| d.coverage),
            exact_aci_unbounded: default.as_ref().map(|d| d.n_unbounded),
        });
        progress.advance(1, &run.label());
    }
    progress.finish();
    Ok(rows)
}

fn findings(runs: &[RunResult]) -> Vec<Finding> {
    let get = |setting: &str, user: &str, method: &str| {
        runs.iter()
            .find(|r| r.setting == setting && r.user == user && r.method == method)
    };
    let mut out = Vec::new();
    // 1. ACQR reaches about the target on in-distribution users.
    let alice: Vec<&RunResult> = runs
        .iter()
        .filter(|r| r.user == "alice" && r.method == "acqr")
        .collect();
    let bad: Vec<String> = alice
        .iter()
        .filter(|r| !(0.85..=0.95).contains(&r.report.summary.coverage))
        .map(|r| format!("{} {:.3}", r.setting, r.report.summary.coverage))
        .collect();
    out.push(Finding {
        claim: "ACQR coverage is within [0.85, 0.95] on every in-distribution (Alice) run".into(),
        holds: bad.is_empty() && !alice.is_empty(),
        detail: alice
            .iter()
            .map(|r| format!("{} {:.3}", r.setting, r.report.summary.coverage))
            .collect::<Vec<_>>()
            .join(", "),
    });
    // 2. QR miscovers more than ACQR under latent preferences.
    let mut pairs = Vec::new();
    let mut holds = true;
    for r in runs
        .iter()
        .filter(|r| r.context == "latent_prefs" && r.method == "acqr")
    {
        if let Some(q) = get(&r.setting, &r.user, "qr") {
            holds &= q.report.summary.coverage < r.report.summary.coverage;
            pairs.push(format!(
                "{} {}: QR {:.3} vs ACQR {:.3}",
                r.setting, r.user, q.report.summary.coverage, r.report.summary.coverage
            ));
        }
    }
    out.push(Finding {
        claim: "QR coverage is below ACQR's under latent preferences".into(),
        holds: holds && !pairs.is_empty(),
        detail: pairs.join("; "),
    });
    // 3. Flagged steps have larger prediction error.
    let mut holds = true;
    let mut detail = Vec::new();
    for r in runs.iter().filter(|r| r.method == "acqr") {
        let (u, c) = (
            r.report.summary.mean_prediction_error_at_uncertain_states,
            r.report.summary.mean_prediction_error_at_certain_states,
        );
        if u.is_finite() && c.is_finite() {
            holds &= u > c;
            detail.push(format!("{} {}: {:.4} vs {:.4}", r.setting, r.user, u, c));
        }
    }
    out.push(Finding {
        claim: "prediction error at flagged steps is above that at unflagged ones (ACQR)".into(),
        holds: holds && !detail.is_empty(),
        detail: detail.join("; "),
    });
    out
}

/// Runs every experiment. Trained models are saved under `out/models`.
pub fn reproduce(
    opts: &ReproduceOptions,
    out: &Path,
    progress: &mut dyn Progress,
) -> Result<Results> {
    let started = Instant::now();
    let mut runs = Vec::new();
    let mut figures_out = Vec::new();
    let mut training_rows = Vec::new();
    let mut goal_model = None;
    let mut compare_runs = Vec::new();
    for (k, setting) in settings().iter().enumerate() {
        let k = k as u64;
        let mut spec = GenerateSpec::new(
            setting.env,
            setting.context,
            Who::Train,
            split(opts.seed, 10 * k),
        );
        spec.counts = Some(scaled(spec.counts(), opts.quick, setting.env));
        let train_data = generate(&spec)?.to_transitions()?;
        training_rows.push((setting.label(), train_data.len()));
        let trained = train(setting, &train_data, opts, out, progress)?;
        let model_path = model_dir(out, setting).join("controller.safetensors");
        let pool: Vec<ReplayModel> = trained
            .controllers
            .iter()
            .cloned()
            .map(ReplayModel::Quantile)
            .collect();
        let ensemble = ReplayModel::Ensemble(trained.ensemble);
        progress.start(
            &format!("calibrate {}", setting.label()),
            setting.users().len() as u64 * 4,
        );
        for (u, &user) in setting.users().iter().enumerate() {
            let mut spec = GenerateSpec::new(
                setting.env,
                setting.context,
                user,
                split(opts.seed, 10 * k + 1 + u as u64),
            );
            spec.counts = Some(scaled(spec.counts(), opts.quick, setting.env));
            let data = generate(&spec)?.to_transitions()?;
            let data_path = out.join("data").join(format!(
                "{}_{}.csv",
                setting.label().replace('/', "_"),
                who_key(user)
            ));
            if let Some(dir) = data_path.parent() {
                std::fs::create_dir_all(dir)
                    .with_context(|| format!("creating {}", dir.display()))?;
            }
            data.write_csv(&data_path)?;
            compare_runs.push(CompareRun {
                label: format!("{}/{}", setting.label(), who_key(user)),
                setting: setting.label(),
                user: who_key(user).into(),
                models: vec![model_path.clone()],
                data: data_path,
                group: None,
                beta: setting.beta,
                warm_start: None,
            });
            let mut traces = Vec::new();
            // "acqr" is the paper's algorithm (its published loop); "acqr-exact"
            // is our exact Gibbs-Candes calibrator on the same data.
            for (name, method, models) in [
                ("acqr", MethodKind::AcqrPaper, pool.as_slice()),
                ("qr", MethodKind::QrPaper, pool.as_slice()),
                ("ensemble", MethodKind::Qr, std::slice::from_ref(&ensemble)),
                ("acqr-exact", MethodKind::Acqr, pool.as_slice()),
            ] {
                let opts = replay_opts(method, setting.beta)?;
                let outcome = replay_pooled(models, &data, &opts)?;
                runs.push(RunResult {
                    setting: setting.label(),
                    env: env_key(setting.env).into(),
                    context: context_key(setting.context).into(),
                    user: who_key(user).into(),
                    method: name.into(),
                    paper: paper_coverage_cell(
                        env_key(setting.env),
                        context_key(setting.context),
                        who_key(user),
                        name,
                    ),
                    report: outcome.report,
                });
                traces.push(outcome.trace);
                progress.advance(1, name);
            }
            figures_out.extend(figures_for(setting, user, &data, &traces[0], &traces[1])?);
        }
        progress.finish();
        if setting.env == Env::Goal && setting.context == Context::LatentPreferences {
            goal_model = pool.into_iter().next();
        }
    }

    // Input schemes: goal reaching, one trajectory per goal, our model.
    let mut schemes = Vec::new();
    if let Some(model) = &goal_model {
        let names = ["hstar", "h1", "h2", "h3", "h4"];
        progress.start("input schemes (simulated people)", names.len() as u64);
        for (i, name) in names.iter().enumerate() {
            let mut spec = GenerateSpec::new(
                Env::Goal,
                Context::LatentPreferences,
                Who::Alice,
                split(opts.seed, 500 + i as u64),
            );
            spec.scheme = Scheme::parse(name)?;
            spec.counts = Some(Counts {
                first: 1,
                second: 1,
            });
            let data = generate(&spec)?.to_transitions()?;
            for (goal, part) in split_by_goal(&data)? {
                let beta = if goal == "blue" { 0.2 } else { 0.4 };
                schemes.extend(scheme_rows(
                    "simulated",
                    name,
                    &goal,
                    beta,
                    model,
                    &part,
                    &[
                        (MethodKind::AcqrPaper, "acqr-paper"),
                        (MethodKind::Acqr, "acqr"),
                        (MethodKind::QrPaper, "qr"),
                    ],
                )?);
            }
            progress.advance(1, name);
        }
        progress.finish();
    }
    let mut conformance_rows = Vec::new();
    if let Some(root) = &opts.paper_data {
        schemes.extend(authors_schemes(root)?);
        conformance_rows = conformance(root, progress)?;
    }
    for source in ["simulated", "authors"] {
        let rows: Vec<&SchemeResult> = schemes.iter().filter(|s| s.source == source).collect();
        if rows.is_empty() {
            continue;
        }
        for goal in ["blue", "red"] {
            let mut groups: Vec<String> = Vec::new();
            for r in rows.iter().filter(|r| r.goal == goal) {
                if !groups.contains(&r.scheme) {
                    groups.push(r.scheme.clone());
                }
            }
            let mut methods: Vec<String> = Vec::new();
            for r in &rows {
                if !methods.contains(&r.method) {
                    methods.push(r.method.clone());
                }
            }
            let series: Vec<(String, Vec<f64>)> = methods
                .iter()
                .map(|m| {
                    let v = groups
                        .iter()
                        .map(|g| {
                            rows.iter()
                                .find(|r| r.goal == goal && &r.scheme == g && &r.method == m)
                                .map_or(0.0, |r| r.coverage)
                        })
                        .collect();
                    (m.clone(), v)
                })
                .collect();
            figures_out.push(Figure {
                name: format!("schemes_{source}_{goal}"),
                caption: format!(
                    "Coverage per input scheme, {goal} goal, {source} data (target 0.9)."
                ),
                svg: figures::bars_svg(
                    &format!("{source} input schemes, {goal} goal"),
                    &groups,
                    &series,
                    0.9,
                )?,
            });
        }
    }
    progress.start("compare calibrators (simulators)", 1);
    let comparison_simulated = compare(&compare_runs, &compared_methods())?;
    progress.finish();
    let mut comparison_authors = Vec::new();
    if let Some(root) = &opts.paper_data {
        progress.start("compare calibrators (authors' data)", 1);
        comparison_authors = compare(&paper_compare_runs(root), &compared_methods())?;
        progress.finish();
    }
    let findings = findings(&runs);
    Ok(Results {
        options: opts.clone(),
        training_rows,
        runs,
        schemes,
        conformance: conformance_rows,
        comparison_simulated,
        comparison_authors,
        findings,
        pooled_nets: settings()
            .iter()
            .filter(|s| s.pooled_nets() > 1)
            .map(|s| (s.label(), s.pooled_nets()))
            .collect(),
        figures: figures_out,
        seconds: started.elapsed().as_secs_f64(),
    })
}

/// The paper's prediction-error row for a run, for the report.
pub fn paper_error(run: &RunResult) -> Option<crate::paper_tables::PaperErrorRow> {
    paper_error_row(&run.env, &run.context, &run.user)
}
