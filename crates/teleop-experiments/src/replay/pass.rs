//! The pass: every row of a recording through one session, decide then feedback.

use anyhow::{Context, Result, bail};
use conformal::{
    AnyCalibrator, CalibratorState, MethodKind, MethodSpec, QrParams, RunMetrics, RunSummary,
    ScoreFunction, Step, ValidMethodSpec,
};
use serde::Serialize;
use teleop_data::Transitions;
use teleop_model::AnyPredictor;
use teleop_model::{CombineMode, GaussianEnsemble, Predictor, PredictorInfo, PredictorKind};
use teleop_session::{AdaptationSummary, Session, ValidSessionSettings};

use crate::error_test::{StepErrors, StepTests};

use super::model::check_columns;
use super::options::ReplayOptions;
use super::trace::{TraceRow, trace_row};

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
    /// When the replay asked for the intended action
    /// ([`teleop_session::QueryPolicy`], `always` by default).
    pub query: String,
    /// Steps asked and labelled, of `n_steps`: the labels the calibrator
    /// learned from. `coverage` is over every step all the same (the
    /// recording knows every intended action).
    pub labels: u64,
    /// What the controller learned from the answers, when the settings
    /// adapt it (`--adapt`; issue 32): the versions that took over, at which
    /// steps, and the rounds refused. The last model's, when pooled.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub adaptation: Option<AdaptationSummary>,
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
        .query(opts.settings.query())
        .label_seed(opts.settings.label_seed())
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
    model: &AnyPredictor,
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
    /// Steps labelled, pooled across models.
    labels: u64,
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
            self.step_errors.start_trajectory();
            self.metrics.start_trajectory();
            self.model_metrics.start_trajectory();
            for i in range {
                let row = || format!("{}: row {}", data.source().display(), i + 1);
                let d = session
                    .decide(&data.state(i)[..s], &data.input(i)[..l])
                    .with_context(row)?;
                let (lower, mean, upper) = (d.lower.to_vec(), d.action.to_vec(), d.upper.to_vec());
                let (flagged, ask, label_prob) = (d.flagged, d.ask, d.label_prob);
                intended_action(&data.action(i)[..a], paper_exact, &mut self.truth);
                // A step the policy does not ask ends with no label; it is
                // scored all the same (the recording knows its truth).
                let unlabelled = (!ask).then(|| Step {
                    t: d.t,
                    err: !d.covers(&self.truth),
                    score: f64::NAN,
                    alpha: f64::NAN,
                    lambda: f64::NAN,
                    kind: d.kind,
                    uncertainty: d.uncertainty,
                    interval_size: d.size(),
                });
                let published_size = size.map(|f| f(session));
                let p = session.prediction();
                self.crossed += u64::from(p.lower.iter().zip(&p.upper).any(|(lo, hi)| lo > hi));
                let mut step = match unlabelled {
                    Some(step) => {
                        session.skip().with_context(row)?;
                        step
                    }
                    None => {
                        self.labels += 1;
                        session.feedback(&self.truth).with_context(row)?
                    }
                };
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
                    (ask, label_prob),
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
    models: &[AnyPredictor],
    data: &Transitions,
    opts: &ReplayOptions,
) -> Result<ReplayOutcome> {
    replay_models(models, data, opts, None)
}

/// [`replay_pooled`] with each model's own monitor threshold: `betas[k]` for
/// `models[k]` (a threshold derived from each network's own data). The
/// report's `beta` is then the median of `betas`.
pub fn replay_pooled_at(
    models: &[AnyPredictor],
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
    models: &[AnyPredictor],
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
        labels: 0,
        truth: Vec::with_capacity(dims.action),
    };
    let mut last: Option<(ValidMethodSpec, PredictorInfo, CalibratorState)> = None;
    let mut adaptation = None;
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
            AnyPredictor::Ensemble(ens) => {
                let mode = if opts.paper_exact() {
                    CombineMode::PaperExact
                } else {
                    CombineMode::Mixture { k: opts.ensemble_k }
                };
                let ens = ens.clone().with_combine(mode)?;
                let settings = settings_for(ens.kind(), opts)?;
                let cal = calibrator(settings.method(), dims.action, opts)?;
                let mut session = Session::resume(&ens, settings.clone(), cal, 0, 0)?;
                // The published size: numpy's float32 mean of the 1-sigma half-widths.
                let size: Option<fn(&Session<&GaussianEnsemble>) -> f64> = opts
                    .paper_exact()
                    .then_some(|s| s.scratch().prediction().size);
                pass.run(&mut session, size)?;
                (settings, model.info(), session.calibrator().state())
            }
            net => {
                let settings = settings_for(net.kind(), opts)?;
                let cal = calibrator(settings.method(), dims.action, opts)?;
                let mut session = Session::resume(net, settings.clone(), cal, 0, 0)?;
                match (settings.adapt(), &opts.adapt_population) {
                    (Some(_), Some(rows)) => {
                        session.set_replay_population(std::sync::Arc::clone(rows))?;
                    }
                    (Some(a), None) if a.replay_share > 0.0 => bail!(
                        "adaptation with a replay share of {} needs the training population to \
                         replay (--adapt-replay FILE), or a replay share of 0",
                        a.replay_share
                    ),
                    _ => {}
                }
                pass.run(&mut session, None)?;
                adaptation = session.adaptation().map(|a| a.summary());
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
            query: opts.settings.query().to_string(),
            labels: pass.labels,
            adaptation,
        },
        trace: pass.trace,
        state,
        per_model,
        per_model_tests,
    })
}
