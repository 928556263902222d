//! The paper's five takeaways (section "Results"), each checked as the paper
//! states it, on the authors' data (their weights, recordings and human
//! labels) and on our simulators. A claim that depends on the monitor's
//! threshold is judged at the paper's beta and at the derived beta, each
//! labelled. A claim with nothing to judge it on does not hold.

use crate::error_test::ErrorTest;
use crate::keys::{Context, DataSource, Env, Goal, SchemeKey, Who, setting_label};
use crate::paper_data::PublishedMethod;
use crate::results::{BetaSource, ConformanceRow, RunResult, SchemeResult};
use crate::results::{Finding, Verdict};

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
    /// Mean prediction error at flagged / unflagged steps.
    pub errors: (f64, f64),
    /// The error test (ACQR).
    pub error_test: Option<ErrorTest>,
}

impl UserEvidence {
    fn setting(&self) -> String {
        setting_label(self.env, self.context)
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
            schemes: scheme_evidence(schemes, DataSource::Simulated, &BetaSource::ALL),
            mixture: Vec::new(),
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
                errors: (c.mean_error_flagged, c.mean_error_unflagged),
                error_test: c.error_test.clone(),
            })
            .collect();
        Self {
            source: DataSource::Authors,
            betas: vec![BetaSource::Paper],
            users,
            schemes: scheme_evidence(schemes, DataSource::Authors, &[BetaSource::Paper]),
            mixture,
        }
    }
}

/// The paper's ACQR and QR loops on the schemes of `source`.
fn scheme_evidence(
    schemes: &[SchemeResult],
    source: DataSource,
    betas: &[BetaSource],
) -> Vec<SchemeEvidence> {
    schemes
        .iter()
        .filter(|s| s.source == source)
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

/// Checks the five takeaways on each source of `evidence`.
pub fn findings(evidence: &[Evidence]) -> Vec<Finding> {
    let mut out = Vec::new();
    for e in evidence {
        out.extend(takeaway_1(e));
        for &b in &e.betas {
            out.push(takeaway_2(e, b));
        }
        out.extend(takeaway_3_coverage(e));
        for &b in &e.betas {
            out.push(takeaway_3_flags(e, b));
        }
        out.extend(takeaway_4(e, &e.users, Combination::Published));
        if !e.mixture.is_empty() {
            out.extend(takeaway_4(e, &e.mixture, Combination::Mixture));
        }
        for &b in &e.betas {
            out.push(takeaway_5(e, b));
        }
    }
    out
}

/// One row of a claim: whether it supports the claim (`None`: it cannot be
/// judged, the text says why) and its numbers, printed so that every
/// inequality in it is true.
type Check = (Option<bool>, String);

/// `a` against `b` with the relation that holds between them as printed:
/// `QR 0.994 > ACQR 0.890`. Values that print alike at 3 decimals but differ
/// get more digits, so that a printed `<` or `>` is never false.
pub(crate) fn vs(la: &str, a: f64, lb: &str, b: f64) -> String {
    let digits = (3..=9)
        .find(|&d| {
            let (x, y) = (format!("{a:.d$}"), format!("{b:.d$}"));
            (x == y) == (a == b)
        })
        .unwrap_or(9);
    let op = if a < b {
        "<"
    } else if a > b {
        ">"
    } else {
        "="
    };
    let side = |l: &str, v: f64| {
        if l.is_empty() {
            format!("{v:.digits$}")
        } else {
            format!("{l} {v:.digits$}")
        }
    };
    format!("{} {op} {}", side(la, a), side(lb, b))
}

fn finding(
    e: &Evidence,
    takeaway: u8,
    id: &'static str,
    beta: Option<BetaSource>,
    claim: &str,
    checks: Vec<Check>,
    empty: &str,
) -> Finding {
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
    let detail = if checks.is_empty() {
        empty.to_string()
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
    Finding {
        id,
        takeaway,
        source: e.source,
        beta,
        claim: claim.into(),
        verdict,
        detail,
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

/// Takeaway 1: even in distribution, QR miscovers more than ACQR; ACQR
/// reaches about the target.
fn takeaway_1(e: &Evidence) -> Vec<Finding> {
    let alice: Vec<&UserEvidence> = runs(e, PublishedMethod::Acqr, BetaSource::Paper)
        .into_iter()
        .filter(|u| u.user == Who::Alice)
        .collect();
    let below: Vec<Check> = alice
        .iter()
        .filter_map(|a| {
            let q = same_user(e, a, PublishedMethod::Qr, BetaSource::Paper)?;
            Some((
                Some(q.coverage < a.coverage),
                format!(
                    "{}: {}",
                    a.setting(),
                    vs("QR", q.coverage, "ACQR", a.coverage)
                ),
            ))
        })
        .collect();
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
            1,
            "T1a",
            None,
            "Takeaway 1: even for an in-distribution user (Alice), the uncalibrated QR covers less than ACQR, on every setting",
            below,
            "no in-distribution runs",
        ),
        finding(
            e,
            1,
            "T1b",
            None,
            "Takeaway 1: ACQR's coverage is near the 0.9 target (within [0.85, 0.95]) on every in-distribution run",
            band,
            "no in-distribution runs",
        ),
    ]
}

fn opt(x: Option<f64>) -> String {
    x.map_or("-".into(), |v| format!("{v:.3}"))
}

/// Takeaway 2: ACQR expands for the out-of-distribution user and contracts
/// for the in-distribution one: Alice flagged less than Bob, with lower
/// lambda_t and higher alpha_t (paper fig. 4).
fn takeaway_2(e: &Evidence, beta: BetaSource) -> Finding {
    let checks = runs(e, PublishedMethod::Acqr, beta)
        .into_iter()
        .filter(|a| a.user == Who::Alice && a.context == Context::LatentPreferences)
        .filter_map(|a| {
            let b = e.users.iter().find(|u| {
                (u.env, u.context, u.method, u.beta) == (a.env, a.context, a.method, beta)
                    && u.user == Who::Bob
            })?;
            let flags = a.fraction_flagged < b.fraction_flagged;
            let lambda = matches!((a.mean_lambda, b.mean_lambda), (Some(x), Some(y)) if x < y);
            let alpha = matches!((a.mean_alpha, b.mean_alpha), (Some(x), Some(y)) if x > y);
            Some((
                Some(flags && lambda && alpha),
                format!(
                    "{}: flagged {:.1}% vs {:.1}%{}, mean lambda_t {} vs {}{}, mean alpha_t {} vs {}{}",
                    a.setting(),
                    100.0 * a.fraction_flagged,
                    100.0 * b.fraction_flagged,
                    if flags { "" } else { " (not fewer)" },
                    opt(a.mean_lambda),
                    opt(b.mean_lambda),
                    if lambda { "" } else { " (not lower)" },
                    opt(a.mean_alpha),
                    opt(b.mean_alpha),
                    if alpha { "" } else { " (not higher)" },
                ),
            ))
        })
        .collect();
    finding(
        e,
        2,
        "T2",
        Some(beta),
        "Takeaway 2: under latent preferences ACQR flags the in-distribution Alice less often than the out-of-distribution Bob, with lower lambda_t and higher alpha_t (Alice vs Bob; the paper shows it on goal reaching, judged here on every latent-preference setting)",
        checks,
        "no Alice/Bob pairs",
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
    let mut low = Vec::new();
    let mut above = Vec::new();
    for goal in Goal::ALL {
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
                low.push((
                    Some(q.coverage < limit),
                    format!("{s} {}: {}", goal.label(), vs("QR", q.coverage, "", limit)),
                ));
            }
            if let Some(a) = scheme(e, s, goal, PublishedMethod::Acqr) {
                above.push((
                    Some(a.coverage > q.coverage),
                    format!(
                        "{s} {}: {}",
                        goal.label(),
                        vs("ACQR", a.coverage, "QR", q.coverage)
                    ),
                ));
            }
        }
    }
    vec![
        finding(
            e,
            3,
            "T3a",
            None,
            "Takeaway 3: QR covers under 10% on H1-H4 to the blue goal (fig. 5) and under 40% on every scheme to the red goal (fig. 11)",
            low,
            "no input-scheme runs",
        ),
        finding(
            e,
            3,
            "T3b",
            None,
            "Takeaway 3: ACQR covers more than QR on every input scheme and goal",
            above,
            "no input-scheme runs",
        ),
    ]
}

/// Takeaway 3 (flags): the monitor flags more as schemes get more
/// out-of-distribution: H* least, H1 below each of H2-H4, H4 most.
fn takeaway_3_flags(e: &Evidence, beta: BetaSource) -> Finding {
    let mut checks = Vec::new();
    for goal in Goal::ALL {
        let f = |s: SchemeKey| {
            scheme(e, s, goal, PublishedMethod::Acqr)
                .and_then(|x| x.flagged.iter().find(|(b, _)| *b == beta).map(|x| x.1))
        };
        let Some(all) = SchemeKey::ALL
            .iter()
            .map(|&s| f(s))
            .collect::<Option<Vec<f64>>>()
        else {
            continue;
        };
        let [hstar, h1, h2, h3, h4] = all[..] else {
            continue;
        };
        let ordered = all[1..].iter().all(|&x| hstar < x)
            && [h2, h3, h4].iter().all(|&x| h1 < x)
            && all.iter().all(|&x| h4 >= x);
        // Nothing flagged on any scheme: no ordering to see at this beta.
        let judged = all.iter().any(|&x| x > 0.0).then_some(ordered);
        checks.push((
            judged,
            format!(
                "{}: flagged H* {:.0}%, H1 {:.0}%, H2 {:.0}%, H3 {:.0}%, H4 {:.0}%",
                goal.label(),
                100.0 * hstar,
                100.0 * h1,
                100.0 * h2,
                100.0 * h3,
                100.0 * h4
            ),
        ));
    }
    finding(
        e,
        3,
        "T3c",
        Some(beta),
        "Takeaway 3: ACQR's monitor flags more as the input scheme gets more out-of-distribution (H* least, H1 below each of H2-H4, H4 most)",
        checks,
        "no input-scheme runs",
    )
}

/// Takeaway 4: the ensemble is sensitive to the domain and without
/// assurance: below target on GridWorld, 100% on cup grasping, both under low
/// control precision (Table II).
/// How the ensemble's members were combined for Takeaway 4.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Combination {
    /// As the paper's code does it (and our paper-exact replay).
    Published,
    /// A per-joint Gaussian mixture of the same members.
    Mixture,
}

fn takeaway_4(e: &Evidence, users: &[UserEvidence], how: Combination) -> Vec<Finding> {
    let ensemble: Vec<&UserEvidence> = users
        .iter()
        .filter(|u| u.method == PublishedMethod::Ensemble && u.beta == BetaSource::Paper)
        .collect();
    let (ids, of_members) = match how {
        Combination::Published => (["T4a", "T4b"], ""),
        Combination::Mixture => (
            ["T4a-mixture", "T4b-mixture"],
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
            .map(|u| format!("{} {} {:.3}", u.setting(), u.user, u.coverage))
            .collect::<Vec<_>>()
    };
    let mut grid: Vec<Check> = of(Env::GridWorld)
        .into_iter()
        .map(|(c, s, u)| {
            (
                Some(c < TARGET),
                format!("{s} {u}: {}", vs("", c, "", TARGET)),
            )
        })
        .collect();
    if !grid.is_empty() {
        let rest = others(Env::GridWorld);
        if !rest.is_empty() {
            grid.push((
                None,
                format!(
                    "outside the claim (not control precision): {}",
                    rest.join(", ")
                ),
            ));
        }
    }
    let cup = of(Env::Cup)
        .into_iter()
        .map(|(c, s, u)| (Some(c >= 1.0), format!("{s} {u}: {}", vs("", c, "", 1.0))))
        .collect();
    vec![
        finding(
            e,
            4,
            ids[0],
            None,
            &format!(
                "Takeaway 4: the ensemble covers below the 0.9 target on GridWorld under low control precision{of_members}"
            ),
            grid,
            "no ensemble runs",
        ),
        finding(
            e,
            4,
            ids[1],
            None,
            &format!(
                "Takeaway 4: the ensemble covers 100% on cup grasping under low control precision (its intervals are uninformatively wide there){of_members}"
            ),
            cup,
            "no ensemble runs",
        ),
    ]
}

/// Takeaway 5: prediction error at flagged steps is significantly above that
/// at unflagged ones (Tables III and V), on every ACQR run.
fn takeaway_5(e: &Evidence, beta: BetaSource) -> Finding {
    let checks = runs(e, PublishedMethod::Acqr, beta)
        .into_iter()
        .map(|r| {
            let who = format!("{} {}", r.setting(), r.user);
            let Some(test) = &r.error_test else {
                return (None, format!("{who}: no test"));
            };
            match (&test.student, &test.welch, test.significant()) {
                (Some(s), Some(w), Some(sig)) => (
                    Some(sig && r.errors.0 > r.errors.1),
                    format!(
                        "{who}: {:.4} vs {:.4}, Student {}, Welch {}",
                        r.errors.0,
                        r.errors.1,
                        s.describe(),
                        w.describe()
                    ),
                ),
                _ => (
                    None,
                    format!(
                        "{who}: {}",
                        test.why_untested().unwrap_or_else(|| "no test".into())
                    ),
                ),
            }
        })
        .collect();
    finding(
        e,
        5,
        "T5",
        Some(beta),
        "Takeaway 5: on every ACQR run, prediction error at flagged steps is significantly above that at unflagged ones (Student's and Welch's t-tests, p < 0.001, one sample per distinct user step)",
        checks,
        "no ACQR runs",
    )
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
        }
    }

    fn significant_test() -> ErrorTest {
        use conformal::TTest;
        let t = |df| TTest {
            statistic: 20.0,
            df,
            pvalue: 1e-40,
        };
        let r = crate::error_test::ReplicateTest::of(&[t(754.0)]);
        ErrorTest {
            distinct_steps: 756,
            n_networks: 1,
            n_untested: 0,
            max_flagged_steps: 10,
            student: r,
            welch: crate::error_test::ReplicateTest::of(&[t(300.0)]),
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
            ["T1a", "T1b", "T2", "T3a", "T3b", "T3c", "T4a", "T4b", "T5"]
        );
        for x in &f {
            assert_eq!(x.verdict, Verdict::Holds, "{x:?}");
            assert!(!x.detail.is_empty());
        }
        assert_eq!(by_id(&f, "T3c").takeaway, 3);
        assert!(by_id(&f, "T5").detail.contains("Welch t(300)"));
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
        assert_eq!(by_id(&f, "T1a").verdict, Verdict::DoesNotHold);
        // The failing row prints the relation that is true, and the count.
        let d = &by_id(&f, "T1a").detail;
        assert!(
            d.contains("FAILS goal/control_prec: QR 0.990 > ACQR 0.910"),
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
        let t2 = by_id(&findings(&[e]), "T2").clone();
        assert!(
            t2.verdict == Verdict::DoesNotHold && t2.detail.contains("(not lower)"),
            "{}",
            t2.detail
        );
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
        let t5 = by_id(&findings(&[e]), "T5").clone();
        assert_eq!(t5.verdict, Verdict::Holds, "{}", t5.detail);
        assert!(
            t5.detail
                .starts_with("6 of 6 judged rows support it, 3 cannot be judged"),
            "{}",
            t5.detail
        );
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
    fn printed_inequalities_are_true() {
        assert_eq!(vs("QR", 0.994, "ACQR", 0.89), "QR 0.994 > ACQR 0.890");
        assert_eq!(vs("", 0.9, "", 0.9), "0.900 = 0.900");
        // Alike at 3 decimals but not equal: more digits.
        assert_eq!(vs("a", 0.90001, "b", 0.9), "a 0.90001 > b 0.90000");
        assert_eq!(vs("", 0.0999, "", 0.1), "0.0999 < 0.1000");
    }

    #[test]
    fn beta_dependent_claims_are_judged_at_each_beta() {
        let mut e = good();
        e.betas = BetaSource::ALL.to_vec();
        let f = findings(&[e]);
        let t2: Vec<_> = f.iter().filter(|x| x.id == "T2").map(|x| x.beta).collect();
        assert_eq!(t2, [Some(BetaSource::Paper), Some(BetaSource::Derived)]);
        assert_eq!(by_id(&f, "T1a").beta, None);
        // No derived-beta runs in this evidence: those claims have nothing to judge.
        let t5d = f
            .iter()
            .find(|x| x.id == "T5" && x.beta == Some(BetaSource::Derived))
            .unwrap();
        assert!(t5d.verdict == Verdict::CannotBeJudged && t5d.detail == "no ACQR runs");
    }
}
