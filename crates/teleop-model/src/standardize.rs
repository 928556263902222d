//! Input standardisation for training, folded back into the first layer.
//!
//! The paper's inputs live on very different scales: joint angles are of order 1 rad, the
//! joystick input `u = 10 (dx, dy)` of order 1e-2 (half the rows are still, |u| ~ 1e-5), and
//! GridWorld positions run to 24. With Adam's per-step size of about `lr` the first layer
//! needs thousands of steps before it can use a 1e-2 input at all. Training on columns
//! rescaled to mean 0 and standard deviation 1 is the same model under another
//! parameterisation; after training, [`InputStandardizer::fold_into`] rewrites the first
//! layer so the saved network takes raw inputs, exactly like the authors' weights.

use crate::error::{Error, Result};
use crate::network::{Linear, Mlp};
use crate::train::TrainingData;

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
    /// Mean and (population) standard deviation of every input column of `data`.
    pub fn fit(data: &TrainingData) -> Self {
        let (w, n) = (data.in_dim(), data.rows().max(1) as f64);
        let mut mean = vec![0.0f64; w];
        for row in data.x().chunks_exact(w) {
            for (m, &v) in mean.iter_mut().zip(row) {
                *m += f64::from(v);
            }
        }
        mean.iter_mut().for_each(|m| *m /= n);
        let mut var = vec![0.0f64; w];
        for row in data.x().chunks_exact(w) {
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
        Self { mean, scale }
    }

    /// Column means.
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }

    /// Column scales (standard deviations; 1 for constant columns).
    pub fn scale(&self) -> &[f64] {
        &self.scale
    }

    /// `data` with every input column standardised; targets unchanged.
    pub fn apply(&self, data: &TrainingData) -> Result<TrainingData> {
        let w = self.check_width(data.in_dim())?;
        let x: Vec<f32> = data
            .x()
            .chunks_exact(w)
            .flat_map(|row| {
                row.iter()
                    .zip(self.mean.iter().zip(&self.scale))
                    .map(|(&v, (m, s))| ((f64::from(v) - m) / s) as f32)
            })
            .collect();
        TrainingData::from_f32(&x, data.y(), w, data.out_dim())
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
        Mlp::try_new(layers)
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{ControllerConfig, NetworkKind};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn data() -> TrainingData {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        // Joint-like columns near 2 rad, tiny input columns, one constant column.
        let x: Vec<f32> = (0..200)
            .flat_map(|_| {
                let mut row: Vec<f32> = (0..7).map(|_| 2.0 + 0.3 * rng.random::<f32>()).collect();
                row.extend([0.01 * rng.random::<f32>(), -0.02 * rng.random::<f32>(), 1.0]);
                row
            })
            .collect();
        let y = vec![0.0f32; 200 * 7];
        TrainingData::from_f32(&x, &y, 10, 7).unwrap()
    }

    #[test]
    fn standardised_columns_have_mean_zero_and_unit_spread() {
        let d = data();
        let st = InputStandardizer::fit(&d);
        assert_eq!(st.scale()[9], 1.0, "constant column only centred");
        let z = st.apply(&d).unwrap();
        let again = InputStandardizer::fit(&z);
        for (m, s) in again.mean().iter().zip(again.scale()).take(9) {
            assert!(m.abs() < 1e-5, "mean {m}");
            assert!((s - 1.0).abs() < 1e-4, "scale {s}");
        }
        assert_eq!(again.mean()[9], 0.0);
    }

    #[test]
    fn folded_network_on_raw_inputs_matches_network_on_standardised_inputs() {
        let d = data();
        let st = InputStandardizer::fit(&d);
        let z = st.apply(&d).unwrap();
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
            let raw: Vec<f64> = d.x()[r * 10..(r + 1) * 10]
                .iter()
                .map(|&v| f64::from(v))
                .collect();
            let std: Vec<f64> = z.x()[r * 10..(r + 1) * 10]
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
    fn standardising_lets_training_use_a_tiny_input() {
        // GridWorld-shaped net; the action is the sign of a 1e-2-scale input, as the
        // joystick input u of the 7-DoF data.
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let (mut x, mut y) = (Vec::new(), Vec::new());
        for _ in 0..2000 {
            let u = 0.02 * (rng.random::<f32>() - 0.5);
            x.extend([rng.random::<f32>() * 20.0, rng.random::<f32>() * 20.0, u]);
            let a = if u > 0.0 { 1.0 } else { -1.0 };
            y.extend([a, -a]);
        }
        let data = TrainingData::from_f32(&x, &y, 3, 2).unwrap();
        let loss = |standardize: bool| {
            let options = crate::train::TrainOptions::default()
                .epochs(60)
                .batch_size(256)
                .seed(1)
                .standardize_inputs(standardize)
                .check()
                .unwrap();
            crate::train::train_controller(
                ControllerConfig::GRIDWORLD,
                &data,
                &options,
                &mut |_| {},
            )
            .unwrap()
            .history
            .last()
            .unwrap()
            .train_loss
        };
        let (raw, standardized) = (loss(false), loss(true));
        assert!(
            standardized < 0.5 * raw,
            "standardised {standardized} vs raw {raw}"
        );
    }

    #[test]
    fn widths_must_match() {
        let st = InputStandardizer::fit(&data());
        let other = TrainingData::from_f32(&[1.0, 2.0], &[0.0], 2, 1).unwrap();
        assert!(st.apply(&other).is_err());
        let mlp = Mlp::init(
            &ControllerConfig::GRIDWORLD,
            NetworkKind::Quantile,
            &mut ChaCha8Rng::seed_from_u64(1),
        );
        assert!(st.fold_into(&mlp).is_err());
    }
}
