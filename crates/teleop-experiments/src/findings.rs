//! The paper's five takeaways (section "Results"), each checked first in
//! the paper's own scope and then, labelled as ours, on wider readings.
//!
//! - **The paper's scope** is what its sentence claims, on the setting it
//!   highlights the takeaway on (and the appendix claims that extend it), at
//!   the paper's beta. A setting the claim does not cover is named and left
//!   out, with the reason (GridWorld's Bob for Takeaway 2).
//! - **Ours** are the wider readings: every setting, the derived beta, a
//!   stricter test, the ensemble combined correctly, and Takeaway 3 on the
//!   people fitted to the authors' annotators (`T3a-fitted`, `T3c-fitted`:
//!   [`Evidence::fitted`]).
//!
//! A row of a claim either supports it, contradicts it, or cannot be judged
//! (no flagged step, one distinct flagged step, nothing flagged at this
//! beta, or a difference within the stated tolerance). A claim holds when
//! no row contradicts it and at least one supports it; it cannot be judged
//! when no row can be.

use serde::Serialize;

use crate::error_test::{ErrorTest, Moments, ReplicateTest, format_p};
use crate::keys::{Context, DataSource, Env, Goal, SchemeKey, Who, setting_label};
use crate::paper_data::PublishedMethod;
use crate::paper_tables::paper_coverage_cell;
use crate::results::{BetaSource, ConformanceRow, RunResult, SchemeResult};
use crate::results::{Finding, Scope, Verdict};
use crate::results::{FitKind, FittedPeopleResults};

/// One of the paper's takeaways, in its own words.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Takeaway {
    /// 1-5.
    pub number: u8,
    /// The paper's sentence (LaTeX macros written out).
    pub quote: &'static str,
    /// Where the paper highlights it.
    pub highlighted_on: &'static str,
}

/// The paper's five takeaways (section "Results"), quoted.
pub const TAKEAWAYS: [Takeaway; 5] = [
    Takeaway {
        number: 1,
        quote: "Even when users operate with an in-distribution input scheme on in-distribution high-DoF trajectories, an uncalibrated mapping f_theta (QR) miscovers the human's desired high-DoF action more than ACQR.",
        highlighted_on: "7DOF cup-grasping with diverse latent preferences, the in-distribution user Alice (\"further results can be found in the supplementary\")",
    },
    Takeaway {
        number: 2,
        quote: "When users provide in-distribution low-dimensional inputs on out-of-distribution calibration trajectories, ACQR can expand uncertainty when necessary but also contract it for inputs that align with its training distribution.",
        highlighted_on: "7DOF goal-reaching with diverse latent preferences: Alice (near-expert, direct paths) against Bob (extremely indirect paths), fig. 4",
    },
    Takeaway {
        number: 3,
        quote: "As users' low-dimensional input schemes become more out-of-distribution, ACQR adapts to cover their desired high-DoF actions more than QR.",
        highlighted_on: "7DOF goal-reaching, the calibration trajectory to the blue goal (fig. 5, beta 0.2); the appendix adds the red goal (fig. 11, beta 0.4)",
    },
    Takeaway {
        number: 4,
        quote: "While ensembles can sometimes capture the high-uncertainty of the learned mapping, they are highly sensitive to the problem domain and in general do not come with any assurances.",
        highlighted_on: "GridWorld and 7DOF cup-grasping under low control precision (Table I)",
    },
    Takeaway {
        number: 5,
        quote: "Our proposed detection mechanism based on the uncertainty interval size is an effective way to separate high and low uncertainty states and inputs.",
        highlighted_on: "7DOF goal-reaching with low control precision, a t-test of unequal variances, p < 0.001 (Table V); the appendix reports the latent-preference settings (Table III)",
    },
];

/// Where the paper disagrees with itself, on points that bear on a verdict
/// (found by reading its LaTeX source; each says which reading we judge).
pub const PAPER_INCONSISTENCIES: [&str; 5] = [
    "Takeaway 4's text gives the cup-grasping ensemble's mean interval length as 0.745; Table I prints 0.742 for cup grasping and 0.745 for goal reaching. We compare with the table (T4b).",
    "The appendix headings \"Further Results Supporting Takeaway 4\" and \"... Takeaway 5\" restate Takeaways 5 and 3 of the main text (the detection mechanism; the human annotators' input schemes). We number as the main text does.",
    "The in-distribution input scheme is H* in the main text (fig. 5) and H0 in the appendix (fig. 11): the same heuristic (the change in x and y of the end effector). We call it H* (hstar) throughout.",
    "Takeaway 1 says QR miscovers more than ACQR even in distribution; the paper's own Table I has QR above ACQR on goal reaching under low control precision (0.994 against 0.890). The paper's scope (cup grasping, latent preferences) is judged apart from that wider reading (T1a, T1a-wider).",
    "Takeaway 5's text names a t-test of unequal variances (Welch's); the published t statistics carry Student's degrees of freedom (n - 2: t(3109) on 3111 steps), so they were computed with pooled variance. Both tests are shown; T5 asks both to hold.",
];

/// Two coverages closer than this are a tie: neither above the other.
pub const COVERAGE_TOLERANCE: f64 = 0.01;
/// Two flagged fractions closer than this are a tie (one step of the
/// 35-step human-label trajectory is 0.029).
pub const FLAGGED_TOLERANCE: f64 = 0.03;
/// Two mean `alpha_t` closer than this are a tie (5 % of alpha = 0.1).
pub const ALPHA_TOLERANCE: f64 = 0.005;
/// Two mean `lambda_t` closer than this share of the larger are a tie.
pub const LAMBDA_TOLERANCE: f64 = 0.05;
/// The trajectory-level test's level: a run has 3 to 36 trajectories, too
/// few units for the step-level test's p < 0.001.
pub const TRAJECTORY_P: f64 = 0.05;

/// One user run of one of the paper's algorithms, as the takeaways read it.
#[derive(Debug, Clone, PartialEq)]
pub struct UserEvidence {
    /// Environment.
    pub env: Env,
    /// Uncertainty context.
    pub context: Context,
    /// Target user.
    pub user: Who,
    /// The paper's algorithm.
    pub method: PublishedMethod,
    /// The monitor's threshold.
    pub beta: BetaSource,
    /// Coverage.
    pub coverage: f64,
    /// Fraction of steps flagged.
    pub fraction_flagged: f64,
    /// Mean `alpha_t`.
    pub mean_alpha: Option<f64>,
    /// Mean `lambda_t`.
    pub mean_lambda: Option<f64>,
    /// The median over pooled networks of each one's mean `lambda_t` (a few
    /// networks whose intervals blew up carry the pooled mean).
    pub median_lambda: Option<f64>,
    /// Mean prediction error at flagged / unflagged steps.
    pub errors: (f64, f64),
    /// The error test (ACQR).
    pub error_test: Option<ErrorTest>,
}

impl UserEvidence {
    fn setting(&self) -> String {
        setting_label(self.env, self.context)
    }

    /// The `lambda_t` a comparison uses: the median network's on a pooled
    /// row, the run's mean otherwise.
    fn lambda(&self) -> Option<f64> {
        self.median_lambda.or(self.mean_lambda)
    }
}

/// One input scheme's trajectory to one goal.
#[derive(Debug, Clone, PartialEq)]
pub struct SchemeEvidence {
    /// Scheme.
    pub scheme: SchemeKey,
    /// Goal.
    pub goal: Goal,
    /// ACQR or QR.
    pub method: PublishedMethod,
    /// Coverage.
    pub coverage: f64,
    /// Fraction flagged at each threshold judged.
    pub flagged: Vec<(BetaSource, f64)>,
}

/// Everything one data source offers the takeaways.
#[derive(Debug, Clone, PartialEq)]
pub struct Evidence {
    /// Whose data.
    pub source: DataSource,
    /// The thresholds judged.
    pub betas: Vec<BetaSource>,
    /// User runs.
    pub users: Vec<UserEvidence>,
    /// Input-scheme runs.
    pub schemes: Vec<SchemeEvidence>,
    /// The ensemble runs again with the members combined as a per-joint
    /// mixture (the authors' data: beside their published quirk).
    pub mixture: Vec<UserEvidence>,
    /// `Some(n)` when `schemes` are the fitted people's predictions (each the
    /// mean over n simulated people, [`Evidence::fitted`]): only Takeaway 3
    /// is judged on them, as `T3a-fitted` and `T3c-fitted`, so that a claim
    /// about real people is never read off simulated ones under its own id.
    pub fitted_people: Option<u64>,
}

impl Evidence {
    /// Our simulators: the runs at the paper's beta, the paper's ACQR at the
    /// derived beta, and the simulated input schemes.
    pub fn simulated(runs: &[RunResult], derived: &[RunResult], schemes: &[SchemeResult]) -> Self {
        let users = runs
            .iter()
            .chain(derived)
            .filter_map(|r| {
                let s = &r.report.summary;
                Some(UserEvidence {
                    env: r.env,
                    context: r.context,
                    user: r.user,
                    method: r.paper_algorithm()?,
                    beta: r.beta_source,
                    coverage: s.coverage,
                    fraction_flagged: s.n_flagged as f64 / s.n_steps.max(1) as f64,
                    mean_alpha: s.mean_alpha,
                    mean_lambda: s.mean_lambda,
                    median_lambda: crate::order_stats::median(
                        &r.per_network
                            .iter()
                            .filter_map(|n| n.mean_lambda)
                            .collect::<Vec<_>>(),
                    ),
                    errors: (
                        s.mean_prediction_error_at_uncertain_states,
                        s.mean_prediction_error_at_certain_states,
                    ),
                    error_test: Some(r.error_test.clone()),
                })
            })
            .collect();
        Self {
            source: DataSource::Simulated,
            betas: BetaSource::ALL.to_vec(),
            users,
            schemes: scheme_evidence(schemes, DataSource::Simulated, false, &BetaSource::ALL),
            mixture: Vec::new(),
            fitted_people: None,
        }
    }

    /// The authors' data: their published runs replayed, and their human labels.
    pub fn authors(conformance: &[ConformanceRow], schemes: &[SchemeResult]) -> Self {
        let mixture = conformance
            .iter()
            .filter_map(|c| {
                let (coverage, _) = c.mixture?;
                Some(UserEvidence {
                    env: c.env,
                    context: c.context,
                    user: c.user,
                    method: c.method,
                    beta: BetaSource::Paper,
                    coverage,
                    fraction_flagged: c.fraction_flagged,
                    mean_alpha: None,
                    mean_lambda: None,
                    median_lambda: None,
                    errors: (c.mean_error_flagged, c.mean_error_unflagged),
                    error_test: None,
                })
            })
            .collect();
        let users = conformance
            .iter()
            .map(|c| UserEvidence {
                env: c.env,
                context: c.context,
                user: c.user,
                method: c.method,
                beta: BetaSource::Paper,
                coverage: c.coverage,
                fraction_flagged: c.fraction_flagged,
                mean_alpha: c.mean_alpha,
                mean_lambda: c.mean_lambda,
                median_lambda: None,
                errors: (c.mean_error_flagged, c.mean_error_unflagged),
                error_test: c.error_test.clone(),
            })
            .collect();
        Self {
            source: DataSource::Authors,
            betas: vec![BetaSource::Paper],
            users,
            schemes: scheme_evidence(schemes, DataSource::Authors, false, &[BetaSource::Paper]),
            mixture,
            fitted_people: None,
        }
    }

    /// The fitted people as a source of input-scheme runs: each annotator
    /// predicted leave one out where it can be (H2-H4), by its own fit
    /// otherwise (H1, a formula with no spread of people to draw it from),
    /// and H* as the authors' replay recorded it (it is the reference the
    /// people relabel). The source is the authors' data: their trajectories,
    /// their controller, people fitted to their labels.
    pub fn fitted(fitted: &FittedPeopleResults, schemes: &[SchemeResult]) -> Self {
        let mut out: Vec<SchemeEvidence> =
            scheme_evidence(schemes, DataSource::Authors, false, &[BetaSource::Paper])
                .into_iter()
                .filter(|s| s.scheme.in_distribution())
                .collect();
        for goal in Goal::ALL {
            for scheme in SchemeKey::ALL {
                let Some(r) = fitted
                    .row(FitKind::LeaveOneOut, scheme, goal)
                    .or_else(|| fitted.row(FitKind::InSample, scheme, goal))
                else {
                    continue;
                };
                out.push(SchemeEvidence {
                    scheme,
                    goal,
                    method: PublishedMethod::Acqr,
                    coverage: r.acqr_coverage.predicted.mean,
                    flagged: vec![(BetaSource::Paper, r.fraction_flagged.predicted.mean)],
                });
                out.push(SchemeEvidence {
                    scheme,
                    goal,
                    method: PublishedMethod::Qr,
                    coverage: r.qr_coverage.predicted.mean,
                    flagged: Vec::new(),
                });
            }
        }
        Self {
            source: DataSource::Authors,
            betas: vec![BetaSource::Paper],
            users: Vec::new(),
            schemes: out,
            mixture: Vec::new(),
            fitted_people: Some(fitted.people),
        }
    }
}

impl Evidence {
    /// Our simulators with the people fitted to the authors' annotators
    /// (`fitted:h1`..`fitted:h4`, one person each reaching both goals on our
    /// goal-reaching controller) in place of our hand-set H1-H4, and our H*
    /// (the in-distribution scheme, which nobody is fitted to). Judged only
    /// on Takeaway 3, at both betas, as `T3a-fitted` and `T3c-fitted`.
    pub fn simulated_fitted(schemes: &[SchemeResult]) -> Self {
        let mut out: Vec<SchemeEvidence> =
            scheme_evidence(schemes, DataSource::Simulated, false, &BetaSource::ALL)
                .into_iter()
                .filter(|s| s.scheme.in_distribution())
                .collect();
        out.extend(scheme_evidence(
            schemes,
            DataSource::Simulated,
            true,
            &BetaSource::ALL,
        ));
        Self {
            source: DataSource::Simulated,
            betas: BetaSource::ALL.to_vec(),
            users: Vec::new(),
            schemes: out,
            mixture: Vec::new(),
            fitted_people: Some(1),
        }
    }
}

/// The paper's ACQR and QR loops on the schemes of `source`, those of
/// fitted people when `fitted` (else the others: ours, or the real labels).
fn scheme_evidence(
    schemes: &[SchemeResult],
    source: DataSource,
    fitted: bool,
    betas: &[BetaSource],
) -> Vec<SchemeEvidence> {
    schemes
        .iter()
        .filter(|s| s.source == source && s.fitted == fitted)
        .filter_map(|s| {
            let method = match s.method {
                conformal::MethodKind::AcqrPaper => PublishedMethod::Acqr,
                conformal::MethodKind::QrPaper => PublishedMethod::Qr,
                _ => return None,
            };
            Some(SchemeEvidence {
                scheme: s.scheme,
                goal: s.goal,
                method,
                coverage: s.coverage,
                flagged: betas
                    .iter()
                    .filter_map(|&b| Some((b, s.fraction_flagged_at(b)?)))
                    .collect(),
            })
        })
        .collect()
}

/// The coverage target of every run (alpha = 0.1).
const TARGET: f64 = 0.9;

/// Checks the five takeaways on each source of `evidence`, each in the
/// paper's scope first and then in ours.
pub fn findings(evidence: &[Evidence]) -> Vec<Finding> {
    let mut out = Vec::new();
    for e in evidence {
        if let Some(people) = e.fitted_people {
            out.extend(takeaway_3_fitted(e, people));
            continue;
        }
        out.extend(takeaway_1(e));
        for &b in &e.betas {
            out.extend(takeaway_2(e, b));
        }
        out.extend(takeaway_3_coverage(e));
        for &b in &e.betas {
            out.extend(takeaway_3_flags(e, b));
        }
        out.extend(takeaway_4(e, &e.users, Combination::Published));
        if !e.mixture.is_empty() {
            out.extend(takeaway_4(e, &e.mixture, Combination::Mixture));
        }
        for &b in &e.betas {
            out.extend(takeaway_5(e, b));
        }
    }
    out
}

/// One row of a claim: whether it supports the claim (`None`: it cannot be
/// judged, the text says why) and its numbers, printed so that every
/// inequality in it is true.
type Check = (Option<bool>, String);

/// Whether `a` is below `b` by more than `tol` (`Some(true)`), above it by
/// more than `tol` (`Some(false)`), or within it: a tie, `None`.
fn below(a: f64, b: f64, tol: f64) -> Option<bool> {
    if b - a > tol {
        Some(true)
    } else if a - b > tol {
        Some(false)
    } else {
        None
    }
}

/// A row made of parts: contradicted if one part is, undecided if one part
/// is a tie, supported if every part is.
fn all(parts: &[Option<bool>]) -> Option<bool> {
    if parts.contains(&Some(false)) {
        Some(false)
    } else if parts.contains(&None) {
        None
    } else {
        Some(true)
    }
}

/// `""`, or the note a part of a row gets when it does not support it.
fn mark(part: Option<bool>, not: &str) -> String {
    match part {
        Some(true) => String::new(),
        Some(false) => format!(" ({not})"),
        None => " (a tie, within the tolerance)".into(),
    }
}

/// `a` against `b` with the relation that holds between them as printed:
/// `QR 0.994 > ACQR 0.890`. Values that print alike at 3 decimals but differ
/// get more digits, so that a printed `<` or `>` is never false.
pub(crate) fn vs(la: &str, a: f64, lb: &str, b: f64) -> String {
    // Printed values that read back equal must be equal, and unequal ones
    // must read back unequal (`-0.000 < 0.000` reads back as `0 < 0`); past
    // 9 digits, scientific notation.
    let reads_true = |x: &str, y: &str| {
        let (px, py) = (x.parse::<f64>().ok(), y.parse::<f64>().ok());
        (px == py) == (a == b)
    };
    let digits = (3..=9).find(|&d| reads_true(&format!("{a:.d$}"), &format!("{b:.d$}")));
    let op = if a < b {
        "<"
    } else if a > b {
        ">"
    } else {
        "="
    };
    let side = |l: &str, v: f64| {
        let n = match digits {
            Some(d) => format!("{v:.d$}"),
            None => format!("{v:e}"),
        };
        if l.is_empty() { n } else { format!("{l} {n}") }
    };
    format!("{} {op} {}", side(la, a), side(lb, b))
}

/// What a claim is, before its rows are judged.
struct Claim<'a> {
    takeaway: u8,
    id: &'static str,
    scope: Scope,
    beta: Option<BetaSource>,
    text: &'a str,
    /// What the detail says when there are no rows.
    empty: &'a str,
}

fn finding(e: &Evidence, c: Claim<'_>, checks: Vec<Check>, left_out: &[String]) -> Finding {
    let judged = checks.iter().filter(|c| c.0.is_some()).count();
    let failed = checks.iter().filter(|c| c.0 == Some(false)).count();
    let open = checks.len() - judged;
    let verdict = if failed > 0 {
        Verdict::DoesNotHold
    } else if judged > 0 {
        Verdict::Holds
    } else {
        Verdict::CannotBeJudged
    };
    let mut detail = if checks.is_empty() {
        c.empty.to_string()
    } else {
        let rows = checks
            .iter()
            .map(|(ok, d)| match ok {
                Some(true) => d.clone(),
                Some(false) => format!("FAILS {d}"),
                None => format!("cannot be judged: {d}"),
            })
            .collect::<Vec<_>>()
            .join("; ");
        let mut count = format!("{} of {judged} judged rows support it", judged - failed);
        if open > 0 {
            count.push_str(&format!(", {open} cannot be judged"));
        }
        format!("{count}: {rows}")
    };
    if !left_out.is_empty() {
        detail.push_str(&format!("; left out: {}", left_out.join("; ")));
    }
    Finding {
        id: c.id,
        takeaway: c.takeaway,
        scope: c.scope,
        source: e.source,
        beta: c.beta,
        claim: c.text.into(),
        verdict,
        detail,
    }
}

/// The scope of a claim judged at `beta`: a reading at the derived beta is
/// ours whatever the claim.
fn at(scope: Scope, beta: BetaSource) -> Scope {
    if beta == BetaSource::Paper {
        scope
    } else {
        Scope::Ours
    }
}

/// The run of `method` with the key of `of`, at `beta`.
fn same_user<'a>(
    e: &'a Evidence,
    of: &UserEvidence,
    method: PublishedMethod,
    beta: BetaSource,
) -> Option<&'a UserEvidence> {
    e.users.iter().find(|u| {
        (u.env, u.context, u.user, u.beta) == (of.env, of.context, of.user, beta)
            && u.method == method
    })
}

fn runs(e: &Evidence, method: PublishedMethod, beta: BetaSource) -> Vec<&UserEvidence> {
    e.users
        .iter()
        .filter(|u| u.method == method && u.beta == beta)
        .collect()
}

/// Takeaway 1: even in distribution, QR miscovers more than ACQR.
fn takeaway_1(e: &Evidence) -> Vec<Finding> {
    let alice: Vec<&UserEvidence> = runs(e, PublishedMethod::Acqr, BetaSource::Paper)
        .into_iter()
        .filter(|u| u.user == Who::Alice)
        .collect();
    let below_rows = |only: Option<(Env, Context)>| -> Vec<Check> {
        alice
            .iter()
            .filter(|a| only.is_none_or(|k| (a.env, a.context) == k))
            .filter_map(|a| {
                let q = same_user(e, a, PublishedMethod::Qr, BetaSource::Paper)?;
                let ok = below(q.coverage, a.coverage, COVERAGE_TOLERANCE);
                let mut d = format!(
                    "{}: {}{}",
                    a.setting(),
                    vs("QR", q.coverage, "ACQR", a.coverage),
                    mark(ok, "not lower")
                );
                if ok == Some(false) {
                    d.push_str(&papers_own_table(a));
                }
                Some((ok, d))
            })
            .collect()
    };
    let band: Vec<Check> = alice
        .iter()
        .map(|a| {
            let inside = (0.85..=0.95).contains(&a.coverage);
            (
                Some(inside),
                format!(
                    "{} {:.3} {} [0.85, 0.95]",
                    a.setting(),
                    a.coverage,
                    if inside { "in" } else { "not in" }
                ),
            )
        })
        .collect();
    vec![
        finding(
            e,
            Claim {
                takeaway: 1,
                id: "T1a",
                scope: Scope::Paper,
                beta: None,
                text: "QR covers less than ACQR for the in-distribution Alice on 7DOF cup grasping with latent preferences (coverages within 0.01 are a tie)",
                empty: "no cup-grasping latent-preference run",
            },
            below_rows(Some((Env::Cup, Context::LatentPreferences))),
            &[],
        ),
        finding(
            e,
            Claim {
                takeaway: 1,
                id: "T1a-wider",
                scope: Scope::Ours,
                beta: None,
                text: "QR covers less than ACQR for Alice on every setting",
                empty: "no in-distribution runs",
            },
            below_rows(None),
            &[],
        ),
        finding(
            e,
            Claim {
                takeaway: 1,
                id: "T1b",
                scope: Scope::Ours,
                beta: None,
                text: "ACQR's coverage is near the 0.9 target (within [0.85, 0.95]) on every in-distribution run",
                empty: "no in-distribution runs",
            },
            band,
            &[],
        ),
    ]
}

/// `; as the paper's own table prints it (QR 0.994, ACQR 0.890)` when the
/// paper's table for this setting has the same relation, so a failure that
/// is the paper's own is named.
fn papers_own_table(a: &UserEvidence) -> String {
    let cell = |m| {
        paper_coverage_cell(a.env, a.context, a.user, m)
            .ok()
            .flatten()
    };
    match (cell(PublishedMethod::Qr), cell(PublishedMethod::Acqr)) {
        (Some(q), Some(c)) if q.coverage.value > c.coverage.value => format!(
            ", as in the paper's own coverage table for this setting (QR {} > ACQR {})",
            q.coverage, c.coverage
        ),
        _ => String::new(),
    }
}

fn opt(x: Option<f64>) -> String {
    x.map_or("-".into(), |v| format!("{v:.3}"))
}

/// Takeaway 2: ACQR expands for the out-of-distribution user and contracts
/// for the in-distribution one: Alice flagged less than Bob, with lower
/// lambda_t and higher alpha_t (paper fig. 4).
fn takeaway_2(e: &Evidence, beta: BetaSource) -> Vec<Finding> {
    let rows = |envs: &[Env]| -> (Vec<Check>, Vec<String>) {
        let mut left_out = Vec::new();
        let checks = runs(e, PublishedMethod::Acqr, beta)
            .into_iter()
            .filter(|a| a.user == Who::Alice && a.context == Context::LatentPreferences)
            .filter_map(|a| {
                let b = e.users.iter().find(|u| {
                    (u.env, u.context, u.method, u.beta) == (a.env, a.context, a.method, beta)
                        && u.user == Who::Bob
                })?;
                if a.env == Env::GridWorld {
                    left_out.push(format!(
                        "{} (its Bob takes the training population's other path, down and around the obstacle: the other latent preference, not an out-of-distribution user)",
                        a.setting()
                    ));
                    return None;
                }
                if !envs.contains(&a.env) {
                    return None;
                }
                Some(alice_vs_bob(a, b))
            })
            .collect();
        (checks, left_out)
    };
    let (paper, paper_left) = rows(&[Env::Goal]);
    let (wider, wider_left) = rows(&[Env::Goal, Env::Cup]);
    vec![
        finding(
            e,
            Claim {
                takeaway: 2,
                id: "T2",
                scope: at(Scope::Paper, beta),
                beta: Some(beta),
                text: "on 7DOF goal reaching with latent preferences ACQR flags the in-distribution Alice less often than the out-of-distribution Bob, with lower lambda_t and higher alpha_t (fig. 4)",
                empty: "no goal-reaching Alice/Bob pair",
            },
            paper,
            &paper_left,
        ),
        finding(
            e,
            Claim {
                takeaway: 2,
                id: "T2-wider",
                scope: Scope::Ours,
                beta: Some(beta),
                text: "the same on every latent-preference setting whose Bob is out of distribution (goal reaching and cup grasping)",
                empty: "no Alice/Bob pairs",
            },
            wider,
            &wider_left,
        ),
    ]
}

/// One Alice/Bob row of Takeaway 2, each comparison with its tolerance.
fn alice_vs_bob(a: &UserEvidence, b: &UserEvidence) -> Check {
    let flags = below(a.fraction_flagged, b.fraction_flagged, FLAGGED_TOLERANCE);
    let lambda = match (a.lambda(), b.lambda()) {
        (Some(x), Some(y)) => below(x, y, LAMBDA_TOLERANCE * x.abs().max(y.abs())),
        _ => Some(false),
    };
    let alpha = match (a.mean_alpha, b.mean_alpha) {
        (Some(x), Some(y)) => below(y, x, ALPHA_TOLERANCE),
        _ => Some(false),
    };
    let medians = if a.median_lambda.is_some() || b.median_lambda.is_some() {
        format!(
            " (median over networks {} vs {}, which decides)",
            opt(a.median_lambda),
            opt(b.median_lambda)
        )
    } else {
        String::new()
    };
    (
        all(&[flags, lambda, alpha]),
        format!(
            "{}: flagged {:.1}% vs {:.1}%{}, mean lambda_t {} vs {}{medians}{}, mean alpha_t {} vs {}{}",
            a.setting(),
            100.0 * a.fraction_flagged,
            100.0 * b.fraction_flagged,
            mark(flags, "not fewer"),
            opt(a.mean_lambda),
            opt(b.mean_lambda),
            mark(lambda, "not lower"),
            opt(a.mean_alpha),
            opt(b.mean_alpha),
            mark(alpha, "not higher"),
        ),
    )
}

fn scheme(
    e: &Evidence,
    scheme: SchemeKey,
    goal: Goal,
    method: PublishedMethod,
) -> Option<&SchemeEvidence> {
    e.schemes
        .iter()
        .find(|s| s.scheme == scheme && s.goal == goal && s.method == method)
}

/// Takeaway 3 (coverage): QR below 10% on H1-H4 to the blue goal (fig. 5)
/// and below 40% on every scheme to the red goal (fig. 11); ACQR above QR on
/// every scheme.
fn takeaway_3_coverage(e: &Evidence) -> Vec<Finding> {
    let mut out = Vec::new();
    for goal in Goal::ALL {
        let mut low = Vec::new();
        let mut above = Vec::new();
        for s in SchemeKey::ALL {
            let Some(q) = scheme(e, s, goal, PublishedMethod::Qr) else {
                continue;
            };
            let limit = match goal {
                Goal::Blue if s.in_distribution() => None,
                Goal::Blue => Some(0.10),
                Goal::Red => Some(0.40),
            };
            if let Some(limit) = limit {
                let over = if q.coverage < limit {
                    String::new()
                } else {
                    format!(" (over by {:.3})", q.coverage - limit)
                };
                low.push((
                    Some(q.coverage < limit),
                    format!("{s}: {}{over}", vs("QR", q.coverage, "", limit)),
                ));
            }
            if let Some(a) = scheme(e, s, goal, PublishedMethod::Acqr) {
                let ok = below(q.coverage, a.coverage, COVERAGE_TOLERANCE);
                above.push((
                    ok,
                    format!(
                        "{s}: {}{}",
                        vs("ACQR", a.coverage, "QR", q.coverage),
                        mark(ok, "not higher")
                    ),
                ));
            }
        }
        let (ids, low_text, above_text) = match goal {
            Goal::Blue => (
                ["T3a", "T3b"],
                "QR covers under 10% on H1-H4 to the blue goal (fig. 5)",
                "ACQR covers more than QR on every input scheme to the blue goal (fig. 5; coverages within 0.01 are a tie)",
            ),
            Goal::Red => (
                ["T3a-red", "T3b-red"],
                "QR covers under 40% on every scheme, H0 (H*) to H4, to the red goal (the appendix, fig. 11)",
                "ACQR covers more than QR on every input scheme to the red goal (the appendix, fig. 11)",
            ),
        };
        out.push(finding(
            e,
            Claim {
                takeaway: 3,
                id: ids[0],
                scope: Scope::Paper,
                beta: None,
                text: low_text,
                empty: "no input-scheme runs",
            },
            low,
            &[],
        ));
        out.push(finding(
            e,
            Claim {
                takeaway: 3,
                id: ids[1],
                scope: Scope::Paper,
                beta: None,
                text: above_text,
                empty: "no input-scheme runs",
            },
            above,
            &[],
        ));
    }
    out
}

/// Takeaway 3 (flags): the monitor flags more as schemes get more
/// out-of-distribution: H* least, H1 below each of H2-H4, H4 most (fig. 5);
/// to the red goal the appendix claims only that it flags the
/// out-of-distribution schemes (fig. 11), the ordering there is ours.
fn takeaway_3_flags(e: &Evidence, beta: BetaSource) -> Vec<Finding> {
    let flagged = |goal: Goal| -> Option<[f64; 5]> {
        let f = |s: SchemeKey| {
            scheme(e, s, goal, PublishedMethod::Acqr)
                .and_then(|x| x.flagged.iter().find(|(b, _)| *b == beta).map(|x| x.1))
        };
        let v = SchemeKey::ALL
            .iter()
            .map(|&s| f(s))
            .collect::<Option<Vec<f64>>>()?;
        v.try_into().ok()
    };
    let text = |[hstar, h1, h2, h3, h4]: [f64; 5]| {
        format!(
            "flagged H* {:.0}%, H1 {:.0}%, H2 {:.0}%, H3 {:.0}%, H4 {:.0}%",
            100.0 * hstar,
            100.0 * h1,
            100.0 * h2,
            100.0 * h3,
            100.0 * h4
        )
    };
    let t = FLAGGED_TOLERANCE;
    // H* least, H1 below each of H2-H4, none above H4 by more than the tolerance.
    let ordered = |v: [f64; 5]| -> Check {
        let [hstar, h1, h2, h3, h4] = v;
        let mut parts: Vec<Option<bool>> = v[1..].iter().map(|&x| below(hstar, x, t)).collect();
        parts.extend([h2, h3, h4].iter().map(|&x| below(h1, x, t)));
        parts.push(Some(v.iter().all(|&x| x <= h4 + t)));
        let row = if v.iter().all(|&x| x == 0.0) {
            None
        } else {
            all(&parts)
        };
        let why = match row {
            None if v.iter().all(|&x| x == 0.0) => " (nothing flagged at this beta)",
            None => " (a tie within the tolerance)",
            _ => "",
        };
        // Which pairs break the order, and by how much: (lower, higher)
        // as the claim has them.
        let names = ["H*", "H1", "H2", "H3", "H4"];
        let pairs = [
            (0, 1),
            (0, 2),
            (0, 3),
            (0, 4),
            (1, 2),
            (1, 3),
            (1, 4),
            (2, 4),
            (3, 4),
        ];
        let fails: Vec<String> = pairs
            .iter()
            .filter(|&&(lo, hi)| below(v[lo], v[hi], t) == Some(false))
            .map(|&(lo, hi)| {
                format!(
                    "{}, by {:.3}",
                    vs(names[lo], v[lo], names[hi], v[hi]),
                    v[lo] - v[hi]
                )
            })
            .collect();
        let fails = if fails.is_empty() {
            String::new()
        } else {
            format!(" ({})", fails.join("; "))
        };
        (row, format!("{}{why}{fails}", text(v)))
    };
    // Each of H1-H4 flagged more than H*.
    let above_hstar = |v: [f64; 5]| -> Check {
        let parts: Vec<Option<bool>> = v[1..].iter().map(|&x| below(v[0], x, t)).collect();
        let row = if v.iter().all(|&x| x == 0.0) {
            None
        } else {
            all(&parts)
        };
        (row, text(v))
    };
    let blue: Vec<Check> = flagged(Goal::Blue).map(ordered).into_iter().collect();
    let red_paper: Vec<Check> = flagged(Goal::Red).map(above_hstar).into_iter().collect();
    let red_order: Vec<Check> = flagged(Goal::Red).map(ordered).into_iter().collect();
    vec![
        finding(
            e,
            Claim {
                takeaway: 3,
                id: "T3c",
                scope: at(Scope::Paper, beta),
                beta: Some(beta),
                text: "to the blue goal ACQR's monitor flags more as the input scheme gets more out-of-distribution: H* least, H1 below each of H2-H4, H4 most (fig. 5; flagged fractions within 0.03 are a tie)",
                empty: "no input-scheme runs",
            },
            blue,
            &[],
        ),
        finding(
            e,
            Claim {
                takeaway: 3,
                id: "T3c-red",
                scope: at(Scope::Paper, beta),
                beta: Some(beta),
                text: "to the red goal the monitor flags each out-of-distribution scheme H1-H4 more than the in-distribution H0 (H*) (the appendix, fig. 11)",
                empty: "no input-scheme runs",
            },
            red_paper,
            &[],
        ),
        finding(
            e,
            Claim {
                takeaway: 3,
                id: "T3c-red-order",
                scope: Scope::Ours,
                beta: Some(beta),
                text: "to the red goal the same ordering as to the blue goal (H* least, H1 below each of H2-H4, H4 most)",
                empty: "no input-scheme runs",
            },
            red_order,
            &[],
        ),
    ]
}

/// Takeaway 3 on the fitted people ([`Evidence::fitted`],
/// [`Evidence::simulated_fitted`]): T3a (QR under 10 % on H1-H4, blue goal)
/// and T3c (the flags' order, blue goal) at each of the evidence's betas, as
/// readings of ours: the people are simulated, not the paper's.
fn takeaway_3_fitted(e: &Evidence, people: u64) -> Vec<Finding> {
    let on = match e.source {
        DataSource::Authors => format!(
            ", judged on the fitted people (H2-H4 each predicted leave one annotator out, H1 by its own fit, \
             H* as recorded; each number the mean over {people} simulated people relabelling the authors' H* \
             trajectory, replayed with the authors' controller)"
        ),
        DataSource::Simulated => ", judged on people fitted to the authors' annotators on our simulator \
             (fitted:h1..fitted:h4, each annotator's own fit, one person per scheme reaching each goal once; \
             H* our in-distribution heuristic; our goal-reaching controller)"
            .to_string(),
    };
    let mut found: Vec<Finding> = takeaway_3_coverage(e);
    for &b in &e.betas {
        found.extend(takeaway_3_flags(e, b));
    }
    [("T3a", "T3a-fitted"), ("T3c", "T3c-fitted")]
        .into_iter()
        .flat_map(|(from, id)| {
            found
                .iter()
                .filter(move |f| f.id == from)
                .cloned()
                .map(|mut f| {
                    f.id = id;
                    f.scope = Scope::Ours;
                    f.claim.push_str(&on);
                    f
                })
                .collect::<Vec<_>>()
        })
        .collect()
}

/// How the ensemble's members were combined for Takeaway 4.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Combination {
    /// As the paper's code does it (and our paper-exact replay).
    Published,
    /// A per-joint Gaussian mixture of the same members.
    Mixture,
}

/// Takeaway 4: the ensemble is sensitive to the domain and without
/// assurance: below target on GridWorld, 100% on cup grasping, both under low
/// control precision (Table I).
fn takeaway_4(e: &Evidence, users: &[UserEvidence], how: Combination) -> Vec<Finding> {
    let ensemble: Vec<&UserEvidence> = users
        .iter()
        .filter(|u| u.method == PublishedMethod::Ensemble && u.beta == BetaSource::Paper)
        .collect();
    let (ids, scope, of_members) = match how {
        Combination::Published => (["T4a", "T4b"], Scope::Paper, ""),
        Combination::Mixture => (
            ["T4a-mixture", "T4b-mixture"],
            Scope::Ours,
            " (the same five members combined as a per-joint Gaussian mixture, not the published average of the variance over every joint and member)",
        ),
    };
    let of = |env: Env| {
        ensemble
            .iter()
            .filter(|u| u.env == env && u.context == Context::ControlPrecision)
            .map(|u| (u.coverage, u.setting(), u.user))
            .collect::<Vec<_>>()
    };
    let others = |env: Env| {
        ensemble
            .iter()
            .filter(|u| u.env == env && u.context != Context::ControlPrecision)
            .map(|u| {
                format!(
                    "{} {} {:.3} (not control precision, outside the claim)",
                    u.setting(),
                    u.user,
                    u.coverage
                )
            })
            .collect::<Vec<_>>()
    };
    let grid: Vec<Check> = of(Env::GridWorld)
        .into_iter()
        .map(|(c, s, u)| {
            (
                Some(c < TARGET),
                format!("{s} {u}: {}", vs("", c, "", TARGET)),
            )
        })
        .collect();
    let grid_left = if grid.is_empty() {
        Vec::new()
    } else {
        others(Env::GridWorld)
    };
    let cup = of(Env::Cup)
        .into_iter()
        .map(|(c, s, u)| (Some(c >= 1.0), format!("{s} {u}: {}", vs("", c, "", 1.0))))
        .collect();
    let texts = [
        format!(
            "the ensemble covers below the 0.9 target on GridWorld under low control precision{of_members}"
        ),
        format!(
            "the ensemble covers 100% on cup grasping under low control precision (its intervals are uninformatively wide there){of_members}"
        ),
    ];
    vec![
        finding(
            e,
            Claim {
                takeaway: 4,
                id: ids[0],
                scope,
                beta: None,
                text: &texts[0],
                empty: "no ensemble runs",
            },
            grid,
            &grid_left,
        ),
        finding(
            e,
            Claim {
                takeaway: 4,
                id: ids[1],
                scope,
                beta: None,
                text: &texts[1],
                empty: "no ensemble runs",
            },
            cup,
            &[],
        ),
    ]
}

/// `0.0137 (SD 0.0050, 153 steps)`.
fn moments(m: &Moments) -> String {
    format!("{:.4} (SD {}, {} distinct steps)", m.mean, m.sd_text(), m.n)
}

/// One ACQR run's step-level row of Takeaway 5: both tests significant and
/// the error higher at flagged steps, means and SDs over distinct steps.
fn step_row(r: &UserEvidence) -> Check {
    let who = format!("{} {}", r.setting(), r.user);
    let Some(test) = &r.error_test else {
        return (None, format!("{who}: no test"));
    };
    match (&test.student, &test.welch, test.significant()) {
        (Some(s), Some(w), Some(sig)) => {
            let (means, higher) = match &test.moments {
                Some([f, u]) => (
                    format!("flagged {} vs unflagged {}", moments(f), moments(u)),
                    f.mean > u.mean,
                ),
                None => (
                    format!("{:.4} vs {:.4}", r.errors.0, r.errors.1),
                    r.errors.0 > r.errors.1,
                ),
            };
            (
                Some(sig && higher),
                format!(
                    "{who}: {means}, Student {}, Welch {}",
                    s.describe(),
                    w.describe()
                ),
            )
        }
        _ => (
            None,
            format!(
                "{who}: {}",
                test.why_untested().unwrap_or_else(|| "no test".into())
            ),
        ),
    }
}

/// One ACQR run's trajectory-level row: the median network's one-sample
/// test of per-trajectory differences positive at `TRAJECTORY_P`.
fn trajectory_row(r: &UserEvidence) -> Check {
    let who = format!("{} {}", r.setting(), r.user);
    let Some(test) = &r.error_test else {
        return (None, format!("{who}: no test"));
    };
    match &test.trajectory {
        Some(t) => (
            Some(t.median.statistic > 0.0 && t.median.pvalue < TRAJECTORY_P),
            format!("{who}: {}", describe_trajectory(t)),
        ),
        None => (
            None,
            format!(
                "{who}: {}",
                test.why_no_trajectory_test().unwrap_or_default()
            ),
        ),
    }
}

fn describe_trajectory(t: &ReplicateTest) -> String {
    let m = &t.median;
    let head = format!(
        "{} trajectories, t({:.0}) = {:.2}, p {}",
        m.df + 1.0,
        m.df,
        m.statistic,
        format_p(m.pvalue)
    );
    if t.n_networks > 1 {
        format!(
            "{head} (median of the {} of {} nets testable)",
            t.n_tested, t.n_networks
        )
    } else {
        head
    }
}

/// Takeaway 5: prediction error at flagged steps is significantly above that
/// at unflagged ones (Tables III and V).
fn takeaway_5(e: &Evidence, beta: BetaSource) -> Vec<Finding> {
    let acqr = runs(e, PublishedMethod::Acqr, beta);
    let highlighted: Vec<Check> = acqr
        .iter()
        .filter(|r| {
            (r.env, r.context, r.user) == (Env::Goal, Context::ControlPrecision, Who::Alice)
        })
        .map(|r| step_row(r))
        .collect();
    let every: Vec<Check> = acqr.iter().map(|r| step_row(r)).collect();
    let trajectories: Vec<Check> = acqr.iter().map(|r| trajectory_row(r)).collect();
    vec![
        finding(
            e,
            Claim {
                takeaway: 5,
                id: "T5",
                scope: at(Scope::Paper, beta),
                beta: Some(beta),
                text: "on 7DOF goal reaching with low control precision, prediction error at flagged steps is significantly above that at unflagged ones (Student's and Welch's t-tests, p < 0.001, one sample per distinct user step; Table V)",
                empty: "no goal-reaching control-precision run",
            },
            highlighted,
            &[],
        ),
        finding(
            e,
            Claim {
                takeaway: 5,
                id: "T5-wider",
                scope: Scope::Ours,
                beta: Some(beta),
                text: "the same on every ACQR run (Tables III and V), at p < 0.001 (stricter than the appendix's p < 0.05 for latent preferences)",
                empty: "no ACQR runs",
            },
            every,
            &[],
        ),
        finding(
            e,
            Claim {
                takeaway: 5,
                id: "T5-trajectories",
                scope: Scope::Ours,
                beta: Some(beta),
                text: "with the trajectory as the unit (steps within a trajectory are autocorrelated): per trajectory, mean error at flagged minus unflagged steps, positive on average by a one-sample t-test at p < 0.05, on every ACQR run",
                empty: "no ACQR runs",
            },
            trajectories,
            &[],
        ),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn user(
        env: Env,
        context: Context,
        who: Who,
        method: PublishedMethod,
        coverage: f64,
    ) -> UserEvidence {
        UserEvidence {
            env,
            context,
            user: who,
            method,
            beta: BetaSource::Paper,
            coverage,
            fraction_flagged: if who == Who::Alice { 0.05 } else { 0.3 },
            mean_alpha: Some(if who == Who::Alice { 0.12 } else { 0.08 }),
            mean_lambda: Some(if who == Who::Alice { 1.0 } else { 2.0 }),
            median_lambda: None,
            errors: (0.02, 0.01),
            error_test: None,
        }
    }

    fn scheme_ev(
        scheme: SchemeKey,
        goal: Goal,
        method: PublishedMethod,
        cov: f64,
        flagged: f64,
    ) -> SchemeEvidence {
        SchemeEvidence {
            scheme,
            goal,
            method,
            coverage: cov,
            flagged: vec![(BetaSource::Paper, flagged)],
        }
    }

    /// Evidence built to satisfy every claim.
    fn good() -> Evidence {
        use Context::*;
        use PublishedMethod::*;
        let mut users = Vec::new();
        for env in [Env::GridWorld, Env::Goal, Env::Cup] {
            for (ctx, whos) in [
                (LatentPreferences, &[Who::Alice, Who::Bob][..]),
                (ControlPrecision, &[Who::Alice][..]),
            ] {
                for &w in whos {
                    users.push(user(env, ctx, w, Acqr, 0.91));
                    users.push(user(env, ctx, w, Qr, 0.7));
                    let ens = match (env, ctx) {
                        (Env::GridWorld, _) => 0.8,
                        _ => 1.0,
                    };
                    users.push(user(env, ctx, w, Ensemble, ens));
                }
            }
        }
        let mut schemes = Vec::new();
        for goal in Goal::ALL {
            for (k, s) in SchemeKey::ALL.into_iter().enumerate() {
                let qr = if s.in_distribution() && goal == Goal::Blue {
                    0.6
                } else {
                    0.05
                };
                schemes.push(scheme_ev(s, goal, Qr, qr, 0.0));
                schemes.push(scheme_ev(s, goal, Acqr, 0.8, 0.1 + 0.2 * k as f64));
            }
        }
        Evidence {
            source: DataSource::Simulated,
            betas: vec![BetaSource::Paper],
            users,
            schemes,
            mixture: Vec::new(),
            fitted_people: None,
        }
    }

    fn significant_test() -> ErrorTest {
        use conformal::TTest;
        let t = |df| TTest {
            statistic: 20.0,
            df,
            pvalue: 1e-40,
        };
        let r = crate::error_test::ReplicateTest::of(&[t(754.0)], 1);
        let m = |mean| Moments {
            mean,
            sd: 0.01,
            n: 100,
        };
        ErrorTest {
            distinct_steps: 756,
            n_networks: 1,
            n_untested: 0,
            max_flagged_steps: 10,
            student: r,
            welch: crate::error_test::ReplicateTest::of(&[t(300.0)], 1),
            moments: Some([m(0.02), m(0.01)]),
            trajectory: crate::error_test::ReplicateTest::of(
                &[TTest {
                    statistic: 4.0,
                    df: 5.0,
                    pvalue: 0.01,
                }],
                1,
            ),
            max_trajectories: 6,
        }
    }

    fn by_id<'a>(f: &'a [Finding], id: &str) -> &'a Finding {
        f.iter().find(|x| x.id == id).unwrap()
    }

    #[test]
    fn every_takeaway_holds_on_evidence_built_to_satisfy_it() {
        let mut e = good();
        for u in &mut e.users {
            if u.method == PublishedMethod::Acqr {
                u.error_test = Some(significant_test());
            }
        }
        let f = findings(&[e]);
        let ids: Vec<&str> = f.iter().map(|x| x.id).collect();
        assert_eq!(
            ids,
            [
                "T1a",
                "T1a-wider",
                "T1b",
                "T2",
                "T2-wider",
                "T3a",
                "T3b",
                "T3a-red",
                "T3b-red",
                "T3c",
                "T3c-red",
                "T3c-red-order",
                "T4a",
                "T4b",
                "T5",
                "T5-wider",
                "T5-trajectories"
            ]
        );
        for x in &f {
            assert_eq!(x.verdict, Verdict::Holds, "{x:?}");
            assert!(!x.detail.is_empty());
        }
        assert_eq!(by_id(&f, "T3c").takeaway, 3);
        assert!(by_id(&f, "T5").detail.contains("Welch t(300)"));
        // Means and SDs on the unit of the test: distinct steps.
        assert!(
            by_id(&f, "T5")
                .detail
                .contains("flagged 0.0200 (SD 0.0100, 100 distinct steps)"),
            "{}",
            by_id(&f, "T5").detail
        );
        assert!(
            by_id(&f, "T5-trajectories")
                .detail
                .contains("6 trajectories, t(5) = 4.00")
        );
        // The paper's scope first: what its sentence claims on its setting.
        let scope = |id| by_id(&f, id).scope;
        for id in [
            "T1a", "T2", "T3a", "T3b", "T3c", "T3a-red", "T4a", "T4b", "T5",
        ] {
            assert_eq!(scope(id), Scope::Paper, "{id}");
        }
        for id in [
            "T1a-wider",
            "T1b",
            "T2-wider",
            "T3c-red-order",
            "T5-wider",
            "T5-trajectories",
        ] {
            assert_eq!(scope(id), Scope::Ours, "{id}");
        }
        assert_eq!(
            by_id(&f, "T5").detail.matches("Student").count(),
            1,
            "goal/control_prec only"
        );
        // GridWorld's Bob is the other preference: named, left out of T2.
        let t2 = &by_id(&f, "T2").detail;
        assert!(
            t2.starts_with("1 of 1 judged rows") && t2.contains("left out: gridworld/latent_prefs"),
            "{t2}"
        );
        assert!(
            by_id(&f, "T2-wider")
                .detail
                .starts_with("2 of 2 judged rows")
        );
    }

    #[test]
    fn each_claim_fails_when_its_numbers_break_it() {
        // T1a: QR above ACQR for one in-distribution run.
        let mut e = good();
        let qr = e
            .users
            .iter_mut()
            .find(|u| {
                u.method == PublishedMethod::Qr
                    && u.user == Who::Alice
                    && u.env == Env::Goal
                    && u.context == Context::ControlPrecision
            })
            .unwrap();
        qr.coverage = 0.99;
        let f = findings(&[e]);
        // The paper's own setting (cup) holds; the wider reading fails, its
        // failing row prints the relation that is true, the count, and that
        // the paper's own table has the same relation.
        assert_eq!(by_id(&f, "T1a").verdict, Verdict::Holds);
        let d = &by_id(&f, "T1a-wider").detail;
        assert_eq!(by_id(&f, "T1a-wider").verdict, Verdict::DoesNotHold);
        assert!(
            d.contains("FAILS goal/control_prec: QR 0.990 > ACQR 0.910 (not lower), as in the paper's own coverage table for this setting (QR 0.994 > ACQR 0.890)"),
            "{d}"
        );
        assert!(d.starts_with("5 of 6 judged rows support it"), "{d}");
        assert_eq!(by_id(&f, "T1b").verdict, Verdict::Holds);
        // T2: Alice's lambda above Bob's on one setting.
        let mut e = good();
        for u in e
            .users
            .iter_mut()
            .filter(|u| u.user == Who::Alice && u.env == Env::Cup)
        {
            u.mean_lambda = Some(5.0);
        }
        let f = findings(&[e]);
        assert_eq!(
            by_id(&f, "T2").verdict,
            Verdict::Holds,
            "goal reaching only"
        );
        let t2 = by_id(&f, "T2-wider");
        assert!(
            t2.verdict == Verdict::DoesNotHold && t2.detail.contains("(not lower)"),
            "{}",
            t2.detail
        );
        // A difference within the tolerance is a tie: it cannot be judged,
        // it does not support the claim (alpha 0.097 against 0.096).
        let mut e = good();
        for u in e.users.iter_mut().filter(|u| u.env == Env::Goal) {
            u.mean_alpha = Some(if u.user == Who::Alice { 0.097 } else { 0.096 });
        }
        let t2 = by_id(&findings(&[e]), "T2").clone();
        assert_eq!(t2.verdict, Verdict::CannotBeJudged, "{}", t2.detail);
        assert!(
            t2.detail
                .contains("mean alpha_t 0.097 vs 0.096 (a tie, within the tolerance)"),
            "{}",
            t2.detail
        );
        // A pooled row's lambda_t is decided by the median network.
        let mut e = good();
        for u in e
            .users
            .iter_mut()
            .filter(|u| u.env == Env::Goal && u.user == Who::Bob)
        {
            u.mean_lambda = Some(40.0);
            u.median_lambda = Some(0.9);
        }
        let t2 = by_id(&findings(&[e]), "T2").clone();
        assert_eq!(t2.verdict, Verdict::DoesNotHold, "{}", t2.detail);
        assert!(t2.detail.contains("(median over networks"), "{}", t2.detail);
        // T3a: QR at 45% on H1 to the blue goal (the authors' labels do this).
        let mut e = good();
        e.schemes
            .iter_mut()
            .find(|s| {
                s.scheme == SchemeKey::H1 && s.goal == Goal::Blue && s.method == PublishedMethod::Qr
            })
            .unwrap()
            .coverage = 0.45;
        assert_eq!(by_id(&findings(&[e]), "T3a").verdict, Verdict::DoesNotHold);
        // T3c: H4 flagged less than H2.
        let mut e = good();
        e.schemes
            .iter_mut()
            .find(|s| s.scheme == SchemeKey::H4 && s.method == PublishedMethod::Acqr)
            .unwrap()
            .flagged = vec![(BetaSource::Paper, 0.2)];
        assert_eq!(by_id(&findings(&[e]), "T3c").verdict, Verdict::DoesNotHold);
        // T4: the GridWorld ensemble at target.
        let mut e = good();
        for u in e
            .users
            .iter_mut()
            .filter(|u| u.method == PublishedMethod::Ensemble && u.env == Env::GridWorld)
        {
            u.coverage = 0.95;
        }
        assert_eq!(by_id(&findings(&[e]), "T4a").verdict, Verdict::DoesNotHold);
        // T5: without flagged steps there is no test: it cannot be judged,
        // which is neither a pass nor a failure.
        let f = findings(&[good()]);
        let t5 = by_id(&f, "T5");
        assert_eq!(t5.verdict, Verdict::CannotBeJudged, "{}", t5.detail);
        assert!(t5.detail.contains("cannot be judged: "), "{}", t5.detail);
        // One run untestable among tested ones: the claim is judged on the
        // others, and the detail counts both.
        let mut e = good();
        for u in &mut e.users {
            if u.method == PublishedMethod::Acqr && u.env != Env::GridWorld {
                u.error_test = Some(significant_test());
            }
        }
        let t5 = by_id(&findings(&[e.clone()]), "T5").clone();
        assert_eq!(t5.verdict, Verdict::Holds, "{}", t5.detail);
        assert!(
            t5.detail.starts_with("1 of 1 judged rows support it"),
            "{}",
            t5.detail
        );
        let wider = by_id(&findings(&[e.clone()]), "T5-wider").clone();
        assert!(
            wider
                .detail
                .starts_with("6 of 6 judged rows support it, 3 cannot be judged"),
            "{}",
            wider.detail
        );
        // The trajectory-level test at p >= 0.05 contradicts that reading only.
        for u in &mut e.users {
            if let Some(t) = u.error_test.as_mut().and_then(|t| t.trajectory.as_mut()) {
                t.median.pvalue = 0.2;
            }
        }
        let f = findings(&[e]);
        assert_eq!(by_id(&f, "T5").verdict, Verdict::Holds);
        assert_eq!(by_id(&f, "T5-trajectories").verdict, Verdict::DoesNotHold);
        // T3c with nothing flagged on any scheme cannot be judged.
        let mut e = good();
        for s in &mut e.schemes {
            s.flagged = vec![(BetaSource::Paper, 0.0)];
        }
        assert_eq!(
            by_id(&findings(&[e]), "T3c").verdict,
            Verdict::CannotBeJudged
        );
        // Nothing to judge on is not a pass.
        let empty = Evidence {
            source: DataSource::Authors,
            betas: vec![BetaSource::Paper],
            users: vec![],
            schemes: vec![],
            mixture: vec![],
            fitted_people: None,
        };
        assert!(
            findings(&[empty])
                .iter()
                .all(|f| f.verdict == Verdict::CannotBeJudged)
        );
    }

    #[test]
    fn takeaway_4_is_judged_on_each_combination_of_the_members() {
        let mut e = good();
        e.mixture = e
            .users
            .iter()
            .filter(|u| u.method == PublishedMethod::Ensemble)
            .cloned()
            .map(|mut u| {
                // The mixture covers the GridWorld target: T4a fails there only.
                if u.env == Env::GridWorld {
                    u.coverage = 0.93;
                }
                u
            })
            .collect();
        let f = findings(&[e]);
        assert_eq!(by_id(&f, "T4a").verdict, Verdict::Holds);
        assert_eq!(by_id(&f, "T4a-mixture").verdict, Verdict::DoesNotHold);
        assert_eq!(by_id(&f, "T4b-mixture").verdict, Verdict::Holds);
        assert!(
            by_id(&f, "T4a-mixture")
                .claim
                .contains("per-joint Gaussian mixture")
        );
    }

    #[test]
    fn the_fitted_people_are_judged_only_on_takeaway_3_under_their_own_ids() {
        let mut e = good();
        e.source = DataSource::Authors;
        e.fitted_people = Some(20);
        let f = findings(std::slice::from_ref(&e));
        let ids: Vec<&str> = f.iter().map(|x| x.id).collect();
        assert_eq!(ids, ["T3a-fitted", "T3c-fitted"]);
        for x in &f {
            assert_eq!(x.verdict, Verdict::Holds, "{x:?}");
            assert_eq!(x.scope, Scope::Ours);
            assert!(
                x.claim.contains("mean over 20 simulated people"),
                "{}",
                x.claim
            );
        }
        // H2 flagged above H4 by 0.05: T3c-fitted fails and says by how much.
        for s in &mut e.schemes {
            if (s.scheme, s.goal, s.method) == (SchemeKey::H2, Goal::Blue, PublishedMethod::Acqr) {
                s.flagged = vec![(BetaSource::Paper, 0.95)];
            }
            if (s.scheme, s.goal, s.method) == (SchemeKey::H1, Goal::Blue, PublishedMethod::Qr) {
                s.coverage = 0.3;
            }
        }
        let f = findings(&[e]);
        let c = by_id(&f, "T3c-fitted");
        assert_eq!(c.verdict, Verdict::DoesNotHold);
        assert!(
            c.detail.contains("H2 0.950 > H4 0.900, by 0.050"),
            "{}",
            c.detail
        );
        let a = by_id(&f, "T3a-fitted");
        assert_eq!(a.verdict, Verdict::DoesNotHold);
        assert!(
            a.detail
                .contains("FAILS h1: QR 0.300 > 0.100 (over by 0.200)"),
            "{}",
            a.detail
        );
    }

    #[test]
    fn simulated_fitted_people_are_judged_at_both_betas_on_their_own_rows_only() {
        use conformal::MethodKind;
        // Our hand-set H1-H4 break T3a and T3c; the fitted ones satisfy
        // both at the paper's beta and flag nothing at the derived one.
        let row = |scheme: SchemeKey, fitted: bool, method, coverage, flagged: f64, derived| {
            SchemeResult {
                source: DataSource::Simulated,
                scheme,
                fitted,
                goal: Goal::Blue,
                method,
                n_steps: 10,
                coverage,
                fraction_flagged: flagged,
                fraction_unbounded: 0.0,
                beta: 0.2,
                derived_beta: Some(0.5),
                fraction_flagged_at_derived_beta: Some(derived),
                uncertainty: Vec::new(),
            }
        };
        let mut rows = Vec::new();
        for (k, s) in SchemeKey::ALL.into_iter().enumerate() {
            let k = k as f64;
            rows.push(row(s, false, MethodKind::QrPaper, 0.8, 0.0, 0.0));
            // Ours: H* 0.1, then H1 0.9 down to H4 0.3 (the order broken).
            let ours = if k == 0.0 { 0.1 } else { 1.1 - 0.2 * k };
            rows.push(row(s, false, MethodKind::AcqrPaper, 0.9, ours, 0.0));
            if !s.in_distribution() {
                rows.push(row(s, true, MethodKind::QrPaper, 0.05, 0.0, 0.0));
                rows.push(row(s, true, MethodKind::AcqrPaper, 0.9, 0.1 + 0.2 * k, 0.0));
            }
        }
        let e = Evidence::simulated_fitted(&rows);
        assert_eq!(e.schemes.len(), 2 * 5);
        let f = findings(&[e]);
        let got: Vec<(&str, Option<BetaSource>, Verdict)> =
            f.iter().map(|x| (x.id, x.beta, x.verdict)).collect();
        assert_eq!(
            got,
            [
                ("T3a-fitted", None, Verdict::Holds),
                ("T3c-fitted", Some(BetaSource::Paper), Verdict::Holds),
                (
                    "T3c-fitted",
                    Some(BetaSource::Derived),
                    Verdict::CannotBeJudged
                ),
            ]
        );
        for x in &f {
            assert_eq!((x.source, x.scope), (DataSource::Simulated, Scope::Ours));
            assert!(x.claim.contains("fitted:h1..fitted:h4"), "{}", x.claim);
        }
        // The same rows as plain simulated evidence read our H1-H4 only.
        let plain = findings(&[Evidence::simulated(&[], &[], &rows)]);
        assert_eq!(by_id(&plain, "T3a").verdict, Verdict::DoesNotHold);
        assert_eq!(by_id(&plain, "T3c").verdict, Verdict::DoesNotHold);
    }

    #[test]
    fn fitted_evidence_takes_leave_one_out_where_it_exists_and_hstar_as_recorded() {
        use crate::results::{FittedPrediction, FittedRow};
        let p = |x: f64| FittedPrediction::of(&[x, x], 0.5);
        let row = |fit, annotator, x| FittedRow {
            fit,
            annotator,
            goal: Goal::Blue,
            beta: 0.2,
            qr_coverage: p(x),
            acqr_coverage: p(x),
            fraction_flagged: p(x),
        };
        let fitted = FittedPeopleResults {
            people: 2,
            target: 0.1,
            rows: vec![
                row(FitKind::LeaveOneOut, SchemeKey::H2, 0.2),
                row(FitKind::InSample, SchemeKey::H1, 0.3),
                row(FitKind::InSample, SchemeKey::H2, 0.4),
            ],
        };
        let e = Evidence::fitted(&fitted, &[]);
        assert_eq!(e.fitted_people, Some(2));
        let cov = |k| scheme(&e, k, Goal::Blue, PublishedMethod::Qr).map(|s| s.coverage);
        assert_eq!(cov(SchemeKey::H2), Some(0.2));
        assert_eq!(cov(SchemeKey::H1), Some(0.3));
        assert_eq!(cov(SchemeKey::H3), None);
        assert_eq!(cov(SchemeKey::HStar), None, "no recorded H* given");
    }

    #[test]
    fn printed_inequalities_are_true() {
        assert_eq!(vs("QR", 0.994, "ACQR", 0.89), "QR 0.994 > ACQR 0.890");
        assert_eq!(vs("", 0.9, "", 0.9), "0.900 = 0.900");
        // Alike at 3 decimals but not equal: more digits.
        assert_eq!(vs("a", 0.90001, "b", 0.9), "a 0.90001 > b 0.90000");
        assert_eq!(vs("", 0.0999, "", 0.1), "0.0999 < 0.1000");
        // A tiny negative against zero never prints as `-0.000 < 0.000`.
        assert_eq!(vs("", -1e-12, "", 0.0), "-1e-12 < 0e0");
    }

    #[test]
    fn beta_dependent_claims_are_judged_at_each_beta() {
        let mut e = good();
        e.betas = BetaSource::ALL.to_vec();
        let f = findings(&[e]);
        let t2: Vec<_> = f
            .iter()
            .filter(|x| x.id == "T2")
            .map(|x| (x.beta, x.scope))
            .collect();
        // A reading at the derived beta is ours, never the paper's.
        assert_eq!(
            t2,
            [
                (Some(BetaSource::Paper), Scope::Paper),
                (Some(BetaSource::Derived), Scope::Ours)
            ]
        );
        assert_eq!(by_id(&f, "T1a").beta, None);
        // No derived-beta runs in this evidence: those claims have nothing to judge.
        let t5d = f
            .iter()
            .find(|x| x.id == "T5" && x.beta == Some(BetaSource::Derived))
            .unwrap();
        assert!(
            t5d.verdict == Verdict::CannotBeJudged
                && t5d.detail == "no goal-reaching control-precision run"
        );
    }
}
