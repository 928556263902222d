//! The store under `cteleop serve` (issue 27): every f64 comes back bit for
//! bit, the WAL stays under its cap, one writer per database file whatever
//! path names it, another program's database is left as it was, and a long
//! session's snapshot does not stall the others.

use std::ffi::OsString;
use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use serde_json::{Value, json};
use tungstenite::Message;

use crate::lab::{EXE, Lab};
use crate::support::{self, Spawned, Ws, http, http_json, recv, sample, spawn_serve, ws};

/// `cteleop serve` on the lab's folders with the database at `db`.
fn serve_db(lab: &Lab, db: &Path, extra: &[&str]) -> Result<Spawned, String> {
    let mut args: Vec<OsString> = vec!["--db".into(), db.into()];
    for (flag, rel) in [
        ("--models", "models"),
        ("--data", "data"),
        ("--labels", "labels"),
    ] {
        args.push(flag.into());
        args.push(lab.path(rel).into());
    }
    args.extend(extra.iter().map(OsString::from));
    let refs: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_os_str()).collect();
    spawn_serve(EXE, &refs)
}

fn post(addr: SocketAddr, path: &str, body: &Value) -> Value {
    let (status, v) = http_json(addr, "POST", path, body);
    assert_eq!(status, 200, "POST {path}: {v}");
    v
}

/// The raw body of `GET path` (its text, so that a `-0.0` that came back
/// `0.0` shows; JSON values compare `-0.0 == 0.0`).
fn get_text(addr: SocketAddr, path: &str) -> (u16, String) {
    http(addr, "GET", path, "", &[])
}

/// Issue 27 item 1, on a real server: a client session whose intended
/// action is `-0.0` where its mean is `0.0` has lambda `-0.0`; it reopens
/// after a restart and after an eviction (`--max-sessions 1`), bit for bit.
#[test]
fn a_negative_zero_session_resumes_after_a_restart_and_an_eviction() {
    let lab = Lab::new();
    let db = lab.path("live.db");
    let open = json!({"user": "z", "predictor": "client", "action_dim": 1});
    let (id, before) = {
        let s = serve_db(&lab, &db, &["--max-sessions", "1"]).unwrap();
        let id = post(s.addr, "/v1/sessions", &open)["session"]
            .as_i64()
            .unwrap();
        for _ in 0..30 {
            let lmu = json!({"lower": [-1.0], "mean": [0.0], "upper": [1.0]});
            post(s.addr, &format!("/v1/sessions/{id}/decide"), &lmu);
            let step = post(
                s.addr,
                &format!("/v1/sessions/{id}/feedback"),
                &json!({"action": [-0.0]}),
            );
            assert_eq!(step["type"], "step", "{step}");
        }
        let (st, state) = get_text(s.addr, &format!("/v1/sessions/{id}/state"));
        assert_eq!(st, 200, "{state}");
        assert!(
            state.contains("-0.0"),
            "the case this test is about: {state}"
        );
        (id, state)
    };
    let s = serve_db(&lab, &db, &["--max-sessions", "1"]).unwrap();
    let (st, after) = get_text(s.addr, &format!("/v1/sessions/{id}/state"));
    assert_eq!((st, &after), (200, &before), "after a restart");
    // Another user takes the only slot; the first is evicted and reopened.
    let other = json!({"user": "y", "predictor": "client", "action_dim": 1});
    post(s.addr, "/v1/sessions", &other);
    let (st, again) = get_text(s.addr, &format!("/v1/sessions/{id}/state"));
    assert_eq!((st, &again), (200, &before), "after an eviction");
    assert_eq!(post(s.addr, "/v1/sessions", &open)["steps"], 30);
}

/// `steps` decide + feedback pairs of the `sample` drive on `w`, sent in
/// windows of `window` steps before their replies are read (pipelined; the
/// server answers in order).
fn pipeline(w: &mut Ws, first: u64, steps: u64, window: u64) {
    let mut k = first;
    while k < first + steps {
        let end = (k + window).min(first + steps);
        for j in k..end {
            let (s, u, a) = sample(j);
            w.send(Message::text(
                json!({"type": "decide", "state": s, "input": u}).to_string(),
            ))
            .unwrap();
            w.send(Message::text(
                json!({"type": "feedback", "t": j, "action": a}).to_string(),
            ))
            .unwrap();
        }
        for j in k..end {
            let d = recv(w).unwrap();
            assert_eq!(
                (d["type"].as_str(), d["t"].as_u64()),
                (Some("decision"), Some(j)),
                "{d}"
            );
            let f = recv(w).unwrap();
            assert_eq!(
                (f["type"].as_str(), f["t"].as_u64()),
                (Some("step"), Some(j)),
                "{f}"
            );
        }
        k = end;
    }
}

/// Issue 27 item 3: thousands of pipelined steps with a 2 MiB cap; the WAL
/// file, sampled every millisecond, never passes it (it grew about 8 KiB a
/// step without end before).
#[test]
fn the_wal_stays_under_its_cap_through_thousands_of_pipelined_steps() {
    const CAP: u64 = 2 << 20;
    const STEPS: u64 = 6000;
    let lab = Lab::new();
    let cap = CAP.to_string();
    let s = lab.serve(&["--max-wal-bytes", &cap, "--max-rate", "1000000"]);
    let info = post(
        s.addr,
        "/v1/sessions",
        &json!({"user": "w", "model": lab.model(), "method": "acqr"}),
    );
    let id = info["session"].as_i64().unwrap();
    let wal = lab.path("live.db-wal");
    let peak = Arc::new(AtomicU64::new(0));
    let done = Arc::new(AtomicBool::new(false));
    let sampler = {
        let (peak, done) = (peak.clone(), done.clone());
        std::thread::spawn(move || {
            while !done.load(Ordering::Relaxed) {
                let size = std::fs::metadata(&wal).map_or(0, |m| m.len());
                peak.fetch_max(size, Ordering::Relaxed);
                std::thread::sleep(Duration::from_millis(1));
            }
        })
    };
    let mut w = ws(s.addr, &format!("/v1/sessions/{id}/stream")).unwrap();
    pipeline(&mut w, 0, STEPS, 100);
    // Long enough for two passive checkpoints, which alone never emptied it.
    std::thread::sleep(Duration::from_millis(1100));
    done.store(true, Ordering::Relaxed);
    sampler.join().unwrap();
    let peak = peak.load(Ordering::Relaxed);
    eprintln!("WAL peak {peak} bytes over {STEPS} pipelined steps, cap {CAP}");
    assert!(peak > 0, "the WAL was sampled");
    assert!(
        peak <= CAP,
        "the WAL reached {peak} bytes, over its cap of {CAP}"
    );
    let state = http_json(s.addr, "GET", &format!("/v1/sessions/{id}"), &Value::Null).1;
    assert_eq!(state["steps"].as_u64(), Some(STEPS));
}

/// Issue 27 item 7: a second server on the same file through a symlink or a
/// hard link is refused; so is a store opened in this process.
#[test]
fn a_second_server_through_a_symlink_or_a_hard_link_is_refused() {
    let lab = Lab::new();
    let db = lab.path("live.db");
    let first = lab.serve(&[]);
    let sym = lab.path("sym.db");
    std::os::unix::fs::symlink(&db, &sym).unwrap();
    let hard = lab.path("hard.db");
    std::fs::hard_link(&db, &hard).unwrap();
    for other in [&sym, &hard] {
        let err = serve_db(&lab, other, &[])
            .err()
            .unwrap_or_else(|| panic!("a second server on {} started", other.display()));
        assert!(err.contains("in use by another writer"), "{err}");
        assert!(matches!(
            teleop_store::Store::open(other, teleop_store::Durability::Normal),
            Err(teleop_store::Error::DatabaseInUse { .. })
        ));
    }
    assert_eq!(
        http_json(first.addr, "GET", "/v1/health", &Value::Null).0,
        200,
        "the first server serves on"
    );
    drop(first);
    // Free again once the first is gone, by any of its names.
    drop(serve_db(&lab, &hard, &[]).unwrap());
}

/// Every file in `dir` with its bytes.
fn folder(dir: &Path) -> Vec<(OsString, Vec<u8>)> {
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            let bytes = if e.file_type().unwrap().is_file() {
                std::fs::read(e.path()).unwrap()
            } else {
                Vec::new()
            };
            (e.file_name(), bytes)
        })
        .collect();
    v.sort();
    v
}

/// Issue 27 item 10: another program's rollback-journal database, and one
/// of a newer schema, are refused with a clear error and left exactly as
/// they were: bytes, journal mode, and no `-wal`, `-shm` or lock file beside.
#[test]
fn a_foreign_or_newer_database_is_refused_and_left_as_it_was() {
    let lab = Lab::new();
    let foreign = lab.path("data/foreign.db");
    let newer = lab.path("data/newer.db");
    {
        let conn = rusqlite::Connection::open(&foreign).unwrap();
        conn.execute_batch(
            "CREATE TABLE people (name TEXT, born INTEGER); INSERT INTO people VALUES ('ada', 1815);",
        )
        .unwrap();
        // This store's tables, from a version to come, in rollback mode.
        drop(teleop_server::Store::open(&newer, teleop_server::Durability::Normal).unwrap());
        let conn = rusqlite::Connection::open(&newer).unwrap();
        let mode: String = conn
            .query_row("PRAGMA journal_mode = DELETE", [], |r| r.get(0))
            .unwrap();
        assert_eq!(mode, "delete");
        conn.execute_batch("PRAGMA user_version = 99;").unwrap();
    }
    let before = folder(&lab.path("data"));
    for (db, what) in [
        (&foreign, "not a cteleop database"),
        (&newer, "schema version 99"),
    ] {
        let err = serve_db(&lab, db, &[])
            .err()
            .unwrap_or_else(|| panic!("a server started on {}", db.display()));
        assert!(
            err.contains(what) && err.contains("left unchanged"),
            "{err}"
        );
    }
    assert_eq!(
        folder(&lab.path("data")),
        before,
        "files and bytes unchanged"
    );
    for db in [&foreign, &newer] {
        let mode: String = rusqlite::Connection::open(db)
            .unwrap()
            .query_row("PRAGMA journal_mode", [], |r| r.get(0))
            .unwrap();
        assert_eq!(mode, "delete", "{}", db.display());
    }
}

/// One paced round trip on `w` (decide, then feedback of step `k` of the
/// `sample` drive), its duration.
fn round_trip(w: &mut Ws, k: u64) -> Duration {
    let (s, u, a) = sample(k);
    let t = Instant::now();
    crate::support::send(w, &json!({"type": "decide", "state": s, "input": u})).unwrap();
    let f = crate::support::send(w, &json!({"type": "feedback", "t": k, "action": a})).unwrap();
    assert_eq!(f["type"], "step", "{f}");
    t.elapsed()
}

/// Issue 27 item 6: a 300 000-step acqr session (every score kept) is
/// snapshotted in the server while another session streams at 1 kHz; the
/// other session's round trips do not wait for it (they waited the whole
/// snapshot, about 80 ms, when it was made under the store's lock).
#[test]
fn a_long_sessions_snapshot_does_not_stall_another_sessions_stream() {
    const STEPS: u64 = 300_000;
    let lab = Lab::new();
    let db = lab.path("live.db");
    let client = json!({"user": "big", "predictor": "client", "action_dim": 1});
    // The long session, logged without a snapshot, so that its first step
    // in the server makes one of the whole state.
    let big = support::unsnapshotted_session(&db, "big", STEPS);
    let server = lab.serve(&["--max-rate", "1000000"]);
    let a = server.addr;
    assert_eq!(
        post(a, "/v1/sessions", &client)["session"].as_i64(),
        Some(big)
    );
    let other = post(
        a,
        "/v1/sessions",
        &json!({"user": "live", "model": lab.model(), "method": "pid"}),
    );
    let mut w = ws(
        a,
        &format!("/v1/sessions/{}/stream", other["session"]).replace('"', ""),
    )
    .unwrap();
    // The other session streams at 1 kHz meanwhile, its round trips timed.
    let streaming = Arc::new(AtomicBool::new(true));
    let flag = streaming.clone();
    let stream = std::thread::spawn(move || {
        let begin = Instant::now();
        let mut times = Vec::new();
        let mut k = 0u64;
        while flag.load(Ordering::Relaxed) {
            let started = begin.elapsed();
            times.push((started, round_trip(&mut w, k)));
            k += 1;
            let due = Duration::from_millis(k);
            if let Some(wait) = due.checked_sub(begin.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        (begin, times)
    });
    std::thread::sleep(Duration::from_millis(300));
    let mut b = ws(a, &format!("/v1/sessions/{big}/stream")).unwrap();
    let lmu = json!({"type": "decide", "lower": [-0.5], "mean": [0.0], "upper": [0.5]});
    crate::support::send(&mut b, &lmu).unwrap();
    let started = Instant::now();
    let f = crate::support::send(&mut b, &json!({"type": "feedback", "action": [0.1]})).unwrap();
    let snapshot = started.elapsed();
    assert_eq!(f["type"], "step", "{f}");
    std::thread::sleep(Duration::from_millis(300));
    streaming.store(false, Ordering::Relaxed);
    let (begin, times) = stream.join().unwrap();
    let (from, to) = (started - begin, started - begin + snapshot);
    let during: Vec<Duration> = times
        .iter()
        .filter(|(t, d)| *t + *d > from && *t < to)
        .map(|x| x.1)
        .collect();
    let worst = during.iter().max().copied().unwrap_or_default();
    let mut all: Vec<Duration> = times.iter().map(|x| x.1).collect();
    all.sort();
    let p99 = all[all.len() * 99 / 100];
    eprintln!(
        "the long session's snapshot step took {snapshot:?}; the other session's {} round trips meanwhile: worst {worst:?}; p99 of all {} {p99:?}",
        during.len(),
        all.len()
    );
    assert!(
        snapshot > Duration::from_millis(20),
        "the step made a large snapshot"
    );
    assert!(!during.is_empty());
    assert!(
        worst < snapshot / 3,
        "the other session waited {worst:?} while the long one's snapshot took {snapshot:?}"
    );
}
