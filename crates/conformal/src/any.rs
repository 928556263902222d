//! A calibrator of any method, built from a [`ValidMethodSpec`], with one
//! saved-state format.

use serde::{Deserialize, Serialize};

use crate::acqr::{AcqrCalibrator, AcqrState};
use crate::calibrator::{Calibrator, Step};
use crate::dtaci::{DtAciCalibrator, DtAciState};
use crate::error::{Error, Result};
use crate::interval::{Interval, Prediction};
use crate::method::{Checked, ValidMethodSpec};
use crate::paper::{PaperAcqr, PaperAcqrState, PaperMethod};
use crate::persistent::{PersistentCalibrator, PersistentInner, PersistentState};
use crate::pid::{QuantileTracker, QuantileTrackerState};
use crate::split::{FixedKind, FixedLambda, FixedLambdaState};

/// A calibrator built from a [`ValidMethodSpec`]: any of the crate's
/// calibrators behind one type, with one saved-state format
/// ([`CalibratorState`]). Dispatch is a `match`, so a control loop over it
/// stays allocation-free.
// One per session, held inline on the hot path; the size difference is moot.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub enum AnyCalibrator {
    /// Exact ACQR.
    Acqr(AcqrCalibrator),
    /// The published ACQR or QR loop.
    Paper(PaperAcqr),
    /// The uncalibrated regressor or split CQR.
    Fixed(FixedLambda),
    /// DtACI.
    Dtaci(DtAciCalibrator),
    /// Conformal PID.
    Pid(QuantileTracker),
    /// One of the persistent methods.
    Persistent(PersistentCalibrator),
}

/// The saved state of an [`AnyCalibrator`] (serde; bit-exact with
/// `serde_json`'s `float_roundtrip`).
// Built only when saving; boxing would buy nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", content = "state", rename_all = "kebab-case")]
pub enum CalibratorState {
    /// Exact ACQR.
    Acqr(AcqrState),
    /// The published ACQR or QR loop.
    Paper(PaperAcqrState),
    /// The uncalibrated regressor or split CQR.
    Fixed(FixedLambdaState),
    /// Conformal PID.
    Pid(QuantileTrackerState),
    /// DtACI.
    Dtaci(DtAciState),
    /// A persistent method.
    Persistent(PersistentState),
}

/// `$body` on the calibrator inside any variant, bound to `$c`.
macro_rules! on_inner {
    ($e:expr, |$c:ident| $body:expr) => {
        match $e {
            AnyCalibrator::Acqr($c) => $body,
            AnyCalibrator::Paper($c) => $body,
            AnyCalibrator::Fixed($c) => $body,
            AnyCalibrator::Dtaci($c) => $body,
            AnyCalibrator::Pid($c) => $body,
            AnyCalibrator::Persistent($c) => $body,
        }
    };
}

impl AnyCalibrator {
    /// The method this calibrator runs, with its parameters.
    pub fn spec(&self) -> ValidMethodSpec {
        ValidMethodSpec(match self {
            AnyCalibrator::Acqr(c) => Checked::Acqr(*c.params()),
            AnyCalibrator::Paper(c) => match c.method() {
                PaperMethod::Acqr => Checked::AcqrPaper(*c.params()),
                PaperMethod::Qr => Checked::QrPaper(*c.params()),
            },
            AnyCalibrator::Fixed(c) => match c.kind() {
                FixedKind::Uncalibrated => Checked::Qr(*c.params()),
                FixedKind::SplitCqr => Checked::SplitCqr(*c.params()),
            },
            AnyCalibrator::Dtaci(c) => Checked::Dtaci(c.params().clone()),
            AnyCalibrator::Pid(c) => Checked::Pid(*c.params()),
            AnyCalibrator::Persistent(c) => match c.inner() {
                PersistentInner::Acqr(a) => Checked::PersistentAcqr(*a.params()),
                PersistentInner::Pid(a) => Checked::PersistentPid(*a.params()),
                PersistentInner::DtAci(a) => Checked::PersistentDtaci(a.params().clone()),
            },
        })
    }

    /// Learns from held-out scores before the first step: the persistent
    /// methods add them to their state, split CQR takes its lambda from them
    /// (see [`crate::MethodKind::takes_warm_start`]); the others refuse with
    /// [`Error::NoWarmStart`] (their guarantee or their reproduction of the
    /// published numbers assumes a cold start).
    pub fn warm_start(&mut self, scores: &[f64]) -> Result<()> {
        match self {
            AnyCalibrator::Persistent(c) => c.warm_start(scores),
            AnyCalibrator::Fixed(c) if c.kind() == FixedKind::SplitCqr => c.calibrate(scores),
            other => Err(Error::NoWarmStart {
                method: other.spec().name(),
            }),
        }
    }

    /// The state, for saving.
    pub fn state(&self) -> CalibratorState {
        match self {
            AnyCalibrator::Acqr(c) => CalibratorState::Acqr(c.state()),
            AnyCalibrator::Paper(c) => CalibratorState::Paper(c.state()),
            AnyCalibrator::Fixed(c) => CalibratorState::Fixed(c.state()),
            AnyCalibrator::Dtaci(c) => CalibratorState::Dtaci(c.state()),
            AnyCalibrator::Pid(c) => CalibratorState::Pid(c.state()),
            AnyCalibrator::Persistent(c) => CalibratorState::Persistent(c.state()),
        }
    }

    /// Rebuilds a calibrator that continues exactly as the saved one would.
    pub fn from_state(state: CalibratorState) -> Result<Self> {
        Ok(match state {
            CalibratorState::Acqr(s) => AnyCalibrator::Acqr(AcqrCalibrator::from_state(s)?),
            CalibratorState::Paper(s) => AnyCalibrator::Paper(PaperAcqr::from_state(s)?),
            CalibratorState::Fixed(s) => AnyCalibrator::Fixed(FixedLambda::from_state(s)?),
            CalibratorState::Dtaci(s) => AnyCalibrator::Dtaci(DtAciCalibrator::from_state(s)?),
            CalibratorState::Pid(s) => AnyCalibrator::Pid(QuantileTracker::from_state(s)?),
            CalibratorState::Persistent(s) => {
                AnyCalibrator::Persistent(PersistentCalibrator::from_state(s)?)
            }
        })
    }

    /// Rebuilds a saved calibrator and checks that it runs `spec` with
    /// `dim` outputs ([`Error::StateMismatch`] otherwise).
    pub fn resume(state: CalibratorState, spec: &ValidMethodSpec, dim: usize) -> Result<Self> {
        let c = Self::from_state(state)?;
        if &c.spec() != spec || c.dim() != dim {
            return Err(Error::StateMismatch {
                saved: c.spec().name(),
                saved_dim: c.dim(),
                expected: spec.name(),
                expected_dim: dim,
            });
        }
        Ok(c)
    }
}

impl Calibrator for AnyCalibrator {
    fn name(&self) -> &'static str {
        on_inner!(self, |c| c.name())
    }

    fn dim(&self) -> usize {
        on_inner!(self, |c| c.dim())
    }

    fn interval(&mut self, prediction: Prediction<'_>) -> Result<&Interval> {
        on_inner!(self, |c| c.interval(prediction))
    }

    fn observe(&mut self, truth: &[f64]) -> Result<Step> {
        on_inner!(self, |c| c.observe(truth))
    }

    fn reset(&mut self) {
        on_inner!(self, |c| c.reset())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::method::MethodKind;

    #[test]
    fn warm_start_only_where_it_is_meant() {
        let scores = [0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0];
        for kind in MethodKind::ALL {
            let mut c = kind.spec().check().unwrap().build(1).unwrap();
            let r = c.warm_start(&scores);
            assert_eq!(r.is_ok(), kind.takes_warm_start(), "{kind}");
        }
        let mut split = "split-cqr"
            .parse::<ValidMethodSpec>()
            .unwrap()
            .build(1)
            .unwrap();
        let p = Prediction::new(&[-1.0], &[0.0], &[1.0]);
        assert!(
            !split.interval(p).unwrap().kind.is_bounded(),
            "no scores yet"
        );
        split.warm_start(&scores).unwrap();
        // n = 10: rank ceil(0.9 * 11) = 10 -> the largest score.
        assert_eq!(split.interval(p).unwrap().lambda, 5.0);
    }

    #[test]
    fn states_round_trip_and_resume_checks_the_method() {
        let p = Prediction::new(&[-0.1, -0.2], &[0.0, 0.0], &[0.1, 0.3]);
        for kind in MethodKind::ALL {
            let spec = kind.spec().check().unwrap();
            let mut a = spec.build(2).unwrap();
            for t in 0..30 {
                let y = [0.05 * f64::from(t).sin(), 0.1 * f64::from(t).cos()];
                a.step(p, &y).unwrap();
            }
            a.interval(p).unwrap();
            let json = serde_json::to_string(&a.state()).unwrap();
            let state: CalibratorState = serde_json::from_str(&json).unwrap();
            let mut b = AnyCalibrator::resume(state.clone(), &spec, 2).unwrap();
            let y = [0.3, -0.4];
            assert_eq!(
                format!("{:?}", a.observe(&y).unwrap()),
                format!("{:?}", b.observe(&y).unwrap()),
                "{kind}"
            );
            let other: ValidMethodSpec = if kind == MethodKind::Pid {
                "acqr"
            } else {
                "pid"
            }
            .parse()
            .unwrap();
            assert!(matches!(
                AnyCalibrator::resume(state.clone(), &other, 2),
                Err(Error::StateMismatch { .. })
            ));
            assert!(AnyCalibrator::resume(state, &spec, 3).is_err());
        }
    }

    #[test]
    fn a_refused_observe_or_interval_changes_nothing() {
        let p = Prediction::new(&[-0.1, -0.2], &[0.0, 0.0], &[0.1, 0.3]);
        let bad_truths: [&[f64]; 4] = [
            &[1e308, 0.0],
            &[f64::NAN, 0.0],
            &[0.0],
            &[0.0, f64::INFINITY],
        ];
        for kind in MethodKind::ALL {
            let mut c = kind.spec().check().unwrap().build(2).unwrap();
            for t in 0..12 {
                c.step(p, &[0.01 * f64::from(t), -0.02]).unwrap();
            }
            c.interval(p).unwrap();
            for truth in bad_truths {
                let before = c.state();
                if c.observe(truth).is_err() {
                    assert_eq!(
                        c.state(),
                        before,
                        "{kind}: a refused truth {truth:?} changed the state"
                    );
                }
            }
            let before = c.state();
            let bad = Prediction::new(&[f64::NAN, 0.0], &[0.0, 0.0], &[0.1, 0.3]);
            assert!(c.interval(bad).is_err());
            assert_eq!(
                c.state(),
                before,
                "{kind}: a refused prediction changed the state"
            );
        }
    }
}
