//! Stage: the controller learns its user (issue 32, items 3 and 4).
//!
//! Each latent-preference setting's out-of-distribution user (Bob) drives
//! the setting's first controller for one long session: every trajectory in
//! order, the calibrator reset at each as in the paper, the answers kept
//! across them. Four arms ask at the same label budget
//! ([`LABEL_BUDGET`] of the steps):
//!
//! - (a) no adaptation, queries by our calibrated uncertainty (`budget:25,100`);
//! - (b) the same queries, and the controller fine-tuned on the answers
//!   ([`teleop_session::Adaptation`]);
//! - (c) queries by the disagreement of the setting's 5-member ensemble
//!   (EnsembleDAgger's rule: ask where the members' means spread most, here
//!   above the `1 - budget` quantile of the last 100 steps' spreads, never
//!   beyond the budget), and adaptation;
//! - (d) random queries (`random:0.25`), and adaptation.
//!
//! The adapting arms run a round after every second answer on the latest 100
//! ([`reproduction_settings`]); (b) runs once more at the session's default
//! rounds (`at_session_defaults`), so the report shows what those give.
//!
//! The method is exact ACQR (the paper's eq. 9 with eq. 10), which takes
//! intermittent labels with their probabilities. Every step is scored (the
//! recording knows every intended action): the prediction error
//! `||mean - truth||_2` of the version deciding, whether `U_t > beta`
//! flagged it, whether the calibrated interval covered the truth. Each seed
//! draws a new Bob (a fresh simulated user, so seeds are independent units),
//! new label draws and new adaptation seeds.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context as _, Result};
use conformal::{MethodKind, OneSidedTTest, TTest, one_sample_ttest, one_sample_ttest_below};
use serde::Serialize;
use teleop_data::Transitions;
use teleop_model::{EnsembleScratch, GaussianEnsemble, QuantileController, TrainingData};
use teleop_session::{AdaptSettings, QueryPolicy, Session, SessionSettings};
use teleop_sim::{GenerateSpec, generate};

use super::options::ReproduceOptions;
use super::progress::Progress;
use super::setting::{SeedKey, Setting};
use crate::compare::{HUMAN_MODEL, human_annotation, human_beta};
use crate::error_test::format_p;
use crate::fewer_labels::Spread;
use crate::figures::{Figure, FigureGroup, LearningPanel, LearningSeries, learning_svg};
use crate::keys::{Context, Env, Goal, SchemeKey, Who};

/// Labels per step every arm may use: `budget:25,100`.
pub const LABEL_BUDGET: f64 = 0.25;
/// The budget policy's labels per [`BUDGET_STEPS`] steps.
const BUDGET_LABELS: u32 = 25;
const BUDGET_STEPS: u32 = 100;
/// The miscoverage the calibrator targets (coverage 0.9).
pub const ALPHA: f64 = 0.1;
/// Bins of the step index the figures and `over_time` show.
pub const BINS: usize = 10;
/// Seeds (independent Bobs) of a full run and of a quick one.
const FULL_SEEDS: u64 = 5;
const QUICK_SEEDS: u64 = 3;

/// The reproduction's rounds: one after every second answer ...
pub const ROUND_EVERY: u64 = 2;
/// ... on the most recent 100 answers.
pub const ROUND_WINDOW: usize = 100;

/// The rounds' settings of the reproduction's adapting arms: a round after
/// every second answer ([`ROUND_EVERY`]) on the latest [`ROUND_WINDOW`], the
/// rest the session's defaults, and each step after a round waits for it.
///
/// Why not the session's defaults (every 20 answers, the latest 2,000):
/// a simulated Bob's route passes two or three random via points the
/// controller cannot see, so what tells it where he heads next is mostly
/// his latest answers, and a version 20 answers old (80 steps at a quarter
/// of the steps labelled) lags him. Learning from his answers as they come,
/// on a window short enough to follow him, lowers the last third's error
/// further on every latent-preference Bob; the report measures (b) at the
/// session's defaults beside it (`at_session_defaults`), so the difference
/// is read, not assumed. Every second answer rather than every one: half
/// the rounds, and so half the stage's time, for a little less learning
/// (docs/reproduction.md has both readings).
pub fn reproduction_settings() -> AdaptSettings {
    AdaptSettings {
        every: ROUND_EVERY,
        window: ROUND_WINDOW,
        wait: true,
        ..AdaptSettings::default()
    }
}

/// Issue 32's targets for (b) on goal reaching and cup grasping.
pub const ERROR_RATIO_TARGET: f64 = 0.5;
/// The flagged rate (b) / (a) over the last third: at least halved.
pub const FLAGGED_RATIO_TARGET: f64 = 0.5;
/// Coverage over every step of (b) stays in this band.
pub const COVERAGE_BAND: (f64, f64) = (0.85, 0.95);
/// At most this share of the steps labelled.
pub const LABEL_SHARE_MAX: f64 = 0.30;
/// The non-inferiority margin of "(b) does at least as well as (c) and
/// (d)", as a share of the other arm's mean last-third error: (b)'s error
/// may be higher by less than 5 % of theirs. The issue's own reading (the
/// mean difference no higher than zero) stays the target; this is the test
/// a reviewer can accept beside it, since a sign of a mean over a few seeds
/// cannot show "at least as well" (nor its opposite) when the arms are this
/// close. Chosen after a full run had read (b) above (d) by 0.04 % on cup
/// grasping (docs/reproduction.md says so); a tenth of the 50 % the error
/// target asks of adaptation itself.
pub const NON_INFERIORITY_MARGIN: f64 = 0.05;
/// The one-sided level at which non-inferiority is shown: 0.025, the
/// convention of non-inferiority trials (a two-sided 95 % interval's upper
/// end below the margin), not the laxer 0.05.
pub const NON_INFERIORITY_LEVEL: f64 = 0.025;

/// How an arm decides when to ask, and whether it adapts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum QueryArm {
    /// (a) our calibrated uncertainty (`budget:25,100`), no adaptation.
    NoAdaptation,
    /// (b) our calibrated uncertainty (`budget:25,100`), adaptation.
    Uncertainty,
    /// (c) the ensemble's disagreement, adaptation.
    Disagreement,
    /// (d) random (`random:0.25`), adaptation.
    Random,
}

impl QueryArm {
    /// Every arm, in the order.
    pub const ALL: [QueryArm; 4] = [
        QueryArm::NoAdaptation,
        QueryArm::Uncertainty,
        QueryArm::Disagreement,
        QueryArm::Random,
    ];

    /// How the report names the arm.
    pub fn name(self) -> &'static str {
        match self {
            QueryArm::NoAdaptation => "(a) no adaptation",
            QueryArm::Uncertainty => "(b) calibrated uncertainty + adaptation",
            QueryArm::Disagreement => "(c) ensemble disagreement + adaptation",
            QueryArm::Random => "(d) random + adaptation",
        }
    }

    fn adapts(self) -> bool {
        self != QueryArm::NoAdaptation
    }

    fn query(self) -> QueryPolicy {
        match self {
            QueryArm::NoAdaptation | QueryArm::Uncertainty => QueryPolicy::Budget {
                labels: BUDGET_LABELS,
                per_steps: BUDGET_STEPS,
            },
            // The session asks every step; the ensemble's gate decides.
            QueryArm::Disagreement => QueryPolicy::Always,
            QueryArm::Random => QueryPolicy::Random { p: LABEL_BUDGET },
        }
    }
}

/// What a window of steps measured, mean and SD over seeds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Window {
    /// Mean `||mean - truth||_2` of the version deciding.
    pub prediction_error: Spread,
    /// Share of the steps flagged (`U_t > beta`).
    pub flagged_rate: Spread,
    /// Share of the steps whose calibrated interval covered the truth.
    pub coverage: Spread,
    /// Share of the steps labelled (in `over_time`: from the start to the
    /// bin's end).
    pub labels_used: Spread,
}

/// One bin of the step index.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TimeBin {
    /// Start of the bin as a fraction of the session's steps.
    pub from: f64,
    /// Its end.
    pub to: f64,
    /// What its steps measured.
    #[serde(flatten)]
    pub measured: Window,
}

/// One arm on one user.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ArmResult {
    /// The arm.
    pub arm: QueryArm,
    /// The name for it.
    pub name: &'static str,
    /// Every step.
    pub whole: Window,
    /// The last third of the steps.
    pub last_third: Window,
    /// Ten bins of the step index (`reproduce::adapt::BINS`).
    pub over_time: Vec<TimeBin>,
    /// Adapted versions that took over by the end, mean over seeds.
    pub versions: Spread,
    /// Rounds refused (their weights never served), over every seed.
    pub refused_rounds: usize,
    /// Per seed: the last third's mean prediction error (the unit of the
    /// paired comparisons).
    pub last_third_error_per_seed: Vec<f64>,
}

/// A paired comparison of (b) with another arm over seeds: the difference
/// of the last third's mean prediction error, (b) minus the other.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PairedComparison {
    /// The other arm.
    pub against: QueryArm,
    /// Mean of the per-seed differences (negative: (b) lower).
    pub mean_difference: f64,
    /// One-sample t-test of the differences (df = seeds - 1), when there
    /// are at least two seeds.
    pub ttest: Option<TTest>,
    /// The paired non-inferiority test at [`NON_INFERIORITY_MARGIN`], when
    /// there are at least two seeds that vary.
    pub non_inferiority: Option<NonInferiority>,
}

/// Whether (b)'s error is shown to be no higher than another arm's by the
/// margin or more: with `m` = [`NON_INFERIORITY_MARGIN`], `H0: E[b] >= (1 +
/// m) E[other]` against `<`, the one-sided one-sample t-test of the per-seed
/// `b_i - (1 + m) other_i` below 0 (df = seeds - 1). The margin is a share
/// of the other arm's error, itself measured on these seeds, so it is tested
/// seed by seed rather than subtracted as a known number (which would leave
/// its own spread out).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct NonInferiority {
    /// The margin in the error's units, for the reader: [`NON_INFERIORITY_MARGIN`]
    /// times the other arm's mean last-third error.
    pub margin: f64,
    /// The test of `b_i - (1 + m) other_i` below 0.
    pub test: OneSidedTTest,
    /// Whether its p-value is below [`NON_INFERIORITY_LEVEL`].
    pub shown: bool,
}

impl NonInferiority {
    /// The test of (b)'s per-seed errors `ours` against the other arm's
    /// `theirs`, paired by seed; `None` with fewer than two seeds, unequal
    /// counts, no variation, or a value not finite.
    pub fn of(ours: &[f64], theirs: &[f64]) -> Option<Self> {
        if ours.len() != theirs.len() {
            return None;
        }
        let shifted: Vec<f64> = ours
            .iter()
            .zip(theirs)
            .map(|(b, o)| b - (1.0 + NON_INFERIORITY_MARGIN) * o)
            .collect();
        let test = one_sample_ttest_below(&shifted, 0.0).ok()?;
        let mean_theirs = theirs.iter().sum::<f64>() / theirs.len() as f64;
        Some(Self {
            margin: NON_INFERIORITY_MARGIN * mean_theirs,
            test,
            shown: test.pvalue < NON_INFERIORITY_LEVEL,
        })
    }
}

/// Issue 32's target verdicts for one user, from the arms' means over seeds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AdaptationTargets {
    /// Last third's mean prediction error, (b) / (a); target <= 0.5.
    pub error_ratio: f64,
    /// Last third's flagged rate, (b) / (a); target <= 0.5.
    pub flagged_ratio: f64,
    /// (b)'s coverage over every step; target in [0.85, 0.95].
    pub coverage: f64,
    /// (b)'s share of the steps labelled; target <= 0.30.
    pub labels_used: f64,
    /// (b) against (c) and (d).
    pub paired: Vec<PairedComparison>,
    /// What fell short and by how much (empty: every target met).
    pub shortfalls: Vec<String>,
}

/// One user's four arms.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AdaptedUser {
    /// `goal/latent_prefs`.
    pub setting: String,
    /// The user.
    pub user: String,
    /// The monitor's threshold beta of each recording of a session, in
    /// order (the paper's for the setting; per goal for the annotators).
    pub betas: Vec<f64>,
    /// Steps of a session, mean over seeds.
    pub steps: Spread,
    /// The arms, in [`QueryArm::ALL`]'s order.
    pub arms: Vec<ArmResult>,
    /// The targets (goal reaching and cup grasping).
    pub targets: Option<AdaptationTargets>,
    /// Arm (b) once more with the session's default rounds
    /// (`AdaptSettings::default()`: every 20 answers, the latest 2,000),
    /// the same seeds and Bobs: what a session that leaves them alone reads.
    pub at_session_defaults: ArmResult,
}

/// The stage's results (`adaptation` in results.json).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AdaptationResults {
    /// The calibration method.
    pub method: &'static str,
    /// Its target miscoverage.
    pub alpha: f64,
    /// Labels per step every arm may use.
    pub label_budget: f64,
    /// The adaptation rounds' settings (each seed its own `seed`).
    pub settings: AdaptSettings,
    /// Seeds: independent simulated users.
    pub seeds: u64,
    /// Per user.
    pub users: Vec<AdaptedUser>,
}

impl AdaptationResults {
    /// Empty, for a run's other users to be added to.
    pub fn new(quick: bool) -> Self {
        Self {
            method: MethodKind::Acqr.name(),
            alpha: ALPHA,
            label_budget: LABEL_BUDGET,
            settings: reproduction_settings(),
            seeds: if quick { QUICK_SEEDS } else { FULL_SEEDS },
            users: Vec::new(),
        }
    }
}

/// Labels the disagreement gate may fall behind its budget before it asks
/// whatever the spread.
const GATE_CATCH_UP: f64 = 5.0;

/// EnsembleDAgger's gate at a fixed budget: asks when the members' spread
/// reaches the `1 - budget` quantile of the spreads of the last
/// [`BUDGET_STEPS`] steps (a window, as the budget policy's, so a spread that
/// drifts over a session still ranks against its neighbours), catching up
/// when it falls behind, and never beyond `budget` labels per step.
struct DisagreementGate {
    recent: std::collections::VecDeque<f64>,
    sorted: Vec<f64>,
    steps: u64,
    asked: u64,
}

impl DisagreementGate {
    fn new() -> Self {
        Self {
            recent: std::collections::VecDeque::new(),
            sorted: Vec::new(),
            steps: 0,
            asked: 0,
        }
    }

    fn ask(&mut self, spread: f64) -> bool {
        let threshold = if self.recent.is_empty() {
            f64::NEG_INFINITY
        } else {
            self.sorted.clear();
            self.sorted.extend(self.recent.iter().copied());
            let n = self.sorted.len();
            let k = (((1.0 - LABEL_BUDGET) * n as f64).floor() as usize).min(n - 1);
            *self.sorted.select_nth_unstable_by(k, f64::total_cmp).1
        };
        if self.recent.len() == BUDGET_STEPS as usize {
            self.recent.pop_front();
        }
        self.recent.push_back(spread);
        self.steps += 1;
        // A spread that drifts down for longer than the window (one smooth
        // trajectory) never ranks high: the gate then asks anyway once it is
        // more than GATE_CATCH_UP labels behind the budget, so every arm
        // spends the same labels.
        let allowed = LABEL_BUDGET * self.steps as f64;
        let behind = (self.asked as f64) < allowed - GATE_CATCH_UP;
        let ask = (spread >= threshold || behind) && (self.asked as f64) < allowed;
        self.asked += u64::from(ask);
        ask
    }
}

/// The members' disagreement at one input: the mean over action dimensions
/// of the standard deviation of the members' means.
fn disagreement(
    ensemble: &GaussianEnsemble,
    state: &[f64],
    input: &[f64],
    scratch: &mut EnsembleScratch,
) -> Result<f64> {
    ensemble.member_outputs_into(state, input, scratch)?;
    let means = ensemble.scratch_means(scratch);
    let m = ensemble.members().len();
    let a = means.len() / m.max(1);
    let mut total = 0.0;
    for j in 0..a {
        let col = (0..m).map(|k| f64::from(means[k * a + j]));
        let mean = col.clone().sum::<f64>() / m as f64;
        let var = col.map(|v| (v - mean) * (v - mean)).sum::<f64>() / m as f64;
        total += var.sqrt();
    }
    Ok(total / a.max(1) as f64)
}

/// One session's per-step record.
struct Trace {
    error: Vec<f64>,
    flagged: Vec<bool>,
    covered: Vec<bool>,
    labelled: Vec<bool>,
    versions: u32,
    refused: usize,
}

impl Trace {
    fn window(&self, from: usize, to: usize, labels_from_start: bool) -> [f64; 4] {
        let n = (to - from).max(1) as f64;
        let share = |v: &[bool]| v.iter().filter(|b| **b).count() as f64;
        let label_from = if labels_from_start { 0 } else { from };
        [
            self.error[from..to].iter().sum::<f64>() / n,
            share(&self.flagged[from..to]) / n,
            share(&self.covered[from..to]) / n,
            share(&self.labelled[label_from..to]) / (to - label_from).max(1) as f64,
        ]
    }

    fn last_third(&self) -> [f64; 4] {
        let n = self.error.len();
        self.window(2 * n / 3, n, false)
    }
}

/// The models and data one user's sessions run on.
pub(crate) struct UserSetup<'a> {
    pub controller: &'a QuantileController,
    pub ensemble: &'a GaussianEnsemble,
    /// The training population, for each round's replay share.
    pub population: Arc<TrainingData>,
    pub beta: f64,
    /// The rounds' settings (each session its own seed).
    pub adapt: AdaptSettings,
}

/// One session of `arm` over `parts` in order, each recording with its own
/// monitor threshold (one part for a simulated Bob; the authors' two goals for
/// a human annotator); an adapting arm's rounds follow `rounds`.
fn session(
    arm: QueryArm,
    setup: &UserSetup,
    rounds: &AdaptSettings,
    parts: &[(f64, &Transitions)],
    seed: u64,
) -> Result<Trace> {
    let adapt = arm.adapts().then(|| AdaptSettings {
        seed,
        ..rounds.clone()
    });
    let settings = SessionSettings::new()
        .method(MethodKind::Acqr.spec().alpha(ALPHA))
        .beta(setup.beta)
        .query(arm.query())
        .label_seed(seed)
        .adapt(adapt)
        .check()?;
    let mut session = Session::new(setup.controller.clone(), settings)?;
    if arm.adapts() {
        session.set_replay_population(Arc::clone(&setup.population))?;
    }
    let dims = session.dims();
    let (s, l, a) = (dims.state, dims.input, dims.action);
    let mut gate = DisagreementGate::new();
    let mut scratch = EnsembleScratch::default();
    let n = parts.iter().map(|(_, d)| d.len()).sum();
    let mut trace = Trace {
        error: Vec::with_capacity(n),
        flagged: Vec::with_capacity(n),
        covered: Vec::with_capacity(n),
        labelled: Vec::with_capacity(n),
        versions: 0,
        refused: 0,
    };
    for &(beta, data) in parts {
        session.set_beta(beta)?;
        for range in data.trajectories() {
            session.start_trajectory();
            for i in range {
                let row = || format!("{}: row {}", data.source().display(), i + 1);
                let (state, input, truth) = (
                    &data.state(i)[..s],
                    &data.input(i)[..l],
                    &data.action(i)[..a],
                );
                let d = session.decide(state, input).with_context(row)?;
                let error = d
                    .action
                    .iter()
                    .zip(truth)
                    .map(|(m, y)| (m - y) * (m - y))
                    .sum::<f64>()
                    .sqrt();
                let (flagged, covered, asked) = (d.flagged, d.covers(truth), d.ask);
                let ask = match arm {
                    QueryArm::Disagreement => {
                        gate.ask(disagreement(setup.ensemble, state, input, &mut scratch)?)
                    }
                    _ => asked,
                };
                if ask {
                    session.feedback(truth).with_context(row)?;
                } else {
                    session.skip().with_context(row)?;
                }
                trace.error.push(error);
                trace.flagged.push(flagged);
                trace.covered.push(covered);
                trace.labelled.push(ask);
            }
        }
    }
    trace.versions = session
        .adaptation()
        .map_or(0, |x| x.versions().len() as u32);
    trace.refused = session.adaptation().map_or(0, |x| x.refused().len());
    Ok(trace)
}

fn window_of(rows: &[[f64; 4]]) -> Window {
    let col = |k: usize| Spread::of(&rows.iter().map(|r| r[k]).collect::<Vec<_>>());
    Window {
        prediction_error: col(0),
        flagged_rate: col(1),
        coverage: col(2),
        labels_used: col(3),
    }
}

fn arm_result(arm: QueryArm, traces: &[Trace]) -> ArmResult {
    let whole: Vec<[f64; 4]> = traces
        .iter()
        .map(|t| t.window(0, t.error.len(), true))
        .collect();
    let last: Vec<[f64; 4]> = traces.iter().map(Trace::last_third).collect();
    let over_time = (0..BINS)
        .map(|b| {
            let rows: Vec<[f64; 4]> = traces
                .iter()
                .map(|t| {
                    let n = t.error.len();
                    t.window(
                        b * n / BINS,
                        ((b + 1) * n / BINS).max(b * n / BINS + 1).min(n),
                        true,
                    )
                })
                .collect();
            TimeBin {
                from: b as f64 / BINS as f64,
                to: (b + 1) as f64 / BINS as f64,
                measured: window_of(&rows),
            }
        })
        .collect();
    ArmResult {
        arm,
        name: arm.name(),
        whole: window_of(&whole),
        last_third: window_of(&last),
        over_time,
        versions: Spread::of(
            &traces
                .iter()
                .map(|t| f64::from(t.versions))
                .collect::<Vec<_>>(),
        ),
        refused_rounds: traces.iter().map(|t| t.refused).sum(),
        last_third_error_per_seed: last.iter().map(|r| r[0]).collect(),
    }
}

fn targets(arms: &[ArmResult]) -> Option<AdaptationTargets> {
    let of = |arm: QueryArm| arms.iter().find(|r| r.arm == arm);
    let (a, b) = (of(QueryArm::NoAdaptation)?, of(QueryArm::Uncertainty)?);
    let error_ratio = b.last_third.prediction_error.mean / a.last_third.prediction_error.mean;
    let flagged_ratio = b.last_third.flagged_rate.mean / a.last_third.flagged_rate.mean;
    let coverage = b.whole.coverage.mean;
    let labels_used = b.whole.labels_used.mean;
    let mut shortfalls = Vec::new();
    // A NaN (no steps, no error) falls short as well.
    let above = |v: f64, limit: f64| v.is_nan() || v > limit;
    if above(error_ratio, ERROR_RATIO_TARGET) {
        shortfalls.push(format!(
            "prediction error over the last third is {:.0} % of (a)'s, target <= {:.0} % (short by {:.0} points)",
            100.0 * error_ratio,
            100.0 * ERROR_RATIO_TARGET,
            100.0 * (error_ratio - ERROR_RATIO_TARGET)
        ));
    }
    if above(flagged_ratio, FLAGGED_RATIO_TARGET) {
        shortfalls.push(format!(
            "flagged rate over the last third is {:.0} % of (a)'s ({:.3} against {:.3}), target <= {:.0} %",
            100.0 * flagged_ratio,
            b.last_third.flagged_rate.mean,
            a.last_third.flagged_rate.mean,
            100.0 * FLAGGED_RATIO_TARGET
        ));
    }
    if !(COVERAGE_BAND.0..=COVERAGE_BAND.1).contains(&coverage) {
        shortfalls.push(format!(
            "coverage {coverage:.3} outside [{}, {}]",
            COVERAGE_BAND.0, COVERAGE_BAND.1
        ));
    }
    if above(labels_used, LABEL_SHARE_MAX) {
        shortfalls.push(format!(
            "{:.1} % of the steps labelled, target <= {:.0} %",
            100.0 * labels_used,
            100.0 * LABEL_SHARE_MAX
        ));
    }
    let mut paired = Vec::new();
    for other in [QueryArm::Disagreement, QueryArm::Random] {
        let Some(o) = of(other) else { continue };
        let diffs: Vec<f64> = b
            .last_third_error_per_seed
            .iter()
            .zip(&o.last_third_error_per_seed)
            .map(|(x, y)| x - y)
            .collect();
        let mean_difference = diffs.iter().sum::<f64>() / diffs.len().max(1) as f64;
        let theirs = o.last_third.prediction_error.mean;
        let non_inferiority =
            NonInferiority::of(&b.last_third_error_per_seed, &o.last_third_error_per_seed);
        if above(mean_difference, 0.0) {
            let reviewer = match non_inferiority {
                Some(n) => format!(
                    "; non-inferiority within {:.0} % of theirs {} (one-sided t({:.0}) = {:.2} of (b) - {} x theirs per seed, p {})",
                    100.0 * NON_INFERIORITY_MARGIN,
                    if n.shown { "shown" } else { "not shown" },
                    n.test.df,
                    n.test.statistic,
                    1.0 + NON_INFERIORITY_MARGIN,
                    format_p(n.test.pvalue)
                ),
                None => String::new(),
            };
            shortfalls.push(format!(
                "(b)'s last-third prediction error is above {}'s by {mean_difference:.2e} on average ({:.2} % of theirs){reviewer}",
                other.name(),
                100.0 * mean_difference / theirs
            ));
        }
        paired.push(PairedComparison {
            against: other,
            mean_difference,
            ttest: one_sample_ttest(&diffs).ok(),
            non_inferiority,
        });
    }
    Some(AdaptationTargets {
        error_ratio,
        flagged_ratio,
        coverage,
        labels_used,
        paired,
        shortfalls,
    })
}

/// Runs the four arms on `setting`'s Bob over the run's seeds (each a
/// session of the quick run's size).
pub(crate) fn measure(
    setting: &Setting,
    setup: &UserSetup,
    seeds: u64,
    opts: &ReproduceOptions,
    progress: &mut dyn Progress,
) -> Result<AdaptedUser> {
    let user = Who::Bob;
    let mut runs = Vec::new();
    for k in 0..seeds {
        let seed = SeedKey::AdaptUser(*setting, k).seed(opts.seed);
        let mut spec = GenerateSpec::new(setting.env, setting.context, user, seed);
        // A session is the quick run's draw of Bob in both runs (goal reaching:
        // a quarter of the paper's trajectories, still thousands of steps): a
        // full-size goal session holds four times the rounds, and five seeds of
        // them would add a quarter of an hour to the main job for no other
        // reading. The full run differs in its seeds.
        spec.counts = Some(setting.counts(spec.counts(), true));
        runs.push((seed, vec![(setup.beta, generate(&spec)?.to_transitions()?)]));
    }
    let targets = matches!(
        (setting.env, setting.context),
        (Env::Goal | Env::Cup, Context::LatentPreferences)
    );
    measure_on(
        &setting.label(),
        &user.to_string(),
        setup,
        &runs,
        targets,
        progress,
    )
}

/// The four arms on one user: per seed, its seed and the recordings of its
/// session with their thresholds.
fn measure_on(
    setting: &str,
    user: &str,
    setup: &UserSetup,
    runs: &[(u64, Vec<(f64, Transitions)>)],
    with_targets: bool,
    progress: &mut dyn Progress,
) -> Result<AdaptedUser> {
    progress.start(
        &format!("the controller learns {setting} {user}"),
        (runs.len() * (QueryArm::ALL.len() + 1)) as u64,
    );
    let mut traces: Vec<Vec<Trace>> = QueryArm::ALL.iter().map(|_| Vec::new()).collect();
    let mut at_defaults = Vec::new();
    let defaults = AdaptSettings {
        wait: true,
        ..AdaptSettings::default()
    };
    let mut steps = Vec::new();
    for (seed, parts) in runs {
        let parts: Vec<(f64, &Transitions)> = parts.iter().map(|(b, d)| (*b, d)).collect();
        steps.push(parts.iter().map(|(_, d)| d.len() as f64).sum());
        for (arm, out) in QueryArm::ALL.iter().zip(&mut traces) {
            out.push(session(*arm, setup, &setup.adapt, &parts, *seed)?);
            progress.advance(1, arm.name());
        }
        let b = QueryArm::Uncertainty;
        at_defaults.push(session(b, setup, &defaults, &parts, *seed)?);
        progress.advance(1, AT_SESSION_DEFAULTS);
    }
    progress.finish();
    let arms: Vec<ArmResult> = QueryArm::ALL
        .iter()
        .zip(&traces)
        .map(|(arm, t)| arm_result(*arm, t))
        .collect();
    let targets = if with_targets { targets(&arms) } else { None };
    let at_session_defaults = ArmResult {
        name: AT_SESSION_DEFAULTS,
        ..arm_result(QueryArm::Uncertainty, &at_defaults)
    };
    Ok(AdaptedUser {
        setting: setting.to_string(),
        user: user.to_string(),
        betas: runs
            .first()
            .map(|(_, parts)| parts.iter().map(|(b, _)| *b).collect())
            .unwrap_or_default(),
        steps: Spread::of(&steps),
        arms,
        targets,
        at_session_defaults,
    })
}

/// How the report names arm (b) at the session's default rounds.
pub const AT_SESSION_DEFAULTS: &str =
    "(b) at the session's default rounds (every 20 answers, the latest 2,000)";

/// The authors' human annotators H2-H4 as users of the authors' goal-reaching
/// controller: each session is the annotator's blue then red trajectory, at
/// the paper's threshold of each goal; the ensemble is the authors' 5-member
/// one, and the replay population the H* labels of the same states (the
/// in-distribution scheme the controller was trained on: the authors'
/// training rows are not published). The recordings are the same in every
/// seed; seeds draw the labels and the rounds' batches, so their spread is
/// that of the method, not of people.
pub(crate) fn authors(
    root: &Path,
    seeds: u64,
    seed: u64,
    progress: &mut dyn Progress,
) -> Result<Vec<AdaptedUser>> {
    let model_path = root.join(HUMAN_MODEL);
    let controller = QuantileController::load(&model_path)
        .with_context(|| format!("loading {}", model_path.display()))?;
    let ensemble_dir = root.join("models/7dof_goal_latent_prefs_ensemble");
    let members: Vec<PathBuf> = (0..teleop_model::DEFAULT_MEMBERS)
        .map(|k| ensemble_dir.join(format!("remapping_{k}_epoch_final.safetensors")))
        .collect();
    let ensemble = GaussianEnsemble::load_members(&members)
        .with_context(|| format!("loading the ensemble in {}", ensemble_dir.display()))?;
    let read = |scheme: SchemeKey, goal: Goal| -> Result<Transitions> {
        let path = human_annotation(root, scheme, goal);
        Transitions::read_csv(&path).with_context(|| format!("reading {}", path.display()))
    };
    let hstar: Vec<Transitions> = Goal::ALL
        .iter()
        .map(|&g| read(SchemeKey::HStar, g))
        .collect::<Result<_>>()?;
    let population = Arc::new(super::train::training_data(&hstar, controller.config())?);
    let setup = UserSetup {
        controller: &controller,
        ensemble: &ensemble,
        population,
        beta: human_beta(Goal::Blue),
        adapt: reproduction_settings(),
    };
    let mut users = Vec::new();
    for scheme in [SchemeKey::H2, SchemeKey::H3, SchemeKey::H4] {
        let parts: Vec<(f64, Transitions)> = Goal::ALL
            .iter()
            .map(|&g| Ok((human_beta(g), read(scheme, g)?)))
            .collect::<Result<_>>()?;
        let runs: Vec<(u64, Vec<(f64, Transitions)>)> = (0..seeds)
            .map(|k| (SeedKey::AdaptAnnotator(scheme, k).seed(seed), parts.clone()))
            .collect();
        users.push(measure_on(
            "authors' goal reaching",
            &scheme.to_string(),
            &setup,
            &runs,
            false,
            progress,
        )?);
    }
    Ok(users)
}

/// The unit of an action (and so of the prediction error) in `env`.
fn action_unit(env: &str) -> &'static str {
    if env.starts_with("gridworld") {
        "cells per step"
    } else {
        "rad per step, the 7 joints' steps"
    }
}

/// One figure per user: prediction error, flagged rate, coverage and labels
/// used over the session, per arm.
pub(crate) fn figures(r: &AdaptationResults) -> Result<Vec<Figure>> {
    let mut out = Vec::new();
    for u in &r.users {
        let unit = action_unit(&u.setting);
        let panels = vec![
            LearningPanel {
                y_desc: format!("prediction error ({unit})"),
                target: None,
                share: false,
            },
            LearningPanel {
                y_desc: "share of steps flagged (U_t > beta)".into(),
                target: None,
                share: true,
            },
            LearningPanel {
                y_desc: "coverage (share of steps covered)".into(),
                target: Some(1.0 - r.alpha),
                share: true,
            },
            LearningPanel {
                y_desc: "share of steps labelled so far".into(),
                target: Some(r.label_budget),
                share: true,
            },
        ];
        let series: Vec<LearningSeries> = u
            .arms
            .iter()
            .map(|a| LearningSeries {
                name: a.name.to_string(),
                x: a.over_time.iter().map(|b| 0.5 * (b.from + b.to)).collect(),
                y: [
                    |w: &Window| w.prediction_error,
                    |w: &Window| w.flagged_rate,
                    |w: &Window| w.coverage,
                    |w: &Window| w.labels_used,
                ]
                .iter()
                .map(|f| {
                    a.over_time
                        .iter()
                        .map(|b| {
                            let s = f(&b.measured);
                            (s.mean, s.sd)
                        })
                        .collect()
                })
                .collect(),
            })
            .collect();
        out.push(Figure {
            group: FigureGroup::Adaptation,
            name: format!("adaptation_{}_{}", u.setting, u.user)
                .chars()
                .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
                .collect(),
            caption: format!(
                "The controller learns {} {} ({} steps per session on average, mean and one SD over {} simulated users, {} bins \
                 of the steps). What to look at: after the first answers, the adapting arms' prediction error (top left, {unit}) \
                 falls below (a)'s grey line, and with it the share of steps flagged (top right); coverage (bottom left) stays \
                 near the dashed 1 - alpha = {:.2}; every arm spends about the same labels (bottom right, dashed: the budget {:.2}).",
                u.setting,
                u.user,
                u.steps.mean.round(),
                r.seeds,
                BINS,
                1.0 - r.alpha,
                r.label_budget
            ),
            svg: learning_svg(
                &format!("The controller learns its user: {} {}", u.setting, u.user),
                &panels,
                &series,
            )?,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_row_names_the_session_defaults() {
        let d = AdaptSettings::default();
        assert!(AT_SESSION_DEFAULTS.contains(&format!("every {} answers", d.every)));
        assert!(AT_SESSION_DEFAULTS.contains(&format!(
            "latest {},{:03}",
            d.window / 1000,
            d.window % 1000
        )));
        let r = reproduction_settings();
        assert_eq!(
            (r.every, r.window, r.wait),
            (ROUND_EVERY, ROUND_WINDOW, true)
        );
        assert_eq!(
            r.lr, d.lr,
            "the reproduction changes only when and on what a round trains"
        );
    }

    #[test]
    fn the_gate_spends_its_budget_on_a_spread_that_only_falls() {
        let mut gate = DisagreementGate::new();
        let asked = (0..400)
            .filter(|t| gate.ask(1.0 / f64::from(t + 1)))
            .count();
        assert!((95..=100).contains(&asked), "{asked} of 400");
    }

    #[test]
    fn the_gate_keeps_to_its_budget_and_asks_where_the_spread_is_large() {
        let mut gate = DisagreementGate::new();
        let mut asked_large = 0;
        let mut asked = 0;
        for t in 0..4000u64 {
            // Every fourth step spreads ten times more.
            let large = t % 4 == 0;
            let a = gate.ask(if large { 1.0 + (t % 7) as f64 } else { 0.1 });
            asked += u64::from(a);
            asked_large += u64::from(a && large);
        }
        assert!(asked as f64 <= LABEL_BUDGET * 4000.0 + 1.0, "{asked}");
        assert!(asked >= 900, "{asked}");
        assert!(
            asked_large as f64 >= 0.95 * asked as f64,
            "{asked_large} of {asked}"
        );
    }

    fn trace(errors: &[f64]) -> Trace {
        Trace {
            error: errors.to_vec(),
            flagged: errors.iter().map(|e| *e > 1.0).collect(),
            covered: vec![true; errors.len()],
            labelled: vec![false; errors.len()],
            versions: 0,
            refused: 0,
        }
    }

    #[test]
    fn the_targets_say_by_how_much_they_fall_short() {
        let a = arm_result(
            QueryArm::NoAdaptation,
            &[trace(&[2.0; 30]), trace(&[2.0; 30])],
        );
        let b = arm_result(
            QueryArm::Uncertainty,
            &[trace(&[1.5; 30]), trace(&[1.5; 30])],
        );
        let t = targets(&[a, b]).expect("both arms");
        assert!((t.error_ratio - 0.75).abs() < 1e-12);
        assert_eq!(t.flagged_ratio, 1.0);
        assert!(
            t.shortfalls.iter().any(|s| s.contains("75 %")),
            "{:?}",
            t.shortfalls
        );
        assert!(t.shortfalls.iter().any(|s| s.contains("coverage 1.000")));
    }

    #[test]
    fn a_mean_above_the_other_arm_is_short_and_the_margin_test_says_whether_it_is_a_tie() {
        let arm = |arm, errors: &[f64]| {
            let traces: Vec<Trace> = errors.iter().map(|e| trace(&[*e; 30])).collect();
            arm_result(arm, &traces)
        };
        let a = arm(QueryArm::NoAdaptation, &[2.0; 5]);
        let d = arm(QueryArm::Random, &[1.0; 5]);
        // Above (d) by 0.1 % on average, the seeds spread by about 1.6 %.
        let close = arm(QueryArm::Uncertainty, &[1.001, 1.021, 0.981, 1.011, 0.991]);
        let t = targets(&[a.clone(), close, d.clone()]).expect("arms");
        let p = &t.paired[0];
        assert_eq!(p.against, QueryArm::Random);
        assert!((p.mean_difference - 0.001).abs() < 1e-9);
        let n = p.non_inferiority.expect("five seeds that vary");
        assert!((n.margin - NON_INFERIORITY_MARGIN).abs() < 1e-12);
        assert_eq!(n.test.df, 4.0);
        assert!(n.shown && n.test.pvalue < 0.01, "{n:?}");
        let short = t.shortfalls.join("; ");
        assert!(
            short.contains("above (d)") && short.contains("within 5 % of theirs shown"),
            "{short}"
        );
        // Above by 20 %: short, and no margin of 5 % covers it.
        let worse = arm(QueryArm::Uncertainty, &[1.201, 1.221, 1.181, 1.211, 1.191]);
        let t = targets(&[a, worse, d]).expect("arms");
        let n = t.paired[0].non_inferiority.expect("five seeds that vary");
        assert!(!n.shown && n.test.pvalue > 0.99, "{n:?}");
        assert!(
            t.shortfalls.join("; ").contains("not shown"),
            "{:?}",
            t.shortfalls
        );
        // The margin is a share of the other arm's error on the same seeds:
        // tested seed by seed, its spread counted.
        let (ours, theirs) = ([0.93, 1.12, 1.01, 0.97, 1.06], [0.9, 1.1, 1.0, 0.95, 1.05]);
        let n = NonInferiority::of(&ours, &theirs).expect("five seeds that vary");
        let shifted: Vec<f64> = ours.iter().zip(theirs).map(|(b, o)| b - 1.05 * o).collect();
        let by_hand = one_sample_ttest(&shifted).unwrap();
        assert!((n.test.statistic - by_hand.statistic).abs() < 1e-12);
        assert!(
            (n.test.pvalue - by_hand.pvalue / 2.0).abs() < 1e-12,
            "t < 0: half the two-sided p"
        );
        assert!((n.margin - 0.05 * 1.0).abs() < 1e-12);
        assert!(NonInferiority::of(&ours, &theirs[..4]).is_none());
    }

    #[test]
    fn the_last_third_and_the_bins_see_the_steps_they_say() {
        let errors: Vec<f64> = (0..30).map(f64::from).collect();
        let r = arm_result(QueryArm::Uncertainty, &[trace(&errors)]);
        // Steps 20..30: mean 24.5.
        assert_eq!(r.last_third.prediction_error.mean, 24.5);
        assert_eq!(r.over_time.len(), BINS);
        assert_eq!(r.over_time[0].measured.prediction_error.mean, 1.0);
        assert_eq!(r.over_time[9].measured.prediction_error.mean, 28.0);
    }
}
