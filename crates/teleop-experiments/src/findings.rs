//! The paper's findings, checked on a reproduction's runs.

use conformal::MethodKind;
use serde::Serialize;

use crate::keys::{Context, Who};
use crate::reproduce::RunResult;

/// A finding of the paper, checked on this run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Finding {
    /// What is claimed.
    pub claim: String,
    /// Whether it held.
    pub holds: bool,
    /// The numbers behind it.
    pub detail: String,
}

/// The paper's ACQR (its published loop) on the simulators.
const ACQR: MethodKind = MethodKind::AcqrPaper;
/// The paper's QR baseline.
const QR: MethodKind = MethodKind::QrPaper;

fn find<'a>(runs: &'a [RunResult], of: &RunResult, method: MethodKind) -> Option<&'a RunResult> {
    runs.iter().find(|r| {
        r.env == of.env && r.context == of.context && r.user == of.user && r.method == method
    })
}

/// Checks the paper's findings on `runs`: ACQR's coverage band on the
/// in-distribution user, QR below ACQR under latent preferences, and larger
/// prediction error at flagged steps. A finding with no run to judge it on
/// does not hold.
pub fn findings(runs: &[RunResult]) -> Vec<Finding> {
    let mut out = Vec::new();
    // 1. ACQR reaches about the target on in-distribution users.
    let alice: Vec<&RunResult> = runs
        .iter()
        .filter(|r| r.user == Who::Alice && r.method == ACQR)
        .collect();
    let in_band = alice
        .iter()
        .all(|r| (0.85..=0.95).contains(&r.report.summary.coverage));
    out.push(Finding {
        claim: "ACQR coverage is within [0.85, 0.95] on every in-distribution (Alice) run".into(),
        holds: in_band && !alice.is_empty(),
        detail: alice
            .iter()
            .map(|r| format!("{} {:.3}", r.setting(), r.report.summary.coverage))
            .collect::<Vec<_>>()
            .join(", "),
    });
    // 2. QR miscovers more than ACQR under latent preferences.
    let mut pairs = Vec::new();
    let mut holds = true;
    for r in runs
        .iter()
        .filter(|r| r.context == Context::LatentPreferences && r.method == ACQR)
    {
        if let Some(q) = find(runs, r, QR) {
            let (qc, ac) = (q.report.summary.coverage, r.report.summary.coverage);
            holds &= qc < ac;
            pairs.push(format!(
                "{} {}: QR {qc:.3} vs ACQR {ac:.3}",
                r.setting(),
                r.user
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
    for r in runs.iter().filter(|r| r.method == ACQR) {
        let s = &r.report.summary;
        let (u, c) = (
            s.mean_prediction_error_at_uncertain_states,
            s.mean_prediction_error_at_certain_states,
        );
        if u.is_finite() && c.is_finite() {
            holds &= u > c;
            detail.push(format!("{} {}: {:.4} vs {:.4}", r.setting(), r.user, u, c));
        }
    }
    out.push(Finding {
        claim: "prediction error at flagged steps is above that at unflagged ones (ACQR)".into(),
        holds: holds && !detail.is_empty(),
        detail: detail.join("; "),
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::keys::Env;
    use crate::testing::run;

    #[test]
    fn all_three_hold_on_runs_built_to_satisfy_them() {
        let runs = vec![
            run(
                Env::Goal,
                Context::LatentPreferences,
                Who::Alice,
                ACQR,
                0.91,
                (0.02, 0.01),
            ),
            run(
                Env::Goal,
                Context::LatentPreferences,
                Who::Alice,
                QR,
                0.80,
                (0.03, 0.01),
            ),
            run(
                Env::Goal,
                Context::LatentPreferences,
                Who::Bob,
                ACQR,
                0.88,
                (0.02, 0.01),
            ),
            run(
                Env::Goal,
                Context::LatentPreferences,
                Who::Bob,
                QR,
                0.70,
                (0.02, 0.01),
            ),
            run(
                Env::Cup,
                Context::ControlPrecision,
                Who::Alice,
                ACQR,
                0.93,
                (f64::NAN, 0.01),
            ),
        ];
        let f = findings(&runs);
        assert_eq!(f.len(), 3);
        assert!(f.iter().all(|f| f.holds), "{f:?}");
        assert_eq!(
            f[0].detail, "goal/latent_prefs 0.910, cup/control_prec 0.930",
            "only the in-distribution ACQR runs"
        );
        assert_eq!(
            f[1].detail,
            "goal/latent_prefs alice: QR 0.800 vs ACQR 0.910; goal/latent_prefs bob: QR 0.700 vs ACQR 0.880"
        );
        assert!(
            !f[2].detail.contains("cup"),
            "a run without flagged steps is not judged: {}",
            f[2].detail
        );
    }

    #[test]
    fn each_fails_when_its_claim_is_broken() {
        let broken = vec![
            run(
                Env::Goal,
                Context::LatentPreferences,
                Who::Alice,
                ACQR,
                0.97,
                (0.01, 0.02),
            ),
            run(
                Env::Goal,
                Context::LatentPreferences,
                Who::Alice,
                QR,
                0.98,
                (0.01, 0.02),
            ),
        ];
        assert!(findings(&broken).iter().all(|f| !f.holds));
        // Nothing to judge on is not a pass.
        assert!(findings(&[]).iter().all(|f| !f.holds));
        // Other methods (our exact ACQR) do not enter the paper's findings.
        let exact = vec![run(
            Env::Goal,
            Context::LatentPreferences,
            Who::Alice,
            MethodKind::Acqr,
            0.9,
            (0.02, 0.01),
        )];
        assert!(findings(&exact).iter().all(|f| !f.holds));
    }
}
