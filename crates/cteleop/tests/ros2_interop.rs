//! `cteleop ros2` against a ROS 2 peer that is not ours (issue 18): Eclipse
//! Cyclone DDS's Python binding (`tests/ros2_peer.py`) plays a simulated Gen3
//! that integrates the commanded velocities and a person on a joystick. Each
//! run is inside a network namespace of its own (`unshare -n`, loopback
//! only, multicast routed to it), so no DDS packet leaves the machine.
//!
//! Needs root (for `unshare -n`) and a Python with `cyclonedds`
//! (`CTELEOP_PYTHON`, else `python3`); under `CI` their absence fails the
//! test, elsewhere it skips with a notice.
#![cfg(feature = "ros2")]

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::{Value, json};
use teleop_sim::goal::Goal;
use teleop_sim::{GEN3_JOINTS, Gen3, HOME};

const EXE: &str = env!("CARGO_BIN_EXE_cteleop");

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/paper-data")
}

/// The Python to run the peer with, if it has cyclonedds and we may make a
/// network namespace; else why not.
fn prerequisites() -> Result<String, String> {
    let python = std::env::var("CTELEOP_PYTHON").unwrap_or_else(|_| "python3".into());
    let ok = Command::new(&python)
        .args(["-c", "import cyclonedds"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        return Err(format!(
            "{python} cannot import cyclonedds (pip install cyclonedds)"
        ));
    }
    let ns = Command::new("unshare")
        .args(["-n", "true"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !ns {
        return Err("`unshare -n` failed (needs root)".into());
    }
    Ok(python)
}

fn python_or_skip() -> Option<String> {
    teleop_testkit::need("the ROS 2 interoperability test", prerequisites())
}

/// Everything one run left behind.
struct Run {
    log: Value,
    stdout: String,
    stderr: String,
    status: i32,
}

/// Runs the bridge with `args` and the peer with `phases` in a fresh network
/// namespace; the peer sends the bridge SIGTERM at `stop_at` seconds.
fn run(dir: &Path, python: &str, args: &[&str], phases: &Value, stop_at: f64) -> Run {
    let script = dir.join("phases.json");
    std::fs::write(&script, phases.to_string()).unwrap_or_else(|e| panic!("{e}"));
    let joints: Vec<&str> = GEN3_JOINTS.iter().map(|j| j.name).collect();
    let start: Vec<String> = HOME.iter().map(|q| q.to_string()).collect();
    let peer = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/ros2_peer.py");
    let quote = |s: &str| format!("'{}'", s.replace('\'', r"'\''"));
    let bridge: Vec<String> = args.iter().map(|a| quote(a)).collect();
    let driver = format!(
        "set -eu
ip link set lo up
ip link set lo multicast on
ip route add 224.0.0.0/4 dev lo
{exe} ros2 --model {model} {bridge} > {dir}/bridge.out 2> {dir}/bridge.err &
BRIDGE=$!
{python} {peer} --script {script} --joints {joints} --start {start} --out {dir}/log.json --stop-pid $BRIDGE --stop-at {stop_at}
set +e
wait $BRIDGE
echo $? > {dir}/bridge.status
",
        exe = quote(EXE),
        model = quote(
            &fixtures()
                .join("models/7dof_goal_latent_prefs_acqr/epoch_final.safetensors")
                .to_string_lossy()
        ),
        bridge = bridge.join(" "),
        dir = quote(&dir.to_string_lossy()),
        python = quote(python),
        peer = quote(&peer.to_string_lossy()),
        script = quote(&script.to_string_lossy()),
        joints = joints.join(","),
        start = start.join(","),
    );
    let out = Command::new("timeout")
        .args(["120", "unshare", "-n", "sh", "-c", &driver])
        .output()
        .unwrap_or_else(|e| panic!("running the driver: {e}"));
    let read = |f: &str| std::fs::read_to_string(dir.join(f)).unwrap_or_default();
    assert!(
        out.status.success(),
        "driver failed: {}\n{}\nbridge: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
        read("bridge.out"),
        read("bridge.err")
    );
    let log = serde_json::from_str(&read("log.json")).unwrap_or_else(|e| panic!("peer log: {e}"));
    Run {
        log,
        stdout: read("bridge.out"),
        stderr: read("bridge.err"),
        status: read("bridge.status").trim().parse().unwrap_or(-1),
    }
}

/// `(t, values)` rows of a log array.
fn rows(log: &Value, key: &str) -> Vec<(f64, Vec<f64>)> {
    log[key]
        .as_array()
        .map(|a| {
            a.iter()
                .map(|r| {
                    let t = r[0].as_f64().unwrap_or(f64::NAN);
                    let v = r[1]
                        .as_array()
                        .map(|v| v.iter().map(|x| x.as_f64().unwrap_or(f64::NAN)).collect())
                        .unwrap_or_default();
                    (t, v)
                })
                .collect()
        })
        .unwrap_or_default()
}

fn in_window(rows: &[(f64, Vec<f64>)], from: f64, to: f64) -> Vec<&Vec<f64>> {
    rows.iter()
        .filter(|(t, _)| *t >= from && *t < to)
        .map(|(_, v)| v)
        .collect()
}

fn moving(v: &[f64]) -> bool {
    v.iter().any(|x| *x != 0.0)
}

/// The last state at or before `t`.
fn state_at(states: &[(f64, Vec<f64>)], t: f64) -> [f64; 7] {
    let q = states
        .iter()
        .rev()
        .find(|(s, _)| *s <= t)
        .map(|(_, q)| q.clone())
        .unwrap_or_else(|| panic!("no state before {t}"));
    std::array::from_fn(|i| q[i])
}

/// Stick direction that moves the end effector towards the blue goal: the
/// controller's input is 10 x the end effector's x-y displacement.
fn towards_goal() -> [f64; 2] {
    let from = Gen3::new().position(&HOME);
    let d = Goal::Blue.target() - from;
    let n = d.x.hypot(d.y);
    [0.9 * d.x / n, 0.9 * d.y / n]
}

#[test]
fn the_bridge_drives_a_simulated_gen3_through_cyclone_dds_and_stops_when_it_should() {
    let Some(python) = python_or_skip() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let db = dir.path().join("robot.db");
    let d = towards_goal();

    // 1. Drive towards the goal; the joystick goes silent (stale) and comes back; SIGTERM.
    let phases = json!([
        {"until": 1.5, "axes": [0.0, 0.0]},
        {"until": 5.0, "axes": d},
        {"until": 6.0, "axes": null},
        {"until": 8.0, "axes": d},
    ]);
    let db_arg = db.to_string_lossy().into_owned();
    let r = run(
        dir.path(),
        &python,
        &["--db", &db_arg, "--user", "alice", "--beta", "1000"],
        &phases,
        7.4,
    );
    let commands = rows(&r.log, "commands");
    let states = rows(&r.log, "states");
    assert!(
        commands.len() > 40,
        "commands received: {}\n{}",
        commands.len(),
        r.stderr
    );
    assert!(
        in_window(&commands, 0.5, 1.5).iter().all(|v| !moving(v)),
        "stick in its deadzone: no motion"
    );
    let driving = in_window(&commands, 2.0, 5.0);
    assert!(driving.iter().filter(|v| moving(v)).count() > driving.len() * 3 / 4);
    let arm = Gen3::new();
    let goal = Goal::Blue.target();
    let (q0, q1) = (state_at(&states, 1.5), state_at(&states, 5.0));
    let (p0, p1) = (arm.position(&q0), arm.position(&q1));
    eprintln!(
        "end effector moved {:.3} m in 3.5 s; {:.3} -> {:.3} m from the blue goal",
        (p1 - p0).norm(),
        (goal - p0).norm(),
        (goal - p1).norm()
    );
    assert!(
        (p1 - p0).norm() > 0.01,
        "the end effector moved {:.4} m",
        (p1 - p0).norm()
    );
    assert!(
        (goal - p1).norm() < (goal - p0).norm(),
        "towards the goal: {:.3} -> {:.3} m from it",
        (goal - p0).norm(),
        (goal - p1).norm()
    );
    // Stale joystick: zero within the 100 ms timeout plus a tick and the transport.
    let stale = in_window(&commands, 5.35, 6.0);
    assert!(
        !stale.is_empty() && stale.iter().all(|v| !moving(v)),
        "stale joystick: zero"
    );
    let (qa, qb) = (state_at(&states, 5.45), state_at(&states, 6.0));
    assert!(
        qa.iter().zip(&qb).all(|(a, b)| (a - b).abs() < 1e-9),
        "the arm held still"
    );
    assert!(
        in_window(&commands, 6.3, 7.3).iter().any(|v| moving(v)),
        "the joystick is back: driving again"
    );
    // SIGTERM: the bridge's last word is zero velocity, and it exits cleanly.
    let last = commands.last().map(|(_, v)| v.clone()).unwrap_or_default();
    assert!(last.len() == 7 && !moving(&last), "last command {last:?}");
    assert_eq!(r.status, 0, "{}", r.stderr);
    assert!(r.stdout.contains("stopped after"), "{}", r.stdout);
    // The status topic, as documented.
    assert_eq!(
        r.log["status_label"].as_str(),
        Some(teleop_ros2::status::STATUS_LABEL)
    );
    let status = rows(&r.log, "status");
    let driven = status
        .iter()
        .filter(|(t, s)| *t > 2.0 && *t < 5.0 && s.len() == 37 && s[34] == 0.0)
        .count();
    assert!(driven > 10, "status rows with reason 'driving': {driven}");
    assert!(
        status.iter().any(|(_, s)| s.len() == 37 && s[34] == 3.0),
        "a status with reason 'stale joystick'"
    );
    let diags = r.log["diagnostics"].as_array().map_or(0, Vec::len);
    assert!(diags >= 3, "diagnostics received: {diags}");
    // The calibration persisted: the same file the server reads.
    let mut store = teleop_server::Store::open_reader(&db).unwrap_or_else(|e| panic!("{e}"));
    let sessions = store.sessions().unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(sessions.len(), 1);
    assert_eq!(sessions[0].user, "alice");
    assert!(
        sessions[0].steps > 10,
        "calibrated steps: {}",
        sessions[0].steps
    );

    // 2. --stop-on-flag with beta 0 (every step flagged): stopped until the confirm button.
    let phases = json!([
        {"until": 1.5, "axes": [0.0, 0.0], "buttons": [0]},
        {"until": 4.0, "axes": d, "buttons": [0]},
        {"until": 4.2, "axes": d, "buttons": [1]},
        {"until": 6.5, "axes": d, "buttons": [0]},
    ]);
    let r = run(
        dir.path(),
        &python,
        &["--stop-on-flag", "--beta", "0", "--method", "pid"],
        &phases,
        6.0,
    );
    let commands = rows(&r.log, "commands");
    let asked = in_window(&commands, 1.5, 4.0);
    assert!(
        !asked.is_empty() && asked.iter().all(|v| !moving(v)),
        "flagged: stopped until confirmed\n{}",
        r.stderr
    );
    let status = rows(&r.log, "status");
    assert!(
        status
            .iter()
            .any(|(t, s)| *t < 4.0 && s.len() == 37 && s[32] == 1.0 && s[34] == 6.0),
        "a status saying: flagged, stopped to ask"
    );
    let resumed = in_window(&commands, 4.4, 6.0);
    assert!(
        resumed.iter().filter(|v| moving(v)).count() > resumed.len() / 2,
        "confirmed: driving again"
    );
    let (q0, q1) = (state_at(&states_of(&r), 4.0), state_at(&states_of(&r), 6.0));
    assert!(
        q0.iter().zip(&q1).any(|(a, b)| (a - b).abs() > 1e-3),
        "the arm moved after confirm"
    );
    assert!(
        r.stderr.contains("waiting for the confirm button") || r.stderr.contains("press confirm")
    );
}

/// Issue 30: under `--query random:0.5` the status says, per decision,
/// whether the step was asked (4A+7) and with what p_t (4A+8); the stored
/// session keeps its policy, so another seed for it is refused.
#[test]
fn under_a_query_policy_the_status_says_which_steps_were_asked() {
    let Some(python) = python_or_skip() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let db = dir.path().join("robot.db");
    let db_arg = db.to_string_lossy().into_owned();
    let d = towards_goal();
    let phases = json!([
        {"until": 1.0, "axes": [0.0, 0.0]},
        {"until": 4.5, "axes": d},
    ]);
    let args = [
        "--db",
        &db_arg,
        "--user",
        "bob",
        "--beta",
        "1000",
        "--method",
        "pid",
        "--query",
        "random:0.5",
        "--label-seed",
        "3",
    ];
    let r = run(dir.path(), &python, &args, &phases, 4.0);
    assert_eq!(r.status, 0, "{}", r.stderr);
    let status = rows(&r.log, "status");
    let driving: Vec<&Vec<f64>> = status
        .iter()
        .filter(|(_, s)| s.len() == 37 && s[34] == 0.0)
        .map(|(_, s)| s)
        .collect();
    assert!(driving.len() > 10, "driving status rows: {}", driving.len());
    assert!(
        driving.iter().all(|s| s[36] == 0.5),
        "p_t = 0.5 on every step"
    );
    let asked = driving.iter().filter(|s| s[35] == 1.0).count();
    let not = driving.iter().filter(|s| s[35] == 0.0).count();
    assert!(
        asked > 0 && not > 0 && asked + not == driving.len(),
        "{asked} asked, {not} not"
    );
    assert!(r.stdout.contains("of them asked"), "{}", r.stdout);
    let mut store = teleop_server::Store::open_reader(&db).unwrap_or_else(|e| panic!("{e}"));
    let sessions = store.sessions().unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(sessions.len(), 1);
    assert!(sessions[0].steps > 10, "steps: {}", sessions[0].steps);
    assert_eq!(sessions[0].settings.query().to_string(), "random:0.5");
    drop(store);
    // The stored session asked by seed 3: seed 4 would ask other steps of its log.
    let model = fixtures().join("models/7dof_goal_latent_prefs_acqr/epoch_final.safetensors");
    let out = Command::new(EXE)
        .arg("ros2")
        .args(["--model", &model.to_string_lossy()])
        .args(&args[..args.len() - 1])
        .arg("4")
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("query policy"),
        "{err}"
    );
}

#[test]
fn query_and_label_seed_are_documented_and_a_bad_policy_is_a_one_line_error() {
    let help = Command::new(EXE)
        .args(["ros2", "--help"])
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    let help = String::from_utf8_lossy(&help.stdout);
    for needle in [
        "--query <POLICY>",
        "--label-seed <N>",
        "random:P",
        "uncertainty:PMIN,PMAX",
        "budget:LABELS,STEPS",
        "[default: always]",
    ] {
        assert!(help.contains(needle), "{needle} in\n{help}");
    }
    let model = fixtures().join("models/7dof_goal_latent_prefs_acqr/epoch_final.safetensors");
    let m = model.to_string_lossy().into_owned();
    for (args, named) in [
        (vec!["--query", "never"], "never"),
        (vec!["--query", "random:0"], "random:0"),
        (vec!["--query", "budget:25,10"], "budget:25,10"),
        (vec!["--query", "uncertainty:0.5"], "uncertainty:0.5"),
        (vec!["--label-seed", "x"], "--label-seed"),
        // A published loop needs every label.
        (
            vec!["--method", "acqr-paper", "--query", "random:0.5"],
            "random:0.5",
        ),
    ] {
        let out = Command::new(EXE)
            .args(["ros2", "--model", &m, "--run-for", "0.1"])
            .args(&args)
            .output()
            .unwrap_or_else(|e| panic!("{e}"));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} was accepted");
        let errors: Vec<&str> = err.lines().filter(|l| l.starts_with("error:")).collect();
        assert_eq!(errors.len(), 1, "{args:?}: {err}");
        assert!(
            errors[0].contains(named) && errors[0].contains(args[args.len() - 2]),
            "{args:?}: {err}"
        );
        assert!(
            err.lines()
                .all(|l| l.is_empty() || l.starts_with("error:") || l.contains("--help")),
            "{args:?}: one line, then clap's hint at most:\n{err}"
        );
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
}

#[test]
fn adapt_options_are_refused_by_name_before_anything_starts() {
    // Issue 32: `--adapt` and its settings, checked before the robot is touched.
    let model = fixtures().join("models/7dof_goal_latent_prefs_acqr/epoch_final.safetensors");
    let m = model.to_string_lossy().into_owned();
    let help = Command::new(EXE)
        .args(["ros2", "--help"])
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    let help = String::from_utf8_lossy(&help.stdout);
    for needle in ["--adapt\n", "--adapt-every <N>", "--adapt-replay <FILE>"] {
        assert!(help.contains(needle), "{needle} in\n{help}");
    }
    for (args, named) in [
        (vec!["--adapt-every", "5"], "--adapt"),
        (vec!["--adapt"], "--adapt-replay"),
        (vec!["--adapt", "--adapt-every", "0"], "adapt.every"),
        (
            vec!["--adapt", "--adapt-replay-share", "0.95"],
            "adapt.replay_share",
        ),
        (
            vec!["--adapt", "--adapt-replay", "/nonexistent.csv"],
            "--adapt-replay",
        ),
    ] {
        let out = Command::new(EXE)
            .args(["ros2", "--model", &m, "--run-for", "0.1"])
            .args(&args)
            .output()
            .unwrap_or_else(|e| panic!("{e}"));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} was accepted");
        assert!(err.contains(named), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
}

fn states_of(r: &Run) -> Vec<(f64, Vec<f64>)> {
    rows(&r.log, "states")
}

#[test]
fn bad_options_are_refused_by_name_before_anything_starts() {
    let model = fixtures().join("models/7dof_goal_latent_prefs_acqr/epoch_final.safetensors");
    let grid = fixtures().join("models/2d_nav_latent_prefs_acqr/epoch_final.safetensors");
    let urdf = fixtures().join("robot/gen3_2f85.urdf");
    let m = model.to_string_lossy().into_owned();
    let u = urdf.to_string_lossy().into_owned();
    let g = grid.to_string_lossy().into_owned();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["--model", &m, "--rate", "0"], "--rate"),
        (vec!["--model", &m, "--axes", "1,1"], "--axes"),
        (vec!["--model", &m, "--deadzone", "1.5"], "--deadzone"),
        (
            vec!["--model", &m, "--velocity-limit", "-1"],
            "--velocity-limit",
        ),
        (
            vec!["--model", &m, "--joints", "a,b,c,d,e,f,g"],
            "--velocity-limit",
        ),
        (vec!["--model", &m, "--urdf", &u], "--joints"),
        (
            vec!["--model", &m, "--urdf", "/nonexistent.urdf"],
            "/nonexistent.urdf",
        ),
        (
            vec!["--model", &m, "--command-topic", "not a topic"],
            "--command-topic",
        ),
        (vec!["--model", &m, "--feedback", "telepathy"], "--feedback"),
        (vec!["--model", &m, "--run-for", "-1"], "--run-for"),
        (
            vec!["--model", &m, "--domain", "300", "--run-for", "0.1"],
            "--domain",
        ),
        (vec!["--model", &g], "--joints"),
        (
            vec!["--model", "/nonexistent.safetensors"],
            "/nonexistent.safetensors",
        ),
    ];
    for (args, named) in cases {
        let out = Command::new(EXE)
            .arg("ros2")
            .args(&args)
            .output()
            .unwrap_or_else(|e| panic!("{e}"));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} was accepted");
        assert!(err.contains(named), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
}
