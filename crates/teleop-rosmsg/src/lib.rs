//! # teleop-rosmsg
//!
//! The ROS 2 messages conformal-teleop reads and writes (the ROS 2 bridge on
//! DDS, the importer from bags), as plain serde structs.
//!
//! ROS 2 sends a message as CDR (XCDR1) of its fields in the order of the
//! `.msg` file, so each struct here lists the fields of its `.msg` in that
//! order with the same widths (`float32[]` is `Vec<f32>`, `byte` is `u8`).
//! The DDS type names are `<package>::msg::dds_::<Name>_` (for example
//! `sensor_msgs::msg::dds_::Joy_`); see [`RosType`].

use serde::{Deserialize, Serialize};

/// A ROS 2 message type's package and name (`sensor_msgs`, `Joy`).
pub trait RosType {
    /// The interface package.
    const PACKAGE: &'static str;
    /// The message name.
    const NAME: &'static str;
}

/// `builtin_interfaces/msg/Time`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds within the second.
    pub nanosec: u32,
}

impl Time {
    /// The wall-clock time now (ROS stamps are wall-clock unless a
    /// simulation clock is in use).
    pub fn now() -> Self {
        let d = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default();
        Self {
            sec: i32::try_from(d.as_secs()).unwrap_or(i32::MAX),
            nanosec: d.subsec_nanos(),
        }
    }
}

/// `std_msgs/msg/Header`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// When the data was taken.
    pub stamp: Time,
    /// The frame the data is in.
    pub frame_id: String,
}

/// `sensor_msgs/msg/Joy`: a joystick's axes (-1 to 1) and buttons (0 or 1).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Joy {
    /// Header.
    pub header: Header,
    /// Axis positions.
    pub axes: Vec<f32>,
    /// Button states.
    pub buttons: Vec<i32>,
}

impl RosType for Joy {
    const PACKAGE: &'static str = "sensor_msgs";
    const NAME: &'static str = "Joy";
}

/// `sensor_msgs/msg/JointState`: named joints' positions (rad), velocities and
/// efforts; any of the three may be empty.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct JointState {
    /// Header.
    pub header: Header,
    /// Joint names.
    pub name: Vec<String>,
    /// Positions, in the order of `name`.
    pub position: Vec<f64>,
    /// Velocities.
    pub velocity: Vec<f64>,
    /// Efforts.
    pub effort: Vec<f64>,
}

impl RosType for JointState {
    const PACKAGE: &'static str = "sensor_msgs";
    const NAME: &'static str = "JointState";
}

/// `std_msgs/msg/MultiArrayDimension`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MultiArrayDimension {
    /// What the dimension is.
    pub label: String,
    /// Its length.
    pub size: u32,
    /// Its stride.
    pub stride: u32,
}

/// `std_msgs/msg/MultiArrayLayout`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MultiArrayLayout {
    /// The dimensions, outermost first.
    pub dim: Vec<MultiArrayDimension>,
    /// Padding before the data.
    pub data_offset: u32,
}

/// `std_msgs/msg/Float64MultiArray`: what ros2_control's forward command
/// controllers take (one value per joint, in the controller's joint order).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Float64MultiArray {
    /// Layout.
    pub layout: MultiArrayLayout,
    /// The values.
    pub data: Vec<f64>,
}

impl Float64MultiArray {
    /// `data` as one dimension labelled `label` (a forward command
    /// controller ignores the layout; a reader of the status uses it).
    pub fn vector(label: &str, data: Vec<f64>) -> Self {
        let n = u32::try_from(data.len()).unwrap_or(u32::MAX);
        Self {
            layout: MultiArrayLayout {
                dim: vec![MultiArrayDimension {
                    label: label.to_owned(),
                    size: n,
                    stride: n,
                }],
                data_offset: 0,
            },
            data,
        }
    }
}

impl RosType for Float64MultiArray {
    const PACKAGE: &'static str = "std_msgs";
    const NAME: &'static str = "Float64MultiArray";
}

/// `diagnostic_msgs/msg/KeyValue`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct KeyValue {
    /// Key.
    pub key: String,
    /// Value.
    pub value: String,
}

/// `diagnostic_msgs/msg/DiagnosticStatus`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticStatus {
    /// [`DiagnosticStatus::OK`], `WARN`, `ERROR` or `STALE` (ROS `byte`).
    pub level: u8,
    /// What is reported on.
    pub name: String,
    /// A human-readable summary.
    pub message: String,
    /// Which device.
    pub hardware_id: String,
    /// Details.
    pub values: Vec<KeyValue>,
}

impl DiagnosticStatus {
    /// Working.
    pub const OK: u8 = 0;
    /// Working, but something needs attention (stopped on a flag, stale input).
    pub const WARN: u8 = 1;
    /// Not working.
    pub const ERROR: u8 = 2;
    /// No recent data.
    pub const STALE: u8 = 3;
}

/// `diagnostic_msgs/msg/DiagnosticArray` (the `/diagnostics` topic).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticArray {
    /// Header.
    pub header: Header,
    /// One status per component.
    pub status: Vec<DiagnosticStatus>,
}

impl RosType for DiagnosticArray {
    const PACKAGE: &'static str = "diagnostic_msgs";
    const NAME: &'static str = "DiagnosticArray";
}
