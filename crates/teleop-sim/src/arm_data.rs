//! Turning a rolled-out joint path into transitions rows: state, input from
//! the scheme, wrapped joint action and next state.

use crate::dataset::Trajectory;
use crate::input::Labeller;
use crate::kinematics::{Gen3, Joints, joint_action};

/// How a 7-DoF state and next state are laid out in the columns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StateLayout {
    /// Goal reaching: 7 arm joints in `s*` and `next_s*`.
    Arm,
    /// Cup grasping as in the authors' files: 13 state columns (7 arm joints,
    /// then 6 gripper joints), and 13 next-state columns holding six zeros and
    /// then the 7 next arm joints (`next_s6..next_s12`).
    ArmGripper {
        /// The six gripper joint values, constant along a demonstration.
        gripper: [f64; 6],
    },
}

/// The gripper joints of an open Robotiq 2F-85 as recorded in every cup
/// trajectory.
pub const GRIPPER_OPEN: [f64; 6] = [
    0.0069869209377008,
    0.0069869209377008,
    -0.0069869209377008,
    0.0069869209377008,
    0.0069869209377008,
    -0.0069869209377008,
];

/// Rows for consecutive pairs of `path`.
pub fn to_trajectory(
    arm: &Gen3,
    path: &[Joints],
    labeller: &mut Labeller,
    layout: StateLayout,
    group: &str,
    id: &str,
) -> Trajectory {
    let mut traj = Trajectory::new(group, id);
    labeller.start_trajectory();
    for w in path.windows(2) {
        let (q, next) = (&w[0], &w[1]);
        let d = arm.position(next) - arm.position(q);
        let input = labeller.label(&d);
        let action = joint_action(q, next).to_vec();
        let (state, next_state) = match layout {
            StateLayout::Arm => (q.to_vec(), next.to_vec()),
            StateLayout::ArmGripper { gripper } => {
                let mut s = q.to_vec();
                s.extend_from_slice(&gripper);
                let mut n = vec![0.0; 6];
                n.extend_from_slice(next);
                (s, n)
            }
        };
        traj.push(state, input, action, next_state);
    }
    traj
}
