//! Connections under abuse (issue 27): clients that send and never read, a server paused
//! while a message waits, every refusal as the documented JSON, and names that do not print
//! as themselves. Each on a real `cteleop serve` on loopback, bounded in time.

use std::io::Write;
use std::net::TcpStream;
use std::time::{Duration, Instant};

use serde_json::{Value, json};
use tungstenite::Message;

use crate::lab::Lab;
use crate::support::{self, Spawned, http, http_json, read_response, recv, sample, ws};

fn open(s: &Spawned, lab: &Lab, user: &str) -> i64 {
    let (st, v) = http_json(
        s.addr,
        "POST",
        "/v1/sessions",
        &json!({"user": user, "model": lab.model(), "beta": 0.05}),
    );
    assert_eq!(st, 200, "{v}");
    v["session"].as_i64().unwrap()
}

/// Whether a new WebSocket on session `id` is accepted and answers a decide.
fn a_new_websocket_works(s: &Spawned, id: i64) -> bool {
    let Ok(mut w) = ws(s.addr, &format!("/v1/sessions/{id}/stream")) else {
        return false;
    };
    let (state, input, _) = sample(0);
    support::send(
        &mut w,
        &json!({"type": "decide", "state": state, "input": input}),
    )
    .is_ok_and(|v| v["type"] == "decision")
}

/// A WebSocket client that sends decides as fast as it can and never reads a
/// reply; once its writes block it keeps the connection open, unread, until
/// `stop` is dropped.
fn flood_without_reading(
    addr: std::net::SocketAddr,
    id: i64,
    stop: std::sync::mpsc::Receiver<()>,
) -> std::thread::JoinHandle<()> {
    let mut w = ws(addr, &format!("/v1/sessions/{id}/stream")).unwrap();
    w.get_mut()
        .set_write_timeout(Some(Duration::from_secs(1)))
        .unwrap();
    let (state, input, _) = sample(1);
    let decide = json!({"type": "decide", "state": state, "input": input}).to_string();
    std::thread::spawn(move || {
        let started = Instant::now();
        while started.elapsed() < Duration::from_secs(30) {
            if w.send(Message::text(decide.clone())).is_err() {
                break;
            }
        }
        // Hold the socket, reading nothing, until the test is done.
        let _ = stop.recv_timeout(Duration::from_secs(30));
        drop(w);
    })
}

/// Item 4: a WebSocket client that sends but never reads used to hold its
/// connection slot (and its session) for ever; the send timeout drops it.
#[test]
fn a_websocket_client_that_never_reads_loses_its_slot() {
    let lab = Lab::new();
    let s = lab.serve(&[
        "--max-connections",
        "2",
        "--idle-timeout",
        "2",
        "--send-timeout",
        "2",
    ]);
    let id = open(&s, &lab, "ann");
    let (stop, stopped) = (std::sync::mpsc::channel(), std::sync::mpsc::channel());
    let floods = [
        flood_without_reading(s.addr, id, stop.1),
        flood_without_reading(s.addr, id, stopped.1),
    ];
    // Both slots are taken while the floods run, then freed by the send timeout.
    let started = Instant::now();
    let mut freed = false;
    while started.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(500));
        if a_new_websocket_works(&s, id) {
            freed = true;
            break;
        }
    }
    drop((stop.0, stopped.0));
    assert!(
        freed,
        "no WebSocket slot came free within 20 s of two clients that never read"
    );
    for f in floods {
        f.join().unwrap();
    }
}

/// Item 5: HTTP clients that pipeline GETs of a large file and never read
/// used to keep their connections past every timeout, locking `/v1/health`
/// out; the send timeout ends them.
#[test]
fn http_clients_that_pipeline_and_never_read_are_dropped() {
    let lab = Lab::new();
    let s = lab.serve(&["--max-connections", "2", "--send-timeout", "2"]);
    let request = format!(
        "GET /ui/vendor/three/three.core.min.js HTTP/1.1\r\nHost: {}\r\n\r\n",
        s.addr
    );
    let hogs: Vec<TcpStream> = (0..2)
        .map(|_| {
            let mut c = TcpStream::connect(s.addr).unwrap();
            c.set_write_timeout(Some(Duration::from_secs(2))).unwrap();
            // Enough pipelined requests to fill both sides' socket buffers.
            for _ in 0..200 {
                if c.write_all(request.as_bytes()).is_err() {
                    break;
                }
            }
            c
        })
        .collect();
    let started = Instant::now();
    let mut healthy = false;
    while started.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(500));
        let ok = std::panic::catch_unwind(|| http(s.addr, "GET", "/v1/health", "", &[]).0);
        if ok.is_ok_and(|status| status == 200) {
            healthy = true;
            break;
        }
    }
    assert!(healthy, "/v1/health did not answer within 20 s");
    drop(hogs);
}

fn pause(s: &Spawned, signal: &str) {
    let ok = std::process::Command::new("kill")
        .args([signal, &s.child.id().to_string()])
        .status()
        .unwrap()
        .success();
    assert!(ok, "kill {signal}");
}

/// Item 9: a feedback sent just before the server was paused (a suspended
/// laptop or VM) is answered after it resumes, not closed as "idle timeout",
/// on every connection and every time.
#[test]
fn a_message_that_waited_through_a_pause_is_answered() {
    let lab = Lab::new();
    let s = lab.serve(&["--idle-timeout", "1"]);
    let mut clients: Vec<support::Ws> = (0..6)
        .map(|k| {
            let id = open(&s, &lab, &format!("user{k}"));
            ws(s.addr, &format!("/v1/sessions/{id}/stream")).unwrap()
        })
        .collect();
    for round in 0..3u64 {
        let (state, input, action) = sample(round);
        for c in &mut clients {
            let d = support::send(
                c,
                &json!({"type": "decide", "state": state, "input": input}),
            )
            .unwrap();
            assert_eq!(d["type"], "decision", "{d}");
        }
        for c in &mut clients {
            c.send(Message::text(
                json!({"type": "feedback", "seq": round, "action": action}).to_string(),
            ))
            .unwrap();
        }
        pause(&s, "-STOP");
        std::thread::sleep(Duration::from_millis(2500));
        pause(&s, "-CONT");
        for (k, c) in clients.iter_mut().enumerate() {
            let step = recv(c).unwrap_or_else(|e| panic!("round {round}, client {k}: {e}"));
            assert_eq!(step["type"], "step", "round {round}, client {k}: {step}");
        }
    }
}

/// The status and the parsed JSON body of a raw request (`Null` if not JSON).
fn raw(s: &Spawned, request: &str) -> (u16, Value, String) {
    let mut c = TcpStream::connect(s.addr).unwrap();
    c.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
    c.write_all(request.as_bytes()).unwrap();
    let (status, head, body) = read_response(&mut c);
    (
        status,
        serde_json::from_str(&body).unwrap_or(Value::Null),
        head.to_ascii_lowercase(),
    )
}

/// Item 12: refusals the framework writes before a handler runs are the
/// documented JSON error too, not text/plain.
#[test]
fn every_refusal_is_the_documented_json_error() {
    let lab = Lab::new();
    let s = lab.serve(&[]);
    let host = s.addr;
    let get =
        |path: &str| format!("GET {path} HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n");
    let big = "x".repeat(70 * 1024);
    let requests = [
        (
            "an id beyond i64",
            get("/v1/sessions/99999999999999999999"),
            400,
        ),
        (
            "a stream without the upgrade headers",
            get("/v1/sessions/1/stream"),
            0,
        ),
        (
            "a trajectory without its path",
            get("/v1/ui/trajectory"),
            400,
        ),
        (
            "a body over 64 KiB",
            format!(
                "POST /v1/sessions HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n{big}",
                big.len()
            ),
            413,
        ),
        (
            "a method a route does not have",
            format!("DELETE /v1/health HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n"),
            405,
        ),
    ];
    for (what, request, status) in requests {
        let (got, body, head) = raw(&s, &request);
        assert!(got >= 400, "{what}: status {got}");
        if status != 0 {
            assert_eq!(got, status, "{what}");
        }
        assert!(
            head.contains("content-type: application/json"),
            "{what}: {head}"
        );
        assert_eq!(body["type"], "error", "{what}: {body}");
        assert!(
            body["code"].as_str().is_some_and(|c| !c.is_empty()),
            "{what}: {body}"
        );
        assert!(
            body["message"].as_str().is_some_and(|m| !m.is_empty()),
            "{what}: {body}"
        );
    }
}

/// Item 12: binary WebSocket frames count against the message rate like text.
#[test]
fn binary_frames_count_against_the_message_rate() {
    let lab = Lab::new();
    let s = lab.serve(&["--max-rate", "1"]);
    let id = open(&s, &lab, "ann");
    let mut w = ws(s.addr, &format!("/v1/sessions/{id}/stream")).unwrap();
    // The burst (1000 by default) and more, as fast as possible.
    let n = 1100;
    for _ in 0..n {
        w.send(Message::binary(vec![0u8; 8])).unwrap();
    }
    let codes: Vec<String> = (0..n)
        .map(|_| {
            recv(&mut w).unwrap()["code"]
                .as_str()
                .unwrap_or("")
                .to_string()
        })
        .collect();
    let limited = codes.iter().filter(|c| *c == "rate_limited").count();
    assert!(
        limited >= 90,
        "{limited} of {n} binary frames were rate limited"
    );
}

/// Item 12: the `Bearer` scheme's name is case-insensitive.
#[test]
fn the_bearer_scheme_is_read_in_any_case() {
    let lab = Lab::new();
    let token = "0123456789abcdef-token";
    let s = lab.serve(&["--token", token]);
    for scheme in ["Bearer", "bearer", "BEARER"] {
        let auth = format!("{scheme} {token}");
        let (st, body) = http(
            s.addr,
            "GET",
            "/v1/sessions",
            "",
            &[("Authorization", &auth)],
        );
        assert_eq!(st, 200, "{scheme}: {body}");
    }
    let (st, _) = http(
        s.addr,
        "GET",
        "/v1/sessions",
        "",
        &[("Authorization", "Bearer wrong-token-0000")],
    );
    assert_eq!(st, 401);
}

/// Item 11: user names with invisible, bidirectional or formula characters are
/// refused, and nothing is created.
#[test]
fn user_names_that_do_not_print_as_themselves_are_refused() {
    let lab = Lab::new();
    let s = lab.serve(&[]);
    for user in [
        "alice\u{200b}",
        "ali\u{202e}ce",
        "\u{feff}alice",
        "a\u{2028}b",
        "=HYPERLINK(\"http://x\")",
    ] {
        let (st, v) = http_json(
            s.addr,
            "POST",
            "/v1/sessions",
            &json!({"user": user, "model": lab.model()}),
        );
        assert_eq!(
            (st, v["code"].as_str()),
            (400, Some("invalid_user")),
            "{user:?}: {v}"
        );
    }
    let (_, list) = http_json(s.addr, "GET", "/v1/sessions", &Value::Null);
    assert_eq!(list, json!([]), "nothing was created");
    open(&s, &lab, "alice");
}
