//! A session that learns its user (issue 32): `adapt` in the open request,
//! the server's replay population, the adaptation in the session's JSON,
//! the same decisions as the library's session across a restart, and
//! hostile requests refused with a typed 4xx that changes nothing.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers

use std::sync::Arc;

use serde_json::{Value, json};
use teleop_data::{Transitions, TransitionsBuilder};
use teleop_model::{QuantileController, TrainingData};
use teleop_server::{ServeConfig, Session};
use teleop_session::{AdaptSettings, SessionSettings};

use crate::support::sample;
use crate::{config, f64s, http_json, model, start};

fn population() -> Arc<TrainingData> {
    let (mut x, mut y) = (Vec::new(), Vec::new());
    for k in 0..100 {
        let (s, u, a) = sample(500 + k);
        x.extend(s.iter().chain(&u));
        y.extend(a.iter().map(|v| -v));
    }
    Arc::new(TrainingData::from_f64(&x, &y, 9, 7).unwrap())
}

/// [`population`] as the server reads it from a file, with `extra` more
/// state columns than the controller's 7 (negative: fewer), as a
/// simulator's population has.
fn population_table(extra: isize) -> Arc<Transitions> {
    let width = (7 + extra) as usize;
    let mut t = TransitionsBuilder::new(&[], width, 2, 7, 0);
    for k in 0..100 {
        let (s, u, a) = sample(500 + k);
        let mut state = s.to_vec();
        state.resize(width, 0.25);
        let action: Vec<f64> = a.iter().map(|v| -v).collect();
        t.push(&[], k, &state, &u, &action, &[]).unwrap();
    }
    Arc::new(t.build())
}

fn adapt() -> AdaptSettings {
    AdaptSettings {
        every: 5,
        epochs: 3,
        batch_size: 16,
        wait: true,
        ..Default::default()
    }
}

fn sessions(addr: std::net::SocketAddr) -> Value {
    http_json(addr, "GET", "/v1/sessions", Value::Null).1
}

#[test]
fn an_adapting_session_decides_as_the_library_does_and_resumes_its_versions() {
    let dir = tempfile::tempdir().unwrap();
    let path = model(dir.path(), 6);
    let with_replay = || ServeConfig {
        adapt_replay: Some(population_table(1)),
        ..config(dir.path())
    };
    let net = Arc::new(teleop_model::AnyPredictor::from(
        QuantileController::load(&path).unwrap(),
    ));
    let settings = SessionSettings::new()
        .beta(0.05)
        .adapt(Some(adapt()))
        .check()
        .unwrap();
    let mut reference = Session::new(net, settings).unwrap();
    reference.set_replay_population(population()).unwrap();
    let request = json!({"user": "eve", "model": path, "method": "acqr", "beta": 0.05,
        "adapt": {"every": 5, "epochs": 3, "batch_size": 16, "wait": true}});
    let mut k = 0u64;
    for round in 0..2 {
        // The second time round: a restarted server resumes the versions.
        let server = start(with_replay());
        let (status, info) = http_json(server.addr, "POST", "/v1/sessions", request.clone());
        assert_eq!(status, 200, "{info}");
        let id = info["session"].as_i64().unwrap();
        assert_eq!(info["settings"]["adapt"]["every"], json!(5));
        assert_eq!(
            info["adaptation"]["version"].as_u64(),
            Some(u64::from(reference.controller_version())),
            "round {round}: {info}"
        );
        for _ in 0..23 {
            let (st, u, a) = sample(k);
            let (status, d) = http_json(
                server.addr,
                "POST",
                &format!("/v1/sessions/{id}/decide"),
                json!({"state": st, "input": u}),
            );
            assert_eq!(status, 200, "{d}");
            let r = reference.decide(&st, &u).unwrap();
            for (got, want) in [
                (&d["action"], r.action),
                (&d["lower"], r.lower),
                (&d["upper"], r.upper),
            ] {
                let got = f64s(got);
                assert!(
                    got.iter()
                        .zip(want)
                        .all(|(g, w)| g.to_bits() == w.to_bits()
                            || (g.is_infinite() && w.is_infinite())),
                    "step {k}"
                );
            }
            let (status, step) = http_json(
                server.addr,
                "POST",
                &format!("/v1/sessions/{id}/feedback"),
                json!({"action": a, "t": k}),
            );
            assert_eq!(status, 200, "{step}");
            reference.feedback(&a).unwrap();
            k += 1;
        }
        let (_, info) = http_json(
            server.addr,
            "GET",
            &format!("/v1/sessions/{id}"),
            Value::Null,
        );
        let summary = reference.adaptation().unwrap().summary();
        assert_eq!(info["adaptation"], serde_json::to_value(&summary).unwrap());
        // A round every 5 answers, taken over or refused (a loss that did
        // not fall), and the second server went on from the first's.
        let rounds = summary.took_over_at.len() + summary.refused.len();
        assert_eq!(rounds as u64, summary.answers / 5, "{summary:?}");
        assert!(summary.version as usize >= 3 * (round + 1), "{summary:?}");
        // Other adaptation settings would not reproduce the stored versions.
        let mut other = request.clone();
        other["adapt"]["every"] = json!(6);
        let (status, e) = http_json(server.addr, "POST", "/v1/sessions", other);
        assert_eq!(
            (status, e["code"].as_str()),
            (409, Some("settings_conflict")),
            "{e}"
        );
    }
}

#[test]
fn hostile_adapt_requests_are_refused_with_a_typed_error_and_change_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let path = model(dir.path(), 6);
    let server = start(config(dir.path()));
    let open = |adapt: Value| {
        http_json(
            server.addr,
            "POST",
            "/v1/sessions",
            json!({"user": "mallory", "model": path, "adapt": adapt}),
        )
    };
    for (adapt, status, code) in [
        (json!({"every": 0}), 422, "setting_out_of_range"),
        (json!({"every": 5, "lr": 1e9}), 422, "setting_out_of_range"),
        (json!({"replay_share": 0.95}), 422, "setting_out_of_range"),
        (json!({"window": -1}), 400, "bad_request"),
        (json!({"evry": 5}), 400, "bad_request"),
        (json!("yes"), 400, "bad_request"),
        // No --adapt-replay: every round would be refused.
        (json!({"every": 5}), 422, "replay_population"),
    ] {
        let (got, e) = open(adapt.clone());
        assert_eq!(
            (got, e["code"].as_str()),
            (status, Some(code)),
            "{adapt}: {e}"
        );
    }
    // A client predictor's weights are not ours to fine-tune.
    let (got, e) = http_json(
        server.addr,
        "POST",
        "/v1/sessions",
        json!({"user": "mallory", "predictor": "client", "action_dim": 2,
               "adapt": {"replay_share": 0.0}}),
    );
    assert_eq!(
        (got, e["code"].as_str()),
        (422, Some("not_adaptable")),
        "{e}"
    );
    // A server whose population cannot be replayed to this controller
    // refuses an adapting open with `replay_population` and stores nothing;
    // the message it gives.
    let refused_at_open = |population: Arc<Transitions>, db: &str| {
        let other = start(ServeConfig {
            adapt_replay: Some(population),
            db: teleop_server::DbUrl::Sqlite(dir.path().join(db)),
            ..config(dir.path())
        });
        let (got, e) = http_json(
            other.addr,
            "POST",
            "/v1/sessions",
            json!({"user": "mallory", "model": path, "adapt": {"every": 5}}),
        );
        assert_eq!(
            (got, e["code"].as_str()),
            (422, Some("replay_population")),
            "{e}"
        );
        assert_eq!(sessions(other.addr), json!([]), "nothing was stored");
        // Named once: the table's source (an in-memory one here).
        let message = e.to_string();
        assert_eq!(message.matches("<memory>").count(), 1, "{message}");
        message
    };
    // A population with fewer columns than the controller takes.
    let message = refused_at_open(population_table(-1), "narrow.db");
    assert!(
        message.contains("6 state, 2 input, 7 action columns"),
        "{message}"
    );
    // A library user's population whose values no controller can train on
    // (beyond f32; `cteleop serve` refuses it at start-up): the refusal says
    // so, not that columns are missing.
    let mut huge = TransitionsBuilder::new(&[], 7, 2, 7, 0);
    for k in 0..100 {
        let (s, u, a) = sample(500 + k);
        let mut state = s.to_vec();
        if k == 42 {
            state[3] = 1e39;
        }
        huge.push(&[], k, &state, &u, &a, &[]).unwrap();
    }
    let message = refused_at_open(Arc::new(huge.build()), "huge.db");
    assert!(!message.contains("more columns"), "{message}");
    assert!(message.contains("at row 42, column 3"), "{message}");
    assert_eq!(sessions(server.addr), json!([]), "nothing was stored");
    // Without a replay share no population is needed.
    let (got, info) = open(json!({"every": 5, "replay_share": 0.0}));
    assert_eq!(got, 200, "{info}");
    assert_eq!(info["adaptation"]["version"], json!(0));
}
