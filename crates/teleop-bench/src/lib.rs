//! Benchmarks of conformal-teleop, measured beside the published Python pipeline
//! (`bench/reference.py`) by `bench/compare.sh`.
//!
//! Main types and functions:
//!
//! - [`Timing`] and [`time_per_iter`]: a plain timing loop (repetitions of a fixed number
//!   of iterations, median and spread of the per-iteration time) whose results print as
//!   JSON [`Record`]s, the same shape `bench/reference.py` prints.
//! - [`control_session`]: the whole decision of one control step as every front end runs
//!   it, a [`teleop_session::Session`] — the 7-DoF controller's forward pass, the calibrated
//!   interval (persistent ACQR over a sliding window), the uncertainty monitor — then the
//!   calibration update once the intended action is known. `tests/alloc.rs` checks that its
//!   steady state never touches the heap.
//! - [`Workload`]: the inputs a benchmark cycles through: the authors' 7-DoF model and
//!   recorded transitions when `../shared/paper-data` is present, else a seeded random
//!   controller and synthetic inputs of the same shapes.
//! - [`calibration_step`], [`forward`], [`decision`], [`training`], [`replay_all`],
//!   [`memory`]: one benchmark each (the `teleop-bench` binary runs them).
//! - [`adaptation`]: one adaptation round of the 7-DoF controller (issue 32) and the
//!   control steps beside rounds running on their own thread, against a session that
//!   does not adapt, side by side in one run.
//!
//! ```
//! use teleop_bench::{Workload, control_session, scores_held};
//!
//! let w = Workload::synthetic(1)?;
//! let mut session = control_session(w.controller.clone(), 100, 0.05, &[1.0; 100])?;
//! let row = &w.rows[0];
//! let d = session.decide(&row.state, &row.input)?;
//! assert!(d.uncertainty.is_finite());
//! session.feedback(&row.action)?;
//! assert_eq!(scores_held(&session), 100);
//! # Ok::<(), anyhow::Error>(())
//! ```
#![deny(missing_docs)]

mod adapt;
mod control;
mod memory;
#[cfg(feature = "onnx")]
mod onnx;
mod replay;
mod timing;
mod workloads;

pub use adapt::{ControlBeside, StepTimes, adaptation, round_median};
pub use control::{control_session, scores_held};
pub use memory::{MemoryRow, memory, resident_kib};
#[cfg(feature = "onnx")]
pub use onnx::{onnx, onnx_fixtures};
pub use replay::{ReplayAll, replay_all};
pub use timing::{Record, Timing, time_per_iter};
pub use workloads::{
    Row, Workload, calibration_step, decision, forward, synthetic_scores, synthetic_truths,
    training,
};
