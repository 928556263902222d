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

use crate::acqr::AcqrCalibrator;
use crate::any::AnyCalibrator;
use crate::dtaci::{DtAciCalibrator, DtAciParams, DtAciValidParams};
use crate::error::{Error, Result};
use crate::paper::{PaperAcqr, PaperMethod, paper_epsilon};
use crate::params::{AcqrParams, AcqrValidParams, aci_bound};
use crate::persistent::{PersistentCalibrator, PersistentInner, TrajectoryPolicy};
use crate::pid::{QuantileTracker, QuantileTrackerParams, QuantileTrackerValidParams};
use crate::score::ScoreFunction;
use crate::split::{FixedKind, FixedLambda, QrParams, QrValidParams};

/// Score window of the persistent methods when none is given: the last this
/// many scores (warm-start scores included) set the quantile. A persistent
/// calibrator lives for a user's whole history, so its memory is bounded.
pub const PERSISTENT_WINDOW: usize = 500;

/// `match` arms over the ten method variants, which [`MethodKind`],
/// [`MethodSpec`] and the checked parameters share by name.
macro_rules! over_methods {
    // The variant's kind.
    (kind of $e:expr, $ty:ident) => {
        over_methods!(@kind $e, $ty, Acqr AcqrPaper Qr QrPaper SplitCqr Dtaci Pid PersistentAcqr PersistentPid PersistentDtaci)
    };
    // The same variant of `$to` around `$body` of the parameters `$p`.
    (map $e:expr, $from:ident => $to:ident, |$p:ident| $body:expr) => {
        over_methods!(@map $e, $from, $to, $p, $body, Acqr AcqrPaper Qr QrPaper SplitCqr Dtaci Pid PersistentAcqr PersistentPid PersistentDtaci)
    };
    // `$body` of the parameters `$p`, whatever the variant.
    (get $e:expr, $from:ident, |$p:ident| $body:expr) => {
        over_methods!(@get $e, $from, $p, $body, Acqr AcqrPaper Qr QrPaper SplitCqr Dtaci Pid PersistentAcqr PersistentPid PersistentDtaci)
    };
    (@kind $e:expr, $ty:ident, $($v:ident)*) => {
        match $e { $($ty::$v(_) => MethodKind::$v,)* }
    };
    (@map $e:expr, $from:ident, $to:ident, $p:ident, $body:expr, $($v:ident)*) => {
        match $e { $($from::$v($p) => $to::$v($body),)* }
    };
    (@get $e:expr, $from:ident, $p:ident, $body:expr, $($v:ident)*) => {
        match $e { $($from::$v($p) => $body,)* }
    };
}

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
        over_methods!(kind of self, MethodSpec)
    }

    /// Target miscoverage alpha, in (0, 1), for any method. Default 0.1.
    pub fn alpha(self, alpha: f64) -> Self {
        over_methods!(map self, MethodSpec => MethodSpec, |p| p.alpha(alpha))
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
        over_methods!(map self, MethodSpec => MethodSpec, |p| p.score(score))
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
pub(crate) enum Checked {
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
pub struct ValidMethodSpec(pub(crate) Checked);

impl TryFrom<MethodSpec> for ValidMethodSpec {
    type Error = Error;

    fn try_from(spec: MethodSpec) -> Result<Self> {
        spec.check()
    }
}

impl From<ValidMethodSpec> for MethodSpec {
    fn from(v: ValidMethodSpec) -> Self {
        over_methods!(map v.0, Checked => MethodSpec, |p| p.into())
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
        over_methods!(kind of &self.0, Checked)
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
        over_methods!(get & self.0, Checked, |p| p.alpha())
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
        over_methods!(get & self.0, Checked, |p| p.score())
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calibrator::Calibrator;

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
}
