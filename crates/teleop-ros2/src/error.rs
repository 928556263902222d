//! The bridge's errors.

use std::path::PathBuf;

/// What can go wrong in the bridge.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A parameter out of its range.
    #[error("{name} = {value}: {reason}")]
    InvalidParameter {
        /// The parameter (as the command line names it).
        name: &'static str,
        /// Its value.
        value: String,
        /// What it must be.
        reason: String,
    },
    /// A joint the controller needs is not in a `JointState` message.
    #[error("{topic}: joint {joint:?} is not in the message (it names {names:?})")]
    MissingJoint {
        /// The topic.
        topic: String,
        /// The joint.
        joint: String,
        /// What the message named.
        names: Vec<String>,
    },
    /// A message whose arrays do not fit together or hold bad values.
    #[error("{topic}: {reason}")]
    BadMessage {
        /// The topic.
        topic: String,
        /// What is wrong.
        reason: String,
    },
    /// A robot description that cannot be read or lacks what is needed.
    #[error("{}: {reason}", path.display())]
    Urdf {
        /// The URDF file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The session refused a step.
    #[error(transparent)]
    Session(#[from] teleop_session::Error),
    /// The session's store failed.
    #[error(transparent)]
    Store(#[from] teleop_store::Error),
    /// The DDS layer failed.
    #[error("ROS 2: {source}")]
    Dds {
        /// The ROS 2 client's error, kept whole.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync + 'static>,
    },
}

/// Result with [`Error`].
pub type Result<T> = std::result::Result<T, Error>;
