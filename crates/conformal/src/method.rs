//! One way to name a calibration method: [`MethodSpec`], checked once into
//! [`ValidMethodSpec`], built into an [`AnyCalibrator`].
//!
//! Every front end (the command line, the experiments, the server, the
//! benchmarks, the Python package) names a method by its [`MethodKind`]
//! (`acqr`, `pid`, `persistent-pid`, ...) and sets its parameters through
//! the spec, so a method means the same thing everywhere.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::acqr::{AcqrCalibrator, AcqrState};
use crate::calibrator::{Calibrator, Step};
use crate::dtaci::{DtAciCalibrator, DtAciParams, DtAciState, DtAciValidParams};
use crate::error::{Error, Result};
use crate::interval::{Interval, Prediction};
use crate::paper::{PaperAcqr, PaperAcqrState, PaperMethod, paper_epsilon};
use crate::params::{AcqrParams, AcqrValidParams, aci_bound};
use crate::persistent::{PersistentCalibrator, PersistentInner, PersistentState, TrajectoryPolicy};
use crate::pid::{
    QuantileTracker, QuantileTrackerParams, QuantileTrackerState, QuantileTrackerValidParams,
};
use crate::score::ScoreFunction;
use crate::split::{FixedKind, FixedLambda, FixedLambdaState, QrParams, QrValidParams};

/// Score window of the persistent methods when none is given: the last this
/// many scores (warm-start scores included) set the quantile. A persistent
/// calibrator lives for a user's whole history, so its memory is bounded.
pub const PERSISTENT_WINDOW: usize = 500;

/// The calibration methods, by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MethodKind {
    /// Exact ACQR (Gibbs-Candes semantics, paper eqs. 5-10): [`AcqrCalibrator`].
    Acqr,
    /// The authors' published ACQR loop, bit for bit: [`PaperAcqr`].
    AcqrPaper,
    /// The network's own quantiles, uncalibrated (the paper's QR baseline).
    Qr,
    /// The authors' published QR loop (their arithmetic, lambda fixed at 1).
    QrPaper,
    /// Split CQR: lambda is the conformal quantile of held-out scores (the
    /// warm start); unbounded without them.
    SplitCqr,
    /// DtACI (Gibbs and Candes 2022): ACI experts re-weighted online.
    Dtaci,
    /// Conformal PID control: the quantile tracked on the (log-)score scale.
    Pid,
    /// Exact ACQR over a score window, carried across trajectories and sessions.
    PersistentAcqr,
    /// Conformal PID carried across trajectories and sessions.
    PersistentPid,
    /// DtACI over a score window, carried across trajectories and sessions.
    PersistentDtaci,
}

impl MethodKind {
    /// Every method, in the order the command line lists them.
    pub const ALL: [MethodKind; 10] = [
        MethodKind::Acqr,
        MethodKind::AcqrPaper,
        MethodKind::Qr,
        MethodKind::QrPaper,
        MethodKind::SplitCqr,
        MethodKind::Dtaci,
        MethodKind::Pid,
        MethodKind::PersistentAcqr,
        MethodKind::PersistentPid,
        MethodKind::PersistentDtaci,
    ];

    /// The name on the command line, in JSON and in reports.
    pub fn name(self) -> &'static str {
        match self {
            MethodKind::Acqr => "acqr",
            MethodKind::AcqrPaper => "acqr-paper",
            MethodKind::Qr => "qr",
            MethodKind::QrPaper => "qr-paper",
            MethodKind::SplitCqr => "split-cqr",
            MethodKind::Dtaci => "dtaci",
            MethodKind::Pid => "pid",
            MethodKind::PersistentAcqr => "persistent-acqr",
            MethodKind::PersistentPid => "persistent-pid",
            MethodKind::PersistentDtaci => "persistent-dtaci",
        }
    }

    /// Whether the method's state carries over from trajectory to trajectory
    /// (a replay does not reset it; a saved state resumes it).
    pub fn is_persistent(self) -> bool {
        matches!(
            self,
            MethodKind::PersistentAcqr | MethodKind::PersistentPid | MethodKind::PersistentDtaci
        )
    }

    /// Whether the method reproduces the published code's float32
    /// arithmetic (callers then round the truth to `f32` as that code does).
    pub fn is_paper(self) -> bool {
        matches!(self, MethodKind::AcqrPaper | MethodKind::QrPaper)
    }

    /// Whether the method learns from held-out scores before the first step
    /// ([`AnyCalibrator::warm_start`]).
    pub fn takes_warm_start(self) -> bool {
        self.is_persistent() || self == MethodKind::SplitCqr
    }

    /// The published loop of the same method (`acqr` -> `acqr-paper`,
    /// `qr` -> `qr-paper`), if the authors published one.
    pub fn paper(self) -> Option<MethodKind> {
        match self {
            MethodKind::Acqr | MethodKind::AcqrPaper => Some(MethodKind::AcqrPaper),
            MethodKind::Qr | MethodKind::QrPaper => Some(MethodKind::QrPaper),
            _ => None,
        }
    }

    /// The method with its default parameters.
    pub fn spec(self) -> MethodSpec {
        match self {
            MethodKind::Acqr => MethodSpec::Acqr(AcqrParams::new()),
            MethodKind::AcqrPaper => MethodSpec::AcqrPaper(AcqrParams::new()),
            MethodKind::Qr => MethodSpec::Qr(QrParams::new()),
            MethodKind::QrPaper => MethodSpec::QrPaper(AcqrParams::new()),
            MethodKind::SplitCqr => MethodSpec::SplitCqr(QrParams::new()),
            MethodKind::Dtaci => MethodSpec::Dtaci(DtAciParams::new()),
            MethodKind::Pid => MethodSpec::Pid(QuantileTrackerParams::new()),
            MethodKind::PersistentAcqr => MethodSpec::PersistentAcqr(AcqrParams::new()),
            MethodKind::PersistentPid => MethodSpec::PersistentPid(QuantileTrackerParams::new()),
            MethodKind::PersistentDtaci => MethodSpec::PersistentDtaci(DtAciParams::new()),
        }
    }
}

impl fmt::Display for MethodKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for MethodKind {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        MethodKind::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| Error::UnknownMethod { name: s.to_owned() })
    }
}

/// A calibration method and its parameters, unchecked; [`MethodSpec::check`]
/// turns it into a [`ValidMethodSpec`].
///
/// As JSON it is the method's name under `"method"` beside its parameters,
/// each optional (its default), an unknown one an error:
/// `{"method": "pid", "alpha": 0.1, "lr": 0.05}`. Parsed from a name
/// (`"persistent-pid".parse()`), it has the defaults.
///
/// Every parameter struct's defaults absorb crossed network quantiles with
/// the score's eps floor (eq. 5) rather than refusing the step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "method", rename_all = "kebab-case")]
pub enum MethodSpec {
    /// Exact ACQR.
    Acqr(AcqrParams),
    /// The published ACQR loop (alpha, gamma and epsilon only).
    AcqrPaper(AcqrParams),
    /// The uncalibrated quantile regressor.
    Qr(QrParams),
    /// The published QR loop (epsilon only).
    QrPaper(AcqrParams),
    /// Split CQR on held-out scores.
    SplitCqr(QrParams),
    /// DtACI.
    Dtaci(DtAciParams),
    /// Conformal PID.
    Pid(QuantileTrackerParams),
    /// Persistent ACQR (window [`PERSISTENT_WINDOW`] unless given).
    PersistentAcqr(AcqrParams),
    /// Persistent conformal PID.
    PersistentPid(QuantileTrackerParams),
    /// Persistent DtACI (window [`PERSISTENT_WINDOW`] unless given).
    PersistentDtaci(DtAciParams),
}

impl Default for MethodSpec {
    fn default() -> Self {
        MethodKind::Acqr.spec()
    }
}

impl MethodSpec {
    /// Which method this is.
    pub fn kind(&self) -> MethodKind {
        match self {
            MethodSpec::Acqr(_) => MethodKind::Acqr,
            MethodSpec::AcqrPaper(_) => MethodKind::AcqrPaper,
            MethodSpec::Qr(_) => MethodKind::Qr,
            MethodSpec::QrPaper(_) => MethodKind::QrPaper,
            MethodSpec::SplitCqr(_) => MethodKind::SplitCqr,
            MethodSpec::Dtaci(_) => MethodKind::Dtaci,
            MethodSpec::Pid(_) => MethodKind::Pid,
            MethodSpec::PersistentAcqr(_) => MethodKind::PersistentAcqr,
            MethodSpec::PersistentPid(_) => MethodKind::PersistentPid,
            MethodSpec::PersistentDtaci(_) => MethodKind::PersistentDtaci,
        }
    }

    /// Target miscoverage alpha, in (0, 1), for any method. Default 0.1.
    pub fn alpha(self, alpha: f64) -> Self {
        match self {
            MethodSpec::Acqr(p) => MethodSpec::Acqr(p.alpha(alpha)),
            MethodSpec::AcqrPaper(p) => MethodSpec::AcqrPaper(p.alpha(alpha)),
            MethodSpec::Qr(p) => MethodSpec::Qr(p.alpha(alpha)),
            MethodSpec::QrPaper(p) => MethodSpec::QrPaper(p.alpha(alpha)),
            MethodSpec::SplitCqr(p) => MethodSpec::SplitCqr(p.alpha(alpha)),
            MethodSpec::Dtaci(p) => MethodSpec::Dtaci(p.alpha(alpha)),
            MethodSpec::Pid(p) => MethodSpec::Pid(p.alpha(alpha)),
            MethodSpec::PersistentAcqr(p) => MethodSpec::PersistentAcqr(p.alpha(alpha)),
            MethodSpec::PersistentPid(p) => MethodSpec::PersistentPid(p.alpha(alpha)),
            MethodSpec::PersistentDtaci(p) => MethodSpec::PersistentDtaci(p.alpha(alpha)),
        }
    }

    /// The ACI step size gamma (paper eq. 9), > 0, of the methods that have
    /// one (`acqr`, `acqr-paper`, `persistent-acqr`; default 0.005). DtACI
    /// runs a grid of step sizes and PID a learning rate, so for them (and
    /// for the methods with a fixed lambda) this is [`Error::NotAParameter`].
    pub fn gamma(self, gamma: f64) -> Result<Self> {
        Ok(match self {
            MethodSpec::Acqr(p) => MethodSpec::Acqr(p.gamma(gamma)),
            MethodSpec::AcqrPaper(p) => MethodSpec::AcqrPaper(p.gamma(gamma)),
            MethodSpec::PersistentAcqr(p) => MethodSpec::PersistentAcqr(p.gamma(gamma)),
            other => {
                return Err(Error::NotAParameter {
                    method: other.kind().name(),
                    parameter: "gamma",
                });
            }
        })
    }

    /// The score's half-width floor epsilon (paper eq. 5), > 0: sets the
    /// multiplicative score with this floor, for any method. Default 0.001.
    pub fn epsilon(self, epsilon: f64) -> Self {
        self.score(ScoreFunction::Multiplicative { epsilon })
    }

    /// The nonconformity score, for any method (the published loops accept
    /// only the multiplicative one). Default: multiplicative, eps 0.001.
    pub fn score(self, score: ScoreFunction) -> Self {
        match self {
            MethodSpec::Acqr(p) => MethodSpec::Acqr(p.score(score)),
            MethodSpec::AcqrPaper(p) => MethodSpec::AcqrPaper(p.score(score)),
            MethodSpec::Qr(p) => MethodSpec::Qr(p.score(score)),
            MethodSpec::QrPaper(p) => MethodSpec::QrPaper(p.score(score)),
            MethodSpec::SplitCqr(p) => MethodSpec::SplitCqr(p.score(score)),
            MethodSpec::Dtaci(p) => MethodSpec::Dtaci(p.score(score)),
            MethodSpec::Pid(p) => MethodSpec::Pid(p.score(score)),
            MethodSpec::PersistentAcqr(p) => MethodSpec::PersistentAcqr(p.score(score)),
            MethodSpec::PersistentPid(p) => MethodSpec::PersistentPid(p.score(score)),
            MethodSpec::PersistentDtaci(p) => MethodSpec::PersistentDtaci(p.score(score)),
        }
    }

    /// The same method in the published code's arithmetic (`acqr` ->
    /// `acqr-paper`, `qr` -> `qr-paper`), keeping alpha, gamma and the score;
    /// [`Error::NoPaperLoop`] for methods the authors did not publish.
    pub fn paper(self) -> Result<Self> {
        match self {
            MethodSpec::Acqr(p) | MethodSpec::AcqrPaper(p) => Ok(MethodSpec::AcqrPaper(p)),
            MethodSpec::QrPaper(p) => Ok(MethodSpec::QrPaper(p)),
            MethodSpec::Qr(p) => {
                let v = p.check()?;
                Ok(MethodSpec::QrPaper(
                    AcqrParams::new().alpha(v.alpha()).score(v.score()),
                ))
            }
            other => Err(Error::NoPaperLoop {
                method: other.kind().name(),
            }),
        }
    }

    /// Checks every parameter once.
    pub fn check(self) -> Result<ValidMethodSpec> {
        let persistent_window = |w: Option<usize>| w.unwrap_or(PERSISTENT_WINDOW);
        let paper = |p: AcqrParams| -> Result<AcqrValidParams> {
            let v = p.check()?;
            paper_epsilon(&v)?;
            Ok(v)
        };
        Ok(ValidMethodSpec(match self {
            MethodSpec::Acqr(p) => Checked::Acqr(p.check()?),
            MethodSpec::AcqrPaper(p) => Checked::AcqrPaper(paper(p)?),
            MethodSpec::Qr(p) => Checked::Qr(p.check()?),
            MethodSpec::QrPaper(p) => Checked::QrPaper(paper(p)?),
            MethodSpec::SplitCqr(p) => Checked::SplitCqr(p.check()?),
            MethodSpec::Dtaci(p) => Checked::Dtaci(p.check()?),
            MethodSpec::Pid(p) => Checked::Pid(p.check()?),
            MethodSpec::PersistentAcqr(p) => {
                let w = persistent_window(p.check()?.window());
                Checked::PersistentAcqr(p.window(w).check()?)
            }
            MethodSpec::PersistentPid(p) => Checked::PersistentPid(p.check()?),
            MethodSpec::PersistentDtaci(p) => {
                let w = persistent_window(p.clone().check()?.window());
                Checked::PersistentDtaci(p.window(w).check()?)
            }
        }))
    }
}

impl fmt::Display for MethodSpec {
    /// The method's name (its parameters are in the JSON form).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.kind().name())
    }
}

impl FromStr for MethodSpec {
    type Err = Error;

    /// The named method with its default parameters.
    fn from_str(s: &str) -> Result<Self> {
        Ok(s.parse::<MethodKind>()?.spec())
    }
}

impl From<MethodKind> for MethodSpec {
    fn from(kind: MethodKind) -> Self {
        kind.spec()
    }
}

/// The checked parameters of each method.
#[derive(Debug, Clone, PartialEq)]
enum Checked {
    Acqr(AcqrValidParams),
    AcqrPaper(AcqrValidParams),
    Qr(QrValidParams),
    QrPaper(AcqrValidParams),
    SplitCqr(QrValidParams),
    Dtaci(DtAciValidParams),
    Pid(QuantileTrackerValidParams),
    PersistentAcqr(AcqrValidParams),
    PersistentPid(QuantileTrackerValidParams),
    PersistentDtaci(DtAciValidParams),
}

/// A checked [`MethodSpec`]: every parameter in range, ready to
/// [`build`](ValidMethodSpec::build) calibrators. Serialises as the spec it
/// came from (a persistent method's default window filled in) and
/// deserialises through [`MethodSpec::check`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "MethodSpec", into = "MethodSpec")]
pub struct ValidMethodSpec(Checked);

impl TryFrom<MethodSpec> for ValidMethodSpec {
    type Error = Error;

    fn try_from(spec: MethodSpec) -> Result<Self> {
        spec.check()
    }
}

impl From<ValidMethodSpec> for MethodSpec {
    fn from(v: ValidMethodSpec) -> Self {
        match v.0 {
            Checked::Acqr(p) => MethodSpec::Acqr(p.into()),
            Checked::AcqrPaper(p) => MethodSpec::AcqrPaper(p.into()),
            Checked::Qr(p) => MethodSpec::Qr(p.into()),
            Checked::QrPaper(p) => MethodSpec::QrPaper(p.into()),
            Checked::SplitCqr(p) => MethodSpec::SplitCqr(p.into()),
            Checked::Dtaci(p) => MethodSpec::Dtaci(p.into()),
            Checked::Pid(p) => MethodSpec::Pid(p.into()),
            Checked::PersistentAcqr(p) => MethodSpec::PersistentAcqr(p.into()),
            Checked::PersistentPid(p) => MethodSpec::PersistentPid(p.into()),
            Checked::PersistentDtaci(p) => MethodSpec::PersistentDtaci(p.into()),
        }
    }
}

impl Default for ValidMethodSpec {
    fn default() -> Self {
        ValidMethodSpec(Checked::Acqr(AcqrValidParams::default()))
    }
}

impl fmt::Display for ValidMethodSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.kind().name())
    }
}

impl FromStr for ValidMethodSpec {
    type Err = Error;

    /// The named method with its default parameters, checked.
    fn from_str(s: &str) -> Result<Self> {
        s.parse::<MethodSpec>()?.check()
    }
}

impl ValidMethodSpec {
    /// Which method this is.
    pub fn kind(&self) -> MethodKind {
        match &self.0 {
            Checked::Acqr(_) => MethodKind::Acqr,
            Checked::AcqrPaper(_) => MethodKind::AcqrPaper,
            Checked::Qr(_) => MethodKind::Qr,
            Checked::QrPaper(_) => MethodKind::QrPaper,
            Checked::SplitCqr(_) => MethodKind::SplitCqr,
            Checked::Dtaci(_) => MethodKind::Dtaci,
            Checked::Pid(_) => MethodKind::Pid,
            Checked::PersistentAcqr(_) => MethodKind::PersistentAcqr,
            Checked::PersistentPid(_) => MethodKind::PersistentPid,
            Checked::PersistentDtaci(_) => MethodKind::PersistentDtaci,
        }
    }

    /// The method's name (`acqr`, `persistent-pid`, ...).
    pub fn name(&self) -> &'static str {
        self.kind().name()
    }

    /// See [`MethodKind::is_persistent`].
    pub fn is_persistent(&self) -> bool {
        self.kind().is_persistent()
    }

    /// See [`MethodKind::is_paper`].
    pub fn is_paper(&self) -> bool {
        self.kind().is_paper()
    }

    /// The target miscoverage alpha.
    pub fn alpha(&self) -> f64 {
        match &self.0 {
            Checked::Acqr(p) | Checked::AcqrPaper(p) | Checked::QrPaper(p) => p.alpha(),
            Checked::PersistentAcqr(p) => p.alpha(),
            Checked::Qr(p) | Checked::SplitCqr(p) => p.alpha(),
            Checked::Dtaci(p) | Checked::PersistentDtaci(p) => p.alpha(),
            Checked::Pid(p) | Checked::PersistentPid(p) => p.alpha(),
        }
    }

    /// The ACI step size gamma, for the methods that have one.
    pub fn gamma(&self) -> Option<f64> {
        match &self.0 {
            Checked::Acqr(p) | Checked::AcqrPaper(p) | Checked::PersistentAcqr(p) => {
                Some(p.gamma())
            }
            _ => None,
        }
    }

    /// The score window of the windowed methods (`None`: every score kept,
    /// or a method without a score store).
    pub fn window(&self) -> Option<usize> {
        match &self.0 {
            Checked::Acqr(p) | Checked::PersistentAcqr(p) => p.window(),
            Checked::Dtaci(p) | Checked::PersistentDtaci(p) => p.window(),
            _ => None,
        }
    }

    /// The nonconformity score.
    pub fn score(&self) -> ScoreFunction {
        match &self.0 {
            Checked::Acqr(p) | Checked::AcqrPaper(p) | Checked::QrPaper(p) => p.score(),
            Checked::PersistentAcqr(p) => p.score(),
            Checked::Qr(p) | Checked::SplitCqr(p) => p.score(),
            Checked::Dtaci(p) | Checked::PersistentDtaci(p) => p.score(),
            Checked::Pid(p) | Checked::PersistentPid(p) => p.score(),
        }
    }

    /// The ACI long-run bound on `|mean err - alpha|` after `steps` steps of
    /// one uninterrupted run (Gibbs and Candes; paper eq. 9's update), for the
    /// exact ACQR methods only: the published loop's one-step lag voids it,
    /// and DtACI, PID and the fixed-lambda methods have other (or no) bounds.
    /// `restarts` runs pooled (a reset per trajectory) pool as many bounds;
    /// a persistent method does not restart, so one bound covers them all.
    pub fn aci_bound(&self, steps: u64, restarts: u64) -> Option<f64> {
        match &self.0 {
            Checked::Acqr(p) => {
                Some(restarts.max(1) as f64 * aci_bound(p.alpha_init(), p.gamma(), steps))
            }
            Checked::PersistentAcqr(p) => Some(aci_bound(p.alpha_init(), p.gamma(), steps)),
            _ => None,
        }
    }

    /// A fresh calibrator of this method for `dim`-dimensional outputs.
    pub fn build(&self, dim: usize) -> Result<AnyCalibrator> {
        let persistent = |inner| {
            AnyCalibrator::Persistent(PersistentCalibrator::new(inner, TrajectoryPolicy::KeepAll))
        };
        Ok(match &self.0 {
            Checked::Acqr(p) => AnyCalibrator::Acqr(AcqrCalibrator::new(*p, dim)?),
            Checked::AcqrPaper(p) => {
                AnyCalibrator::Paper(PaperAcqr::new(PaperMethod::Acqr, *p, dim)?)
            }
            Checked::QrPaper(p) => AnyCalibrator::Paper(PaperAcqr::new(PaperMethod::Qr, *p, dim)?),
            Checked::Qr(p) => {
                AnyCalibrator::Fixed(FixedLambda::new(FixedKind::Uncalibrated, *p, dim)?)
            }
            Checked::SplitCqr(p) => {
                AnyCalibrator::Fixed(FixedLambda::new(FixedKind::SplitCqr, *p, dim)?)
            }
            Checked::Dtaci(p) => AnyCalibrator::Dtaci(DtAciCalibrator::new(p.clone(), dim)?),
            Checked::Pid(p) => AnyCalibrator::Pid(QuantileTracker::new(*p, dim)?),
            Checked::PersistentAcqr(p) => {
                persistent(PersistentInner::Acqr(AcqrCalibrator::new(*p, dim)?))
            }
            Checked::PersistentPid(p) => {
                persistent(PersistentInner::Pid(QuantileTracker::new(*p, dim)?))
            }
            Checked::PersistentDtaci(p) => persistent(PersistentInner::DtAci(
                DtAciCalibrator::new(p.clone(), dim)?,
            )),
        })
    }
}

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

impl AnyCalibrator {
    fn get(&self) -> &dyn Calibrator {
        match self {
            AnyCalibrator::Acqr(c) => c,
            AnyCalibrator::Paper(c) => c,
            AnyCalibrator::Fixed(c) => c,
            AnyCalibrator::Dtaci(c) => c,
            AnyCalibrator::Pid(c) => c,
            AnyCalibrator::Persistent(c) => c,
        }
    }

    fn get_mut(&mut self) -> &mut dyn Calibrator {
        match self {
            AnyCalibrator::Acqr(c) => c,
            AnyCalibrator::Paper(c) => c,
            AnyCalibrator::Fixed(c) => c,
            AnyCalibrator::Dtaci(c) => c,
            AnyCalibrator::Pid(c) => c,
            AnyCalibrator::Persistent(c) => c,
        }
    }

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
    /// (see [`MethodKind::takes_warm_start`]); the others refuse with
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
        self.get().name()
    }

    fn dim(&self) -> usize {
        self.get().dim()
    }

    fn interval(&mut self, prediction: Prediction<'_>) -> Result<&Interval> {
        self.get_mut().interval(prediction)
    }

    fn observe(&mut self, truth: &[f64]) -> Result<Step> {
        self.get_mut().observe(truth)
    }

    fn reset(&mut self) {
        self.get_mut().reset();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_method_round_trips_its_name_and_builds() {
        for kind in MethodKind::ALL {
            assert_eq!(kind.name().parse::<MethodKind>().unwrap(), kind);
            let spec: ValidMethodSpec = kind.name().parse().unwrap();
            assert_eq!(spec.kind(), kind);
            assert_eq!(spec.to_string(), kind.name());
            let c = spec.build(3).unwrap();
            assert_eq!(c.spec(), spec, "{kind}");
            assert_eq!(c.name(), kind.name());
            assert_eq!(c.dim(), 3);
        }
        assert!(matches!(
            "ensemble".parse::<MethodKind>(),
            Err(Error::UnknownMethod { .. })
        ));
    }

    #[test]
    fn json_names_the_method_and_takes_defaults() {
        let spec: MethodSpec = serde_json::from_str(r#"{"method":"pid","lr":0.05}"#).unwrap();
        assert_eq!(spec, MethodSpec::Pid(QuantileTrackerParams::new().lr(0.05)));
        let spec: MethodSpec = serde_json::from_str(r#"{"method":"persistent-acqr"}"#).unwrap();
        assert_eq!(spec.kind(), MethodKind::PersistentAcqr);
        let valid = spec.check().unwrap();
        let json = serde_json::to_string(&valid).unwrap();
        assert!(json.contains(r#""window":500"#), "{json}");
        let back: ValidMethodSpec = serde_json::from_str(&json).unwrap();
        assert_eq!(back, valid);
        // An unknown parameter or method is an error, not ignored.
        assert!(serde_json::from_str::<MethodSpec>(r#"{"method":"pid","gamma":0.1}"#).is_err());
        assert!(serde_json::from_str::<MethodSpec>(r#"{"method":"nope"}"#).is_err());
        // Out-of-range values fail when checked, also through serde.
        assert!(
            serde_json::from_str::<ValidMethodSpec>(r#"{"method":"acqr","alpha":1.5}"#).is_err()
        );
    }

    #[test]
    fn parameters_apply_only_where_they_exist() {
        let pid: MethodSpec = "pid".parse().unwrap();
        assert!(matches!(
            pid.clone().gamma(0.01),
            Err(Error::NotAParameter {
                method: "pid",
                parameter: "gamma"
            })
        ));
        assert!(matches!(
            pid.paper(),
            Err(Error::NoPaperLoop { method: "pid" })
        ));
        let acqr = MethodSpec::default()
            .alpha(0.2)
            .gamma(0.01)
            .unwrap()
            .epsilon(0.002);
        let v = acqr.clone().check().unwrap();
        assert_eq!((v.alpha(), v.gamma()), (0.2, Some(0.01)));
        assert_eq!(v.score(), ScoreFunction::Multiplicative { epsilon: 0.002 });
        let paper = acqr.paper().unwrap().check().unwrap();
        assert_eq!(paper.kind(), MethodKind::AcqrPaper);
        assert_eq!(paper.alpha(), 0.2);
        assert!(
            paper.aci_bound(100, 1).is_none(),
            "the published loop has no bound"
        );
        assert!(v.aci_bound(100, 1).is_some());
        let qr: MethodSpec = "qr".parse().unwrap();
        assert_eq!(qr.paper().unwrap().kind(), MethodKind::QrPaper);
        // The published loop has no window.
        let windowed = MethodSpec::AcqrPaper(AcqrParams::new().window(10));
        assert!(matches!(
            windowed.check(),
            Err(Error::NotInPaperLoop { setting: "window" })
        ));
    }

    #[test]
    fn bad_parameters_are_refused_once() {
        for spec in [
            MethodSpec::default().alpha(0.0),
            MethodSpec::default().alpha(f64::NAN),
            MethodSpec::default().gamma(-1.0).unwrap(),
            MethodSpec::default().epsilon(0.0),
            "pid".parse::<MethodSpec>().unwrap().alpha(1.0),
            "dtaci"
                .parse::<MethodSpec>()
                .unwrap()
                .epsilon(f64::INFINITY),
        ] {
            assert!(spec.clone().check().is_err(), "{spec:?}");
        }
    }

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
}
