//! Experiments on conformalized teleoperation: replays of recorded
//! transitions through a controller and a calibrator, and the authors'
//! published runs to check them against.
//!
//! - [`replay`] runs a [`teleop_model::AnyPredictor`] over a [`teleop_data::Transitions`]
//!   table with [`ReplayOptions`] and returns a [`ReplayReport`] and a trace.
//! - [`published_runs`] lists every run whose metrics the authors published;
//!   [`read_published`] reads those metrics.
//! - [`reproduce`] runs every experiment of the paper on the simulators (and
//!   on the authors' data when present); [`write_report`] writes its
//!   `report.html`, `report.md`, `results.json` and figures.
//! - [`compare`] replays recorded runs with every calibration method side by
//!   side ([`paper_compare_runs`] lists the authors' runs) and [`pool`]s them.
//! - [`measure_live_default`] picks the method a live session starts with
//!   (the web UI's default) from cold-start replays of ours and the authors' runs.
#![deny(missing_docs)]

mod compare;
mod data_notes;
mod distinct;
mod error_test;
mod fewer_labels;
mod figure_claims;
mod figures;
mod findings;
mod keys;
mod live_default;
mod order_stats;
mod paper_data;
mod paper_tables;
mod replay;
mod report;
mod reproduce;
mod results;
#[cfg(test)]
mod testing;

pub use compare::{
    CompareMetrics, CompareRow, CompareRun, HUMAN_MODEL, HUMAN_WARM_START, PooledRow,
    WarmStartSource, compare, compared_methods, human_annotation, human_beta, paper_compare_runs,
    pool,
};
pub use data_notes::{DataNotes, OVERLAP_NOTED, Recording, SharedRows, data_notes};
pub use error_test::{
    ErrorTest, Moments, ReplicateTest, SIGNIFICANT_P, StepErrors, StepTests, format_p,
};
pub use fewer_labels::{
    BUDGETS, FewerLabels, FewerLabelsRow, LABEL_SEEDS, LabelTargets, PooledLabels, Spread,
    TARGET_POLICY,
};
pub use figure_claims::FigureClaim;
pub use figures::{Figure, FigureGroup};
pub use findings::{
    ALPHA_TOLERANCE, COVERAGE_TOLERANCE, Evidence, FLAGGED_TOLERANCE, LAMBDA_TOLERANCE,
    PAPER_INCONSISTENCIES, SchemeEvidence, TAKEAWAYS, TRAJECTORY_P, Takeaway, UserEvidence,
    findings,
};
pub use keys::{Context, DataSource, Env, Goal, RunKey, SchemeKey, Who, setting_label};
pub use live_default::{
    COVERAGE_SLACK, HeldOutChoice, LiveDefault, LiveDefaultRow, STARTUP_STEPS,
    candidates as live_candidates, measure as measure_live_default,
};
pub use order_stats::{median, quantile};
pub use paper_data::{
    DEFAULT_PAPER_DATA, PAPER_DATA_ENV, PaperData, PaperDataOrigin, PublishedMethod,
    PublishedMetrics, PublishedRun, WeightFormat, describe_paper_data, locate_paper_data,
    published_runs, read_published,
};
pub use paper_tables::{PaperCell, PaperErrorRow, paper_coverage_cell, paper_error_row};
pub use replay::{
    ReplayOptions, ReplayOutcome, ReplayReport, TraceRow, load_options_from, load_replay_model,
    model_scores, needs_split, replay, replay_pooled, replay_settings, write_json, write_trace,
};
pub use report::{
    PAPER_TABLES, REPLAY_SECTIONS, ReplayAbout, summary, write_replay_report, write_report,
};
pub use reproduce::{
    AdaptationResults, AdaptedUser, ArmResult, JoystickMapSummary, Loso, LosoRow, NoProgress,
    PidSetting, Progress, QueryArm, ReproduceOptions, reproduce,
};
pub use results::{
    BetaSource, ConformanceRow, DERIVED_BETA_QUANTILE, DerivedBeta, Finding, NetworkSummary,
    Results, RunResult, SchemeResult, Scope, Verdict,
};
