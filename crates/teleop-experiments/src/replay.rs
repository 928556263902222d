//! Replaying a controller over recorded transitions, step by step, as if the
//! person were driving the robot live: every row goes through one
//! [`teleop_session::Session`] (decide, then feedback with the recorded
//! intended action).
//!
//! Any method runs on any predictor. The ensemble baseline is the ensemble
//! predictor with `qr` (its own `mean -+ k sigma`, uncalibrated): for an
//! ensemble `qr` and `qr-paper` use the additive score at `lambda = 0`, so
//! the interval is the ensemble's to the last bit (the multiplicative score's
//! eps floor would widen half-widths below 0.001). With a paper method
//! (`acqr-paper`, `qr-paper`) the replay reproduces the published code:
//! intended actions rounded to `f32`, the ensemble combined in float32 numpy
//! semantics and its size reported as the mean 1-sigma half-width, as the
//! authors report it.

use std::path::Path;

use anyhow::{Context, Result, bail};
use conformal::{
    AnyCalibrator, CalibratorState, MethodKind, MethodSpec, Prediction, QrParams, RunMetrics,
    RunSummary, ScoreFunction, Step, ValidMethodSpec,
};
use serde::Serialize;
use teleop_data::Transitions;
use teleop_model::{
    AnyController, CombineMode, Engine, GaussianEnsemble, Predictor, PredictorInfo, PredictorKind,
    PredictorOutput, QuantileController,
};
use teleop_session::{Session, ValidSessionSettings};

use crate::error_test::{StepErrors, StepTests};

/// Settings of a replay.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayOptions {
    /// The method (a paper method reproduces the published arithmetic) and
    /// the monitor's threshold.
    pub settings: ValidSessionSettings,
    /// Ensemble interval half-width in standard deviations (default 1; the
    /// published arithmetic always uses 1).
    pub ensemble_k: f64,
    /// Held-out scores that warm-start the methods that take them (default none).
    pub warm_start: Vec<f64>,
    /// A saved calibrator to continue from (a returning user); `warm_start`
    /// is then ignored.
    pub resume: Option<CalibratorState>,
}

impl ReplayOptions {
    /// Options for `settings`, with no warm start and `k = 1`.
    pub fn new(settings: ValidSessionSettings) -> Self {
        Self {
            settings,
            ensemble_k: 1.0,
            warm_start: Vec::new(),
            resume: None,
        }
    }

    /// Whether the published code's arithmetic is reproduced.
    pub fn paper_exact(&self) -> bool {
        self.settings.method().is_paper()
    }
}

/// The models a replay runs.
#[derive(Debug, Clone)]
pub enum ReplayModel {
    /// A controller file: the paper's network, your own chain MLP, or an
    /// ONNX graph (see [`AnyController`]).
    Controller(AnyController),
    /// Ensemble members.
    Ensemble(GaussianEnsemble),
}

impl From<QuantileController> for ReplayModel {
    fn from(q: QuantileController) -> Self {
        ReplayModel::Controller(AnyController::Paper(q))
    }
}

impl ReplayModel {
    fn dims(&self) -> teleop_model::PredictorDims {
        match self {
            ReplayModel::Controller(m) => m.dims(),
            ReplayModel::Ensemble(e) => e.dims(),
        }
    }

    /// What kind of predictor this is.
    pub fn kind(&self) -> PredictorKind {
        match self {
            ReplayModel::Controller(m) => m.kind(),
            ReplayModel::Ensemble(e) => e.kind(),
        }
    }

    /// Engine, kind and widths (the replay JSON's `predictor`).
    pub fn info(&self) -> PredictorInfo {
        match self {
            ReplayModel::Controller(m) => m.info(),
            ReplayModel::Ensemble(e) => PredictorInfo::of(e, Engine::Ensemble),
        }
    }

    /// The paper's network, when this is one.
    pub fn as_paper(&self) -> Option<&QuantileController> {
        match self {
            ReplayModel::Controller(m) => m.as_paper(),
            ReplayModel::Ensemble(_) => None,
        }
    }

    /// The controller at `path`, whatever it is ([`AnyController::load`]):
    /// ONNX (with the `onnx` feature), a chain MLP when a sidecar (`path`
    /// with `.json`) sits beside it, the paper's network otherwise.
    pub fn load(path: &Path) -> Result<Self> {
        AnyController::load(path)
            .map(ReplayModel::Controller)
            .with_context(|| format!("loading {}", path.display()))
    }

    /// The nonconformity scores of this model on `data` (see [`model_scores`]).
    pub fn scores(&self, data: &Transitions, score: ScoreFunction) -> Result<Vec<f64>> {
        match self {
            ReplayModel::Controller(m) => model_scores(m, data, score),
            ReplayModel::Ensemble(e) => model_scores(e, data, score),
        }
    }
}

/// The settings of a replay as `cteleop replay` and the Python package's
/// `replay` name them: `method` (with `paper_exact`, its published loop:
/// `acqr` and `qr` only), `alpha`, optional `gamma` and `epsilon` (the
/// method's defaults otherwise), and the monitor's `beta`.
pub fn replay_settings(
    method: MethodKind,
    paper_exact: bool,
    alpha: f64,
    gamma: Option<f64>,
    epsilon: Option<f64>,
    beta: f64,
) -> Result<ValidSessionSettings> {
    let kind = match paper_exact {
        true => method
            .paper()
            .with_context(|| format!("--paper-exact applies to acqr and qr only, not {method}"))?,
        false => method,
    };
    let mut spec = kind.spec().alpha(alpha);
    if let Some(g) = gamma {
        spec = spec.gamma(g)?;
    }
    if let Some(e) = epsilon {
        spec = spec.epsilon(e);
    }
    Ok(teleop_session::SessionSettings::new()
        .method(spec)
        .beta(beta)
        .check()?)
}

/// The model of a replay from its files: one controller file (any
/// [`AnyController`]), or the members of an ensemble.
pub fn load_replay_model(files: &[std::path::PathBuf]) -> Result<ReplayModel> {
    match files {
        [] => bail!("no model file"),
        [one] => ReplayModel::load(one),
        members => Ok(ReplayModel::Ensemble(
            GaussianEnsemble::load_members(members).context("loading the ensemble members")?,
        )),
    }
}

/// One replayed step, for the trace CSV.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TraceRow {
    /// Trajectory key (id values joined by `/`).
    pub trajectory: String,
    /// Step within the trajectory.
    pub t: u64,
    /// Whether the truth fell outside the interval.
    pub err: bool,
    /// `alpha_t` (NaN where the method has none).
    pub alpha: f64,
    /// `lambda_t` (NaN where the method has none).
    pub lambda: f64,
    /// `U_t`.
    pub uncertainty: f64,
    /// `U_t > beta`.
    pub flagged: bool,
    /// Interval lower bound per dimension.
    pub lower: Vec<f64>,
    /// Point prediction per dimension.
    pub mean: Vec<f64>,
    /// Interval upper bound per dimension.
    pub upper: Vec<f64>,
    /// Intended action per dimension.
    pub truth: Vec<f64>,
}

/// What a replay measured; serialised as the `--json` output. The metrics
/// (`coverage`, `mean_interval_size`, ... as in the authors' JSON) sit at
/// the top level beside the method.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReplayReport {
    /// Method name.
    pub method: &'static str,
    /// What produced the predictions: `engine` (`paper-network`, `chain`,
    /// `onnx-fast-path`, `onnx-tract`, `ensemble`), `kind` (`quantile`,
    /// `point`, `ensemble`) and the widths.
    pub predictor: PredictorInfo,
    /// Whether the published arithmetic was reproduced.
    pub paper_exact: bool,
    /// The nonconformity score calibrated (a point predictor's is always
    /// the additive one: `mean -+ lambda_t` around its zero-width interval).
    pub score: ScoreFunction,
    /// Monitor threshold.
    pub beta: f64,
    /// The run's metrics. `mean_interval_size` is the mean interval size
    /// (eq. 13) over bounded steps; for the ensemble in paper-exact mode the
    /// mean 1-sigma half-width, as published.
    #[serde(flatten)]
    pub summary: RunSummary,
    /// Steps where the predicted bounds crossed (lower > upper somewhere).
    pub n_crossed_quantiles: u64,
}

/// A replay's report and its per-step trace.
#[derive(Debug, Clone)]
pub struct ReplayOutcome {
    /// Summary metrics.
    pub report: ReplayReport,
    /// One row per step.
    pub trace: Vec<TraceRow>,
    /// The calibrator's state after the replay (the last model's, when
    /// pooled), to save for a returning user.
    pub state: CalibratorState,
    /// Each model's own summary, in order (one entry for a single model).
    pub per_model: Vec<RunSummary>,
    /// Each model's error tests over the distinct user steps (see
    /// [`crate::ErrorTest`]), in order.
    pub per_model_tests: Vec<StepTests>,
}

/// Checks that `data` has the columns the model needs.
fn check_columns(data: &Transitions, dims: teleop_model::PredictorDims) -> Result<()> {
    let d = data.dims();
    for (what, have, need) in [
        ("state", d.state, dims.state),
        ("input", d.input, dims.input),
        ("action", d.action, dims.action),
    ] {
        if have < need {
            bail!(
                "{}: the model needs {need} {what} columns, the file has {have}",
                data.source().display()
            );
        }
    }
    Ok(())
}

/// The intended action `y` as compared with the interval: rounded to `f32` in paper-exact
/// mode (the published code compares float32 tensors), as recorded otherwise.
fn intended_action(y: &[f64], paper_exact: bool, out: &mut Vec<f64>) {
    out.clear();
    if paper_exact {
        out.extend(y.iter().map(|x| f64::from(*x as f32)));
    } else {
        out.extend_from_slice(y);
    }
}

/// `||mean - truth||_2`; in paper-exact mode as `torch.norm` of a float32 difference.
fn prediction_error(mean: &[f64], truth: &[f64], paper_exact: bool) -> f64 {
    if paper_exact {
        let ss: f64 = mean
            .iter()
            .zip(truth)
            .map(|(m, y)| {
                let d = f64::from(*m as f32 - *y as f32);
                d * d
            })
            .sum();
        f64::from(ss.sqrt() as f32)
    } else {
        mean.iter()
            .zip(truth)
            .map(|(m, y)| (m - y) * (m - y))
            .sum::<f64>()
            .sqrt()
    }
}

/// The settings a replay of `kind` runs: on an ensemble, `qr` and `qr-paper`
/// take the ensemble's own interval (additive score, `lambda = 0`); a point
/// predictor's zero-width interval is calibrated with the additive score
/// (`mean -+ lambda_t`, lambda in action units), whatever score was asked.
fn settings_for(kind: PredictorKind, opts: &ReplayOptions) -> Result<ValidSessionSettings> {
    let method = opts.settings.method();
    if kind == PredictorKind::Point {
        return Ok(opts.settings.for_kind(kind)?);
    }
    if kind != PredictorKind::Ensemble
        || !matches!(method.kind(), MethodKind::Qr | MethodKind::QrPaper)
    {
        return Ok(opts.settings.clone());
    }
    let own = MethodSpec::Qr(
        QrParams::new()
            .alpha(method.alpha())
            .score(ScoreFunction::Additive),
    );
    Ok(teleop_session::SessionSettings::new()
        .method(own)
        .beta(opts.settings.beta())
        .check()?)
}

/// The calibrator a replay starts from: the saved one, or a fresh one warm-started.
fn calibrator(method: &ValidMethodSpec, dim: usize, opts: &ReplayOptions) -> Result<AnyCalibrator> {
    if let Some(state) = &opts.resume {
        if !method.is_persistent() {
            bail!(
                "a saved state can only resume a persistent-* method, not {}",
                method.name()
            );
        }
        return AnyCalibrator::resume(state.clone(), method, dim)
            .context("resuming the saved calibrator");
    }
    let mut c = method.build(dim)?;
    if !opts.warm_start.is_empty() {
        c.warm_start(&opts.warm_start)?;
    }
    Ok(c)
}

/// Replays `model` over every trajectory of `data`; calibration state is
/// reset at the start of each trajectory, as in the paper (a persistent
/// method keeps it).
pub fn replay(
    model: &ReplayModel,
    data: &Transitions,
    opts: &ReplayOptions,
) -> Result<ReplayOutcome> {
    replay_pooled(std::slice::from_ref(model), data, opts)
}

/// Everything one pass over the data accumulates, pooled across models.
struct Pass<'a> {
    data: &'a Transitions,
    opts: &'a ReplayOptions,
    /// Every model's steps.
    metrics: RunMetrics,
    /// The current model's steps.
    model_metrics: RunMetrics,
    /// The current model's errors per distinct step.
    step_errors: StepErrors,
    trace: Vec<TraceRow>,
    crossed: u64,
    truth: Vec<f64>,
}

impl Pass<'_> {
    /// Replays every trajectory through `session`; `size`, when given, is
    /// the interval size recorded for a step (the published ensemble size).
    fn run<P: Predictor>(
        &mut self,
        session: &mut Session<P>,
        size: Option<fn(&Session<P>) -> f64>,
    ) -> Result<()> {
        let dims = session.dims();
        let (s, l, a) = (dims.state, dims.input, dims.action);
        let paper_exact = self.opts.paper_exact();
        let data = self.data;
        for range in data.trajectories() {
            session.start_trajectory();
            self.metrics.start_trajectory();
            self.model_metrics.start_trajectory();
            for i in range {
                let row = || format!("{}: row {}", data.source().display(), i + 1);
                let d = session
                    .decide(&data.state(i)[..s], &data.input(i)[..l])
                    .with_context(row)?;
                let (lower, mean, upper) = (d.lower.to_vec(), d.action.to_vec(), d.upper.to_vec());
                let flagged = d.flagged;
                let published_size = size.map(|f| f(session));
                let p = session.prediction();
                self.crossed += u64::from(p.lower.iter().zip(&p.upper).any(|(lo, hi)| lo > hi));
                intended_action(&data.action(i)[..a], paper_exact, &mut self.truth);
                let mut step = session.feedback(&self.truth).with_context(row)?;
                if let Some(s) = published_size {
                    step.interval_size = s;
                }
                let error = prediction_error(&mean, &self.truth, paper_exact);
                self.metrics.record(&step, flagged, error);
                self.model_metrics.record(&step, flagged, error);
                let key = data.state(i)[..s]
                    .iter()
                    .chain(&data.input(i)[..l])
                    .chain(&self.truth)
                    .copied();
                self.step_errors.record(key, error, flagged);
                self.trace.push(trace_row(
                    data,
                    i,
                    &step,
                    flagged,
                    lower,
                    mean,
                    upper,
                    &self.truth,
                ));
            }
        }
        Ok(())
    }
}

/// Replays each of `models` (independently trained controllers of one setting) over every
/// trajectory of `data` and pools the metrics: every (model, trajectory) pair counts as one
/// trajectory. On short deterministic data (GridWorld: 42 identical steps per trajectory) one
/// network's coverage is decided by a handful of steps; pooling several shows what the method
/// does rather than what one initialisation happened to do. With several models the trace's
/// trajectory keys are prefixed `net{k}/`.
///
/// The pooled (model, step) pairs are replicates of the same user steps, not independent
/// samples, so with several models the pooled summary carries no t-test; each model's own
/// tests over the distinct user steps are in [`ReplayOutcome::per_model_tests`].
pub fn replay_pooled(
    models: &[ReplayModel],
    data: &Transitions,
    opts: &ReplayOptions,
) -> Result<ReplayOutcome> {
    replay_models(models, data, opts, None)
}

/// [`replay_pooled`] with each model's own monitor threshold: `betas[k]` for
/// `models[k]` (a threshold derived from each network's own data). The
/// report's `beta` is then the median of `betas`.
pub fn replay_pooled_at(
    models: &[ReplayModel],
    data: &Transitions,
    opts: &ReplayOptions,
    betas: &[f64],
) -> Result<ReplayOutcome> {
    if betas.len() != models.len() {
        bail!(
            "{} thresholds for {} models: one per model",
            betas.len(),
            models.len()
        );
    }
    replay_models(models, data, opts, Some(betas))
}

fn replay_models(
    models: &[ReplayModel],
    data: &Transitions,
    opts: &ReplayOptions,
    betas: Option<&[f64]>,
) -> Result<ReplayOutcome> {
    let Some(first) = models.first() else {
        bail!("no model to replay");
    };
    let dims = first.dims();
    if let Some(m) = models.iter().find(|m| m.dims() != dims) {
        bail!(
            "pooled models differ in their dimensions: {:?} and {:?}",
            dims,
            m.dims()
        );
    }
    check_columns(data, dims)?;
    let mut pass = Pass {
        data,
        opts,
        metrics: RunMetrics::new(),
        model_metrics: RunMetrics::new(),
        step_errors: StepErrors::default(),
        trace: Vec::with_capacity(data.len() * models.len()),
        crossed: 0,
        truth: Vec::with_capacity(dims.action),
    };
    let mut last: Option<(ValidMethodSpec, PredictorInfo, CalibratorState)> = None;
    let mut per_model = Vec::with_capacity(models.len());
    let mut per_model_tests = Vec::with_capacity(models.len());
    for (k, model) in models.iter().enumerate() {
        let pass_start = pass.trace.len();
        let own;
        let opts = match betas {
            Some(b) => {
                own = ReplayOptions {
                    settings: opts.settings.with_beta(b[k])?,
                    ..opts.clone()
                };
                &own
            }
            None => opts,
        };
        let (settings, info, state) = match model {
            ReplayModel::Controller(net) => {
                let settings = settings_for(net.kind(), opts)?;
                let cal = calibrator(settings.method(), dims.action, opts)?;
                let mut session = Session::resume(net, settings.clone(), cal, 0)?;
                pass.run(&mut session, None)?;
                (settings, model.info(), session.calibrator().state())
            }
            ReplayModel::Ensemble(ens) => {
                let mode = if opts.paper_exact() {
                    CombineMode::PaperExact
                } else {
                    CombineMode::Mixture { k: opts.ensemble_k }
                };
                let ens = ens.clone().with_combine(mode)?;
                let settings = settings_for(ens.kind(), opts)?;
                let cal = calibrator(settings.method(), dims.action, opts)?;
                let mut session = Session::resume(&ens, settings.clone(), cal, 0)?;
                // The published size: numpy's float32 mean of the 1-sigma half-widths.
                let size: Option<fn(&Session<&GaussianEnsemble>) -> f64> = opts
                    .paper_exact()
                    .then_some(|s| s.scratch().prediction().size);
                pass.run(&mut session, size)?;
                (settings, model.info(), session.calibrator().state())
            }
        };
        if models.len() > 1 {
            for r in &mut pass.trace[pass_start..] {
                r.trajectory = format!("net{k}/{}", r.trajectory);
            }
        }
        per_model.push(std::mem::take(&mut pass.model_metrics).summary(settings.method()));
        per_model_tests.push(std::mem::take(&mut pass.step_errors).tests());
        last = Some((settings.method().clone(), info, state));
    }
    let Some((method, predictor, state)) = last else {
        bail!("no model to replay");
    };
    if pass.metrics.errs().is_empty() {
        bail!("{}: no rows to replay", data.source().display());
    }
    let mut summary = pass.metrics.summary(&method);
    if models.len() > 1 {
        summary.ttest = None;
        summary.welch_ttest = None;
    }
    Ok(ReplayOutcome {
        report: ReplayReport {
            method: opts.settings.method().name(),
            predictor,
            paper_exact: opts.paper_exact(),
            score: method.score(),
            beta: match betas {
                Some(b) => crate::order_stats::median(b).unwrap_or(f64::NAN),
                None => opts.settings.beta(),
            },
            summary,
            n_crossed_quantiles: pass.crossed,
        },
        trace: pass.trace,
        state,
        per_model,
        per_model_tests,
    })
}

/// The nonconformity scores (`score`) of `model` on every row of `data`, in
/// row order: the warm start of a persistent method or split CQR's
/// calibration set.
pub fn model_scores(
    model: &impl Predictor,
    data: &Transitions,
    score: ScoreFunction,
) -> Result<Vec<f64>> {
    let dims = model.dims();
    check_columns(data, dims)?;
    let (s, l, a) = (dims.state, dims.input, dims.action);
    let mut scratch = Default::default();
    let mut out = PredictorOutput::new(a);
    let mut scores = Vec::with_capacity(data.len());
    for i in 0..data.len() {
        model
            .predict_into(
                &data.state(i)[..s],
                &data.input(i)[..l],
                &mut scratch,
                &mut out,
            )
            .with_context(|| format!("{}: row {}", data.source().display(), i + 1))?;
        let p = Prediction::new(&out.lower, &out.mean, &out.upper);
        scores.push(score.score(&p, &data.action(i)[..a]));
    }
    Ok(scores)
}

#[allow(clippy::too_many_arguments)]
fn trace_row(
    data: &Transitions,
    i: usize,
    step: &Step,
    flagged: bool,
    lower: Vec<f64>,
    mean: Vec<f64>,
    upper: Vec<f64>,
    truth: &[f64],
) -> TraceRow {
    TraceRow {
        trajectory: data.ids(i).join("/"),
        t: data.t(i),
        err: step.err,
        alpha: step.alpha,
        lambda: step.lambda,
        uncertainty: step.uncertainty,
        flagged,
        lower,
        mean,
        upper,
        truth: truth.to_vec(),
    }
}

/// Writes the report as pretty JSON, atomically.
pub fn write_json(report: &impl Serialize, path: &Path) -> Result<()> {
    let text = serde_json::to_string_pretty(report)?;
    teleop_data::write_atomic(path, |w| {
        w.write_all(text.as_bytes())?;
        w.write_all(b"\n")
    })
    .with_context(|| format!("writing {}", path.display()))
}

/// Writes the per-step trace as CSV (quoted where a trajectory key needs
/// it), atomically.
pub fn write_trace(trace: &[TraceRow], path: &Path) -> Result<()> {
    let dim = trace.first().map_or(0, |r| r.truth.len());
    teleop_data::write_atomic(path, |w| {
        let mut out = csv::Writer::from_writer(w);
        let mut header: Vec<String> = ["trajectory", "t", "err", "alpha", "lambda", "U", "flagged"]
            .map(String::from)
            .to_vec();
        for d in 0..dim {
            header.extend([
                format!("lower{d}"),
                format!("mean{d}"),
                format!("upper{d}"),
                format!("truth{d}"),
            ]);
        }
        out.write_record(&header)?;
        let mut record = Vec::with_capacity(header.len());
        for r in trace {
            record.clear();
            record.extend([
                r.trajectory.clone(),
                r.t.to_string(),
                u8::from(r.err).to_string(),
                format!("{:?}", r.alpha),
                format!("{:?}", r.lambda),
                format!("{:?}", r.uncertainty),
                u8::from(r.flagged).to_string(),
            ]);
            for d in 0..dim {
                record.extend(
                    [r.lower[d], r.mean[d], r.upper[d], r.truth[d]].map(|x| format!("{x:?}")),
                );
            }
            out.write_record(&record)?;
        }
        out.flush()
    })
    .with_context(|| format!("writing {}", path.display()))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use teleop_session::SessionSettings;
    use teleop_sim::{Context, Env, GenerateSpec, Who, generate};

    fn gridworld_alice() -> Transitions {
        let spec = GenerateSpec::new(Env::GridWorld, Context::LatentPreferences, Who::Alice, 0);
        generate(&spec).unwrap().to_transitions().unwrap()
    }

    fn net(seed: u64) -> ReplayModel {
        ReplayModel::from(
            QuantileController::init(teleop_model::ControllerConfig::GRIDWORLD, seed).unwrap(),
        )
    }

    fn opts(method: &str, beta: f64) -> ReplayOptions {
        ReplayOptions::new(
            SessionSettings::new()
                .method(method.parse().unwrap())
                .beta(beta)
                .check()
                .unwrap(),
        )
    }

    #[test]
    fn pooling_counts_every_model_trajectory_pair_once() {
        let data = gridworld_alice();
        let opts = opts("acqr-paper", 1.5);
        let (a, b) = (net(1), net(2));
        let ra = replay(&a, &data, &opts).unwrap().report;
        let rb = replay(&b, &data, &opts).unwrap().report;
        let pooled = replay_pooled(&[a, b], &data, &opts).unwrap();
        let (p, sa, sb) = (&pooled.report.summary, &ra.summary, &rb.summary);
        assert_eq!(p.n_steps, sa.n_steps + sb.n_steps);
        assert_eq!(p.n_trajectories, sa.n_trajectories + sb.n_trajectories);
        // Equal lengths: the pooled coverage is the mean of the two.
        assert!((p.coverage - (sa.coverage + sb.coverage) / 2.0).abs() < 1e-12);
        assert_eq!(p.n_flagged, sa.n_flagged + sb.n_flagged);
        assert!(pooled.trace[0].trajectory.starts_with("net0/"));
        assert!(pooled.trace.last().unwrap().trajectory.starts_with("net1/"));
    }

    #[test]
    fn pooled_models_each_get_their_own_beta_and_test() {
        let data = gridworld_alice();
        let o = opts("acqr-paper", 1.5);
        let (a, b) = (net(1), net(2));
        // Each model alone at its own beta ...
        let sa = replay(&a, &data, &opts("acqr-paper", 0.5))
            .unwrap()
            .report
            .summary;
        let sb = replay(&b, &data, &opts("acqr-paper", 3.0))
            .unwrap()
            .report
            .summary;
        // ... is what the pooled replay does for it.
        let pooled = replay_pooled_at(&[a.clone(), b.clone()], &data, &o, &[0.5, 3.0]).unwrap();
        assert_eq!(pooled.report.summary.n_flagged, sa.n_flagged + sb.n_flagged);
        assert_eq!(pooled.per_model[0].n_flagged, sa.n_flagged);
        assert_eq!(pooled.per_model[1].n_flagged, sb.n_flagged);
        let own = replay(&net(1), &data, &opts("acqr-paper", 0.5)).unwrap();
        assert_eq!(
            pooled.per_model_tests[0], own.per_model_tests[0],
            "each model's own test"
        );
        // 18 identical trajectories of 42 steps: 42 samples.
        assert_eq!(own.per_model_tests[0].distinct_steps, 42);
        assert_eq!(
            pooled.report.beta, 0.5,
            "the median (lower middle) of the betas"
        );
        // The pooled summary carries no test: its (model, step) pairs are replicates.
        assert!(
            pooled.report.summary.ttest.is_none() && pooled.report.summary.welch_ttest.is_none()
        );
        assert!(replay_pooled_at(&[a, b], &data, &o, &[1.0]).is_err());
    }

    #[test]
    fn pooling_needs_a_model_and_equal_dimensions() {
        let data = gridworld_alice();
        let opts = opts("acqr", 0.05);
        assert!(replay_pooled(&[], &data, &opts).is_err());
        let seven = ReplayModel::from(
            QuantileController::init(teleop_model::ControllerConfig::PAPER_7DOF, 1).unwrap(),
        );
        let err = replay_pooled(&[net(1), seven], &data, &opts).unwrap_err();
        assert!(err.to_string().contains("dimensions"), "{err}");
    }

    #[test]
    fn the_ensembles_own_interval_is_replayed_exactly() {
        let data = gridworld_alice();
        let ens = GaussianEnsemble::init(
            teleop_model::ControllerConfig::GRIDWORLD,
            3,
            9,
            teleop_model::VarianceHead::Softplus,
        )
        .unwrap();
        let out = replay(&ReplayModel::Ensemble(ens.clone()), &data, &opts("qr", 1.0)).unwrap();
        assert_eq!(out.report.predictor.kind, PredictorKind::Ensemble);
        assert_eq!(out.report.predictor.engine, Engine::Ensemble);
        for (r, i) in out.trace.iter().zip(0..) {
            let p = ens
                .predict(data.state(i), data.input(i), CombineMode::default())
                .unwrap();
            assert_eq!(r.lower, p.lower, "row {i}");
            assert_eq!(r.upper, p.upper, "row {i}");
        }
    }

    #[test]
    fn only_persistent_methods_resume_and_only_some_take_warm_starts() {
        let data = gridworld_alice();
        let model = net(3);
        let mut o = opts("acqr", 1.0);
        o.warm_start = vec![1.0; 10];
        assert!(
            replay(&model, &data, &o).is_err(),
            "acqr takes no warm start"
        );
        let mut p = opts("persistent-pid", 1.0);
        p.warm_start = vec![1.0; 10];
        let first = replay(&model, &data, &p).unwrap();
        let mut resumed = opts("persistent-pid", 1.0);
        resumed.resume = Some(first.state.clone());
        assert!(replay(&model, &data, &resumed).is_ok());
        let mut wrong = opts("acqr", 1.0);
        wrong.resume = Some(first.state);
        assert!(replay(&model, &data, &wrong).is_err());
    }
}
