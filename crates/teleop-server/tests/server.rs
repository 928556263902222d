//! End-to-end tests of the live system: the store's bit-identical resume,
//! session recording, and the HTTP + WebSocket server on 127.0.0.1.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use conformal::MethodKind as Method;
use serde_json::{Value, json};
use teleop_model::{ControllerConfig, QuantileController};
use teleop_server::{Durability, Error, ModelHandle, ServeConfig, ServedPredictor, Session, Store};
use teleop_session::SessionSettings;
use tungstenite::Message;

/// A tiny randomly initialised 7-DoF controller saved under `dir`.
fn model(dir: &Path, seed: u64) -> PathBuf {
    let path = dir.join(format!("controller-{seed}.safetensors"));
    QuantileController::init(ControllerConfig::PAPER_7DOF, seed)
        .unwrap()
        .save(&path)
        .unwrap();
    path
}

use support::sample;

fn bits(x: f64) -> u64 {
    if x.is_nan() {
        f64::NAN.to_bits()
    } else {
        x.to_bits()
    }
}

// ---------------------------------------------------------------- store

#[test]
fn resumed_sessions_continue_bit_identically_for_every_method() {
    let dir = tempfile::tempdir().unwrap();
    let handle = ModelHandle::load(&model(dir.path(), 1)).unwrap();
    let db = dir.path().join("sessions.db");
    for (i, method) in Method::ALL.into_iter().enumerate() {
        let user = format!("user-{i}");
        let settings = SessionSettings::new()
            .method(method.spec())
            .check()
            .unwrap();
        let (id, mut live) = {
            let mut store = Store::open(&db, Durability::Normal)
                .unwrap()
                .with_snapshot_every(300);
            let (id, mut s) = store
                .open_session(&user, &handle, settings.clone())
                .unwrap();
            // 700 steps: two snapshots (300, 600) and 100 logged steps after.
            for k in 0..700 {
                let (st, u, a) = sample(k);
                s.decide(&st, &u).unwrap();
                s.feedback(&a).unwrap();
                store.commit_step(id, &s).unwrap();
            }
            (id, s)
        }; // the store is closed here, as by a restart
        let mut store = Store::open(&db, Durability::Normal).unwrap();
        let mut resumed = store.resume(id, &handle).unwrap();
        assert_eq!(resumed.steps(), 700);
        assert_eq!(
            resumed.calibrator().state(),
            live.calibrator().state(),
            "{method}: resumed state differs"
        );
        for k in 700..1000 {
            let (st, u, a) = sample(k);
            let d1 = live.decide(&st, &u).unwrap();
            let (lo1, hi1) = (d1.lower.to_vec(), d1.upper.to_vec());
            let d2 = resumed.decide(&st, &u).unwrap();
            assert!(lo1.iter().zip(d2.lower).all(|(a, b)| bits(*a) == bits(*b)));
            assert!(hi1.iter().zip(d2.upper).all(|(a, b)| bits(*a) == bits(*b)));
            let (s1, s2) = (live.feedback(&a).unwrap(), resumed.feedback(&a).unwrap());
            assert_eq!(
                (s1.err, bits(s1.alpha), bits(s1.lambda), bits(s1.score)),
                (s2.err, bits(s2.alpha), bits(s2.lambda), bits(s2.score)),
                "{method} step {k}"
            );
        }
        assert_eq!(resumed.calibrator().state(), live.calibrator().state());
        // Opening by user again resumes, with the same id.
        let (again, s) = store.open_session(&user, &handle, settings).unwrap();
        assert_eq!((again, s.steps()), (id, 700));
    }
}

#[test]
fn settings_and_model_changes_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = model(dir.path(), 2);
    let handle = ModelHandle::load(&path).unwrap();
    let mut store = Store::open(&dir.path().join("db"), Durability::Full).unwrap();
    let acqr = SessionSettings::new().check().unwrap();
    store.open_session("bob", &handle, acqr.clone()).unwrap();
    let pid = SessionSettings::new()
        .method(Method::Pid.spec())
        .check()
        .unwrap();
    assert!(matches!(
        store.open_session("bob", &handle, pid),
        Err(Error::SettingsConflict {
            field: "method",
            ..
        })
    ));
    // beta only sets the flag: it may change.
    let beta = SessionSettings::new().beta(0.7).check().unwrap();
    let (id, s) = store.open_session("bob", &handle, beta.clone()).unwrap();
    assert_eq!(s.settings().beta(), 0.7);
    assert_eq!(store.info(id).unwrap().settings, beta);
    assert!(matches!(
        store.open_session("", &handle, acqr),
        Err(Error::InvalidUser { .. })
    ));
    // New weights at the same path: the old calibration does not apply.
    QuantileController::init(ControllerConfig::PAPER_7DOF, 99)
        .unwrap()
        .save(&path)
        .unwrap();
    let changed = ModelHandle::load(&path).unwrap();
    assert!(matches!(
        store.open_session("bob", &changed, beta),
        Err(Error::ModelChanged { .. })
    ));
}

#[test]
fn a_session_is_recorded_as_a_transitions_csv() {
    let dir = tempfile::tempdir().unwrap();
    let handle = ModelHandle::load(&model(dir.path(), 3)).unwrap();
    let mut store = Store::open(&dir.path().join("db"), Durability::Normal).unwrap();
    let settings = SessionSettings::new()
        .method(Method::PersistentPid.spec())
        .check()
        .unwrap();
    let (id, mut s) = store.open_session("carol", &handle, settings).unwrap();
    for k in 0..40 {
        let (st, u, a) = sample(k);
        s.decide(&st, &u).unwrap();
        s.feedback(&a).unwrap();
        store.commit_step(id, &s).unwrap();
    }
    // A decision without feedback is not part of the record.
    s.decide(&sample(40).0, &sample(40).1).unwrap();
    let csv = dir.path().join("carol.csv");
    store.write_transitions(id, &csv).unwrap();
    let t = teleop_data::Transitions::read_csv(&csv).unwrap();
    assert_eq!(t.len(), 40);
    assert_eq!((t.dims().state, t.dims().input, t.dims().action), (7, 2, 7));
    assert_eq!(t.id(5, "user"), Some("carol"));
    for k in [0usize, 17, 39] {
        let (st, u, a) = sample(k as u64);
        assert_eq!(t.t(k), k as u64);
        assert_eq!(
            (t.state(k), t.input(k), t.action(k)),
            (&st[..], &u[..], &a[..])
        );
    }
}

// ---------------------------------------------------------------- server

mod support;
use support::{InProcess, Ws, in_process, ws};

fn start(config: ServeConfig) -> InProcess {
    in_process(config)
}

fn config(dir: &Path) -> ServeConfig {
    ServeConfig {
        db: dir.join("server.db"),
        models: vec![dir.to_path_buf()],
        data: vec![dir.to_path_buf()],
        labels: dir.join("labels"),
        ..ServeConfig::default()
    }
}

/// One request, with the access token when given.
fn http(
    addr: SocketAddr,
    method: &str,
    path: &str,
    body: &str,
    auth: Option<&str>,
) -> (u16, String) {
    let bearer = auth.map(|t| format!("Bearer {t}"));
    let headers: Vec<(&str, &str)> = bearer
        .iter()
        .map(|b| ("Authorization", b.as_str()))
        .collect();
    support::http(addr, method, path, body, &headers)
}

fn http_json(addr: SocketAddr, method: &str, path: &str, body: Value) -> (u16, Value) {
    support::http_json(addr, method, path, &body)
}

fn send(ws: &mut Ws, msg: Value) -> Value {
    support::send(ws, &msg).unwrap()
}

fn recv(ws: &mut Ws) -> Value {
    support::recv(ws).unwrap()
}

fn f64s(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap_or(f64::INFINITY))
        .collect()
}

fn open(addr: SocketAddr, user: &str, model: &Path, method: &str) -> (u16, Value) {
    http_json(
        addr,
        "POST",
        "/v1/sessions",
        json!({"user": user, "model": model, "method": method, "beta": 0.05}),
    )
}

#[test]
fn http_and_websocket_drive_a_session_like_the_library() {
    let dir = tempfile::tempdir().unwrap();
    let path = model(dir.path(), 4);
    let server = start(config(dir.path()));
    let addr = server.addr;

    let (status, health) = http_json(addr, "GET", "/v1/health", Value::Null);
    assert_eq!((status, health["status"].as_str()), (200, Some("ok")));

    let (status, info) = open(addr, "dana", &path, "acqr");
    assert_eq!(status, 200, "{info}");
    let id = info["session"].as_i64().unwrap();
    assert_eq!(
        (info["steps"].as_u64(), info["action_dim"].as_u64()),
        (Some(0), Some(7))
    );

    // The same steps through an in-process session, for comparison.
    let net = Arc::new(teleop_model::AnyController::from(
        QuantileController::load(&path).unwrap(),
    ));
    let settings = SessionSettings::new().beta(0.05).check().unwrap();
    let mut reference = Session::new(ServedPredictor::Model(net), settings).unwrap();

    // Step 0 over plain HTTP.
    let (st, u, a) = sample(0);
    let (status, d) = http_json(
        addr,
        "POST",
        &format!("/v1/sessions/{id}/decide"),
        json!({"state": st, "input": u}),
    );
    assert_eq!(status, 200, "{d}");
    let r = reference.decide(&st, &u).unwrap();
    assert_eq!(f64s(&d["action"]), r.action);
    assert_eq!(
        d["flagged"],
        json!(true),
        "a fresh ACQR interval is unbounded"
    );
    assert_eq!(d["lower"][0], Value::Null, "-inf is sent as null");
    let (status, step) = http_json(
        addr,
        "POST",
        &format!("/v1/sessions/{id}/feedback"),
        json!({"action": a, "t": 0}),
    );
    assert_eq!(status, 200, "{step}");
    assert_eq!(step["steps"].as_u64(), Some(1));
    reference.feedback(&a).unwrap();

    // Steps 1..300 over the WebSocket, replies in order.
    let mut w = ws(addr, &format!("/v1/sessions/{id}/stream")).unwrap();
    for k in 1..300u64 {
        let (st, u, a) = sample(k);
        let d = send(
            &mut w,
            json!({"type": "decide", "seq": 2 * k, "state": st, "input": u}),
        );
        assert_eq!(
            (d["type"].as_str(), d["seq"].as_u64(), d["t"].as_u64()),
            (Some("decision"), Some(2 * k), Some(k))
        );
        let r = reference.decide(&st, &u).unwrap();
        assert_eq!(f64s(&d["action"]), r.action, "step {k}");
        if r.lower[0].is_finite() {
            assert_eq!(f64s(&d["lower"]), r.lower, "step {k}");
            assert_eq!(f64s(&d["upper"]), r.upper, "step {k}");
            assert_eq!(d["uncertainty"].as_f64(), Some(r.uncertainty));
        }
        assert_eq!(d["flagged"].as_bool(), Some(r.flagged));
        let s = send(
            &mut w,
            json!({"type": "feedback", "seq": 2 * k + 1, "t": k, "action": a}),
        );
        assert_eq!(
            (s["type"].as_str(), s["seq"].as_u64(), s["t"].as_u64()),
            (Some("step"), Some(2 * k + 1), Some(k))
        );
        let rs = reference.feedback(&a).unwrap();
        assert_eq!(s["err"].as_bool(), Some(rs.err));
        assert_eq!(s["score"].as_f64(), Some(rs.score));
        assert_eq!(s["alpha"].as_f64(), Some(rs.alpha));
    }
    w.close(None).unwrap();

    let (status, state) = http_json(
        addr,
        "GET",
        &format!("/v1/sessions/{id}/state"),
        Value::Null,
    );
    assert_eq!(status, 200);
    assert_eq!(state["steps"].as_u64(), Some(300));
    let expected = serde_json::to_value(reference.calibrator().state()).unwrap();
    assert_eq!(
        state["calibrator"], expected,
        "server calibrator = library calibrator"
    );

    let (status, csv) = http(
        addr,
        "GET",
        &format!("/v1/sessions/{id}/transitions.csv"),
        "",
        None,
    );
    assert_eq!(status, 200);
    let t = teleop_data::Transitions::from_reader("live.csv", csv.as_bytes()).unwrap();
    assert_eq!(t.len(), 300);
    assert_eq!(t.action(299), &sample(299).2[..]);

    // Opening again returns the same session; another method is refused.
    let (_, again) = open(addr, "dana", &path, "acqr");
    assert_eq!(
        (again["session"].as_i64(), again["steps"].as_u64()),
        (Some(id), Some(300))
    );
    let (status, e) = open(addr, "dana", &path, "pid");
    assert_eq!(
        (status, e["code"].as_str()),
        (409, Some("settings_conflict"))
    );
    let (_, list) = http_json(addr, "GET", "/v1/sessions", Value::Null);
    assert_eq!(list.as_array().map(Vec::len), Some(1));
}

#[test]
fn malformed_messages_get_error_replies_and_the_session_survives() {
    let dir = tempfile::tempdir().unwrap();
    let path = model(dir.path(), 5);
    let server = start(ServeConfig {
        max_body_bytes: 4096,
        max_message_bytes: 4096,
        ..config(dir.path())
    });
    let addr = server.addr;
    let (_, info) = open(addr, "erin", &path, "persistent-acqr");
    let id = info["session"].as_i64().unwrap();
    let stream = format!("/v1/sessions/{id}/stream");
    let mut w = ws(addr, &stream).unwrap();
    let (st, u, a) = sample(0);
    let code = |v: &Value| v["code"].as_str().map(str::to_owned);

    let bad: Vec<(String, &str)> = vec![
        ("not json".into(), "bad_request"),
        (
            r#"{"type":"decide","seq":7,"state":[NaN],"input":[0,0]}"#.into(),
            "bad_request",
        ),
        (json!({"type": "bogus"}).to_string(), "bad_request"),
        // A missing input is an empty one (a client predictor may send none).
        (
            json!({"type": "decide", "state": st}).to_string(),
            "dimension_mismatch",
        ),
        (
            json!({"type": "decide", "state": [1.0, 2.0], "input": u}).to_string(),
            "dimension_mismatch",
        ),
        (
            json!({"type": "decide", "state": st, "input": ["x", 1]}).to_string(),
            "bad_request",
        ),
        (
            json!({"type": "feedback", "action": a}).to_string(),
            "no_pending_decision",
        ),
        (
            r#"{"type":"decide","state":[1e999,0,0,0,0,0,0],"input":[0,0]}"#.into(),
            "bad_request",
        ),
    ];
    for (msg, expected) in &bad {
        w.send(Message::text(msg.clone())).unwrap();
        let r = recv(&mut w);
        assert_eq!(r["type"].as_str(), Some("error"), "{msg} -> {r}");
        assert_eq!(code(&r).as_deref(), Some(*expected), "{msg} -> {r}");
    }
    // The seq of a malformed message is echoed when it can be read.
    w.send(Message::text(
        r#"{"type":"decide","seq":41,"state":"oops"}"#,
    ))
    .unwrap();
    assert_eq!(recv(&mut w)["seq"].as_u64(), Some(41));
    w.send(Message::binary(vec![1u8, 2, 3])).unwrap();
    assert_eq!(code(&recv(&mut w)).as_deref(), Some("bad_request"));

    // A good step still works; a rejected feedback keeps the decision pending.
    let d = send(&mut w, json!({"type": "decide", "state": st, "input": u}));
    assert_eq!(d["t"].as_u64(), Some(0));
    let e = send(&mut w, json!({"type": "feedback", "action": [0.0, 1.0]}));
    assert_eq!(code(&e).as_deref(), Some("dimension_mismatch"));
    let e = send(&mut w, json!({"type": "feedback", "t": 5, "action": a}));
    assert_eq!(code(&e).as_deref(), Some("stale_feedback"));
    let s = send(&mut w, json!({"type": "feedback", "t": 0, "action": a}));
    assert_eq!(
        (s["type"].as_str(), s["steps"].as_u64()),
        (Some("step"), Some(1))
    );

    // An oversized message closes that connection only.
    let big = json!({"type": "decide", "state": vec![0.0; 2000], "input": u}).to_string();
    assert!(big.len() > 4096);
    let _ = w.send(Message::text(big));
    let closed = loop {
        match w.read() {
            Ok(Message::Close(_)) | Err(_) => break true,
            Ok(_) => {}
        }
    };
    assert!(closed);
    let mut w = ws(addr, &stream).unwrap();
    let d = send(&mut w, json!({"type": "decide", "state": st, "input": u}));
    assert_eq!(
        d["t"].as_u64(),
        Some(1),
        "nothing was lost or double-counted"
    );

    // HTTP: malformed and oversized bodies, unknown sessions and routes.
    let (status, body) = http(
        addr,
        "POST",
        &format!("/v1/sessions/{id}/decide"),
        "{",
        None,
    );
    assert_eq!(status, 400);
    assert_eq!(
        serde_json::from_str::<Value>(&body).unwrap()["code"],
        "bad_request"
    );
    let (status, _) = http(
        addr,
        "POST",
        &format!("/v1/sessions/{id}/decide"),
        &"x".repeat(5000),
        None,
    );
    assert_eq!(status, 413);
    let (status, e) = http_json(
        addr,
        "POST",
        "/v1/sessions/999/decide",
        json!({"state": st, "input": u}),
    );
    assert_eq!((status, e["code"].as_str()), (404, Some("not_found")));
    let (status, _) = http_json(addr, "GET", "/v1/nope", Value::Null);
    assert_eq!(status, 404);
    let (status, e) = http_json(
        addr,
        "POST",
        "/v1/sessions",
        json!({"user": "x", "model": dir.path().join("missing")}),
    );
    assert_eq!((status, e["code"].as_str()), (404, Some("file_not_found")));
    let (status, e) = open(addr, "x", &path, "ensemble");
    assert_eq!((status, e["code"].as_str()), (400, Some("unknown_method")));
    let (status, _) = http_json(addr, "GET", "/v1/health", Value::Null);
    assert_eq!(status, 200, "the server is still up");
}

#[test]
fn the_message_rate_of_a_connection_is_bounded() {
    let dir = tempfile::tempdir().unwrap();
    let path = model(dir.path(), 6);
    let server = start(ServeConfig {
        max_messages_per_second: 20.0,
        message_burst: 10.0,
        ..config(dir.path())
    });
    let (_, info) = open(server.addr, "fay", &path, "pid");
    let id = info["session"].as_i64().unwrap();
    let mut w = ws(server.addr, &format!("/v1/sessions/{id}/stream")).unwrap();
    let (st, u, _) = sample(0);
    for seq in 0..30u64 {
        w.send(Message::text(
            json!({"type": "decide", "seq": seq, "state": st, "input": u}).to_string(),
        ))
        .unwrap();
    }
    let replies: Vec<Value> = (0..30).map(|_| recv(&mut w)).collect();
    let seqs: Vec<u64> = replies.iter().map(|r| r["seq"].as_u64().unwrap()).collect();
    assert_eq!(seqs, (0..30).collect::<Vec<_>>(), "replies in order");
    let limited = replies
        .iter()
        .filter(|r| r["code"] == "rate_limited")
        .count();
    assert!((15..=20).contains(&limited), "{limited} of 30 limited");
    assert_eq!(replies[0]["type"], "decision");
}

#[test]
fn the_access_token_is_checked_on_every_request() {
    let dir = tempfile::tempdir().unwrap();
    let path = model(dir.path(), 7);
    let token = "s3cret-token-0123456789";
    let server = start(ServeConfig {
        token: Some(token.into()),
        ..config(dir.path())
    });
    let addr = server.addr;
    assert_eq!(http(addr, "GET", "/v1/health", "", None).0, 401);
    assert_eq!(
        http(
            addr,
            "GET",
            "/v1/health",
            "",
            Some("wrong-token-0123456789")
        )
        .0,
        401
    );
    assert_eq!(http(addr, "GET", "/v1/health", "", Some(token)).0, 200);
    assert_eq!(
        http(addr, "GET", &format!("/v1/health?token={token}"), "", None).0,
        200
    );
    let body = json!({"user": "gus", "model": path}).to_string();
    assert_eq!(http(addr, "POST", "/v1/sessions", &body, None).0, 401);
    let (status, text) = http(addr, "POST", "/v1/sessions", &body, Some(token));
    assert_eq!(status, 200, "{text}");
    let id = serde_json::from_str::<Value>(&text).unwrap()["session"]
        .as_i64()
        .unwrap();
    assert!(
        ws(addr, &format!("/v1/sessions/{id}/stream")).is_err(),
        "no token, no stream"
    );
    let mut w = ws(addr, &format!("/v1/sessions/{id}/stream?token={token}")).unwrap();
    let (st, u, _) = sample(0);
    assert_eq!(
        send(&mut w, json!({"type": "decide", "state": st, "input": u}))["type"],
        "decision"
    );

    // A non-loopback address needs --allow-remote and a token.
    let remote = ServeConfig {
        addr: "0.0.0.0:0".parse().unwrap(),
        ..config(dir.path())
    };
    assert!(matches!(
        remote.clone().check(),
        Err(Error::RemoteNotAllowed { .. })
    ));
    let allowed = ServeConfig {
        allow_remote: true,
        ..remote
    };
    assert!(matches!(
        allowed.clone().check(),
        Err(Error::TokenRequired { .. })
    ));
    assert!(
        ServeConfig {
            token: Some(token.into()),
            ..allowed
        }
        .check()
        .is_ok()
    );
}

#[test]
fn concurrent_sessions_and_reopenings_do_not_interfere() {
    let dir = tempfile::tempdir().unwrap();
    let path = model(dir.path(), 8);
    let server = start(config(dir.path()));
    let addr = server.addr;
    let ids: Vec<i64> = (0..8)
        .map(|i| {
            open(addr, &format!("u{i}"), &path, "persistent-dtaci").1["session"]
                .as_i64()
                .unwrap()
        })
        .collect();
    let drivers: Vec<_> = ids
        .iter()
        .map(|&id| {
            std::thread::spawn(move || {
                let mut w = ws(addr, &format!("/v1/sessions/{id}/stream")).unwrap();
                for k in 0..150u64 {
                    let (st, u, a) = sample(k);
                    let d = send(&mut w, json!({"type": "decide", "state": st, "input": u}));
                    assert_eq!(d["t"].as_u64(), Some(k), "{d}");
                    let s = send(&mut w, json!({"type": "feedback", "t": k, "action": a}));
                    assert_eq!(s["steps"].as_u64(), Some(k + 1), "{s}");
                }
            })
        })
        .collect();
    // Meanwhile: reopen the same sessions (changing beta) and read their state.
    let path2 = path.clone();
    let reopener = std::thread::spawn(move || {
        for r in 0..40 {
            let i = r % 8;
            let body = json!({"user": format!("u{i}"), "model": path2, "beta": 0.01 * f64::from(r as u32 + 1)});
            let (status, v) = http_json(addr, "POST", "/v1/sessions", body);
            assert_eq!(status, 200, "{v}");
        }
    });
    for d in drivers {
        d.join().unwrap();
    }
    reopener.join().unwrap();
    // Every session holds exactly its own 150 steps, computed as in-process.
    let net = Arc::new(teleop_model::AnyController::from(
        QuantileController::load(&path).unwrap(),
    ));
    let settings = SessionSettings::new()
        .method(Method::PersistentDtaci.spec())
        .check()
        .unwrap();
    let mut reference = Session::new(ServedPredictor::Model(net), settings).unwrap();
    for k in 0..150 {
        let (st, u, a) = sample(k);
        reference.decide(&st, &u).unwrap();
        reference.feedback(&a).unwrap();
    }
    let expected = serde_json::to_value(reference.calibrator().state()).unwrap();
    for id in ids {
        let (_, state) = http_json(
            addr,
            "GET",
            &format!("/v1/sessions/{id}/state"),
            Value::Null,
        );
        assert_eq!(state["steps"].as_u64(), Some(150));
        assert_eq!(state["calibrator"], expected, "session {id}");
    }
}

#[test]
fn a_pytorch_checkpoint_serves_the_same_decisions_as_its_safetensors_copy() {
    // The authors' GridWorld controller as they saved it (torch.save of a state_dict) and
    // its safetensors copy, both from tests/fixtures/paper-data.
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/fixtures/paper-data/models/2d_nav_latent_prefs_acqr");
    let dir = tempfile::tempdir().unwrap();
    for f in ["epoch_final.pt", "epoch_final.safetensors"] {
        std::fs::copy(fixtures.join(f), dir.path().join(f)).unwrap();
    }
    let server = start(config(dir.path()));
    let mut replies = Vec::new();
    for (user, f) in [("pt", "epoch_final.pt"), ("st", "epoch_final.safetensors")] {
        let (st, info) = open(server.addr, user, &dir.path().join(f), "acqr");
        assert_eq!(st, 200, "{f}: {info}");
        let id = info["session"].as_i64().unwrap();
        let mut out = Vec::new();
        for k in 0..30 {
            let x = f64::from(k % 24);
            let (st, d) = http_json(
                server.addr,
                "POST",
                &format!("/v1/sessions/{id}/decide"),
                json!({"state": [x, 12.0], "input": [1.0]}),
            );
            assert_eq!(st, 200, "{d}");
            out.push(d["action"].clone());
            let (st, a) = http_json(
                server.addr,
                "POST",
                &format!("/v1/sessions/{id}/feedback"),
                json!({"action": [1.0, 0.0]}),
            );
            assert_eq!(st, 200, "{a}");
        }
        replies.push(out);
    }
    assert_eq!(replies[0], replies[1], "the same weights, bit for bit");
    // A file that is not a checkpoint is refused without its contents echoed.
    std::fs::write(dir.path().join("broken.pt"), b"secret text, not a zip").unwrap();
    let (st, err) = open(server.addr, "x", &dir.path().join("broken.pt"), "acqr");
    assert_eq!(st, 422, "{err}");
    assert!(!err.to_string().contains("secret"), "{err}");
}

#[test]
fn a_client_predictor_session_calibrates_the_clients_own_predictions() {
    let dir = tempfile::tempdir().unwrap();
    // The client's controller, running in the client's own process.
    let net = QuantileController::init(ControllerConfig::PAPER_7DOF, 9).unwrap();
    let settings = SessionSettings::new()
        .method(Method::Pid.spec())
        .beta(0.05)
        .check()
        .unwrap();
    let mut reference = Session::new(
        ServedPredictor::Model(Arc::new(net.clone().into())),
        settings,
    )
    .unwrap();
    let predict = |k: u64| {
        let (s, u, a) = sample(k);
        let p = net.predict(&s, &u).unwrap();
        let f = |v: &[f32]| v.iter().map(|x| f64::from(*x)).collect::<Vec<f64>>();
        (s, u, a, f(p.lower()), f(p.mean()), f(p.upper()))
    };
    let open_client = |addr, body: Value| http_json(addr, "POST", "/v1/sessions", body);
    let request = json!({"user": "remote", "predictor": "client", "action_dim": 7,
                         "state_dim": 7, "input_dim": 2, "method": "pid", "beta": 0.05});
    let id;
    {
        let server = start(config(dir.path()));
        let addr = server.addr;
        // Wrong requests are refused before any session exists.
        for (body, why) in [
            (json!({"user": "x", "predictor": "client"}), "no action_dim"),
            (
                json!({"user": "x", "predictor": "client", "action_dim": 0}),
                "action_dim 0",
            ),
            (
                json!({"user": "x", "predictor": "client", "action_dim": 5000}),
                "too wide",
            ),
            (
                json!({"user": "x", "predictor": "client", "action_dim": 7, "model": "m.safetensors"}),
                "and a model",
            ),
            (
                json!({"user": "x", "action_dim": 7, "model": "m.safetensors"}),
                "widths for a model",
            ),
        ] {
            let (st, err) = open_client(addr, body);
            assert_eq!(st, 422, "{why}: {err}");
        }
        let (st, info) = open_client(addr, request.clone());
        assert_eq!(st, 200, "{info}");
        assert_eq!(info["predictor"], "client");
        assert_eq!(info["model"], "client:7x2x7");
        assert_eq!(info["action_dim"], 7);
        id = info["session"].as_i64().unwrap();
        let decide =
            |body: Value| http_json(addr, "POST", &format!("/v1/sessions/{id}/decide"), body);
        for k in 0..10 {
            let (s, u, a, lower, mean, upper) = predict(k);
            // A decide without the prediction, or a malformed one, changes nothing.
            let (st, e) = decide(json!({"state": s, "input": u}));
            assert_eq!(
                (st, e["code"].as_str()),
                (422, Some("invalid_request")),
                "{e}"
            );
            let mut huge = mean.clone();
            huge[3] = 1e39; // beyond f32
            let (st, e) = decide(
                json!({"state": s, "input": u, "lower": lower, "mean": huge, "upper": upper}),
            );
            assert_eq!((st, e["code"].as_str()), (422, Some("non_finite")), "{e}");
            let (st, e) = decide(
                json!({"state": s, "input": u, "lower": &lower[..6], "mean": mean, "upper": upper}),
            );
            assert_eq!(
                (st, e["code"].as_str()),
                (422, Some("dimension_mismatch")),
                "{e}"
            );
            let (st, d) = decide(
                json!({"state": s, "input": u, "lower": lower, "mean": mean, "upper": upper}),
            );
            assert_eq!(st, 200, "{d}");
            let r = reference.decide(&s, &u).unwrap();
            assert_eq!(f64s(&d["action"]), r.action, "step {k}");
            assert_eq!(d["flagged"].as_bool(), Some(r.flagged));
            let (st, step) = http_json(
                addr,
                "POST",
                &format!("/v1/sessions/{id}/feedback"),
                json!({"action": a}),
            );
            assert_eq!(st, 200, "{step}");
            reference.feedback(&a).unwrap();
        }
        // The WebSocket takes the same messages.
        let mut w = ws(addr, &format!("/v1/sessions/{id}/stream")).unwrap();
        for k in 10..20 {
            let (s, u, a, lower, mean, upper) = predict(k);
            let d = send(
                &mut w,
                json!({"type": "decide", "state": s, "input": u, "lower": lower, "mean": mean, "upper": upper}),
            );
            let r = reference.decide(&s, &u).unwrap();
            assert_eq!(f64s(&d["action"]), r.action, "step {k}");
            let st = send(&mut w, json!({"type": "feedback", "action": a}));
            assert_eq!(st["type"], "step", "{st}");
            reference.feedback(&a).unwrap();
        }
        w.close(None).unwrap();
        // The log exports like any session's.
        let (st, csv) = http(
            addr,
            "GET",
            &format!("/v1/sessions/{id}/transitions.csv"),
            "",
            None,
        );
        assert_eq!(st, 200);
        assert_eq!(csv.lines().count(), 21, "a header and 20 steps");
    }
    // After a restart the session resumes from the database, bit for bit.
    let server = start(config(dir.path()));
    let (st, info) = open_client(server.addr, request);
    assert_eq!(
        (st, info["session"].as_i64(), info["steps"].as_u64()),
        (200, Some(id), Some(20))
    );
    let (_, state) = http_json(
        server.addr,
        "GET",
        &format!("/v1/sessions/{id}/state"),
        Value::Null,
    );
    assert_eq!(
        state["calibrator"],
        serde_json::to_value(reference.calibrator().state()).unwrap()
    );
    let (s, u, _, lower, mean, upper) = predict(20);
    let (st, d) = http_json(
        server.addr,
        "POST",
        &format!("/v1/sessions/{id}/decide"),
        json!({"state": s, "input": u, "lower": lower, "mean": mean, "upper": upper}),
    );
    assert_eq!(st, 200, "{d}");
    assert_eq!(f64s(&d["action"]), reference.decide(&s, &u).unwrap().action);
    // A session whose controller predicts refuses a client's prediction.
    let file = model(dir.path(), 3);
    let (st, info) = open(server.addr, "local", &file, "pid");
    assert_eq!(st, 200, "{info}");
    assert_eq!(info["predictor"], "quantile");
    let local = info["session"].as_i64().unwrap();
    let (st, e) = http_json(
        server.addr,
        "POST",
        &format!("/v1/sessions/{local}/decide"),
        json!({"state": s, "input": u, "lower": lower, "mean": mean, "upper": upper}),
    );
    assert_eq!(
        (st, e["code"].as_str()),
        (422, Some("invalid_request")),
        "{e}"
    );
}

/// Decisions of `n` steps of a served session on `file`, and the same steps
/// through an in-process session on the controller loaded from the file.
fn served_and_in_process(
    addr: SocketAddr,
    user: &str,
    file: &Path,
    n: usize,
) -> (Value, Vec<Value>, Vec<Value>) {
    let (st, info) = open(addr, user, file, "acqr");
    assert_eq!(st, 200, "{}: {info}", file.display());
    let id = info["session"].as_i64().unwrap();
    let net = Arc::new(teleop_model::AnyController::load(file).unwrap());
    let settings = SessionSettings::new()
        .beta(0.05)
        .check()
        .unwrap()
        .for_kind(teleop_model::Predictor::kind(&*net))
        .unwrap();
    let mut reference = Session::new(ServedPredictor::Model(net), settings).unwrap();
    let dims = reference.dims();
    let (mut served, mut local) = (Vec::new(), Vec::new());
    for k in 0..n {
        let state: Vec<f64> = (0..dims.state)
            .map(|j| 0.1 * (k + j) as f64 % 1.3)
            .collect();
        let input: Vec<f64> = (0..dims.input)
            .map(|j| if (k + j) % 2 == 0 { 0.5 } else { -0.3 })
            .collect();
        let truth: Vec<f64> = (0..dims.action).map(|j| 0.01 * (j as f64 - 3.0)).collect();
        let (st, d) = http_json(
            addr,
            "POST",
            &format!("/v1/sessions/{id}/decide"),
            json!({"state": state, "input": input}),
        );
        assert_eq!(st, 200, "{d}");
        served.push(d["action"].clone());
        let mine = reference.decide(&state, &input).unwrap();
        local.push(json!(mine.action));
        let (st, a) = http_json(
            addr,
            "POST",
            &format!("/v1/sessions/{id}/feedback"),
            json!({"action": truth}),
        );
        assert_eq!(st, 200, "{a}");
        reference.feedback(&truth).unwrap();
    }
    (info, served, local)
}

#[test]
fn chain_mlps_and_point_predictors_are_served_and_listed() {
    use teleop_model::{Activation, ChainController, Linear, OutputLayout};
    let dir = tempfile::tempdir().unwrap();
    let lin = |o: usize, i: usize| {
        let w = (0..o * i)
            .map(|k| ((k * 37) % 11) as f32 / 11.0 - 0.5)
            .collect();
        Linear::try_new(o, i, w, vec![0.05; o]).unwrap()
    };
    let q = dir.path().join("mine.safetensors");
    ChainController::try_new(
        &q,
        vec![lin(16, 9), lin(21, 16)],
        vec![Activation::Relu, Activation::Identity],
        7,
        2,
        OutputLayout::Quantile,
    )
    .unwrap()
    .save(&q)
    .unwrap();
    let p = dir.path().join("point.safetensors");
    ChainController::try_new(
        &p,
        vec![lin(7, 9)],
        vec![Activation::Identity],
        7,
        2,
        OutputLayout::Point,
    )
    .unwrap()
    .save(&p)
    .unwrap();
    let server = start(config(dir.path()));
    let (info, served, local) = served_and_in_process(server.addr, "q", &q, 20);
    assert_eq!(
        (info["engine"].as_str(), info["predictor"].as_str()),
        (Some("chain"), Some("quantile")),
        "{info}"
    );
    assert_eq!(served, local, "served as in-process");
    let (info, served, local) = served_and_in_process(server.addr, "p", &p, 20);
    assert_eq!(info["predictor"], "point", "{info}");
    assert_eq!(
        info["settings"]["method"]["score"], "Additive",
        "a point predictor is calibrated additively: {info}"
    );
    assert_eq!(served, local);
    let (st, catalog) = http_json(server.addr, "GET", "/v1/ui/catalog", Value::Null);
    assert_eq!(st, 200, "{catalog}");
    let engines: Vec<(String, String)> = catalog["models"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| {
            (
                m["name"].as_str().unwrap().to_string(),
                m["engine"].as_str().unwrap().to_string(),
            )
        })
        .collect();
    assert!(
        engines.contains(&("mine.safetensors".into(), "chain".into())),
        "{engines:?}"
    );
    // A sidecar that does not fit its tensors is refused, and names no contents.
    std::fs::write(p.with_extension("json"), r#"{"state_dim": 3, "input_dim": 2, "layers": ["layer0"], "activations": ["identity"], "output": "point"}"#).unwrap();
    let (st, err) = open(server.addr, "p2", &p, "acqr");
    assert_eq!(st, 422, "{err}");
    // A sidecar that is a symlink out of the folders is refused, naming what was given.
    let outside = tempfile::tempdir().unwrap();
    std::fs::copy(q.with_extension("json"), outside.path().join("secret.json")).unwrap();
    std::fs::remove_file(q.with_extension("json")).unwrap();
    std::os::unix::fs::symlink(outside.path().join("secret.json"), q.with_extension("json"))
        .unwrap();
    let (st, err) = http_json(
        server.addr,
        "POST",
        "/v1/sessions",
        json!({"user": "q2", "model": "mine.safetensors"}),
    );
    assert_eq!(
        (st, err["code"].as_str()),
        (403, Some("file_outside_folders")),
        "{err}"
    );
    let message = err["message"].as_str().unwrap();
    assert!(message.contains("\"mine.json\""), "{message}");
    assert!(
        !message.contains("secret") && !message.contains("/tmp"),
        "{message}"
    );
}

#[cfg(feature = "onnx")]
#[test]
fn onnx_graphs_are_served_through_the_fast_path_or_tract_and_listed() {
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/onnx");
    let dir = tempfile::tempdir().unwrap();
    for f in ["goal_acqr.onnx", "residual.onnx"] {
        std::fs::copy(fixtures.join(f), dir.path().join(f)).unwrap();
    }
    let server = start(config(dir.path()));
    for (f, engine) in [
        ("goal_acqr.onnx", "onnx-fast-path"),
        ("residual.onnx", "onnx-tract"),
    ] {
        let (info, served, local) = served_and_in_process(server.addr, f, &dir.path().join(f), 20);
        assert_eq!(info["engine"], engine, "{info}");
        assert_eq!(served, local, "{f}: served as in-process");
    }
    let (_, catalog) = http_json(server.addr, "GET", "/v1/ui/catalog", Value::Null);
    let listed: Vec<&str> = catalog["models"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|m| m["engine"].as_str())
        .collect();
    assert!(
        listed.contains(&"onnx-fast-path") && listed.contains(&"onnx-tract"),
        "{catalog}"
    );
    std::fs::write(dir.path().join("broken.onnx"), b"secret, not a graph").unwrap();
    let (st, err) = open(server.addr, "x", &dir.path().join("broken.onnx"), "acqr");
    assert_eq!(st, 422, "{err}");
    assert!(!err.to_string().contains("secret"), "{err}");
}

#[test]
fn the_openapi_document_is_served_and_is_the_committed_one() {
    let dir = tempfile::tempdir().unwrap();
    let server = start(config(dir.path()));
    let (st, body) = http(server.addr, "GET", "/v1/openapi.json", "", None);
    assert_eq!(st, 200, "{body}");
    let committed = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/openapi.json"),
    )
    .unwrap();
    assert_eq!(
        body, committed,
        "docs/openapi.json is what the server serves"
    );
}
