//! Hand-built results for unit tests of the findings and the report.

use conformal::{MethodKind, RunSummary};
use teleop_model::{Engine, PredictorInfo, PredictorKind};

use crate::error_test::ErrorTest;
use crate::keys::{Context, Env, Who};
use crate::replay::ReplayReport;
use crate::results::{BetaSource, RunResult};

/// A run with `coverage` and the mean prediction error at flagged and
/// unflagged steps `errors`; the ensemble predictor for `qr`, as reproduce
/// runs it.
pub(crate) fn run(
    env: Env,
    context: Context,
    user: Who,
    method: MethodKind,
    coverage: f64,
    errors: (f64, f64),
) -> RunResult {
    let (engine, kind) = if method == MethodKind::Qr {
        (Engine::Ensemble, PredictorKind::Ensemble)
    } else {
        (Engine::PaperNetwork, PredictorKind::Quantile)
    };
    let predictor = PredictorInfo {
        engine,
        kind,
        state_dim: 7,
        input_dim: 2,
        action_dim: 7,
    };
    RunResult {
        env,
        context,
        user,
        method,
        beta_source: BetaSource::Paper,
        error_test: ErrorTest::of(&[]),
        per_network: Vec::new(),
        report: ReplayReport {
            method: method.name(),
            predictor,
            paper_exact: method.is_paper(),
            score: conformal::ScoreFunction::default(),
            beta: 0.05,
            summary: RunSummary {
                n_steps: 100,
                n_trajectories: 2,
                coverage,
                mean_interval_size: 0.02,
                std_interval_size: 0.01,
                n_unbounded: 0,
                n_flagged: 10,
                longest_miss_streak: 3,
                miscoverage_gap: ((1.0 - coverage) - 0.1f64).abs(),
                aci_bound: None,
                mean_prediction_error_at_uncertain_states: errors.0,
                mean_prediction_error_at_certain_states: errors.1,
                std_prediction_error_at_uncertain_states: 0.001,
                std_prediction_error_at_certain_states: 0.001,
                ttest: None,
                welch_ttest: None,
                mean_alpha: Some(0.1),
                mean_lambda: Some(1.0),
                trajectory_coverage: vec![coverage, coverage],
            },
            n_crossed_quantiles: 0,
            adaptation: None,
            query: "always".into(),
            labels: 100,
        },
        paper: None,
    }
}
