//! The test behind Takeaway 5 (and the paper's prediction-error tables):
//! is the prediction error at flagged steps above that at unflagged ones?
//!
//! The unit of the test is what is independent: a distinct user step.
//!
//! - When a row pools several independently trained networks replaying the
//!   *same* user steps (GridWorld), the (network, step) pairs are
//!   replicates, not samples: testing them together multiplies the degrees
//!   of freedom by the number of networks (the `t(48382)` this replaced).
//!   So each network is tested on its own, and the row reports the median
//!   network's test, the range of t over the networks and the share of
//!   networks with `p < 0.001`.
//! - Within one network, a step that recurs verbatim (the same state, input
//!   and intended action: GridWorld users walk the same 42 cells on each of
//!   their 18 trajectories, and every tunnel walk is the same) has the same
//!   prediction error every time; its copies are not new observations. Each
//!   distinct step is one sample, flagged if the monitor flagged most of its
//!   occurrences. On the 7-DoF data almost every step is distinct and this
//!   is the paper's test; on GridWorld its `t(754)` counts 18 copies of 42
//!   steps.
//! - Steps within one trajectory are autocorrelated, so even distinct steps
//!   are not independent. Beside the step-level tests sits a
//!   trajectory-level one: per trajectory with both kinds of step, its mean
//!   error at flagged steps minus its mean at unflagged ones, and a
//!   one-sample t-test of those differences (the unit is the trajectory).

use std::collections::HashMap;

use conformal::{TTest, one_sample_ttest, student_ttest, welch_ttest};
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
    /// Networks replayed (of which `n_tested` had a test).
    pub n_networks: u64,
}

impl ReplicateTest {
    /// Summarises one test per network of the `n_networks` replayed; `None`
    /// when no network has one.
    pub fn of(tests: &[TTest], n_networks: usize) -> Option<Self> {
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
            n_networks: n_networks.max(n) as u64,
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
        let head = format!(
            "t({:.0}) = {:.2}, p {}",
            t.df,
            t.statistic,
            format_p(t.pvalue)
        );
        if self.n_networks > 1 {
            format!(
                "{head} (median of the {} of {} nets testable; t from {:.2} to {:.2}; {:.0}% with p < 0.001)",
                self.n_tested,
                self.n_networks,
                self.t_min,
                self.t_max,
                100.0 * self.share_significant
            )
        } else {
            head
        }
    }
}

/// A p-value as the report prints it: `= 1.2e-65`, or `< 1e-300` below
/// 1e-300, where f64 arithmetic has lost it (the t tails of tens of
/// thousands of steps underflow to 0).
pub fn format_p(p: f64) -> String {
    if p < 1e-300 {
        "< 1e-300".into()
    } else {
        format!("= {p:.1e}")
    }
}

/// One network's prediction errors, one entry per distinct user step.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StepErrors {
    index: HashMap<Vec<u64>, usize>,
    /// Per distinct step, in order of first appearance: its error, how often
    /// it was flagged, how often it occurred.
    steps: Vec<(f64, u32, u32)>,
    /// Per trajectory: the sum and count of the errors at its unflagged
    /// (`[0]`) and flagged (`[1]`) steps, every occurrence counted.
    trajectories: Vec<[(f64, u32); 2]>,
}

/// Mean, standard deviation and count of one group's errors.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Moments {
    /// Mean.
    pub mean: f64,
    /// Sample standard deviation (`n - 1`; NaN under two values).
    pub sd: f64,
    /// Values.
    pub n: u64,
}

impl Moments {
    /// The errors' mean and SD as [`crate::fewer_labels::Spread`] computes
    /// them, the SD left undefined under two values.
    fn of(x: &[f64]) -> Self {
        let s = crate::fewer_labels::Spread::of(x);
        Self {
            mean: s.mean,
            sd: if x.len() < 2 { f64::NAN } else { s.sd },
            n: x.len() as u64,
        }
    }

    /// The SD at 4 decimals, or `-` when it is undefined (one value).
    pub fn sd_text(&self) -> String {
        if self.sd.is_nan() {
            "-".into()
        } else {
            format!("{:.4}", self.sd)
        }
    }
}

impl StepErrors {
    /// Starts a new trajectory: the steps recorded next belong to it.
    pub fn start_trajectory(&mut self) {
        self.trajectories.push(Default::default());
    }

    /// Records one occurrence of the step whose state, input and intended
    /// action are `row` (compared bit for bit).
    pub fn record(&mut self, row: impl Iterator<Item = f64>, error: f64, flagged: bool) {
        if self.trajectories.is_empty() {
            self.start_trajectory();
        }
        if let Some(t) = self.trajectories.last_mut() {
            let g = &mut t[usize::from(flagged)];
            g.0 += error;
            g.1 += 1;
        }
        let key: Vec<u64> = row.map(f64::to_bits).collect();
        let k = *self.index.entry(key).or_insert_with(|| {
            self.steps.push((error, 0, 0));
            self.steps.len() - 1
        });
        let s = &mut self.steps[k];
        s.1 += u32::from(flagged);
        s.2 += 1;
    }

    /// The distinct steps recorded.
    pub fn distinct(&self) -> usize {
        self.steps.len()
    }

    /// The errors of the distinct steps flagged at most of their
    /// occurrences, and of the others.
    pub fn groups(&self) -> (Vec<f64>, Vec<f64>) {
        let mut flagged = Vec::new();
        let mut unflagged = Vec::new();
        for &(e, f, n) in &self.steps {
            if 2 * f > n {
                flagged.push(e);
            } else {
                unflagged.push(e);
            }
        }
        (flagged, unflagged)
    }

    /// Per trajectory with both flagged and unflagged steps: its mean error
    /// at flagged steps minus its mean at unflagged ones.
    pub fn trajectory_differences(&self) -> Vec<f64> {
        self.trajectories
            .iter()
            .filter(|[u, f]| u.1 > 0 && f.1 > 0)
            .map(|[u, f]| f.0 / f64::from(f.1) - u.0 / f64::from(u.1))
            .collect()
    }

    /// Student's and Welch's tests of the two groups (`None` where a group
    /// has fewer than two steps), and the trajectory-level test.
    pub fn tests(&self) -> StepTests {
        let (f, u) = self.groups();
        let d = self.trajectory_differences();
        StepTests {
            distinct_steps: self.distinct() as u64,
            n_flagged: f.len() as u64,
            student: student_ttest(&f, &u).ok(),
            welch: welch_ttest(&f, &u).ok(),
            moments: (!f.is_empty() && !u.is_empty()).then(|| [Moments::of(&f), Moments::of(&u)]),
            trajectories: d.len() as u64,
            trajectory: one_sample_ttest(&d).ok(),
        }
    }
}

/// One network's tests over its distinct steps.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StepTests {
    /// Distinct user steps (the samples).
    pub distinct_steps: u64,
    /// Of which flagged.
    pub n_flagged: u64,
    /// Student's test.
    pub student: Option<TTest>,
    /// Welch's test.
    pub welch: Option<TTest>,
    /// The errors of the distinct flagged and unflagged steps (the unit of
    /// the two tests), when both groups have a step.
    pub moments: Option<[Moments; 2]>,
    /// Trajectories with both flagged and unflagged steps.
    pub trajectories: u64,
    /// The one-sample test of their differences (flagged minus unflagged).
    pub trajectory: Option<TTest>,
}

/// The flagged-vs-unflagged error test of one row, on the right unit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ErrorTest {
    /// Independent samples: the distinct steps of the user's data (a step
    /// that recurs verbatim counts once). No test's df reaches it.
    pub distinct_steps: u64,
    /// Networks replayed (replicates of the same steps).
    pub n_networks: u64,
    /// Networks whose run had fewer than two flagged or two unflagged steps.
    pub n_untested: u64,
    /// The most distinct flagged steps any network had.
    pub max_flagged_steps: u64,
    /// Student's test (pooled variance), as the paper's numbers were computed.
    pub student: Option<ReplicateTest>,
    /// Welch's test (unequal variances), the test the paper's text names.
    pub welch: Option<ReplicateTest>,
    /// The errors at the distinct flagged and unflagged steps of the network
    /// whose Student's test is the median (the only one, for one network):
    /// means and SDs on the unit of the tests.
    pub moments: Option<[Moments; 2]>,
    /// The trajectory-level test (a one-sample t-test over trajectories of
    /// flagged minus unflagged mean error), per network.
    pub trajectory: Option<ReplicateTest>,
    /// The most trajectories with both kinds of step any network had.
    pub max_trajectories: u64,
}

impl ErrorTest {
    /// The test of a row from each network's own tests.
    pub fn of(per_network: &[StepTests]) -> Self {
        let n = per_network.len();
        let student: Vec<TTest> = per_network.iter().filter_map(|s| s.student).collect();
        let welch: Vec<TTest> = per_network.iter().filter_map(|s| s.welch).collect();
        let trajectory: Vec<TTest> = per_network.iter().filter_map(|s| s.trajectory).collect();
        let student_test = ReplicateTest::of(&student, n);
        // The network behind the median Student's test (the first with it).
        let moments = student_test
            .and_then(|r| {
                per_network
                    .iter()
                    .find(|s| s.student == Some(r.median))
                    .and_then(|s| s.moments)
            })
            .or_else(|| per_network.iter().find_map(|s| s.moments));
        Self {
            distinct_steps: per_network
                .iter()
                .map(|s| s.distinct_steps)
                .max()
                .unwrap_or(0),
            n_networks: per_network.len() as u64,
            n_untested: (per_network.len() - student.len()) as u64,
            max_flagged_steps: per_network.iter().map(|s| s.n_flagged).max().unwrap_or(0),
            student: student_test,
            welch: ReplicateTest::of(&welch, n),
            moments,
            trajectory: ReplicateTest::of(&trajectory, n),
            max_trajectories: per_network
                .iter()
                .map(|s| s.trajectories)
                .max()
                .unwrap_or(0),
        }
    }

    /// Why there is no trajectory-level test, when there is none.
    pub fn why_no_trajectory_test(&self) -> Option<String> {
        if self.trajectory.is_some() {
            return None;
        }
        Some(match self.max_trajectories {
            0 => "no trajectory has both flagged and unflagged steps".into(),
            1 => "1 trajectory has both flagged and unflagged steps, too few to test".into(),
            n => format!(
                "{n} trajectories have both kinds of step but the same difference (verbatim repeats of one trajectory: one unit), too few to test"
            ),
        })
    }

    /// Why there is no test, when there is none: `no flagged steps` or `1
    /// distinct flagged step, too few to test`.
    pub fn why_untested(&self) -> Option<String> {
        if self.student.is_some() && self.welch.is_some() {
            return None;
        }
        Some(match self.max_flagged_steps {
            0 => "no flagged steps".into(),
            1 => "1 distinct flagged step, too few to test".into(),
            n => format!("{n} distinct flagged steps but under two unflagged, no test"),
        })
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

    /// One network's run over `n` distinct user steps repeated `copies`
    /// times (identical trajectories): every fourth step flagged, with a
    /// larger error there.
    fn network(n: usize, copies: usize, shift: f64) -> StepErrors {
        let mut m = StepErrors::default();
        for _ in 0..copies {
            for i in 0..n {
                let flagged = i % 4 == 0;
                let noise = ((i * 7919) % 13) as f64 / 13.0;
                let e = if flagged { 1.0 + shift } else { 0.5 } + 0.3 * noise;
                m.record([i as f64, 12.0, 1.0].into_iter(), e, flagged);
            }
        }
        m
    }

    #[test]
    fn replicates_do_not_inflate_the_degrees_of_freedom() {
        let n = 40;
        // One network walking the same 40 steps 18 times: 40 samples, not 720.
        let one = network(n, 18, 0.0).tests();
        assert_eq!(one.distinct_steps, n as u64);
        let s = one.student.unwrap();
        assert_eq!(s.df, (n - 2) as f64);
        assert_eq!(
            s,
            network(n, 1, 0.0).tests().student.unwrap(),
            "copies add nothing"
        );
        // 64 networks replaying the same steps: still df n - 2.
        let t = ErrorTest::of(&vec![one; 64]);
        let r = t.student.unwrap();
        assert_eq!(r.median.df, (n - 2) as f64);
        assert!(r.median.df < t.distinct_steps as f64);
        assert_eq!(
            (r.t_min, r.t_max, r.n_tested),
            (s.statistic, s.statistic, 64)
        );
        assert!(t.welch.unwrap().median.df <= (n - 2) as f64);
        // Testing every (network, copy, step) triple, as before, claims 64 x 18 times the df.
        let (mut f, mut u) = (Vec::new(), Vec::new());
        for _ in 0..64 * 18 {
            let (a, b) = network(n, 1, 0.0).groups();
            f.extend(a);
            u.extend(b);
        }
        let naive = student_ttest(&f, &u).unwrap();
        assert_eq!(naive.df, (64 * 18 * n - 2) as f64);
        assert!(naive.statistic > 30.0 * s.statistic);
    }

    #[test]
    fn the_trajectory_is_the_unit_of_the_trajectory_level_test() {
        let mut m = StepErrors::default();
        // Three trajectories: flagged steps err more by 0.3, 0.5 and 0.4 on
        // average; a fourth has no flagged step and does not enter the test.
        for (k, gap) in [0.3, 0.5, 0.4, f64::NAN].into_iter().enumerate() {
            m.start_trajectory();
            for i in 0..20 {
                let flagged = !gap.is_nan() && i % 5 == 0;
                let e = 0.1 + if flagged { gap } else { 0.0 } + 0.001 * f64::from(i);
                m.record([k as f64, f64::from(i)].into_iter(), e, flagged);
            }
        }
        let d = m.trajectory_differences();
        assert_eq!(d.len(), 3);
        // Flagged steps sit at i = 0, 5, 10, 15 (mean i 7.5), unflagged at
        // the rest (mean i 10): the step trend shifts each difference by -0.0025.
        for (x, gap) in d.iter().zip([0.3, 0.5, 0.4]) {
            assert!((x - (gap - 0.0025)).abs() < 1e-12, "{x}");
        }
        let t = m.tests();
        assert_eq!(t.trajectories, 3);
        let tt = t.trajectory.unwrap();
        assert_eq!(tt.df, 2.0, "df counts trajectories, not steps");
        assert!(tt.statistic > 0.0);
        let [f, u] = t.moments.unwrap();
        assert_eq!((f.n, u.n), (12, 68));
        assert!(f.mean > u.mean && f.sd > 0.0);
        // One value has no SD: printed as `-`, never NaN.
        let one = Moments::of(&[0.5]);
        assert!(one.sd.is_nan() && one.sd_text() == "-" && one.mean == 0.5);
        assert_eq!(f.sd_text(), format!("{:.4}", f.sd));
        let row = ErrorTest::of(&[t]);
        assert_eq!(row.max_trajectories, 3);
        assert_eq!(row.why_no_trajectory_test(), None);
        // One trajectory with both kinds of step: no trajectory-level test.
        let one = network(40, 1, 0.0).tests();
        assert_eq!((one.trajectories, one.trajectory), (1, None));
        assert!(
            ErrorTest::of(&[one])
                .why_no_trajectory_test()
                .unwrap()
                .contains("too few")
        );
    }

    #[test]
    fn a_step_counts_as_flagged_when_most_of_its_occurrences_were() {
        let mut m = StepErrors::default();
        let row = || [1.0, 2.0].into_iter();
        m.record(row(), 0.7, true);
        m.record(row(), 0.7, false);
        m.record(row(), 0.7, true);
        m.record([3.0, 2.0].into_iter(), 0.1, true);
        m.record([3.0, 2.0].into_iter(), 0.1, false);
        assert_eq!(m.distinct(), 2);
        assert_eq!(
            m.groups(),
            (vec![0.7], vec![0.1]),
            "a tie is not a majority"
        );
    }

    #[test]
    fn the_median_network_and_the_range_are_reported() {
        let nets: Vec<StepTests> = [0.0, -0.4, 0.3, -0.45, 0.2]
            .iter()
            .map(|&shift| network(40, 1, shift).tests())
            .collect();
        let mut ts: Vec<f64> = nets.iter().map(|s| s.student.unwrap().statistic).collect();
        ts.sort_by(f64::total_cmp);
        let t = ErrorTest::of(&nets);
        let s = t.student.unwrap();
        assert_eq!(s.median.statistic, ts[2]);
        assert_eq!((s.t_min, s.t_max), (ts[0], ts[4]));
        assert!(
            s.share_significant > 0.0 && s.share_significant < 1.0,
            "{s:?}"
        );
        assert!(
            s.describe().contains("median of the 5 of 5 nets testable"),
            "{}",
            s.describe()
        );
    }

    #[test]
    fn a_network_without_flagged_steps_is_untested_and_none_is_no_test() {
        let mut silent = StepErrors::default();
        for i in 0..10 {
            silent.record([f64::from(i)].into_iter(), 0.1, false);
        }
        let silent = silent.tests();
        let t = ErrorTest::of(&[silent, network(40, 1, 0.0).tests()]);
        assert_eq!((t.n_networks, t.n_untested), (2, 1));
        assert_eq!(t.student.unwrap().n_tested, 1);
        let none = ErrorTest::of(&[silent]);
        assert_eq!(none.significant(), None);
        assert_eq!(none.why_untested().as_deref(), Some("no flagged steps"));
        assert_eq!(t.why_untested(), None);
        assert!(none.student.is_none() && none.welch.is_none());
    }
}
