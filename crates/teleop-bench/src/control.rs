//! The whole decision of one control step, as a robot's control loop runs it:
//! a [`teleop_session::Session`] over the 7-DoF controller.

use anyhow::{Context, Result};
use conformal::{AcqrParams, AnyCalibrator, MethodSpec, PersistentInner};
use teleop_model::QuantileController;
use teleop_session::{Session, SessionSettings};

/// A session around `net` whose calibrator (persistent ACQR, default settings: alpha 0.1,
/// gamma 0.005) keeps the last `window >= 1` scores, warm-started with `scores` (a
/// deployment that resumes), and whose monitor flags `U > beta`. Once the window is full a
/// step allocates nothing (`tests/alloc.rs`).
pub fn control_session(
    net: QuantileController,
    window: usize,
    beta: f64,
    scores: &[f64],
) -> Result<Session<QuantileController>> {
    let settings = SessionSettings::new()
        .method(MethodSpec::PersistentAcqr(AcqrParams::new().window(window)))
        .beta(beta)
        .check()
        .context("session settings")?;
    let mut session = Session::new(net, settings)?;
    session.warm_start(scores)?;
    Ok(session)
}

/// Scores currently held by a session's calibrator (0 for methods without a store).
pub fn scores_held<P: teleop_model::Predictor>(session: &Session<P>) -> usize {
    match session.calibrator() {
        AnyCalibrator::Acqr(c) => c.scores().len(),
        AnyCalibrator::Dtaci(c) => c.scores().len(),
        AnyCalibrator::Persistent(p) => match p.inner() {
            PersistentInner::Acqr(c) => c.scores().len(),
            PersistentInner::DtAci(c) => c.scores().len(),
            PersistentInner::Pid(_) => 0,
        },
        _ => 0,
    }
}
