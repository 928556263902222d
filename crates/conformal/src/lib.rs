//! Online conformal calibration of multi-output quantile regressors.
//!
//! The calibration core of conformal-teleop, usable on its own with a
//! controller written in any language: give it, at each control step, the
//! controller's predicted lower quantile, mean and upper quantile, get back a
//! calibrated interval, then tell it the action the person intended.
//!
//! - [`AcqrCalibrator`]: Adaptive Conformalized Quantile Regression (paper
//!   eqs. 5-10) with the exact Gibbs-Candes semantics and its long-run
//!   coverage guarantee; optional sliding window; save/resume via
//!   [`AcqrState`].
//! - [`PaperAcqr`]: the authors' published loop, bit for bit, to reproduce
//!   their numbers.
//! - [`DtAciCalibrator`]: DtACI (Gibbs and Candes 2022), ACI experts with
//!   several step sizes, re-weighted online.
//! - [`QuantileTracker`]: conformal PID control (Angelopoulos, Candes and
//!   Tibshirani 2023), the quantile tracked on the score scale with an error
//!   integrator.
//! - [`PersistentCalibrator`]: per-user calibration whose state carries over
//!   between trajectories and sessions, optionally warm-started from
//!   held-out scores; saved and restored via [`PersistentState`].
//! - [`FixedLambda`]: the uncalibrated QR baseline and split CQR.
//! - [`ScoreFunction`]: the multiplicative (eqs. 5-6) and additive scores.
//! - [`ScoreStore`]: O(log n) insertion and rank queries over the scores.
//! - [`UncertaintyMonitor`]: flags steps with `U = ||upper - lower||_2 > beta` (eq. 11).
//! - [`RunMetrics`], [`student_ttest`], [`welch_ttest`], [`one_sample_ttest`],
//!   [`one_sample_ttest_below`]: what a run achieved.
//!
//! All calibrators implement the small [`Calibrator`] trait: `interval`
//! before the truth is known, `observe` after. [`MethodSpec`] names a method
//! and its parameters once for every front end (`"persistent-pid".parse()`,
//! or JSON `{"method": "pid", "lr": 0.05}`), checked into a
//! [`ValidMethodSpec`] that builds an [`AnyCalibrator`] (any of the above,
//! saved and restored as one [`CalibratorState`]).
//!
//! ```
//! use conformal::{AcqrCalibrator, AcqrParams, Calibrator, QuantilePrediction, UncertaintyMonitor};
//!
//! let params = AcqrParams::new().alpha(0.1).gamma(0.005).check()?;
//! let mut acqr = AcqrCalibrator::new(params, 2)?;
//! let monitor = UncertaintyMonitor::new(0.5)?;
//!
//! for t in 0..100 {
//!     let x = t as f64 * 0.1;
//!     // Your controller's output at this step.
//!     let (lower, mean, upper) = ([x - 0.1, -0.1], [x, 0.0], [x + 0.1, 0.1]);
//!     let interval = acqr.interval(QuantilePrediction::new(&lower, &mean, &upper))?;
//!     let flag = monitor.check(interval);
//!     if flag.flagged {
//!         // Too uncertain to act: stop or ask for help.
//!     }
//!     // Later, the action the person meant:
//!     let truth = [x + 0.05 * (t as f64).sin(), 0.02];
//!     let step = acqr.observe(&truth)?;
//!     assert_eq!(step.t, t);
//! }
//! assert!(acqr.alpha_t() > 0.0);
//! # Ok::<(), conformal::Error>(())
//! ```
#![deny(missing_docs)]

mod acqr;
mod any;
mod calibrator;
mod dtaci;
mod error;
mod interval;
mod iqt;
mod method;
mod methods;
mod metrics;
mod monitor;
mod paper;
mod param_guard;
mod params;
mod persistent;
mod pid;
mod score;
mod split;
mod stats;
mod store;
#[cfg(test)]
mod testing;

pub use acqr::{AcqrCalibrator, AcqrState};
pub use any::{AnyCalibrator, CalibratorState};
pub use calibrator::{Calibrator, Step};
pub use dtaci::{
    DTACI_DEFAULT_GAMMAS, DTACI_DEFAULT_INTERVAL, DtAciCalibrator, DtAciOutput, DtAciParams,
    DtAciState, DtAciValidParams,
};
pub use error::{Error, Result};
pub use interval::{Interval, IntervalKind, QuantilePrediction, check_vector};
pub use iqt::{
    IQT_DEFAULT_LR, IQT_DEFAULT_LR_WINDOW, IqtCalibrator, IqtParams, IqtState, IqtValidParams,
};
pub use method::{AciBound, MethodKind, MethodProps, MethodSpec, ValidMethodSpec, WarmStart};
pub use metrics::{RunMetrics, RunSummary, rolling_coverage};
pub use monitor::{Flag, UncertaintyMonitor};
pub use paper::{PaperAcqr, PaperAcqrState, PaperMethod, paper_round_up};
pub use param_guard::{CheckedParams, ParamGuard};
pub use params::{AcqrParams, AcqrValidParams, DEFAULT_ALPHA, DEFAULT_GAMMA, aci_bound};
pub use persistent::{
    PERSISTENT_WINDOW, PersistentCalibrator, PersistentInner, PersistentInnerState,
    PersistentState, TrajectoryPolicy,
};
pub use pid::{
    PID_DEFAULT_CSAT, PID_DEFAULT_KI, PID_DEFAULT_LR, PID_DEFAULT_LR_WINDOW, QuantileTracker,
    QuantileTrackerParams, QuantileTrackerState, QuantileTrackerValidParams,
};
pub use score::{DEFAULT_EPSILON, ScoreFunction};
pub use split::{FixedKind, FixedLambda, FixedLambdaState, QrParams, QrValidParams};
pub use stats::{
    OneSidedTTest, TTest, one_sample_ttest, one_sample_ttest_below, student_ttest, welch_ttest,
};
pub use store::ScoreStore;

/// The README's example, compiled and run as a doc test.
#[cfg(doctest)]
#[doc = include_str!("../../../README.md")]
pub struct ReadmeDoctests;

#[cfg(test)]
mod tests {
    fn assert_send_sync<T: Send + Sync>() {}

    #[test]
    fn calibrators_are_send_and_sync() {
        assert_send_sync::<super::AcqrCalibrator>();
        assert_send_sync::<super::PaperAcqr>();
        assert_send_sync::<super::FixedLambda>();
        assert_send_sync::<super::DtAciCalibrator>();
        assert_send_sync::<super::QuantileTracker>();
        assert_send_sync::<super::PersistentCalibrator>();
    }
}
