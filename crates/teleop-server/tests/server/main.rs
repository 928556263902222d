//! End-to-end tests of the live system, one module per concern: the store's
//! bit-identical resume and session recording (`store`), the HTTP and
//! WebSocket API on 127.0.0.1 (`api`), and every kind of predictor served
//! (`predictors`). One test binary, so its tests run side by side.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use serde_json::{Value, json};
use teleop_model::{ControllerConfig, QuantileController};
use teleop_server::ServeConfig;

#[path = "../support/mod.rs"]
mod support;
use support::{InProcess, Ws, in_process};

mod adapt;
mod api;
mod predictors;
mod store;

/// A tiny randomly initialised 7-DoF controller saved under `dir`.
pub(crate) fn model(dir: &Path, seed: u64) -> PathBuf {
    let path = dir.join(format!("controller-{seed}.safetensors"));
    QuantileController::init(ControllerConfig::PAPER_7DOF, seed)
        .unwrap()
        .save(&path)
        .unwrap();
    path
}

pub(crate) fn bits(x: f64) -> u64 {
    if x.is_nan() {
        f64::NAN.to_bits()
    } else {
        x.to_bits()
    }
}

pub(crate) fn start(config: ServeConfig) -> InProcess {
    in_process(config)
}

pub(crate) fn config(dir: &Path) -> ServeConfig {
    ServeConfig {
        db: teleop_server::DbUrl::Sqlite(dir.join("server.db")),
        models: vec![dir.to_path_buf()],
        data: vec![dir.to_path_buf()],
        labels: dir.join("labels"),
        ..ServeConfig::default()
    }
}

/// One request, with the access token when given.
pub(crate) fn http(
    addr: SocketAddr,
    method: &str,
    path: &str,
    body: &str,
    auth: Option<&str>,
) -> (u16, String) {
    let bearer = auth.map(|t| format!("Bearer {t}"));
    let headers: Vec<(&str, &str)> = bearer
        .iter()
        .map(|b| ("Authorization", b.as_str()))
        .collect();
    support::http(addr, method, path, body, &headers)
}

pub(crate) fn http_json(addr: SocketAddr, method: &str, path: &str, body: Value) -> (u16, Value) {
    support::http_json(addr, method, path, &body)
}

pub(crate) fn send(ws: &mut Ws, msg: Value) -> Value {
    support::send(ws, &msg).unwrap()
}

pub(crate) fn recv(ws: &mut Ws) -> Value {
    support::recv(ws).unwrap()
}

pub(crate) fn f64s(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap_or(f64::INFINITY))
        .collect()
}

pub(crate) fn open(addr: SocketAddr, user: &str, model: &Path, method: &str) -> (u16, Value) {
    http_json(
        addr,
        "POST",
        "/v1/sessions",
        json!({"user": user, "model": model, "method": method, "beta": 0.05}),
    )
}
