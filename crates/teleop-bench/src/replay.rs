//! Replaying every published run end to end: read the data, load the models, replay.

use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};
use serde::Serialize;
use teleop_experiments::{published_runs, read_published, replay};

/// What one end-to-end replay of all published runs did and how long each phase took.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReplayAll {
    /// Runs replayed (27 with the full paper data).
    pub runs: usize,
    /// Control steps replayed, summed over runs.
    pub steps: u64,
    /// Runs whose replayed coverage equals the published coverage exactly.
    pub coverage_matches: usize,
    /// Seconds reading and filtering the CSV files.
    pub read_s: f64,
    /// Seconds loading the safetensors weights.
    pub load_s: f64,
    /// Seconds replaying (forward, calibrate, monitor, metrics, trace).
    pub replay_s: f64,
    /// Wall-clock seconds of the whole thing, results files included.
    pub total_s: f64,
}

/// Replays every published run under `root` in `--paper-exact` mode, as
/// `cteleop replay --paper-exact` does for one run.
pub fn replay_all(root: &Path) -> Result<ReplayAll> {
    let start = Instant::now();
    let mut out = ReplayAll {
        runs: 0,
        steps: 0,
        coverage_matches: 0,
        read_s: 0.0,
        load_s: 0.0,
        replay_s: 0.0,
        total_s: 0.0,
    };
    for run in published_runs() {
        let label = run.label();
        let t0 = Instant::now();
        let data = run.load_data(root)?;
        let t1 = Instant::now();
        let model = run.load_model(root)?;
        let t2 = Instant::now();
        let report = replay(&model, &data, &run.options(run.method.paper_method())?)
            .with_context(|| format!("replaying {label}"))?
            .report
            .summary;
        let t3 = Instant::now();
        let published = read_published(&root.join(&run.results))?;
        out.runs += 1;
        out.steps += report.n_steps;
        out.coverage_matches += usize::from(report.coverage == published.coverage);
        out.read_s += (t1 - t0).as_secs_f64();
        out.load_s += (t2 - t1).as_secs_f64();
        out.replay_s += (t3 - t2).as_secs_f64();
    }
    out.total_s = start.elapsed().as_secs_f64();
    Ok(out)
}
