//! Joint order by name, and joint names and velocity limits from a URDF.

use std::path::Path;

use crate::error::{Error, Result};
use crate::messages::JointState;

/// Robot descriptions larger than this are refused (a Gen3's is 30 kB).
const MAX_URDF_BYTES: u64 = 16 << 20;

/// The positions of `joints`, in that order, from a `JointState` that names
/// them in any order (and may name others: a gripper's, say).
pub fn positions_in_order(
    topic: &str,
    joints: &[String],
    msg: &JointState,
    out: &mut Vec<f64>,
) -> Result<()> {
    let bad = |reason: String| Error::BadMessage {
        topic: topic.to_owned(),
        reason,
    };
    if msg.position.len() != msg.name.len() {
        return Err(bad(format!(
            "{} names but {} positions",
            msg.name.len(),
            msg.position.len()
        )));
    }
    out.clear();
    for joint in joints {
        let Some(i) = msg.name.iter().position(|n| n == joint) else {
            return Err(Error::MissingJoint {
                topic: topic.to_owned(),
                joint: joint.clone(),
                names: msg.name.clone(),
            });
        };
        let q = msg.position[i];
        if !q.is_finite() {
            return Err(bad(format!("position of {joint:?} = {q} is not finite")));
        }
        out.push(q);
    }
    Ok(())
}

/// The movable joints of a URDF (revolute, continuous, prismatic) in file
/// order, each with its `<limit velocity>`.
pub fn urdf_joints(path: &Path) -> Result<Vec<(String, f64)>> {
    let fail = |reason: String| Error::Urdf {
        path: path.to_path_buf(),
        reason,
    };
    let meta = std::fs::metadata(path).map_err(|e| fail(e.to_string()))?;
    if !meta.is_file() {
        return Err(fail("not a regular file".into()));
    }
    if meta.len() > MAX_URDF_BYTES {
        return Err(fail(format!(
            "{} bytes: larger than the {MAX_URDF_BYTES}-byte cap",
            meta.len()
        )));
    }
    let text = std::fs::read_to_string(path).map_err(|e| fail(e.to_string()))?;
    let robot = urdf_rs::read_from_string(&text).map_err(|e| fail(e.to_string()))?;
    let movable: Vec<(String, f64)> = robot
        .joints
        .iter()
        .filter(|j| {
            matches!(
                j.joint_type,
                urdf_rs::JointType::Revolute
                    | urdf_rs::JointType::Continuous
                    | urdf_rs::JointType::Prismatic
            )
        })
        .map(|j| (j.name.clone(), j.limit.velocity))
        .collect();
    if movable.is_empty() {
        return Err(fail("no revolute, continuous or prismatic joint".into()));
    }
    Ok(movable)
}

/// The velocity limits of `joints` from a URDF's joints (every name must be
/// there, with a positive limit).
pub fn urdf_limits(path: &Path, urdf: &[(String, f64)], joints: &[String]) -> Result<Vec<f64>> {
    joints
        .iter()
        .map(|name| match urdf.iter().find(|(n, _)| n == name) {
            Some((_, v)) if v.is_finite() && *v > 0.0 => Ok(*v),
            Some((_, v)) => Err(Error::Urdf {
                path: path.to_path_buf(),
                reason: format!("joint {name:?} has velocity limit {v}: give --velocity-limit"),
            }),
            None => Err(Error::Urdf {
                path: path.to_path_buf(),
                reason: format!("no movable joint {name:?}"),
            }),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| (*s).to_owned()).collect()
    }

    #[test]
    fn joints_are_taken_by_name_in_the_controllers_order() {
        let msg = JointState {
            name: names(&["finger", "b", "a"]),
            position: vec![9.0, 2.0, 1.0],
            ..Default::default()
        };
        let mut out = Vec::new();
        positions_in_order("/js", &names(&["a", "b"]), &msg, &mut out).ok();
        assert_eq!(out, [1.0, 2.0]);
        let e = positions_in_order("/js", &names(&["a", "c"]), &msg, &mut out);
        assert!(matches!(e, Err(Error::MissingJoint { ref joint, .. }) if joint == "c"));
        let short = JointState {
            name: names(&["a", "b"]),
            position: vec![1.0],
            ..Default::default()
        };
        let e = positions_in_order("/js", &names(&["a"]), &short, &mut out);
        assert_eq!(
            e.err().map(|e| e.to_string()).as_deref(),
            Some("/js: 2 names but 1 positions")
        );
        let nan = JointState {
            name: names(&["a"]),
            position: vec![f64::NAN],
            ..Default::default()
        };
        assert!(positions_in_order("/js", &names(&["a"]), &nan, &mut out).is_err());
    }

    #[test]
    fn the_authors_urdf_gives_the_gen3_joints_and_limits() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../tests/fixtures/paper-data/robot/gen3_2f85.urdf");
        let joints = urdf_joints(&path).unwrap_or_else(|e| panic!("{e}"));
        let want: Vec<String> = teleop_sim::GEN3_JOINTS
            .iter()
            .map(|j| j.name.to_owned())
            .collect();
        let limits = urdf_limits(&path, &joints, &want).unwrap_or_else(|e| panic!("{e}"));
        let sim: Vec<f64> = teleop_sim::GEN3_JOINTS
            .iter()
            .map(|j| j.max_velocity)
            .collect();
        assert_eq!(limits, sim);
        assert!(urdf_limits(&path, &joints, &names(&["joint_1"])).is_err());
    }

    #[test]
    fn a_missing_empty_or_foreign_file_is_refused_by_name() {
        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        for (name, body) in [
            ("empty.urdf", ""),
            ("x.urdf", "<robot name=\"r\"><link name=\"a\"/></robot>"),
            ("t.urdf", "<robot name="),
        ] {
            let p = dir.path().join(name);
            std::fs::write(&p, body).ok();
            let e = urdf_joints(&p)
                .err()
                .map(|e| e.to_string())
                .unwrap_or_default();
            assert!(e.contains(name), "{e}");
        }
        assert!(urdf_joints(&dir.path().join("absent.urdf")).is_err());
        assert!(urdf_joints(dir.path()).is_err());
    }
}
