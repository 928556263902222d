//! The test behind Takeaway 5 (and the paper's prediction-error tables):
//! is the prediction error at flagged steps above that at unflagged ones?
//!
//! The unit of the test is what is independent: a user's step. When a row
//! pools several independently trained networks replaying the *same* user
//! steps (GridWorld), the (network, step) pairs are replicates, not samples:
//! testing them together multiplies the degrees of freedom by the number of
//! networks (the `t(48382)` this replaced, where the paper has `t(754)`).
//! So each network is tested on its own (one sample per user step, df as
//! the paper's), and the row reports the median network's test, the range
//! of t over the networks and the share of networks with `p < 0.001`. With
//! one network that is exactly the paper's test.

use conformal::{RunSummary, TTest};
use serde::Serialize;

/// The significance level the paper reports (`p < 0.001`).
pub const SIGNIFICANT_P: f64 = 0.001;

/// One kind of t-test (Student's or Welch's) over a row's networks.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ReplicateTest {
    /// The test of the median network (ordered by t; the lower middle of an
    /// even count).
    pub median: TTest,
    /// Smallest t over the networks tested.
    pub t_min: f64,
    /// Largest t over the networks tested.
    pub t_max: f64,
    /// Share of the networks tested with a positive t and `p < 0.001`.
    pub share_significant: f64,
    /// Networks tested.
    pub n_tested: u64,
}

impl ReplicateTest {
    /// Summarises one test per network; `None` when no network has one.
    pub fn of(tests: &[TTest]) -> Option<Self> {
        let mut sorted: Vec<TTest> = tests.to_vec();
        sorted.sort_by(|a, b| a.statistic.total_cmp(&b.statistic));
        let median = *sorted.get((sorted.len().max(1) - 1) / 2)?;
        let n = sorted.len();
        let significant = sorted
            .iter()
            .filter(|t| t.statistic > 0.0 && t.pvalue < SIGNIFICANT_P)
            .count();
        Some(Self {
            median,
            t_min: sorted[0].statistic,
            t_max: sorted[n - 1].statistic,
            share_significant: significant as f64 / n as f64,
            n_tested: n as u64,
        })
    }

    /// Whether the row shows the claim: the median network's error at
    /// flagged steps is above that at unflagged ones with `p < 0.001`.
    pub fn significant(&self) -> bool {
        self.median.statistic > 0.0 && self.median.pvalue < SIGNIFICANT_P
    }

    /// `t(754) = 19.18, p = 1.2e-65`, with the range over networks when
    /// there are several.
    pub fn describe(&self) -> String {
        let t = &self.median;
        let head = format!("t({:.0}) = {:.2}, p = {:.1e}", t.df, t.statistic, t.pvalue);
        if self.n_tested > 1 {
            format!(
                "{head} (median of {} nets; t from {:.2} to {:.2}; {:.0}% with p < 0.001)",
                self.n_tested,
                self.t_min,
                self.t_max,
                100.0 * self.share_significant
            )
        } else {
            head
        }
    }
}

/// The flagged-vs-unflagged error test of one row, on the right unit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ErrorTest {
    /// Independent samples: the user's steps (rows of the user's data). No
    /// test's df reaches it.
    pub distinct_steps: u64,
    /// Networks replayed (replicates of the same steps).
    pub n_networks: u64,
    /// Networks whose run had fewer than two flagged or two unflagged steps.
    pub n_untested: u64,
    /// Student's test (pooled variance), as the paper's numbers were computed.
    pub student: Option<ReplicateTest>,
    /// Welch's test (unequal variances), the test the paper's text names.
    pub welch: Option<ReplicateTest>,
}

impl ErrorTest {
    /// The test of a row from each network's own run over the user's
    /// `distinct_steps` steps.
    pub fn of(per_network: &[RunSummary], distinct_steps: u64) -> Self {
        let student: Vec<TTest> = per_network.iter().filter_map(|s| s.ttest).collect();
        let welch: Vec<TTest> = per_network.iter().filter_map(|s| s.welch_ttest).collect();
        Self {
            distinct_steps,
            n_networks: per_network.len() as u64,
            n_untested: (per_network.len() - student.len()) as u64,
            student: ReplicateTest::of(&student),
            welch: ReplicateTest::of(&welch),
        }
    }

    /// Whether both tests show the claim (`None` when there is no test: too
    /// few flagged steps).
    pub fn significant(&self) -> Option<bool> {
        match (&self.student, &self.welch) {
            (Some(s), Some(w)) => Some(s.significant() && w.significant()),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use conformal::{IntervalKind, RunMetrics, Step, ValidMethodSpec};

    fn step() -> Step {
        Step {
            t: 0,
            err: false,
            score: 0.0,
            alpha: 0.1,
            lambda: 1.0,
            kind: IntervalKind::Bounded,
            uncertainty: 1.0,
            interval_size: 1.0,
        }
    }

    /// One network's run over `n` user steps: every fourth step flagged,
    /// with a larger error there.
    fn network(n: usize, shift: f64) -> RunMetrics {
        let mut m = RunMetrics::new();
        record_network(&mut m, n, shift);
        m
    }

    fn record_network(m: &mut RunMetrics, n: usize, shift: f64) {
        m.start_trajectory();
        for i in 0..n {
            let flagged = i % 4 == 0;
            let noise = ((i * 7919) % 13) as f64 / 13.0;
            let e = if flagged { 1.0 + shift } else { 0.5 } + 0.3 * noise;
            m.record(&step(), flagged, e);
        }
    }

    #[test]
    fn replicates_do_not_inflate_the_degrees_of_freedom() {
        let acqr: ValidMethodSpec = "acqr".parse().unwrap();
        let n = 40;
        let one = network(n, 0.0).summary(&acqr);
        // 64 networks replaying the same 40 steps (here, identically).
        let replicas = vec![one.clone(); 64];
        let t = ErrorTest::of(&replicas, n as u64);
        let s = t.student.unwrap();
        assert_eq!(s.median.df, (n - 2) as f64, "df of one network's steps");
        assert!(s.median.df < t.distinct_steps as f64);
        assert_eq!(s.median.statistic, one.ttest.unwrap().statistic);
        assert_eq!(s.n_tested, 64);
        assert_eq!((s.t_min, s.t_max), (s.median.statistic, s.median.statistic));
        let w = t.welch.unwrap();
        assert!(w.median.df <= (n - 2) as f64);
        // Testing the pooled (network, step) pairs, as before, claims 64x the df.
        let mut pooled = RunMetrics::new();
        for _ in 0..64 {
            record_network(&mut pooled, n, 0.0);
        }
        let naive = pooled.summary(&acqr).ttest.unwrap();
        assert_eq!(naive.df, (64 * n - 2) as f64);
        assert!(naive.statistic > 7.0 * s.median.statistic);
    }

    #[test]
    fn the_median_network_and_the_range_are_reported() {
        let acqr: ValidMethodSpec = "acqr".parse().unwrap();
        let nets: Vec<RunSummary> = [0.0, -0.4, 0.3, -0.45, 0.2]
            .iter()
            .map(|&shift| network(40, shift).summary(&acqr))
            .collect();
        let mut ts: Vec<f64> = nets.iter().map(|s| s.ttest.unwrap().statistic).collect();
        ts.sort_by(f64::total_cmp);
        let t = ErrorTest::of(&nets, 40);
        let s = t.student.unwrap();
        assert_eq!(s.median.statistic, ts[2]);
        assert_eq!((s.t_min, s.t_max), (ts[0], ts[4]));
        assert!(
            s.share_significant > 0.0 && s.share_significant < 1.0,
            "{s:?}"
        );
        assert!(
            s.describe().contains("median of 5 nets"),
            "{}",
            s.describe()
        );
    }

    #[test]
    fn a_network_without_flagged_steps_is_untested_and_none_is_no_test() {
        let acqr: ValidMethodSpec = "acqr".parse().unwrap();
        let mut silent = RunMetrics::new();
        silent.start_trajectory();
        for _ in 0..10 {
            silent.record(&step(), false, 0.1);
        }
        let silent = silent.summary(&acqr);
        let t = ErrorTest::of(&[silent.clone(), network(40, 0.0).summary(&acqr)], 40);
        assert_eq!((t.n_networks, t.n_untested), (2, 1));
        assert_eq!(t.student.unwrap().n_tested, 1);
        let none = ErrorTest::of(&[silent], 10);
        assert_eq!(none.significant(), None);
        assert!(none.student.is_none() && none.welch.is_none());
    }
}
