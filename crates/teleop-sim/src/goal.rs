//! 7-DoF goal reaching: two goals on the table, blue (y > 0) and red
//! (y < 0), reached from the Gen3 home pose.
//!
//! Object positions are those of the authors' plotting code. The end-effector
//! targets are where the authors' recorded demonstrations end (about 5 cm
//! short of the objects and 15 cm above the base, gripper pointing forward as
//! at home); group `006` of their files ends at the blue goal, `007` at the red.

use nalgebra::Vector3;
use rand_chacha::ChaCha8Rng;

use crate::reaching::{Motion, uniform, via_between};

/// Which goal.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Goal {
    /// The goal at y = +0.2523 m.
    Blue,
    /// The goal at y = -0.2429 m.
    Red,
}

impl Goal {
    /// Both goals, blue first (the order of the files).
    pub const ALL: [Goal; 2] = [Goal::Blue, Goal::Red];

    /// Object position on the table (x, y), metres, base frame.
    pub fn object(&self) -> [f64; 2] {
        match self {
            Goal::Blue => [0.8098, 0.2523],
            Goal::Red => [0.8098, -0.2429],
        }
    }

    /// Nominal end-effector target, metres.
    pub fn target(&self) -> Vector3<f64> {
        match self {
            Goal::Blue => Vector3::new(0.76, 0.235, 0.15),
            Goal::Red => Vector3::new(0.755, -0.23, 0.15),
        }
    }

    /// The group label written to files.
    pub fn label(&self) -> &'static str {
        match self {
            Goal::Blue => "blue",
            Goal::Red => "red",
        }
    }
}

/// Who is moving the arm, which sets how the path is shaped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Style {
    /// Expert training demonstrator: one mild detour, little noise.
    Expert,
    /// Low control precision: large detours and noise in free space, precise
    /// within 8 cm of the goal.
    Imprecise,
    /// Near-expert direct path (Alice in latent preferences): drawn like an
    /// [`Style::Expert`] path, by a person outside the training population.
    Direct,
    /// Extremely indirect, wandering path (Bob) at the usual speed.
    Wandering,
    /// Wandering with large, fast steps (Bob in low control precision).
    WanderingFast,
}

/// Random idle steps before and after moving, as in the goal-reaching
/// recordings: their trajectories stand still (|a| <= 1e-4 rad) for 97-607
/// steps before moving (median about 130) and 38-271 after arriving (median
/// about 60), so a third of their rows are still.
pub(crate) fn idle(rng: &mut ChaCha8Rng) -> (usize, usize) {
    (
        uniform(rng, 95.0, 260.0) as usize,
        uniform(rng, 35.0, 140.0) as usize,
    )
}

/// A wandering route: 2-3 random via points in the workspace in front of
/// the robot.
pub(crate) fn wander(rng: &mut ChaCha8Rng) -> Vec<Vector3<f64>> {
    let n = if uniform(rng, 0.0, 1.0) < 0.5 { 2 } else { 3 };
    (0..n)
        .map(|_| {
            Vector3::new(
                uniform(rng, 0.35, 0.75),
                uniform(rng, -0.3, 0.3),
                uniform(rng, 0.12, 0.45),
            )
        })
        .collect()
}

/// The motion of one goal-reaching demonstration from `start` (the home
/// end-effector pose).
pub fn motion(
    goal: Goal,
    style: Style,
    start: &nalgebra::Isometry3<f64>,
    rng: &mut ChaCha8Rng,
) -> Motion {
    let p0 = start.translation.vector;
    let jitter_target = |rng: &mut ChaCha8Rng, s: f64| {
        goal.target()
            + Vector3::new(
                uniform(rng, -s, s),
                uniform(rng, -s, s),
                uniform(rng, -s, s) * 0.7,
            )
    };
    let (idle_start, idle_end) = idle(rng);
    let speed = uniform(rng, 0.0012, 0.002);
    let base = |target, via, speed, jitter, precise_radius| Motion {
        via,
        target,
        target_rotation: start.rotation,
        speed,
        jitter,
        precise_radius,
        idle_start,
        idle_end,
        posture_offset: [0.0; crate::kinematics::DOF],
    };
    match style {
        // Alice is in-distribution: her direct paths come from the experts' own
        // distribution (the mild bow of a via point within 4 cm of the straight line,
        // the same noise), so the controller has seen paths like hers but never hers.
        // A bow-free path at half the noise (an earlier version) made her the training
        // population's centre, which the network's quantiles over-cover (QR above ACQR at 2
        // of 8 quick seeds, up to 0.961; the paper's QR: 0.821), unlike a real new user.
        Style::Expert | Style::Direct => {
            let target = jitter_target(rng, 0.015);
            let f = uniform(rng, 0.3, 0.7);
            let via = via_between(rng, &p0, &target, f, Vector3::new(0.04, 0.04, 0.04));
            base(target, vec![via], speed, 0.0001, 0.05)
        }
        Style::Imprecise => {
            let target = jitter_target(rng, 0.01);
            let f = uniform(rng, 0.3, 0.6);
            let via = via_between(rng, &p0, &target, f, Vector3::new(0.1, 0.1, 0.08));
            base(target, vec![via], speed, 0.0006, 0.08)
        }
        Style::Wandering => {
            let target = jitter_target(rng, 0.02);
            base(target, wander(rng), speed, 0.0004, 0.05)
        }
        Style::WanderingFast => {
            let target = jitter_target(rng, 0.02);
            let fast = uniform(rng, 0.003, 0.0045);
            base(target, wander(rng), fast, 0.0008, 0.05)
        }
    }
}
