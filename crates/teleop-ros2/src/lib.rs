//! # teleop-ros2
//!
//! Puts a calibrated controller in a ROS 2 robot's loop. The bridge reads
//! the person's joystick (`sensor_msgs/msg/Joy`) and the arm's joint states
//! (`sensor_msgs/msg/JointState`), runs the session (any controller, any
//! method) at a fixed control rate, and publishes joint velocities for
//! ros2_control's forward velocity controller (`std_msgs/msg/Float64MultiArray`
//! on `/velocity_controller/commands`), the calibrated interval and U_t on a
//! status topic ([`status`]) and the session's health on `/diagnostics`.
//!
//! The arm stops (a zero command) when the joystick or the joint states go
//! stale, on any error and at shutdown; with `stop_on_flag` a flagged step
//! (U_t > beta, the paper's "stop or ask for help") stops it until the
//! person presses the confirm button. Commands are clipped to per-joint
//! velocity limits (from the URDF or the configuration).
//!
//! The session's query policy (`teleop_session::QueryPolicy`, `cteleop ros2
//! --query`) says which steps are labelled: an asked step is calibrated on
//! its intended action, any other ends with no label (`teleop_store::LocalSession::skip`); the
//! status carries each decision's `ask` and `p_t`. The session lives in
//! memory or in the store `cteleop serve` uses (`teleop_store::LocalSession`).
//!
//! Everything but the DDS transport is here and runs without ROS:
//! [`Bridge`] takes messages and produces each tick's command, so every
//! safety rule is tested without a network. The node itself (`node`, on
//! `ros2-client` over RustDDS; no ROS installation needed) is behind the
//! feature `ros2`, as is `cteleop ros2`.
//!
//! ```
//! use std::sync::Arc;
//! use teleop_model::{AnyPredictor, ControllerConfig, QuantileController};
//! use teleop_ros2::{Bridge, BridgeParams, Reason, messages::{JointState, Joy}};
//! use teleop_store::LocalSession;
//! use teleop_store::Session;
//! use teleop_session::SessionSettings;
//!
//! let net = QuantileController::init(ControllerConfig::PAPER_7DOF, 1)?;
//! let settings = SessionSettings::new().method("pid".parse()?).beta(10.0).check()?;
//! let net = Arc::new(AnyPredictor::from(net));
//! let session = Session::new(net, settings)?;
//! let params = BridgeParams::default();
//! let joints = params.joints.clone();
//! let mut bridge = Bridge::new(params.check(7, 2)?, LocalSession::Memory(session))?;
//!
//! assert_eq!(bridge.tick(0.0).reason, Reason::NoJoystick); // nothing heard yet: zero
//! let stick = Joy { axes: vec![0.8, 0.0], buttons: vec![0], ..Default::default() };
//! let arm = JointState { name: joints, position: vec![0.1; 7], ..Default::default() };
//! bridge.on_joy(0.05, &stick)?;
//! bridge.on_joint_state(0.05, &arm)?;
//! let tick = bridge.tick(0.1);
//! assert_eq!(tick.reason, Reason::Driving);
//! assert_eq!(tick.command.len(), 7);                    // rad/s, clipped per joint
//! assert_eq!(bridge.tick(0.3).reason, Reason::StaleJoystick); // 250 ms without Joy
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod bridge;
mod config;
mod error;
mod joints;
mod joystick;
/// The ROS 2 messages, as serde structs (the crate `teleop-rosmsg`).
pub use teleop_rosmsg as messages;
#[cfg(feature = "ros2")]
pub mod node;
pub mod status;

pub use bridge::{Bridge, Counts, Reason, Tick};
pub use config::{BridgeConfig, BridgeParams, FeedbackSource, Topics};
pub use error::{Error, Result};
pub use joints::{positions_in_order, urdf_joints, urdf_limits};
pub use joystick::{confirm_pressed, joystick_input};
