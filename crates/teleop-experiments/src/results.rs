//! What a reproduction measured, as plain data: every run, the input
//! schemes, the published runs replayed, the derived thresholds, the
//! findings. The stages (`crate::reproduce`) fill it, the report
//! (`crate::report`) and the findings (`crate::findings`) read it; it imports
//! neither.

use anyhow::Result;
use conformal::{MethodKind, RunSummary};
use serde::Serialize;

use crate::compare::CompareRow;
use crate::error_test::ErrorTest;
use crate::figures::Figure;
use crate::keys::{Context, DataSource, Env, Goal, SchemeKey, Who, setting_label};
use crate::paper_data::{PublishedMethod, paper_algorithm};
use crate::paper_tables::{PaperCell, PaperErrorRow, paper_error_row};
use crate::replay::ReplayReport;
use crate::reproduce::joystick::JoystickMapSummary;
use crate::reproduce::loso::Loso;
use crate::reproduce::options::ReproduceOptions;

/// The quantile of the held-out `U_t` that becomes the derived beta.
pub const DERIVED_BETA_QUANTILE: f64 = 0.95;

/// Which threshold a result was computed at.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum BetaSource {
    /// The paper's beta for the setting (section V).
    Paper,
    /// Derived from the controller's held-out training-population data.
    Derived,
}

impl BetaSource {
    /// Both, in report order.
    pub const ALL: [BetaSource; 2] = [BetaSource::Paper, BetaSource::Derived];

    /// How the report names it.
    pub fn label(self) -> &'static str {
        match self {
            BetaSource::Paper => "the paper's beta",
            BetaSource::Derived => "derived beta",
        }
    }
}

impl std::fmt::Display for BetaSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.label())
    }
}

/// A setting's two thresholds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DerivedBeta {
    /// Environment.
    pub env: Env,
    /// Uncertainty context.
    pub context: Context,
    /// The paper's beta.
    pub paper: f64,
    /// The derived beta (the median over networks, for a pooled setting).
    pub derived: f64,
    /// Each pooled network's own derived beta (empty for one network).
    pub per_network: Vec<f64>,
    /// The quantile of `U_t` it is.
    pub quantile: f64,
    /// Held-out training-population trajectories it was computed on (per
    /// network, for a pooled setting).
    pub held_out_trajectories: u64,
    /// Steps whose `U_t` entered the quantile (over every pooled network).
    pub held_out_steps: u64,
    /// A 95 % percentile-bootstrap interval of `derived` over the held-out
    /// trajectories (resampled with replacement; `None` with one trajectory).
    pub interval: Option<(f64, f64)>,
    /// Bootstrap resamples behind `interval`.
    pub resamples: u64,
}

impl DerivedBeta {
    /// The derived threshold of network `k` of the setting's pool.
    pub fn for_network(&self, k: usize) -> f64 {
        self.per_network.get(k).copied().unwrap_or(self.derived)
    }
}

/// What the data says of a claim: three answers, never two.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// Every row that can be judged supports it (and at least one can).
    Holds,
    /// At least one row contradicts it.
    DoesNotHold,
    /// No row can be judged here (no flagged step, one distinct flagged
    /// step, nothing flagged at this beta, no runs): the detail says why.
    CannotBeJudged,
}

impl Verdict {
    /// `holds`, `DOES NOT HOLD` or `CANNOT BE JUDGED`, as the report prints it.
    pub fn label(self) -> &'static str {
        match self {
            Verdict::Holds => "holds",
            Verdict::DoesNotHold => "DOES NOT HOLD",
            Verdict::CannotBeJudged => "CANNOT BE JUDGED",
        }
    }
}

/// Whose reading of a takeaway a claim is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Scope {
    /// What the paper's sentence claims, on the setting it highlights (and
    /// the appendix claims extending it), at the paper's beta.
    Paper,
    /// A wider reading of ours: every setting, the derived beta, a stricter
    /// test, the ensemble combined correctly.
    Ours,
}

impl Scope {
    /// `the paper's scope` or `ours`.
    pub fn label(self) -> &'static str {
        match self {
            Scope::Paper => "the paper's scope",
            Scope::Ours => "ours",
        }
    }
}

/// A claim of the paper, checked on one data source.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Finding {
    /// `T1a`: the takeaway and, where it makes several claims, which.
    pub id: &'static str,
    /// The takeaway (1-5).
    pub takeaway: u8,
    /// The paper's claim, or a wider reading of ours.
    pub scope: Scope,
    /// Whose data.
    pub source: DataSource,
    /// The monitor's threshold, for a claim that depends on it.
    pub beta: Option<BetaSource>,
    /// What is claimed.
    pub claim: String,
    /// Whether it held, did not, or cannot be judged here.
    pub verdict: Verdict,
    /// The numbers behind it.
    pub detail: String,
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
        paper_algorithm(self.method, self.report.predictor.kind)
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
    /// Whether the scheme's person is fitted to the authors' annotator of
    /// that name (`fitted:h1`..`fitted:h4`, issue 31) rather than ours (the
    /// simulator's hand-set H1-H4) or the annotator's own labels. Kept beside
    /// `scheme` rather than folded into it, so that every H1-H4 claim reads
    /// the same rows it always did and the fitted ones only where asked.
    pub fitted: bool,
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
    /// The scheme's name as `cteleop generate --scheme` takes it: `h3`, or
    /// `fitted:h3` for a fitted person.
    pub fn scheme_name(&self) -> &'static str {
        self.scheme.name_fitted(self.fitted)
    }

    /// The fraction of steps flagged at `source`'s beta, if there is one.
    pub fn fraction_flagged_at(&self, source: BetaSource) -> Option<f64> {
        match source {
            BetaSource::Paper => Some(self.fraction_flagged),
            BetaSource::Derived => self.fraction_flagged_at_derived_beta,
        }
    }
}

/// Which fit a simulated person of [`FittedPeopleResults`] was drawn from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FitKind {
    /// A new person drawn from the other two real annotators' fits: the
    /// held-out annotator's labels played no part (out of sample).
    LeaveOneOut,
    /// The annotator's own fit (in sample: fitted to the labels it predicts).
    InSample,
}

impl FitKind {
    /// Both, in report order.
    pub const ALL: [FitKind; 2] = [FitKind::LeaveOneOut, FitKind::InSample];

    /// How the report names it.
    pub fn label(self) -> &'static str {
        match self {
            FitKind::LeaveOneOut => "leave one out",
            FitKind::InSample => "own fit (in sample)",
        }
    }
}

/// One number the fitted people predict of a real annotator's replay.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FittedPrediction {
    /// Mean and standard deviation over the simulated people.
    pub predicted: crate::fewer_labels::Spread,
    /// The real annotator's number (the authors' labels, same replay).
    pub real: f64,
    /// `predicted.mean - real`.
    pub difference: f64,
}

impl FittedPrediction {
    /// The prediction of `real` by the people's `values`.
    pub fn of(values: &[f64], real: f64) -> Self {
        let predicted = crate::fewer_labels::Spread::of(values);
        Self {
            predicted,
            real,
            difference: predicted.mean - real,
        }
    }

    /// Whether the prediction misses the real number by more than `target`
    /// (a NaN prediction, with no people to average, misses too).
    pub fn misses(&self, target: f64) -> bool {
        self.difference.is_nan() || self.difference.abs() > target
    }
}

/// The fitted people's prediction of one annotator on one goal.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FittedRow {
    /// Which fit the people were drawn from.
    pub fit: FitKind,
    /// The annotator predicted (H1 only in sample: it is a formula).
    pub annotator: SchemeKey,
    /// Goal.
    pub goal: Goal,
    /// The monitor's threshold (the paper's for the goal).
    pub beta: f64,
    /// The paper's QR coverage.
    pub qr_coverage: FittedPrediction,
    /// The paper's ACQR coverage.
    pub acqr_coverage: FittedPrediction,
    /// Fraction of steps ACQR's monitor flags at `beta`.
    pub fraction_flagged: FittedPrediction,
}

/// Simulated people fitted to the authors' annotators (issue 31, item 3):
/// the authors' H* trajectories relabelled by them and replayed with the
/// authors' controller, each annotator predicted leave one out and from its
/// own fit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FittedPeopleResults {
    /// Simulated people per row (each a seeded draw, the same people on
    /// both goals).
    pub people: u64,
    /// The largest difference from the real number counted as a hit.
    pub target: f64,
    /// Leave-one-out rows (H2-H4), then in-sample rows (H1-H4), each on
    /// both goals.
    pub rows: Vec<FittedRow>,
}

impl FittedPeopleResults {
    /// The row of `fit`, `annotator` and `goal`.
    pub fn row(&self, fit: FitKind, annotator: SchemeKey, goal: Goal) -> Option<&FittedRow> {
        self.rows
            .iter()
            .find(|r| (r.fit, r.annotator, r.goal) == (fit, annotator, goal))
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
    /// For an ensemble run: the coverage and mean interval size of the same
    /// five members combined as a per-joint Gaussian mixture (each joint's
    /// mixture mean and standard deviation, `k = 1`), beside the published
    /// quirk that averages the variance over every joint and member.
    pub mixture: Option<(f64, f64)>,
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
    /// Simulated people fitted to the authors' annotators, validated
    /// against them (authors' data).
    pub fitted_people: Option<FittedPeopleResults>,
    /// persistent-pid left one scheme out on the human labels (authors' data).
    pub leave_one_scheme_out: Option<Loso>,
    /// Our labelling cost per person (from `labels`; empty: not measured).
    pub labeling_cost: Vec<teleop_data::PersonCost>,
    /// Calibrating on a fraction of the labels: every policy and budget.
    pub fewer_labels: crate::fewer_labels::FewerLabels,
    /// The controller learning its user from the answers, four query arms at
    /// one label budget (issue 32).
    pub adaptation: crate::reproduce::AdaptationResults,
    /// Which of the authors' recordings are the same rows (empty without
    /// their data).
    pub data_notes: crate::data_notes::DataNotes,
    /// The paper's takeaways, in its words.
    pub takeaways: Vec<crate::findings::Takeaway>,
    /// The paper's findings, checked.
    pub findings: Vec<Finding>,
    /// The paper's claims about its figures, judged on the authors' replayed
    /// runs and human labels (empty without their data).
    pub figure_claims: Vec<crate::figure_claims::FigureClaim>,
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
