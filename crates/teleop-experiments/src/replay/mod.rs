//! Replaying a controller over recorded transitions, step by step, as if the
//! person were driving the robot live: every row goes through one
//! [`teleop_session::Session`] (decide, then feedback with the recorded
//! intended action).
//!
//! Any method runs on any predictor. The ensemble baseline is the ensemble
//! predictor with `qr` (its own `mean -+ k sigma`, uncalibrated): for an
//! ensemble `qr` and `qr-paper` use the additive score at `lambda = 0`, so
//! the interval is the ensemble's to the last bit (the multiplicative score's
//! eps floor would widen half-widths below 0.001). With a paper method
//! (`acqr-paper`, `qr-paper`) the replay reproduces the published code:
//! intended actions rounded to `f32`, the ensemble combined in float32 numpy
//! semantics and its size reported as the mean 1-sigma half-width, as the
//! authors report it.

mod model;
mod options;
mod pass;
mod trace;

pub(crate) use model::check_columns;
pub use model::{load_options_from, load_replay_model, model_scores, needs_split};
pub use options::{ReplayOptions, replay_settings};
pub use pass::{ReplayOutcome, ReplayReport, replay, replay_pooled, replay_pooled_at};
pub use trace::{TraceRow, write_json, write_trace};

#[cfg(test)]
mod tests;
