//! Clients and servers for the server's tests, its load generator and the
//! binary's server tests (included by path where used outside this folder).
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)] // test support

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::time::Duration;

use serde_json::Value;
use teleop_server::{ServeConfig, Server};
use tungstenite::Message;

/// A fresh controller of the paper's size (seed 1), saved as
/// `dir/controller.safetensors`.
pub fn paper_controller(dir: &std::path::Path) -> std::path::PathBuf {
    let model = dir.join("controller.safetensors");
    teleop_model::QuantileController::init(teleop_model::ControllerConfig::PAPER_7DOF, 1)
        .unwrap()
        .save(&model)
        .unwrap();
    model
}

/// A client session of one action of `user`, `steps` steps long and without a
/// snapshot (so that its next step in a server makes one of the whole state),
/// written straight into the store at `db`: its id.
pub fn unsnapshotted_session(db: &std::path::Path, user: &str, steps: u64) -> i64 {
    let client = teleop_server::ModelHandle::client(teleop_model::PredictorDims {
        state: 0,
        input: 0,
        action: 1,
    })
    .unwrap();
    let mut store = teleop_server::Store::open(db, teleop_server::Durability::Normal)
        .unwrap()
        .with_snapshot_every(u64::MAX);
    let settings = teleop_session::SessionSettings::new().check().unwrap();
    let (id, mut s) = store.open_session(user, &client, settings).unwrap();
    for k in 0..steps {
        let m = (k as f64 * 0.37).sin();
        s.decide_with(&[], &[], &[m - 0.5], &[m], &[m + 0.5])
            .unwrap();
        s.feedback(&[m + (k as f64 * 0.11).cos()]).unwrap();
        store.commit_step(id, &s).unwrap();
    }
    id
}

/// How long any one read may block.
pub const TIMEOUT: Duration = Duration::from_secs(20);

/// A server on an ephemeral loopback port in this process (its own tokio
/// runtime on a thread), stopped on drop.
pub struct InProcess {
    /// The bound address.
    pub addr: SocketAddr,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Drop for InProcess {
    fn drop(&mut self) {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Starts `config` (its address is replaced by `127.0.0.1:0`).
pub fn in_process(config: ServeConfig) -> InProcess {
    let config = ServeConfig {
        addr: "127.0.0.1:0".parse().unwrap(),
        ..config
    }
    .check()
    .unwrap();
    let (addr_tx, addr_rx) = std::sync::mpsc::channel();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let thread = std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .unwrap();
        rt.block_on(async move {
            let server = Server::bind(config).await.unwrap();
            addr_tx.send(server.local_addr()).unwrap();
            server
                .run_until(async {
                    let _ = stop_rx.await;
                })
                .await
                .unwrap();
        });
    });
    InProcess {
        addr: addr_rx.recv_timeout(TIMEOUT).unwrap(),
        stop: Some(stop_tx),
        thread: Some(thread),
    }
}

/// One HTTP/1.1 request with extra header lines; the status and the body.
pub fn http(
    addr: SocketAddr,
    method: &str,
    path: &str,
    body: &str,
    headers: &[(&str, &str)],
) -> (u16, String) {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(TIMEOUT)).unwrap();
    let extra: String = headers
        .iter()
        .map(|(k, v)| format!("{k}: {v}\r\n"))
        .collect();
    let host = if headers.iter().any(|(k, _)| k.eq_ignore_ascii_case("host")) {
        String::new()
    } else {
        format!("Host: {addr}\r\n")
    };
    write!(
        s,
        "{method} {path} HTTP/1.1\r\n{host}Connection: close\r\n{extra}Content-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}",
        body.len()
    )
    .unwrap();
    let (status, _, body) = read_response(&mut s);
    (status, body)
}

/// Reads a response to its end: its status (0 when there is none), its head
/// and its body.
pub fn read_response(s: &mut TcpStream) -> (u16, String, String) {
    let mut out = Vec::new();
    let _ = s.read_to_end(&mut out);
    let text = String::from_utf8_lossy(&out).into_owned();
    let status = text
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    let (head, body) = text.split_once("\r\n\r\n").unwrap_or((&text, ""));
    (status, head.to_owned(), body.to_owned())
}

/// A JSON request and its JSON reply (`Null` when the body is not JSON).
pub fn http_json(addr: SocketAddr, method: &str, path: &str, body: &Value) -> (u16, Value) {
    let body = if body.is_null() {
        String::new()
    } else {
        body.to_string()
    };
    let (status, text) = http(addr, method, path, &body, &[]);
    (status, serde_json::from_str(&text).unwrap_or(Value::Null))
}

/// A client WebSocket.
pub type Ws = tungstenite::WebSocket<TcpStream>;

/// Opens the WebSocket at `path`.
pub fn ws(addr: SocketAddr, path: &str) -> tungstenite::Result<Ws> {
    let stream = TcpStream::connect(addr).unwrap();
    stream.set_read_timeout(Some(TIMEOUT)).unwrap();
    stream.set_nodelay(true).unwrap();
    tungstenite::client(format!("ws://{addr}{path}"), stream)
        .map(|(ws, _)| ws)
        .map_err(|e| match e {
            tungstenite::HandshakeError::Failure(e) => e,
            tungstenite::HandshakeError::Interrupted(_) => tungstenite::Error::ConnectionClosed,
        })
}

/// The next JSON text message (pings and pongs skipped).
pub fn recv(ws: &mut Ws) -> tungstenite::Result<Value> {
    loop {
        match ws.read()? {
            Message::Text(t) => return Ok(serde_json::from_str(t.as_str()).unwrap()),
            Message::Ping(_) | Message::Pong(_) => {}
            other => panic!("unexpected {other:?}"),
        }
    }
}

/// Sends `msg` and reads the reply.
pub fn send(ws: &mut Ws, msg: &Value) -> tungstenite::Result<Value> {
    ws.send(Message::text(msg.to_string()))?;
    recv(ws)
}

/// Step `k` of a deterministic 7-DoF drive: state, input, intended action.
pub fn sample(k: u64) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let k = k as f64;
    let s = (0..7).map(|i| (k * 0.011 + i as f64).sin()).collect();
    let u = (0..2)
        .map(|i| (k * 0.05 + i as f64 * 2.1).cos() * 0.5)
        .collect();
    let a = (0..7)
        .map(|i| (k * 0.029 + i as f64 * 0.9).sin() * 0.04)
        .collect();
    (s, u, a)
}

/// A `cteleop serve` process, killed on drop.
pub struct Spawned {
    /// The process.
    pub child: std::process::Child,
    /// The address it printed.
    pub addr: SocketAddr,
}

impl Drop for Spawned {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Spawned {
    /// Resident memory of the process, KiB (Linux; 0 elsewhere).
    pub fn rss_kib(&self) -> u64 {
        std::fs::read_to_string(format!("/proc/{}/status", self.child.id()))
            .ok()
            .and_then(|s| {
                s.lines()
                    .find_map(|l| l.strip_prefix("VmRSS:"))
                    .and_then(|v| v.split_whitespace().next()?.parse().ok())
            })
            .unwrap_or(0)
    }
}

/// Starts `exe serve --addr 127.0.0.1:0 ARGS...` and waits for the address
/// it prints; `Err` with its stderr when it exits instead.
pub fn spawn_serve(exe: &str, args: &[&std::ffi::OsStr]) -> Result<Spawned, String> {
    use std::io::BufRead;
    let mut child = std::process::Command::new(exe)
        .args(["serve", "--addr", "127.0.0.1:0"])
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("the binary starts");
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut line = String::new();
        let _ = std::io::BufReader::new(stdout).read_line(&mut line);
        let _ = tx.send(line);
    });
    let line = rx.recv_timeout(TIMEOUT).unwrap_or_default();
    let addr = line
        .strip_prefix("listening on http://")
        .and_then(|r| r.split_whitespace().next())
        .and_then(|a| a.parse().ok());
    match addr {
        Some(addr) => Ok(Spawned { child, addr }),
        None => {
            let _ = child.kill();
            let out = child.wait_with_output().unwrap();
            Err(String::from_utf8_lossy(&out.stderr).into_owned())
        }
    }
}
