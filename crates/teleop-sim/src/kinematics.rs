//! Kinova Gen3 7-DoF kinematics: the arm chain to `gen3_end_effector_link`,
//! forward kinematics, the geometric Jacobian and joint limits.
//!
//! The chain constants are copied value for value from the robot description
//! the authors used, `shared/paper-data/robot/gen3_2f85.urdf` (joints
//! `gen3_joint_1` .. `gen3_joint_7` and the fixed joint `gen3_end_effector`),
//! including the URDF's rounded angles (`3.1416`, `1.5708`) and its tiny
//! residual terms, so that our forward kinematics reproduces the recorded
//! inputs `u0..u2` to round-off. Embedding them avoids the URDF/XML parsing
//! stack (the `k` crate pulls 67 crates, about 45 s of build on 2 cores).

use nalgebra::{Isometry3, Matrix6, Matrix6x1, SMatrix, Translation3, UnitQuaternion, Vector3};

use crate::error::{Error, Result};

/// Number of arm joints.
pub const DOF: usize = 7;

/// Arm joint angles in radians, `gen3_joint_1` first.
pub type Joints = [f64; DOF];

/// The geometric Jacobian: rows 0-2 linear velocity of the end-effector
/// origin, rows 3-5 angular velocity, both in the base frame; one column per
/// joint.
pub type Jacobian = SMatrix<f64, 6, DOF>;

/// Kinova's home pose (0, 15, 180, -130, 0, 55, 90 degrees), the start of every
/// recorded 7-DoF trajectory (the recordings start within 1e-4 rad of it).
pub const HOME: Joints = [
    0.0,
    15.0 * std::f64::consts::PI / 180.0,
    std::f64::consts::PI,
    -130.0 * std::f64::consts::PI / 180.0,
    0.0,
    55.0 * std::f64::consts::PI / 180.0,
    std::f64::consts::PI / 2.0,
];

/// Position limits of one joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum JointLimit {
    /// A `continuous` joint: any angle, reported wrapped to (-pi, pi].
    Continuous,
    /// A `revolute` joint with inclusive bounds in radians.
    Revolute {
        /// Lower bound.
        lower: f64,
        /// Upper bound.
        upper: f64,
    },
}

impl JointLimit {
    /// Whether `q` is allowed.
    pub fn contains(&self, q: f64) -> bool {
        match *self {
            JointLimit::Continuous => q.is_finite(),
            JointLimit::Revolute { lower, upper } => (lower..=upper).contains(&q),
        }
    }

    /// `q` brought inside the limits with a safety `margin` (radians) for
    /// revolute joints, or wrapped to (-pi, pi] for continuous joints.
    pub fn clamped(&self, q: f64, margin: f64) -> f64 {
        match *self {
            JointLimit::Continuous => wrap_angle(q),
            JointLimit::Revolute { lower, upper } => q.clamp(lower + margin, upper - margin),
        }
    }
}

/// One joint of the chain, as in the URDF.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointSpec {
    /// URDF joint name.
    pub name: &'static str,
    /// `<origin xyz>`: translation from the parent link frame, metres.
    pub xyz: [f64; 3],
    /// `<origin rpy>`: fixed-axis roll, pitch, yaw of the joint frame, radians.
    pub rpy: [f64; 3],
    /// `<axis xyz>` in the joint frame.
    pub axis: [f64; 3],
    /// `<limit lower upper>`, or none for continuous joints.
    pub limit: JointLimit,
    /// `<limit velocity>`, rad/s.
    pub max_velocity: f64,
}

/// The seven actuated joints of `gen3_2f85.urdf`, base to wrist.
// The URDF's rounded angles (1.5708, 3.1416) are kept on purpose: the
// recordings were computed with them.
#[allow(clippy::approx_constant)]
#[rustfmt::skip]
pub const GEN3_JOINTS: [JointSpec; DOF] = [
    z_joint("gen3_joint_1", [0.0, 0.0, 0.15643], [3.1416, 2.7629E-18, -4.9305E-36], JointLimit::Continuous, 1.3963),
    z_joint("gen3_joint_2", [0.0, 0.005375, -0.12838], [1.5708, 2.1343E-17, -1.1102E-16], JointLimit::Revolute { lower: -2.41, upper: 2.41 }, 1.3963),
    z_joint("gen3_joint_3", [0.0, -0.21038, -0.006375], [-1.5708, 1.2326E-32, -2.9122E-16], JointLimit::Continuous, 1.3963),
    z_joint("gen3_joint_4", [0.0, 0.006375, -0.21038], [1.5708, -6.6954E-17, -1.6653E-16], JointLimit::Revolute { lower: -2.66, upper: 2.66 }, 1.3963),
    z_joint("gen3_joint_5", [0.0, -0.20843, -0.006375], [-1.5708, 2.2204E-16, -6.373E-17], JointLimit::Continuous, 1.2218),
    z_joint("gen3_joint_6", [0.0, 0.00017505, -0.10593], [1.5708, 9.2076E-28, -8.2157E-15], JointLimit::Revolute { lower: -2.23, upper: 2.23 }, 1.2218),
    z_joint("gen3_joint_7", [0.0, -0.10593, -0.00017505], [-1.5708, -5.5511E-17, 9.6396E-17], JointLimit::Continuous, 1.2218),
];

/// A joint turning about its frame's z axis (every joint of the Gen3).
const fn z_joint(
    name: &'static str,
    xyz: [f64; 3],
    rpy: [f64; 3],
    limit: JointLimit,
    max_velocity: f64,
) -> JointSpec {
    JointSpec {
        name,
        xyz,
        rpy,
        axis: [0.0, 0.0, 1.0],
        limit,
        max_velocity,
    }
}

/// The fixed joint `gen3_end_effector` from `gen3_bracelet_link` to
/// `gen3_end_effector_link`: (xyz, rpy).
#[allow(clippy::approx_constant)]
pub const GEN3_END_EFFECTOR: ([f64; 3], [f64; 3]) = (
    [0.0, 0.0, -0.0615250000000001],
    [3.14159265358979, 1.09937075168372E-32, 0.0],
);

/// Wraps an angle to (-pi, pi].
pub fn wrap_angle(x: f64) -> f64 {
    use std::f64::consts::PI;
    let mut y = x % (2.0 * PI);
    if y > PI {
        y -= 2.0 * PI;
    } else if y <= -PI {
        y += 2.0 * PI;
    }
    y
}

/// Converts a slice to [`Joints`], checking its length.
pub fn joints_from_slice(q: &[f64]) -> Result<Joints> {
    q.try_into().map_err(|_| Error::DimensionMismatch {
        what: "arm joints",
        expected: DOF,
        got: q.len(),
    })
}

fn origin(xyz: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(xyz[0], xyz[1], xyz[2]),
        // URDF rpy: R = Rz(yaw) Ry(pitch) Rx(roll), which is nalgebra's convention.
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    )
}

/// The Kinova Gen3 arm of `gen3_2f85.urdf`, base link to
/// `gen3_end_effector_link`.
#[derive(Debug, Clone, PartialEq)]
pub struct Gen3 {
    origins: [Isometry3<f64>; DOF],
    axes: [nalgebra::Unit<Vector3<f64>>; DOF],
    limits: [JointLimit; DOF],
    end_effector: Isometry3<f64>,
}

impl Default for Gen3 {
    fn default() -> Self {
        Self::new()
    }
}

impl Gen3 {
    /// The chain of [`GEN3_JOINTS`] and [`GEN3_END_EFFECTOR`].
    pub fn new() -> Self {
        let origins = GEN3_JOINTS.map(|j| origin(j.xyz, j.rpy));
        let axes = GEN3_JOINTS
            .map(|j| nalgebra::Unit::new_normalize(Vector3::new(j.axis[0], j.axis[1], j.axis[2])));
        let limits = GEN3_JOINTS.map(|j| j.limit);
        let (xyz, rpy) = GEN3_END_EFFECTOR;
        Self {
            origins,
            axes,
            limits,
            end_effector: origin(xyz, rpy),
        }
    }

    /// Position limits, one per joint.
    pub fn limits(&self) -> &[JointLimit; DOF] {
        &self.limits
    }

    /// Whether every joint is within its limits.
    pub fn within_limits(&self, q: &Joints) -> bool {
        q.iter().zip(&self.limits).all(|(q, l)| l.contains(*q))
    }

    /// `q` with revolute joints clamped `margin` radians inside their limits and
    /// continuous joints wrapped to (-pi, pi].
    pub fn clamped(&self, q: &Joints, margin: f64) -> Joints {
        std::array::from_fn(|i| self.limits[i].clamped(q[i], margin))
    }

    /// Frames of the joints (after their rotation) and the end effector, in
    /// the base frame.
    fn frames(&self, q: &Joints) -> ([Isometry3<f64>; DOF], Isometry3<f64>) {
        let mut t = Isometry3::identity();
        let mut frames = [Isometry3::identity(); DOF];
        for i in 0..DOF {
            let rot = UnitQuaternion::from_axis_angle(&self.axes[i], q[i]);
            t = t * self.origins[i] * rot;
            frames[i] = t;
        }
        (frames, t * self.end_effector)
    }

    /// Pose of `gen3_end_effector_link` in the base frame.
    ///
    /// ```
    /// use teleop_sim::{Gen3, HOME};
    /// let p = Gen3::new().forward(&HOME).translation.vector;
    /// assert!((p.x - 0.4567).abs() < 1e-4 && (p.y - 0.0013).abs() < 1e-4 && (p.z - 0.4337).abs() < 1e-4);
    /// ```
    pub fn forward(&self, q: &Joints) -> Isometry3<f64> {
        self.frames(q).1
    }

    /// Positions of the base, each joint frame and the end effector in the
    /// base frame, metres (`DOF + 2` points, base first): the arm's links as
    /// a polyline, for drawing.
    ///
    /// ```
    /// use teleop_sim::{Gen3, HOME};
    /// let arm = Gen3::new();
    /// let links = arm.link_positions(&HOME);
    /// assert_eq!(links.len(), 9);
    /// assert!((links[8] - arm.position(&HOME)).norm() < 1e-12);
    /// ```
    pub fn link_positions(&self, q: &Joints) -> [Vector3<f64>; DOF + 2] {
        let (frames, ee) = self.frames(q);
        let mut out = [Vector3::zeros(); DOF + 2];
        for (o, f) in out[1..=DOF].iter_mut().zip(&frames) {
            *o = f.translation.vector;
        }
        out[DOF + 1] = ee.translation.vector;
        out
    }

    /// Position of `gen3_end_effector_link` in the base frame, metres.
    pub fn position(&self, q: &Joints) -> Vector3<f64> {
        self.forward(q).translation.vector
    }

    /// The 6 x 7 geometric Jacobian at `q` (see [`Jacobian`] for the layout):
    /// column i = [z_i x (p_ee - p_i); z_i] with z_i the axis of joint i.
    pub fn jacobian(&self, q: &Joints) -> Jacobian {
        let (frames, ee) = self.frames(q);
        let p_ee = ee.translation.vector;
        let mut j = Jacobian::zeros();
        for (i, f) in frames.iter().enumerate() {
            let z = f.rotation * self.axes[i].into_inner();
            let lin = z.cross(&(p_ee - f.translation.vector));
            j.fixed_view_mut::<3, 1>(0, i).copy_from(&lin);
            j.fixed_view_mut::<3, 1>(3, i).copy_from(&z);
        }
        j
    }

    /// Damped least-squares joint step for a desired end-effector twist
    /// `[v; w]` (per step, base frame): dq = J^T (J J^T + damping^2 I)^-1 twist.
    pub fn dls_step(&self, q: &Joints, twist: &Matrix6x1<f64>, damping: f64) -> Joints {
        let j = self.jacobian(q);
        let jjt: Matrix6<f64> = j * j.transpose() + Matrix6::identity() * (damping * damping);
        let y = jjt
            .cholesky()
            .map(|c| c.solve(twist))
            .unwrap_or_else(Matrix6x1::zeros);
        let dq = j.transpose() * y;
        std::array::from_fn(|i| dq[i])
    }
}

/// The intended action between two joint states: next - current per joint,
/// wrapped to (-pi, pi] (the recordings' `a0..a6`).
pub fn joint_action(q: &Joints, next: &Joints) -> Joints {
    std::array::from_fn(|i| wrap_angle(next[i] - q[i]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_abs_diff_eq;

    #[test]
    fn jacobian_matches_finite_differences() {
        let arm = Gen3::new();
        for q in [
            HOME,
            [0.3, 1.0, -2.0, -1.2, 0.5, 0.8, 2.0],
            [-1.0, -0.5, 0.7, 2.0, -2.5, -1.5, 0.1],
        ] {
            let j = arm.jacobian(&q);
            let h = 1e-6;
            for i in 0..DOF {
                let mut qp = q;
                let mut qm = q;
                qp[i] += h;
                qm[i] -= h;
                let (tp, tm) = (arm.forward(&qp), arm.forward(&qm));
                let dp = (tp.translation.vector - tm.translation.vector) / (2.0 * h);
                // Angular: log of the relative rotation, in the base frame.
                let dr = (tp.rotation * tm.rotation.inverse()).scaled_axis() / (2.0 * h);
                for r in 0..3 {
                    assert_abs_diff_eq!(j[(r, i)], dp[r], epsilon = 1e-8);
                    assert_abs_diff_eq!(j[(3 + r, i)], dr[r], epsilon = 1e-8);
                }
            }
        }
    }

    #[test]
    fn wrap_angle_is_in_half_open_interval() {
        use std::f64::consts::PI;
        assert_abs_diff_eq!(wrap_angle(PI), PI, epsilon = 1e-15);
        assert_abs_diff_eq!(wrap_angle(-PI), PI, epsilon = 1e-15);
        assert_abs_diff_eq!(wrap_angle(3.0 * PI / 2.0), -PI / 2.0, epsilon = 1e-15);
        assert_abs_diff_eq!(wrap_angle(-0.1), -0.1, epsilon = 1e-15);
    }

    #[test]
    fn continuous_joints_have_no_limits_and_revolute_are_clamped() {
        let arm = Gen3::new();
        let q = [10.0, 3.0, -10.0, -3.0, 0.0, 2.5, 7.0];
        assert!(!arm.within_limits(&q));
        let c = arm.clamped(&q, 0.01);
        assert!(arm.within_limits(&c));
        assert_abs_diff_eq!(c[1], 2.40, epsilon = 1e-12);
        assert_abs_diff_eq!(c[3], -2.65, epsilon = 1e-12);
        assert_abs_diff_eq!(c[0], wrap_angle(10.0), epsilon = 1e-12);
        assert!(arm.limits()[0] == JointLimit::Continuous);
    }

    #[test]
    fn joints_from_slice_checks_length() {
        assert!(joints_from_slice(&[0.0; 6]).is_err());
        assert!(joints_from_slice(&HOME).is_ok());
    }
}
