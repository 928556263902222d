//! The browser harness of the web UI's end-to-end test: a real `cteleop
//! serve`, headless Chromium driven over the DevTools protocol, and the
//! steps the test takes through the page.

use std::io::{BufRead, BufReader};
use std::net::{SocketAddr, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::{Value, json};
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

pub(crate) const TIMEOUT: Duration = Duration::from_secs(30);

pub(crate) struct Killed(pub(crate) Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

pub(crate) fn chromium() -> Option<PathBuf> {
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
pub(crate) fn first_line(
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

pub(crate) fn serve(dir: &Path, data: &Path) -> (Killed, SocketAddr) {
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
pub(crate) struct Cdp {
    ws: WebSocket<MaybeTlsStream<TcpStream>>,
    next: u64,
    session: String,
}

impl Cdp {
    pub(crate) fn raw(&mut self, method: &str, params: Value, session: Option<&str>) -> Value {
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

    pub(crate) fn call(&mut self, method: &str, params: Value) -> Value {
        let s = self.session.clone();
        self.raw(method, params, Some(&s))
    }

    pub(crate) fn eval(&mut self, js: &str) -> Value {
        let r = self.call(
            "Runtime.evaluate",
            json!({"expression": js, "returnByValue": true, "awaitPromise": true}),
        );
        assert!(r.get("exceptionDetails").is_none(), "{js}: {r}");
        r["result"]["value"].clone()
    }

    pub(crate) fn wait_for(&mut self, what: &str, js: &str) {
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

    pub(crate) fn key(&mut self, kind: &str, key: &str, code: u32) {
        self.call(
            "Input.dispatchKeyEvent",
            json!({"type": kind, "key": key, "code": key, "windowsVirtualKeyCode": code}),
        );
    }

    pub(crate) fn click_at(&mut self, x: f64, y: f64) {
        for kind in ["mousePressed", "mouseReleased"] {
            self.call(
                "Input.dispatchMouseEvent",
                json!({"type": kind, "x": x, "y": y, "button": "left", "buttons": 1, "clickCount": 1}),
            );
        }
    }

    pub(crate) fn screenshot(&mut self, path: &Path) {
        let r = self.call("Page.captureScreenshot", json!({"format": "png"}));
        let png = base64_decode(r["data"].as_str().unwrap());
        assert!(png.starts_with(b"\x89PNG"));
        std::fs::write(path, png).unwrap();
    }
}

pub(crate) fn base64_decode(s: &str) -> Vec<u8> {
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

pub(crate) fn browser(exe: &Path, profile: &Path) -> (Killed, Cdp) {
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
pub(crate) fn generate(args: &[&str], out: &Path) {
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
pub(crate) fn hold(cdp: &mut Cdp, key: &str, code: u32, ms: u64) {
    cdp.key("keyDown", key, code);
    std::thread::sleep(Duration::from_millis(ms));
    cdp.key("keyUp", key, code);
}

/// Presses 1 (the blue goal) at an open question and waits for the answer's
/// feedback, fed back with `source` (`query`, or `none` for no label), to be
/// the session's one query.
pub(crate) fn answer_blue(cdp: &mut Cdp, what: &str, source: &str) {
    cdp.key("keyDown", "1", 49);
    cdp.key("keyUp", "1", 49);
    cdp.wait_for(
        what,
        &format!(
            "document.getElementById('t-fb').dataset.source === '{source}' && \
             document.getElementById('m-queries').parentElement.dataset.count === '1'"
        ),
    );
}

/// Holds `key` down until `js` holds (a slow machine steps more slowly).
pub(crate) fn hold_until(cdp: &mut Cdp, key: &str, code: u32, what: &str, js: &str) {
    cdp.key("keyDown", key, code);
    cdp.wait_for(what, js);
    cdp.key("keyUp", key, code);
}

/// Sets the session form and presses Start; waits for the session.
pub(crate) fn start_session(cdp: &mut Cdp, env: &str, user: &str, beta: &str, stop: bool) {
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
pub(crate) fn queries(cdp: &mut Cdp) -> Value {
    cdp.eval("api('GET', '/v1/sessions/' + T.session.session + '/queries')")
}

/// Chooses the query policy the next session opens with: the form `kind`
/// (`always`, `random`, ...) and its parameters `arg`; returns the policy
/// as the page will send it.
pub(crate) fn set_query(cdp: &mut Cdp, kind: &str, arg: &str) -> Value {
    cdp.eval(&format!(
        "(() => {{ const q = document.getElementById('t-query'); q.value = {kind:?};\
           q.dispatchEvent(new Event('change'));\
           const a = document.getElementById('t-query-arg'); if (!a.disabled) a.value = {arg:?};\
           return queryPolicy(); }})()"
    ))
}
