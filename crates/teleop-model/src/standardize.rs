//! Input standardisation for training, folded back into the first layer.
//!
//! The paper's inputs live on very different scales: joint angles are of order 1 rad, the
//! joystick input `u = 10 (dx, dy)` of order 1e-2 (half the rows are still, |u| ~ 1e-5), and
//! GridWorld positions run to 24. With Adam's per-step size of about `lr` the first layer
//! needs thousands of steps before it can use a 1e-2 input at all. Training on columns
//! rescaled to mean 0 and standard deviation 1 is the same model under another
//! parameterisation; after training, [`InputStandardizer::fold_into`] rewrites the first
//! layer so the saved network takes raw inputs, exactly like the authors' weights.
//!
//! The standardiser works on plain row-major `f32` inputs (`rows * width` values) and
//! knows nothing of training; [`TrainingData::standardized`](crate::TrainingData::standardized)
//! applies it to a training set.

use crate::error::{Error, Result};
use crate::network::{Linear, Mlp};

/// Per-column mean and scale of the training inputs.
#[derive(Debug, Clone, PartialEq)]
pub struct InputStandardizer {
    mean: Vec<f64>,
    scale: Vec<f64>,
}

/// Columns whose spread is below this are only centred (constant inputs such as GridWorld's
/// `h = 1` carry no information and must not be divided by ~0).
const MIN_SCALE: f64 = 1e-12;

impl InputStandardizer {
    /// Mean and (population) standard deviation of every column of the row-major inputs `x`
    /// (`rows * width` values, `width >= 1`). An empty `x` gives means 0 and scales 1.
    pub fn fit(x: &[f32], width: usize) -> Result<Self> {
        check_rows(x, width)?;
        let (w, n) = (width, (x.len() / width).max(1) as f64);
        let mut mean = vec![0.0f64; w];
        for row in x.chunks_exact(w) {
            for (m, &v) in mean.iter_mut().zip(row) {
                *m += f64::from(v);
            }
        }
        mean.iter_mut().for_each(|m| *m /= n);
        let mut var = vec![0.0f64; w];
        for row in x.chunks_exact(w) {
            for ((s, &v), m) in var.iter_mut().zip(row).zip(&mean) {
                let d = f64::from(v) - m;
                *s += d * d;
            }
        }
        let scale = var
            .iter()
            .map(|s| {
                let sd = (s / n).sqrt();
                if sd > MIN_SCALE { sd } else { 1.0 }
            })
            .collect();
        Ok(Self { mean, scale })
    }

    /// Column means.
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }

    /// Column scales (standard deviations; 1 for constant columns).
    pub fn scale(&self) -> &[f64] {
        &self.scale
    }

    /// Number of columns.
    pub fn width(&self) -> usize {
        self.mean.len()
    }

    /// The row-major inputs `x` (`rows * width` values) with every column standardised,
    /// `(x - mean) / scale` computed in `f64` and rounded to `f32`; `width` must be
    /// [`Self::width`].
    pub fn apply(&self, x: &[f32], width: usize) -> Result<Vec<f32>> {
        let w = self.check_width(width)?;
        check_rows(x, w)?;
        Ok(x.chunks_exact(w)
            .flat_map(|row| {
                row.iter()
                    .zip(self.mean.iter().zip(&self.scale))
                    .map(|(&v, (m, s))| ((f64::from(v) - m) / s) as f32)
            })
            .collect())
    }

    /// The network that gives on raw inputs what `mlp` gives on standardised ones:
    /// `W' = W / s` and `b' = b - W' m` in the first layer (computed in `f64`).
    pub fn fold_into(&self, mlp: &Mlp) -> Result<Mlp> {
        let mut layers = mlp.layers().to_vec();
        let Some(first) = layers.first() else {
            return Err(Error::DimensionMismatch {
                what: "network layers",
                expected: 1,
                got: 0,
            });
        };
        let (o, i) = (first.out_dim(), self.check_width(first.in_dim())?);
        let mut weight = Vec::with_capacity(o * i);
        let mut bias = Vec::with_capacity(o);
        for (row, &b) in first.weight().chunks_exact(i).zip(first.bias()) {
            let mut shift = 0.0f64;
            for ((&w, m), s) in row.iter().zip(&self.mean).zip(&self.scale) {
                let folded = f64::from(w) / s;
                shift += folded * m;
                weight.push(folded as f32);
            }
            bias.push((f64::from(b) - shift) as f32);
        }
        layers[0] = Linear::try_new(o, i, weight, bias)?;
        Mlp::chain(layers, mlp.activations().to_vec())
    }

    fn check_width(&self, width: usize) -> Result<usize> {
        if width == self.mean.len() {
            Ok(width)
        } else {
            Err(Error::DimensionMismatch {
                what: "standardised input width",
                expected: self.mean.len(),
                got: width,
            })
        }
    }
}

/// `x` must be whole rows of `width >= 1` values.
fn check_rows(x: &[f32], width: usize) -> Result<()> {
    if width == 0 {
        return Err(Error::InvalidDimension {
            field: "width",
            value: 0,
        });
    }
    if !x.len().is_multiple_of(width) {
        return Err(Error::RaggedRows {
            what: "x",
            len: x.len(),
            width,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{ControllerConfig, NetworkKind};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// 200 rows of 10 columns: joint-like columns near 2 rad, two tiny input columns and
    /// one constant column.
    fn inputs() -> Vec<f32> {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        (0..200)
            .flat_map(|_| {
                let mut row: Vec<f32> = (0..7).map(|_| 2.0 + 0.3 * rng.random::<f32>()).collect();
                row.extend([0.01 * rng.random::<f32>(), -0.02 * rng.random::<f32>(), 1.0]);
                row
            })
            .collect()
    }

    #[test]
    fn standardised_columns_have_mean_zero_and_unit_spread() {
        let x = inputs();
        let st = InputStandardizer::fit(&x, 10).unwrap();
        assert_eq!(st.width(), 10);
        assert_eq!(st.scale()[9], 1.0, "constant column only centred");
        let z = st.apply(&x, 10).unwrap();
        assert_eq!(z.len(), x.len());
        let again = InputStandardizer::fit(&z, 10).unwrap();
        for (m, s) in again.mean().iter().zip(again.scale()).take(9) {
            assert!(m.abs() < 1e-5, "mean {m}");
            assert!((s - 1.0).abs() < 1e-4, "scale {s}");
        }
        assert_eq!(again.mean()[9], 0.0);
    }

    #[test]
    fn folded_network_on_raw_inputs_matches_network_on_standardised_inputs() {
        let x = inputs();
        let st = InputStandardizer::fit(&x, 10).unwrap();
        let z = st.apply(&x, 10).unwrap();
        let config = ControllerConfig {
            state_dim: 7,
            input_dim: 3,
            ..ControllerConfig::PAPER_7DOF
        };
        let mlp = Mlp::init(
            &config,
            NetworkKind::Quantile,
            &mut ChaCha8Rng::seed_from_u64(1),
        );
        let folded = st.fold_into(&mlp).unwrap();
        for r in 0..20 {
            let raw: Vec<f64> = x[r * 10..(r + 1) * 10]
                .iter()
                .map(|&v| f64::from(v))
                .collect();
            let std: Vec<f64> = z[r * 10..(r + 1) * 10]
                .iter()
                .map(|&v| f64::from(v))
                .collect();
            let a = folded.forward_f64(&raw).unwrap();
            let b = mlp.forward_f64(&std).unwrap();
            for (x, y) in a.iter().zip(&b) {
                assert!((x - y).abs() < 1e-5 * (1.0 + y.abs()), "{x} vs {y}");
            }
        }
    }

    #[test]
    fn widths_must_match() {
        let st = InputStandardizer::fit(&inputs(), 10).unwrap();
        assert!(matches!(
            st.apply(&[1.0, 2.0], 2),
            Err(Error::DimensionMismatch { .. })
        ));
        assert!(matches!(
            st.apply(&[1.0; 15], 10),
            Err(Error::RaggedRows { .. })
        ));
        assert!(matches!(
            InputStandardizer::fit(&[1.0; 3], 0),
            Err(Error::InvalidDimension { .. })
        ));
        assert!(matches!(
            InputStandardizer::fit(&[1.0; 3], 2),
            Err(Error::RaggedRows { .. })
        ));
        let mlp = Mlp::init(
            &ControllerConfig::GRIDWORLD,
            NetworkKind::Quantile,
            &mut ChaCha8Rng::seed_from_u64(1),
        );
        assert!(st.fold_into(&mlp).is_err());
    }
}
