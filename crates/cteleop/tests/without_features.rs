//! The default build (no cargo features): what needs a feature says which one and how to
//! get it, from the library and from the binary. `.ci/run` runs this target without
//! features (everything else runs with every feature, where this file is empty).
#![cfg(not(any(
    feature = "onnx",
    feature = "lerobot",
    feature = "ros2",
    feature = "postgres"
)))]
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers

use std::path::{Path, PathBuf};
use std::process::Command;

fn recordings() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/recordings")
}

fn cteleop(args: &[&str]) -> (bool, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_cteleop"))
        .args(args)
        .output()
        .expect("the binary runs");
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn an_onnx_file_without_the_feature_says_how_to_get_it() {
    let err = teleop_model::AnyPredictor::load(Path::new("net.onnx")).unwrap_err();
    assert!(err.to_string().contains("--features onnx"), "{err}");
    let onnx =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/onnx/goal_acqr.onnx");
    let data = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/fixtures/paper-data/gridworld/latent_prefs/calib_alice.csv");
    let (ok, stderr) = cteleop(&[
        "replay",
        "--model",
        onnx.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
    ]);
    assert!(!ok);
    assert!(stderr.contains("--features onnx"), "{stderr}");
}

#[test]
fn without_the_feature_a_lerobot_dataset_is_refused_with_the_way_to_read_it() {
    let dataset = recordings().join("lerobot_v3.0");
    let e = teleop_import::read_recording(&dataset, None, &teleop_import::Mappings::default())
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(e.contains("--features lerobot"), "{e}");
    let out = tempfile::tempdir().unwrap();
    let csv = out.path().join("t.csv");
    let (ok, stderr) = cteleop(&[
        "import",
        dataset.to_str().unwrap(),
        "--out",
        csv.to_str().unwrap(),
    ]);
    assert!(!ok);
    assert!(stderr.contains("--features lerobot"), "{stderr}");
    assert!(!csv.exists(), "nothing written");
}

#[test]
fn the_ros2_bridge_without_the_feature_says_how_to_build_it() {
    let (ok, stderr) = cteleop(&["ros2", "--urdf", "robot.urdf", "--model", "net.safetensors"]);
    assert!(!ok);
    assert!(stderr.contains("--features ros2"), "{stderr}");
}

#[test]
fn copying_into_postgres_without_the_feature_says_how_to_build_it() {
    let (ok, stderr) = cteleop(&[
        "db",
        "copy",
        "--from",
        "lab.db",
        "--to",
        "postgres://lab:secret@127.0.0.1:1/fleet",
    ]);
    assert!(!ok);
    assert!(stderr.contains("--features postgres"), "{stderr}");
    assert!(!stderr.contains("secret"), "{stderr}");
}
