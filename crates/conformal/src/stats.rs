//! t-tests of prediction error at flagged vs unflagged steps: two-sample
//! (one sample per step) and one-sample (per-unit differences, e.g. one per
//! trajectory); and the one-sided one-sample test a non-inferiority
//! comparison takes ([`one_sample_ttest_below`]).

use serde::{Deserialize, Serialize};
use statrs::distribution::{ContinuousCDF, StudentsT};

use crate::error::{Error, Result};

/// Result of a two-sided two-sample t-test.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TTest {
    /// The t statistic (first sample minus second).
    pub statistic: f64,
    /// Degrees of freedom.
    pub df: f64,
    /// Two-sided p-value.
    pub pvalue: f64,
}

fn mean_var(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let mean = x.iter().sum::<f64>() / n;
    let ss: f64 = x.iter().map(|v| (v - mean) * (v - mean)).sum();
    (mean, ss / (n - 1.0))
}

fn two_sided(statistic: f64, df: f64) -> f64 {
    match StudentsT::new(0.0, 1.0, df) {
        // sf keeps precision far in the tail (p ~ 1e-146 in the paper's runs).
        Ok(t) => (2.0 * t.sf(statistic.abs())).min(1.0),
        Err(_) => f64::NAN,
    }
}

fn check(what: &'static str, a: &[f64], b: &[f64]) -> Result<()> {
    for x in [a, b] {
        if x.len() < 2 {
            return Err(Error::NotEnoughData {
                what,
                needed: 2,
                got: x.len(),
            });
        }
        crate::interval::check_vector("t-test sample", x, x.len())?;
    }
    Ok(())
}

/// Student's t-test with pooled (equal) variance, as `scipy.stats.ttest_ind`
/// computes by default (the published numbers): `df = n_a + n_b - 2`.
pub fn student_ttest(a: &[f64], b: &[f64]) -> Result<TTest> {
    check("Student's t-test", a, b)?;
    let (na, nb) = (a.len() as f64, b.len() as f64);
    let (ma, va) = mean_var(a);
    let (mb, vb) = mean_var(b);
    let df = na + nb - 2.0;
    let pooled = ((na - 1.0) * va + (nb - 1.0) * vb) / df;
    let statistic = (ma - mb) / (pooled * (1.0 / na + 1.0 / nb)).sqrt();
    Ok(TTest {
        statistic,
        df,
        pvalue: two_sided(statistic, df),
    })
}

/// Welch's t-test (unequal variances), with Welch-Satterthwaite degrees of
/// freedom: the test the paper's text names.
pub fn welch_ttest(a: &[f64], b: &[f64]) -> Result<TTest> {
    check("Welch's t-test", a, b)?;
    let (na, nb) = (a.len() as f64, b.len() as f64);
    let (ma, va) = mean_var(a);
    let (mb, vb) = mean_var(b);
    let (sa, sb) = (va / na, vb / nb);
    let statistic = (ma - mb) / (sa + sb).sqrt();
    let df = (sa + sb).powi(2) / (sa * sa / (na - 1.0) + sb * sb / (nb - 1.0));
    Ok(TTest {
        statistic,
        df,
        pvalue: two_sided(statistic, df),
    })
}

/// One-sample t-test of `mean(x) = 0` (two-sided), `df = n - 1`: the test
/// of paired differences, one per independent unit (the difference between
/// a trajectory's mean error at flagged and at unflagged steps, so the unit
/// is the trajectory rather than the autocorrelated step).
pub fn one_sample_ttest(x: &[f64]) -> Result<TTest> {
    const WHAT: &str = "one-sample t-test";
    if x.len() < 2 {
        return Err(Error::NotEnoughData {
            what: WHAT,
            needed: 2,
            got: x.len(),
        });
    }
    crate::interval::check_vector("t-test sample", x, x.len())?;
    let n = x.len() as f64;
    let (m, v) = mean_var(x);
    // Differences equal up to rounding (verbatim-repeated trajectories) have
    // no variance to test against: t would be rounding noise over 1e-17.
    if v.sqrt() <= 1e-9 * m.abs() || v == 0.0 {
        return Err(Error::NoVariation { what: WHAT });
    }
    let statistic = m / (v / n).sqrt();
    let df = n - 1.0;
    Ok(TTest {
        statistic,
        df,
        pvalue: two_sided(statistic, df),
    })
}

/// A one-sided t-test: its p-value is `P(T <= t)` under the null.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OneSidedTTest {
    /// The t statistic of `mean(x) - bound`.
    pub statistic: f64,
    /// Degrees of freedom (`n - 1`).
    pub df: f64,
    /// One-sided p-value, `P(T_df <= statistic)`: small when the mean is
    /// below the bound.
    pub pvalue: f64,
}

/// One-sample t-test of `mean(x) >= bound` against `mean(x) < bound`
/// (`df = n - 1`, as `scipy.stats.ttest_1samp(x, bound, alternative="less")`).
///
/// With `x` the per-unit differences of one arm's error minus another's and
/// `bound` a margin above zero, it is the paired non-inferiority test: a
/// small p shows the first arm's error is not higher than the other's by
/// the margin or more, which a mean difference's sign alone cannot show.
pub fn one_sample_ttest_below(x: &[f64], bound: f64) -> Result<OneSidedTTest> {
    const WHAT: &str = "one-sided one-sample t-test";
    if !bound.is_finite() {
        return Err(Error::NonFinite {
            what: "t-test bound",
            index: 0,
            value: bound,
        });
    }
    let shifted: Vec<f64> = x.iter().map(|v| v - bound).collect();
    // The two-sided test checks the sample and its variation once.
    let two = one_sample_ttest(&shifted).map_err(|e| match e {
        Error::NoVariation { .. } => Error::NoVariation { what: WHAT },
        Error::NotEnoughData { needed, got, .. } => Error::NotEnoughData {
            what: WHAT,
            needed,
            got,
        },
        other => other,
    })?;
    let pvalue = match StudentsT::new(0.0, 1.0, two.df) {
        Ok(t) => t.cdf(two.statistic),
        Err(_) => f64::NAN,
    };
    Ok(OneSidedTTest {
        statistic: two.statistic,
        df: two.df,
        pvalue,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn student_matches_scipy() {
        // scipy.stats.ttest_ind([1, 2, 3, 4, 5], [2, 4, 6, 8, 10])
        // -> statistic -1.8973665961010275, pvalue 0.09434977284243756, df 8
        let t = student_ttest(&[1., 2., 3., 4., 5.], &[2., 4., 6., 8., 10.]).unwrap();
        assert!((t.statistic + 1.897_366_596_101_027_5).abs() < 1e-12);
        assert_eq!(t.df, 8.0);
        assert!((t.pvalue - 0.094_349_772_842_437_56).abs() < 1e-9);
    }

    #[test]
    fn welch_matches_scipy() {
        // scipy.stats.ttest_ind([1, 2, 3, 4, 5], [2, 4, 6, 8, 10], equal_var=False)
        // -> statistic -1.8973665961010275, df 5.882352941176471, pvalue 0.10753...
        let t = welch_ttest(&[1., 2., 3., 4., 5.], &[2., 4., 6., 8., 10.]).unwrap();
        assert!((t.statistic + 1.897_366_596_101_027_5).abs() < 1e-12);
        assert!((t.df - 5.882_352_941_176_471).abs() < 1e-12);
        assert!((t.pvalue - 0.1075).abs() < 1e-3, "{}", t.pvalue);
    }

    #[test]
    fn one_sample_matches_scipy() {
        // [1, 2, 3]: mean 2, variance 1, t = 2 / sqrt(1/3) = 2 sqrt(3) on
        // df 2, where the t distribution's CDF has the closed form
        // 1/2 + t / (2 sqrt(2 + t^2)): p = 1 - t / sqrt(2 + t^2).
        let t = one_sample_ttest(&[1.0, 2.0, 3.0]).unwrap();
        let want = 2.0 * 3f64.sqrt();
        assert!((t.statistic - want).abs() < 1e-12);
        assert_eq!(t.df, 2.0);
        assert!((t.pvalue - (1.0 - want / (2.0 + want * want).sqrt())).abs() < 1e-9);
        assert!(matches!(
            one_sample_ttest(&[0.2, 0.2, 0.2]),
            Err(Error::NoVariation { .. })
        ));
        // Equal up to rounding is equal.
        assert!(matches!(
            one_sample_ttest(&[0.3, 0.1 + 0.2, 0.3]),
            Err(Error::NoVariation { .. })
        ));
        assert!(matches!(
            one_sample_ttest(&[0.2]),
            Err(Error::NotEnoughData { got: 1, .. })
        ));
        assert!(one_sample_ttest(&[0.2, f64::NAN]).is_err());
    }

    #[test]
    fn one_sided_below_matches_the_closed_form() {
        // [1, 2, 3] against the bound 4: t = (2 - 4) / sqrt(1/3) = -2 sqrt(3)
        // on df 2, whose CDF is 1/2 + t / (2 sqrt(2 + t^2)).
        let t = one_sample_ttest_below(&[1.0, 2.0, 3.0], 4.0).unwrap();
        let want = -2.0 * 3f64.sqrt();
        assert!((t.statistic - want).abs() < 1e-12);
        assert_eq!(t.df, 2.0);
        let cdf = 0.5 + want / (2.0 * (2.0 + want * want).sqrt());
        assert!((t.pvalue - cdf).abs() < 1e-9, "{} vs {cdf}", t.pvalue);
        // Above the bound the p-value is above one half: nothing shown.
        assert!(
            one_sample_ttest_below(&[1.0, 2.0, 3.0], 1.0)
                .unwrap()
                .pvalue
                > 0.5
        );
        assert!(matches!(
            one_sample_ttest_below(&[1.0], 4.0),
            Err(Error::NotEnoughData { got: 1, .. })
        ));
        assert!(matches!(
            one_sample_ttest_below(&[1.0, 1.0], 4.0),
            Err(Error::NoVariation { .. })
        ));
        assert!(matches!(
            one_sample_ttest_below(&[1.0, 2.0], f64::NAN),
            Err(Error::NonFinite {
                what: "t-test bound",
                ..
            })
        ));
    }

    #[test]
    fn tiny_p_values_keep_precision() {
        let t = two_sided(26.547, 5627.0);
        assert!(t > 0.0 && t < 1e-140, "{t}");
    }

    #[test]
    fn too_few_values_is_an_error() {
        assert!(matches!(
            student_ttest(&[1.0], &[1.0, 2.0]),
            Err(Error::NotEnoughData { got: 1, .. })
        ));
    }
}
