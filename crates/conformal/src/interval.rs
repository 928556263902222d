//! Predictions from a quantile regressor and the calibrated intervals built on them.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// One multi-output prediction of a quantile regressor: per dimension the
/// lower quantile `q_lo`, the point prediction and the upper quantile `q_hi`.
///
/// Borrowed so that a control loop can pass its own buffers without copying.
#[derive(Debug, Clone, Copy)]
pub struct QuantilePrediction<'a> {
    /// Predicted `alpha/2` quantile per dimension.
    pub lower: &'a [f64],
    /// Predicted mean (point prediction) per dimension.
    pub mean: &'a [f64],
    /// Predicted `1 - alpha/2` quantile per dimension.
    pub upper: &'a [f64],
}

impl<'a> QuantilePrediction<'a> {
    /// Bundles the three vectors; checked by [`QuantilePrediction::check`].
    pub fn new(lower: &'a [f64], mean: &'a [f64], upper: &'a [f64]) -> Self {
        Self { lower, mean, upper }
    }

    /// Output dimension.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Checks lengths against `dim` and that every value is finite.
    /// With `reject_crossed`, also that `lower <= upper` in every dimension.
    pub fn check(&self, dim: usize, reject_crossed: bool) -> Result<()> {
        check_vector("lower", self.lower, dim)?;
        check_vector("mean", self.mean, dim)?;
        check_vector("upper", self.upper, dim)?;
        if reject_crossed {
            for (index, (&lower, &upper)) in self.lower.iter().zip(self.upper).enumerate() {
                if lower > upper {
                    return Err(Error::QuantilesCrossed {
                        index,
                        lower,
                        upper,
                    });
                }
            }
        }
        Ok(())
    }
}

/// Checks a vector's length and that all its values are finite.
pub fn check_vector(what: &'static str, v: &[f64], expected: usize) -> Result<()> {
    if v.len() != expected {
        return Err(Error::DimensionMismatch {
            what,
            expected,
            got: v.len(),
        });
    }
    match v.iter().position(|x| !x.is_finite()) {
        Some(index) => Err(Error::NonFinite {
            what,
            index,
            value: v[index],
        }),
        None => Ok(()),
    }
}

/// What kind of set an interval is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum IntervalKind {
    /// A finite box `[lower, upper]` in every dimension.
    Bounded,
    /// The whole space: the calibrator cannot bound the action (alpha_t <= 0,
    /// or too few scores for the requested quantile). Covers every truth.
    Unbounded,
    /// The empty set (alpha_t >= 1). Covers nothing.
    Empty,
}

impl IntervalKind {
    /// Whether `truth` lies in the (closed) box `[lower, upper]` of this
    /// kind in every dimension: `!err_t` (paper eq. 10).
    pub fn contains(self, lower: &[f64], upper: &[f64], truth: &[f64]) -> bool {
        match self {
            IntervalKind::Unbounded => true,
            IntervalKind::Empty => false,
            IntervalKind::Bounded => truth
                .iter()
                .zip(lower.iter().zip(upper))
                .all(|(y, (lo, hi))| lo <= y && y <= hi),
        }
    }

    /// The size of the box `[lower, upper]` of this kind: the length averaged
    /// over dimensions (paper eq. 13), `inf` when unbounded, 0 when empty.
    pub fn size(self, lower: &[f64], upper: &[f64]) -> f64 {
        match self {
            IntervalKind::Unbounded => f64::INFINITY,
            IntervalKind::Empty => 0.0,
            IntervalKind::Bounded => {
                let sum: f64 = upper.iter().zip(lower).map(|(h, l)| h - l).sum();
                sum / lower.len() as f64
            }
        }
    }
}

/// A calibrated prediction interval, one `[lower, upper]` per dimension.
///
/// Owned and reused between steps so the hot path does not allocate.
#[derive(Debug, Clone, PartialEq)]
pub struct Interval {
    /// Lower bound per dimension (`-inf` when unbounded).
    pub lower: Vec<f64>,
    /// Upper bound per dimension (`+inf` when unbounded).
    pub upper: Vec<f64>,
    /// Bounded, unbounded or empty.
    pub kind: IntervalKind,
    /// The multiplicative (or additive) expansion `lambda_t` applied; `inf`
    /// when unbounded, `NaN` when empty.
    pub lambda: f64,
}

impl Interval {
    /// An interval of dimension `dim`, initially unbounded.
    pub fn new(dim: usize) -> Self {
        Self {
            lower: vec![f64::NEG_INFINITY; dim],
            upper: vec![f64::INFINITY; dim],
            kind: IntervalKind::Unbounded,
            lambda: f64::INFINITY,
        }
    }

    /// Output dimension.
    pub fn dim(&self) -> usize {
        self.lower.len()
    }

    /// Whether `truth` lies in the (closed) interval in every dimension.
    pub fn contains(&self, truth: &[f64]) -> bool {
        self.kind.contains(&self.lower, &self.upper, truth)
    }

    /// Interval size: the length averaged over dimensions (paper eq. 13): `inf` when
    /// unbounded, 0 when empty.
    pub fn size(&self) -> f64 {
        self.kind.size(&self.lower, &self.upper)
    }

    /// Scalar uncertainty `U = ||upper - lower||_2` (paper eq. 11): `inf` when
    /// unbounded, 0 when empty.
    pub fn uncertainty(&self) -> f64 {
        match self.kind {
            IntervalKind::Unbounded => f64::INFINITY,
            IntervalKind::Empty => 0.0,
            IntervalKind::Bounded => self
                .upper
                .iter()
                .zip(&self.lower)
                .map(|(h, l)| (h - l) * (h - l))
                .sum::<f64>()
                .sqrt(),
        }
    }

    pub(crate) fn set_unbounded(&mut self) {
        self.lower.fill(f64::NEG_INFINITY);
        self.upper.fill(f64::INFINITY);
        self.kind = IntervalKind::Unbounded;
        self.lambda = f64::INFINITY;
    }

    pub(crate) fn set_empty(&mut self, mean: &[f64]) {
        self.lower.copy_from_slice(mean);
        self.upper.copy_from_slice(mean);
        self.kind = IntervalKind::Empty;
        self.lambda = f64::NAN;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kinds_cover_as_documented() {
        let mut i = Interval::new(2);
        assert!(i.contains(&[1e300, -1e300]));
        assert_eq!(i.uncertainty(), f64::INFINITY);
        i.set_empty(&[0.0, 0.0]);
        assert!(!i.contains(&[0.0, 0.0]));
        assert_eq!(i.size(), 0.0);
        i.lower = vec![-1.0, 0.0];
        i.upper = vec![2.0, 4.0];
        i.kind = IntervalKind::Bounded;
        assert!(i.contains(&[2.0, 0.0]), "closed at both ends");
        assert!(!i.contains(&[2.0 + 1e-12, 0.0]));
        assert_eq!(i.size(), 3.5);
        assert_eq!(i.uncertainty(), 5.0);
    }

    #[test]
    fn prediction_check_rejects_bad_input() {
        let ok = [0.0, 1.0];
        assert!(
            QuantilePrediction::new(&ok, &ok, &ok)
                .check(2, true)
                .is_ok()
        );
        assert!(matches!(
            QuantilePrediction::new(&ok, &ok, &[1.0]).check(2, true),
            Err(Error::DimensionMismatch { what: "upper", .. })
        ));
        assert!(matches!(
            QuantilePrediction::new(&ok, &[0.0, f64::NAN], &ok).check(2, true),
            Err(Error::NonFinite {
                what: "mean",
                index: 1,
                ..
            })
        ));
        assert!(matches!(
            QuantilePrediction::new(&[0.0, 2.0], &ok, &ok).check(2, true),
            Err(Error::QuantilesCrossed { index: 1, .. })
        ));
        assert!(
            QuantilePrediction::new(&[0.0, 2.0], &ok, &ok)
                .check(2, false)
                .is_ok()
        );
    }
}
