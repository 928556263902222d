//! `cteleop reproduce --quick` end to end: the report's content, its
//! statistics and the paper's takeaways, checked on the quick run; a second
//! run of the same seed gives the same bytes.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers

use std::process::Command;

mod page;

/// Every `a OP b` the text prints (OP one of `<`, `>`, `=`; `a` the word
/// right before it, `b` the first number within two words after) is true as
/// printed.
fn assert_inequalities_are_true(text: &str) {
    let words: Vec<&str> = text.split_whitespace().collect();
    let number = |w: &str| w.trim_end_matches([',', ';', ')', ':']).parse::<f64>().ok();
    for (i, w) in words.iter().enumerate() {
        if !["<", ">", "="].contains(w) {
            continue;
        }
        // `QR 0.994 > ACQR 0.890`: a number right before the operator (an
        // assignment such as `p = 4.5e-1` has a name there).
        let left = i.checked_sub(1).and_then(|j| number(words[j]));
        let right = words[i + 1..(i + 3).min(words.len())]
            .iter()
            .find_map(|w| number(w));
        let (Some(a), Some(b)) = (left, right) else {
            continue;
        };
        let ok = match *w {
            "<" => a < b,
            ">" => a > b,
            _ => a == b,
        };
        assert!(ok, "{a} {w} {b} is false in: {text}");
    }
}

/// Issue 32 on the quick run: every latent-preference Bob (and, with the
/// authors' data, H2-H4) has the four arms over the seeds; the targets for
/// goal and cup agree with the arms' numbers and the report states them;
/// every arm keeps the label budget; each user has its figure.
fn adaptation_is_measured(results: &serde_json::Value, md: &str, authors: bool) {
    let a = &results["adaptation"];
    let seeds = a["seeds"].as_u64().unwrap();
    assert!(seeds >= 2, "a spread needs seeds");
    assert!(md.contains("## The controller learns its user"));
    let users = a["users"].as_array().unwrap();
    let mut names: Vec<String> = users
        .iter()
        .map(|u| {
            format!(
                "{} {}",
                u["setting"].as_str().unwrap(),
                u["user"].as_str().unwrap()
            )
        })
        .collect();
    names.sort();
    let mut want = vec![
        "cup/latent_prefs bob".to_string(),
        "goal/latent_prefs bob".to_string(),
        "gridworld/latent_prefs bob".to_string(),
    ];
    if authors {
        want.extend(["h2", "h3", "h4"].map(|h| format!("authors' goal reaching {h}")));
        want.sort();
    }
    assert_eq!(names, want);
    for u in users {
        let arms = u["arms"].as_array().unwrap();
        let arm = |k: &str| arms.iter().find(|x| x["arm"] == k).unwrap();
        assert_eq!(arms.len(), 4);
        for x in arms {
            assert_eq!(x["over_time"].as_array().unwrap().len(), 10);
            assert_eq!(
                x["last_third_error_per_seed"].as_array().unwrap().len() as u64,
                seeds
            );
            let used = x["whole"]["labels_used"]["mean"].as_f64().unwrap();
            assert!(
                used <= 0.30,
                "{} {}: {used} of the steps labelled",
                u["setting"],
                x["arm"]
            );
        }
        assert_eq!(arm("no_adaptation")["versions"]["mean"].as_f64(), Some(0.0));
        // Arm (b) once more at the session's default rounds, in its table.
        let d = &u["at_session_defaults"];
        assert_eq!(d["arm"], "uncertainty");
        assert_eq!(
            d["last_third_error_per_seed"].as_array().unwrap().len() as u64,
            seeds
        );
        assert!(md.contains(&format!("| {} |", d["name"].as_str().unwrap())));
        // Stem of the user's figure, as the report links it.
        let stem: String = format!(
            "adaptation_{}_{}",
            u["setting"].as_str().unwrap(),
            u["user"].as_str().unwrap()
        )
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
        assert!(md.contains(&format!("(figures/{stem}.svg)")), "{stem}");
        let setting = u["setting"].as_str().unwrap();
        if setting.starts_with("goal/") || setting.starts_with("cup/") {
            let t = &u["targets"];
            let ratio = arm("uncertainty")["last_third"]["prediction_error"]["mean"]
                .as_f64()
                .unwrap()
                / arm("no_adaptation")["last_third"]["prediction_error"]["mean"]
                    .as_f64()
                    .unwrap();
            assert!((t["error_ratio"].as_f64().unwrap() - ratio).abs() < 1e-12);
            let shortfalls = t["shortfalls"].as_array().unwrap();
            let says = |what: &str| {
                shortfalls
                    .iter()
                    .any(|x| x.as_str().unwrap().contains(what))
            };
            assert_eq!(says("prediction error over the last third"), ratio > 0.5);
            assert_eq!(
                says("flagged rate over the last third"),
                t["flagged_ratio"].as_f64().unwrap() > 0.5
            );
            assert!(
                md.contains(&format!("| {setting} bob | {:.0} % |", 100.0 * ratio)),
                "{setting}"
            );
            // Each paired comparison carries the non-inferiority test, its
            // margin 5 % of the other arm's mean error.
            for p in t["paired"].as_array().unwrap() {
                let theirs = arm(p["against"].as_str().unwrap())["last_third"]["prediction_error"]
                    ["mean"]
                    .as_f64()
                    .unwrap();
                let n = &p["non_inferiority"];
                let margin = n["margin"]
                    .as_f64()
                    .expect("non_inferiority present (3 seeds that vary)");
                assert!((margin - 0.05 * theirs).abs() < 1e-12, "{p}");
                let pvalue = n["test"]["pvalue"].as_f64().unwrap();
                assert_eq!(n["shown"].as_bool(), Some(pvalue < 0.025), "{p}");
            }
        } else {
            assert!(u["targets"].is_null());
        }
    }
}

/// Issue 30's targets on the quick run: the judgement in results.json agrees
/// with its pooled numbers and the report states it; (c) and the budget hold;
/// asking only on flags is shown failing (a).
fn fewer_labels_are_judged(results: &serde_json::Value, md: &str, authors: bool) {
    let f = &results["fewer_labels"];
    assert_eq!(f["label_seeds"].as_u64(), Some(20));
    assert!(md.contains("## Calibrating on a fraction of the labels"));
    assert!(
        md.contains("(figures/fewer_labels_2.svg)"),
        "the simulators' figure"
    );
    let pooled = f["pooled"].as_array().unwrap();
    let find = |group: &str, method: &str, policy: &str| {
        pooled
            .iter()
            .find(|p| p["runs"] == group && p["method"] == method && p["policy"] == policy)
            .unwrap_or_else(|| panic!("{group} {method} {policy}"))
    };
    let cov = |p: &serde_json::Value| p["coverage"]["mean"].as_f64().unwrap();
    // Every policy keeps its budget on the simulators (labels / steps).
    for method in ["acqr", "pid", "iqt"] {
        for (policy, budget) in [("budget:25,100", 0.25), ("random:0.1", 0.1)] {
            let used = find("simulators", method, policy)["label_fraction"]["mean"]
                .as_f64()
                .unwrap();
            assert!((used - budget).abs() < 0.04, "{method} {policy}: {used}");
        }
    }
    if !authors {
        assert!(f["targets"].as_array().unwrap().is_empty());
        return;
    }
    let targets = f["targets"].as_array().unwrap();
    assert_eq!(targets.len(), 3);
    for t in targets {
        let m = t["method"].as_str().unwrap();
        let every = cov(find("human labels H1-H4", m, "always"));
        let budget = cov(find("human labels H1-H4", m, "budget:25,100"));
        let flagged = cov(find("human labels H1-H4", m, "flagged"));
        assert_eq!(t["human_coverage_every_step"].as_f64(), Some(every));
        assert_eq!(t["human_coverage_budget"].as_f64(), Some(budget));
        assert_eq!(
            t["a_holds"].as_bool(),
            Some((budget - every).abs() <= 0.02),
            "{m}"
        );
        // Asking only where flagged never sees the misses it does not flag.
        assert!(
            every - flagged > 0.2,
            "{m}: flagged-only {flagged} vs {every}"
        );
        // (c): the monitor still raises at least 90 % of the every-step flags.
        assert!(t["flags_kept"].as_f64().unwrap() >= 0.9, "{m}: {t}");
        assert_eq!(t["c_holds"].as_bool(), Some(true));
        let used = t["label_fraction"].as_f64().unwrap();
        assert!(
            (0.2..=0.27).contains(&used),
            "{m} used {used} of the labels"
        );
        let outside = t["runs_outside"].as_array().unwrap();
        assert_eq!(t["b_holds"].as_bool(), Some(outside.is_empty()));
        for o in outside {
            let c = o[1].as_f64().unwrap();
            assert!(!(0.85..=0.95).contains(&c), "{m}: {o}");
        }
        // The report says each verdict, with the numbers.
        let verdict = |ok: bool| if ok { "holds" } else { "DOES NOT HOLD" };
        let line = md
            .lines()
            .find(|l| l.starts_with(&format!("| {m} | ")) && l.contains("vs every step"))
            .unwrap_or_else(|| panic!("no targets row for {m}"));
        assert!(
            line.contains(&format!(
                "{}: {budget:.3} vs every step {every:.3}",
                verdict((budget - every).abs() <= 0.02)
            )),
            "{line}"
        );
        assert!(
            line.contains(&format!("{}: outside:", verdict(outside.is_empty()))),
            "{line}"
        );
    }
}

/// The paper's figure claims (issue 34, item 7): the section is in the
/// report; with the authors' data every claim has the paper's words, a rule,
/// one of the three verdicts and its numbers (every printed relation true).
fn figure_claims_are_judged(results: &serde_json::Value, md: &str, authors: bool) {
    assert!(md.contains("## The paper's figures, claim by claim"));
    let claims = results["figure_claims"].as_array().unwrap();
    if !authors {
        assert!(claims.is_empty());
        assert!(md.contains("claim by claim\n\nNot checked"));
        return;
    }
    assert!(claims.len() > 20, "{} figure claims", claims.len());
    for c in claims {
        let verdict = c["verdict"].as_str().unwrap();
        assert!(
            ["holds", "does_not_hold", "cannot_be_judged"].contains(&verdict),
            "{c}"
        );
        for field in ["quote", "rule", "detail", "data", "figure"] {
            assert!(!c[field].as_str().unwrap().is_empty(), "{field}: {c}");
        }
        assert_inequalities_are_true(c["detail"].as_str().unwrap());
        let id = c["id"].as_str().unwrap();
        assert!(md.contains(&format!("\n{id} (")), "{id} not in the report");
    }
    // Claims the issue names, each judged.
    for id in [
        "fig1-cup",
        "fig3-start-end",
        "fig4-alice",
        "fig6-tunnel",
        "t3-h4",
    ] {
        assert!(claims.iter().any(|c| c["id"] == id), "{id}");
    }
}

/// Issue 31, item 2: people fitted to each of the authors' annotators take
/// the input-scheme experiment on our simulator beside our own H1-H4 (with
/// or without the authors' data: the test names the annotations), shown in
/// the simulated schemes table, and Takeaway 3 is judged on them at both
/// betas.
fn fitted_schemes_are_simulated(results: &serde_json::Value, md: &str) {
    let schemes = results["schemes"].as_array().unwrap();
    for a in ["h1", "h2", "h3", "h4"] {
        for goal in ["blue", "red"] {
            for fitted in [false, true] {
                let rows: Vec<_> = schemes
                    .iter()
                    .filter(|s| {
                        s["source"] == "simulated"
                            && s["scheme"] == a
                            && s["goal"] == goal
                            && s["fitted"] == fitted
                    })
                    .collect();
                assert_eq!(
                    rows.len(),
                    3,
                    "{a} {goal} fitted {fitted}: one row per method"
                );
                for r in rows {
                    let c = r["coverage"].as_f64().unwrap();
                    assert!((0.0..=1.0).contains(&c), "{r}");
                    assert!(r["fraction_flagged_at_derived_beta"].as_f64().is_some());
                }
            }
        }
    }
    // Nobody is fitted to H*, and the authors' rows are the real labels.
    assert!(
        !schemes
            .iter()
            .any(|s| s["fitted"] == true && (s["scheme"] == "hstar" || s["source"] == "authors"))
    );
    // The simulated schemes table names the fitted rows by their scheme.
    let table = md
        .split("Coverage per input scheme: simulated people (goal reaching)")
        .nth(1)
        .and_then(|rest| rest.split("\n\n").find(|b| b.starts_with('|')))
        .expect("the simulated schemes table");
    for a in ["fitted:h1", "fitted:h2", "fitted:h3", "fitted:h4", "| h1 |"] {
        assert!(table.contains(a), "{a} not in the simulated schemes table");
    }
    let findings = results["findings"].as_array().unwrap();
    for (id, betas) in [
        ("T3a-fitted", &[serde_json::Value::Null][..]),
        ("T3c-fitted", &["paper".into(), "derived".into()][..]),
    ] {
        for beta in betas {
            let x = one_fitted_finding(findings, id, "simulated", Some(beta));
            assert!(
                x["claim"].as_str().unwrap().contains("fitted:h1"),
                "{id}: {x}"
            );
        }
        assert!(
            md.contains(&format!("**{id} (on our simulators")),
            "{id} on our simulators not in the report"
        );
    }
}

/// The one finding `id` on `source` (at `beta`, when given): a reading of
/// ours with one of the three verdicts.
fn one_fitted_finding<'a>(
    findings: &'a [serde_json::Value],
    id: &str,
    source: &str,
    beta: Option<&serde_json::Value>,
) -> &'a serde_json::Value {
    let found: Vec<&serde_json::Value> = findings
        .iter()
        .filter(|f| f["id"] == id && f["source"] == source && beta.is_none_or(|b| f["beta"] == *b))
        .collect();
    assert_eq!(found.len(), 1, "{id} at {beta:?} on {source} data");
    let x = found[0];
    assert_eq!(x["scope"], "ours", "{id}");
    assert!(
        ["holds", "does_not_hold", "cannot_be_judged"].contains(&x["verdict"].as_str().unwrap()),
        "{id}: {x}"
    );
    x
}

/// Issue 31, items 3 and 4: with the authors' data, each real annotator is
/// predicted leave one out on both goals with finite numbers, the report has
/// the table, and Takeaway 3 is judged on the fitted people.
fn fitted_people_are_validated(results: &serde_json::Value, md: &str, authors: bool) {
    let findings = results["findings"].as_array().unwrap();
    let fitted_ids = ["T3a-fitted", "T3c-fitted"];
    if !authors {
        assert!(results["fitted_people"].is_null());
        assert!(!md.contains("Fitted people, leave one annotator out"));
        assert!(
            !findings.iter().any(
                |f| f["source"] == "authors" && fitted_ids.contains(&f["id"].as_str().unwrap())
            )
        );
        return;
    }
    assert!(md.contains("### Fitted people, leave one annotator out"));
    assert!(md.contains("### Fitted people, each annotator's own fit (in sample)"));
    let f = &results["fitted_people"];
    let people = f["people"].as_u64().unwrap();
    assert!(people > 1, "{people} people");
    let target = f["target"].as_f64().unwrap();
    let rows = f["rows"].as_array().unwrap();
    for (fit, annotators) in [
        ("leave_one_out", &["h2", "h3", "h4"][..]),
        ("in_sample", &["h1", "h2", "h3", "h4"][..]),
    ] {
        for a in annotators {
            for goal in ["blue", "red"] {
                let r = rows
                    .iter()
                    .find(|r| r["fit"] == fit && r["annotator"] == *a && r["goal"] == goal)
                    .unwrap_or_else(|| panic!("no {fit} row for {a} {goal}"));
                for k in ["qr_coverage", "acqr_coverage", "fraction_flagged"] {
                    let p = &r[k];
                    let mean = p["predicted"]["mean"].as_f64().unwrap();
                    let sd = p["predicted"]["sd"].as_f64().unwrap();
                    let real = p["real"].as_f64().unwrap();
                    assert!(
                        (0.0..=1.0).contains(&mean) && sd.is_finite(),
                        "{fit} {a} {goal} {k}: {p}"
                    );
                    // The real number is the authors' human-label replay's.
                    let method = if k == "qr_coverage" {
                        "qr-paper"
                    } else {
                        "acqr-paper"
                    };
                    let s = results["schemes"]
                        .as_array()
                        .unwrap()
                        .iter()
                        .find(|s| {
                            s["source"] == "authors"
                                && s["scheme"] == *a
                                && s["goal"] == goal
                                && s["method"] == method
                        })
                        .unwrap();
                    let field = if k == "fraction_flagged" {
                        k
                    } else {
                        "coverage"
                    };
                    assert_eq!(s[field].as_f64(), Some(real), "{fit} {a} {goal} {k}");
                    // The table marks exactly the differences beyond the target.
                    let d = p["difference"].as_f64().unwrap();
                    let cell = format!("{d:+.3} (miss)");
                    if (d.abs() > target) != md.contains(&cell) {
                        panic!(
                            "{fit} {a} {goal} {k}: {d} against target {target}, the report's mark disagrees"
                        );
                    }
                }
            }
        }
    }
    assert_eq!(rows.len(), 3 * 2 + 4 * 2);
    for id in fitted_ids {
        one_fitted_finding(findings, id, "authors", None);
        assert!(
            md.contains(&format!("**{id} (on the authors' data")),
            "{id} not in the report"
        );
    }
}

/// The report's first screen in headless Chromium (issue 33, items 1 and 2): a 1440 x 900
/// screenshot (saved to `$CTELEOP_REPORT_SCREENSHOT` when set, as docs/report.png is
/// made), the first contentful paint within 2 s, and the scorecard, the headline table
/// and the figure of Alice against Bob all above the fold. Skipped without Chromium,
/// failed under CI.
fn first_screen(page: &std::path::Path) {
    let shot = std::env::var_os("CTELEOP_REPORT_SCREENSHOT").map_or_else(
        || page.with_file_name("report.png"),
        std::path::PathBuf::from,
    );
    let Some(chromium) = page::shows_fast(page, &shot) else {
        return;
    };
    for selector in ["table.score", ".beside table", ".beside figure"] {
        let bottom =
            teleop_testkit::retry(3, || teleop_testkit::bottom_px(&chromium, page, selector))
                .unwrap();
        assert!(
            bottom <= 900.0,
            "{selector} ends {bottom} px down, below the first screen"
        );
    }
}

#[test]
fn quick_reproduction_writes_a_complete_report_and_checks_the_findings() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    // A labels folder as the web UI's label mode leaves it: one session's per-query timings.
    let labels = dir.path().join("labels");
    std::fs::create_dir(&labels).unwrap();
    std::fs::write(
        labels.join("ann-1700000000000-cost.csv"),
        "person,query,group,traj,t,seconds\nann,0,blue,0,0,3.5\nann,1,blue,0,1,5.0\n",
    )
    .unwrap();
    // The authors' data as a user names it (tests run in the crate's folder, where the
    // default ../shared/paper-data is not): here, which CI guarantees, or skipped.
    let paper_data = teleop_testkit::paper_data("the takeaways on the authors' data");
    let run = |out: &std::path::Path| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_cteleop"));
        c.args(["reproduce", "--quick", "--seed", "0", "--out"])
            .arg(out)
            .arg("--labels")
            .arg(&labels);
        match &paper_data {
            Some(dir) => c.arg("--paper-data").arg(dir),
            // Without the authors' data, the fitted people come from the annotations copied
            // into the fixtures.
            None => c
                .arg("--no-paper-data")
                .arg("--annotations")
                .arg(teleop_testkit::fixture("paper-data").join("human_annotations")),
        };
        c.stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("the binary runs")
    };
    // Two runs of the same seed at once (the second is compared byte for byte below): each
    // keeps about 1.5 of 2 cores busy, so together they take less than one after the other.
    let again = dir.path().join("again");
    let (first, second) = (run(&out), run(&again));
    let o = first.wait_with_output().expect("the first run ends");
    let o2 = second.wait_with_output().expect("the second run ends");
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{}\n{stdout}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(stdout.contains("report.html"), "{stdout}");
    // The run says first where the authors' data came from, or that it has none.
    let stderr = String::from_utf8_lossy(&o.stderr);
    let first = stderr.lines().next().unwrap_or("");
    assert!(first.starts_with("authors' data: "), "{stderr}");
    assert_eq!(
        first.contains("simulators only"),
        paper_data.is_none(),
        "{first}"
    );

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
    // The five takeaways, each checked on the simulators (and on the authors' data when it is
    // here, which CI guarantees), with a verdict and its numbers.
    let paper_data = paper_data.is_some();
    let findings = results["findings"].as_array().unwrap();
    let ids = [
        "T1a",
        "T1a-wider",
        "T1b",
        "T2",
        "T2-wider",
        "T3a",
        "T3b",
        "T3a-red",
        "T3b-red",
        "T3c",
        "T3c-red",
        "T3c-red-order",
        "T4a",
        "T4b",
        "T5",
        "T5-wider",
        "T5-trajectories",
    ];
    let mut sources = vec!["simulated"];
    if paper_data {
        sources.push("authors");
    }
    for source in &sources {
        for id in ids {
            let of: Vec<_> = findings
                .iter()
                .filter(|f| f["source"] == *source && f["id"] == id)
                .collect();
            assert!(!of.is_empty(), "{id} on {source} data is missing");
            for f in of {
                let verdict = f["verdict"].as_str().unwrap();
                assert!(
                    ["holds", "does_not_hold", "cannot_be_judged"].contains(&verdict),
                    "{f}"
                );
                let detail = f["detail"].as_str().unwrap();
                assert!(!detail.is_empty(), "{f}");
                assert_eq!(verdict == "does_not_hold", detail.contains("FAILS "), "{f}");
                assert_inequalities_are_true(detail);
                assert_inequalities_are_true(f["claim"].as_str().unwrap());
                // The takeaway it reads, and whose reading it is: a reading at the derived
                // beta is never the paper's.
                let n = id[1..2].parse::<u64>().unwrap();
                assert_eq!(f["takeaway"].as_u64(), Some(n), "{f}");
                let scope = f["scope"].as_str().unwrap();
                assert!(["paper", "ours"].contains(&scope), "{f}");
                if f["beta"] == "derived" {
                    assert_eq!(scope, "ours", "{f}");
                }
            }
        }
        // Every takeaway is judged in the paper's scope first, on every source.
        for n in 1..=5 {
            assert!(
                findings
                    .iter()
                    .any(|f| f["source"] == *source && f["takeaway"] == n && f["scope"] == "paper"),
                "takeaway {n} has no paper-scope claim on {source} data"
            );
        }
    }
    // The paper's sentences, quoted in the report before their verdicts.
    let report_md = std::fs::read_to_string(out.join("report.md")).unwrap();
    let takeaways = results["takeaways"].as_array().unwrap();
    assert_eq!(takeaways.len(), 5);
    for t in takeaways {
        let quote = t["quote"].as_str().unwrap();
        assert!(quote.len() > 40, "{t}");
        assert!(
            report_md.contains(&format!("The paper: \"{quote}\"")),
            "{quote}"
        );
    }
    assert!(
        report_md.contains("In the paper's scope:") && report_md.contains("Ours (wider readings):")
    );
    assert!(report_md.contains("Where the paper disagrees with itself"));
    if paper_data {
        // GridWorld's Bob is the other training preference: named and left out of T2.
        let t2 = findings
            .iter()
            .find(|f| f["source"] == "authors" && f["id"] == "T2")
            .unwrap();
        assert!(
            t2["detail"]
                .as_str()
                .unwrap()
                .contains("left out: gridworld/latent_prefs"),
            "{t2}"
        );
        // The paper's own values to its own digits: "1.0", "<0.001".
        assert!(
            report_md.contains("1.000 (1.0)"),
            "the ensemble's published coverage as printed"
        );
        assert!(report_md.contains("p <0.001"));
        assert!(
            report_md.contains("beta 1.0: 0.945 (<0.001) vs 0.0725 (0.1927)"),
            "the paper's error-table cell to its own digits"
        );
    }
    // Claims that depend on the monitor's threshold are judged at both on the simulators.
    for id in ["T2", "T3c", "T5"] {
        for beta in ["paper", "derived"] {
            assert!(
                findings
                    .iter()
                    .any(|f| f["source"] == "simulated" && f["id"] == id && f["beta"] == beta),
                "{id} at the {beta} beta"
            );
        }
    }
    // The verdicts agree with the runs table: T1a (QR below ACQR for every in-distribution
    // user) recomputed from the runs. The paper's ACQR and QR are its published loops.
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
    // A difference within the 0.01 coverage tolerance is a tie.
    let (mut below, mut above) = (0, 0);
    for env in ["gridworld", "goal", "cup"] {
        for context in ["latent_prefs", "control_prec"] {
            let d = coverage(env, context, "alice", "acqr-paper")
                - coverage(env, context, "alice", "qr-paper");
            below += usize::from(d > 0.01);
            above += usize::from(d < -0.01);
        }
    }
    let t1a = if above > 0 {
        "does_not_hold"
    } else if below > 0 {
        "holds"
    } else {
        "cannot_be_judged"
    };
    let verdict = |id: &str| {
        findings
            .iter()
            .find(|f| f["source"] == "simulated" && f["id"] == id)
            .unwrap()["verdict"]
            .as_str()
            .unwrap()
            .to_string()
    };
    assert_eq!(verdict("T1a-wider"), t1a);
    assert_eq!(
        verdict("T1b"),
        "holds",
        "ACQR near target in distribution on the quick run"
    );
    // No t-test's degrees of freedom exceed the user's distinct steps: pooled networks are
    // replicates of the same steps, tested one network at a time.
    let derived = results["runs_at_derived_beta"].as_array().unwrap();
    assert_eq!(
        derived.len(),
        9,
        "the paper's ACQR per user at the derived beta"
    );
    let mut tests = 0;
    for r in runs.iter().chain(derived) {
        let e = &r["error_test"];
        let steps = e["distinct_steps"].as_f64().unwrap();
        for kind in ["student", "welch"] {
            if let Some(df) = e[kind]["median"]["df"].as_f64() {
                assert!(df <= steps - 2.0, "{kind} df {df} over {steps} steps: {r}");
                tests += 1;
            }
        }
        if r["per_network"].as_array().unwrap().len() > 1 {
            assert!(
                r["report"]["ttest"].is_null(),
                "a pooled summary carries no t-test"
            );
        }
    }
    assert!(tests > 20, "{tests} tests");
    // Each setting has both thresholds.
    let betas = results["betas"].as_array().unwrap();
    assert_eq!(betas.len(), 6);
    for b in betas {
        let d = b["derived"].as_f64().unwrap();
        assert!(d.is_finite() && d > 0.0, "{b}");
        // Its bootstrap interval over the held-out trajectories.
        let i = b["interval"].as_array().unwrap();
        let (lo, hi) = (i[0].as_f64().unwrap(), i[1].as_f64().unwrap());
        assert!(lo.is_finite() && lo <= hi && lo > 0.0, "{b}");
        assert_eq!(b["resamples"], 1000);
    }
    // The live default chosen leave one data set out, when there are two.
    let held_out = results["live_default"]["held_out"].as_array().unwrap();
    assert_eq!(held_out.len(), if paper_data { 2 } else { 0 });
    // Beside every step-level test: the distinct-step moments it is about and the
    // trajectory-level test (or why there is none), networks testable counted.
    for r in runs.iter().chain(derived) {
        let e = &r["error_test"];
        if !e["student"].is_null() {
            let m = e["moments"].as_array().unwrap();
            assert!(m[0]["n"].as_u64().unwrap() >= 2, "{e}");
            assert_eq!(e["student"]["n_networks"], e["n_networks"], "{e}");
        }
        if let Some(df) = e["trajectory"]["median"]["df"].as_f64() {
            assert!(df < e["max_trajectories"].as_f64().unwrap(), "{e}");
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
    fewer_labels_are_judged(&results, &md, paper_data);
    adaptation_is_measured(&results, &md, paper_data);
    figure_claims_are_judged(&results, &md, paper_data);
    fitted_people_are_validated(&results, &md, paper_data);
    fitted_schemes_are_simulated(&results, &md);
    // Issue 31: a residual figure per annotator in the fitted-people part of
    // the report (the annotations are here with the authors' data, or named).
    let fitted_at = md
        .find("### Fitted people: each annotator's residuals under its own fit")
        .expect("the residual figures' heading");
    assert!(fitted_at < md.find("## Figures").unwrap());
    for a in ["h1", "h2", "h3", "h4"] {
        assert!(
            md.contains(&format!("![residuals_{a}](figures/residuals_{a}.svg)")),
            "{a}'s residual figure"
        );
        let svg = std::fs::read_to_string(out.join(format!("figures/residuals_{a}.svg"))).unwrap();
        assert!(
            svg.contains("residual (stick units)"),
            "{a}: the axis label"
        );
    }
    // Takeaway 4 on both ensembles of the authors' weights: the published
    // combination and a per-joint mixture of the same members.
    for id in ["T4a-mixture", "T4b-mixture"] {
        assert_eq!(
            findings
                .iter()
                .any(|f| f["source"] == "authors" && f["id"] == id),
            paper_data,
            "{id}"
        );
    }
    assert_eq!(md.contains("Ensemble as a per-joint mixture"), paper_data);
    // The notes on the authors' data, found by comparing rows.
    assert_eq!(md.contains("## Notes on the authors' data"), paper_data);
    if paper_data {
        assert!(md.contains(
            "cup7dof/latent_prefs/calib_alice.csv and cup7dof/latent_prefs/calib_bob.csv are the same file"
        ));
        assert!(md.contains("hold the same 2043 rows in the same order"));
    }
    let schemes = "Coverage per input scheme";
    for caption in teleop_experiments::PAPER_TABLES.into_iter().chain([
        schemes,
        "Monitor thresholds",
        "Per-trajectory coverage",
        "Pooled GridWorld networks",
    ]) {
        assert!(md.contains(caption), "report.md lacks `{caption}`");
    }
    // Welch beside Student, and an empty group reads as such, never NaN.
    assert!(md.contains("T-test (Student) | T-test (Welch)"));
    assert!(!md.contains("NaN"), "report.md prints NaN");
    assert!(md.contains("### Labeling Cost"));
    assert!(md.contains("| H2 | 10 |"), "the paper's labeling cost");
    assert!(
        md.contains("| ann | - | 4.2 (median 4.2, 2 queries) |"),
        "our labeling cost from --labels"
    );
    assert!(md.contains("Findings: the paper's five takeaways"));
    assert!(md.contains("(on our simulators"));
    // The paper's value stands beside ours: e.g. its ACQR goal coverage for Alice.
    assert!(md.contains("(0.919)"), "the paper's values are shown");
    assert!(md.contains("GridWorld rows pool"), "the pooling is stated");

    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(html.contains("<svg") && html.contains("</html>"));
    // Self-contained: no scripts, stylesheets or images fetched from anywhere; the grid
    // figures' PNGs are data URIs.
    assert_eq!(teleop_testkit::fetches(&html), None, "report.html fetches");
    assert!(
        html.contains("href=\"data:image/png;base64,"),
        "rasterised maps"
    );
    // Issue 33, items 1-3: at most 3 MB; the first screen holds the scorecard, the headline
    // table and, beside it, Alice against Bob; every figure has a caption saying what to
    // look at.
    assert!(
        html.len() <= 3_000_000,
        "report.html is {} bytes",
        html.len()
    );
    let glance = if paper_data {
        "glance_authors"
    } else {
        "glance_ours"
    };
    assert!(md.contains(&format!("(figures/{glance}.svg)")), "{glance}");
    let figures = md.matches("](figures/").count();
    assert_eq!(
        md.matches("What to look at").count(),
        figures,
        "a caption each"
    );
    first_screen(&out.join("report.html"));
    let figure = |name: &str| out.join("figures").join(format!("{name}.svg"));
    // The joystick uncertainty map (fig. 1) for goal reaching and cup grasping, ours and,
    // with the authors' data, theirs.
    let mut expected = vec![
        "joystick_goal_latent_prefs_alice_ours",
        "joystick_cup_latent_prefs_alice_ours",
        "dtrain_gridworld_latent_prefs",
        "dtrain_cup_control_prec",
        "goal_latent_prefs_bob_rolling",
        "flags_simulated_blue_paper_beta",
        "flags_simulated_red_derived_beta",
        "trajectory_coverage_simulated",
    ];
    if paper_data {
        expected.extend([
            "joystick_authors_goal_latent_prefs_alice",
            "joystick_authors_cup_latent_prefs_alice",
            "authors_dtrain_gridworld_control_prec",
            "authors_goal_latent_prefs_bob_path",
            "flags_authors_red_paper_beta",
            "trajectory_coverage_authors",
        ]);
        assert!(md.contains("Leave one scheme out"));
        assert!(md.contains("(on the authors' data"));
        // The web UI's default method is the one the cold-start measurement
        // picks on both data sets (its table is in the report).
        assert_eq!(
            results["live_default"]["chosen"],
            teleop_session::LIVE_DEFAULT_METHOD.name(),
            "{}",
            results["live_default"]
        );
        assert!(md.contains("The method a live session starts with"));
    }
    for name in expected {
        let svg =
            std::fs::read_to_string(figure(name)).unwrap_or_else(|e| panic!("{name}.svg: {e}"));
        assert!(svg.starts_with("<svg") && svg.contains("</svg>"), "{name}");
        assert!(
            md.contains(&format!("(figures/{name}.svg)")),
            "{name} not in the report"
        );
    }
    assert!(md.contains("joystick uncertainty map"));
    assert!(
        out.join("models/goal_latent_prefs/controller.safetensors")
            .is_file()
    );

    // The same seed gives the same bytes: results, report, every figure and model.
    assert!(
        o2.status.success(),
        "{}",
        String::from_utf8_lossy(&o2.stderr)
    );
    let mut files = vec![
        "results.json".to_string(),
        "report.md".into(),
        "report.html".into(),
        "models/goal_latent_prefs/controller.safetensors".into(),
        "models/gridworld_latent_prefs/controller_63.safetensors".into(),
    ];
    for f in std::fs::read_dir(out.join("figures")).unwrap() {
        let name = f.unwrap().file_name().into_string().unwrap();
        files.push(format!("figures/{name}"));
    }
    for f in &files {
        let (a, b) = (std::fs::read(out.join(f)), std::fs::read(again.join(f)));
        assert!(
            a.is_ok() && a.ok() == b.ok(),
            "{f} differs between two runs of seed 0"
        );
    }
}

#[test]
fn a_missing_labels_folder_fails_before_any_training() {
    let dir = tempfile::tempdir().unwrap();
    let started = std::time::Instant::now();
    let o = Command::new(env!("CARGO_BIN_EXE_cteleop"))
        .args(["reproduce", "--quick", "--out"])
        .arg(dir.path().join("out"))
        .arg("--labels")
        .arg(dir.path().join("no-such-folder"))
        .output()
        .expect("the binary runs");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(stderr.contains("no-such-folder"), "{stderr}");
    assert!(started.elapsed().as_secs() < 10, "it trained first");
    assert!(!dir.path().join("out/models").exists());
}
