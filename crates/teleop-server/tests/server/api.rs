//! The HTTP and WebSocket API: a session driven like the library, malformed messages, the rate limit, the token, concurrent sessions, the OpenAPI document.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers

use std::path::Path;
use std::sync::Arc;

use conformal::MethodKind as Method;
use serde_json::{Value, json};
use teleop_model::QuantileController;
use teleop_server::{Error, ServeConfig, Session};
use teleop_session::SessionSettings;
use tungstenite::Message;

use crate::support::{sample, ws};
use crate::{config, f64s, http, http_json, model, open, recv, send, start};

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
    let net = Arc::new(teleop_model::AnyPredictor::from(
        QuantileController::load(&path).unwrap(),
    ));
    let settings = SessionSettings::new().beta(0.05).check().unwrap();
    let mut reference = Session::new(net, settings).unwrap();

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
    // A query policy that does not parse, or one a published loop cannot
    // take: refused, and no session is created.
    let (_, before) = http_json(addr, "GET", "/v1/sessions", Value::Null);
    for (method, query) in [
        ("pid", "budget:0,100"),
        ("pid", "sometimes"),
        ("pid", "random:1.5"),
        ("acqr-paper", "random:0.5"),
    ] {
        let (status, e) = http_json(
            addr,
            "POST",
            "/v1/sessions",
            json!({"user": "q", "model": path, "method": method, "query": query}),
        );
        assert_eq!(
            (status, e["code"].as_str()),
            (422, Some("invalid_query_policy")),
            "{query}: {e}"
        );
    }
    let (_, after) = http_json(addr, "GET", "/v1/sessions", Value::Null);
    assert_eq!(before, after, "nothing was created");
    // Under a policy, a label for a step not asked is not_asked, and
    // `"action": null` ends it; a missing action is a bad request.
    let (status, info) = http_json(
        addr,
        "POST",
        "/v1/sessions",
        json!({"user": "q", "model": path, "method": "pid", "query": "random:0.5", "label_seed": 1}),
    );
    assert_eq!(status, 200, "{info}");
    let id = info["session"].as_i64().unwrap();
    let (st, u, a) = sample(1);
    let (mut asked, mut skipped) = (0, 0);
    for _ in 0..20 {
        let (_, d) = http_json(
            addr,
            "POST",
            &format!("/v1/sessions/{id}/decide"),
            json!({"state": st, "input": u}),
        );
        let url = format!("/v1/sessions/{id}/feedback");
        let (status, e) = http_json(addr, "POST", &url, json!({}));
        assert_eq!(
            (status, e["code"].as_str()),
            (400, Some("bad_request")),
            "{e}"
        );
        if d["ask"] == json!(true) {
            let (status, step) = http_json(addr, "POST", &url, json!({"action": a}));
            assert_eq!((status, &step["labelled"]), (200, &json!(true)), "{step}");
            asked += 1;
        } else {
            assert_eq!(d["label_prob"], json!(0.5));
            let (status, e) = http_json(addr, "POST", &url, json!({"action": a}));
            assert_eq!(
                (status, e["code"].as_str()),
                (409, Some("not_asked")),
                "{e}"
            );
            let (status, step) = http_json(addr, "POST", &url, json!({"action": null}));
            assert_eq!(
                (status, &step["labelled"], &step["err"]),
                (200, &json!(false), &Value::Null)
            );
            skipped += 1;
        }
        let (status, e) = http_json(addr, "POST", &url, json!({"action": a}));
        assert_eq!(
            (status, e["code"].as_str()),
            (409, Some("no_pending_decision")),
            "a second label: {e}"
        );
    }
    assert!(asked > 3 && skipped > 3, "{asked} asked, {skipped} not");
    let (_, state) = http_json(
        addr,
        "GET",
        &format!("/v1/sessions/{id}/state"),
        Value::Null,
    );
    assert_eq!(state["steps"], json!(20));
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
    let net = Arc::new(teleop_model::AnyPredictor::from(
        QuantileController::load(&path).unwrap(),
    ));
    let settings = SessionSettings::new()
        .method(Method::PersistentDtaci.spec())
        .check()
        .unwrap();
    let mut reference = Session::new(net, settings).unwrap();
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
