//! The bridge's parameters, checked once into a [`BridgeConfig`].

use std::time::Duration;

use teleop_sim::GEN3_JOINTS;

use crate::error::{Error, Result};

/// Where the intended action of each step (the calibration's feedback) comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FeedbackSource {
    /// The motion the arm made over the step, measured from `JointState`
    /// (`next position - this position`, wrapped to (-pi, pi]): right when
    /// something other than the controller can move the arm (the person's
    /// corrections through another device, a shared-autonomy layer, a
    /// person pushing a compliant arm). Where nothing can, the measured
    /// motion is the command itself up to tracking error, and the intervals
    /// shrink towards that error.
    #[default]
    Executed,
    /// A correction topic (`Float64MultiArray` of A values, the intended
    /// action of the last step, in the controller's units): what the person
    /// meant, as a labelling interface or a second input device reports it.
    Correction,
}

impl std::str::FromStr for FeedbackSource {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "executed" => Ok(Self::Executed),
            "correction" => Ok(Self::Correction),
            _ => Err(Error::InvalidParameter {
                name: "--feedback",
                value: s.to_owned(),
                reason: "executed or correction".into(),
            }),
        }
    }
}

/// ROS names of the bridge's topics.
#[derive(Debug, Clone, PartialEq)]
pub struct Topics {
    /// `sensor_msgs/msg/Joy` in.
    pub joy: String,
    /// `sensor_msgs/msg/JointState` in.
    pub joint_states: String,
    /// `Float64MultiArray` of joint velocities out (ros2_control's forward
    /// velocity controller).
    pub command: String,
    /// `Float64MultiArray` status out (layout in [`crate::status`]).
    pub status: String,
    /// `diagnostic_msgs/msg/DiagnosticArray` out.
    pub diagnostics: String,
    /// `Float64MultiArray` corrections in ([`FeedbackSource::Correction`]).
    pub correction: String,
}

impl Default for Topics {
    fn default() -> Self {
        Self {
            joy: "/joy".into(),
            joint_states: "/joint_states".into(),
            command: "/velocity_controller/commands".into(),
            status: "/cteleop/status".into(),
            diagnostics: "/diagnostics".into(),
            correction: "/cteleop/correction".into(),
        }
    }
}

/// Everything the bridge is told, unchecked; [`BridgeParams::check`] makes a
/// [`BridgeConfig`]. The defaults fit the authors' Kinova Gen3 controllers.
#[derive(Debug, Clone, PartialEq)]
pub struct BridgeParams {
    /// Control steps per second: one decision, one command, one feedback
    /// per step. A command is the action (joint displacement per step) times
    /// this rate.
    pub rate_hz: f64,
    /// Joint names in the controller's action order (looked up by name in
    /// every `JointState`).
    pub joints: Vec<String>,
    /// Velocity limit per joint, rad/s: every command is clipped to it.
    pub velocity_limits: Vec<f64>,
    /// Which Joy axes make the input's two components.
    pub axes: [usize; 2],
    /// Each component is its axis times this (a negative value flips the sign).
    pub axis_scale: [f64; 2],
    /// Radial deadzone on the stick (its length, 0 to 1): inside it the input
    /// is zero and the arm holds still; outside, the length is rescaled so the
    /// input grows from zero at the edge.
    pub deadzone: f64,
    /// The Joy button that confirms a stop on a flag.
    pub confirm_button: usize,
    /// A joystick older than this stops the arm.
    pub joy_timeout: Duration,
    /// Joint states older than this stop the arm.
    pub state_timeout: Duration,
    /// Stop on a flagged step (U_t > beta) until the person confirms.
    pub stop_on_flag: bool,
    /// Where the intended action comes from.
    pub feedback: FeedbackSource,
    /// Topic names.
    pub topics: Topics,
}

impl Default for BridgeParams {
    fn default() -> Self {
        Self {
            rate_hz: 10.0,
            joints: GEN3_JOINTS.iter().map(|j| j.name.to_owned()).collect(),
            velocity_limits: GEN3_JOINTS.iter().map(|j| j.max_velocity).collect(),
            axes: [0, 1],
            // The fastest input in the authors' goal-reaching recordings is
            // about 0.038 (u = 10 x end-effector displacement per step, m).
            axis_scale: [0.03, 0.03],
            deadzone: 0.1,
            confirm_button: 0,
            joy_timeout: Duration::from_millis(100),
            state_timeout: Duration::from_millis(100),
            stop_on_flag: false,
            feedback: FeedbackSource::Executed,
            topics: Topics::default(),
        }
    }
}

/// Checked [`BridgeParams`].
#[derive(Debug, Clone, PartialEq)]
pub struct BridgeConfig(BridgeParams);

impl std::ops::Deref for BridgeConfig {
    type Target = BridgeParams;
    fn deref(&self) -> &BridgeParams {
        &self.0
    }
}

fn invalid(name: &'static str, value: impl std::fmt::Debug, reason: &str) -> Error {
    Error::InvalidParameter {
        name,
        value: format!("{value:?}"),
        reason: reason.into(),
    }
}

impl BridgeParams {
    /// Checks every parameter against a controller with `action_dim` outputs
    /// and `input_dim` inputs.
    pub fn check(self, action_dim: usize, input_dim: usize) -> Result<BridgeConfig> {
        if !(self.rate_hz.is_finite() && (0.1..=1000.0).contains(&self.rate_hz)) {
            return Err(invalid("--rate", self.rate_hz, "between 0.1 and 1000 Hz"));
        }
        if self.joints.len() != action_dim {
            return Err(invalid(
                "--joints",
                &self.joints,
                &format!("one name per action dimension: the controller has {action_dim}"),
            ));
        }
        if let Some(j) = self.joints.iter().find(|j| j.is_empty()) {
            return Err(invalid("--joints", j, "names must not be empty"));
        }
        for (i, a) in self.joints.iter().enumerate() {
            if self.joints[..i].contains(a) {
                return Err(invalid("--joints", a, "named twice"));
            }
        }
        if self.velocity_limits.len() != action_dim {
            return Err(invalid(
                "--velocity-limit",
                &self.velocity_limits,
                &format!("one limit per joint ({action_dim}), or one for all"),
            ));
        }
        if let Some(v) = self
            .velocity_limits
            .iter()
            .find(|v| !(v.is_finite() && **v > 0.0))
        {
            return Err(invalid("--velocity-limit", v, "positive and finite, rad/s"));
        }
        if input_dim != 2 {
            return Err(invalid(
                "--model",
                input_dim,
                "the bridge drives a controller with a 2-D input (a joystick's two axes)",
            ));
        }
        if self.axes[0] == self.axes[1] {
            return Err(invalid("--axes", self.axes, "two different axes"));
        }
        if let Some(s) = self
            .axis_scale
            .iter()
            .find(|s| !(s.is_finite() && **s != 0.0))
        {
            return Err(invalid("--axis-scale", s, "finite and not zero"));
        }
        if !(self.deadzone.is_finite() && (0.0..1.0).contains(&self.deadzone)) {
            return Err(invalid(
                "--deadzone",
                self.deadzone,
                "at least 0 and below 1",
            ));
        }
        for (name, t) in [
            ("--joy-timeout-ms", self.joy_timeout),
            ("--state-timeout-ms", self.state_timeout),
        ] {
            if t.is_zero() || t > Duration::from_secs(10) {
                return Err(invalid(name, t, "above 0 and at most 10 s"));
            }
        }
        let topics = [
            ("--joy-topic", &self.topics.joy),
            ("--joint-states-topic", &self.topics.joint_states),
            ("--command-topic", &self.topics.command),
            ("--status-topic", &self.topics.status),
            ("--diagnostics-topic", &self.topics.diagnostics),
            ("--correction-topic", &self.topics.correction),
        ];
        for (name, t) in topics {
            check_topic(name, t)?;
        }
        Ok(BridgeConfig(self))
    }
}

/// A ROS topic name: `/`-separated tokens of letters, digits and `_`, not
/// starting with a digit (ROS 2's rules for absolute names).
fn check_topic(name: &'static str, topic: &str) -> Result<()> {
    let ok = topic.starts_with('/')
        && topic.len() > 1
        && topic.len() <= 256
        && topic[1..].split('/').all(|tok| {
            !tok.is_empty()
                && !tok.starts_with(|c: char| c.is_ascii_digit())
                && tok.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
        });
    if ok {
        Ok(())
    } else {
        Err(invalid(
            name,
            topic,
            "an absolute ROS name: /tokens of letters, digits and _, none starting with a digit",
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_fit_the_authors_gen3_controllers() {
        let c = BridgeParams::default().check(7, 2);
        assert!(c.is_ok(), "{c:?}");
    }

    #[test]
    fn each_bad_parameter_is_named() {
        let bad: Vec<(&str, BridgeParams)> = vec![
            (
                "--rate",
                BridgeParams {
                    rate_hz: f64::NAN,
                    ..Default::default()
                },
            ),
            (
                "--rate",
                BridgeParams {
                    rate_hz: 0.0,
                    ..Default::default()
                },
            ),
            (
                "--joints",
                BridgeParams {
                    joints: vec!["a".into(); 7],
                    ..Default::default()
                },
            ),
            (
                "--joints",
                BridgeParams {
                    joints: vec!["a".into()],
                    ..Default::default()
                },
            ),
            (
                "--velocity-limit",
                BridgeParams {
                    velocity_limits: vec![-1.0; 7],
                    ..Default::default()
                },
            ),
            (
                "--axes",
                BridgeParams {
                    axes: [1, 1],
                    ..Default::default()
                },
            ),
            (
                "--axis-scale",
                BridgeParams {
                    axis_scale: [0.0, 1.0],
                    ..Default::default()
                },
            ),
            (
                "--deadzone",
                BridgeParams {
                    deadzone: 1.0,
                    ..Default::default()
                },
            ),
            (
                "--joy-timeout-ms",
                BridgeParams {
                    joy_timeout: Duration::ZERO,
                    ..Default::default()
                },
            ),
            (
                "--command-topic",
                BridgeParams {
                    topics: Topics {
                        command: "velocity commands".into(),
                        ..Default::default()
                    },
                    ..Default::default()
                },
            ),
            (
                "--joy-topic",
                BridgeParams {
                    topics: Topics {
                        joy: "/9joy".into(),
                        ..Default::default()
                    },
                    ..Default::default()
                },
            ),
        ];
        for (name, p) in bad {
            match p.check(7, 2) {
                Err(Error::InvalidParameter { name: n, .. }) => assert_eq!(n, name),
                other => panic!("{name}: {other:?}"),
            }
        }
        assert!(matches!(
            BridgeParams::default().check(7, 3),
            Err(Error::InvalidParameter {
                name: "--model",
                ..
            })
        ));
    }
}
