//! `examples/own_controller.py` end to end: a numpy controller in its own
//! process calibrates through a real `cteleop serve` with
//! `"predictor": "client"`, over the WebSocket and over HTTP, and its session
//! continues across runs. Needs a Python with numpy (`CTELEOP_PYTHON`, else
//! `python3`); `.ci/run` provides one, and under CI its absence fails the test.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers

use std::ffi::OsStr;
use std::path::Path;
use std::process::Command;

#[path = "../../teleop-server/tests/support/mod.rs"]
mod support;

/// A Python that imports numpy (`teleop-testkit`'s rule: skipped with a notice where
/// absent, failed under CI).
fn python() -> Option<String> {
    let exe = std::env::var("CTELEOP_PYTHON").unwrap_or_else(|_| "python3".into());
    let ok = Command::new(&exe)
        .args(["-c", "import numpy"])
        .output()
        .is_ok_and(|o| o.status.success());
    let found = if ok {
        Ok(exe)
    } else {
        Err(format!("{exe} cannot import numpy (set CTELEOP_PYTHON)"))
    };
    teleop_testkit::need("the own-controller example", found)
}

#[test]
fn the_own_controller_example_calibrates_through_the_server() {
    let Some(py) = python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("live.db");
    let server = support::spawn_serve(
        env!("CARGO_BIN_EXE_cteleop"),
        &[OsStr::new("--db"), db.as_os_str(), OsStr::new("--no-ui")],
    )
    .unwrap();
    let example = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/own_controller.py");
    let run = |transport: &str, steps: &str| {
        let o = Command::new(&py)
            .arg(&example)
            .args(["--server", &format!("http://{}", server.addr)])
            .args(["--steps", steps, "--transport", transport])
            .output()
            .unwrap();
        let out = String::from_utf8_lossy(&o.stdout).into_owned();
        assert!(
            o.status.success(),
            "{out}\n{}",
            String::from_utf8_lossy(&o.stderr)
        );
        out
    };
    let first = run("ws", "120");
    assert!(first.contains("0 steps so far"), "{first}");
    assert!(first.contains("120 steps: coverage"), "{first}");
    // The same user again, over HTTP: the session continues where it stopped.
    let second = run("http", "30");
    assert!(second.contains("120 steps so far"), "{second}");
    let (st, list) =
        support::http_json(server.addr, "GET", "/v1/sessions", &serde_json::Value::Null);
    assert_eq!(st, 200, "{list}");
    let s = &list[0];
    assert_eq!(
        (s["model"].as_str(), s["steps"].as_u64()),
        (Some("client:7x2x7"), Some(150)),
        "{list}"
    );
}
