//! What to train and how: the [`Objective`], and [`TrainOptions`] checked once into
//! [`ValidTrainOptions`].

use crate::adam::{Adam, AdamConfig};
use crate::error::{Error, Result};

/// What the network is trained to minimise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Objective {
    /// Quantile controller: output `[q_lo | mean | q_hi]`, miscoverage `alpha` in `(0, 1)`.
    Quantile {
        /// Target miscoverage; the quantiles are `alpha/2` and `1 - alpha/2`.
        alpha: f64,
    },
    /// Gaussian member: output `[mean | raw]`, `var = softplus(raw) + 1e-6`.
    GaussianNll,
}

impl Objective {
    /// Output columns per target column: 3 (`[q_lo | mean | q_hi]`) or 2 (`[mean | raw]`).
    pub(super) fn output_factor(self) -> usize {
        match self {
            Self::Quantile { .. } => 3,
            Self::GaussianNll => 2,
        }
    }
}

/// Unchecked training settings; turn them into [`ValidTrainOptions`] with [`Self::check`].
#[derive(Debug, Clone, PartialEq)]
pub struct TrainOptions {
    epochs: usize,
    batch_size: usize,
    lr: f64,
    alpha: f64,
    seed: u64,
    validation_fraction: f64,
    lr_step_size: usize,
    lr_gamma: f64,
    threads: usize,
    adam: AdamConfig,
    standardize_inputs: bool,
}

impl Default for TrainOptions {
    fn default() -> Self {
        Self {
            epochs: 20,
            batch_size: 4064,
            lr: 0.01,
            alpha: 0.1,
            seed: 0,
            validation_fraction: 0.0,
            lr_step_size: 0,
            lr_gamma: 0.1,
            threads: 2,
            adam: AdamConfig::default(),
            standardize_inputs: true,
        }
    }
}

impl TrainOptions {
    /// Number of passes over the training rows. Default 20 (the authors' 7-DoF configs); `>= 1`.
    pub fn epochs(mut self, v: usize) -> Self {
        self.epochs = v;
        self
    }
    /// Rows per Adam step; the last batch of an epoch may be smaller. Default 4064; `>= 1`.
    pub fn batch_size(mut self, v: usize) -> Self {
        self.batch_size = v;
        self
    }
    /// Adam learning rate. Default 0.01; finite, `> 0`.
    pub fn lr(mut self, v: f64) -> Self {
        self.lr = v;
        self
    }
    /// Miscoverage of the quantile head (quantiles `alpha/2`, `1 - alpha/2`). Default 0.1; in `(0, 1)`.
    pub fn alpha(mut self, v: f64) -> Self {
        self.alpha = v;
        self
    }
    /// Seed for initialisation, validation split and shuffling. Default 0; any `u64`.
    pub fn seed(mut self, v: u64) -> Self {
        self.seed = v;
        self
    }
    /// Fraction of rows held out for validation. Default 0 (none); in `[0, 1)`.
    pub fn validation_fraction(mut self, v: f64) -> Self {
        self.validation_fraction = v;
        self
    }
    /// Multiply the learning rate by [`Self::lr_gamma`] every this many epochs (PyTorch
    /// `StepLR`, stepped per epoch). Default 0 (constant rate); any value.
    pub fn lr_step_size(mut self, v: usize) -> Self {
        self.lr_step_size = v;
        self
    }
    /// Decay factor of the step schedule. Default 0.1; in `(0, 1]`.
    pub fn lr_gamma(mut self, v: f64) -> Self {
        self.lr_gamma = v;
        self
    }
    /// Worker threads per step (results do not depend on it). Default 2; `>= 1`.
    pub fn threads(mut self, v: usize) -> Self {
        self.threads = v;
        self
    }
    /// Adam hyper-parameters. Default PyTorch's (0.9, 0.999, 1e-8).
    pub fn adam(mut self, v: AdamConfig) -> Self {
        self.adam = v;
        self
    }
    /// Train on inputs standardised to mean 0 and unit spread, then fold the scaling into the
    /// first layer so the saved network still takes raw inputs
    /// ([`InputStandardizer`](crate::InputStandardizer)).
    /// Default `true`; `false` trains on the raw inputs, as the authors did.
    pub fn standardize_inputs(mut self, v: bool) -> Self {
        self.standardize_inputs = v;
        self
    }

    /// Checks every setting once.
    pub fn check(self) -> Result<ValidTrainOptions> {
        let pos = |name: &'static str, v: usize| {
            if v == 0 {
                Err(Error::InvalidParameter {
                    name,
                    value: 0.0,
                    range: ">= 1",
                })
            } else {
                Ok(())
            }
        };
        pos("epochs", self.epochs)?;
        pos("batch_size", self.batch_size)?;
        pos("threads", self.threads)?;
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return Err(Error::InvalidParameter {
                name: "lr",
                value: self.lr,
                range: "(0, inf)",
            });
        }
        if !(self.alpha > 0.0 && self.alpha < 1.0) {
            return Err(Error::InvalidParameter {
                name: "alpha",
                value: self.alpha,
                range: "(0, 1)",
            });
        }
        if !(0.0..1.0).contains(&self.validation_fraction) {
            return Err(Error::InvalidParameter {
                name: "validation_fraction",
                value: self.validation_fraction,
                range: "[0, 1)",
            });
        }
        if !(self.lr_gamma > 0.0 && self.lr_gamma <= 1.0) {
            return Err(Error::InvalidParameter {
                name: "lr_gamma",
                value: self.lr_gamma,
                range: "(0, 1]",
            });
        }
        Adam::try_new(0, self.adam)?;
        Ok(ValidTrainOptions(self))
    }
}

/// Training settings that passed [`TrainOptions::check`].
#[derive(Debug, Clone, PartialEq)]
pub struct ValidTrainOptions(TrainOptions);

impl ValidTrainOptions {
    /// Epochs.
    pub fn epochs(&self) -> usize {
        self.0.epochs
    }
    /// Batch size.
    pub fn batch_size(&self) -> usize {
        self.0.batch_size
    }
    /// Base learning rate.
    pub fn lr(&self) -> f64 {
        self.0.lr
    }
    /// Quantile miscoverage.
    pub fn alpha(&self) -> f64 {
        self.0.alpha
    }
    /// Seed.
    pub fn seed(&self) -> u64 {
        self.0.seed
    }
    /// Validation fraction.
    pub fn validation_fraction(&self) -> f64 {
        self.0.validation_fraction
    }
    /// Worker threads.
    pub fn threads(&self) -> usize {
        self.0.threads
    }
    /// Whether inputs are standardised during training.
    pub fn standardize_inputs(&self) -> bool {
        self.0.standardize_inputs
    }
    /// Learning rate used in `epoch` (0-based) under the step schedule.
    pub fn lr_at_epoch(&self, epoch: usize) -> f64 {
        match epoch.checked_div(self.0.lr_step_size) {
            None => self.0.lr,
            Some(k) => self.0.lr * self.0.lr_gamma.powi(i32::try_from(k).unwrap_or(i32::MAX)),
        }
    }
    /// The same options with another seed (ensemble members).
    pub fn with_seed(&self, seed: u64) -> Self {
        let mut o = self.0.clone();
        o.seed = seed;
        Self(o)
    }
}

/// Adam settings of validated options (crate-internal).
pub(crate) fn adam_config(options: &ValidTrainOptions) -> AdamConfig {
    options.0.adam
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn options_are_checked() {
        assert!(TrainOptions::default().epochs(0).check().is_err());
        assert!(TrainOptions::default().alpha(1.0).check().is_err());
        assert!(TrainOptions::default().lr(-1.0).check().is_err());
        assert!(
            TrainOptions::default()
                .validation_fraction(1.0)
                .check()
                .is_err()
        );
        let o = TrainOptions::default().lr_step_size(200).check().unwrap();
        assert_eq!(o.lr_at_epoch(199), 0.01);
        assert!((o.lr_at_epoch(200) - 0.001).abs() < 1e-15);
        assert_eq!(o.batch_size(), 4064);
    }
}
