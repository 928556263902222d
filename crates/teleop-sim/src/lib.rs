//! Seeded simulators of the paper's environments, demonstrators, target users
//! and input schemes (issue 4), checked against the authors' recordings.
//!
//! - [`gridworld`]: the 25 x 25 GridWorld maps ([`gridworld::GridMap`]) and
//!   their demonstrators ([`gridworld::latent_demo`],
//!   [`gridworld::precision_demo`]).
//! - [`Gen3`]: Kinova Gen3 7-DoF kinematics (chain constants of
//!   `gen3_2f85.urdf` to `gen3_end_effector_link`, in [`GEN3_JOINTS`]):
//!   [`Gen3::forward`], the 6 x 7 geometric [`Gen3::jacobian`], joint limits
//!   ([`JointLimit`]) and a damped-least-squares step.
//! - [`rollout`]: resolved-rate demonstrations of a [`Motion`] under a
//!   [`Controller`] (joint steps <= 0.01 rad, limits kept); [`goal`] and
//!   [`cup`] shape the motions of each task, preference and user.
//! - [`Scheme`]: low-dimensional input schemes H*, H1 and simulated people
//!   ([`Person`], or [`annotator::FittedPerson`]s fitted to the authors'
//!   annotators by [`annotator`]), applied by a [`Labeller`].
//! - [`generate`]: a [`GenerateSpec`] ([`Env`], [`Context`], [`Who`],
//!   [`Scheme`], seed, [`Counts`]) to a [`Dataset`] of [`Trajectory`]s, which
//!   converts to a `teleop_data::Transitions` table and writes the
//!   project's CSV schema (`group,traj,t,s*,u*,a*,next_s*`).
//! - [`render_svg`] / [`plot_svg`]: a picture of a handful of demos per
//!   preference with the obstacle, tunnel, goals or mug.
//!
//! Same spec, same seed: same bytes.
//!
//! ```
//! use teleop_sim::{Context, Counts, Env, GenerateSpec, Gen3, Who, generate, joints_from_slice};
//!
//! let mut spec = GenerateSpec::new(Env::Goal, Context::LatentPreferences, Who::Alice, 42);
//! spec.counts = Some(Counts { first: 1, second: 1 }); // one blue, one red
//! let data = generate(&spec)?;
//! assert_eq!(data.trajectories.len(), 2);
//!
//! // Every row: u = 10 x (FK(next) - FK(current)), joint steps of at most 0.01 rad.
//! let arm = Gen3::new();
//! let step = &data.trajectories[0].steps()[100];
//! let (q, next) = (joints_from_slice(&step.state)?, joints_from_slice(&step.next_state)?);
//! let dx = arm.position(&next) - arm.position(&q);
//! assert!((10.0 * dx.x - step.input[0]).abs() < 1e-12);
//! assert!(step.action.iter().all(|a| a.abs() <= 0.01 + 1e-12));
//!
//! let csv = data.to_csv_bytes()?;
//! assert!(csv.starts_with(b"group,traj,t,s0,"));
//! assert_eq!(csv, generate(&spec)?.to_csv_bytes()?);
//! # Ok::<(), teleop_sim::Error>(())
//! ```
#![deny(missing_docs)]

pub mod annotator;
mod arm_data;
pub mod cup;
mod dataset;
mod error;
pub mod goal;
pub mod gridworld;
mod input;
mod kinematics;
mod plot;
mod reaching;
mod spec;

pub use arm_data::{GRIPPER_OPEN, StateLayout, to_trajectory};
pub use dataset::{Dataset, ID_COLUMNS, Step, Trajectory};
pub use error::{Error, Result};
pub use input::{Labeller, Person, Scheme};
pub use kinematics::{
    DOF, GEN3_END_EFFECTOR, GEN3_JOINTS, Gen3, HOME, Jacobian, JointLimit, JointSpec, Joints,
    joint_action, joints_from_slice, wrap_angle,
};
pub use plot::{plot_svg, render_svg};
pub use reaching::{Controller, Motion, rollout};
pub use spec::{Context, Counts, Env, GenerateSpec, Who, generate};
