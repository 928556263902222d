//! The importers on recordings written by the formats' own tools
//! (`tests/fixtures/recordings`, see its README), against the transitions
//! they were made from, and on damaged or mismatched copies of them.

use std::path::{Path, PathBuf};

use teleop_data::Transitions;
use teleop_import::{Error, Format, Mappings, read_recording};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/recordings")
}

fn expected() -> Transitions {
    Transitions::read_csv(fixtures().join("expected.csv")).unwrap_or_else(|e| panic!("{e}"))
}

fn read(path: &Path) -> teleop_import::Imported {
    read_recording(path, None, &Mappings::default())
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Every row equals the expected one, state and action compared after
/// `round` (the format's precision).
fn assert_same(got: &Transitions, round: fn(f64) -> f64, what: &str) {
    let want = expected();
    assert_eq!(got.len(), want.len(), "{what}: rows");
    assert_eq!(got.trajectories().len(), 3, "{what}: episodes");
    for i in 0..want.len() {
        assert_eq!(got.t(i), want.t(i), "{what}: row {i} t");
        assert_eq!(got.ids(i)[0], want.ids(i)[0], "{what}: row {i} episode");
        let r = |v: &[f64]| v.iter().map(|x| round(*x)).collect::<Vec<_>>();
        assert_eq!(got.state(i), r(want.state(i)), "{what}: row {i} state");
        assert_eq!(got.input(i), want.input(i), "{what}: row {i} input");
        assert_eq!(got.action(i), r(want.action(i)), "{what}: row {i} action");
    }
}

fn exact(x: f64) -> f64 {
    x
}

#[test]
fn numpy_archives_give_the_transitions_they_hold() {
    let got = read(&fixtures().join("demos.npz"));
    assert_eq!(got.format, Format::Npz);
    assert_same(&got.transitions, exact, "npz");
}

#[test]
fn both_bag_storages_give_the_transitions_they_were_recorded_from() {
    for bag in ["bag_mcap", "bag_sqlite3"] {
        let dir = fixtures().join(bag);
        let got = read(&dir);
        assert_eq!(got.format, Format::Rosbag2);
        assert_same(&got.transitions, exact, bag);
        // The storage file itself reads the same.
        let file = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{e}"))
            .filter_map(|e| e.ok().map(|e| e.path()))
            .find(|p| p.extension().is_some_and(|e| e == "mcap" || e == "db3"))
            .unwrap_or_else(|| panic!("no storage file in {bag}"));
        assert_same(&read(&file).transitions, exact, bag);
    }
}

#[cfg(feature = "lerobot")]
#[test]
fn lerobot_datasets_of_both_layouts_give_the_transitions_they_hold() {
    fn f32_round(x: f64) -> f64 {
        f64::from(x as f32)
    }
    for ds in ["lerobot_v2.1", "lerobot_v3.0"] {
        let got = read(&fixtures().join(ds));
        assert_eq!(got.format, Format::LeRobot);
        assert!(got.notices.is_empty(), "{ds}: {:?}", got.notices);
        assert_same(&got.transitions, f32_round, ds);
    }
    for ds in ["lerobot_v2.1_video", "lerobot_v3.0_video"] {
        let got = read(&fixtures().join(ds));
        assert_eq!(got.transitions.len(), 5, "{ds}");
        assert!(
            got.notices
                .iter()
                .any(|n| n.contains("observation.images.cam")),
            "{ds}: the video feature is left out with a notice: {:?}",
            got.notices
        );
    }
}

#[cfg(feature = "lerobot")]
fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap_or_else(|e| panic!("{e}"));
    for e in std::fs::read_dir(from)
        .unwrap_or_else(|e| panic!("{e}"))
        .flatten()
    {
        let p = e.path();
        let q = to.join(e.file_name());
        if p.is_dir() {
            copy_dir(&p, &q);
        } else {
            std::fs::copy(&p, &q).unwrap_or_else(|e| panic!("{e}"));
        }
    }
}

fn message(e: Error) -> String {
    e.to_string()
}

#[test]
fn a_missing_topic_or_array_is_named_with_what_there_is() {
    let mut m = Mappings::default();
    m.bag.joy_topic = "/spacemouse".into();
    let e = read_recording(&fixtures().join("bag_mcap"), None, &m)
        .err()
        .map(message);
    let e = e.unwrap_or_default();
    assert!(
        e.contains("no topic \"/spacemouse\"") && e.contains("/joy"),
        "{e}"
    );
    let mut m = Mappings::default();
    m.npz.state = "qpos".into();
    let e = read_recording(&fixtures().join("demos.npz"), None, &m)
        .err()
        .map(message)
        .unwrap_or_default();
    assert!(
        e.contains("demos.npz") && e.contains("no array \"qpos\"") && e.contains("state"),
        "{e}"
    );
    let mut m = Mappings::default();
    m.npz.episode = Some("trial".into());
    assert!(
        read_recording(&fixtures().join("demos.npz"), None, &m).is_err(),
        "a named episode array must exist"
    );
    let mut m = Mappings::default();
    m.bag.joints = Some(vec!["elbow".into()]);
    let e = read_recording(&fixtures().join("bag_sqlite3"), None, &m)
        .err()
        .map(message)
        .unwrap_or_default();
    assert!(e.contains("no joint \"elbow\""), "{e}");
    m.bag.joints = None;
    m.bag.axes = vec![0, 5];
    let e = read_recording(&fixtures().join("bag_sqlite3"), None, &m)
        .err()
        .map(message)
        .unwrap_or_default();
    assert!(e.contains("axis 5"), "{e}");
}

#[test]
fn truncated_or_foreign_files_are_refused_by_name() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    for (name, from) in [
        ("cut.mcap", "bag_mcap/bag_mcap.mcap"),
        ("cut.db3", "bag_sqlite3/bag_sqlite3.db3"),
        ("cut.npz", "demos.npz"),
    ] {
        let bytes = std::fs::read(fixtures().join(from)).unwrap_or_else(|e| panic!("{e}"));
        let p = dir.path().join(name);
        std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap_or_else(|e| panic!("{e}"));
        let e = read_recording(&p, None, &Mappings::default())
            .err()
            .map(message)
            .unwrap_or_default();
        assert!(e.contains(name), "{name}: {e}");
        std::fs::write(&p, b"").unwrap_or_else(|e| panic!("{e}"));
        assert!(
            read_recording(&p, None, &Mappings::default()).is_err(),
            "{name}: empty"
        );
    }
    let empty = dir.path().join("empty_bag");
    std::fs::create_dir(&empty).unwrap_or_else(|e| panic!("{e}"));
    let e = read_recording(&empty, None, &Mappings::default())
        .err()
        .map(message)
        .unwrap_or_default();
    assert!(e.contains("no .mcap or .db3"), "{e}");
}

#[test]
fn a_timestamp_that_goes_back_is_refused_naming_the_topic() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let db = dir.path().join("bag.db3");
    std::fs::copy(fixtures().join("bag_sqlite3/bag_sqlite3.db3"), &db)
        .unwrap_or_else(|e| panic!("{e}"));
    let conn = rusqlite::Connection::open(&db).unwrap_or_else(|e| panic!("{e}"));
    // The fifth /joy message (in file order) moves to before the fourth.
    conn.execute(
        "UPDATE messages SET timestamp = timestamp - 1000000000 WHERE id = (SELECT m.id FROM messages m JOIN topics t ON m.topic_id = t.id WHERE t.name = '/joy' ORDER BY m.id LIMIT 1 OFFSET 4)",
        [],
    )
    .unwrap_or_else(|e| panic!("{e}"));
    drop(conn);
    let e = read_recording(&db, None, &Mappings::default())
        .err()
        .map(message)
        .unwrap_or_default();
    assert!(
        e.contains("bag.db3") && e.contains("/joy") && e.contains("must not decrease"),
        "{e}"
    );
}

/// An array to write: name, shape, values.
type NamedArray = (&'static str, Vec<u64>, Vec<f64>);

#[test]
fn arrays_of_the_wrong_dtype_or_shape_are_refused_by_name() {
    use npyz::WriterBuilder;
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let write = |name: &str, arrays: &[NamedArray], int_state: bool| -> PathBuf {
        let p = dir.path().join(name);
        let mut npz = npyz::npz::NpzWriter::create(&p).unwrap_or_else(|e| panic!("{e}"));
        for (n, shape, v) in arrays {
            if int_state && *n == "state" {
                let mut w = npz
                    .array::<i64>(n, Default::default())
                    .unwrap_or_else(|e| panic!("{e}"))
                    .default_dtype()
                    .shape(shape)
                    .begin_nd()
                    .unwrap_or_else(|e| panic!("{e}"));
                w.extend(v.iter().map(|x| *x as i64))
                    .unwrap_or_else(|e| panic!("{e}"));
                w.finish().unwrap_or_else(|e| panic!("{e}"));
            } else {
                let mut w = npz
                    .array::<f64>(n, Default::default())
                    .unwrap_or_else(|e| panic!("{e}"))
                    .default_dtype()
                    .shape(shape)
                    .begin_nd()
                    .unwrap_or_else(|e| panic!("{e}"));
                w.extend(v.iter().copied())
                    .unwrap_or_else(|e| panic!("{e}"));
                w.finish().unwrap_or_else(|e| panic!("{e}"));
            }
        }
        p
    };
    let ok = |rows: u64, w: u64| vec![0.5; (rows * w) as usize];
    let cases: Vec<(&str, Vec<NamedArray>, bool, &str)> = vec![
        (
            "int.npz",
            vec![
                ("state", vec![4, 2], ok(4, 2)),
                ("input", vec![4, 1], ok(4, 1)),
                ("action", vec![4, 2], ok(4, 2)),
            ],
            true,
            "float32 or float64",
        ),
        (
            "rows.npz",
            vec![
                ("state", vec![4, 2], ok(4, 2)),
                ("input", vec![3, 1], ok(3, 1)),
                ("action", vec![4, 2], ok(4, 2)),
            ],
            false,
            "\"input\"",
        ),
        (
            "flat.npz",
            vec![
                ("state", vec![8], ok(8, 1)),
                ("input", vec![8, 1], ok(8, 1)),
                ("action", vec![8, 2], ok(8, 2)),
            ],
            false,
            "\"state\"",
        ),
        (
            "nan.npz",
            vec![
                ("state", vec![2, 2], vec![0.0, 1.0, f64::NAN, 0.0]),
                ("input", vec![2, 1], ok(2, 1)),
                ("action", vec![2, 2], ok(2, 2)),
            ],
            false,
            "row 1, column 0",
        ),
    ];
    for (name, arrays, int_state, says) in cases {
        let p = write(name, &arrays, int_state);
        let e = read_recording(&p, None, &Mappings::default())
            .err()
            .map(message)
            .unwrap_or_default();
        assert!(e.contains(name) && e.contains(says), "{name}: {e}");
    }
    // A well-formed one without an episode array is one episode.
    let p = write(
        "one.npz",
        &[
            ("state", vec![3, 2], ok(3, 2)),
            ("input", vec![3, 1], ok(3, 1)),
            ("action", vec![3, 2], ok(3, 2)),
        ],
        false,
    );
    let t = read(&p).transitions;
    assert_eq!((t.len(), t.trajectories().len()), (3, 1));
}

#[cfg(feature = "lerobot")]
#[test]
fn a_lerobot_dataset_that_disagrees_with_its_info_or_is_cut_short_is_refused() {
    let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
    let ds = dir.path().join("ds");
    copy_dir(&fixtures().join("lerobot_v3.0"), &ds);
    let info = ds.join("meta/info.json");
    let text = std::fs::read_to_string(&info).unwrap_or_else(|e| panic!("{e}"));
    let mut m = Mappings::default();
    m.lerobot.state = "observation.qpos".into();
    let e = read_recording(&ds, None, &m)
        .err()
        .map(message)
        .unwrap_or_default();
    assert!(
        e.contains("info.json") && e.contains("no feature \"observation.qpos\""),
        "{e}"
    );
    let wrong = text.replacen(
        "\"shape\": [\n                7\n            ]",
        "\"shape\": [\n                6\n            ]",
        1,
    );
    assert_ne!(wrong, text, "the edit applies");
    std::fs::write(&info, &wrong).unwrap_or_else(|e| panic!("{e}"));
    let e = read_recording(&ds, None, &Mappings::default())
        .err()
        .map(message)
        .unwrap_or_default();
    assert!(
        e.contains("observation.state") && e.contains("info.json says 6"),
        "{e}"
    );
    std::fs::write(&info, &text).unwrap_or_else(|e| panic!("{e}"));
    let data = ds.join("data/chunk-000/file-000.parquet");
    let bytes = std::fs::read(&data).unwrap_or_else(|e| panic!("{e}"));
    std::fs::write(&data, &bytes[..bytes.len() - 100]).unwrap_or_else(|e| panic!("{e}"));
    let e = read_recording(&ds, None, &Mappings::default())
        .err()
        .map(message)
        .unwrap_or_default();
    assert!(
        e.contains("file-000.parquet") && e.contains("parquet"),
        "{e}"
    );
    std::fs::write(&info, "{\"codebase_version\": \"v9\"").unwrap_or_else(|e| panic!("{e}"));
    let e = read_recording(&ds, None, &Mappings::default())
        .err()
        .map(message)
        .unwrap_or_default();
    assert!(e.contains("info.json"), "{e}");
}

// Without the feature, a LeRobot dataset is refused with the way to read it: the default
// build's test, crates/cteleop/tests/without_features.rs.

#[cfg(feature = "lerobot")]
#[test]
fn a_lerobot_action_can_be_the_next_state_minus_this_one() {
    let mut m = Mappings::default();
    m.lerobot.action_source = teleop_import::ActionSource::NextState;
    let got = read_recording(&fixtures().join("lerobot_v3.0"), None, &m)
        .unwrap_or_else(|e| panic!("{e}"))
        .transitions;
    let want = expected();
    // The last frame of each of the 3 episodes has no next.
    assert_eq!(got.len(), want.len() - 3);
    let mut j = 0;
    for i in 0..want.len() {
        if i + 1 == want.len() || want.ids(i + 1) != want.ids(i) {
            continue;
        }
        for (g, w) in got.action(j).iter().zip(want.action(i)) {
            // float32 states: their difference is the recorded one to f32 rounding.
            assert!((g - w).abs() < 1e-6, "row {i}: {g} vs {w}");
        }
        j += 1;
    }
}
