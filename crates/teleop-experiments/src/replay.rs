//! Replaying a controller over recorded transitions, step by step, as if the
//! person were driving the robot live.

use std::path::Path;

use anyhow::{Context, Result, bail};
use conformal::{
    AcqrCalibrator, AcqrParams, Calibrator, DtAciCalibrator, DtAciParams, FixedLambda, PaperAcqr,
    PaperMethod, PersistentCalibrator, PersistentInner, Prediction, QuantileTracker,
    QuantileTrackerParams, RunMetrics, RunSummary, ScoreFunction, Step, TTest, TrajectoryPolicy,
    UncertaintyMonitor,
};
use serde::Serialize;
use teleop_data::Transitions;
use teleop_model::{ControllerScratch, QuantileController};

/// How intervals are produced during a replay.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ReplayMethod {
    /// Adaptive conformalized quantile regression.
    Acqr,
    /// The network's own quantiles, uncalibrated.
    Qr,
    /// The Gaussian ensemble's mean +/- k sigma.
    Ensemble,
    /// DtACI (Gibbs and Candes 2022): ACI experts re-weighted online.
    Dtaci,
    /// Conformal PID control: the quantile tracked on the score scale.
    Pid,
    /// Exact ACQR whose state persists across the trajectories of a replay,
    /// warm-started from [`ReplayOptions::warm_start`].
    PersistentAcqr,
    /// Conformal PID whose state persists across trajectories, warm-started
    /// from [`ReplayOptions::warm_start`].
    PersistentPid,
    /// DtACI whose state persists across trajectories, warm-started from
    /// [`ReplayOptions::warm_start`].
    PersistentDtaci,
}

impl ReplayMethod {
    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            ReplayMethod::Acqr => "acqr",
            ReplayMethod::Qr => "qr",
            ReplayMethod::Ensemble => "ensemble",
            ReplayMethod::Dtaci => "dtaci",
            ReplayMethod::Pid => "pid",
            ReplayMethod::PersistentAcqr => "persistent-acqr",
            ReplayMethod::PersistentPid => "persistent-pid",
            ReplayMethod::PersistentDtaci => "persistent-dtaci",
        }
    }

    /// Every calibrating method (not the ensemble), in a fixed order.
    pub fn calibrators() -> [ReplayMethod; 7] {
        [
            ReplayMethod::Qr,
            ReplayMethod::Acqr,
            ReplayMethod::Dtaci,
            ReplayMethod::Pid,
            ReplayMethod::PersistentAcqr,
            ReplayMethod::PersistentPid,
            ReplayMethod::PersistentDtaci,
        ]
    }
}

/// Score window of the persistent methods: the last this many scores
/// (warm-start scores included) set the quantile.
pub const PERSISTENT_WINDOW: usize = 500;

/// Settings of a replay.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReplayOptions {
    /// Calibration method.
    pub method: ReplayMethod,
    /// Reproduce the published code's arithmetic and quirks.
    pub paper_exact: bool,
    /// Target miscoverage (default 0.1).
    pub alpha: f64,
    /// ACI step size (default 0.005).
    pub gamma: f64,
    /// Uncertainty threshold of the monitor.
    pub beta: f64,
    /// Half-width floor of the multiplicative score (default 0.001).
    pub epsilon: f64,
    /// Ensemble interval half-width in standard deviations (default 1).
    pub ensemble_k: f64,
    /// Held-out scores that warm-start the persistent methods (default none).
    #[serde(skip)]
    pub warm_start: Vec<f64>,
    /// A persistent method's saved state to continue from (a returning
    /// user); `warm_start` is then ignored.
    #[serde(skip)]
    pub resume: Option<conformal::PersistentState>,
}

impl Default for ReplayOptions {
    fn default() -> Self {
        Self {
            method: ReplayMethod::Acqr,
            paper_exact: false,
            alpha: conformal::DEFAULT_ALPHA,
            gamma: conformal::DEFAULT_GAMMA,
            beta: 0.05,
            epsilon: conformal::DEFAULT_EPSILON,
            ensemble_k: 1.0,
            warm_start: Vec::new(),
            resume: None,
        }
    }
}

impl ReplayOptions {
    /// Checks every parameter (alpha in (0, 1), gamma > 0, beta >= 0,
    /// epsilon > 0, k > 0) before any work is done.
    pub fn check(&self) -> Result<()> {
        AcqrParams::new()
            .alpha(self.alpha)
            .gamma(self.gamma)
            .score(ScoreFunction::multiplicative(self.epsilon)?)
            .check()?;
        UncertaintyMonitor::new(self.beta)?;
        if !(self.ensemble_k.is_finite() && self.ensemble_k > 0.0) {
            bail!(
                "the ensemble's k must be a positive number of standard deviations, got {}",
                self.ensemble_k
            );
        }
        Ok(())
    }
}

/// The models a replay runs.
#[derive(Debug, Clone)]
pub enum ReplayModel {
    /// One quantile controller (QR and ACQR).
    Quantile(QuantileController),
    /// Ensemble members.
    Ensemble(teleop_model::GaussianEnsemble),
}

impl ReplayModel {
    fn dims(&self) -> (usize, usize, usize) {
        let c = match self {
            ReplayModel::Quantile(m) => *m.config(),
            ReplayModel::Ensemble(e) => *e.config(),
        };
        (c.state_dim, c.input_dim, c.action_dim)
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

/// What a replay measured; serialised as the `--json` output.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReplayReport {
    /// Method name.
    pub method: &'static str,
    /// Whether the published arithmetic was reproduced.
    pub paper_exact: bool,
    /// Monitor threshold.
    pub beta: f64,
    /// Pooled coverage.
    pub coverage: f64,
    /// Mean interval size over bounded steps (ensemble in paper-exact mode:
    /// the mean 1-sigma half-width, as published).
    pub mean_interval_size: f64,
    /// Population standard deviation of the interval size.
    pub std_interval_size: f64,
    /// Steps replayed.
    pub n_steps: u64,
    /// Trajectories replayed.
    pub n_trajectories: u64,
    /// Steps flagged by the monitor.
    pub n_flagged: u64,
    /// Steps whose interval was unbounded.
    pub n_unbounded: u64,
    /// Steps where the network's quantiles crossed (q_lo > q_hi somewhere).
    pub n_crossed_quantiles: u64,
    /// Longest run of consecutive misses within a trajectory.
    pub longest_miss_run: u64,
    /// `|miscoverage - alpha|`.
    pub miscoverage_gap: f64,
    /// The ACI bound on that gap (ACQR; pooled over trajectory restarts).
    pub aci_bound: f64,
    /// Mean `||mean - truth||_2` at flagged steps.
    pub mean_prediction_error_at_uncertain_states: f64,
    /// Mean `||mean - truth||_2` at unflagged steps.
    pub mean_prediction_error_at_certain_states: f64,
    /// Std of the error at flagged steps.
    pub std_prediction_error_at_uncertain_states: f64,
    /// Std of the error at unflagged steps.
    pub std_prediction_error_at_certain_states: f64,
    /// Student's t-test (as published).
    pub ttest: Option<TTest>,
    /// Welch's t-test.
    pub welch_ttest: Option<TTest>,
}

impl ReplayReport {
    fn new(method: &'static str, opts: &ReplayOptions, s: RunSummary, crossed: u64) -> Self {
        Self {
            method,
            paper_exact: opts.paper_exact,
            beta: opts.beta,
            coverage: s.coverage,
            mean_interval_size: s.mean_interval_size,
            std_interval_size: s.std_interval_size,
            n_steps: s.n_steps,
            n_trajectories: s.n_trajectories,
            n_flagged: s.n_flagged,
            n_unbounded: s.n_unbounded,
            n_crossed_quantiles: crossed,
            longest_miss_run: s.longest_miss_run,
            miscoverage_gap: s.miscoverage_gap,
            aci_bound: s.aci_bound,
            mean_prediction_error_at_uncertain_states: s.mean_prediction_error_at_uncertain_states,
            mean_prediction_error_at_certain_states: s.mean_prediction_error_at_certain_states,
            std_prediction_error_at_uncertain_states: s.std_prediction_error_at_uncertain_states,
            std_prediction_error_at_certain_states: s.std_prediction_error_at_certain_states,
            ttest: s.ttest,
            welch_ttest: s.welch_ttest,
        }
    }
}

/// A replay's report and its per-step trace.
#[derive(Debug, Clone)]
pub struct ReplayOutcome {
    /// Summary metrics.
    pub report: ReplayReport,
    /// One row per step.
    pub trace: Vec<TraceRow>,
    /// The persistent method's state after the replay, to save for the user.
    pub persistent_state: Option<conformal::PersistentState>,
}

/// A calibrator of the replay, kept concrete where its state is wanted.
enum Cal {
    Any(Box<dyn Calibrator>),
    Persistent(Box<PersistentCalibrator>),
}

impl Cal {
    fn get(&mut self) -> &mut dyn Calibrator {
        match self {
            Cal::Any(c) => c.as_mut(),
            Cal::Persistent(c) => c.as_mut(),
        }
    }
}

fn calibrator(opts: &ReplayOptions, dim: usize) -> Result<Cal> {
    let score = ScoreFunction::multiplicative(opts.epsilon)?;
    let params = AcqrParams::new()
        .alpha(opts.alpha)
        .gamma(opts.gamma)
        .score(score)
        // The eps floor of eq. 5 absorbs crossed network quantiles; they
        // are counted in the report instead of aborting the replay.
        .reject_crossed_quantiles(false);
    let dtaci = DtAciParams::new()
        .alpha(opts.alpha)
        .score(score)
        .reject_crossed_quantiles(false);
    let pid = QuantileTrackerParams::new()
        .alpha(opts.alpha)
        .score(score)
        .reject_crossed_quantiles(false);
    let persistent = |inner: PersistentInner| -> Result<Cal> {
        let fresh = PersistentCalibrator::new(inner, TrajectoryPolicy::KeepAll);
        let c = match &opts.resume {
            Some(state) => {
                let c = PersistentCalibrator::from_state(state.clone())?;
                if c.name() != fresh.name() || c.dim() != dim {
                    bail!(
                        "the saved state is for {} with {} outputs, not {} with {dim}",
                        c.name(),
                        c.dim(),
                        fresh.name()
                    );
                }
                c
            }
            None => {
                let mut c = fresh;
                c.warm_start(&opts.warm_start)?;
                c
            }
        };
        Ok(Cal::Persistent(Box::new(c)))
    };
    let acqr = params.check()?;
    if opts.resume.is_some() && !opts.method.name().starts_with("persistent-") {
        bail!(
            "a saved state can only resume a persistent-* method, not {}",
            opts.method.name()
        );
    }
    let any = |c: Box<dyn Calibrator>| Ok(Cal::Any(c));
    match (opts.method, opts.paper_exact) {
        (ReplayMethod::Acqr, false) => any(Box::new(AcqrCalibrator::new(acqr, dim)?)),
        (ReplayMethod::Acqr, true) => any(Box::new(PaperAcqr::new(PaperMethod::Acqr, acqr, dim)?)),
        (ReplayMethod::Qr, false) => any(Box::new(
            FixedLambda::uncalibrated(score, dim)?.reject_crossed_quantiles(false),
        )),
        (ReplayMethod::Qr, true) => any(Box::new(PaperAcqr::new(PaperMethod::Qr, acqr, dim)?)),
        (ReplayMethod::Ensemble, _) => bail!("the ensemble is not a calibrator"),
        (m, true) => bail!(
            "--paper-exact applies to acqr and qr only, not {}",
            m.name()
        ),
        (ReplayMethod::Dtaci, false) => any(Box::new(DtAciCalibrator::new(dtaci.check()?, dim)?)),
        (ReplayMethod::Pid, false) => any(Box::new(QuantileTracker::new(pid.check()?, dim)?)),
        (ReplayMethod::PersistentAcqr, false) => persistent(PersistentInner::Acqr(
            AcqrCalibrator::new(params.window(PERSISTENT_WINDOW).check()?, dim)?,
        )),
        (ReplayMethod::PersistentPid, false) => persistent(PersistentInner::Pid(
            QuantileTracker::new(pid.check()?, dim)?,
        )),
        (ReplayMethod::PersistentDtaci, false) => persistent(PersistentInner::DtAci(
            DtAciCalibrator::new(dtaci.window(PERSISTENT_WINDOW).check()?, dim)?,
        )),
    }
}

/// Checks that `data` has the columns the model needs.
fn check_columns(data: &Transitions, s: usize, l: usize, a: usize) -> Result<()> {
    let d = data.dims();
    for (what, have, need) in [
        ("state", d.state, s),
        ("input", d.input, l),
        ("action", d.action, a),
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

/// Replays `model` over every trajectory of `data`; calibration state is
/// reset at the start of each trajectory, as in the paper.
pub fn replay(
    model: &ReplayModel,
    data: &Transitions,
    opts: &ReplayOptions,
) -> Result<ReplayOutcome> {
    replay_pooled(std::slice::from_ref(model), data, opts)
}

/// Replays each of `models` (independently trained controllers of one setting) over every
/// trajectory of `data` and pools the metrics: every (model, trajectory) pair counts as one
/// trajectory. On short deterministic data (GridWorld: 42 identical steps per trajectory) one
/// network's coverage is decided by a handful of steps; pooling several shows what the method
/// does rather than what one initialisation happened to do. With several models the trace's
/// trajectory keys are prefixed `net{k}/`, and a persistent method's state is the last one's.
pub fn replay_pooled(
    models: &[ReplayModel],
    data: &Transitions,
    opts: &ReplayOptions,
) -> Result<ReplayOutcome> {
    opts.check()?;
    let Some(first) = models.first() else {
        bail!("no model to replay");
    };
    let (s, l, a) = first.dims();
    if let Some(m) = models.iter().find(|m| m.dims() != (s, l, a)) {
        bail!(
            "pooled models differ in their dimensions: {:?} and {:?}",
            (s, l, a),
            m.dims()
        );
    }
    check_columns(data, s, l, a)?;
    let monitor = UncertaintyMonitor::new(opts.beta)?;
    let mut metrics = RunMetrics::new();
    let mut trace = Vec::with_capacity(data.len() * models.len());
    let mut crossed = 0u64;
    let mut truth = Vec::with_capacity(a);
    let (mut lower, mut mean, mut upper) = (vec![0.0; a], vec![0.0; a], vec![0.0; a]);
    let mut method_name = "";
    let mut persistent_state = None;
    for (k, model) in models.iter().enumerate() {
        let pass_start = trace.len();
        match model {
            ReplayModel::Quantile(net) => {
                if opts.method == ReplayMethod::Ensemble {
                    bail!(
                        "--method ensemble needs ensemble members (give --model once per member)"
                    );
                }
                let mut holder = calibrator(opts, a)?;
                let cal = holder.get();
                method_name = cal.name();
                let mut scratch = ControllerScratch::default();
                let mut out = teleop_model::Prediction::new(a);
                for range in data.trajectories() {
                    cal.reset();
                    metrics.start_trajectory();
                    for i in range {
                        net.forward_into(
                            &data.state(i)[..s],
                            &data.input(i)[..l],
                            &mut scratch,
                            &mut out,
                        )
                        .with_context(|| format!("{}: row {}", data.source().display(), i + 1))?;
                        for d in 0..a {
                            lower[d] = f64::from(out.lower()[d]);
                            mean[d] = f64::from(out.mean()[d]);
                            upper[d] = f64::from(out.upper()[d]);
                        }
                        crossed += u64::from(lower.iter().zip(&upper).any(|(lo, hi)| lo > hi));
                        intended_action(&data.action(i)[..a], opts.paper_exact, &mut truth);
                        let interval = cal.interval(Prediction::new(&lower, &mean, &upper))?;
                        let (ilo, ihi) = (interval.lower.clone(), interval.upper.clone());
                        let step = cal.observe(&truth)?;
                        let flagged = monitor.flags(step.uncertainty);
                        metrics.record(
                            &step,
                            flagged,
                            prediction_error(&mean, &truth, opts.paper_exact),
                        );
                        trace.push(trace_row(data, i, &step, flagged, ilo, &mean, ihi, &truth));
                    }
                }
                if let Cal::Persistent(p) = &holder {
                    persistent_state = Some(p.state());
                }
            }
            ReplayModel::Ensemble(ens) => {
                if opts.method != ReplayMethod::Ensemble {
                    bail!("several --model files form an ensemble: use --method ensemble");
                }
                method_name = "ensemble";
                let mut scratch = teleop_model::EnsembleScratch::default();
                let mut out = teleop_model::EnsemblePrediction::default();
                let mode = if opts.paper_exact {
                    teleop_model::CombineMode::PaperExact
                } else {
                    teleop_model::CombineMode::Mixture { k: opts.ensemble_k }
                };
                for range in data.trajectories() {
                    metrics.start_trajectory();
                    for i in range {
                        let (st, inp) = (&data.state(i)[..s], &data.input(i)[..l]);
                        ens.predict_into(st, inp, mode, &mut scratch, &mut out)
                            .with_context(|| {
                                format!("{}: row {}", data.source().display(), i + 1)
                            })?;
                        intended_action(&data.action(i)[..a], opts.paper_exact, &mut truth);
                        lower.copy_from_slice(&out.lower);
                        mean.copy_from_slice(&out.mean);
                        upper.copy_from_slice(&out.upper);
                        // NaN bounds (a negative pooled variance) cover nothing.
                        let covered = out.covers(&truth);
                        let size = if opts.paper_exact {
                            out.size
                        } else {
                            lower
                                .iter()
                                .zip(&upper)
                                .map(|(lo, hi)| hi - lo)
                                .sum::<f64>()
                                / a as f64
                        };
                        let u = lower
                            .iter()
                            .zip(&upper)
                            .map(|(lo, hi)| (hi - lo) * (hi - lo))
                            .sum::<f64>()
                            .sqrt();
                        let step = Step {
                            t: data.t(i),
                            err: !covered,
                            score: f64::NAN,
                            alpha: f64::NAN,
                            lambda: f64::NAN,
                            kind: conformal::IntervalKind::Bounded,
                            uncertainty: u,
                            mean_length: size,
                        };
                        let flagged = monitor.flags(u);
                        metrics.record(
                            &step,
                            flagged,
                            prediction_error(&mean, &truth, opts.paper_exact),
                        );
                        trace.push(trace_row(
                            data,
                            i,
                            &step,
                            flagged,
                            lower.clone(),
                            &mean,
                            upper.clone(),
                            &truth,
                        ));
                    }
                }
            }
        }
        if models.len() > 1 {
            for r in &mut trace[pass_start..] {
                r.trajectory = format!("net{k}/{}", r.trajectory);
            }
        }
    }
    if metrics.errs().is_empty() {
        bail!("{}: no rows to replay", data.source().display());
    }
    let summary = metrics.summary(opts.alpha, opts.alpha, opts.gamma);
    Ok(ReplayOutcome {
        report: ReplayReport::new(method_name, opts, summary, crossed),
        trace,
        persistent_state,
    })
}

#[allow(clippy::too_many_arguments)]
fn trace_row(
    data: &Transitions,
    i: usize,
    step: &Step,
    flagged: bool,
    lower: Vec<f64>,
    mean: &[f64],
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
        mean: mean.to_vec(),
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

/// Writes the per-step trace as CSV, atomically.
pub fn write_trace(trace: &[TraceRow], path: &Path) -> Result<()> {
    let dim = trace.first().map_or(0, |r| r.truth.len());
    teleop_data::write_atomic(path, |w| {
        let mut header = String::from("trajectory,t,err,alpha,lambda,U,flagged");
        for d in 0..dim {
            header.push_str(&format!(",lower{d},mean{d},upper{d},truth{d}"));
        }
        writeln!(w, "{header}")?;
        for r in trace {
            write!(
                w,
                "{},{},{},{:?},{:?},{:?},{}",
                r.trajectory,
                r.t,
                u8::from(r.err),
                r.alpha,
                r.lambda,
                r.uncertainty,
                u8::from(r.flagged)
            )?;
            for d in 0..dim {
                write!(
                    w,
                    ",{:?},{:?},{:?},{:?}",
                    r.lower[d], r.mean[d], r.upper[d], r.truth[d]
                )?;
            }
            writeln!(w)?;
        }
        Ok(())
    })
    .with_context(|| format!("writing {}", path.display()))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use teleop_sim::{Context, Env, GenerateSpec, Who, generate};

    fn gridworld_alice() -> Transitions {
        let spec = GenerateSpec::new(Env::GridWorld, Context::LatentPreferences, Who::Alice, 0);
        generate(&spec).unwrap().to_transitions().unwrap()
    }

    fn net(seed: u64) -> ReplayModel {
        ReplayModel::Quantile(
            QuantileController::init(teleop_model::ControllerConfig::GRIDWORLD, seed).unwrap(),
        )
    }

    #[test]
    fn pooling_counts_every_model_trajectory_pair_once() {
        let data = gridworld_alice();
        let opts = ReplayOptions {
            method: ReplayMethod::Acqr,
            paper_exact: true,
            beta: 1.5,
            ..ReplayOptions::default()
        };
        let (a, b) = (net(1), net(2));
        let ra = replay(&a, &data, &opts).unwrap().report;
        let rb = replay(&b, &data, &opts).unwrap().report;
        let pooled = replay_pooled(&[a, b], &data, &opts).unwrap();
        let p = &pooled.report;
        assert_eq!(p.n_steps, ra.n_steps + rb.n_steps);
        assert_eq!(p.n_trajectories, ra.n_trajectories + rb.n_trajectories);
        // Equal lengths: the pooled coverage is the mean of the two.
        assert!((p.coverage - (ra.coverage + rb.coverage) / 2.0).abs() < 1e-12);
        assert_eq!(p.n_flagged, ra.n_flagged + rb.n_flagged);
        assert!(pooled.trace[0].trajectory.starts_with("net0/"));
        assert!(pooled.trace.last().unwrap().trajectory.starts_with("net1/"));
    }

    #[test]
    fn pooling_needs_a_model_and_equal_dimensions() {
        let data = gridworld_alice();
        let opts = ReplayOptions::default();
        assert!(replay_pooled(&[], &data, &opts).is_err());
        let seven = ReplayModel::Quantile(
            QuantileController::init(teleop_model::ControllerConfig::PAPER_7DOF, 1).unwrap(),
        );
        let err = replay_pooled(&[net(1), seven], &data, &opts).unwrap_err();
        assert!(err.to_string().contains("dimensions"), "{err}");
    }
}
