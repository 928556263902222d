//! Leave one scheme out: persistent-pid's defaults (learning rate, window,
//! log-scores, scorecaster) were chosen after seeing the authors' human
//! labels, so its number on those labels is in-sample. Here the settings are
//! chosen on three of H1-H4 (both goals) and scored on the fourth, beside the
//! in-sample number of the defaults on the same scheme.

use std::path::Path;

use anyhow::Result;
use conformal::{MethodSpec, QuantileTrackerParams, ValidMethodSpec};
use serde::Serialize;

use crate::compare::{CompareMetrics, CompareRow, compare, paper_compare_runs};
use crate::keys::SchemeKey;
use crate::reproduce::progress::Progress;

/// One candidate setting of persistent-pid.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PidSetting {
    /// Relative learning rate.
    pub lr: f64,
    /// Scores whose range scales it.
    pub lr_window: usize,
    /// Track log-scores.
    pub log_scores: bool,
    /// The naive scorecaster.
    pub scorecaster: bool,
}

impl PidSetting {
    fn spec(self) -> Result<ValidMethodSpec> {
        Ok(MethodSpec::PersistentPid(
            QuantileTrackerParams::new()
                .lr(self.lr)
                .lr_window(self.lr_window)
                .log_scores(self.log_scores)
                .scorecaster(self.scorecaster),
        )
        .check()?)
    }

    /// The defaults (`QuantileTrackerParams::new()`).
    fn is_default(self) -> bool {
        let d = QuantileTrackerParams::new();
        self.spec().ok() == MethodSpec::PersistentPid(d).check().ok()
    }
}

impl std::fmt::Display for PidSetting {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "lr {} window {}{}{}",
            self.lr,
            self.lr_window,
            if self.log_scores { ", log-scores" } else { "" },
            if self.scorecaster {
                ", scorecaster"
            } else {
                ""
            }
        )
    }
}

/// The candidates: the grid the defaults were picked from.
fn candidates() -> Vec<PidSetting> {
    let mut out = Vec::new();
    for lr in [0.03, 0.05, 0.1, 0.2] {
        for lr_window in [100, 300] {
            for log_scores in [true, false] {
                for scorecaster in [true, false] {
                    out.push(PidSetting {
                        lr,
                        lr_window,
                        log_scores,
                        scorecaster,
                    });
                }
            }
        }
    }
    out
}

/// One held-out scheme.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LosoRow {
    /// The scheme scored.
    pub scheme: SchemeKey,
    /// The setting chosen on the other three.
    pub chosen: PidSetting,
    /// Its coverage on the other three (what chose it).
    pub training_coverage: f64,
    /// Its numbers on the held-out scheme.
    pub held_out: CompareMetrics,
    /// The defaults' numbers on the held-out scheme (in-sample).
    pub in_sample: CompareMetrics,
}

/// The evaluation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Loso {
    /// Candidate settings tried.
    pub n_candidates: usize,
    /// Per held-out scheme.
    pub rows: Vec<LosoRow>,
    /// Held-out numbers pooled over the four.
    pub pooled_held_out: Option<CompareMetrics>,
    /// The defaults pooled over the four (in-sample).
    pub pooled_in_sample: Option<CompareMetrics>,
}

/// How far from the target a choice is: |coverage - 0.9|, then the width.
fn loss(m: &CompareMetrics) -> (f64, f64) {
    ((m.coverage - 0.9).abs(), m.mean_interval_size)
}

/// Runs the evaluation on the authors' human labels under `root`.
pub(crate) fn leave_one_scheme_out(root: &Path, progress: &mut dyn Progress) -> Result<Loso> {
    let runs: Vec<_> = paper_compare_runs(root)
        .into_iter()
        .filter(|r| r.key.scheme().is_some_and(|s| !s.in_distribution()))
        .collect();
    let grid = candidates();
    progress.start("leave one scheme out (persistent-pid)", grid.len() as u64);
    let mut results: Vec<(PidSetting, Vec<CompareRow>)> = Vec::with_capacity(grid.len());
    for c in &grid {
        results.push((*c, compare(&runs, &[c.spec()?])?));
        progress.advance(1, &c.to_string());
    }
    progress.finish();
    let pooled = |rows: &[CompareRow], keep: &dyn Fn(SchemeKey) -> bool| {
        CompareMetrics::pooled(
            rows.iter()
                .filter(|r| r.key.scheme().is_some_and(keep))
                .map(|r| &r.metrics),
        )
    };
    let default = results.iter().find(|(c, _)| c.is_default());
    let mut rows = Vec::new();
    for held in SchemeKey::ALL.into_iter().filter(|s| !s.in_distribution()) {
        let best = results
            .iter()
            .filter_map(|(c, r)| Some((*c, pooled(r, &|s| s != held)?, r)))
            .min_by(|a, b| {
                loss(&a.1)
                    .partial_cmp(&loss(&b.1))
                    .unwrap_or(std::cmp::Ordering::Equal)
            });
        let (Some((chosen, train, rows_of)), Some((_, default_rows))) = (best, default) else {
            continue;
        };
        let (Some(held_out), Some(in_sample)) = (
            pooled(rows_of, &|s| s == held),
            pooled(default_rows, &|s| s == held),
        ) else {
            continue;
        };
        rows.push(LosoRow {
            scheme: held,
            chosen,
            training_coverage: train.coverage,
            held_out,
            in_sample,
        });
    }
    Ok(Loso {
        n_candidates: grid.len(),
        pooled_held_out: CompareMetrics::pooled(rows.iter().map(|r| &r.held_out)),
        pooled_in_sample: CompareMetrics::pooled(rows.iter().map(|r| &r.in_sample)),
        rows,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_grid_holds_the_defaults_once() {
        let grid = candidates();
        assert_eq!(grid.len(), 32);
        assert_eq!(grid.iter().filter(|c| c.is_default()).count(), 1);
    }
}
