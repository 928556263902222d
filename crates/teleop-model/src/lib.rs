//! Networks of the conformalized teleoperation paper: loading the authors' weights,
//! PyTorch-faithful inference, and fast training.
//!
//! Main types:
//!
//! - [`QuantileController`]: the paper's controller, `state ++ input -> [q_lo | mean | q_hi]`;
//!   [`QuantileController::load`] reads the authors' `epoch_final.safetensors` (or ours),
//!   [`QuantileController::forward_into`] runs one input without allocating
//!   ([`ControllerScratch`], [`QuantileOutput`]).
//! - [`GaussianEnsemble`]: the deep-ensemble baseline, `M` members predicting
//!   `[mean | variance]`, combined per [`CombineMode`] into an [`EnsemblePrediction`].
//! - [`Predictor`]: what a calibrated session asks of any controller, `(state, input) ->
//!   (lower, mean, upper)` in `f64` ([`QuantileOutput`], widths in [`PredictorDims`]);
//!   both networks implement it.
//! - [`AnyPredictor`]: the one predictor type: whatever controller file you have (the
//!   paper's network, your own chain MLP with a JSON sidecar, an ONNX graph with the `onnx`
//!   feature) chosen by the file, an ensemble's members, or the client's own predictions;
//!   [`Engine`] says what computes it.
//! - [`ControllerConfig`] (dimensions `S, L, H, A`), [`ModelMetadata`] (stored in the
//!   safetensors header), [`Mlp`] (the shared six-layer trunk) and the [`Model`] trait.
//! - Training: [`TrainOptions`] checked into [`ValidTrainOptions`], [`TrainingData`],
//!   [`train_controller`] / [`train_ensemble`], or a [`Trainer`] for custom loops; progress
//!   arrives as [`EpochReport`]s through a callback. Optimiser: [`Adam`].
//!
//! Numerics: the inference path accumulates dot products in `f64` from `f32` operands (exact
//! products, summed in input order) and rounds every layer and activation output to `f32`,
//! so it matches PyTorch float32 CPU inference to about one ulp. Its GELU uses a table-driven
//! `f64` erf ([`activations::Erf`], within `1.2e-16` of `libm::erf`) that rounds to the same
//! `f32` as `libm` in all but about one in ten million cases. Training uses `f32` matrix products and fast vectorisable
//! activations.
//!
//! ```
//! use teleop_model::{ControllerConfig, QuantileController, ControllerScratch, QuantileOutput};
//!
//! // A tiny randomly initialised GridWorld controller (no files needed).
//! let net = QuantileController::init(ControllerConfig::GRIDWORLD, 42)?;
//! let mut scratch = ControllerScratch::default();
//! let mut out = QuantileOutput::<f32>::new(2);
//! net.forward_into(&[3.0, 4.0], &[1.0], &mut scratch, &mut out)?;
//! assert_eq!(out.mean().len(), 2);
//! assert!(out.lower().iter().chain(out.upper()).all(|v| v.is_finite()));
//! // Wrong lengths are errors, not panics.
//! assert!(net.forward_into(&[3.0], &[1.0], &mut scratch, &mut out).is_err());
//! # Ok::<(), teleop_model::Error>(())
//! ```
#![deny(missing_docs)]

pub mod activations;
pub mod adam;
pub mod any;
pub mod chain;
pub mod config;
pub mod controller;
pub mod ensemble;
pub mod error;
pub mod io;
pub mod load_options;
pub mod network;
#[cfg(feature = "onnx")]
pub mod onnx;
pub mod output;
pub mod predictor;
pub mod standardize;
pub mod train;

pub use adam::{Adam, AdamConfig};
pub use any::{
    AnyPredictor, AnyScratch, CONTROLLER_EXTENSIONS, CONTROLLER_EXTENSIONS_TEXT, Engine,
    PredictorInfo, is_onnx,
};
pub use chain::{ChainController, ChainScratch, OutputLayout, Sidecar};
pub use config::{ControllerConfig, ModelMetadata, NetworkKind, VarianceHead};
pub use controller::{ControllerScratch, QuantileController};
pub use ensemble::{
    CombineMode, DEFAULT_MEMBERS, EnsemblePrediction, EnsembleScratch, GaussianEnsemble,
    TrainedEnsemble, train_ensemble,
};
pub use error::{Error, Result};
pub use load_options::LoadOptions;
pub use network::{Activation, ForwardScratch, Linear, Mlp, Model};
#[cfg(feature = "onnx")]
pub use onnx::{OnnxController, OnnxEngine, OnnxScratch};
pub use output::QuantileOutput;
pub use predictor::{
    ClientPredictor, MAX_CLIENT_WIDTH, Predictor, PredictorDims, PredictorKind, check_f32_range,
};
pub use standardize::InputStandardizer;
pub use train::{
    ChainShape, EpochReport, FineTuned, Objective, REPLAY_SHARE_MAX, TrainOptions, Trained,
    Trainer, TrainingData, ValidTrainOptions, fine_tune, forward_rows_fast, train_chain,
    train_controller,
};

#[cfg(test)]
mod tests {
    fn assert_send_sync<T: Send + Sync>() {}

    #[test]
    fn public_types_are_send_and_sync() {
        assert_send_sync::<super::QuantileController>();
        assert_send_sync::<super::GaussianEnsemble>();
        assert_send_sync::<super::AnyPredictor>();
        assert_send_sync::<super::Trainer>();
        assert_send_sync::<super::Error>();
    }
}
