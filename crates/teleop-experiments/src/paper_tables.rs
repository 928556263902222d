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

/// A number as the paper prints it: its value and its text, so the report
/// shows it to the paper's own digits (`1.0`, `0.0725`, `<0.001`, never
/// `1.000` or `0.000`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct PaperNumber {
    /// The value (for a bound such as `<0.001`, the bound).
    pub value: f64,
    /// The text printed.
    text: String,
}

impl PaperNumber {
    /// Whether the paper prints a bound (`<0.001`) rather than a value.
    pub fn is_bound(&self) -> bool {
        self.text.starts_with('<')
    }
}

impl TryFrom<String> for PaperNumber {
    type Error = String;

    fn try_from(text: String) -> std::result::Result<Self, String> {
        let digits = text.strip_prefix('<').unwrap_or(&text);
        let value: f64 = digits
            .parse()
            .map_err(|e| format!("{text:?} is not a number as the paper prints one: {e}"))?;
        if !value.is_finite() {
            return Err(format!("{text:?} is not finite"));
        }
        Ok(Self { value, text })
    }
}

impl From<PaperNumber> for String {
    fn from(n: PaperNumber) -> String {
        n.text
    }
}

impl std::fmt::Display for PaperNumber {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.text)
    }
}

/// The paper's coverage and interval length for one cell of its tables.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PaperCell {
    /// Coverage.
    pub coverage: PaperNumber,
    /// Interval length (for the ensemble: its reported 1-sigma half-width).
    pub length: PaperNumber,
}

/// One row of the paper's prediction-error tables.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PaperErrorRow {
    /// The beta the paper prints (its GridWorld rows print 1 where the runs
    /// used 1.5 under latent preferences).
    pub beta: PaperNumber,
    /// Mean (std) error at uncertain inputs.
    pub uncertain: (PaperNumber, PaperNumber),
    /// Mean (std) error at certain inputs.
    pub certain: (PaperNumber, PaperNumber),
    /// t statistic.
    pub t: PaperNumber,
    /// Its degrees of freedom.
    pub df: PaperNumber,
    /// The p-value as printed.
    pub p: PaperNumber,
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
    pub seconds_per_query: PaperNumber,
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
        .map(|c| c.cell.clone()))
}

/// The paper's prediction-error row for `user` in `env` under `context`.
pub fn paper_error_row(env: Env, context: Context, user: Who) -> Result<Option<PaperErrorRow>> {
    Ok(tables()?
        .prediction_error
        .iter()
        .find(|r| r.env == env && r.context == context && r.user == user)
        .map(|r| r.row.clone()))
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
            .map(|c| (c.operator.as_str(), c.seconds_per_query.value))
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
        assert_eq!((c.coverage.value, c.length.value), (0.919, 0.018));
        let e = paper_error_row(Env::GridWorld, Context::LatentPreferences, Who::Alice)
            .unwrap()
            .unwrap();
        assert_eq!((e.t.value, e.df.value), (19.18, 754.0));
        // The paper's digits: its "<0.001" stays a bound, its "0.0725" four digits.
        assert!(e.uncertain.1.is_bound() && e.uncertain.1.to_string() == "<0.001");
        assert_eq!(e.certain.0.to_string(), "0.0725");
        assert_eq!(e.beta.to_string(), "1.0");
        let ens = paper_coverage_cell(
            Env::Cup,
            Context::ControlPrecision,
            Who::Alice,
            PublishedMethod::Ensemble,
        )
        .unwrap()
        .unwrap();
        assert_eq!(ens.coverage.to_string(), "1.0");
        assert!(PaperNumber::try_from("x1".to_string()).is_err());
        assert!(PaperNumber::try_from("inf".to_string()).is_err());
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
