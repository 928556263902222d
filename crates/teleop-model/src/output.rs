//! The one output type of every model: [`QuantileOutput`].

/// What a quantile regressor predicts: `lower`, `mean` and `upper`, `A`
/// values each. The one output type of every model: `f32` as a network
/// computes it ([`crate::QuantileController::forward_into`]), `f64` as the
/// calibrator reads it ([`crate::Predictor::predict_into`], the default), and
/// row-major `rows * A` values per field for a batch
/// ([`crate::QuantileController::forward_batch`], [`Self::row`]). Reused from step to
/// step, so predicting allocates nothing.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct QuantileOutput<T = f64> {
    /// Lower bound (the `alpha/2` quantile `q_lo` of a quantile regressor).
    pub lower: Vec<T>,
    /// Point prediction: the action to execute.
    pub mean: Vec<T>,
    /// Upper bound (the `1 - alpha/2` quantile `q_hi`).
    pub upper: Vec<T>,
}

impl<T: Copy + Default> QuantileOutput<T> {
    /// A zeroed output of `len` values per field (`A`, or `rows * A`).
    pub fn new(len: usize) -> Self {
        Self {
            lower: vec![T::default(); len],
            mean: vec![T::default(); len],
            upper: vec![T::default(); len],
        }
    }

    /// The lower bounds.
    pub fn lower(&self) -> &[T] {
        &self.lower
    }

    /// The point predictions.
    pub fn mean(&self) -> &[T] {
        &self.mean
    }

    /// The upper bounds.
    pub fn upper(&self) -> &[T] {
        &self.upper
    }

    /// `(lower, mean, upper)` of row `i` of a batch `action_dim` wide, or
    /// `None` past the end.
    pub fn row(&self, i: usize, action_dim: usize) -> Option<(&[T], &[T], &[T])> {
        let r = i.checked_mul(action_dim)?..(i + 1).checked_mul(action_dim)?;
        Some((
            self.lower.get(r.clone())?,
            self.mean.get(r.clone())?,
            self.upper.get(r)?,
        ))
    }

    pub(crate) fn resize(&mut self, a: usize) {
        for v in [&mut self.lower, &mut self.mean, &mut self.upper] {
            v.resize(a, T::default());
        }
    }

    /// Splits a raw network output `[lower | mean | upper]` (`3A` values).
    pub(crate) fn fill_from(&mut self, raw: &[T], a: usize) {
        self.resize(a);
        self.lower.copy_from_slice(&raw[..a]);
        self.mean.copy_from_slice(&raw[a..2 * a]);
        self.upper.copy_from_slice(&raw[2 * a..3 * a]);
    }
}
