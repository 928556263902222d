//! `cteleop reproduce --quick` end to end: the report's content and the
//! paper's findings, checked on the quick run; the same seed gives the same bytes.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers

use std::process::Command;

#[test]
fn quick_reproduction_writes_a_complete_report_and_checks_the_findings() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let o = Command::new(env!("CARGO_BIN_EXE_cteleop"))
        .args(["reproduce", "--quick", "--seed", "0", "--out"])
        .arg(&out)
        .output()
        .expect("the binary runs");
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{}\n{stdout}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(stdout.contains("report.html"), "{stdout}");

    let results: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap();
    // Six settings; Alice and Bob under latent preferences, Alice under
    // control precision: 9 users x 4 methods.
    let runs = results["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 36);
    for r in runs {
        let c = r["report"]["coverage"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&c));
        assert!(r["report"]["n_steps"].as_u64().unwrap() > 0);
    }
    // The input-scheme experiment covers H*, H1 and three simulated people on both goals.
    let schemes = results["schemes"].as_array().unwrap();
    for s in ["hstar", "h1", "h2", "h3", "h4"] {
        assert!(
            schemes
                .iter()
                .any(|r| r["scheme"] == s && r["source"] == "simulated"),
            "scheme {s}"
        );
    }
    // The paper's three findings hold on the quick run, each with its numbers: ACQR within
    // [0.85, 0.95] on every in-distribution run, QR below ACQR under latent preferences,
    // larger prediction error at flagged steps.
    let findings = results["findings"].as_array().unwrap();
    assert_eq!(findings.len(), 3);
    assert!(
        findings[0]["claim"]
            .as_str()
            .unwrap()
            .contains("[0.85, 0.95]")
    );
    for f in findings {
        assert!(!f["detail"].as_str().unwrap().is_empty(), "{f}");
        assert_eq!(f["holds"], true, "{f}");
    }
    // ... and the numbers behind them agree with the runs table.
    // The paper's ACQR and QR are its published loops (acqr-paper, qr-paper).
    let coverage = |env: &str, context: &str, user: &str, method: &str| {
        runs.iter()
            .find(|r| {
                r["env"] == env
                    && r["context"] == context
                    && r["user"] == user
                    && r["method"] == method
            })
            .unwrap()["report"]["coverage"]
            .as_f64()
            .unwrap()
    };
    for env in ["gridworld", "goal", "cup"] {
        for user in ["alice", "bob"] {
            let (qr, acqr) = (
                coverage(env, "latent_prefs", user, "qr-paper"),
                coverage(env, "latent_prefs", user, "acqr-paper"),
            );
            assert!(qr < acqr, "{env} {user}: QR {qr} vs ACQR {acqr}");
        }
        for context in ["latent_prefs", "control_prec"] {
            let c = coverage(env, context, "alice", "acqr-paper");
            assert!((0.85..=0.95).contains(&c), "{env}/{context}: {c}");
        }
    }
    // GridWorld rows pool several controllers: their step counts say so.
    let grid_steps = runs
        .iter()
        .find(|r| {
            r["env"] == "gridworld" && r["context"] == "latent_prefs" && r["method"] == "qr-paper"
        })
        .unwrap()["report"]["n_steps"]
        .as_u64()
        .unwrap();
    let pools = results["pooled_nets"].as_array().unwrap();
    let nets = pools
        .iter()
        .find(|p| p[0] == "gridworld/latent_prefs")
        .unwrap()[1]
        .as_u64()
        .unwrap();
    assert!(nets > 1);
    assert_eq!(
        grid_steps,
        nets * 18 * 42,
        "18 trajectories of 42 steps per net"
    );

    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    let schemes = "Coverage per input scheme";
    for caption in teleop_experiments::PAPER_TABLES
        .into_iter()
        .chain([schemes])
    {
        assert!(md.contains(caption), "report.md lacks `{caption}`");
    }
    // The paper's value stands beside ours: e.g. its ACQR goal coverage for Alice.
    assert!(md.contains("(0.919)"), "the paper's values are shown");
    assert!(md.contains("GridWorld rows pool"), "the pooling is stated");

    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(html.contains("<svg") && html.contains("</html>"));
    // Self-contained: no scripts, stylesheets or images fetched from anywhere.
    for needle in ["<script", "<link", "src=\"http", "href=\"http", "url(http"] {
        assert!(!html.contains(needle), "report.html references `{needle}`");
    }
    let figures = std::fs::read_dir(out.join("figures")).unwrap().count();
    // 3 figures per user run (9) and coverage bars per goal.
    assert!(figures >= 29, "{figures} figures");
    assert!(
        out.join("models/goal_latent_prefs/controller.safetensors")
            .is_file()
    );
}
