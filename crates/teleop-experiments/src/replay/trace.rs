//! A replay's per-step trace and its report, written to files.

use anyhow::{Context, Result};
use conformal::Step;
use serde::Serialize;
use std::path::Path;
use teleop_data::Transitions;

/// One replayed step, for the trace CSV.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TraceRow {
    /// Trajectory key (id values joined by `/`).
    pub trajectory: String,
    /// Step within the trajectory.
    pub t: u64,
    /// Whether the truth fell outside the interval.
    pub err: bool,
    /// `alpha_t` (NaN where the method has none).
    pub alpha: f64,
    /// `lambda_t` (NaN where the method has none).
    pub lambda: f64,
    /// `U_t`.
    pub uncertainty: f64,
    /// `U_t > beta`.
    pub flagged: bool,
    /// Whether the step was asked and labelled (the query policy's draw).
    pub labelled: bool,
    /// `p_t`, the probability with which the step was going to be asked.
    pub label_prob: f64,
    /// Interval lower bound per dimension.
    pub lower: Vec<f64>,
    /// Point prediction per dimension.
    pub mean: Vec<f64>,
    /// Interval upper bound per dimension.
    pub upper: Vec<f64>,
    /// Intended action per dimension.
    pub truth: Vec<f64>,
}

#[allow(clippy::too_many_arguments)]
pub(super) fn trace_row(
    data: &Transitions,
    i: usize,
    step: &Step,
    flagged: bool,
    (labelled, label_prob): (bool, f64),
    lower: Vec<f64>,
    mean: Vec<f64>,
    upper: Vec<f64>,
    truth: &[f64],
) -> TraceRow {
    TraceRow {
        trajectory: data.ids(i).join("/"),
        t: data.t(i),
        err: step.err,
        alpha: step.alpha,
        lambda: step.lambda,
        uncertainty: step.uncertainty,
        flagged,
        labelled,
        label_prob,
        lower,
        mean,
        upper,
        truth: truth.to_vec(),
    }
}

/// Writes the report as pretty JSON, atomically.
pub fn write_json(report: &impl Serialize, path: &Path) -> Result<()> {
    let text = serde_json::to_string_pretty(report)?;
    teleop_data::write_atomic(path, |w| {
        w.write_all(text.as_bytes())?;
        w.write_all(b"\n")
    })
    .with_context(|| format!("writing {}", path.display()))
}

/// Writes the per-step trace as CSV (quoted where a trajectory key needs
/// it), atomically.
pub fn write_trace(trace: &[TraceRow], path: &Path) -> Result<()> {
    let dim = trace.first().map_or(0, |r| r.truth.len());
    teleop_data::write_atomic(path, |w| {
        let mut out = csv::Writer::from_writer(w);
        let mut header: Vec<String> = [
            "trajectory",
            "t",
            "err",
            "alpha",
            "lambda",
            "U",
            "flagged",
            "labelled",
            "label_prob",
        ]
        .map(String::from)
        .to_vec();
        for d in 0..dim {
            header.extend([
                format!("lower{d}"),
                format!("mean{d}"),
                format!("upper{d}"),
                format!("truth{d}"),
            ]);
        }
        out.write_record(&header)?;
        let mut record = Vec::with_capacity(header.len());
        for r in trace {
            record.clear();
            record.extend([
                r.trajectory.clone(),
                r.t.to_string(),
                u8::from(r.err).to_string(),
                format!("{:?}", r.alpha),
                format!("{:?}", r.lambda),
                format!("{:?}", r.uncertainty),
                u8::from(r.flagged).to_string(),
                u8::from(r.labelled).to_string(),
                format!("{:?}", r.label_prob),
            ]);
            for d in 0..dim {
                record.extend(
                    [r.lower[d], r.mean[d], r.upper[d], r.truth[d]].map(|x| format!("{x:?}")),
                );
            }
            out.write_record(&record)?;
        }
        out.flush()
    })
    .with_context(|| format!("writing {}", path.display()))
}
