//! `cteleop serve --adapt-replay FILE` (issue 32): a session that asks to
//! adapt learns from its answers with the file's rows replayed, and says so
//! in its JSON; a file that cannot be read stops the server at start, one
//! of other widths refuses the sessions it cannot serve.

use serde_json::{Value, json};

use crate::lab::Lab;
use crate::support::{http_json, sample};

/// A transitions CSV of `rows` rows, `s` state and `a` action columns (2 inputs).
fn population(lab: &Lab, name: &str, s: usize, a: usize, rows: u64) -> std::path::PathBuf {
    let mut text = String::from("traj,t");
    for (p, n) in [("s", s), ("u", 2), ("a", a)] {
        for i in 0..n {
            text.push_str(&format!(",{p}{i}"));
        }
    }
    text.push('\n');
    for k in 0..rows {
        let (st, u, act) = sample(100 + k);
        let cells: Vec<String> = st[..s]
            .iter()
            .chain(&u)
            .chain(&act[..a])
            .map(|v| v.to_string())
            .collect();
        text.push_str(&format!("0,{k},{}\n", cells.join(",")));
    }
    let path = lab.path(name);
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn serve_adapts_a_session_with_its_replay_population_and_refuses_a_bad_one() {
    let lab = Lab::new();
    let good = population(&lab, "population.csv", 7, 7, 60);
    let server = lab.serve(&["--adapt-replay", good.to_str().unwrap()]);
    let open = json!({"user": "eve", "model": lab.model(), "beta": 0.05,
        "adapt": {"every": 4, "epochs": 2, "batch_size": 8, "wait": true}});
    let (status, info) = http_json(server.addr, "POST", "/v1/sessions", &open);
    assert_eq!(status, 200, "{info}");
    let id = info["session"].as_i64().unwrap();
    assert_eq!(info["adaptation"]["version"], json!(0));
    for k in 0..13u64 {
        let (st, u, a) = sample(k);
        let path = format!("/v1/sessions/{id}/decide");
        let (status, d) = http_json(
            server.addr,
            "POST",
            &path,
            &json!({"state": st, "input": u}),
        );
        assert_eq!(status, 200, "{d}");
        let path = format!("/v1/sessions/{id}/feedback");
        let (status, s) = http_json(server.addr, "POST", &path, &json!({"action": a, "t": k}));
        assert_eq!(status, 200, "{s}");
    }
    let (_, info) = http_json(
        server.addr,
        "GET",
        &format!("/v1/sessions/{id}"),
        &Value::Null,
    );
    let a = &info["adaptation"];
    assert_eq!(a["answers"], json!(13), "{info}");
    // A round after answers 4, 8 and 12, each taken over (or refused) at the next step.
    let rounds =
        a["took_over_at"].as_array().unwrap().len() + a["refused"].as_array().unwrap().len();
    assert_eq!(rounds, 3, "{info}");
    drop(server);

    // A file that is not there stops the server at start, naming the flag.
    let err = lab
        .try_serve(&["--adapt-replay", lab.path("missing.csv").to_str().unwrap()])
        .err()
        .expect("refused");
    assert!(err.contains("--adapt-replay"), "{err}");
    // One of other widths: a session that would replay it is refused.
    let narrow = population(&lab, "narrow.csv", 2, 2, 10);
    let server = lab.serve(&["--adapt-replay", narrow.to_str().unwrap()]);
    let mut other = open.clone();
    other["user"] = json!("fay");
    let (status, e) = http_json(server.addr, "POST", "/v1/sessions", &other);
    assert_eq!(
        (status, e["code"].as_str()),
        (422, Some("replay_population")),
        "{e}"
    );
}
