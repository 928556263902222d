//! Metrics over a calibration run: coverage, interval size, miss streaks,
//! the ACI bound and the flagged-vs-unflagged t-tests.

use serde::{Deserialize, Serialize};

use crate::calibrator::Step;
use crate::error::{Error, Result};
use crate::method::ValidMethodSpec;
use crate::stats::{TTest, student_ttest, welch_ttest};

/// Accumulates one run (any number of trajectories) step by step.
///
/// Coverage is pooled over every step (paper eq. 12); interval size
/// statistics (eq. 13) are over bounded steps only, with unbounded steps
/// counted apart.
#[derive(Debug, Clone, Default)]
pub struct RunMetrics {
    errs: Vec<bool>,
    lengths: Vec<f64>,
    n_unbounded: u64,
    n_flagged: u64,
    err_flagged: Vec<f64>,
    err_unflagged: Vec<f64>,
    longest_miss_streak: u64,
    current_run: u64,
    trajectories: u64,
    /// Per trajectory: (steps, misses).
    per_trajectory: Vec<(u64, u64)>,
    alpha: Mean,
    lambda: Mean,
}

/// A running mean of the finite values it is given.
#[derive(Debug, Clone, Copy, Default)]
struct Mean {
    sum: f64,
    n: u64,
}

impl Mean {
    fn add(&mut self, x: f64) {
        if x.is_finite() {
            self.sum += x;
            self.n += 1;
        }
    }

    fn get(self) -> Option<f64> {
        (self.n > 0).then(|| self.sum / self.n as f64)
    }
}

/// The summary of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    /// Steps observed.
    pub n_steps: u64,
    /// Trajectories (calibrator resets) in the run.
    pub n_trajectories: u64,
    /// Fraction of steps whose truth was inside the interval.
    pub coverage: f64,
    /// Mean over bounded steps of the per-step interval length.
    pub mean_interval_size: f64,
    /// Population standard deviation of the same (numpy's `np.std`).
    pub std_interval_size: f64,
    /// Steps whose interval was unbounded.
    pub n_unbounded: u64,
    /// Steps flagged by the monitor.
    pub n_flagged: u64,
    /// Longest run of consecutive misses within a trajectory.
    pub longest_miss_streak: u64,
    /// `|miscoverage - alpha|`.
    pub miscoverage_gap: f64,
    /// The ACI bound on that gap for this many steps and trajectories, for
    /// the methods that have one ([`crate::ValidMethodSpec::aci_bound`]).
    pub aci_bound: Option<f64>,
    /// Mean prediction error `||mean - truth||_2` at flagged steps.
    pub mean_prediction_error_at_uncertain_states: f64,
    /// Mean prediction error at unflagged steps.
    pub mean_prediction_error_at_certain_states: f64,
    /// Population standard deviation of prediction error at flagged steps.
    pub std_prediction_error_at_uncertain_states: f64,
    /// Population standard deviation of prediction error at unflagged steps.
    pub std_prediction_error_at_certain_states: f64,
    /// Student's t-test (equal variance) of flagged vs unflagged error, if
    /// both groups have at least two steps.
    pub ttest: Option<TTest>,
    /// Welch's t-test of the same.
    pub welch_ttest: Option<TTest>,
    /// Mean `alpha_t` over the steps (`None` for a method without one).
    #[serde(default)]
    pub mean_alpha: Option<f64>,
    /// Mean `lambda_t` over the bounded steps (`None` for a method without one).
    #[serde(default)]
    pub mean_lambda: Option<f64>,
    /// Coverage of each trajectory, in order: the guarantee is long-run,
    /// a user lives each trajectory.
    #[serde(default)]
    pub trajectory_coverage: Vec<f64>,
}

fn mean_std(x: &[f64]) -> (f64, f64) {
    if x.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = x.len() as f64;
    let mean = x.iter().sum::<f64>() / n;
    let var = x.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
    (mean, var.sqrt())
}

impl RunMetrics {
    /// An empty run.
    pub fn new() -> Self {
        Self::default()
    }

    /// Marks the start of a trajectory: miss streaks do not span it.
    pub fn start_trajectory(&mut self) {
        self.current_run = 0;
        self.trajectories += 1;
        self.per_trajectory.push((0, 0));
    }

    /// Records a step, whether it was flagged and its prediction error.
    pub fn record(&mut self, step: &Step, flagged: bool, prediction_error: f64) {
        if self.trajectories == 0 {
            self.start_trajectory();
        }
        if let Some((steps, misses)) = self.per_trajectory.last_mut() {
            *steps += 1;
            *misses += u64::from(step.err);
        }
        self.alpha.add(step.alpha);
        self.lambda.add(step.lambda);
        self.errs.push(step.err);
        if step.err {
            self.current_run += 1;
            self.longest_miss_streak = self.longest_miss_streak.max(self.current_run);
        } else {
            self.current_run = 0;
        }
        if step.interval_size.is_finite() {
            self.lengths.push(step.interval_size);
        } else {
            self.n_unbounded += 1;
        }
        if flagged {
            self.n_flagged += 1;
            self.err_flagged.push(prediction_error);
        } else {
            self.err_unflagged.push(prediction_error);
        }
    }

    /// Per-step miss indicators, in order.
    pub fn errs(&self) -> &[bool] {
        &self.errs
    }

    /// Summarises the run of `method` (its alpha, and its ACI bound where it
    /// has one).
    pub fn summary(&self, method: &ValidMethodSpec) -> RunSummary {
        let alpha = method.alpha();
        let n = self.errs.len() as u64;
        let misses = self.errs.iter().filter(|e| **e).count() as f64;
        let coverage = if n == 0 {
            f64::NAN
        } else {
            // hits / n, exactly as np.mean of the 0/1 coverage list.
            (n as f64 - misses) / n as f64
        };
        let (mean_len, std_len) = mean_std(&self.lengths);
        let (mu_f, sd_f) = mean_std(&self.err_flagged);
        let (mu_u, sd_u) = mean_std(&self.err_unflagged);
        let bound = method.aci_bound(n, self.trajectories);
        RunSummary {
            n_steps: n,
            n_trajectories: self.trajectories,
            coverage,
            mean_interval_size: mean_len,
            std_interval_size: std_len,
            n_unbounded: self.n_unbounded,
            n_flagged: self.n_flagged,
            longest_miss_streak: self.longest_miss_streak,
            miscoverage_gap: ((1.0 - coverage) - alpha).abs(),
            aci_bound: bound,
            mean_prediction_error_at_uncertain_states: mu_f,
            mean_prediction_error_at_certain_states: mu_u,
            std_prediction_error_at_uncertain_states: sd_f,
            std_prediction_error_at_certain_states: sd_u,
            ttest: student_ttest(&self.err_flagged, &self.err_unflagged).ok(),
            welch_ttest: welch_ttest(&self.err_flagged, &self.err_unflagged).ok(),
            mean_alpha: self.alpha.get(),
            mean_lambda: self.lambda.get(),
            trajectory_coverage: self
                .per_trajectory
                .iter()
                .filter(|(steps, _)| *steps > 0)
                .map(|&(steps, misses)| (steps - misses) as f64 / steps as f64)
                .collect(),
        }
    }
}

/// Coverage over a trailing window of `window` steps, one value per step
/// (shorter at the start).
pub fn rolling_coverage(errs: &[bool], window: usize) -> Result<Vec<f64>> {
    if window == 0 {
        return Err(Error::InvalidRollingWindow { value: 0 });
    }
    let mut out = Vec::with_capacity(errs.len());
    let mut misses = 0usize;
    for (i, &e) in errs.iter().enumerate() {
        misses += usize::from(e);
        if i >= window && errs[i - window] {
            misses -= 1;
        }
        let len = (i + 1).min(window);
        out.push(1.0 - misses as f64 / len as f64);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::interval::IntervalKind;

    fn step(err: bool, len: f64) -> Step {
        Step {
            t: 0,
            err,
            score: 0.0,
            alpha: 0.1,
            lambda: 1.0,
            kind: if len.is_finite() {
                IntervalKind::Bounded
            } else {
                IntervalKind::Unbounded
            },
            uncertainty: len,
            interval_size: len,
        }
    }

    #[test]
    fn summary_counts_and_streaks() {
        let mut m = RunMetrics::new();
        m.start_trajectory();
        for (e, l) in [
            (true, 1.0),
            (true, 3.0),
            (false, f64::INFINITY),
            (true, 2.0),
        ] {
            m.record(&step(e, l), e, if e { 2.0 } else { 1.0 });
        }
        m.start_trajectory();
        m.record(&step(true, 2.0), false, 1.5);
        let acqr: ValidMethodSpec = "acqr".parse().unwrap();
        let s = m.summary(&acqr);
        assert_eq!(s.n_steps, 5);
        assert_eq!(s.n_trajectories, 2);
        assert!((s.coverage - 0.2).abs() < 1e-15);
        assert_eq!(s.n_unbounded, 1);
        assert_eq!(s.mean_interval_size, 2.0);
        assert!((s.std_interval_size - 0.5f64.sqrt()).abs() < 1e-15);
        assert_eq!(s.longest_miss_streak, 2, "streaks do not span trajectories");
        assert_eq!(s.n_flagged, 3);
        let bound = s.aci_bound.unwrap();
        assert!((bound - 2.0 * (0.9 + 0.005) / (5.0 * 0.005)).abs() < 1e-12);
        let pid: ValidMethodSpec = "pid".parse().unwrap();
        assert_eq!(m.summary(&pid).aci_bound, None, "no ACI bound for PID");
        assert_eq!(s.mean_prediction_error_at_uncertain_states, 2.0);
        assert!(s.ttest.is_some());
        assert_eq!(s.trajectory_coverage, vec![0.25, 0.0]);
        assert_eq!(s.mean_alpha, Some(0.1));
        assert_eq!(s.mean_lambda, Some(1.0));
    }

    #[test]
    fn rolling_coverage_over_a_window() {
        let errs = [true, false, false, true, false];
        let r = rolling_coverage(&errs, 2).unwrap();
        assert_eq!(r, vec![0.0, 0.5, 1.0, 0.5, 0.5]);
        assert!(matches!(
            rolling_coverage(&errs, 0),
            Err(Error::InvalidRollingWindow { value: 0 })
        ));
    }
}
