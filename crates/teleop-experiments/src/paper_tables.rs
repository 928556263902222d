//! The values printed in the paper's tables, to show beside ours.
//!
//! The numbers live in `paper_tables.json` beside this file (transcribed from
//! the paper; its `_source` says from which tables). They are reference
//! values for the report, never expected outputs of our code.

use std::sync::OnceLock;

use anyhow::{Context as _, Result};
use serde::{Deserialize, Serialize};

use crate::keys::{Context, Env, Who};
use crate::paper_data::PublishedMethod;

/// The paper's coverage and interval length for one cell of its tables.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PaperCell {
    /// Coverage.
    pub coverage: f64,
    /// Interval length (for the ensemble: its reported 1-sigma half-width).
    pub length: f64,
}

/// One row of the paper's prediction-error tables.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PaperErrorRow {
    /// The beta the paper prints (its GridWorld rows print 1 where the runs
    /// used 1.5 under latent preferences).
    pub beta: f64,
    /// Mean (std) error at uncertain inputs.
    pub uncertain: (f64, f64),
    /// Mean (std) error at certain inputs.
    pub certain: (f64, f64),
    /// t statistic.
    pub t: f64,
    /// Its degrees of freedom.
    pub df: f64,
}

#[derive(Debug, Deserialize)]
struct CoverageEntry {
    env: Env,
    context: Context,
    user: Who,
    method: PublishedMethod,
    #[serde(flatten)]
    cell: PaperCell,
}

#[derive(Debug, Deserialize)]
struct ErrorEntry {
    env: Env,
    context: Context,
    user: Who,
    #[serde(flatten)]
    row: PaperErrorRow,
}

/// One row of the paper's Labeling Cost table (Table VI).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PaperLabelingCost {
    /// The human operator (`h2`..`h4`).
    pub operator: String,
    /// Average query response time, seconds.
    pub seconds_per_query: f64,
}

#[derive(Debug, Deserialize)]
struct PaperTables {
    coverage: Vec<CoverageEntry>,
    prediction_error: Vec<ErrorEntry>,
    labeling_cost: Vec<PaperLabelingCost>,
}

fn tables() -> Result<&'static PaperTables> {
    static TABLES: OnceLock<std::result::Result<PaperTables, String>> = OnceLock::new();
    TABLES
        .get_or_init(|| {
            serde_json::from_str(include_str!("paper_tables.json")).map_err(|e| e.to_string())
        })
        .as_ref()
        .map_err(|e| anyhow::anyhow!("{e}"))
        .context("parsing the embedded paper_tables.json")
}

/// The paper's coverage-table cell for `method` on `user` in `env` under
/// `context`, if it printed one.
pub fn paper_coverage_cell(
    env: Env,
    context: Context,
    user: Who,
    method: PublishedMethod,
) -> Result<Option<PaperCell>> {
    Ok(tables()?
        .coverage
        .iter()
        .find(|c| c.env == env && c.context == context && c.user == user && c.method == method)
        .map(|c| c.cell))
}

/// The paper's prediction-error row for `user` in `env` under `context`.
pub fn paper_error_row(env: Env, context: Context, user: Who) -> Result<Option<PaperErrorRow>> {
    Ok(tables()?
        .prediction_error
        .iter()
        .find(|r| r.env == env && r.context == context && r.user == user)
        .map(|r| r.row))
}

/// The paper's Labeling Cost table (Table VI), in its order.
pub fn paper_labeling_cost() -> Result<&'static [PaperLabelingCost]> {
    Ok(&tables()?.labeling_cost)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_tables_parse_and_hold_every_cell_of_the_paper() {
        let t = tables().unwrap();
        // 3 environments x (Alice, Bob latent; Alice control) x 3 algorithms.
        assert_eq!(t.coverage.len(), 27);
        assert_eq!(t.prediction_error.len(), 9);
        let cost = paper_labeling_cost().unwrap();
        let ops: Vec<(&str, f64)> = cost
            .iter()
            .map(|c| (c.operator.as_str(), c.seconds_per_query))
            .collect();
        assert_eq!(ops, [("h2", 10.0), ("h3", 8.0), ("h4", 7.0)]);
        let c = paper_coverage_cell(
            Env::Goal,
            Context::LatentPreferences,
            Who::Alice,
            PublishedMethod::Acqr,
        )
        .unwrap()
        .unwrap();
        assert_eq!((c.coverage, c.length), (0.919, 0.018));
        let e = paper_error_row(Env::GridWorld, Context::LatentPreferences, Who::Alice)
            .unwrap()
            .unwrap();
        assert_eq!((e.t, e.df), (19.18, 754.0));
        assert!(
            paper_coverage_cell(
                Env::Goal,
                Context::ControlPrecision,
                Who::Bob,
                PublishedMethod::Qr
            )
            .unwrap()
            .is_none(),
            "the paper has no Bob under low control precision"
        );
    }
}
