//! `cteleop serve` killed with SIGKILL mid-stream loses no acknowledged step,
//! and the restarted server's calibrator continues bit-identically (issue 8).

use std::ffi::OsStr;
use std::net::SocketAddr;
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use conformal::MethodKind as Method;
use serde_json::{Value, json};
use teleop_model::{ControllerConfig, QuantileController};
use teleop_server::Session;
use teleop_session::SessionSettings;
use tungstenite::Message;

const TIMEOUT: Duration = Duration::from_secs(20);

/// `cteleop serve` on `db`, snapshots every 64 steps, its controllers beside
/// the database; killed on drop.
fn start(db: &Path) -> Spawned {
    let models = db.parent().unwrap();
    let args: [&OsStr; 8] = [
        "--snapshot-every".as_ref(),
        "64".as_ref(),
        "--max-rate".as_ref(),
        "1000000".as_ref(),
        "--models".as_ref(),
        models.as_os_str(),
        "--db".as_ref(),
        db.as_os_str(),
    ];
    spawn_serve(EXE, &args).unwrap_or_else(|e| panic!("the server did not start: {e}"))
}

use crate::lab::EXE;
use crate::support::{self, Spawned, Ws, recv, sample, spawn_serve};

fn post(addr: SocketAddr, path: &str, body: &Value) -> Value {
    let (status, v) = support::http_json(addr, "POST", path, body);
    assert_eq!(status, 200, "{v}");
    v
}

fn get(addr: SocketAddr, path: &str) -> Value {
    support::http_json(addr, "GET", path, &Value::Null).1
}

fn stream(addr: SocketAddr, id: i64) -> Ws {
    support::ws(addr, &format!("/v1/sessions/{id}/stream")).unwrap()
}

fn decide(ws: &mut Ws, k: u64) -> tungstenite::Result<Value> {
    let (s, u, _) = sample(k);
    ws.send(Message::text(
        json!({"type": "decide", "seq": k, "state": s, "input": u}).to_string(),
    ))?;
    recv(ws)
}

fn send_feedback(ws: &mut Ws, k: u64) -> tungstenite::Result<()> {
    let (_, _, a) = sample(k);
    ws.send(Message::text(
        json!({"type": "feedback", "seq": k, "t": k, "action": a}).to_string(),
    ))
}

/// An in-process session advanced by the same deterministic steps.
struct Reference {
    session: Session,
}

impl Reference {
    fn advance_to(&mut self, steps: u64) {
        for k in self.session.steps()..steps {
            let (s, u, a) = sample(k);
            self.session.decide(&s, &u).unwrap();
            self.session.feedback(&a).unwrap();
        }
    }

    fn state(&self) -> Value {
        serde_json::to_value(self.session.calibrator().state()).unwrap()
    }
}

#[test]
fn a_killed_server_resumes_every_acknowledged_step_bit_identically() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("controller.safetensors");
    QuantileController::init(ControllerConfig::PAPER_7DOF, 11)
        .unwrap()
        .save(&model)
        .unwrap();
    let db = dir.path().join("live.db");
    let open = json!({"user": "alice", "model": model, "method": "acqr", "beta": 0.05});
    let net = Arc::new(teleop_model::AnyPredictor::from(
        QuantileController::load(&model).unwrap(),
    ));
    let settings = SessionSettings::new()
        .method(Method::Acqr.spec())
        .beta(0.05)
        .check()
        .unwrap();
    let mut reference = Reference {
        session: Session::new(net, settings).unwrap(),
    };

    // Round 0: SIGKILL with a feedback in flight, at a known step.
    // Rounds 1-3: SIGKILL from another thread at an arbitrary moment of a
    // lockstep stream (possibly inside a commit or a snapshot).
    let (mut acknowledged, mut sent) = (0u64, 0u64);
    let mut id = None;
    for round in 0..4u64 {
        let server = start(&db);
        let info = post(server.addr, "/v1/sessions", &open);
        let sid = info["session"].as_i64().unwrap();
        assert_eq!(*id.get_or_insert(sid), sid, "the same session is reopened");
        let resumed = info["steps"].as_u64().unwrap();
        eprintln!("round {round}: {acknowledged} acknowledged, {sent} sent, {resumed} resumed");
        assert!(
            (acknowledged..=sent).contains(&resumed),
            "{acknowledged} acknowledged, {sent} sent, {resumed} resumed: an acknowledged step was lost"
        );
        reference.advance_to(resumed);
        let state = get(server.addr, &format!("/v1/sessions/{sid}/state"));
        assert_eq!(
            state["calibrator"],
            reference.state(),
            "round {round}: resumed calibrator differs"
        );
        acknowledged = resumed;
        sent = resumed;

        let child = Arc::new(Mutex::new(server));
        let killer = (round > 0).then(|| {
            let child = child.clone();
            std::thread::spawn(move || {
                std::thread::sleep(Duration::from_millis(60 + 23 * round));
                let mut c = child.lock().unwrap();
                c.child.kill().unwrap(); // SIGKILL on Unix
                c.child.wait().unwrap();
            })
        });
        let addr = child.lock().unwrap().addr;
        let mut ws = stream(addr, sid);
        let mut k = resumed;
        let deadline = std::time::Instant::now() + TIMEOUT;
        loop {
            assert!(std::time::Instant::now() < deadline, "the kill never came");
            let Ok(d) = decide(&mut ws, k) else { break };
            assert_eq!(d["t"].as_u64(), Some(k), "{d}");
            if send_feedback(&mut ws, k).is_err() {
                break;
            }
            sent = k + 1;
            if round == 0 && k == resumed + 450 {
                let mut c = child.lock().unwrap();
                c.child.kill().unwrap();
                c.child.wait().unwrap();
            }
            let Ok(s) = recv(&mut ws) else { break };
            assert_eq!(
                (s["type"].as_str(), s["t"].as_u64()),
                (Some("step"), Some(k)),
                "{s}"
            );
            acknowledged = k + 1;
            k += 1;
        }
        if let Some(t) = killer {
            t.join().unwrap();
        }
    }

    // Last restart: the server and the reference continue identically.
    let server = start(&db);
    let id = id.unwrap();
    let resumed = post(server.addr, "/v1/sessions", &open)["steps"]
        .as_u64()
        .unwrap();
    assert!((acknowledged..=sent).contains(&resumed));
    reference.advance_to(resumed);
    let mut ws = stream(server.addr, id);
    for k in resumed..resumed + 200 {
        let d = decide(&mut ws, k).unwrap();
        let (s, u, a) = sample(k);
        let r = reference.session.decide(&s, &u).unwrap();
        assert_eq!(d["t"].as_u64(), Some(k));
        assert_eq!(d["flagged"].as_bool(), Some(r.flagged), "step {k}");
        if r.lower[0].is_finite() {
            let lower: Vec<f64> = d["lower"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect();
            assert_eq!(lower, r.lower, "step {k}");
        }
        send_feedback(&mut ws, k).unwrap();
        let got = recv(&mut ws).unwrap();
        let want = reference.session.feedback(&a).unwrap();
        let bits = |v: &Value| v.as_f64().map(f64::to_bits);
        assert_eq!(got["err"].as_bool(), Some(want.err), "step {k}");
        assert_eq!(bits(&got["alpha"]), Some(want.alpha.to_bits()), "step {k}");
        assert_eq!(bits(&got["score"]), Some(want.score.to_bits()), "step {k}");
        if want.lambda.is_finite() {
            assert_eq!(
                bits(&got["lambda"]),
                Some(want.lambda.to_bits()),
                "step {k}"
            );
        }
    }
    let state = get(server.addr, &format!("/v1/sessions/{id}/state"));
    assert_eq!(state["steps"].as_u64(), Some(resumed + 200));
    assert_eq!(state["calibrator"], reference.state());
}
