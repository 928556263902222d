//! `cteleop import` and `--data` on recordings (issue 19): the transitions
//! the recordings were made from come back, and a replay on the recording
//! itself equals the replay on its CSV.

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

const EXE: &str = env!("CARGO_BIN_EXE_cteleop");

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures")
}

fn model() -> PathBuf {
    fixtures().join("paper-data/models/7dof_goal_latent_prefs_acqr/epoch_final.safetensors")
}

fn cteleop(args: &[&std::ffi::OsStr]) -> String {
    let out = Command::new(EXE)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn replay(data: &Path, json: &Path) -> Value {
    cteleop(&[
        "replay".as_ref(),
        "--model".as_ref(),
        model().as_os_str(),
        "--data".as_ref(),
        data.as_os_str(),
        "--json".as_ref(),
        json.as_os_str(),
    ]);
    serde_json::from_str(&std::fs::read_to_string(json).unwrap_or_else(|e| panic!("{e}")))
        .unwrap_or_else(|e| panic!("{e}"))
}

fn recordings() -> Vec<&'static str> {
    let mut r = vec!["bag_mcap", "bag_sqlite3", "demos.npz"];
    if cfg!(feature = "lerobot") {
        r.extend(["lerobot_v2.1", "lerobot_v3.0"]);
    }
    r
}

#[test]
fn every_recording_imports_and_replays_as_its_csv() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let expected = fixtures().join("recordings/expected.csv");
    let published = replay(&expected, &dir.path().join("expected.json"));
    for name in recordings() {
        let src = fixtures().join("recordings").join(name);
        let csv = dir.path().join(format!("{name}.csv"));
        let said = cteleop(&[
            "import".as_ref(),
            src.as_os_str(),
            "--out".as_ref(),
            csv.as_os_str(),
        ]);
        assert!(
            said.contains("180") && said.contains("3 episodes"),
            "{name}: {said}"
        );
        let direct = replay(&src, &dir.path().join(format!("{name}.json")));
        let via_csv = replay(&csv, &dir.path().join(format!("{name}.csv.json")));
        assert_eq!(
            direct, via_csv,
            "{name}: --data on the recording = on its CSV"
        );
        if !name.starts_with("lerobot") {
            // Exact formats: the same numbers as the CSV the recording was made from
            // (LeRobot stores float32, so its states differ in the last bits).
            assert_eq!(direct, published, "{name}: = the source CSV's replay");
        } else {
            assert_eq!(direct["n_steps"], published["n_steps"], "{name}");
        }
    }
}

#[test]
fn train_takes_a_recording_and_bad_ones_are_refused_by_name() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let out = dir.path().join("m.safetensors");
    let npz = fixtures().join("recordings/demos.npz");
    cteleop(&[
        "train".as_ref(),
        "--data".as_ref(),
        npz.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
        "--epochs".as_ref(),
        "1".as_ref(),
    ]);
    assert!(out.is_file());
    let bag = fixtures().join("recordings/bag_mcap");
    for (args, says) in [
        (vec!["--bag-joy-topic", "/spacenav"], "/spacenav"),
        (vec!["--bag-rate", "0"], "--bag-rate"),
        (vec!["--bag-gap", "-1"], "--bag-gap"),
        (vec!["--from", "hdf5"], "--from"),
    ] {
        let mut cmd = Command::new(EXE);
        cmd.arg("import")
            .arg(&bag)
            .arg("--out")
            .arg(dir.path().join("x.csv"));
        cmd.args(&args);
        let o = cmd.output().unwrap_or_else(|e| panic!("{e}"));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(says), "{args:?}: {err}");
        assert!(!dir.path().join("x.csv").exists(), "nothing written");
    }
}

#[path = "../../teleop-server/tests/support/mod.rs"]
mod support;

#[test]
fn the_label_page_lists_and_opens_single_file_recordings_and_never_echoes_a_broken_one() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let data = dir.path().join("data");
    std::fs::create_dir(&data).unwrap_or_else(|e| panic!("{e}"));
    let rec = fixtures().join("recordings");
    for (from, to) in [
        ("demos.npz", "demos.npz"),
        ("bag_mcap/bag_mcap.mcap", "bag.mcap"),
        ("bag_sqlite3/bag_sqlite3.db3", "bag.db3"),
    ] {
        std::fs::copy(rec.join(from), data.join(to)).unwrap_or_else(|e| panic!("{e}"));
    }
    std::fs::write(data.join("broken.npz"), b"PK\x03\x04TOP-SECRET-BYTES")
        .unwrap_or_else(|e| panic!("{e}"));
    let db = dir.path().join("s.db");
    let server = support::spawn_serve(
        EXE,
        &[
            "--data".as_ref(),
            data.as_os_str(),
            "--db".as_ref(),
            db.as_os_str(),
            "--models".as_ref(),
            dir.path().as_os_str(),
        ],
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let (st, catalog) = support::http_json(server.addr, "GET", "/v1/ui/catalog", &Value::Null);
    assert_eq!(st, 200);
    let names: Vec<&str> = catalog["data"]
        .as_array()
        .map(|a| a.iter().filter_map(|d| d["name"].as_str()).collect())
        .unwrap_or_default();
    for n in ["demos.npz", "bag.mcap", "bag.db3"] {
        assert!(names.contains(&n), "{n} listed: {names:?}");
        let (st, t) = support::http_json(
            server.addr,
            "GET",
            &format!("/v1/ui/trajectory?path={n}"),
            &Value::Null,
        );
        assert_eq!(st, 200, "{n}: {t}");
        assert_eq!(t["rows"].as_array().map(Vec::len), Some(180), "{n}");
        assert_eq!(t["state_dim"], 7);
    }
    let (st, body) = support::http(
        server.addr,
        "GET",
        "/v1/ui/trajectory?path=broken.npz",
        "",
        &[],
    );
    assert_eq!(st, 422, "{body}");
    assert!(
        !body.contains("TOP-SECRET") && !body.contains(&*data.to_string_lossy()),
        "{body}"
    );
}
