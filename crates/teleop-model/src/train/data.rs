//! The training rows ([`TrainingData`], checked once) and the copy a trainer sees
//! ([`PreparedData`]: standardised when the options ask for it).

use std::borrow::Cow;

use crate::error::{Error, Result};
use crate::network::Mlp;
use crate::standardize::InputStandardizer;

use super::options::ValidTrainOptions;

/// Training rows: `x` is `rows * in_dim` (`state ++ input`), `y` is `rows * out_dim` (action).
#[derive(Debug, Clone, PartialEq)]
pub struct TrainingData {
    x: Vec<f32>,
    y: Vec<f32>,
    in_dim: usize,
    out_dim: usize,
}

impl TrainingData {
    /// Checks shapes and rejects NaN/inf (naming row and column), then copies the data.
    pub fn from_f32(x: &[f32], y: &[f32], in_dim: usize, out_dim: usize) -> Result<Self> {
        Self::build(x.to_vec(), y.to_vec(), in_dim, out_dim)
    }

    /// As [`Self::from_f32`], converting `f64` to `f32` first.
    pub fn from_f64(x: &[f64], y: &[f64], in_dim: usize, out_dim: usize) -> Result<Self> {
        check_finite("x", x.iter().copied(), in_dim)?;
        check_finite("y", y.iter().copied(), out_dim)?;
        Self::build(
            x.iter().map(|&v| v as f32).collect(),
            y.iter().map(|&v| v as f32).collect(),
            in_dim,
            out_dim,
        )
    }

    fn build(x: Vec<f32>, y: Vec<f32>, in_dim: usize, out_dim: usize) -> Result<Self> {
        if in_dim == 0 {
            return Err(Error::InvalidDimension {
                field: "in_dim",
                value: 0,
            });
        }
        if out_dim == 0 {
            return Err(Error::InvalidDimension {
                field: "out_dim",
                value: 0,
            });
        }
        if !x.len().is_multiple_of(in_dim) {
            return Err(Error::RaggedRows {
                what: "x",
                len: x.len(),
                width: in_dim,
            });
        }
        if !y.len().is_multiple_of(out_dim) {
            return Err(Error::RaggedRows {
                what: "y",
                len: y.len(),
                width: out_dim,
            });
        }
        let rows = x.len() / in_dim;
        if y.len() / out_dim != rows {
            return Err(Error::DimensionMismatch {
                what: "y rows",
                expected: rows,
                got: y.len() / out_dim,
            });
        }
        if rows == 0 {
            return Err(Error::NotEnoughData {
                what: "training",
                needed: 1,
                got: 0,
            });
        }
        check_finite("x", x.iter().map(|&v| f64::from(v)), in_dim)?;
        check_finite("y", y.iter().map(|&v| f64::from(v)), out_dim)?;
        Ok(Self {
            x,
            y,
            in_dim,
            out_dim,
        })
    }

    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.x.len() / self.in_dim
    }
    /// Input width (`S + L`).
    pub fn in_dim(&self) -> usize {
        self.in_dim
    }
    /// Target width (`A`).
    pub fn out_dim(&self) -> usize {
        self.out_dim
    }
    /// Inputs, row-major.
    pub fn x(&self) -> &[f32] {
        &self.x
    }
    /// Targets, row-major.
    pub fn y(&self) -> &[f32] {
        &self.y
    }

    /// The same rows with every input column standardised by `standardizer` (fitted on
    /// these or other inputs of the same width); targets unchanged.
    pub fn standardized(&self, standardizer: &InputStandardizer) -> Result<Self> {
        let x = standardizer.apply(&self.x, self.in_dim)?;
        Self::build(x, self.y.clone(), self.in_dim, self.out_dim)
    }
}

fn check_finite(what: &'static str, values: impl Iterator<Item = f64>, width: usize) -> Result<()> {
    for (i, v) in values.enumerate() {
        if !v.is_finite() || (v as f32).is_infinite() {
            return Err(Error::NonFinite {
                what,
                row: i / width.max(1),
                column: i % width.max(1),
                value: v,
            });
        }
    }
    Ok(())
}

/// The rows a trainer sees: standardised once when the options ask for it (an ensemble's
/// members share them), and how to turn the trained network back into one on raw inputs.
pub(crate) struct PreparedData<'a> {
    data: Cow<'a, TrainingData>,
    standardizer: Option<InputStandardizer>,
}

impl<'a> PreparedData<'a> {
    pub(crate) fn new(data: &'a TrainingData, options: &ValidTrainOptions) -> Result<Self> {
        if !options.standardize_inputs() {
            return Ok(Self {
                data: Cow::Borrowed(data),
                standardizer: None,
            });
        }
        let standardizer = InputStandardizer::fit(data.x(), data.in_dim())?;
        Ok(Self {
            data: Cow::Owned(data.standardized(&standardizer)?),
            standardizer: Some(standardizer),
        })
    }

    /// What to train on.
    pub(crate) fn data(&self) -> &TrainingData {
        &self.data
    }

    /// `mlp`, trained on [`Self::data`], as a network on raw inputs.
    pub(crate) fn raw_input_network(&self, mlp: &Mlp) -> Result<Mlp> {
        match &self.standardizer {
            Some(st) => st.fold_into(mlp),
            None => Ok(mlp.clone()),
        }
    }
}

/// Test fixture: `rows` rows of the widths of `config`, inputs uniform in `[-1, 1)` and
/// targets a smooth function of them plus uniform noise of amplitude `noise`.
#[cfg(test)]
pub(super) fn synthetic(
    rows: usize,
    config: crate::config::ControllerConfig,
    seed: u64,
    noise: f32,
) -> TrainingData {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let (i, a) = (config.in_dim(), config.action_dim);
    let mut x = Vec::with_capacity(rows * i);
    let mut y = Vec::with_capacity(rows * a);
    for _ in 0..rows {
        let xr: Vec<f32> = (0..i).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect();
        for j in 0..a {
            let base = (xr[j % i] * 2.0).sin() * 0.5 + 0.3 * xr[(j + 1) % i];
            y.push(base + noise * (rng.random::<f32>() * 2.0 - 1.0));
        }
        x.extend(xr);
    }
    TrainingData::from_f32(&x, &y, i, a).unwrap()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ControllerConfig;
    use crate::train::TrainOptions;

    #[test]
    fn data_errors_name_row_and_column() {
        let mut x = vec![0.0f32; 12];
        x[7] = f32::NAN;
        match TrainingData::from_f32(&x, &[0.0; 4], 3, 1) {
            Err(Error::NonFinite {
                what: "x",
                row: 2,
                column: 1,
                ..
            }) => {}
            other => panic!("{other:?}"),
        }
        assert!(matches!(
            TrainingData::from_f64(&[0.0; 3], &[1e300], 3, 1),
            Err(Error::NonFinite {
                what: "y",
                row: 0,
                column: 0,
                ..
            })
        ));
        assert!(matches!(
            TrainingData::from_f32(&[0.0; 7], &[0.0; 2], 3, 1),
            Err(Error::RaggedRows { .. })
        ));
        assert!(matches!(
            TrainingData::from_f32(&[0.0; 6], &[0.0; 3], 3, 1),
            Err(Error::DimensionMismatch { .. })
        ));
    }

    #[test]
    fn standardized_data_keeps_targets_and_shapes() {
        let data = synthetic(50, ControllerConfig::GRIDWORLD, 1, 0.1);
        let st = InputStandardizer::fit(data.x(), data.in_dim()).unwrap();
        let z = data.standardized(&st).unwrap();
        assert_eq!((z.rows(), z.in_dim(), z.out_dim()), (50, 3, 2));
        assert_eq!(z.y(), data.y());
        assert_eq!(z.x(), st.apply(data.x(), 3).unwrap());
        let narrow = TrainingData::from_f32(&[1.0, 2.0], &[0.0], 2, 1).unwrap();
        assert!(narrow.standardized(&st).is_err());
    }

    #[test]
    fn prepared_data_is_standardised_only_when_asked() {
        let data = synthetic(50, ControllerConfig::GRIDWORLD, 1, 0.1);
        let raw = TrainOptions::default()
            .standardize_inputs(false)
            .check()
            .unwrap();
        let p = PreparedData::new(&data, &raw).unwrap();
        assert_eq!(p.data(), &data);
        let st = TrainOptions::default().check().unwrap();
        let p = PreparedData::new(&data, &st).unwrap();
        let fitted = InputStandardizer::fit(data.x(), 3).unwrap();
        assert_eq!(p.data(), &data.standardized(&fitted).unwrap());
    }
}
