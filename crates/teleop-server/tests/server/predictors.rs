//! Every predictor served: PyTorch checkpoints, client predictions, chain MLPs, point predictors and ONNX graphs.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers

use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;

use conformal::MethodKind as Method;
use serde_json::{Value, json};
use teleop_model::{ControllerConfig, QuantileController};
use teleop_server::Session;
use teleop_session::SessionSettings;

use crate::support::{sample, ws};
use crate::{config, f64s, http, http_json, model, open, send, start};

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
    let mut reference = Session::new(Arc::new(net.clone().into()), settings).unwrap();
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
    let net = Arc::new(teleop_model::AnyPredictor::load(file).unwrap());
    let settings = SessionSettings::new()
        .beta(0.05)
        .check()
        .unwrap()
        .for_kind(teleop_model::Predictor::kind(&*net))
        .unwrap();
    let mut reference = Session::new(net, settings).unwrap();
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
