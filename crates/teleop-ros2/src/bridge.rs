//! The bridge's control step, without DDS: messages in, one command out per
//! tick, with every safety stop decided here (and tested here).

use conformal::Step;
use teleop_session::OwnedDecision;
use teleop_sim::wrap_angle;

use crate::config::{BridgeConfig, FeedbackSource};
use crate::error::{Error, Result};
use crate::joints::positions_in_order;
use crate::joystick::{confirm_pressed, joystick_input};
use crate::messages::{Float64MultiArray, JointState, Joy};
use teleop_store::LocalSession;

/// Why the bridge sent what it sent this tick.
#[derive(Debug, Clone, PartialEq)]
pub enum Reason {
    /// Driving: the controller's action, clipped to the velocity limits.
    Driving,
    /// The stick is inside its deadzone: holding still.
    Idle,
    /// No joystick message yet.
    NoJoystick,
    /// The last joystick message is older than the timeout.
    StaleJoystick,
    /// No joint states yet.
    NoJointStates,
    /// The last joint states are older than the timeout.
    StaleJointStates,
    /// This step was flagged (U_t > beta) and `stop_on_flag` is on: stopped,
    /// asking the person to confirm.
    Flagged,
    /// Stopped on an earlier flag, waiting for the confirm button.
    AwaitingConfirm,
    /// Something failed (the message says what): stopped.
    Error(String),
}

impl Reason {
    /// The number the status topic carries for this reason.
    pub fn code(&self) -> u8 {
        match self {
            Reason::Driving => 0,
            Reason::Idle => 1,
            Reason::NoJoystick => 2,
            Reason::StaleJoystick => 3,
            Reason::NoJointStates => 4,
            Reason::StaleJointStates => 5,
            Reason::Flagged => 6,
            Reason::AwaitingConfirm => 7,
            Reason::Error(_) => 8,
        }
    }

    /// A short description.
    pub fn text(&self) -> String {
        match self {
            Reason::Driving => "driving".into(),
            Reason::Idle => "holding still (stick in its deadzone)".into(),
            Reason::NoJoystick => "stopped: no joystick yet".into(),
            Reason::StaleJoystick => "stopped: the joystick went stale".into(),
            Reason::NoJointStates => "stopped: no joint states yet".into(),
            Reason::StaleJointStates => "stopped: the joint states went stale".into(),
            Reason::Flagged => "stopped: uncertain (U > beta), press confirm to go on".into(),
            Reason::AwaitingConfirm => "stopped: waiting for the confirm button".into(),
            Reason::Error(e) => format!("stopped: {e}"),
        }
    }
}

/// What one tick produced.
#[derive(Debug, Clone, PartialEq)]
pub struct Tick {
    /// Joint velocities to command, rad/s, in the configured joint order
    /// (all zero unless driving).
    pub command: Vec<f64>,
    /// Why.
    pub reason: Reason,
    /// This tick's decision, if it decided.
    pub decided: Option<OwnedDecision>,
    /// The calibration step this tick completed (the feedback of the last
    /// commanded decision, when the query policy asked for it), if any.
    pub feedback: Option<Step>,
    /// Whether this tick ended the last commanded step with no label (the
    /// query policy did not ask for it).
    pub skipped: bool,
}

/// Counts kept for the diagnostics.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Counts {
    /// Ticks run.
    pub ticks: u64,
    /// Ticks that commanded motion.
    pub driven: u64,
    /// Decisions flagged (U_t > beta).
    pub flagged: u64,
    /// Stops on a flag that asked the person (`stop_on_flag`).
    pub queries: u64,
    /// Of those, confirmed.
    pub confirmed: u64,
    /// Ticks stopped because an input was missing or stale.
    pub stale: u64,
    /// Ticks stopped on an error, and refused messages.
    pub errors: u64,
    /// Commanded steps labelled with their intended action (asked by the
    /// query policy).
    pub labelled: u64,
    /// Commanded steps ended with no label (not asked by the query policy).
    pub skipped: u64,
}

#[derive(Debug, Clone)]
struct JoySample {
    at: f64,
    input: Option<[f64; 2]>,
    confirm: bool,
}

#[derive(Debug, Clone)]
struct Commanded {
    at: f64,
    q: Vec<f64>,
    /// Whether the query policy asked for this step's intended action.
    ask: bool,
}

/// The bridge: feed it messages as they arrive (`on_*`, with the time they
/// arrived, seconds on a monotonic clock) and call [`Bridge::tick`] at the
/// control rate; send each [`Tick::command`].
///
/// Every tick first completes the calibration step of the last command: its
/// feedback when the session's query policy asked for it (and the intended
/// action is known by then; otherwise the next decision supersedes it), no
/// label ([`LocalSession::skip`]) when the policy did not ask. Then it stops the arm (a zero command) when the joystick or
/// the joint states are missing or older than their timeouts, while a stop
/// on a flag waits for the confirm button (a fresh press: released, then
/// pressed; it then drives through the run of flagged steps it answered, and
/// asks again at the first flag after an unflagged step), when the stick is
/// in its deadzone,
/// or when anything fails; otherwise it decides and commands the action times
/// the rate, clipped per joint. A refused message changes nothing: the
/// previous one stays in force until its timeout.
#[derive(Debug)]
pub struct Bridge {
    config: BridgeConfig,
    live: LocalSession,
    joy: Option<JoySample>,
    state: Option<(f64, Vec<f64>)>,
    correction: Option<(f64, Vec<f64>)>,
    /// Stopped on a flag: whether the confirm button has been pressed since.
    awaiting: Option<bool>,
    /// The person confirmed the current run of flagged steps: drive through
    /// it, and ask again at the next flag after an unflagged step.
    acknowledged: bool,
    commanded: Option<Commanded>,
    counts: Counts,
    last_error: Option<String>,
    scratch: Vec<f64>,
}

impl Bridge {
    /// A bridge driving `live` (a controller's session, in memory or stored).
    pub fn new(config: BridgeConfig, live: LocalSession) -> Result<Self> {
        let dims = live.session().dims();
        if dims.action != config.joints.len() || dims.input != 2 {
            return Err(Error::InvalidParameter {
                name: "--model",
                value: format!("{} actions, {} inputs", dims.action, dims.input),
                reason: format!(
                    "the bridge is configured for {} joints and a 2-D input",
                    config.joints.len()
                ),
            });
        }
        if dims.state != config.joints.len() {
            return Err(Error::InvalidParameter {
                name: "--model",
                value: format!("state width {}", dims.state),
                reason: format!(
                    "the bridge gives the controller the {} joint positions as its state",
                    config.joints.len()
                ),
            });
        }
        Ok(Self {
            config,
            live,
            joy: None,
            state: None,
            correction: None,
            awaiting: None,
            acknowledged: false,
            commanded: None,
            counts: Counts::default(),
            last_error: None,
            scratch: Vec::new(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &BridgeConfig {
        &self.config
    }

    /// The session.
    pub fn live(&self) -> &LocalSession {
        &self.live
    }

    /// The counts so far.
    pub fn counts(&self) -> &Counts {
        &self.counts
    }

    /// The last error, if any.
    pub fn last_error(&self) -> Option<&str> {
        self.last_error.as_deref()
    }

    /// Seconds since the last joystick and joint-state messages at `now`.
    pub fn ages(&self, now: f64) -> (Option<f64>, Option<f64>) {
        (
            self.joy.as_ref().map(|j| now - j.at),
            self.state.as_ref().map(|s| now - s.0),
        )
    }

    fn refused(&mut self, e: Error) -> Error {
        self.counts.errors += 1;
        self.last_error = Some(e.to_string());
        e
    }

    /// A `Joy` message arrived at `now`.
    pub fn on_joy(&mut self, now: f64, msg: &Joy) -> Result<()> {
        let input = joystick_input(&self.config, &self.config.topics.joy, &msg.axes)
            .map_err(|e| self.refused(e))?;
        let confirm = confirm_pressed(&self.config, &msg.buttons);
        let pressed_now = confirm && !self.joy.as_ref().is_some_and(|j| j.confirm);
        if let Some(seen) = &mut self.awaiting {
            *seen |= pressed_now;
        }
        self.joy = Some(JoySample {
            at: now,
            input,
            confirm,
        });
        Ok(())
    }

    /// A `JointState` message arrived at `now`.
    pub fn on_joint_state(&mut self, now: f64, msg: &JointState) -> Result<()> {
        let mut q = std::mem::take(&mut self.scratch);
        let read = positions_in_order(
            &self.config.topics.joint_states,
            &self.config.joints,
            msg,
            &mut q,
        );
        if let Err(e) = read {
            self.scratch = q;
            return Err(self.refused(e));
        }
        if let Some((_, old)) = self.state.replace((now, q)) {
            self.scratch = old;
        }
        Ok(())
    }

    /// A correction (the intended action of the last step) arrived at `now`.
    pub fn on_correction(&mut self, now: f64, msg: &Float64MultiArray) -> Result<()> {
        let a = self.config.joints.len();
        let topic = &self.config.topics.correction;
        let problem = if msg.data.len() != a {
            Some(format!(
                "{} values; the controller has {a} joints",
                msg.data.len()
            ))
        } else {
            msg.data
                .iter()
                .position(|v| !(v.is_finite() && v.abs() <= f64::from(f32::MAX)))
                .map(|i| format!("data[{i}] = {} is not a finite f32", msg.data[i]))
        };
        if let Some(reason) = problem {
            let e = Error::BadMessage {
                topic: topic.clone(),
                reason,
            };
            return Err(self.refused(e));
        }
        self.correction = Some((now, msg.data.clone()));
        Ok(())
    }

    /// The intended action of the last commanded step, if it is known by now.
    fn intended(&self, c: &Commanded) -> Option<Vec<f64>> {
        match self.config.feedback {
            FeedbackSource::Executed => {
                let (at, q) = self.state.as_ref()?;
                (*at > c.at).then(|| {
                    q.iter()
                        .zip(&c.q)
                        .map(|(next, now)| wrap_angle(next - now))
                        .collect()
                })
            }
            FeedbackSource::Correction => {
                let (at, y) = self.correction.as_ref()?;
                (*at > c.at).then(|| y.clone())
            }
        }
    }

    fn stop(
        &mut self,
        reason: Reason,
        decided: Option<OwnedDecision>,
        feedback: Option<Step>,
    ) -> Tick {
        match &reason {
            Reason::NoJoystick
            | Reason::StaleJoystick
            | Reason::NoJointStates
            | Reason::StaleJointStates => self.counts.stale += 1,
            Reason::Error(e) => {
                self.counts.errors += 1;
                self.last_error = Some(e.clone());
            }
            _ => {}
        }
        Tick {
            command: vec![0.0; self.config.joints.len()],
            reason,
            decided,
            feedback,
            skipped: false,
        }
    }

    /// One control step at time `now`.
    pub fn tick(&mut self, now: f64) -> Tick {
        self.counts.ticks += 1;
        let (feedback, skipped) = match self.end_commanded() {
            Ok(ended) => ended,
            Err(e) => return self.stop(Reason::Error(e.to_string()), None, None),
        };
        let mut tick = self.step(now, feedback);
        tick.skipped = skipped;
        tick
    }

    /// Ends the last commanded step: labelled with its intended action when
    /// the policy asked and the action is known, with no label when the
    /// policy did not ask; `(feedback, skipped)`.
    fn end_commanded(&mut self) -> Result<(Option<Step>, bool)> {
        let Some(c) = self.commanded.take() else {
            return Ok((None, false));
        };
        if !c.ask {
            self.live.skip()?;
            self.counts.skipped += 1;
            return Ok((None, true));
        }
        let Some(y) = self.intended(&c) else {
            return Ok((None, false));
        };
        let step = self.live.feedback(&y)?;
        self.counts.labelled += 1;
        Ok((Some(step), false))
    }

    /// The tick after the last step ended: stop, or decide and command.
    fn step(&mut self, now: f64, feedback: Option<Step>) -> Tick {
        let joy = match &self.joy {
            None => return self.stop(Reason::NoJoystick, None, feedback),
            Some(j) if now - j.at > self.config.joy_timeout.as_secs_f64() => {
                return self.stop(Reason::StaleJoystick, None, feedback);
            }
            Some(j) => j.input,
        };
        let q = match &self.state {
            None => return self.stop(Reason::NoJointStates, None, feedback),
            Some((at, _)) if now - at > self.config.state_timeout.as_secs_f64() => {
                return self.stop(Reason::StaleJointStates, None, feedback);
            }
            Some((_, q)) => q.clone(),
        };
        match self.awaiting {
            Some(false) => return self.stop(Reason::AwaitingConfirm, None, feedback),
            Some(true) => {
                self.awaiting = None;
                self.acknowledged = true;
                self.counts.confirmed += 1;
            }
            None => {}
        }
        let Some(u) = joy else {
            return self.stop(Reason::Idle, None, feedback);
        };
        let decided = match self.live.session_mut().decide(&q, &u) {
            Ok(d) => OwnedDecision::from(d),
            Err(e) => return self.stop(Reason::Error(e.to_string()), None, feedback),
        };
        if !decided.flagged {
            self.acknowledged = false;
        } else {
            self.counts.flagged += 1;
            if self.config.stop_on_flag && !self.acknowledged {
                self.counts.queries += 1;
                self.awaiting = Some(false);
                return self.stop(Reason::Flagged, Some(decided), feedback);
            }
        }
        let rate = self.config.rate_hz;
        let command = decided
            .action
            .iter()
            .zip(&self.config.velocity_limits)
            .map(|(a, limit)| (a * rate).clamp(-limit, *limit))
            .collect();
        self.commanded = Some(Commanded {
            at: now,
            q,
            ask: decided.ask,
        });
        self.counts.driven += 1;
        Tick {
            command,
            reason: Reason::Driving,
            decided: Some(decided),
            feedback,
            skipped: false,
        }
    }

    /// The zero command (at shutdown, on an error outside a tick).
    pub fn zero(&self) -> Vec<f64> {
        vec![0.0; self.config.joints.len()]
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;
    use std::time::Duration;

    use teleop_model::{AnyPredictor, ControllerConfig, QuantileController};
    use teleop_session::SessionSettings;
    use teleop_store::Session;

    use super::*;
    use crate::config::BridgeParams;

    fn session(config: ControllerConfig, settings: SessionSettings) -> LocalSession {
        let net = QuantileController::init(config, 3).unwrap_or_else(|e| panic!("{e}"));
        let settings = settings.check().unwrap_or_else(|e| panic!("{e}"));
        let net = Arc::new(AnyPredictor::from(net));
        LocalSession::Memory(Session::new(net, settings).unwrap_or_else(|e| panic!("{e}")))
    }

    fn bridge(params: BridgeParams, beta: f64) -> Bridge {
        let method = "pid".parse().unwrap_or_else(|e| panic!("{e:?}"));
        let settings = SessionSettings::new().method(method).beta(beta);
        let live = session(ControllerConfig::PAPER_7DOF, settings);
        let config = params.check(7, 2).unwrap_or_else(|e| panic!("{e}"));
        Bridge::new(config, live).unwrap_or_else(|e| panic!("{e}"))
    }

    fn joy(x: f32, button: i32) -> Joy {
        Joy {
            axes: vec![x, 0.3 * x],
            buttons: vec![button],
            ..Default::default()
        }
    }

    fn arm(b: &Bridge, q: &[f64]) -> JointState {
        JointState {
            name: b.config().joints.iter().rev().cloned().collect(),
            position: q.iter().rev().copied().collect(),
            ..Default::default()
        }
    }

    fn drive(b: &mut Bridge, now: f64, q: &[f64]) -> Tick {
        b.on_joy(now, &joy(0.9, 0))
            .unwrap_or_else(|e| panic!("{e}"));
        b.on_joint_state(now, &arm(b, q))
            .unwrap_or_else(|e| panic!("{e}"));
        b.tick(now + 0.01)
    }

    #[test]
    fn it_drives_clips_to_the_limits_and_calibrates_on_the_executed_motion() {
        let limits = vec![0.05; 7];
        let mut b = bridge(
            BridgeParams {
                velocity_limits: limits,
                ..Default::default()
            },
            1e6,
        );
        let mut q = vec![0.2; 7];
        let first = drive(&mut b, 0.0, &q);
        assert_eq!(first.reason, Reason::Driving);
        assert!(first.feedback.is_none(), "nothing executed yet");
        let d = first.decided.clone().unwrap_or_else(|| panic!("decided"));
        for (c, a) in first.command.iter().zip(&d.action) {
            assert_eq!(*c, (a * 10.0).clamp(-0.05, 0.05));
        }
        // The arm moved by exactly the command over the step.
        for (qi, c) in q.iter_mut().zip(&first.command) {
            *qi += c / 10.0;
        }
        let second = drive(&mut b, 0.1, &q);
        let step = second
            .feedback
            .unwrap_or_else(|| panic!("the first step is calibrated"));
        assert_eq!(step.t, 0);
        assert_eq!(b.live().session().steps(), 1);
        let rec = b
            .live()
            .session()
            .last_step()
            .and_then(|r| r.truth.map(<[f64]>::to_vec));
        let want: Vec<f64> = first.command.iter().map(|c| wrap_angle(c / 10.0)).collect();
        let got = rec.unwrap_or_default();
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() < 1e-12, "{got:?} vs {want:?}");
        }
    }

    #[test]
    fn stale_or_missing_inputs_stop_the_arm() {
        let mut b = bridge(BridgeParams::default(), 1e6);
        let q = vec![0.1; 7];
        assert_eq!(b.tick(0.0).reason, Reason::NoJoystick);
        b.on_joy(0.0, &joy(0.9, 0)).ok();
        assert_eq!(b.tick(0.01).reason, Reason::NoJointStates);
        assert_eq!(drive(&mut b, 1.0, &q).reason, Reason::Driving);
        let t = b.tick(1.2);
        assert_eq!(t.reason, Reason::StaleJoystick);
        assert!(t.command.iter().all(|c| *c == 0.0));
        b.on_joy(1.25, &joy(0.9, 0)).ok();
        assert_eq!(b.tick(1.26).reason, Reason::StaleJointStates);
        b.on_joy(1.3, &joy(0.01, 0)).ok();
        b.on_joint_state(1.3, &arm(&b, &q)).ok();
        assert_eq!(b.tick(1.31).reason, Reason::Idle, "in the deadzone");
        assert_eq!(b.counts().stale, 4);
        assert!(b.tick(1.31).command.iter().all(|c| *c == 0.0));
    }

    #[test]
    fn a_flag_stops_until_a_fresh_press_of_the_confirm_button() {
        // beta 0: every bounded step is flagged.
        let mut b = bridge(
            BridgeParams {
                stop_on_flag: true,
                ..Default::default()
            },
            0.0,
        );
        let q = vec![0.1; 7];
        b.on_joy(0.0, &joy(0.9, 1)).ok(); // button held before the flag
        b.on_joint_state(0.0, &arm(&b, &q)).ok();
        let t = b.tick(0.01);
        assert_eq!(t.reason, Reason::Flagged);
        assert!(t.decided.as_ref().is_some_and(|d| d.flagged));
        b.on_joy(0.05, &joy(0.9, 1)).ok(); // still held: no confirmation
        b.on_joint_state(0.05, &arm(&b, &q)).ok();
        assert_eq!(b.tick(0.06).reason, Reason::AwaitingConfirm);
        b.on_joy(0.1, &joy(0.9, 0)).ok();
        b.on_joy(0.11, &joy(0.9, 1)).ok(); // released, pressed: confirmed
        b.on_joint_state(0.11, &arm(&b, &q)).ok();
        let after = b.tick(0.12);
        assert_eq!(
            after.reason,
            Reason::Driving,
            "confirmed: drives through the flagged run"
        );
        assert!(after.decided.as_ref().is_some_and(|d| d.flagged));
        assert!(after.command.iter().any(|c| *c != 0.0));
        b.on_joy(0.15, &joy(0.9, 1)).ok();
        b.on_joint_state(0.15, &arm(&b, &q)).ok();
        assert_eq!(b.tick(0.16).reason, Reason::Driving);
        assert_eq!((b.counts().queries, b.counts().confirmed), (1, 1));
        assert_eq!(b.counts().flagged, 3);
        let mut b = bridge(BridgeParams::default(), 0.0);
        b.on_joy(0.0, &joy(0.9, 0)).ok();
        b.on_joint_state(0.0, &arm(&b, &q)).ok();
        let t = b.tick(0.01);
        assert_eq!(
            t.reason,
            Reason::Driving,
            "without stop_on_flag a flag only reports"
        );
        assert_eq!(b.counts().flagged, 1);
    }

    #[test]
    fn corrections_are_the_feedback_when_configured_and_bad_messages_change_nothing() {
        let params = BridgeParams {
            feedback: FeedbackSource::Correction,
            joy_timeout: Duration::from_secs(1),
            state_timeout: Duration::from_secs(1),
            ..Default::default()
        };
        let mut b = bridge(params, 1e6);
        let q = vec![0.1; 7];
        assert_eq!(drive(&mut b, 0.0, &q).reason, Reason::Driving);
        let t = drive(&mut b, 0.1, &q);
        assert!(
            t.feedback.is_none(),
            "no correction arrived: the step is superseded"
        );
        let bad = [
            Float64MultiArray::vector("x", vec![0.0; 6]),
            Float64MultiArray::vector("x", vec![f64::NAN; 7]),
            Float64MultiArray::vector("x", vec![1e39; 7]),
        ];
        for m in &bad {
            assert!(b.on_correction(0.15, m).is_err());
        }
        b.on_correction(0.15, &Float64MultiArray::vector("x", vec![0.001; 7]))
            .ok();
        let t = b.tick(0.2);
        assert!(t.feedback.is_some());
        let truth = b
            .live()
            .session()
            .last_step()
            .and_then(|r| r.truth.map(<[f64]>::to_vec));
        assert_eq!(truth, Some(vec![0.001; 7]));
        // A refused Joy or JointState leaves the last good one in force.
        assert!(
            b.on_joy(
                0.25,
                &Joy {
                    axes: vec![f32::NAN, 0.0],
                    ..Default::default()
                }
            )
            .is_err()
        );
        let mut wrong = arm(&b, &q);
        wrong.name[0] = "elbow".into();
        assert!(b.on_joint_state(0.25, &wrong).is_err());
        assert_eq!(b.tick(0.26).reason, Reason::Driving);
        assert_eq!(b.counts().errors, 5);
        assert!(
            b.last_error()
                .is_some_and(|e| e.contains("elbow") || e.contains("joint"))
        );
    }

    #[test]
    fn a_controller_of_another_shape_is_refused() {
        let live = session(ControllerConfig::GRIDWORLD, SessionSettings::new());
        let params = BridgeParams {
            joints: vec!["x".into(), "y".into()],
            velocity_limits: vec![1.0; 2],
            ..Default::default()
        };
        let config = params.check(2, 2).unwrap_or_else(|e| panic!("{e}"));
        assert!(Bridge::new(config, live).is_err());
    }
    fn pid_asking(query: &str, seed: u64) -> SessionSettings {
        let method = "pid".parse().unwrap_or_else(|e| panic!("{e:?}"));
        let query = query.parse().unwrap_or_else(|e| panic!("{e}"));
        SessionSettings::new()
            .method(method)
            .beta(1e6)
            .query(query)
            .label_seed(seed)
    }

    /// Ticks `b` at steps `from..from + n` (joint positions and stick set by
    /// the step index, so that a resumed bridge sees what a whole one saw);
    /// each tick's decision.
    fn ticks(b: &mut Bridge, from: u64, n: u64) -> Vec<(Tick, OwnedDecision)> {
        (from..from + n)
            .map(|k| {
                let now = (k - from) as f64 * 0.1;
                let x = 0.01 * k as f64;
                b.on_joy(now, &joy(0.5 + x as f32, 0))
                    .unwrap_or_else(|e| panic!("{e}"));
                b.on_joint_state(now, &arm(b, &[0.1 + x; 7]))
                    .unwrap_or_else(|e| panic!("{e}"));
                let tick = b.tick(now + 0.01);
                assert_eq!(tick.reason, Reason::Driving, "step {k}");
                let d = tick.decided.clone().unwrap_or_else(|| panic!("decided"));
                (tick, d)
            })
            .collect()
    }

    #[test]
    fn under_a_random_policy_the_bridge_labels_the_asked_steps_and_skips_the_rest() {
        // Issue 30: only the steps the policy asks are labelled.
        let config = BridgeParams::default()
            .check(7, 2)
            .unwrap_or_else(|e| panic!("{e}"));
        let live = session(ControllerConfig::PAPER_7DOF, pid_asking("random:0.5", 7));
        let mut b = Bridge::new(config, live).unwrap_or_else(|e| panic!("{e}"));
        let run = ticks(&mut b, 0, 60);
        let mut asked = 0;
        for (k, (tick, d)) in run.iter().enumerate() {
            assert_eq!(d.t, k as u64, "every commanded step ended");
            assert_eq!(d.label_prob, 0.5);
            assert_eq!(d.ask, teleop_session::label_draw(7, d.t) < 0.5);
            // The status carries ask and p_t last.
            let status = crate::status::status_message(&b, tick);
            assert_eq!(status.data.len(), 4 * 7 + 9);
            assert_eq!(status.data[4 * 7 + 7], f64::from(u8::from(d.ask)));
            assert_eq!(status.data[4 * 7 + 8], 0.5);
            // This tick ended the previous step: labelled if it was asked.
            let Some(prev) = k.checked_sub(1).map(|j| &run[j].1) else {
                assert!(tick.feedback.is_none() && !tick.skipped);
                continue;
            };
            asked += u64::from(prev.ask);
            assert_eq!(tick.feedback.is_some(), prev.ask, "step {}", prev.t);
            assert_eq!(tick.skipped, !prev.ask);
        }
        let (labelled, skipped) = (b.counts().labelled, b.counts().skipped);
        assert_eq!((labelled, labelled + skipped), (asked, 59));
        assert!(
            labelled > 15 && skipped > 15,
            "{labelled} labelled, {skipped} skipped"
        );
        let s = b.live().session();
        assert_eq!((s.steps(), s.asked()), (59, asked));
        let last = s.last_step().unwrap_or_else(|| panic!("a step ended"));
        assert_eq!(
            (last.asked, last.truth.is_some(), last.label_prob),
            (run[58].1.ask, run[58].1.ask, 0.5)
        );
        assert_eq!(
            crate::status::STATUS_LABEL.split(',').count(),
            4 + 9,
            "the label names every entry after the four vectors"
        );
    }

    #[test]
    fn an_adapting_bridge_learns_on_the_executed_motion_and_reports_its_version() {
        // Issue 32: the answers are the executed motion; every 5 of them a
        // fine-tuned copy takes over, and the diagnostics say which decides.
        let adapt = teleop_session::AdaptSettings {
            every: 5,
            epochs: 3,
            replay_share: 0.0,
            wait: true,
            ..Default::default()
        };
        let settings = pid_asking("always", 0).adapt(Some(adapt));
        let live = session(ControllerConfig::PAPER_7DOF, settings);
        let config = BridgeParams::default()
            .check(7, 2)
            .unwrap_or_else(|e| panic!("{e}"));
        let mut b = Bridge::new(config, live).unwrap_or_else(|e| panic!("{e}"));
        let run = ticks(&mut b, 0, 23);
        let s = b.live().session();
        let a = s.adaptation().unwrap_or_else(|| panic!("adapts"));
        // 22 steps ended with their label: rounds after answers 5, 10, 15, 20.
        assert_eq!(a.answers(), 22);
        assert_eq!(
            a.versions().len() + a.refused().len(),
            4,
            "{:?}",
            a.refused()
        );
        assert!(s.controller_version() > 0);
        let diag = crate::status::diagnostics(&b, &run[22].0, 2.3, "ana");
        let value = |k: &str| {
            diag.status[0]
                .values
                .iter()
                .find(|v| v.key == k)
                .map(|v| v.value.clone())
        };
        assert_eq!(
            value("controller version"),
            Some(s.controller_version().to_string())
        );
        assert_eq!(value("answers kept"), Some("22".into()));
    }

    #[test]
    fn a_stored_bridge_logs_its_unlabelled_steps_and_resumes_asking_the_same() {
        use teleop_store::{DbUrl, Durability, ModelHandle, Store};
        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let file = dir.path().join("net.safetensors");
        QuantileController::init(ControllerConfig::PAPER_7DOF, 3)
            .and_then(|n| n.save(&file))
            .unwrap_or_else(|e| panic!("{e}"));
        let model = ModelHandle::load(&file).unwrap_or_else(|e| panic!("{e}"));
        let settings = pid_asking("random:0.5", 11)
            .check()
            .unwrap_or_else(|e| panic!("{e}"));
        let config = || {
            BridgeParams::default()
                .check(7, 2)
                .unwrap_or_else(|e| panic!("{e}"))
        };
        let memory = LocalSession::Memory(
            Session::new(model.predictor().clone(), settings.clone())
                .unwrap_or_else(|e| panic!("{e}")),
        );
        let mut whole = Bridge::new(config(), memory).unwrap_or_else(|e| panic!("{e}"));
        let asks = |run: &[(Tick, OwnedDecision)]| -> Vec<bool> {
            run.iter().map(|(_, d)| d.ask).collect()
        };
        let all = asks(&ticks(&mut whole, 0, 30));
        assert!(all.contains(&true) && all.contains(&false));

        let db = DbUrl::Sqlite(dir.path().join("robot.db"));
        let open = || {
            let live = LocalSession::Stored(
                teleop_store::StoredSession::open(
                    &db,
                    Durability::Normal,
                    "ana",
                    model.clone(),
                    settings.clone(),
                )
                .unwrap_or_else(|e| panic!("{e}")),
            );
            Bridge::new(config(), live).unwrap_or_else(|e| panic!("{e}"))
        };
        let mut first = open();
        assert!(first.live().id().is_some());
        let head = asks(&ticks(&mut first, 0, 12));
        drop(first);
        // Step 11 was commanded but not ended: 11 steps are in the log, the
        // unlabelled ones too.
        let mut reader = Store::open_reader(dir.path().join("robot.db").as_path())
            .unwrap_or_else(|e| panic!("{e}"));
        let info = reader.sessions().unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(info.len(), 1);
        assert_eq!(info[0].steps, 11);
        drop(reader);
        let mut again = open();
        assert_eq!(again.live().session().steps(), 11);
        let tail = asks(&ticks(&mut again, 11, 19));
        assert_eq!([&head[..11], &tail[..]].concat(), all);
        let (a, b) = (again.live().session(), whole.live().session());
        assert_eq!((a.steps(), a.asked()), (b.steps(), b.asked()));
        assert_eq!(a.calibrator().state(), b.calibrator().state());
    }
}
