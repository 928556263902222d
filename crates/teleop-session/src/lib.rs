//! One user's calibrated session with one controller, without a server.
//!
//! The control step of conformalized teleoperation, written once: run the
//! controller on `(state, input)`, calibrate its interval, ask the monitor
//! whether `U_t > beta`, act; then tell the calibrator what the person
//! meant. The replays and comparisons of `teleop-experiments`, the
//! benchmarks, the HTTP server and the Python package all step through it.
//!
//! - [`Session`]: decide ([`Decision`]) then feedback ([`conformal::Step`]),
//!   generic over any [`teleop_model::Predictor`]; allocation-free in steady
//!   state; a refused call changes nothing. [`Session::last_step`] gives a
//!   persistence layer what to log ([`StepRecord`]); [`replay_step`]
//!   re-applies a logged step when resuming.
//! - [`SessionSettings`]: the method ([`conformal::MethodSpec`]) and the
//!   threshold beta, checked once (with the [`ranges`] a live session
//!   accepts) into [`ValidSessionSettings`].
//!
//! It depends on the calibration core and the model crate only: no async
//! runtime, no database, no HTTP.
//!
//! ```
//! use teleop_model::{ControllerConfig, QuantileController};
//! use teleop_session::{Session, SessionSettings};
//!
//! let net = QuantileController::init(ControllerConfig::PAPER_7DOF, 7)?;
//! let settings = SessionSettings::new().method("persistent-pid".parse()?).check()?;
//! let mut session = Session::new(net, settings)?;
//! let d = session.decide(&[0.0; 7], &[0.5, -0.2])?;
//! assert_eq!(d.t, 0);
//! assert!(d.uncertainty.is_finite(), "PID bounds the first step");
//! let step = session.feedback(&[0.01; 7])?;
//! assert_eq!(step.t, 0);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

mod adapt;
mod error;
mod policy;
mod session;
mod settings;

pub use adapt::{Adaptation, AdaptationSummary, AdaptedVersion, RefusedRound, StoredAdaptation};
pub use error::{Error, Result};
pub use policy::{BUDGET_GAIN, BUDGET_SHAPE, MAX_BUDGET_STEPS, QueryPolicy, label_draw};
pub use session::{Decision, OwnedDecision, Replayed, Session, StepRecord, replay_step};
pub use settings::{
    AdaptSettings, DEFAULT_BETA, LIVE_DEFAULT_METHOD, SessionSettings, ValidSessionSettings, ranges,
};

#[cfg(test)]
mod tests {
    fn assert_send_sync<T: Send + Sync>() {}

    #[test]
    fn sessions_are_send_and_sync() {
        assert_send_sync::<super::Session<teleop_model::QuantileController>>();
        assert_send_sync::<super::Session<teleop_model::GaussianEnsemble>>();
        assert_send_sync::<super::Error>();
    }
}
