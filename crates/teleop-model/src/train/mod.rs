//! Training: losses, a fast batched forward/backward in `f32`, Adam, and the epoch loop.
//!
//! Quantile loss (the paper's): `MSE(mean, y) + pinball(alpha/2; q_lo, y) + pinball(1 - alpha/2;
//! q_hi, y)`, each a mean over all `batch * A` elements, with
//! `pinball(tau; q, y) = max(tau (y - q), (tau - 1)(y - q))`.
//! Gaussian loss (ensemble members): `mean(0.5 (ln var + (y - mu)^2 / var))`, with
//! `var = softplus(raw) + 1e-6`.
//!
//! The batch is cut into fixed chunks of [`CHUNK_ROWS`] rows, processed on up to `threads`
//! threads; chunk gradients are summed in chunk order, so results do not depend on the
//! number of threads and the same seed and data give bit-identical weights.
//! Within a chunk the buffers are feature-major and the products use small register-blocked
//! kernels that vectorise over rows (the layer widths are too small for packed GEMM to pay).
//! Where the target has FMA (the default x86-64-v3 build, see `.cargo/config.toml`), the
//! kernels and the fast activations use fused multiply-adds; a baseline build uses separate
//! multiplies and adds, so it trains more slowly and its weights differ in the last bits
//! (each build on its own is still deterministic and independent of the thread count).
//!
//! [`train_controller`] and [`train_ensemble`](crate::train_ensemble) standardise the inputs
//! by default and fold the scaling back into the first layer
//! ([`InputStandardizer`](crate::InputStandardizer)), so the saved network takes raw inputs;
//! [`Trainer`] itself trains on the data it is given.
//!
//! One file per concept: `options` (what to train and how, checked once), `data` (the rows,
//! and the standardised copy a trainer sees), `kernels` (register-blocked products over
//! feature-major chunk buffers), `loss` (per-element losses and their output gradients),
//! `chunk` (forward, loss and backward over one chunk of a batch) and `trainer` (Adam steps
//! over chunks on worker threads, the epoch loop, [`train_controller`]) and `adapt` (a trained
//! controller fine-tuned on one user's answers, [`fine_tune`]). Training depends
//! on [`crate::standardize`], never the other way round.

mod adapt;
mod batch;
mod chunk;
mod data;
mod kernels;
mod loss;
mod options;
mod trainer;

pub use adapt::{FineTuned, REPLAY_SHARE_MAX, fine_tune};
pub use batch::forward_rows_fast;
pub(crate) use data::PreparedData;
pub use data::TrainingData;
pub use kernels::CHUNK_ROWS;
pub(crate) use options::adam_config;
pub use options::{Objective, TrainOptions, ValidTrainOptions};
pub use trainer::{ChainShape, EpochReport, Trained, Trainer, train_chain, train_controller};
