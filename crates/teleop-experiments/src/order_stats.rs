//! Order statistics of samples: the quantile and median the report and the
//! derived beta use, each one of the sample's values (no interpolation).

/// The `q` quantile of the finite values of `values`: the smallest value
/// with at least a fraction `q` of them at or below it (the inverse of the
/// empirical CDF, so it is one of the values). `None` for no finite value or
/// `q` outside [0, 1].
pub fn quantile(values: &[f64], q: f64) -> Option<f64> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() || !(0.0..=1.0).contains(&q) {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let rank = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len());
    Some(v[rank - 1])
}

/// The middle of the non-NaN values of `v` (the lower middle of an even
/// count, so it is one of the values); `None` for none.
pub fn median(v: &[f64]) -> Option<f64> {
    let mut s: Vec<f64> = v.iter().copied().filter(|x| !x.is_nan()).collect();
    s.sort_by(f64::total_cmp);
    s.get(s.len().checked_sub(1)? / 2).copied()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantile_is_the_inverse_empirical_cdf() {
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(quantile(&v, 0.95), Some(95.0));
        assert_eq!(quantile(&v, 1.0), Some(100.0));
        assert_eq!(quantile(&v, 0.0), Some(1.0));
        assert_eq!(
            quantile(&[3.0, f64::INFINITY, 1.0, f64::NAN], 0.5),
            Some(1.0)
        );
        assert_eq!(quantile(&[f64::INFINITY], 0.5), None);
        assert_eq!(quantile(&v, 1.5), None);
    }

    #[test]
    fn median_is_the_lower_middle() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), Some(2.0));
        assert_eq!(median(&[f64::NAN, 5.0]), Some(5.0));
        assert_eq!(median(&[]), None);
    }
}
