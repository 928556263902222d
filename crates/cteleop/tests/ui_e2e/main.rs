//! End-to-end test of the web UI of `cteleop serve` in headless Chromium,
//! driven over the Chrome DevTools protocol (a WebSocket, `tungstenite`).
//!
//! Opens the page on the measured live default method and checks the first
//! steps' intervals are bounded and the 3-D view renders; with beta 0 a flag
//! stops the arm and raises the question, whose answer (a key press) is fed
//! back with the query and holds for the next steps (read back from the
//! server's query log); a query policy other than `always` (`random:0.3`)
//! asks at its own steps, flagged or not, ends the others with no label and
//! counts labels used / steps, while `always` asks only on flags and labels
//! every step; GridWorld asks which way; label mode plays each
//! motion (a click while it plays is not a label), replays it, labels three
//! queries, saves, and calibrates on the saved CSV with `cteleop replay`;
//! a GridWorld recording plays and takes a label too.
//! Chromium is Debian's `chromium` (`.ci/run` installs it); without it the
//! test fails under `CI` and is skipped elsewhere.
//! `CTELEOP_UI_SCREENSHOTS=DIR` saves the screenshots there
//! (docs/ui-teleoperate.png, ui-ask.png, ui-gridworld.png, ui-label.png;
//! and ui-ask-policy.png, the question a query policy asks).
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use serde_json::json;

mod harness;
use harness::*;

#[test]
fn web_ui_asks_for_help_plays_motions_and_labels_them() {
    let found = chromium()
        .ok_or_else(|| "chromium not found (apt-get install chromium, or CTELEOP_CHROMIUM)".into());
    let Some(exe) = teleop_testkit::need("the web UI's end-to-end test", found) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let models = dir.path().join("models");
    std::fs::create_dir_all(&models).unwrap();
    // The authors' trained goal-reaching network (copied into tests/fixtures),
    // or CTELEOP_UI_MODEL.
    let source = std::env::var_os("CTELEOP_UI_MODEL").map_or_else(
        || {
            Path::new(env!("CARGO_MANIFEST_DIR")).join(
                "../../tests/fixtures/paper-data/models/7dof_goal_latent_prefs_acqr/epoch_final.safetensors",
            )
        },
        PathBuf::from,
    );
    let model = models.join("arm_goal.safetensors");
    std::fs::copy(&source, &model).unwrap();
    let grid_model = models.join("grid_untrained.safetensors");
    teleop_model::QuantileController::init(teleop_model::ControllerConfig::GRIDWORLD, 3)
        .unwrap()
        .save(&grid_model)
        .unwrap();
    let data = dir.path().join("data");
    std::fs::create_dir_all(&data).unwrap();
    let csv = data.join("goal_alice.csv");
    generate(
        &[
            "--env",
            "goal",
            "--context",
            "latent-prefs",
            "--who",
            "alice",
            "--scheme",
            "h2",
            "--seed",
            "1",
        ],
        &csv,
    );
    let grid_csv = data.join("grid_alice.csv");
    generate(&["--env", "gridworld", "--who", "alice"], &grid_csv);

    let (_server, addr) = serve(dir.path(), &data);
    let (_chrome, mut cdp) = browser(&exe, &dir.path().join("profile"));
    cdp.call("Page.navigate", json!({"url": format!("http://{addr}/")}));
    cdp.wait_for(
        "the page to load its catalog",
        "document.body.dataset.ready === '1'",
    );
    let shots = std::env::var_os("CTELEOP_UI_SCREENSHOTS").map(PathBuf::from);
    let shot = |name: &str| {
        shots
            .as_ref()
            .map_or_else(|| dir.path().join(name), |d| d.join(name))
    };

    // The controller is listed, and the page opens on the measured live default,
    // saying so, with exact ACQR one click away.
    let listed = cdp.eval(&format!(
        "[...document.getElementById('t-model').options].some(o => o.value === {:?})",
        std::fs::canonicalize(&model).unwrap().to_string_lossy()
    ));
    assert_eq!(listed, json!(true), "the controller is listed in the page");
    let default = teleop_session::LIVE_DEFAULT_METHOD.name();
    assert_eq!(
        cdp.eval("document.getElementById('t-method').value"),
        json!(default)
    );
    let note = cdp.eval("document.getElementById('t-method-note').textContent");
    assert!(
        note.as_str()
            .unwrap()
            .contains("bounded intervals from the first step"),
        "{note}"
    );
    assert_eq!(
        cdp.eval("!!document.getElementById('t-use-exact')"),
        json!(true)
    );
    // The query policy starts at always: every step asked, as before the policies.
    assert_eq!(
        cdp.eval(
            "[document.getElementById('t-query').value, queryPolicy(),\
              document.getElementById('t-query-arg').disabled]"
        ),
        json!(["always", "always", true])
    );

    // 1. A new user drives: the first steps have bounded intervals and are not all flagged.
    start_session(&mut cdp, "arm-goal", "newcomer", "0.05", false);
    assert_eq!(
        cdp.eval("document.getElementById('m-method').textContent"),
        json!(default)
    );
    // Opened without a query (the server's default, always): no labels counter.
    assert_eq!(
        cdp.eval(
            "[T.session.settings.query === undefined, T.policy,\
              document.getElementById('t-labels-kv').classList.contains('hidden')]"
        ),
        json!([true, "always", true])
    );
    hold_until(
        &mut cdp,
        "ArrowUp",
        38,
        "the first steps",
        "Number(document.getElementById('p-u').dataset.points) >= 5",
    );
    cdp.wait_for("the last step", "!T.busy");
    let first = cdp.eval(
        "({ u: T.hist.u.slice(0, 5), kind: T.last.kind, flags: T.hist.flags.slice(0, 5),\
            shown: document.getElementById('m-u').textContent,\
            lambda: document.getElementById('m-lambda').textContent })",
    );
    for u in first["u"].as_array().unwrap() {
        assert!(
            u.as_f64().is_some_and(f64::is_finite),
            "unbounded first step: {first}"
        );
    }
    assert_eq!(first["kind"], json!("Bounded"), "{first}");
    assert_ne!(first["shown"], json!("∞"), "{first}");
    assert!(
        first["lambda"].as_str().unwrap().parse::<f64>().is_ok(),
        "lambda_t shown: {first}"
    );
    assert!(
        first["flags"]
            .as_array()
            .unwrap()
            .iter()
            .any(|f| f == &json!(false)),
        "every first step flagged: {first}"
    );
    // The 3-D view drew the arm (WebGL through SwiftShader in headless Chromium).
    cdp.wait_for(
        "the 3-D view to render",
        "document.getElementById('t-3d').dataset.webgl === '1' && \
         Number(document.getElementById('t-3d').dataset.frames) > 0",
    );
    if shots.is_some() {
        // A longer drive for the picture, heading for the blue goal: forward,
        // then left.
        cdp.eval(
            "(() => { const i = document.getElementById('t-intent'); i.value = '1';\
             i.dispatchEvent(new Event('change')); return true; })()",
        );
        hold(&mut cdp, "ArrowUp", 38, 2000);
        hold(&mut cdp, "ArrowLeft", 37, 1500);
        std::thread::sleep(Duration::from_millis(300));
    }
    cdp.screenshot(&shot("ui-teleoperate.png"));

    // 2. The same user with beta 0: every step is flagged. The first one stops
    // the arm and asks which goal; the answer is fed back with the query.
    start_session(&mut cdp, "arm-goal", "newcomer", "0", true);
    let before = queries(&mut cdp);
    assert_eq!(before["count"], json!(0), "{before}");
    let steps_before = before["steps"].as_u64().unwrap();
    assert!(steps_before >= 5, "{before}");
    let (decided, person) = (
        before["sources"]["decided"].as_u64().unwrap(),
        before["sources"]["person"].as_u64().unwrap(),
    );
    assert_eq!(decided + person, steps_before, "{before}");
    cdp.eval(
        "(() => { const i = document.getElementById('t-intent'); i.value = '0';\
         i.dispatchEvent(new Event('change')); return true; })()",
    );
    let joints = cdp.eval("T.joints.slice()");
    cdp.key("keyDown", "ArrowUp", 38);
    cdp.wait_for(
        "the question",
        "document.getElementById('t-ask').dataset.open === '1'",
    );
    cdp.key("keyUp", "ArrowUp", 38);
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(cdp.eval("T.joints.slice()"), joints, "the arm stopped");
    let asked = cdp.eval(
        "({ q: document.getElementById('t-ask-q').textContent,\
            status: document.getElementById('t-status').textContent,\
            answers: [...document.querySelectorAll('#t-ask-choices button')].map(b => b.dataset.answer) })",
    );
    assert_eq!(
        asked["q"],
        json!("Which goal are you heading for?"),
        "{asked}"
    );
    assert!(
        asked["status"].as_str().unwrap().contains("ask for help"),
        "{asked}"
    );
    assert_eq!(
        asked["answers"],
        json!(["goal:blue", "goal:red", "show-me", "accept"]),
        "{asked}"
    );
    assert_eq!(
        cdp.eval(
            "[document.getElementById('t-ask').dataset.kind,\
              document.getElementById('t-ask-labels').classList.contains('hidden')]"
        ),
        json!(["flagged", true]),
        "always: the question of a flag, with no labels count"
    );
    cdp.screenshot(&shot("ui-ask.png"));
    std::thread::sleep(Duration::from_millis(400)); // the answer takes a moment
    cdp.key("keyDown", "1", 49); // 1: the blue goal
    cdp.key("keyUp", "1", 49);
    cdp.wait_for(
        "the answer to be fed back",
        "document.getElementById('t-fb').dataset.source === 'query' && \
         document.getElementById('m-queries').parentElement.dataset.count === '1'",
    );
    // The next steps are flagged too, but the arm goes where the person said
    // and their feedback is the answer's.
    hold_until(
        &mut cdp,
        "ArrowUp",
        38,
        "three steps after the answer",
        "T.nSteps >= 4",
    );
    cdp.wait_for("the steps to be fed back", "!T.busy && !T.query");
    assert_ne!(
        cdp.eval("T.joints.slice()"),
        joints,
        "the arm moved after the answer"
    );
    let after = queries(&mut cdp);
    assert_eq!(after["count"], json!(1), "{after}");
    let q = &after["queries"][0];
    assert_eq!(q["answer"], json!("goal:blue"), "{after}");
    assert_eq!(q["flagged"], json!(true), "{after}");
    assert_eq!(
        q["t"],
        json!(steps_before),
        "the first step after the restart asked: {after}"
    );
    assert!(q["seconds"].as_f64().unwrap() >= 0.3, "{after}");
    assert_eq!(after["sources"]["decided"], json!(decided), "{after}");
    let answered = after["sources"]["query"].as_u64().unwrap();
    assert!(
        answered >= 3,
        "the answer holds for the next steps: {after}"
    );
    assert_eq!(after["steps"].as_u64().unwrap(), steps_before + answered);
    assert!(after["rate"].as_f64().unwrap() > 0.0);
    let shown = cdp.eval("document.getElementById('m-queries').textContent");
    assert!(shown.as_str().unwrap().starts_with("1 ("), "{shown}");
    // always: every step labelled, every step asked.
    assert_eq!(
        cdp.eval("[T.nLabelled === T.nSteps, T.asked === T.stepsDone]"),
        json!([true, true])
    );
    let goal = cdp.eval("T.targets[Number(document.getElementById('t-intent').value)].answer");
    assert_eq!(
        goal,
        json!("goal:blue"),
        "the answer became the standing goal"
    );
    // And what was fed back from the answer on is the person's step towards the
    // blue goal, not the robot's action: each logged intended action equals
    // the server's damped-least-squares step from that state at that speed.
    let csv_text = cdp.eval(
        "fetch('/v1/sessions/' + T.session.session + '/transitions.csv').then(r => r.text())",
    );
    let mut rows = csv::Reader::from_reader(csv_text.as_str().unwrap().as_bytes());
    let header = rows.headers().unwrap().clone();
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    let blue = cdp.eval("T.targets.find(t => t.answer === 'goal:blue').target");
    let mut checked = 0;
    for r in rows.records() {
        let r = r.unwrap();
        let t: u64 = r[col("t")].parse().unwrap();
        if t < steps_before {
            continue;
        }
        let f = |name: String| r[col(&name)].parse::<f64>().unwrap();
        let joints: Vec<f64> = (0..7).map(|j| f(format!("s{j}"))).collect();
        let (u0, u1) = (f("u0".into()), f("u1".into()));
        let intended: Vec<f64> = (0..7).map(|j| f(format!("a{j}"))).collect();
        let expect = cdp.eval(&format!(
            "api('POST', '/v1/ui/intent', {{ joints: {joints:?}, target: {blue}, step: {} }}).then(r => r.action)",
            u0.hypot(u1) / 10.0
        ));
        for (a, e) in intended.iter().zip(expect.as_array().unwrap()) {
            let e = e.as_f64().unwrap();
            assert!(
                (a - e).abs() <= 1e-12 * e.abs().max(1e-3),
                "step {t}: fed back {intended:?}, blue step {expect}"
            );
        }
        checked += 1;
    }
    assert_eq!(checked, answered, "every answered step checked");

    // "Show me": the person steers the end effector; the steered steps are the
    // answer, the first one carrying the query.
    start_session(&mut cdp, "arm-goal", "shower", "0", true);
    hold_until(
        &mut cdp,
        "ArrowUp",
        38,
        "the question",
        "document.getElementById('t-ask').dataset.open === '1'",
    );
    cdp.key("keyDown", "3", 51); // 3: show me
    cdp.key("keyUp", "3", 51);
    cdp.wait_for(
        "show-me steering",
        "!!T.showMe && !document.getElementById('t-done').classList.contains('hidden')",
    );
    hold_until(&mut cdp, "ArrowLeft", 37, "steered steps", "T.nSteps >= 3");
    cdp.wait_for("the shown steps", "!T.busy");
    cdp.key("keyDown", "Enter", 13);
    cdp.key("keyUp", "Enter", 13);
    cdp.wait_for("show-me to end", "!T.showMe");
    let shown = queries(&mut cdp);
    assert_eq!(shown["count"], json!(1), "{shown}");
    assert_eq!(shown["queries"][0]["answer"], json!("show-me"), "{shown}");
    assert_eq!(shown["sources"]["query"], shown["steps"], "{shown}");
    let went = cdp.eval("[T.ee[1] - T.env.home_ee[1], T.nSteps]");
    assert!(
        went[0].as_f64().unwrap() > 0.002 * went[1].as_f64().unwrap(),
        "the end effector went left (+y) about 3 mm a step as shown: {went}"
    );

    // A query policy, random:0.3: about a third of the steps are asked,
    // flagged or not. With beta 10 no step is flagged: the steps it does not
    // ask end with no label while the arm moves on as decided, and the first
    // it asks raises the question, whose answer is that step's label. Which
    // steps it asks depends on the label seed (0) and t alone.
    let picks: Vec<u64> = (0..400)
        .filter(|&t| teleop_session::label_draw(0, t) < 0.3)
        .take(2)
        .collect();
    let (t0, t1) = (picks[0], picks[1]);
    assert_eq!(set_query(&mut cdp, "random", "0.3"), json!("random:0.3"));
    start_session(&mut cdp, "arm-goal", "sampled", "10", true);
    assert_eq!(
        cdp.eval("[T.session.settings.query, document.getElementById('t-labels').textContent]"),
        json!(["random:0.3", "0 / 0"])
    );
    let home = cdp.eval("T.joints.slice()");
    hold_until(
        &mut cdp,
        "ArrowUp",
        38,
        "the policy's question",
        "document.getElementById('t-ask').dataset.open === '1'",
    );
    let asked = cdp.eval(
        "({ t: T.query.d.t, n: T.nSteps, flagged: T.query.d.flagged, ask: T.query.d.ask,\
            p: T.query.d.label_prob, kind: document.getElementById('t-ask').dataset.kind,\
            q: document.getElementById('t-ask-q').textContent,\
            labels: document.getElementById('t-ask-labels').textContent,\
            counter: document.getElementById('t-labels').textContent,\
            state: document.getElementById('t-status').dataset.state,\
            fb: document.getElementById('t-fb').dataset.source, joints: T.joints.slice() })",
    );
    assert_eq!(
        asked["t"],
        json!(t0),
        "the first step the policy asks: {asked}"
    );
    assert_eq!(asked["n"], json!(t0), "{asked}");
    assert_eq!(asked["flagged"], json!(false), "{asked}");
    assert_eq!(asked["ask"], json!(true), "{asked}");
    assert_eq!(asked["p"], json!(0.3), "{asked}");
    assert_eq!(asked["kind"], json!("policy"), "{asked}");
    assert_eq!(asked["state"], json!("asking"), "{asked}");
    assert_eq!(
        asked["q"],
        json!("Which goal are you heading for?"),
        "{asked}"
    );
    assert_eq!(
        asked["labels"],
        json!(format!("labels 0 / {t0} steps so far")),
        "{asked}"
    );
    assert_eq!(asked["counter"], json!(format!("0 / {t0}")), "{asked}");
    if t0 > 0 {
        assert_eq!(asked["fb"], json!("none"), "no label: {asked}");
        assert_ne!(asked["joints"], home, "the arm moved on: {asked}");
    }
    if shots.is_some() {
        cdp.screenshot(&shot("ui-ask-policy.png"));
    }
    std::thread::sleep(Duration::from_millis(300));
    answer_blue(&mut cdp, "the policy's answer to be fed back", "query");
    assert_eq!(
        cdp.eval("document.getElementById('t-labels').textContent"),
        json!(format!("1 / {}", t0 + 1))
    );
    hold_until(
        &mut cdp,
        "ArrowUp",
        38,
        "the policy's second question",
        "document.getElementById('t-ask').dataset.open === '1'",
    );
    let again = cdp
        .eval("[T.query.d.t, T.query.d.flagged, document.getElementById('t-labels').textContent]");
    assert_eq!(again, json!([t1, false, format!("1 / {t1}")]));
    let sampled = queries(&mut cdp);
    assert_eq!(sampled["count"], json!(1), "{sampled}");
    assert_eq!(sampled["steps"], json!(t1), "{sampled}");
    assert_eq!(sampled["flagged"], json!(0), "{sampled}");
    let q = &sampled["queries"][0];
    assert_eq!(
        (&q["t"], &q["flagged"], &q["answer"]),
        (&json!(t0), &json!(false), &json!("goal:blue")),
        "{sampled}"
    );
    // The one label is the answer's; every other step went with no label
    // (no source), whatever the standing goal.
    assert_eq!(sampled["sources"]["query"], json!(1), "{sampled}");
    assert_eq!(sampled["sources"]["unstated"], json!(t1 - 1), "{sampled}");
    // A flagged step the policy does not ask (beta 0, step 0) still stops the
    // arm and asks for help, as with always; the answer steers the arm and is
    // logged as a query, but the step ends with no label.
    assert!(t0 > 0, "step 0 is not asked at seed 0: {picks:?}");
    start_session(&mut cdp, "arm-goal", "sampled-stop", "0", true);
    hold_until(
        &mut cdp,
        "ArrowUp",
        38,
        "the flag's question",
        "document.getElementById('t-ask').dataset.open === '1'",
    );
    assert_eq!(
        cdp.eval(
            "[T.query.d.t, T.query.d.flagged, T.query.d.ask,\
              document.getElementById('t-ask').dataset.kind]"
        ),
        json!([0, true, false, "flagged"])
    );
    answer_blue(&mut cdp, "the unlabelled answer", "none");
    assert_eq!(
        cdp.eval("[document.getElementById('t-labels').textContent, T.nLabelled, T.holding]"),
        json!(["0 / 1", 0, "goal"])
    );
    assert_eq!(set_query(&mut cdp, "always", ""), json!("always"));

    // GridWorld with beta 0: Space asks which way; an arrow key answers.
    start_session(&mut cdp, "grid-latent", "gridder", "0", true);
    cdp.key("keyDown", " ", 32);
    cdp.key("keyUp", " ", 32);
    cdp.wait_for(
        "the GridWorld question",
        "document.getElementById('t-ask').dataset.open === '1'",
    );
    assert_eq!(
        cdp.eval("document.getElementById('t-ask-q').textContent"),
        json!("Which way did you mean?")
    );
    // Right answers the question; Right again steps and corrects (no
    // question); Space asks again, and 5 answers "go on as it decided".
    for (key, code) in [("ArrowRight", 39), ("ArrowRight", 39), (" ", 32)] {
        std::thread::sleep(Duration::from_millis(300));
        cdp.key("keyDown", key, code);
        cdp.key("keyUp", key, code);
    }
    cdp.wait_for(
        "the second GridWorld question",
        "document.getElementById('t-ask').dataset.open === '1' && T.nSteps === 2",
    );
    cdp.key("keyDown", "5", 53);
    cdp.key("keyUp", "5", 53);
    cdp.wait_for(
        "three GridWorld steps",
        "Number(document.getElementById('p-u').dataset.points) === 3 && !T.busy && !T.query",
    );
    let grid = queries(&mut cdp);
    assert_eq!(grid["count"], json!(2), "{grid}");
    assert_eq!(grid["queries"][0]["answer"], json!("move:right"), "{grid}");
    assert_eq!(grid["queries"][1]["answer"], json!("accept"), "{grid}");
    assert_eq!(grid["sources"]["person"], json!(1), "{grid}");
    if shots.is_some() {
        cdp.screenshot(&shot("ui-gridworld.png"));
    }

    // Label: load the recording; each query plays its motion, then asks.
    cdp.eval(&format!(
        "document.getElementById('tab-label').click();\
         document.getElementById('l-every').value = '20';\
         document.getElementById('l-path').value = {:?};\
         document.getElementById('l-load').click(); true",
        csv.to_string_lossy()
    ));
    cdp.wait_for(
        "the first motion to play",
        "document.getElementById('l-views').dataset.playing === '1'",
    );
    // A click while it plays is not a label yet.
    let joy = |cdp: &mut Cdp| -> Vec<f64> {
        let rect = cdp.eval(
            "(() => { const r = document.getElementById('l-joy').getBoundingClientRect();\
             return [r.left, r.top, r.width, r.height]; })()",
        );
        rect.as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect()
    };
    let r = joy(&mut cdp);
    cdp.click_at(r[0] + r[2] * 0.5, r[1] + r[3] * 0.2);
    assert_eq!(
        cdp.eval("document.getElementById('l-n').textContent"),
        json!("0")
    );
    cdp.wait_for(
        "the motion to finish",
        "document.getElementById('l-views').dataset.plays === '1'",
    );
    let played = cdp.eval("Number(document.getElementById('l-views').dataset.played)");
    assert_eq!(
        played,
        json!(21),
        "the played motion: the query's state and 20 steps on"
    );
    assert_eq!(
        cdp.eval("document.getElementById('l-3d').dataset.webgl"),
        json!("1")
    );
    cdp.eval("document.getElementById('l-replay').click(); true");
    cdp.wait_for(
        "the replay",
        "document.getElementById('l-views').dataset.plays === '2'",
    );
    for (i, (dx, dy)) in [(0.0, -0.6), (-0.5, -0.3), (0.3, 0.2)].iter().enumerate() {
        cdp.wait_for(
            "the motion to be played",
            &format!(
                "document.getElementById('l-views').dataset.ready === '1' && \
                 document.getElementById('l-q').textContent.startsWith('{} /')",
                i + 1
            ),
        );
        if i == 2 {
            cdp.screenshot(&shot("ui-label.png"));
        }
        let r = joy(&mut cdp);
        cdp.click_at(
            r[0] + r[2] * (0.5 + dx / 2.0),
            r[1] + r[3] * (0.5 + dy / 2.0),
        );
        cdp.wait_for(
            "the label to be recorded",
            &format!(
                "document.getElementById('l-n').textContent === '{}' && \
                 document.getElementById('l-q').textContent.startsWith('{} /')",
                i + 1,
                i + 2
            ),
        );
    }
    // Seconds per query run from showing the motion: at least its 1.5 s of playing.
    let secs = cdp.eval("Lb.labels.map(l => l.seconds)");
    for s in secs.as_array().unwrap() {
        assert!(s.as_f64().unwrap() >= 1.5, "{secs}");
    }
    cdp.eval("document.getElementById('l-save').click(); true");
    cdp.wait_for(
        "the labels to be saved",
        "!!document.getElementById('l-result').dataset.csv",
    );
    let saved = cdp.eval("document.getElementById('l-result').dataset.csv");
    let saved = PathBuf::from(saved.as_str().unwrap());
    assert!(saved.starts_with(dir.path().join("labels")));
    let text = std::fs::read_to_string(&saved).unwrap();
    assert!(text.starts_with("user,group,traj,t,s0,"), "{text}");
    assert_eq!(text.lines().count(), 4, "a header and three labels");
    let cost = cdp.eval("document.querySelector('#l-cost tbody tr td').textContent");
    assert_eq!(cost, json!("annotator1"));
    let summary = std::fs::read_to_string(dir.path().join("labels/labeling-cost.csv")).unwrap();
    assert!(summary.contains("annotator1,"), "{summary}");

    // The saved labels calibrate with `cteleop replay`.
    let replay = Command::new(env!("CARGO_BIN_EXE_cteleop"))
        .args(["replay", "--model"])
        .arg(&model)
        .arg("--data")
        .arg(&saved)
        .output()
        .unwrap();
    assert!(
        replay.status.success(),
        "{}",
        String::from_utf8_lossy(&replay.stderr)
    );

    // A GridWorld recording plays its moves the same way.
    cdp.eval(&format!(
        "document.getElementById('l-every').value = '5';\
         document.getElementById('l-still').checked = false;\
         document.getElementById('l-path').value = {:?};\
         document.getElementById('l-load').click(); true",
        grid_csv.to_string_lossy()
    ));
    cdp.wait_for(
        "the GridWorld motion to play",
        "document.getElementById('l-views').className === 'views grid' && \
         document.getElementById('l-views').dataset.ready === '1' && \
         document.getElementById('l-q').textContent.startsWith('1 /')",
    );
    assert_eq!(
        cdp.eval("Number(document.getElementById('l-views').dataset.played)"),
        json!(6),
        "a 5-step query plays its 6 cells"
    );
    let r = joy(&mut cdp);
    cdp.click_at(r[0] + r[2] * 0.8, r[1] + r[3] * 0.5);
    cdp.wait_for(
        "the GridWorld label",
        "document.getElementById('l-n').textContent === '1'",
    );
}
