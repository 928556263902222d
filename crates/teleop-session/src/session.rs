//! One user's session with one controller: decide, then feedback.

use conformal::{
    AnyCalibrator, Calibrator, IntervalKind, QuantilePrediction, Step, UncertaintyMonitor,
};
use teleop_model::{Predictor, PredictorDims, QuantileOutput};

use crate::adapt::Adaptation;
use crate::error::{Error, Result};
use crate::settings::ValidSessionSettings;

/// What the controller decided for one `(state, input)`: the action to
/// execute, its calibrated interval and whether the robot should stop or
/// ask for help.
///
/// Borrowed from the [`Session`]'s buffers, so producing it allocates nothing.
/// Serialises with non-finite numbers (an unbounded interval's bounds and
/// `U`) as `null`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Decision<'a> {
    /// Index of this step in the session (0-based); the feedback for it is
    /// step `t` of the log.
    pub t: u64,
    /// The controller's point prediction (its mean head), per joint.
    #[cfg_attr(feature = "openapi", schema(value_type = Vec<f64>))]
    pub action: &'a [f64],
    /// Calibrated lower bound per joint (`-inf`, sent as `null`, when unbounded).
    #[cfg_attr(feature = "openapi", schema(value_type = Vec<Option<f64>>))]
    pub lower: &'a [f64],
    /// Calibrated upper bound per joint (`+inf`, sent as `null`, when unbounded).
    #[cfg_attr(feature = "openapi", schema(value_type = Vec<Option<f64>>))]
    pub upper: &'a [f64],
    /// `U_t = ||upper - lower||_2` (paper eq. 11); `inf`, sent as `null`, when unbounded.
    #[cfg_attr(feature = "openapi", schema(value_type = Option<f64>))]
    pub uncertainty: f64,
    /// `U_t > beta`: stop, or ask the person for help.
    pub flagged: bool,
    /// `Bounded`, `Unbounded` or `Empty`.
    #[cfg_attr(feature = "openapi", schema(value_type = String, example = "Bounded"))]
    pub kind: IntervalKind,
    /// Whether the query policy asks the person for the intended action at
    /// this step (`feedback` with it); otherwise the step ends with no label.
    pub ask: bool,
    /// `p_t`: the probability with which this step was going to be asked,
    /// fixed before the draw from the past and this interval only.
    pub label_prob: f64,
}

impl Decision<'_> {
    /// Whether `truth` lies in the interval at every joint: `!err_t` (paper
    /// eq. 10) as the calibrator would have found it. An evaluation that
    /// knows every truth scores the steps that ended with no label with it.
    pub fn covers(&self, truth: &[f64]) -> bool {
        self.kind.contains(self.lower, self.upper, truth)
    }

    /// Interval size: the length averaged over joints (paper eq. 13), `inf`
    /// when unbounded, 0 when empty.
    pub fn size(&self) -> f64 {
        self.kind.size(self.lower, self.upper)
    }
}

/// A [`Decision`] that owns its vectors: what a caller keeps past the
/// session's next call (the Python package's `Decision`, the ROS 2 bridge's
/// tick).
#[derive(Debug, Clone, PartialEq)]
pub struct OwnedDecision {
    /// Index of this step in the session (0-based).
    pub t: u64,
    /// The controller's point prediction, per joint.
    pub action: Vec<f64>,
    /// Calibrated lower bound per joint (`-inf` when unbounded).
    pub lower: Vec<f64>,
    /// Calibrated upper bound per joint (`+inf` when unbounded).
    pub upper: Vec<f64>,
    /// `U_t = ||upper - lower||_2` (paper eq. 11).
    pub uncertainty: f64,
    /// `U_t > beta`.
    pub flagged: bool,
    /// `Bounded`, `Unbounded` or `Empty`.
    pub kind: IntervalKind,
    /// Whether the query policy asks for the intended action.
    pub ask: bool,
    /// `p_t`, the probability of asking.
    pub label_prob: f64,
}

impl From<Decision<'_>> for OwnedDecision {
    fn from(d: Decision<'_>) -> Self {
        Self {
            t: d.t,
            action: d.action.to_vec(),
            lower: d.lower.to_vec(),
            upper: d.upper.to_vec(),
            uncertainty: d.uncertainty,
            flagged: d.flagged,
            kind: d.kind,
            ask: d.ask,
            label_prob: d.label_prob,
        }
    }
}

/// The last completed step, as the persistence layer records it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepRecord<'a> {
    /// Index of the step in the session.
    pub n: u64,
    /// Robot state given to `decide`.
    pub state: &'a [f64],
    /// Low-dimensional input given to `decide`.
    pub input: &'a [f64],
    /// The controller's predicted lower bound.
    pub pred_lower: &'a [f64],
    /// The controller's predicted mean.
    pub pred_mean: &'a [f64],
    /// The controller's predicted upper bound.
    pub pred_upper: &'a [f64],
    /// The intended action given to `feedback`; `None` for a step that
    /// ended with no label.
    pub truth: Option<&'a [f64]>,
    /// What the calibrator reported; `None` for a step with no label.
    pub step: Option<Step>,
    /// `U_t` of the decision.
    pub uncertainty: f64,
    /// Whether the decision was flagged.
    pub flagged: bool,
    /// Whether the query policy asked (a step asked may go unanswered).
    pub asked: bool,
    /// `p_t`, the probability with which the step was going to be asked.
    pub label_prob: f64,
}

#[derive(Debug, Clone, Copy)]
struct Pending {
    uncertainty: f64,
    flagged: bool,
    kind: IntervalKind,
    ask: bool,
    label_prob: f64,
}

/// How the last step ended.
#[derive(Debug, Clone, Copy)]
struct Last {
    step: Option<Step>,
    pending: Pending,
}

/// The largest magnitude a value may have: the controllers compute in `f32`.
const F32_MAX: f64 = f32::MAX as f64;

/// Checks a vector's length and that every value is a finite `f32`.
fn check(what: &'static str, v: &[f64], expected: usize) -> Result<()> {
    if v.len() != expected {
        return Err(Error::DimensionMismatch {
            what,
            expected,
            got: v.len(),
        });
    }
    match v
        .iter()
        .position(|x| !(x.is_finite() && x.abs() <= F32_MAX))
    {
        Some(index) => Err(Error::NonFinite {
            what,
            index,
            value: v[index],
        }),
        None => Ok(()),
    }
}

/// One user's session with one controller: the control step every front
/// end runs (the replays, the benchmarks, the server, the Python package).
///
/// Per control step call [`Session::decide`] with the robot state and the
/// person's low-dimensional input, act on the [`Decision`], and once the
/// intended action is known call [`Session::feedback`], which updates the
/// calibrator. Every buffer is allocated at construction, so in steady state
/// neither call allocates (checked by `tests/alloc.rs`).
///
/// A refused call (a wrong length, NaN, infinity or a value beyond `f32`, a
/// feedback without a decision) returns a typed error and changes nothing:
/// not the pending decision, not the calibrator. A second `decide` before
/// `feedback` supersedes the first.
///
/// ```
/// use teleop_model::{ControllerConfig, QuantileController};
/// use teleop_session::{Session, SessionSettings};
///
/// let net = QuantileController::init(ControllerConfig::PAPER_7DOF, 1)?;
/// let settings = SessionSettings::new()
///     .method("pid".parse()?)
///     .beta(0.5)
///     .check()?;
/// let mut session = Session::new(net, settings)?;
/// for k in 0..50 {
///     let x = k as f64 * 0.01;
///     let d = session.decide(&[x; 7], &[0.3, -0.1])?;
///     assert_eq!(d.action.len(), 7);
///     if d.flagged {
///         // U_t > beta: stop the arm, or ask the person for help.
///     }
///     session.feedback(&[0.002 * x; 7])?; // the intended action, known after the fact
/// }
/// assert_eq!(session.steps(), 50);
/// assert!(session.feedback(&[0.0; 7]).is_err(), "feedback needs a new decision");
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug)]
pub struct Session<P: Predictor> {
    predictor: P,
    scratch: P::Scratch,
    dims: PredictorDims,
    settings: ValidSessionSettings,
    monitor: UncertaintyMonitor,
    calibrator: AnyCalibrator,
    /// The predictor's output of the decide in progress.
    out: QuantileOutput,
    /// The pending (or last) decision's inputs, prediction and interval.
    state: Vec<f64>,
    input: Vec<f64>,
    pred: QuantileOutput,
    ilower: Vec<f64>,
    iupper: Vec<f64>,
    truth: Vec<f64>,
    pending: Option<Pending>,
    last: Option<Last>,
    steps: u64,
    /// Steps the query policy asked, of `steps`.
    asked: u64,
    /// How the controller learns its user, when the settings say it does.
    adaptation: Option<Adaptation>,
}

impl<P: Predictor> Session<P> {
    /// A fresh session for `predictor` with a new calibrator.
    pub fn new(predictor: P, settings: ValidSessionSettings) -> Result<Self> {
        let calibrator = settings.method().build(predictor.dims().action)?;
        Self::resume(predictor, settings, calibrator, 0, 0)
    }

    /// A session continuing from `calibrator`, which has seen `steps` steps,
    /// `asked` of them asked by the query policy.
    pub fn resume(
        predictor: P,
        settings: ValidSessionSettings,
        calibrator: AnyCalibrator,
        steps: u64,
        asked: u64,
    ) -> Result<Self> {
        let dims = predictor.dims();
        if predictor.kind() == teleop_model::PredictorKind::Point
            && settings.method().score() != conformal::ScoreFunction::Additive
        {
            return Err(Error::PointNeedsAdditiveScore);
        }
        if calibrator.dim() != dims.action {
            return Err(Error::ModelDimensions {
                stored: calibrator.dim(),
                model: dims.action,
            });
        }
        let adaptation = match settings.adapt() {
            Some(adapt) => Some(Adaptation::new(&predictor, adapt.clone())?),
            None => None,
        };
        let a = dims.action;
        let mut session = Self {
            monitor: settings.monitor(),
            predictor,
            scratch: P::Scratch::default(),
            dims,
            settings,
            calibrator,
            out: QuantileOutput::new(a),
            state: vec![0.0; dims.state],
            input: vec![0.0; dims.input],
            pred: QuantileOutput::new(a),
            ilower: vec![0.0; a],
            iupper: vec![0.0; a],
            truth: vec![0.0; a],
            pending: None,
            last: None,
            steps,
            asked: asked.min(steps),
            adaptation,
        };
        // One prediction sizes the scratch buffers, so the first real decide
        // does not allocate either. A predictor that cannot predict here (a
        // client predictor, whose predictions come with each decision) says
        // so again at the first decide.
        let (s, u) = (vec![0.0; dims.state], vec![0.0; dims.input]);
        let _ = session
            .predictor
            .predict_into(&s, &u, &mut session.scratch, &mut session.out);
        Ok(session)
    }

    /// The controller.
    pub fn predictor(&self) -> &P {
        &self.predictor
    }

    /// How the controller learns its user, if the settings say it does.
    pub fn adaptation(&self) -> Option<&Adaptation> {
        self.adaptation.as_ref()
    }

    /// The same, to restore stored versions or take the new ones.
    pub fn adaptation_mut(&mut self) -> Option<&mut Adaptation> {
        self.adaptation.as_mut()
    }

    /// The version of the controller deciding now: 0 for the one the session
    /// was made with, `k` after the `k`-th adapted version took over.
    pub fn controller_version(&self) -> u32 {
        self.adaptation.as_ref().map_or(0, Adaptation::version)
    }

    /// Gives an adapting session the training population its rounds replay a
    /// share of (rows of `state ++ input` and the action).
    pub fn set_replay_population(
        &mut self,
        rows: std::sync::Arc<teleop_model::TrainingData>,
    ) -> Result<()> {
        match &mut self.adaptation {
            Some(a) => a.set_replay_population(rows),
            None => Err(Error::ReplayPopulation {
                reason: "the session does not adapt (settings: adapt)".into(),
            }),
        }
    }

    /// The controller's buffers after the last prediction, for what a model
    /// reports beyond its bounds (e.g. an ensemble's half-widths).
    pub fn scratch(&self) -> &P::Scratch {
        &self.scratch
    }

    /// The controller's widths.
    pub fn dims(&self) -> PredictorDims {
        self.dims
    }

    /// The settings.
    pub fn settings(&self) -> &ValidSessionSettings {
        &self.settings
    }

    /// The calibrator.
    pub fn calibrator(&self) -> &AnyCalibrator {
        &self.calibrator
    }

    /// Steps ended (with a label or without) since the session was created
    /// (across restarts).
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Of [`Session::steps`], those the query policy asked.
    pub fn asked(&self) -> u64 {
        self.asked
    }

    /// The step index of the pending decision, if any.
    pub fn pending(&self) -> Option<u64> {
        self.pending.map(|_| self.steps)
    }

    /// Changes the monitor threshold (it does not affect calibration).
    pub fn set_beta(&mut self, beta: f64) -> Result<()> {
        let settings = self.settings.with_beta(beta)?;
        self.monitor = settings.monitor();
        self.settings = settings;
        Ok(())
    }

    /// Starts a new trajectory: the calibrator resets as its method says (a
    /// persistent method keeps what it learned); a pending decision is dropped.
    pub fn start_trajectory(&mut self) {
        self.calibrator.reset();
        self.pending = None;
    }

    /// Warm-starts the calibrator from held-out scores (persistent methods
    /// and split CQR; see [`conformal::AnyCalibrator::warm_start`]).
    pub fn warm_start(&mut self, scores: &[f64]) -> Result<()> {
        Ok(self.calibrator.warm_start(scores)?)
    }

    /// Runs the controller on `(state, input)` and calibrates its interval.
    ///
    /// `state` must have the controller's `S` values and `input` its `L`,
    /// each a finite `f32`; otherwise the error names the vector and index,
    /// and nothing changes.
    pub fn decide(&mut self, state: &[f64], input: &[f64]) -> Result<Decision<'_>> {
        check("state", state, self.dims.state)?;
        check("input", input, self.dims.input)?;
        // The step boundary: a finished adaptation round takes over here,
        // never inside a step.
        let adapted = match &mut self.adaptation {
            Some(a) => {
                a.boundary(self.steps);
                a.predict_into(state, input, &mut self.out)
            }
            None => None,
        };
        match adapted {
            Some(r) => r?,
            None => self
                .predictor
                .predict_into(state, input, &mut self.scratch, &mut self.out)?,
        }
        self.calibrate(state, input)
    }

    /// The control step with a prediction computed elsewhere (the client's
    /// own controller, a [`teleop_model::ClientPredictor`] session): calibrates
    /// `(lower, mean, upper)`, `A` finite `f32` values each, exactly as
    /// [`Session::decide`] calibrates the predictor's. `state` and `input`
    /// (the declared `S` and `L` values) are kept for the log. A refused call
    /// changes nothing.
    pub fn decide_with(
        &mut self,
        state: &[f64],
        input: &[f64],
        lower: &[f64],
        mean: &[f64],
        upper: &[f64],
    ) -> Result<Decision<'_>> {
        check("state", state, self.dims.state)?;
        check("input", input, self.dims.input)?;
        let a = self.dims.action;
        check("lower", lower, a)?;
        check("mean", mean, a)?;
        check("upper", upper, a)?;
        self.out.lower.copy_from_slice(lower);
        self.out.mean.copy_from_slice(mean);
        self.out.upper.copy_from_slice(upper);
        self.calibrate(state, input)
    }

    /// Calibrates the prediction in `out` for `(state, input)`: the interval
    /// and the monitor's flag become the pending decision.
    fn calibrate(&mut self, state: &[f64], input: &[f64]) -> Result<Decision<'_>> {
        let interval = self.calibrator.interval(QuantilePrediction::new(
            &self.out.lower,
            &self.out.mean,
            &self.out.upper,
        ))?;
        // Nothing failed: the decision becomes the pending one.
        let flag = self.monitor.check(interval);
        let label_prob = self.settings.query().label_prob(
            flag.uncertainty,
            flag.flagged,
            self.settings.beta(),
            self.steps,
            self.asked,
        );
        // p_t is fixed before the draw; p_t = 1 asks without drawing.
        let ask = label_prob >= 1.0
            || (label_prob > 0.0
                && crate::policy::label_draw(self.settings.label_seed(), self.steps) < label_prob);
        self.ilower.copy_from_slice(&interval.lower);
        self.iupper.copy_from_slice(&interval.upper);
        let kind = interval.kind;
        self.state.copy_from_slice(state);
        self.input.copy_from_slice(input);
        self.pred.lower.copy_from_slice(&self.out.lower);
        self.pred.mean.copy_from_slice(&self.out.mean);
        self.pred.upper.copy_from_slice(&self.out.upper);
        self.pending = Some(Pending {
            uncertainty: flag.uncertainty,
            flagged: flag.flagged,
            kind,
            ask,
            label_prob,
        });
        Ok(self.decision())
    }

    /// The pending decision again, if there is one.
    pub fn pending_decision(&self) -> Option<Decision<'_>> {
        self.pending.map(|_| self.decision())
    }

    /// The controller's prediction behind the pending (or last) decision.
    pub fn prediction(&self) -> &QuantileOutput {
        &self.pred
    }

    fn decision(&self) -> Decision<'_> {
        let p = self.pending.unwrap_or(Pending {
            uncertainty: f64::INFINITY,
            flagged: true,
            kind: IntervalKind::Unbounded,
            ask: false,
            label_prob: 0.0,
        });
        Decision {
            t: self.steps,
            action: &self.pred.mean,
            lower: &self.ilower,
            upper: &self.iupper,
            uncertainty: p.uncertainty,
            flagged: p.flagged,
            kind: p.kind,
            ask: p.ask,
            label_prob: p.label_prob,
        }
    }

    /// Tells the calibrator the action the person intended for the pending
    /// decision, which the query policy asked; returns what the calibration
    /// step did. The update is weighted by `1 / p_t` (`p_t = 1`, every step
    /// asked, is the paper's update). The action must have `A` finite `f32`
    /// values, and the step must have been asked ([`Error::NotAsked`]: end
    /// it with [`Session::skip`]); otherwise nothing changes.
    pub fn feedback(&mut self, intended_action: &[f64]) -> Result<Step> {
        let Some(p) = self.pending else {
            return Err(Error::NoPendingDecision);
        };
        if !p.ask {
            return Err(Error::NotAsked {
                t: self.steps,
                label_prob: p.label_prob,
            });
        }
        check("action", intended_action, self.truth.len())?;
        let step = self
            .calibrator
            .observe_labelled(intended_action, p.label_prob)?;
        self.truth.copy_from_slice(intended_action);
        self.end_step(Some(step), p);
        if let Some(a) = &mut self.adaptation {
            a.observe(&self.state, &self.input, &self.truth, self.steps - 1);
        }
        Ok(step)
    }

    /// Ends the pending step with no label: the policy did not ask, or the
    /// person did not answer. The calibrator learns nothing from it; the
    /// next step follows. A method that needs every label refuses
    /// (`conformal::Error::NoIntermittent`), and nothing changes.
    pub fn skip(&mut self) -> Result<()> {
        let Some(p) = self.pending else {
            return Err(Error::NoPendingDecision);
        };
        self.calibrator.skip()?;
        self.end_step(None, p);
        Ok(())
    }

    fn end_step(&mut self, step: Option<Step>, pending: Pending) {
        self.pending = None;
        self.last = Some(Last { step, pending });
        self.steps += 1;
        self.asked += u64::from(pending.ask);
    }

    /// The step ended by the last successful [`Session::feedback`] or
    /// [`Session::skip`].
    pub fn last_step(&self) -> Option<StepRecord<'_>> {
        self.last.map(|last| StepRecord {
            n: self.steps - 1,
            state: &self.state,
            input: &self.input,
            pred_lower: &self.pred.lower,
            pred_mean: &self.pred.mean,
            pred_upper: &self.pred.upper,
            truth: last.step.map(|_| &self.truth[..]),
            step: last.step,
            uncertainty: last.pending.uncertainty,
            flagged: last.pending.flagged,
            asked: last.pending.ask,
            label_prob: last.pending.label_prob,
        })
    }
}

/// What re-applying a logged step did: its interval's `U_t`, and the
/// calibration step when it had a label.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Replayed {
    /// `U_t` of the re-computed interval.
    pub uncertainty: f64,
    /// The calibration step; `None` for a step with no label.
    pub step: Option<Step>,
}

/// Re-applies a logged step to a calibrator without the controller (how a
/// store resumes a session from its log): its prediction, then its label
/// (the intended action and `p_t`) or none.
pub fn replay_step(
    calibrator: &mut AnyCalibrator,
    lower: &[f64],
    mean: &[f64],
    upper: &[f64],
    label: Option<(&[f64], f64)>,
) -> Result<Replayed> {
    let uncertainty = calibrator
        .interval(QuantilePrediction::new(lower, mean, upper))?
        .uncertainty();
    let step = match label {
        Some((truth, p)) => Some(calibrator.observe_labelled(truth, p)?),
        None => {
            calibrator.skip()?;
            None
        }
    };
    Ok(Replayed { uncertainty, step })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::settings::{DEFAULT_BETA, SessionSettings};
    use conformal::MethodKind;
    use teleop_model::{ControllerConfig, QuantileController};

    fn session(method: MethodKind) -> Session<QuantileController> {
        let net = QuantileController::init(ControllerConfig::PAPER_7DOF, 3).unwrap();
        let settings = SessionSettings::new()
            .method(method.spec())
            .check()
            .unwrap();
        Session::new(net, settings).unwrap()
    }

    #[test]
    fn a_client_predictors_session_calibrates_the_predictions_it_is_given() {
        let settings = SessionSettings::new()
            .method(MethodKind::Pid.spec())
            .beta(0.5)
            .check()
            .unwrap();
        let mut model = session(MethodKind::Pid);
        let client = teleop_model::ClientPredictor::new(PredictorDims {
            state: 0,
            input: 0,
            action: 7,
        })
        .unwrap();
        let mut remote = Session::new(client, settings).unwrap();
        // The client sends what the model would have predicted: the same decisions.
        for k in 0..40 {
            let x = f64::from(k) * 0.01;
            let d = model.decide(&[x; 7], &[0.3, -0.1]).unwrap();
            let (lower, upper, action) = (d.lower.to_vec(), d.upper.to_vec(), d.action.to_vec());
            let p = model.prediction().clone();
            let r = remote
                .decide_with(&[], &[], &p.lower, &p.mean, &p.upper)
                .unwrap();
            assert_eq!(
                (r.lower, r.upper, r.action),
                (&lower[..], &upper[..], &action[..])
            );
            let truth = [0.002 * x; 7];
            // PID has no alpha (NaN): compare the steps as printed.
            let (a, b) = (
                model.feedback(&truth).unwrap(),
                remote.feedback(&truth).unwrap(),
            );
            assert_eq!(format!("{a:?}"), format!("{b:?}"));
        }
        // Without a prediction it cannot decide; a bad prediction changes nothing.
        assert!(remote.decide(&[], &[]).is_err());
        let before = remote.calibrator().state();
        let nan = [f64::NAN; 7];
        assert!(
            remote
                .decide_with(&[], &[], &nan, &[0.0; 7], &[0.1; 7])
                .is_err()
        );
        assert!(
            remote
                .decide_with(&[], &[], &[0.0; 6], &[0.0; 7], &[0.1; 7])
                .is_err()
        );
        assert!(
            remote
                .decide_with(&[1.0], &[], &[0.0; 7], &[0.0; 7], &[0.1; 7])
                .is_err()
        );
        assert!(remote.feedback(&[0.0; 7]).is_err(), "no pending decision");
        assert_eq!(remote.calibrator().state(), before);
    }

    #[test]
    fn bad_input_is_a_typed_error_and_changes_nothing() {
        let mut s = session(MethodKind::Acqr);
        assert!(matches!(
            s.feedback(&[0.0; 7]),
            Err(Error::NoPendingDecision)
        ));
        assert!(matches!(
            s.decide(&[0.0; 6], &[0.0; 2]),
            Err(Error::DimensionMismatch {
                what: "state",
                expected: 7,
                got: 6
            })
        ));
        assert!(matches!(
            s.decide(&[0.0; 7], &[f64::NAN, 0.0]),
            Err(Error::NonFinite {
                what: "input",
                index: 0,
                ..
            })
        ));
        let before = s.decide(&[0.1; 7], &[0.2, 0.3]).unwrap().action.to_vec();
        assert!(s.decide(&[0.1; 7], &[0.2]).is_err());
        assert!(matches!(
            s.decide(&[1e39, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], &[0.2, 0.3]),
            Err(Error::NonFinite {
                what: "state",
                index: 0,
                ..
            })
        ));
        assert_eq!(s.pending_decision().unwrap().action, &before[..]);
        assert!(matches!(
            s.feedback(&[0.0; 3]),
            Err(Error::DimensionMismatch { what: "action", .. })
        ));
        assert!(matches!(
            s.feedback(&[0.0, 0.0, 0.0, f64::INFINITY, 0.0, 0.0, 0.0]),
            Err(Error::NonFinite {
                what: "action",
                index: 3,
                ..
            })
        ));
        assert!(s.feedback(&[1e39, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]).is_err());
        assert_eq!(s.steps(), 0);
        assert_eq!(s.feedback(&[0.0; 7]).unwrap().t, 0);
        assert_eq!(s.steps(), 1);
        assert_eq!(s.calibrator().state(), {
            let mut t = session(MethodKind::Acqr);
            t.decide(&[0.1; 7], &[0.2, 0.3]).unwrap();
            t.feedback(&[0.0; 7]).unwrap();
            t.calibrator().state()
        });
    }

    #[test]
    fn decisions_are_flagged_by_beta() {
        let mut s = session(MethodKind::Pid);
        s.set_beta(1e6).unwrap();
        let d = s.decide(&[0.0; 7], &[0.0; 2]).unwrap();
        assert_eq!(d.kind, IntervalKind::Bounded, "PID is bounded from step 0");
        assert!(!d.flagged);
        s.set_beta(0.0).unwrap();
        assert!(s.decide(&[0.0; 7], &[0.0; 2]).unwrap().flagged);
        assert!(s.set_beta(-1.0).is_err());
        assert_eq!(s.settings().beta(), 0.0, "a refused beta changes nothing");
    }

    #[test]
    fn a_fresh_acqr_interval_is_unbounded_and_flagged() {
        let mut s = session(MethodKind::Acqr);
        let d = s.decide(&[0.0; 7], &[0.5, -0.2]).unwrap();
        assert!(d.flagged);
        assert_eq!(d.kind, IntervalKind::Unbounded);
        assert_eq!(d.uncertainty, f64::INFINITY);
    }

    fn with_policy(method: MethodKind, query: &str, seed: u64) -> Session<QuantileController> {
        let net = QuantileController::init(ControllerConfig::PAPER_7DOF, 3).unwrap();
        let settings = SessionSettings::new()
            .method(method.spec())
            .beta(0.5)
            .query(query.parse().unwrap())
            .label_seed(seed)
            .check()
            .unwrap();
        Session::new(net, settings).unwrap()
    }

    /// Steps `s` `n` times, labelling the asked steps; returns the asks.
    fn drive(s: &mut Session<QuantileController>, from: u64, n: u64) -> Vec<(bool, f64)> {
        (from..from + n)
            .map(|k| {
                let x = k as f64 * 0.01;
                let d = s.decide(&[x; 7], &[0.3, -0.1]).unwrap();
                let asked = (d.ask, d.label_prob);
                if asked.0 {
                    s.feedback(&[0.002 * x; 7]).unwrap();
                } else {
                    s.skip().unwrap();
                }
                asked
            })
            .collect()
    }

    #[test]
    fn a_policy_asks_some_steps_and_a_resumed_session_asks_the_same() {
        let mut whole = with_policy(MethodKind::Pid, "budget:25,100", 9);
        let asks = drive(&mut whole, 0, 400);
        let asked = asks.iter().filter(|a| a.0).count() as u64;
        assert_eq!(whole.asked(), asked);
        assert!((85..=115).contains(&asked), "{asked} of 400");
        assert!(asks.iter().all(|a| a.1 >= 0.0625 && a.1 <= 1.0));
        // The same session stopped after 150 steps and resumed from its
        // calibrator and counts asks the same questions after.
        let mut first = with_policy(MethodKind::Pid, "budget:25,100", 9);
        let head = drive(&mut first, 0, 150);
        let net = QuantileController::init(ControllerConfig::PAPER_7DOF, 3).unwrap();
        let cal = AnyCalibrator::resume(first.calibrator().state(), first.settings().method(), 7)
            .unwrap();
        let mut resumed = Session::resume(
            net,
            first.settings().clone(),
            cal,
            first.steps(),
            first.asked(),
        )
        .unwrap();
        let tail = drive(&mut resumed, 150, 250);
        assert_eq!([head, tail].concat(), asks);
        assert_eq!(resumed.calibrator().state(), whole.calibrator().state());
        // Another label seed asks other steps.
        let other = drive(
            &mut with_policy(MethodKind::Pid, "budget:25,100", 10),
            0,
            400,
        );
        assert_ne!(other, asks);
    }

    #[test]
    fn an_unasked_step_takes_no_label_and_a_refused_call_changes_nothing() {
        let mut s = with_policy(MethodKind::Acqr, "random:0.3", 1);
        let mut refused = 0;
        for k in 0..60 {
            let d = s.decide(&[0.01 * f64::from(k); 7], &[0.3, -0.1]).unwrap();
            let (t, ask) = (d.t, d.ask);
            if ask {
                s.feedback(&[0.0; 7]).unwrap();
            } else {
                let before = s.calibrator().state();
                assert!(matches!(
                    s.feedback(&[0.0; 7]),
                    Err(Error::NotAsked { t: n, label_prob: 0.3 }) if n == t
                ));
                assert_eq!(s.calibrator().state(), before);
                assert_eq!(s.pending(), Some(t));
                s.skip().unwrap();
                refused += 1;
            }
            // A second label for the step: nothing pending any more.
            assert!(matches!(
                s.feedback(&[0.0; 7]),
                Err(Error::NoPendingDecision)
            ));
            assert!(matches!(s.skip(), Err(Error::NoPendingDecision)));
            let rec = s.last_step().unwrap();
            assert_eq!(
                (rec.asked, rec.truth.is_some(), rec.label_prob),
                (ask, ask, 0.3)
            );
        }
        assert!(refused > 20, "{refused}");
        assert_eq!(s.steps(), 60);
        // `always` with a published loop is fine; any other policy is not.
        let paper = SessionSettings::new().method(MethodKind::AcqrPaper.spec());
        assert!(paper.clone().check().is_ok());
        assert!(matches!(
            paper.query("random:0.5".parse().unwrap()).check(),
            Err(Error::PolicyNeedsIntermittent { .. })
        ));
    }

    #[test]
    fn asking_every_step_is_the_paper_update_bit_for_bit() {
        for method in [MethodKind::Acqr, MethodKind::Pid, MethodKind::Dtaci] {
            let mut a = session(method);
            let mut b = with_policy(method, "always", 5);
            b.set_beta(DEFAULT_BETA).unwrap();
            for k in 0..80 {
                let x = f64::from(k) * 0.01;
                let da = a.decide(&[x; 7], &[0.3, -0.1]).unwrap().uncertainty;
                let db = b.decide(&[x; 7], &[0.3, -0.1]).unwrap();
                assert!(db.ask && db.label_prob == 1.0);
                assert_eq!(da.to_bits(), db.uncertainty.to_bits());
                let sa = a.feedback(&[0.002 * x; 7]).unwrap();
                let sb = b.feedback(&[0.002 * x; 7]).unwrap();
                assert_eq!(format!("{sa:?}"), format!("{sb:?}"));
            }
            assert_eq!(a.calibrator().state(), b.calibrator().state());
        }
    }
}
