//! Resident memory of a calibrator with a sliding window over many steps.

use std::hint::black_box;

use anyhow::{Context, Result};
use conformal::{AcqrCalibrator, AcqrParams, Calibrator, QuantilePrediction};
use serde::Serialize;

use crate::workloads::synthetic_truths;

/// `(VmRSS, VmHWM)` of this process in KiB, from `/proc/self/status` (Linux only).
pub fn resident_kib() -> Result<(u64, u64)> {
    let status =
        std::fs::read_to_string("/proc/self/status").context("reading /proc/self/status")?;
    let field = |key: &str| -> Result<u64> {
        status
            .lines()
            .find_map(|l| l.strip_prefix(key))
            .and_then(|rest| rest.trim().trim_end_matches("kB").trim().parse().ok())
            .with_context(|| format!("no {key} in /proc/self/status"))
    };
    Ok((field("VmRSS:")?, field("VmHWM:")?))
}

/// Resident memory at one checkpoint of [`memory`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MemoryRow {
    /// Calibration steps done.
    pub step: u64,
    /// Scores held by the calibrator.
    pub scores_held: usize,
    /// Current resident set, KiB.
    pub vm_rss_kib: u64,
    /// Peak resident set so far, KiB.
    pub vm_hwm_kib: u64,
}

/// Runs an [`AcqrCalibrator`] with a window of `window` scores for `steps` steps (interval
/// then observe) and records resident memory before it exists and at each checkpoint.
pub fn memory(window: usize, steps: u64, checkpoints: &[u64]) -> Result<Vec<MemoryRow>> {
    let (lower, mean, upper) = ([-0.01; 7], [0.0; 7], [0.01; 7]);
    let truths = synthetic_truths();
    let mut rows = Vec::new();
    let (rss, hwm) = resident_kib()?;
    rows.push(MemoryRow {
        step: 0,
        scores_held: 0,
        vm_rss_kib: rss,
        vm_hwm_kib: hwm,
    });
    let params = AcqrParams::new().window(window).check()?;
    let mut cal = AcqrCalibrator::new(params, 7)?;
    let mut next = checkpoints.iter().copied().filter(|c| *c > 0).peekable();
    for t in 1..=steps {
        // Vary the truth so the scores spread over the whole tree.
        let y = truths[(t as usize).wrapping_mul(7) % truths.len()];
        cal.interval(QuantilePrediction::new(&lower, &mean, &upper))?;
        black_box(cal.observe(&[y; 7])?);
        if next.peek() == Some(&t) {
            next.next();
            let (rss, hwm) = resident_kib()?;
            rows.push(MemoryRow {
                step: t,
                scores_held: cal.scores().len(),
                vm_rss_kib: rss,
                vm_hwm_kib: hwm,
            });
        }
    }
    Ok(rows)
}
