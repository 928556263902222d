//! Which feature, topic or array is the state, the input, the intended action
//! and the episode: one mapping per format, with defaults that fit each
//! format's conventions.

/// A LeRobot dataset's features.
#[derive(Debug, Clone, PartialEq)]
pub struct LeRobotMapping {
    /// The state feature (a float vector per frame).
    pub state: String,
    /// The low-dimensional input feature (LeRobot has no convention for it).
    pub input: String,
    /// The intended action feature (with [`ActionSource::Feature`]).
    pub action: String,
    /// The episode index column.
    pub episode: String,
    /// Where the intended action comes from.
    pub action_source: ActionSource,
}

impl Default for LeRobotMapping {
    fn default() -> Self {
        Self {
            state: "observation.state".into(),
            input: "observation.input".into(),
            action: "action".into(),
            episode: "episode_index".into(),
            action_source: ActionSource::Feature,
        }
    }
}

/// Where a LeRobot dataset's intended action comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ActionSource {
    /// The action feature, as recorded (it must be in the controller's units:
    /// for the paper's controllers, joint displacement per step).
    #[default]
    Feature,
    /// The next frame's state minus this one's, wrapped to (-pi, pi] (for
    /// datasets whose action is an absolute position target); the last frame of
    /// each episode, which has no next, is dropped.
    NextState,
}

impl ActionSource {
    /// The name `--action-from` takes.
    pub fn name(self) -> &'static str {
        match self {
            Self::Feature => "feature",
            Self::NextState => "next-state",
        }
    }
}

impl std::str::FromStr for ActionSource {
    type Err = crate::Error;
    fn from_str(s: &str) -> crate::Result<Self> {
        match s {
            "feature" => Ok(Self::Feature),
            "next-state" => Ok(Self::NextState),
            _ => Err(crate::Error::InvalidOption {
                name: "--action-from",
                value: s.to_owned(),
                reason: "feature or next-state".into(),
            }),
        }
    }
}

/// A ROS 2 bag's topics and how they become control steps.
#[derive(Debug, Clone, PartialEq)]
pub struct BagMapping {
    /// `sensor_msgs/msg/Joy` topic: the input is the axes below.
    pub joy_topic: String,
    /// `sensor_msgs/msg/JointState` topic: the state is the positions.
    pub joint_states_topic: String,
    /// The Joy axes that make the input, in order.
    pub axes: Vec<usize>,
    /// The joints of the state, in order (default: the first JointState's names).
    pub joints: Option<Vec<String>>,
    /// Control ticks per second.
    pub rate_hz: f64,
    /// A silence longer than this (seconds) between joint states ends an episode.
    pub gap_s: f64,
}

impl Default for BagMapping {
    fn default() -> Self {
        Self {
            joy_topic: "/joy".into(),
            joint_states_topic: "/joint_states".into(),
            axes: vec![0, 1],
            joints: None,
            rate_hz: 10.0,
            gap_s: 1.0,
        }
    }
}

/// A NumPy archive's array names.
#[derive(Debug, Clone, PartialEq)]
pub struct NpzMapping {
    /// `(T, S)` states.
    pub state: String,
    /// `(T, L)` inputs.
    pub input: String,
    /// `(T, A)` intended actions.
    pub action: String,
    /// `(T,)` integer episode ids; `None`: one episode.
    pub episode: Option<String>,
}

impl Default for NpzMapping {
    fn default() -> Self {
        Self {
            state: "state".into(),
            input: "input".into(),
            action: "action".into(),
            episode: Some("episode".into()),
        }
    }
}
