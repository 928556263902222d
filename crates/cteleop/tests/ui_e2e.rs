//! End-to-end test of the web UI of `cteleop serve` in headless Chromium,
//! driven over the Chrome DevTools protocol (a WebSocket, `tungstenite`).
//!
//! Opens the page on the measured live default method and checks the first
//! steps' intervals are bounded and the 3-D view renders; with beta 0 a flag
//! stops the arm and raises the question, whose answer (a key press) is fed
//! back with the query and holds for the next steps (read back from the
//! server's query log); GridWorld asks which way; label mode plays each
//! motion (a click while it plays is not a label), replays it, labels three
//! queries, saves, and calibrates on the saved CSV with `cteleop replay`;
//! a GridWorld recording plays and takes a label too.
//! Chromium is Debian's `chromium` (`.ci/run` installs it); without it the
//! test fails under `CI` and is skipped elsewhere.
//! `CTELEOP_UI_SCREENSHOTS=DIR` saves the screenshots there
//! (docs/ui-teleoperate.png, ui-ask.png, ui-gridworld.png, ui-label.png).
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers

use std::io::{BufRead, BufReader};
use std::net::{SocketAddr, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::{Value, json};
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

const TIMEOUT: Duration = Duration::from_secs(30);

struct Killed(Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn chromium() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("CTELEOP_CHROMIUM") {
        return Some(PathBuf::from(p));
    }
    let path = std::env::var_os("PATH")?;
    for name in ["chromium", "chromium-browser", "google-chrome"] {
        for dir in std::env::split_paths(&path) {
            let p = dir.join(name);
            if p.is_file() {
                return Some(p);
            }
        }
    }
    None
}

/// Spawns `child`, returns it and the first line of `stream` (stdout or
/// stderr) satisfying `pick`.
fn first_line(
    mut child: Child,
    stderr: bool,
    pick: fn(&str) -> Option<String>,
) -> (Killed, String) {
    let (tx, rx) = std::sync::mpsc::channel();
    let out: Box<dyn std::io::Read + Send> = if stderr {
        Box::new(child.stderr.take().unwrap())
    } else {
        Box::new(child.stdout.take().unwrap())
    };
    std::thread::spawn(move || {
        let mut sent = false;
        for line in BufReader::new(out).lines() {
            let Ok(line) = line else { break };
            if !sent && let Some(v) = pick(&line) {
                let _ = tx.send(v);
                sent = true;
            }
        }
    });
    let v = rx
        .recv_timeout(TIMEOUT)
        .expect("the process printed its address");
    (Killed(child), v)
}

fn serve(dir: &Path, data: &Path) -> (Killed, SocketAddr) {
    let child = Command::new(env!("CARGO_BIN_EXE_cteleop"))
        .args(["serve", "--addr", "127.0.0.1:0", "--db"])
        .arg(dir.join("ui.db"))
        .arg("--models")
        .arg(dir.join("models"))
        .arg("--data")
        .arg(data)
        .arg("--labels")
        .arg(dir.join("labels"))
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let (child, line) = first_line(child, false, |l| {
        l.strip_prefix("listening on http://")
            .and_then(|r| r.split_whitespace().next())
            .map(str::to_string)
    });
    (child, line.parse().unwrap())
}

/// A minimal DevTools client: one page session, commands answered in order.
struct Cdp {
    ws: WebSocket<MaybeTlsStream<TcpStream>>,
    next: u64,
    session: String,
}

impl Cdp {
    fn raw(&mut self, method: &str, params: Value, session: Option<&str>) -> Value {
        self.next += 1;
        let id = self.next;
        let mut msg = json!({"id": id, "method": method, "params": params});
        if let Some(s) = session {
            msg["sessionId"] = json!(s);
        }
        self.ws.send(Message::Text(msg.to_string().into())).unwrap();
        loop {
            let m = self.ws.read().unwrap();
            let Message::Text(t) = m else { continue };
            let v: Value = serde_json::from_str(&t).unwrap();
            if v["id"].as_u64() == Some(id) {
                assert!(v.get("error").is_none(), "{method} failed: {v}");
                return v["result"].clone();
            }
        }
    }

    fn call(&mut self, method: &str, params: Value) -> Value {
        let s = self.session.clone();
        self.raw(method, params, Some(&s))
    }

    fn eval(&mut self, js: &str) -> Value {
        let r = self.call(
            "Runtime.evaluate",
            json!({"expression": js, "returnByValue": true, "awaitPromise": true}),
        );
        assert!(r.get("exceptionDetails").is_none(), "{js}: {r}");
        r["result"]["value"].clone()
    }

    fn wait_for(&mut self, what: &str, js: &str) {
        let start = Instant::now();
        while start.elapsed() < TIMEOUT {
            // While the page loads, the expression may throw: not yet.
            let r = self.call(
                "Runtime.evaluate",
                json!({"expression": js, "returnByValue": true, "awaitPromise": true}),
            );
            if r["result"]["value"] == json!(true) {
                return;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        let seen = self.eval(
            "['t-msg', 't-status', 'l-msg', 'l-result', 'l-q'].map(id => id + ': ' + \
             document.getElementById(id).textContent).join(' | ') + ' | points ' + \
             document.getElementById('p-u').dataset.points",
        );
        panic!("timed out waiting for {what} ({js}); the page shows {seen}");
    }

    fn key(&mut self, kind: &str, key: &str, code: u32) {
        self.call(
            "Input.dispatchKeyEvent",
            json!({"type": kind, "key": key, "code": key, "windowsVirtualKeyCode": code}),
        );
    }

    fn click_at(&mut self, x: f64, y: f64) {
        for kind in ["mousePressed", "mouseReleased"] {
            self.call(
                "Input.dispatchMouseEvent",
                json!({"type": kind, "x": x, "y": y, "button": "left", "buttons": 1, "clickCount": 1}),
            );
        }
    }

    fn screenshot(&mut self, path: &Path) {
        let r = self.call("Page.captureScreenshot", json!({"format": "png"}));
        let png = base64_decode(r["data"].as_str().unwrap());
        assert!(png.starts_with(b"\x89PNG"));
        std::fs::write(path, png).unwrap();
    }
}

fn base64_decode(s: &str) -> Vec<u8> {
    let val = |c: u8| match c {
        b'A'..=b'Z' => c - b'A',
        b'a'..=b'z' => c - b'a' + 26,
        b'0'..=b'9' => c - b'0' + 52,
        b'+' => 62,
        b'/' => 63,
        _ => panic!("not base64: {c}"),
    };
    let bytes: Vec<u8> = s.bytes().filter(|&c| c != b'=' && c != b'\n').collect();
    let mut out = Vec::with_capacity(bytes.len() * 3 / 4);
    for chunk in bytes.chunks(4) {
        let mut acc = 0u32;
        for (i, &c) in chunk.iter().enumerate() {
            acc |= u32::from(val(c)) << (18 - 6 * i);
        }
        let n = chunk.len() - 1;
        for i in 0..n {
            out.push((acc >> (16 - 8 * i)) as u8);
        }
    }
    out
}

fn browser(exe: &Path, profile: &Path) -> (Killed, Cdp) {
    let child = Command::new(exe)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            // WebGL (the 3-D view) on Chromium's software renderer: without a
            // GPU, headless Chromium refuses WebGL unless told to use SwiftShader.
            "--enable-unsafe-swiftshader",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--no-first-run",
            "--disable-dev-shm-usage",
            "--hide-scrollbars",
            "--remote-debugging-port=0",
            "--window-size=1440,900",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg("about:blank")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (child, url) = first_line(child, true, |l| {
        l.find("ws://").map(|i| l[i..].trim().to_string())
    });
    let (ws, _) = tungstenite::connect(url.as_str()).unwrap();
    let mut cdp = Cdp {
        ws,
        next: 0,
        session: String::new(),
    };
    let targets = cdp.raw("Target.getTargets", json!({}), None);
    let page = targets["targetInfos"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["type"] == "page")
        .map(|t| t["targetId"].clone())
        .unwrap_or_else(|| {
            cdp.raw("Target.createTarget", json!({"url": "about:blank"}), None)["targetId"].clone()
        });
    let att = cdp.raw(
        "Target.attachToTarget",
        json!({"targetId": page, "flatten": true}),
        None,
    );
    cdp.session = att["sessionId"].as_str().unwrap().to_string();
    cdp.call("Page.enable", json!({}));
    cdp.call("Runtime.enable", json!({}));
    cdp.call(
        "Emulation.setDeviceMetricsOverride",
        json!({"width": 1440, "height": 900, "deviceScaleFactor": 1, "mobile": false}),
    );
    (child, cdp)
}

/// Writes a simulated recording with `cteleop generate ARGS --out OUT`.
fn generate(args: &[&str], out: &Path) {
    let o = Command::new(env!("CARGO_BIN_EXE_cteleop"))
        .arg("generate")
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// Holds `key` down for `ms` milliseconds.
fn hold(cdp: &mut Cdp, key: &str, code: u32, ms: u64) {
    cdp.key("keyDown", key, code);
    std::thread::sleep(Duration::from_millis(ms));
    cdp.key("keyUp", key, code);
}

/// Holds `key` down until `js` holds (a slow machine steps more slowly).
fn hold_until(cdp: &mut Cdp, key: &str, code: u32, what: &str, js: &str) {
    cdp.key("keyDown", key, code);
    cdp.wait_for(what, js);
    cdp.key("keyUp", key, code);
}

/// Sets the session form and presses Start; waits for the session.
fn start_session(cdp: &mut Cdp, env: &str, user: &str, beta: &str, stop: bool) {
    let started = cdp.eval("Number(document.body.dataset.sessionStarted || 0)");
    cdp.eval(&format!(
        "(() => {{ const e = document.getElementById('t-env');\
           if (e.value !== {env:?}) {{ e.value = {env:?}; e.dispatchEvent(new Event('change')); }}\
           document.getElementById('t-user').value = {user:?};\
           document.getElementById('t-beta').value = {beta:?};\
           document.getElementById('t-stop').checked = {stop};\
           delete document.body.dataset.sessionEnv;\
           document.getElementById('t-start').click(); return true; }})()"
    ));
    cdp.wait_for(
        "the session to start",
        &format!(
            "document.body.dataset.sessionEnv === {env:?} && \
             Number(document.body.dataset.sessionStarted) > {started}"
        ),
    );
}

/// The open session's query log, read through the page's own API client.
fn queries(cdp: &mut Cdp) -> Value {
    cdp.eval("api('GET', '/v1/sessions/' + T.session.session + '/queries')")
}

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

    // 1. A new user drives: the first steps have bounded intervals and are not all flagged.
    start_session(&mut cdp, "arm-goal", "newcomer", "0.05", false);
    assert_eq!(
        cdp.eval("document.getElementById('m-method').textContent"),
        json!(default)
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
