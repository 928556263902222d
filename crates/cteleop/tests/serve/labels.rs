//! The label page's saves (`POST /v1/ui/labels`, issue 27 items 2, 8 and 11) against a real
//! `cteleop serve`: concurrent saves each keep exactly their own rows, a save's memory is
//! bounded by its body, the labels folder has a quota, names that would not print as
//! themselves (or would run as spreadsheet formulas) are refused, and a refused save writes
//! nothing and names no server path.

use std::collections::{BTreeMap, BTreeSet};
use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Barrier};

use serde_json::{Value, json};

use crate::lab::{EXE, Lab};
use crate::support::{Spawned, TIMEOUT, http, http_json, spawn_serve};

const SAVE: &str = "/v1/ui/labels";

/// Request `r`'s `n` labels: every value is unique to the request and the label, so a row
/// that belongs to another request, or a garbled one, is told apart.
/// Requests `4 * round` to `4 * round + 3`, each the save `request(r)` says
/// (its server and body), sent at once from four threads; every one must be
/// saved. Their answers, by request.
fn saves_at_once(
    round: usize,
    request: impl Fn(usize) -> (std::net::SocketAddr, Value),
) -> Vec<(usize, Value)> {
    let barrier = Arc::new(Barrier::new(4));
    let threads: Vec<_> = (round * 4..round * 4 + 4)
        .map(|r| {
            let (addr, body) = request(r);
            let barrier = barrier.clone();
            std::thread::spawn(move || {
                barrier.wait();
                (r, http_json(addr, "POST", SAVE, &body))
            })
        })
        .collect();
    threads
        .into_iter()
        .map(|t| {
            let (r, (status, out)) = t.join().unwrap();
            assert_eq!(status, 200, "request {r}: {out}");
            (r, out)
        })
        .collect()
}

fn labels(r: usize, n: usize) -> Vec<Value> {
    (0..n)
        .map(|k| {
            json!({"group": format!("g{r}"), "traj": format!("{k}"), "t": r * 1000 + k,
                   "state": vec![r as f64 + k as f64 / 1000.0; 7],
                   "input": [r as f64 / 100.0, -(k as f64) / 100.0],
                   "action": vec![0.001 * r as f64; 7], "seconds": 1.0 + r as f64 + k as f64 / 8.0})
        })
        .collect()
}

/// Every file directly in `dir` with its contents.
fn snapshot(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let e = e.unwrap();
            (
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect()
}

/// Peak resident memory of the server process so far, KiB (`VmHWM`).
fn peak_kib(s: &Spawned) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{}/status", s.child.id())).unwrap();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.split_whitespace().next()?.parse().ok())
        .unwrap()
}

/// Checks that a saved CSV and its cost file hold exactly request `r`'s `n` labels.
fn assert_holds_request(saved: &Value, person: &str, r: usize, n: usize) {
    let csv = PathBuf::from(saved["csv"].as_str().unwrap());
    let table = teleop_data::Transitions::read_csv(&csv).unwrap();
    assert_eq!(table.len(), n, "{}", csv.display());
    let want = labels(r, n);
    for (k, w) in want.iter().enumerate() {
        assert_eq!(table.id(k, "user"), Some(person));
        assert_eq!(table.id(k, "group"), w["group"].as_str());
        assert_eq!(table.id(k, "traj"), w["traj"].as_str());
        assert_eq!(table.t(k), w["t"].as_u64().unwrap());
        let f = |v: &Value| -> Vec<f64> {
            v.as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect()
        };
        assert_eq!(table.state(k), f(&w["state"]).as_slice(), "{r}/{k}");
        assert_eq!(table.input(k), f(&w["input"]).as_slice(), "{r}/{k}");
        assert_eq!(table.action(k), f(&w["action"]).as_slice(), "{r}/{k}");
    }
    let cost = teleop_data::read_cost_file(Path::new(saved["cost"].as_str().unwrap())).unwrap();
    assert_eq!(cost.len(), n);
    for (k, (c, w)) in cost.iter().zip(&want).enumerate() {
        assert_eq!(c.person, person);
        assert_eq!(c.query, k as u64);
        assert_eq!(Some(c.group.as_str()), w["group"].as_str());
        assert_eq!(Some(c.traj.as_str()), w["traj"].as_str());
        assert_eq!(c.t, table.t(k));
        assert_eq!(Some(c.seconds), w["seconds"].as_f64());
    }
}

/// Item 2: 40 saves of one person, 4 at a time released together (so several fall in the
/// same millisecond), are all acknowledged; each CSV and its cost file hold exactly that
/// request's rows, and the summary has one header and one row per save.
#[test]
fn concurrent_saves_of_one_person_each_keep_exactly_their_own_rows() {
    let lab = Lab::new();
    let server = lab.serve(&[]);
    let addr = server.addr;
    let mut saved: Vec<(usize, Value)> = Vec::new();
    for round in 0..10 {
        saved.extend(saves_at_once(round, |r| {
            let body = json!({"person": "ann", "source": "rec.csv",
                              "labels": labels(r, 3 + r % 5)});
            (addr, body)
        }));
    }
    let files: BTreeSet<&str> = saved.iter().map(|s| s.1["csv"].as_str().unwrap()).collect();
    assert_eq!(files.len(), 40, "every save has its own file");
    for (r, out) in &saved {
        assert_eq!(out["queries"], 3 + r % 5);
        assert_holds_request(out, "ann", *r, 3 + r % 5);
    }
    let summary = std::fs::read_to_string(lab.path("labels/labeling-cost.csv")).unwrap();
    let mut rows = csv::Reader::from_reader(summary.as_bytes());
    assert_eq!(
        rows.headers().unwrap(),
        vec![
            "person",
            "file",
            "queries",
            "seconds",
            "seconds_per_query",
            "source"
        ]
    );
    let rows: Vec<csv::StringRecord> = rows.records().map(|r| r.unwrap()).collect();
    assert_eq!(rows.len(), 40, "{summary}");
    let named: BTreeSet<String> = rows.iter().map(|r| r[1].to_string()).collect();
    let saved_names: BTreeSet<String> = files
        .iter()
        .map(|f| {
            Path::new(f)
                .file_name()
                .unwrap()
                .to_string_lossy()
                .into_owned()
        })
        .collect();
    assert_eq!(named, saved_names, "one summary row per saved file");
    // The reader `cteleop reproduce --labels` uses reads every query back.
    let all = teleop_data::read_query_costs(&lab.path("labels")).unwrap();
    let want: usize = (0..40).map(|r| 3 + r % 5).sum();
    assert_eq!(all.len(), want);
    assert!(
        snapshot(&lab.path("labels"))
            .keys()
            .all(|n| !n.starts_with('.')),
        "no temporary file is left"
    );
}

/// Item 2 across processes: two servers (each its own database) sharing one labels folder
/// take its lock in turn: every save is kept whole and the summary has one header.
#[test]
fn two_servers_sharing_a_labels_folder_keep_every_save_whole() {
    let lab = Lab::new();
    let first = lab.serve(&[]);
    let mut args = lab.args();
    let db = args.iter().position(|a| a == "--db").unwrap() + 1;
    args[db] = lab.path("second.db").into();
    let refs: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_os_str()).collect();
    let second = spawn_serve(EXE, &refs).unwrap();
    let addrs = [first.addr, second.addr];
    let mut saved = Vec::new();
    for round in 0..5 {
        saved.extend(saves_at_once(round, |r| {
            (
                addrs[r % 2],
                json!({"person": "ann", "labels": labels(r, 2 + r % 3)}),
            )
        }));
    }
    for (r, out) in &saved {
        assert_holds_request(out, "ann", *r, 2 + r % 3);
    }
    let summary = std::fs::read_to_string(lab.path("labels/labeling-cost.csv")).unwrap();
    assert_eq!(summary.matches("person,file,").count(), 1, "{summary}");
    assert_eq!(summary.lines().count(), 21, "{summary}");
}

/// A label page save of about `bytes` bytes: many small labels, the shape that costs a
/// parser the most memory per body byte.
fn big_body(bytes: usize) -> (String, usize) {
    let mut body = String::with_capacity(bytes + 256);
    body.push_str(r#"{"person":"big","labels":["#);
    let mut n = 0;
    while body.len() + 200 < bytes {
        if n > 0 {
            body.push(',');
        }
        body.push_str(&format!(
            r#"{{"group":"g","traj":"0","t":{n},"state":[0.1,0,0,0,0,0,0.2],"input":[0.5,-0.5],"action":[0,0,0,0,0,0,1],"seconds":1}}"#
        ));
        n += 1;
    }
    body.push_str(r#"],"source":"big.csv"}"#);
    (body, n)
}

/// Item 8: a 16 MiB save raises the server's peak memory by at most twice its body, and
/// six at once by at most twice their bodies.
#[test]
fn a_large_save_costs_the_server_at_most_twice_its_body_in_memory() {
    let lab = Lab::new();
    let server = lab.serve(&[]);
    // Warm up the runtime and the save path with a small save.
    let (st, out) = http_json(
        server.addr,
        "POST",
        SAVE,
        &json!({"person": "warm", "labels": labels(0, 2)}),
    );
    assert_eq!(st, 200, "{out}");
    let (body, n) = big_body(16 * 1024 * 1024 - 4096);
    let before = peak_kib(&server);
    let (st, text) = http(server.addr, "POST", SAVE, &body, &[]);
    assert_eq!(st, 200, "{}", &text[..text.len().min(300)]);
    let after = peak_kib(&server);
    let out: Value = serde_json::from_str(&text).unwrap();
    assert_eq!(out["queries"], n);
    let body_kib = body.len() as u64 / 1024;
    eprintln!(
        "one save of {body_kib} KiB ({n} labels): peak {before} -> {after} KiB (+{})",
        after - before
    );
    assert!(
        after - before <= 2 * body_kib,
        "peak rose {} KiB for a {body_kib} KiB body",
        after - before
    );
    let table = teleop_data::Transitions::read_csv(out["csv"].as_str().unwrap()).unwrap();
    assert_eq!(table.len(), n);

    let addr = server.addr;
    let body = Arc::new(body);
    let threads: Vec<_> = (0..6)
        .map(|_| {
            let body = body.clone();
            std::thread::spawn(move || http(addr, "POST", SAVE, &body, &[]).0)
        })
        .collect();
    for t in threads {
        assert_eq!(t.join().unwrap(), 200);
    }
    let six = peak_kib(&server);
    eprintln!(
        "six saves at once: peak {after} -> {six} KiB (+{})",
        six - after
    );
    assert!(
        six - before <= 2 * 6 * body_kib,
        "peak rose {} KiB for six {body_kib} KiB bodies",
        six - before
    );
}

/// Item 8: a save that would take the labels folder over `--labels-quota` is refused with
/// `labels_quota` and writes nothing; one that fits is still taken; a body over the
/// route's limit is refused with a JSON error.
#[test]
fn a_save_over_the_labels_quota_is_refused_and_writes_nothing() {
    let lab = Lab::new();
    let server = lab.serve(&["--labels-quota", "6000"]);
    let small = json!({"person": "ann", "source": "rec.csv", "labels": labels(1, 3)});
    let (st, out) = http_json(server.addr, "POST", SAVE, &small);
    assert_eq!(st, 200, "{out}");
    let before = snapshot(&lab.path("labels"));
    let used: usize = before.values().map(Vec::len).sum();
    assert!(used < 6000, "{used}");
    let big = json!({"person": "ann", "source": "rec.csv", "labels": labels(2, 200)});
    let (st, e) = http_json(server.addr, "POST", SAVE, &big);
    assert_eq!((st, e["code"].as_str()), (507, Some("labels_quota")), "{e}");
    let message = e["message"].as_str().unwrap();
    assert!(message.contains("6000"), "{message}");
    assert!(
        !message.contains(lab.path("labels").to_str().unwrap()),
        "{message}"
    );
    assert_eq!(
        snapshot(&lab.path("labels")),
        before,
        "a refused save writes nothing"
    );
    let (st, out) = http_json(server.addr, "POST", SAVE, &small);
    assert_eq!(st, 200, "a save that fits is still taken: {out}");

    // A body declared over the route's 16 MiB is refused before it is read.
    let mut s = TcpStream::connect(server.addr).unwrap();
    s.set_read_timeout(Some(TIMEOUT)).unwrap();
    write!(
        s,
        "POST {SAVE} HTTP/1.1\r\nHost: {}\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n{{",
        server.addr,
        16 * 1024 * 1024 + 1
    )
    .unwrap();
    let mut reply = Vec::new();
    let _ = s.read_to_end(&mut reply);
    let reply = String::from_utf8_lossy(&reply);
    let (head, text) = reply.split_once("\r\n\r\n").unwrap_or((&reply, ""));
    let e: Value = serde_json::from_str(text).unwrap_or(Value::Null);
    assert!(head.starts_with("HTTP/1.1 413"), "{reply}");
    assert_eq!(e["code"].as_str(), Some("body_too_large"), "{reply}");
    assert_eq!(
        snapshot(&lab.path("labels")).len(),
        before.len() + 2,
        "one more save"
    );

    // The quota must be a positive number of bytes (checked before the database is opened).
    let err = lab
        .try_serve(&["--labels-quota", "0"])
        .err()
        .expect("a zero quota is refused");
    assert!(err.contains("quota"), "{err}");
}

/// Item 11: `person`, `group`, `traj` and `source` values that a spreadsheet runs as a
/// formula, or that hold invisible or bidirectional characters, are refused
/// (`invalid_labels`, never "invalid server setting") and nothing is written; names that
/// print as themselves are kept as they are.
#[test]
fn formula_and_invisible_label_values_are_refused_and_nothing_is_written() {
    let lab = Lab::new();
    let server = lab.serve(&[]);
    let dir = lab.path("labels");
    let hostile = [
        "=HYPERLINK(\"http://evil.invalid\",\"x\")",
        "+1+1",
        "@SUM(A1)",
        "-cmd",
        "alice\u{200b}",
        "ali\u{202e}ce",
        "\u{feff}x",
        "a\u{2028}b",
        "a\u{a0}b",
        "a\tb",
    ];
    for bad in hostile {
        for field in ["group", "traj", "source"] {
            let mut label = labels(0, 1).remove(0);
            let mut body = json!({"person": "ann", "source": "rec.csv"});
            if field == "source" {
                body["source"] = json!(bad);
            } else {
                label[field] = json!(bad);
            }
            // The second label is the bad one for group and traj: a refusal part-way
            // through the labels writes nothing either.
            let mut list = labels(0, 1);
            list.push(label);
            body["labels"] = json!(list);
            let (st, e) = http_json(server.addr, "POST", SAVE, &body);
            assert_eq!(
                (st, e["code"].as_str()),
                (400, Some("invalid_labels")),
                "{field} {bad:?}: {e}"
            );
            let message = e["message"].as_str().unwrap();
            assert!(message.contains(field), "{message}");
            assert!(!message.contains("server setting"), "{message}");
        }
        let body = json!({"person": bad, "labels": labels(0, 1)});
        let (st, e) = http_json(server.addr, "POST", SAVE, &body);
        assert_eq!(
            (st, e["code"].as_str()),
            (400, Some("invalid_labels")),
            "person {bad:?}: {e}"
        );
    }
    // An empty (or missing) group or trajectory would write a CSV its reader refuses.
    let refused = |list: &[Value]| {
        let (st, e) = http_json(
            server.addr,
            "POST",
            SAVE,
            &json!({"person": "ann", "labels": list}),
        );
        assert_eq!(
            (st, e["code"].as_str()),
            (400, Some("invalid_labels")),
            "{e}"
        );
    };
    for field in ["group", "traj"] {
        let mut list = labels(0, 2);
        list[1][field] = json!("");
        refused(&list);
        list[1].as_object_mut().unwrap().remove(field);
        refused(&list);
    }
    assert!(snapshot(&dir).is_empty(), "{:?}", snapshot(&dir).keys());
    // Names that print as themselves and negative numbers are kept as they are; the source
    // may be left out.
    let mut kept = labels(0, 2);
    kept[0]["group"] = json!("Zoë, \"left\" hand");
    kept[0]["traj"] = json!("-1");
    kept[1]["group"] = json!("李雷");
    let body = json!({"person": "-2", "labels": kept});
    let (st, out) = http_json(server.addr, "POST", SAVE, &body);
    assert_eq!(st, 200, "{out}");
    let table = teleop_data::Transitions::read_csv(out["csv"].as_str().unwrap()).unwrap();
    assert_eq!(table.id(0, "group"), Some("Zoë, \"left\" hand"));
    assert_eq!(table.id(0, "traj"), Some("-1"));
    assert_eq!(table.id(1, "group"), Some("李雷"));
}

/// Issue 28 item 6: a save that fails on the server's side answers a generic `internal`
/// error: neither the labels folder's path nor the operating system's message reaches the
/// client.
#[test]
fn a_failed_save_names_no_server_path() {
    let lab = Lab::new();
    // The labels "folder" is a regular file: every save fails to write.
    let blocked = lab.path("labels");
    std::fs::remove_dir(&blocked).unwrap();
    std::fs::write(&blocked, "x").unwrap();
    let server = lab.serve(&[]);
    let body = json!({"person": "ann", "labels": labels(0, 2)});
    let (st, text) = http(server.addr, "POST", SAVE, &body.to_string(), &[]);
    let e: Value = serde_json::from_str(&text).unwrap_or(Value::Null);
    assert_eq!((st, e["code"].as_str()), (500, Some("internal")), "{text}");
    assert!(!text.contains(blocked.to_str().unwrap()), "{text}");
    assert!(!text.contains("labels"), "{text}");
    assert_eq!(std::fs::read(&blocked).unwrap(), b"x");
}
