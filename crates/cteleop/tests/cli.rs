//! End-to-end tests of the `cteleop` binary.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

mod page;

fn cteleop(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cteleop"))
        .args(args)
        .output()
        .expect("the binary runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// `cteleop generate` of alice's latent preferences in `env`, to `out`.
fn generate_alice(env: &str, seed: u64, out: &Path) {
    let seed = seed.to_string();
    let o = cteleop(&[
        "generate",
        "--env",
        env,
        "--context",
        "latent-prefs",
        "--who",
        "alice",
        "--seed",
        &seed,
        "--out",
        s(out),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
}

/// `cteleop replay --model MODEL --data DATA` and `extra`.
fn replay(model: &str, data: &str, extra: &[&str]) -> Output {
    let mut args = vec!["replay", "--model", model, "--data", data];
    args.extend_from_slice(extra);
    cteleop(&args)
}

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/paper-data")
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

#[test]
fn the_issue_replay_call_prints_and_writes_the_published_numbers() {
    let Some(root) = teleop_testkit::paper_data("the 7-DoF replay call") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("out.json");
    let trace = dir.path().join("trace.csv");
    let o = replay(
        s(&root.join("models/7dof_goal_latent_prefs_acqr/epoch_final.safetensors")),
        s(&root.join("goal7dof/latent_prefs/calib_alice.csv")),
        &[
            "--method",
            "acqr",
            "--paper-exact",
            "--beta",
            "0.05",
            "--json",
            s(&json),
            "--trace",
            s(&trace),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("coverage            0.9190"), "{out}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["coverage"].as_f64(), Some(0.9189909397761592));
    assert_eq!(v["n_steps"].as_u64(), Some(5629));
    for key in [
        "mean_interval_size",
        "std_interval_size",
        "n_flagged",
        "mean_prediction_error_at_uncertain_states",
        "mean_prediction_error_at_certain_states",
    ] {
        assert!(v[key].is_number(), "{key} missing");
    }
    assert_eq!(v["ttest"]["df"].as_f64(), Some(5627.0));
    assert!((v["ttest"]["statistic"].as_f64().unwrap() - 26.547).abs() < 1e-3);
    // Welch's test (the one the paper's text names) beside Student's.
    assert!(v["welch_ttest"]["df"].as_f64().unwrap() < 5627.0);
    assert!(out.contains("Student t(5627) = 26.5"), "{out}");
    assert!(out.contains("; Welch t("), "{out}");
    let trace = std::fs::read_to_string(&trace).unwrap();
    let mut lines = trace.lines();
    let header = lines.next().unwrap();
    assert!(
        header.starts_with(
            "trajectory,t,err,alpha,lambda,U,flagged,labelled,label_prob,lower0,mean0,upper0,truth0"
        ),
        "{header}"
    );
    assert_eq!(lines.count(), 5629);
}

#[test]
fn gridworld_replay_runs_every_method_from_the_fixtures() {
    let root = fixtures();
    let data = root.join("gridworld/latent_prefs/calib_alice.csv");
    for (method, model) in [
        ("acqr", "2d_nav_latent_prefs_acqr"),
        ("qr", "2d_nav_latent_prefs_qr"),
    ] {
        let m = root.join(format!("models/{model}/epoch_final.safetensors"));
        for extra in [&[][..], &["--paper-exact"][..]] {
            let mut args = vec![
                "replay",
                "--model",
                s(&m),
                "--data",
                s(&data),
                "--method",
                method,
                "--beta",
                "1.5",
            ];
            args.extend_from_slice(extra);
            let o = cteleop(&args);
            assert!(o.status.success(), "{method} {extra:?}: {}", stderr(&o));
        }
    }
    let members: Vec<PathBuf> = (0..5)
        .map(|i| {
            root.join(format!(
                "models/2d_nav_latent_prefs_ensemble/remapping_{i}_epoch_final.safetensors"
            ))
        })
        .collect();
    // The ensemble baseline: the members' own interval (qr) in the published arithmetic.
    let mut args = vec![
        "replay",
        "--data",
        s(&data),
        "--method",
        "qr",
        "--paper-exact",
    ];
    for m in &members {
        args.extend_from_slice(&["--model", s(m)]);
    }
    let o = cteleop(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("coverage            0.5714"));
}

#[test]
fn bad_inputs_fail_cleanly_and_write_nothing() {
    let root = fixtures();
    let model = root.join("models/2d_nav_latent_prefs_acqr/epoch_final.safetensors");
    let seven_dof_like =
        root.join("models/2d_nav_latent_prefs_ensemble/remapping_0_epoch_final.safetensors");
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("out.json");
    let write = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let nan = write(
        "nan.csv",
        "traj,t,s0,s1,u0,a0,a1\n0,0,0,12,1,1,0\n0,1,NaN,12,1,1,0\n",
    );
    let missing = write("missing.csv", "traj,t,s0,u0,a0,a1\n0,0,0,1,1,0\n");
    let empty = write("empty.csv", "");
    let truncated = write(
        "truncated.csv",
        "traj,t,s0,s1,u0,a0,a1\n0,0,0,12,1,1,0\n0,1,1,12\n",
    );
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["--model", s(&model), "--data", s(&nan)],
            "row 2, column `s0`",
        ),
        (
            vec!["--model", s(&model), "--data", s(&missing)],
            "missing column `s1`",
        ),
        (
            vec!["--model", s(&model), "--data", s(&empty)],
            "empty file",
        ),
        (
            vec!["--model", s(&model), "--data", s(&truncated)],
            "row 2 has 4 cells",
        ),
        (
            vec!["--model", s(&model), "--data", s(&nan), "--alpha", "1.5"],
            "alpha",
        ),
        (
            vec!["--model", s(&model), "--data", s(&nan), "--gamma", "0"],
            "gamma",
        ),
        (
            vec!["--model", s(&model), "--data", s(&missing), "--beta=-1"],
            "beta",
        ),
        (
            vec!["--model", s(&seven_dof_like), "--data", s(&nan)],
            "remapping_0_epoch_final.safetensors",
        ),
        (
            vec!["--model", "/nonexistent.safetensors", "--data", s(&nan)],
            "nonexistent",
        ),
    ];
    for (extra, needle) in cases {
        let mut args = vec!["replay", "--json", s(&json)];
        args.extend(extra);
        let o = cteleop(&args);
        assert!(!o.status.success(), "{args:?} should fail");
        let err = stderr(&o);
        assert!(
            err.contains(needle),
            "{args:?}: expected `{needle}` in: {err}"
        );
        assert!(!err.contains("panicked"), "{err}");
        assert!(!json.exists(), "nothing is written on failure");
    }
}

#[test]
fn generate_is_deterministic_and_replayable() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a.csv");
    let b = dir.path().join("b.csv");
    let svg = dir.path().join("a.svg");
    for (out, plot) in [(&a, Some(&svg)), (&b, None)] {
        let mut args = vec![
            "generate",
            "--env",
            "gridworld",
            "--context",
            "latent-prefs",
            "--who",
            "alice",
            "--seed",
            "7",
            "--out",
            s(out),
        ];
        if let Some(p) = plot {
            args.extend_from_slice(&["--plot", s(p)]);
        }
        let o = cteleop(&args);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    assert!(std::fs::read_to_string(&svg).unwrap().contains("<svg"));
    let model = fixtures().join("models/2d_nav_latent_prefs_acqr/epoch_final.safetensors");
    let o = replay(s(&model), s(&a), &["--beta", "1.5"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = cteleop(&["generate", "--env", "moon", "--out", s(&a)]);
    assert!(!o.status.success() && stderr(&o).contains("moon"));
}

#[test]
fn a_users_state_carries_over_between_sessions_exactly() {
    // One session over the whole file equals two sessions over its halves
    // when the second resumes the first's saved state.
    let root = fixtures();
    let model = root.join("models/2d_nav_latent_prefs_acqr/epoch_final.safetensors");
    let text =
        std::fs::read_to_string(root.join("gridworld/latent_prefs/calib_alice.csv")).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    let rows: Vec<&str> = lines.collect();
    // Split at a trajectory boundary (episode,traj are the first two columns).
    let key = |r: &str| r.splitn(3, ',').take(2).collect::<Vec<_>>().join(",");
    let cut = (rows.len() / 2..rows.len())
        .find(|&i| key(rows[i]) != key(rows[i - 1]))
        .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, part: &[&str]| {
        let p = dir.path().join(name);
        std::fs::write(&p, format!("{header}\n{}\n", part.join("\n"))).unwrap();
        p
    };
    let (all, first, second) = (
        write("all.csv", &rows),
        write("a.csv", &rows[..cut]),
        write("b.csv", &rows[cut..]),
    );
    let state = dir.path().join("alice.json");
    let run = |data: &Path, state: Option<&Path>| -> serde_json::Value {
        let json = dir.path().join("r.json");
        let mut args = vec![
            "replay",
            "--model",
            s(&model),
            "--data",
            s(data),
            "--method",
            "persistent-pid",
            "--beta",
            "1.5",
            "--json",
            s(&json),
        ];
        if let Some(st) = state {
            args.extend_from_slice(&["--state", s(st)]);
        }
        let o = cteleop(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap()
    };
    let whole = run(&all, None);
    let a = run(&first, Some(&state));
    assert!(state.is_file());
    let b = run(&second, Some(&state));
    let hits = |v: &serde_json::Value| {
        (v["coverage"].as_f64().unwrap() * v["n_steps"].as_f64().unwrap()).round()
    };
    assert_eq!(
        a["n_steps"].as_u64().unwrap() + b["n_steps"].as_u64().unwrap(),
        whole["n_steps"].as_u64().unwrap()
    );
    assert_eq!(hits(&a) + hits(&b), hits(&whole));
    assert_eq!(
        a["n_flagged"].as_u64().unwrap() + b["n_flagged"].as_u64().unwrap(),
        whole["n_flagged"].as_u64().unwrap()
    );
    // A state is only for persistent methods.
    let o = replay(
        s(&model),
        s(&all),
        &["--method", "acqr", "--state", s(&state)],
    );
    assert!(!o.status.success() && stderr(&o).contains("persistent"));
}

#[test]
fn your_own_mlp_replays_with_its_sidecar_and_a_point_predictor_calibrates_additively() {
    use teleop_model::{Activation, ChainController, Linear, OutputLayout};
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("alice.csv");
    generate_alice("gridworld", 3, &data);
    // A ReLU chain 3 -> 8 -> 6 ([lower | mean | upper] of 2 actions) and a point predictor 3 -> 2.
    let lin = |o: usize, i: usize| {
        let w = (0..o * i)
            .map(|k| ((k * 37) % 11) as f32 / 11.0 - 0.5)
            .collect();
        Linear::try_new(o, i, w, vec![0.05; o]).unwrap()
    };
    let quantile = ChainController::try_new(
        std::path::Path::new("q"),
        vec![lin(8, 3), lin(6, 8)],
        vec![Activation::Relu, Activation::Identity],
        2,
        1,
        OutputLayout::Quantile,
    )
    .unwrap();
    let point = ChainController::try_new(
        std::path::Path::new("p"),
        vec![lin(2, 3)],
        vec![Activation::Identity],
        2,
        1,
        OutputLayout::Point,
    )
    .unwrap();
    for (name, net, kind) in [
        ("q.safetensors", &quantile, "quantile"),
        ("p.safetensors", &point, "point"),
    ] {
        let path = dir.path().join(name);
        net.save(&path).unwrap();
        assert!(
            path.with_extension("json").is_file(),
            "the sidecar is written beside"
        );
        let json = dir.path().join(format!("{name}.out.json"));
        let o = replay(
            s(&path),
            s(&data),
            &["--method", "acqr", "--beta", "1", "--json", s(&json)],
        );
        assert!(o.status.success(), "{name}: {}", stderr(&o));
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        assert_eq!(v["predictor"]["kind"], kind, "{v}");
        assert_eq!(v["predictor"]["engine"], "chain", "{v}");
        assert_eq!(v["predictor"]["action_dim"], 2, "{v}");
        let score = &v["score"];
        if kind == "point" {
            assert_eq!(
                score, "Additive",
                "a point predictor is calibrated additively: {v}"
            );
        } else {
            assert!(score["Multiplicative"].is_object(), "{v}");
        }
        assert!((0.0..=1.0).contains(&v["coverage"].as_f64().unwrap()));
    }
    // A sidecar that does not fit its tensors is an error naming the file.
    let bad = dir.path().join("q.json");
    let text = std::fs::read_to_string(&bad)
        .unwrap()
        .replace("\"input_dim\": 1", "\"input_dim\": 2");
    std::fs::write(&bad, text).unwrap();
    let o = replay(s(&dir.path().join("q.safetensors")), s(&data), &[]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("q.safetensors") && !stderr(&o).contains("panicked"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn train_with_hidden_widths_and_an_activation_writes_a_chain_and_its_sidecar() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("alice.csv");
    generate_alice("gridworld", 4, &data);
    let net = dir.path().join("mine.safetensors");
    let o = cteleop(&[
        "train",
        "--data",
        s(&data),
        "--out",
        s(&net),
        "--hidden",
        "16,16",
        "--activation",
        "relu",
        "--epochs",
        "5",
        "--batch-size",
        "64",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let sidecar: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(net.with_extension("json")).unwrap())
            .unwrap();
    assert_eq!(
        sidecar["activations"],
        serde_json::json!(["relu", "relu", "identity"])
    );
    assert_eq!(sidecar["output"], "quantile");
    let json = dir.path().join("out.json");
    let o = replay(s(&net), s(&data), &["--json", s(&json)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["predictor"]["engine"], "chain", "{v}");
    // Bad shapes are refused before any training.
    for (hidden, act) in [("16,0", "relu"), ("16,x", "relu"), ("16", "swish")] {
        let o = cteleop(&[
            "train",
            "--data",
            s(&data),
            "--out",
            s(&dir.path().join("bad.safetensors")),
            "--hidden",
            hidden,
            "--activation",
            act,
            "--epochs",
            "1",
        ]);
        assert!(!o.status.success(), "--hidden {hidden} --activation {act}");
        assert!(!dir.path().join("bad.safetensors").exists());
    }
}

/// `cteleop replay --model net.onnx` (feature `onnx`): the authors' network
/// exported by torch.onnx.export takes the fast path and gives the same
/// replay as its safetensors copy; a graph that is not a chain runs with tract.
#[cfg(feature = "onnx")]
#[test]
fn replay_takes_onnx_files_and_says_which_engine_ran_them() {
    let fixtures = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures");
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("goal.csv");
    generate_alice("goal", 1, &data);
    let run = |model: &std::path::Path, name: &str| -> serde_json::Value {
        let json = dir.path().join(format!("{name}.json"));
        let o = replay(s(model), s(&data), &["--json", s(&json)]);
        assert!(o.status.success(), "{name}: {}", stderr(&o));
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap()
    };
    let fast = run(&fixtures.join("onnx/goal_acqr.onnx"), "fast");
    assert_eq!(fast["predictor"]["engine"], "onnx-fast-path", "{fast}");
    let tract = run(&fixtures.join("onnx/residual.onnx"), "tract");
    assert_eq!(tract["predictor"]["engine"], "onnx-tract", "{tract}");
    let point = run(&fixtures.join("onnx/point.onnx"), "point");
    assert_eq!(point["predictor"]["kind"], "point", "{point}");
    assert_eq!(point["score"], "Additive", "{point}");
    // goal_acqr.onnx's one output is 21 wide with no `output` metadata: read as
    // quantiles, and the replay says which flag decides.
    let goal = fixtures.join("onnx/goal_acqr.onnx");
    let o = cteleop(&["replay", "--model", s(&goal), "--data", s(&data)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("one output is 21 wide") && out.contains("--onnx-output point"),
        "{out}"
    );
    let o = replay(s(&goal), s(&data), &["--onnx-output", "quantile"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!String::from_utf8_lossy(&o.stdout).contains("note:"));
    // A split that contradicts the model's metadata says where it came from.
    let o = replay(
        s(&goal),
        s(&data),
        &["--state-dim", "7", "--input-dim", "3"],
    );
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("--state-dim/--input-dim give state 7 + input 3"),
        "{}",
        stderr(&o)
    );
    if let Some(root) = teleop_testkit::paper_data("the authors' goal network") {
        let st = run(
            &root.join("models/7dof_goal_latent_prefs_acqr/epoch_final.safetensors"),
            "st",
        );
        for k in [
            "coverage",
            "mean_interval_size",
            "n_flagged",
            "trajectory_coverage",
        ] {
            assert_eq!(
                fast[k], st[k],
                "{k}: the fast path is our network, bit for bit"
            );
        }
    }
}

#[test]
fn db_migrate_creates_brings_up_and_refuses_what_it_cannot_open() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("lab.db");
    let first = cteleop(&["db", "migrate", "--db", s(&db)]);
    assert!(first.status.success(), "{}", stderr(&first));
    let said = String::from_utf8_lossy(&first.stdout).into_owned();
    assert!(said.contains("created the sqlite schema"), "{said}");
    let again = cteleop(&["db", "migrate", "--db", &format!("sqlite:{}", s(&db))]);
    assert!(
        String::from_utf8_lossy(&again.stdout).contains("already at schema version"),
        "{}",
        stderr(&again)
    );
    let other = dir.path().join("other.db");
    std::fs::write(&other, b"not a database at all, just bytes").unwrap();
    for (args, needle) in [
        (
            vec!["db", "migrate", "--db", "mysql://root:pw@db/lab"],
            "unknown scheme",
        ),
        (vec!["db", "migrate", "--db", s(&other)], "other.db"),
        (vec!["db", "migrate"], "--db"),
    ] {
        let o = cteleop(&args);
        let err = stderr(&o);
        assert!(
            !o.status.success() && err.contains(needle),
            "{args:?}: {err}"
        );
        assert!(!err.contains(":pw@"), "{err}");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
    }
    assert_eq!(
        std::fs::read(&other).unwrap(),
        b"not a database at all, just bytes"
    );
    // CTELEOP_DB names the store when --db does not; a password file is for
    // PostgreSQL only.
    let from_env = dir.path().join("env.db");
    let o = Command::new(env!("CARGO_BIN_EXE_cteleop"))
        .args(["db", "migrate"])
        .env("CTELEOP_DB", format!("sqlite:{}", s(&from_env)))
        .output()
        .unwrap();
    assert!(o.status.success() && from_env.is_file(), "{}", stderr(&o));
    let o = cteleop(&[
        "db",
        "migrate",
        "--db",
        s(&db),
        "--db-password-file",
        s(&db),
    ]);
    assert!(!o.status.success() && stderr(&o).contains("password file is for a postgres://"));
}

#[test]
fn replay_asks_a_fraction_of_the_steps_by_its_query_policy_and_label_seed() {
    let root = fixtures();
    let data = root.join("gridworld/latent_prefs/calib_alice.csv");
    let model = root.join("models/2d_nav_latent_prefs_acqr/epoch_final.safetensors");
    let dir = tempfile::tempdir().unwrap();
    let run = |query: &str, seed: &str, name: &str| -> (serde_json::Value, String) {
        let json = dir.path().join(format!("{name}.json"));
        let trace = dir.path().join(format!("{name}.csv"));
        let o = replay(
            s(&model),
            s(&data),
            &[
                "--method",
                "pid",
                "--beta",
                "1.5",
                "--query",
                query,
                "--label-seed",
                seed,
                "--json",
                s(&json),
                "--trace",
                s(&trace),
            ],
        );
        assert!(o.status.success(), "{query}: {}", stderr(&o));
        (
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap(),
            std::fs::read_to_string(&trace).unwrap(),
        )
    };
    let (every, _) = run("always", "0", "every");
    let n = every["n_steps"].as_u64().unwrap();
    assert_eq!(every["labels"].as_u64(), Some(n));
    assert_eq!(every["query"], "always");
    let (half, trace) = run("random:0.5", "3", "half");
    let labels = half["labels"].as_u64().unwrap();
    assert_eq!(
        half["n_steps"].as_u64(),
        Some(n),
        "coverage is over every step"
    );
    assert!(labels > n / 4 && labels < 3 * n / 4, "{labels} of {n}");
    // The trace says which steps were labelled, with p_t.
    let header: Vec<&str> = trace.lines().next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (labelled, p) = (col("labelled"), col("label_prob"));
    let rows: Vec<Vec<&str>> = trace
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(
        rows.iter().filter(|r| r[labelled] == "1").count() as u64,
        labels
    );
    assert!(rows.iter().all(|r| r[p] == "0.5"));
    // The same seed asks the same steps; another seed others.
    assert_eq!(run("random:0.5", "3", "again").0, half);
    assert_ne!(run("random:0.5", "4", "other").1, trace);
    // A policy that does not parse, or one the published loop cannot take: one line each.
    for (query, method, needle) in [
        ("budget:0,100", "pid", "a budget needs at least 1 label"),
        ("random:1.5", "pid", "not in (0, 1]"),
        ("sometimes", "pid", "is not a query policy"),
        ("random:0.5", "acqr-paper", "needs every one"),
    ] {
        let o = replay(
            s(&model),
            s(&data),
            &[
                "--method",
                method,
                "--query",
                query,
                "--json",
                s(&dir.path().join("bad.json")),
            ],
        );
        assert!(!o.status.success(), "{query}");
        assert!(stderr(&o).contains(needle), "{query}: {}", stderr(&o));
        assert!(!dir.path().join("bad.json").exists(), "nothing written");
    }
}

#[test]
fn replay_adapt_learns_the_same_versions_every_time_and_refuses_what_it_cannot_do() {
    let root = fixtures();
    let data = root.join("gridworld/latent_prefs/calib_alice.csv");
    let model = root.join("models/2d_nav_latent_prefs_acqr/epoch_final.safetensors");
    let dir = tempfile::tempdir().unwrap();
    let run = |extra: &[&str], name: &str| -> (Output, PathBuf, PathBuf) {
        let (json, trace) = (
            dir.path().join(format!("{name}.json")),
            dir.path().join(format!("{name}.csv")),
        );
        let mut args = vec!["--beta", "1.5", "--json", s(&json), "--trace", s(&trace)];
        args.extend_from_slice(extra);
        (replay(s(&model), s(&data), &args), json, trace)
    };
    // The recording is its own population here: a replay share of half of it.
    let adapt = ["--adapt", "--adapt-every", "10", "--adapt-replay", s(&data)];
    let (o, json, trace) = run(&adapt, "first");
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("adaptation "), "{out}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let a = &report["adaptation"];
    let versions = a["took_over_at"].as_array().unwrap().len();
    let refused = a["refused"].as_array().unwrap().len();
    let n = report["n_steps"].as_u64().unwrap() as usize;
    assert!(versions >= 1, "{a}");
    assert_eq!(versions + refused, n / 10, "a round every 10 answers: {a}");
    // The same seed: the same versions, the same bytes.
    let (o, json2, trace2) = run(&adapt, "again");
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        std::fs::read(&json).unwrap(),
        std::fs::read(&json2).unwrap()
    );
    assert_eq!(
        std::fs::read(&trace).unwrap(),
        std::fs::read(&trace2).unwrap()
    );
    // Without --adapt the report has no adaptation and the means differ.
    let (o, plain, plain_trace) = run(&[], "plain");
    assert!(o.status.success(), "{}", stderr(&o));
    let plain: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&plain).unwrap()).unwrap();
    assert!(plain.get("adaptation").is_none());
    assert_ne!(
        std::fs::read(&plain_trace).unwrap(),
        std::fs::read(&trace).unwrap()
    );
    // What it cannot do: one clear line, nothing written.
    // A population of one state column, for a controller of two.
    let wrong = dir.path().join("narrow.csv");
    std::fs::write(&wrong, "traj,t,s0,u0,a0,a1\n0,0,0.1,0.2,0.3,0.4\n").unwrap();
    for (extra, needle) in [
        (vec!["--adapt"], "no --adapt-replay population"),
        (
            vec!["--adapt", "--adapt-every", "0", "--adapt-replay-share", "0"],
            "adapt.every",
        ),
        (
            vec![
                "--adapt",
                "--adapt-replay-share",
                "0.95",
                "--adapt-replay",
                s(&data),
            ],
            "replay_share",
        ),
        (vec!["--adapt-every", "5"], "--adapt"),
        (
            vec!["--adapt", "--adapt-replay", s(&wrong)],
            "replay population",
        ),
    ] {
        let (o, json, trace) = run(&extra, "refused");
        assert!(!o.status.success(), "{extra:?} was accepted");
        let e = stderr(&o);
        assert!(e.contains(needle), "{extra:?}: {e}");
        assert!(
            !json.exists() && !trace.exists(),
            "{extra:?} wrote something"
        );
    }
}

/// `cteleop replay --report DIR` (issue 33, item 5): a self-contained page of the run,
/// every section and a figure per action dimension, shown in Chromium within 2 s. With
/// the features `lerobot` and `onnx` (what CI builds), on a LeRobot dataset with the ONNX
/// export of the authors' goal network; without them, on the CSV the dataset was made
/// from with the network's safetensors.
#[test]
fn replay_writes_a_self_contained_report_of_the_run() {
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures");
    let model = if cfg!(feature = "onnx") {
        fixtures.join("onnx/goal_acqr.onnx")
    } else {
        fixtures.join("paper-data/models/7dof_goal_latent_prefs_acqr/epoch_final.safetensors")
    };
    let data = if cfg!(feature = "lerobot") {
        fixtures.join("recordings/lerobot_v3.0")
    } else {
        fixtures.join("recordings/expected.csv")
    };
    let dir = tempfile::tempdir().unwrap();
    let folder = dir.path().join("my report");
    let json = dir.path().join("run.json");
    let o = replay(
        s(&model),
        s(&data),
        &["--beta", "0.05", "--report", s(&folder), "--json", s(&json)],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let page = folder.join("report.html");
    assert!(
        String::from_utf8_lossy(&o.stdout).contains(&format!("wrote {}", page.display())),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    let run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let html = std::fs::read_to_string(&page).unwrap();
    assert_eq!(teleop_testkit::fetches(&html), None, "self-contained");
    assert!(html.len() < 3_000_000, "{} bytes", html.len());
    for section in teleop_experiments::REPLAY_SECTIONS {
        assert!(html.contains(&format!(">{section}</h2>")), "{section}");
    }
    let engine = run["predictor"]["engine"].as_str().unwrap();
    if cfg!(feature = "onnx") {
        assert_eq!(engine, "onnx-fast-path");
    }
    assert!(html.contains(engine), "the page names the engine {engine}");
    let (steps, flagged) = (
        run["n_steps"].as_u64().unwrap(),
        run["n_flagged"].as_u64().unwrap(),
    );
    assert!(
        html.contains(&format!("{flagged} of {steps} at beta = 0.05")),
        "the flagged steps"
    );
    // Rolling and per-trajectory coverage, seven joints' intervals, the calibration state.
    assert_eq!(html.matches("<figure>").count(), 2 + 7 + 1);
    assert_eq!(html.matches("What to look at").count(), 10);
    page::shows_fast(&page, &dir.path().join("replay.png"));
}

#[test]
fn serve_refuses_a_replay_population_it_could_not_replay_before_it_serves() {
    let dir = tempfile::tempdir().unwrap();
    // A value beyond f32 in row 2: the file reads, its rows could not train.
    let wide = dir.path().join("beyond_f32.csv");
    std::fs::write(
        &wide,
        "traj,t,s0,s1,u0,a0,a1\n0,0,0.1,0.2,0.3,0.4,0.5\n0,1,0.1,1e39,0.3,0.4,0.5\n",
    )
    .unwrap();
    let db = dir.path().join("server.db");
    // A server that starts would serve until killed: give it 20 s to refuse.
    let mut child = Command::new(env!("CARGO_BIN_EXE_cteleop"))
        .args(["serve", "--addr", "127.0.0.1:0", "--db", s(&db)])
        .args(["--adapt-replay", s(&wide)])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let started = std::time::Instant::now();
    while child.try_wait().unwrap().is_none() {
        if started.elapsed() > std::time::Duration::from_secs(20) {
            child.kill().unwrap();
            panic!("serve started with a population it cannot replay");
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let o = child.wait_with_output().unwrap();
    assert!(!o.status.success(), "served a population it cannot replay");
    let e = stderr(&o);
    assert!(
        e.contains("--adapt-replay") && e.contains("beyond_f32.csv"),
        "{e}"
    );
    assert!(e.contains("non-finite value"), "{e}");
    assert!(!e.contains("panicked"), "{e}");
    assert!(!db.exists(), "nothing was written");
}
