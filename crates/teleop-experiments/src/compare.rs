//! Side-by-side comparison of calibration methods on recorded runs: the
//! published Alice/Bob runs and the human-annotation trajectories.

use std::path::{Path, PathBuf};
use teleop_model::AnyPredictor;

use anyhow::{Context, Result, bail};
use conformal::{MethodKind, RunSummary, ScoreFunction, ValidMethodSpec};
use serde::Serialize;
use teleop_data::Transitions;
use teleop_model::QuantileController;
use teleop_session::SessionSettings;

use crate::keys::{Goal, RunKey, SchemeKey};
use crate::paper_data::{PublishedMethod, published_runs};
use crate::replay::{ReplayOptions, model_scores, replay};

/// The goal-reaching latent-preference model used for the human annotations.
pub const HUMAN_MODEL: &str = "models/7dof_goal_latent_prefs_acqr/epoch_final.safetensors";
/// The held-out data whose scores warm-start the persistent methods on the
/// human annotations: another user's (Alice's) calibration trajectories of
/// the same model.
pub const HUMAN_WARM_START: &str = "goal7dof/latent_prefs/calib_alice.csv";

/// The authors' human-annotation trajectory of `scheme` on `goal`, under `root`.
pub fn human_annotation(root: &Path, scheme: SchemeKey, goal: Goal) -> PathBuf {
    root.join(format!("human_annotations/{scheme}_{}.csv", goal.label()))
}

/// The threshold beta the paper uses on the human annotations per goal.
pub fn human_beta(goal: Goal) -> f64 {
    match goal {
        Goal::Blue => 0.2,
        Goal::Red => 0.4,
    }
}

/// Where the warm-start scores of a run come from: the run's own model
/// scored on another file.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WarmStartSource {
    /// Transitions CSV.
    pub data: PathBuf,
    /// Rows kept (`group` column), if filtered.
    pub group: Option<String>,
}

/// One recorded run to replay with every method.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CompareRun {
    /// Which run (its label is `key.to_string()`).
    pub key: RunKey,
    /// Model weights (one quantile controller).
    pub models: Vec<PathBuf>,
    /// Transitions CSV.
    pub data: PathBuf,
    /// Rows kept (`group` column), if filtered.
    pub group: Option<String>,
    /// Monitor threshold.
    pub beta: f64,
    /// Warm start of the persistent methods, if any.
    pub warm_start: Option<WarmStartSource>,
}

/// The methods compared (the method table's `compared` column, in its order:
/// the published ACQR loop, the QR baseline, then every calibrating method
/// with exact semantics), all with default parameters.
pub fn compared_methods() -> Vec<ValidMethodSpec> {
    MethodKind::compared()
        .filter_map(|k| k.spec().check().ok())
        .collect()
}

/// What one method did on one run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CompareRow {
    /// Which run.
    #[serde(flatten)]
    pub key: RunKey,
    /// The method.
    pub method: MethodKind,
    /// Trajectories replayed.
    pub n_trajectories: u64,
    /// What the method did.
    #[serde(flatten)]
    pub metrics: CompareMetrics,
}

/// What a method did over some steps (one run, or several pooled).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CompareMetrics {
    /// Steps.
    pub n_steps: u64,
    /// Pooled coverage.
    pub coverage: f64,
    /// Mean interval size over bounded steps.
    pub mean_interval_size: f64,
    /// Longest run of consecutive misses within a trajectory (of any run pooled).
    pub longest_miss_streak: u64,
    /// Fraction of steps flagged (`U > beta`; unbounded steps are flagged).
    pub fraction_flagged: f64,
    /// Fraction of steps whose interval was unbounded.
    pub fraction_unbounded: f64,
    /// Steps whose interval was unbounded.
    pub n_unbounded: u64,
    /// Coverage of each trajectory (not written to results.json; the
    /// report shows its distribution).
    #[serde(skip)]
    pub trajectory_coverage: Vec<f64>,
}

impl CompareMetrics {
    /// A replay's metrics.
    pub fn of(r: &RunSummary) -> Self {
        let n = r.n_steps as f64;
        Self {
            n_steps: r.n_steps,
            coverage: r.coverage,
            mean_interval_size: r.mean_interval_size,
            longest_miss_streak: r.longest_miss_streak,
            fraction_flagged: r.n_flagged as f64 / n,
            fraction_unbounded: r.n_unbounded as f64 / n,
            n_unbounded: r.n_unbounded,
            trajectory_coverage: r.trajectory_coverage.clone(),
        }
    }

    /// Several runs' metrics pooled: coverage and the flagged fraction
    /// weighted by steps, the interval size by bounded steps; `None` for none.
    pub fn pooled<'a>(runs: impl IntoIterator<Item = &'a CompareMetrics>) -> Option<Self> {
        let runs: Vec<&CompareMetrics> = runs.into_iter().collect();
        if runs.is_empty() {
            return None;
        }
        let n: u64 = runs.iter().map(|r| r.n_steps).sum();
        let nf = n as f64;
        let covered: f64 = runs.iter().map(|r| r.coverage * r.n_steps as f64).sum();
        let flagged: f64 = runs
            .iter()
            .map(|r| r.fraction_flagged * r.n_steps as f64)
            .sum();
        let n_unbounded: u64 = runs.iter().map(|r| r.n_unbounded).sum();
        let bounded = |r: &CompareMetrics| (r.n_steps - r.n_unbounded) as f64;
        let nb: f64 = runs.iter().map(|r| bounded(r)).sum();
        let width: f64 = runs
            .iter()
            .filter(|r| r.n_steps > r.n_unbounded)
            .map(|r| r.mean_interval_size * bounded(r))
            .sum();
        Some(Self {
            n_steps: n,
            coverage: covered / nf,
            mean_interval_size: if nb > 0.0 { width / nb } else { f64::NAN },
            longest_miss_streak: runs
                .iter()
                .map(|r| r.longest_miss_streak)
                .max()
                .unwrap_or(0),
            fraction_flagged: flagged / nf,
            fraction_unbounded: n_unbounded as f64 / nf,
            n_unbounded,
            trajectory_coverage: runs
                .iter()
                .flat_map(|r| r.trajectory_coverage.iter().copied())
                .collect(),
        })
    }
}

/// Rows pooled over several runs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PooledRow {
    /// The method.
    pub method: MethodKind,
    /// Runs pooled.
    pub n_runs: usize,
    /// What the method did over them.
    #[serde(flatten)]
    pub metrics: CompareMetrics,
}

/// Pools the rows of `method` that `keep` accepts; `None` if there are none.
pub fn pool(
    rows: &[CompareRow],
    method: MethodKind,
    keep: impl Fn(&CompareRow) -> bool,
) -> Option<PooledRow> {
    let rows: Vec<&CompareRow> = rows
        .iter()
        .filter(|r| r.method == method && keep(r))
        .collect();
    Some(PooledRow {
        method,
        n_runs: rows.len(),
        metrics: CompareMetrics::pooled(rows.iter().map(|r| &r.metrics))?,
    })
}

pub(crate) fn read_data(path: &Path, group: Option<&str>) -> Result<Transitions> {
    let mut data =
        Transitions::read_csv(path).with_context(|| format!("reading {}", path.display()))?;
    if let Some(g) = group {
        data = data.filter_id("group", g)?;
    }
    Ok(data)
}

/// Replays every run with every method (beta and warm start per run).
///
/// Every run starts from a fresh calibrator; the persistent methods then
/// keep their state across the run's trajectories (one file = one user),
/// so only the first trajectory of a file starts cold, and not even that one
/// when the run has a warm start.
pub fn compare(runs: &[CompareRun], methods: &[ValidMethodSpec]) -> Result<Vec<CompareRow>> {
    let mut rows = Vec::with_capacity(runs.len() * methods.len());
    for run in runs {
        let [model_path] = run.models.as_slice() else {
            bail!(
                "{}: the comparison needs exactly one quantile model",
                run.key
            );
        };
        let net = QuantileController::load(model_path)
            .with_context(|| format!("loading {}", model_path.display()))?;
        let data = read_data(&run.data, run.group.as_deref())?;
        let warm = match &run.warm_start {
            Some(w) => {
                let held_out = read_data(&w.data, w.group.as_deref())?;
                model_scores(&net, &held_out, ScoreFunction::default())?
            }
            None => Vec::new(),
        };
        let model = AnyPredictor::from(net);
        for m in methods {
            let settings = SessionSettings::new()
                .method(m.clone().into())
                .beta(run.beta)
                .check()?;
            let opts = ReplayOptions {
                warm_start: if m.is_persistent() {
                    warm.clone()
                } else {
                    Vec::new()
                },
                ..ReplayOptions::new(settings)
            };
            let r = replay(&model, &data, &opts)
                .with_context(|| format!("{}: replaying {}", run.key, m.name()))?
                .report
                .summary;
            rows.push(CompareRow {
                key: run.key,
                method: m.kind(),
                n_trajectories: r.n_trajectories,
                metrics: CompareMetrics::of(&r),
            });
        }
    }
    Ok(rows)
}

/// The comparison runs on the authors' data under `root`: every published
/// ACQR run (the quantile model of each setting, the published betas and
/// groups, no warm start: the persistent methods carry their state across
/// the file's trajectories), then the ten human-annotation trajectories with
/// the goal-reaching latent-preference model ([`HUMAN_MODEL`]), beta 0.2 on
/// the blue goal and 0.4 on the red, warm-started from the model's scores on
/// Alice's calibration data ([`HUMAN_WARM_START`]).
pub fn paper_compare_runs(root: &Path) -> Vec<CompareRun> {
    let mut runs = Vec::new();
    for run in published_runs()
        .into_iter()
        .filter(|r| r.method == PublishedMethod::Acqr)
    {
        runs.push(CompareRun {
            key: run.key(),
            models: run.model_files(root),
            data: root.join(&run.data),
            group: run.group.map(str::to_string),
            beta: run.beta,
            warm_start: None,
        });
    }
    for goal in Goal::ALL {
        for scheme in SchemeKey::ALL {
            runs.push(CompareRun {
                key: RunKey::HumanLabels { scheme, goal },
                models: vec![root.join(HUMAN_MODEL)],
                data: human_annotation(root, scheme, goal),
                group: None,
                beta: human_beta(goal),
                warm_start: Some(WarmStartSource {
                    data: root.join(HUMAN_WARM_START),
                    group: None,
                }),
            });
        }
    }
    runs
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(method: MethodKind, n: u64, cov: f64, width: f64, unb: u64) -> CompareRow {
        CompareRow {
            key: RunKey::HumanLabels {
                scheme: SchemeKey::H1,
                goal: Goal::Blue,
            },
            method,
            n_trajectories: 1,
            metrics: CompareMetrics {
                n_steps: n,
                coverage: cov,
                mean_interval_size: width,
                longest_miss_streak: 2,
                fraction_flagged: 0.5,
                fraction_unbounded: unb as f64 / n as f64,
                n_unbounded: unb,
                trajectory_coverage: vec![cov],
            },
        }
    }

    #[test]
    fn pooling_weights_by_steps_and_bounded_steps() {
        let (a, b) = (MethodKind::Acqr, MethodKind::Pid);
        let rows = [
            row(a, 100, 0.9, 1.0, 0),
            row(a, 50, 0.6, 4.0, 10),
            row(b, 10, 0.0, 9.0, 0),
        ];
        let p = pool(&rows, a, |_| true).unwrap().metrics;
        assert_eq!(p.n_steps, 150);
        assert!((p.coverage - 0.8).abs() < 1e-12);
        // (100 * 1 + 40 * 4) / 140
        assert!((p.mean_interval_size - 260.0 / 140.0).abs() < 1e-12);
        assert_eq!(p.n_unbounded, 10);
        assert!(pool(&rows, MethodKind::Dtaci, |_| true).is_none());
    }

    #[test]
    fn paper_runs_cover_published_acqr_and_human_annotations() {
        let runs = paper_compare_runs(Path::new("/data"));
        assert_eq!(runs.iter().filter(|r| !r.key.is_human()).count(), 9);
        assert_eq!(runs.iter().filter(|r| r.key.is_human()).count(), 10);
        let h = runs
            .iter()
            .find(|r| r.key.to_string() == "human/h2/red")
            .unwrap();
        assert_eq!(h.beta, 0.4);
        assert!(h.warm_start.is_some());
        assert!(
            runs.iter()
                .any(|r| r.key.to_string() == "cup/latent_prefs/bob"
                    && r.group.as_deref() == Some("009"))
        );
    }
}
