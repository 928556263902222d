//! The web UI of `cteleop serve`: static files embedded in the binary
//! (`ui/`), served at `/`, plus a few helper endpoints under `/v1/ui`:
//!
//! | method and path | reply |
//! |---|---|
//! | `GET /v1/ui/catalog` | environments (maps, goals, mug), controllers found under the model folders with their dimensions, transitions CSVs found under the data folders, calibration methods |
//! | `POST /v1/ui/fk` `{"joints":[7]}` | `{"links":[[x,y,z]; 9],"ee":[x,y,z]}`: base, joint frames and end effector of the Gen3 |
//! | `POST /v1/ui/intent` `{"joints":[7],"target":[x,y,z],"step":m}` | `{"action":[7]}`: the damped-least-squares joint step moving the end effector `step` metres straight towards `target` (orientation kept): the action a person heading for that target intends |
//! | `GET /v1/ui/trajectory?path=FILE.csv` | the transitions of a CSV (rows of `ids`, `t`, `state`, `input`, `action`, `next_state`) |
//! | `POST /v1/ui/labels` | writes a labelled transitions CSV and its per-query cost file into the labels folder |
//! | `GET /v1/ui/labels/cost` | the labeling-cost table, one row per person |
//!
//! The page keeps the simulation; every step goes through the session API
//! (`/v1/sessions/{id}/decide`, then `/feedback`). The static files need no
//! token; the `/v1/ui` endpoints check it like the rest of `/v1`.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use axum::Json;
use axum::Router;
use axum::extract::{DefaultBodyLimit, Query, Request, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};
use teleop_data::{Transitions, TransitionsBuilder};
use teleop_sim::gridworld::{self, GridMap};
use teleop_sim::{Gen3, HOME, cup, goal::Goal, joints_from_slice};

use crate::error::{Error, Result};
use crate::server::{constant_time_eq, presented_token};
use crate::store::ModelHandle;

const INDEX_HTML: &str = include_str!("../ui/index.html");
const APP_JS: &str = include_str!("../ui/app.js");
const STYLE_CSS: &str = include_str!("../ui/style.css");

/// Largest request body of the `/v1/ui` endpoints (a label page's save).
const MAX_UI_BODY: usize = 16 * 1024 * 1024;

/// Largest trajectory file served to the label page, rows.
const MAX_TRAJECTORY_ROWS: usize = 200_000;

/// Where the web UI looks for controllers and recordings, and writes labels.
#[derive(Debug, Clone, PartialEq)]
pub struct UiConfig {
    /// Folders searched (three levels deep) for `.safetensors` controllers
    /// listed in the page (default none; any path can still be typed in).
    pub models: Vec<PathBuf>,
    /// Folders searched (three levels deep) for transitions `.csv` files to
    /// replay in label mode (default none).
    pub data: Vec<PathBuf>,
    /// Folder the label page's CSVs and cost files are written to (default
    /// `labels`, created when first needed).
    pub labels: PathBuf,
}

impl Default for UiConfig {
    fn default() -> Self {
        Self::new()
    }
}

impl UiConfig {
    /// No model or data folders; labels go to `labels/`.
    pub fn new() -> Self {
        Self {
            models: Vec::new(),
            data: Vec::new(),
            labels: PathBuf::from("labels"),
        }
    }
}

struct UiState {
    config: UiConfig,
    token: Option<String>,
    arm: Gen3,
}

type Reply = std::result::Result<Response, Response>;

fn error(status: StatusCode, code: &'static str, message: impl Into<String>) -> Response {
    let body = json!({"type": "error", "code": code, "message": message.into()});
    (status, Json(body)).into_response()
}

fn bad(message: impl Into<String>) -> Response {
    error(StatusCode::BAD_REQUEST, "bad_request", message)
}

fn from_error(e: &Error) -> Response {
    error(StatusCode::BAD_REQUEST, "io", e.to_string())
}

fn asset(content_type: &'static str, body: &'static str) -> Response {
    (
        [
            (header::CONTENT_TYPE, HeaderValue::from_static(content_type)),
            (header::CACHE_CONTROL, HeaderValue::from_static("no-cache")),
        ],
        body,
    )
        .into_response()
}

/// The UI's routes (no fallback, so they merge into [`Server::router`]).
/// `token`, when set, is required on the `/v1/ui` endpoints.
pub fn ui_router(config: UiConfig, token: Option<String>) -> Router {
    let state = Arc::new(UiState {
        config,
        token,
        arm: Gen3::new(),
    });
    let api = Router::new()
        .route("/v1/ui/catalog", get(catalog))
        .route("/v1/ui/fk", post(fk))
        .route("/v1/ui/intent", post(intent))
        .route("/v1/ui/trajectory", get(trajectory))
        .route("/v1/ui/labels", post(save_labels))
        .route("/v1/ui/labels/cost", get(label_cost))
        .layer(DefaultBodyLimit::max(MAX_UI_BODY))
        .layer(middleware::from_fn_with_state(state.clone(), auth))
        .with_state(state);
    Router::new()
        .route(
            "/",
            get(|| async { asset("text/html; charset=utf-8", INDEX_HTML) }),
        )
        .route(
            "/ui/app.js",
            get(|| async { asset("text/javascript; charset=utf-8", APP_JS) }),
        )
        .route(
            "/ui/style.css",
            get(|| async { asset("text/css; charset=utf-8", STYLE_CSS) }),
        )
        .merge(api)
}

async fn auth(State(s): State<Arc<UiState>>, req: Request, next: Next) -> Response {
    if let Some(token) = &s.token
        && !presented_token(&req).is_some_and(|t| constant_time_eq(t.as_bytes(), token.as_bytes()))
    {
        return error(
            StatusCode::UNAUTHORIZED,
            "unauthorized",
            "missing or wrong access token (Authorization: Bearer TOKEN, or ?token=TOKEN)",
        );
    }
    next.run(req).await
}

/// Files under `dir` (at most `depth` levels down) whose name ends in `ext`,
/// sorted.
fn find_files(dir: &Path, ext: &str, depth: usize, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let mut entries: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            if depth > 0 {
                find_files(&p, ext, depth - 1, out);
            }
        } else if p.extension().is_some_and(|e| e == ext) {
            out.push(p);
        }
    }
}

/// The environment a controller most likely belongs to, from its shape and
/// file path.
fn guess_env(path: &Path, state_dim: usize) -> &'static str {
    let p = path.to_string_lossy().to_ascii_lowercase();
    if state_dim == 2 || p.contains("grid") || p.contains("2d_nav") {
        if p.contains("prec") {
            "grid-precision"
        } else {
            "grid-latent"
        }
    } else if p.contains("cup") {
        "arm-cup"
    } else {
        "arm-goal"
    }
}

fn grid_rows(map: GridMap) -> Vec<String> {
    (0..gridworld::SIZE)
        .map(|y| {
            (0..gridworld::SIZE)
                .map(|x| if map.is_free((x, y)) { '.' } else { '#' })
                .collect()
        })
        .collect()
}

fn catalog_json(s: &UiState) -> Value {
    let mut models = Vec::new();
    for dir in &s.config.models {
        let mut files = Vec::new();
        find_files(dir, "safetensors", 3, &mut files);
        for f in files {
            // Files that are not quantile controllers (ensemble members) are skipped.
            if let Ok(m) = ModelHandle::load(&f) {
                let c = *m.controller().config();
                let shown = f
                    .strip_prefix(dir)
                    .unwrap_or(&f)
                    .to_string_lossy()
                    .into_owned();
                models.push(json!({
                    "path": m.path().to_string_lossy(),
                    "name": shown,
                    "state_dim": c.state_dim,
                    "input_dim": c.input_dim,
                    "action_dim": c.action_dim,
                    "env": guess_env(&f, c.state_dim),
                }));
            }
        }
    }
    let mut data = Vec::new();
    for dir in &s.config.data {
        let mut files = Vec::new();
        find_files(dir, "csv", 3, &mut files);
        for f in files {
            let shown = f
                .strip_prefix(dir)
                .unwrap_or(&f)
                .to_string_lossy()
                .into_owned();
            data.push(json!({"path": f.to_string_lossy(), "name": shown}));
        }
    }
    let goals: Vec<Value> = [Goal::Blue, Goal::Red]
        .iter()
        .map(|g| {
            let t = g.target();
            json!({"label": g.label(), "object": g.object(), "target": [t.x, t.y, t.z]})
        })
        .collect();
    let grasps: Vec<Value> = [cup::Grasp::Handle, cup::Grasp::Lip]
        .iter()
        .map(|g| {
            let t = g.target();
            json!({"label": g.label(), "target": [t.x, t.y, t.z]})
        })
        .collect();
    let home_ee = s.arm.position(&HOME);
    let arm_common = json!({"home": HOME, "home_ee": [home_ee.x, home_ee.y, home_ee.z]});
    json!({
        "envs": [
            {"id": "grid-latent", "kind": "grid", "label": "GridWorld: latent preferences",
             "size": gridworld::SIZE, "rows": grid_rows(GridMap::LatentPreferences),
             "start": gridworld::LATENT_START, "goal": gridworld::GOAL, "state_dim": 2},
            {"id": "grid-precision", "kind": "grid", "label": "GridWorld: control precision",
             "size": gridworld::SIZE, "rows": grid_rows(GridMap::ControlPrecision),
             "start": [2, 12], "goal": gridworld::GOAL, "state_dim": 2},
            {"id": "arm-goal", "kind": "arm", "label": "7-DoF arm: goal reaching",
             "home": arm_common["home"], "home_ee": arm_common["home_ee"],
             "goals": goals, "state_dim": 7},
            {"id": "arm-cup", "kind": "arm", "label": "7-DoF arm: cup grasping",
             "home": arm_common["home"], "home_ee": arm_common["home_ee"],
             "mug": {"object": cup::MUG, "radius": cup::MUG_RADIUS}, "grasps": grasps,
             "state_dim": 7},
        ],
        "models": models,
        "data": data,
        "methods": conformal::MethodKind::ALL.map(|m| m.name()),
    })
}

async fn catalog(State(s): State<Arc<UiState>>) -> Response {
    Json(catalog_json(&s)).into_response()
}

#[derive(Deserialize)]
struct FkRequest {
    joints: Vec<f64>,
    /// More joint states whose end-effector positions are wanted.
    #[serde(default)]
    path: Vec<Vec<f64>>,
}

/// Most joint states in one `path` of `POST /v1/ui/fk`.
const MAX_FK_PATH: usize = 20_000;

async fn fk(State(s): State<Arc<UiState>>, body: axum::body::Bytes) -> Reply {
    let req: FkRequest =
        serde_json::from_slice(&body).map_err(|e| bad(format!("malformed request: {e}")))?;
    if req.joints.len() < 7 || req.joints.iter().any(|q| !q.is_finite()) {
        return Err(bad("joints must hold at least 7 finite angles"));
    }
    let q = joints_from_slice(&req.joints[..7]).map_err(|e| bad(e.to_string()))?;
    let links: Vec<[f64; 3]> = s
        .arm
        .link_positions(&q)
        .iter()
        .map(|p| [p.x, p.y, p.z])
        .collect();
    let ee = links[links.len() - 1];
    if req.path.len() > MAX_FK_PATH {
        return Err(bad(format!(
            "path holds at most {MAX_FK_PATH} joint states"
        )));
    }
    let mut path = Vec::with_capacity(req.path.len());
    for q in &req.path {
        if q.len() < 7 || q.iter().any(|v| !v.is_finite()) {
            return Err(bad("every path entry must hold at least 7 finite angles"));
        }
        let q = joints_from_slice(&q[..7]).map_err(|e| bad(e.to_string()))?;
        let p = s.arm.position(&q);
        path.push([p.x, p.y, p.z]);
    }
    Ok(Json(json!({"links": links, "ee": ee, "path_ee": path})).into_response())
}

#[derive(Deserialize)]
struct IntentRequest {
    joints: Vec<f64>,
    target: [f64; 3],
    step: f64,
}

/// Damping of the intended-action step (as the simulated demonstrators').
const INTENT_DAMPING: f64 = 0.02;

async fn intent(State(s): State<Arc<UiState>>, body: axum::body::Bytes) -> Reply {
    let req: IntentRequest =
        serde_json::from_slice(&body).map_err(|e| bad(format!("malformed request: {e}")))?;
    let finite = req.joints.iter().chain(&req.target).all(|v| v.is_finite());
    if req.joints.len() < 7 || !finite || !(req.step.is_finite() && req.step >= 0.0) {
        return Err(bad(
            "joints (at least 7), target and a non-negative step must be finite",
        ));
    }
    let q = joints_from_slice(&req.joints[..7]).map_err(|e| bad(e.to_string()))?;
    let to = nalgebra::Vector3::from(req.target) - s.arm.position(&q);
    let dist = to.norm();
    let v = if dist > 1e-9 {
        to * (req.step.min(dist) / dist)
    } else {
        to
    };
    let twist = nalgebra::Matrix6x1::new(v.x, v.y, v.z, 0.0, 0.0, 0.0);
    let dq = s.arm.dls_step(&q, &twist, INTENT_DAMPING);
    Ok(Json(json!({"action": dq})).into_response())
}

#[derive(Deserialize)]
struct TrajectoryQuery {
    path: String,
}

#[derive(Serialize)]
struct Row<'a> {
    ids: &'a [String],
    t: u64,
    state: &'a [f64],
    input: &'a [f64],
    action: &'a [f64],
    next_state: &'a [f64],
}

fn trajectory_json(path: &Path) -> std::result::Result<String, Response> {
    if path.extension().is_none_or(|e| e != "csv") {
        return Err(bad("only .csv transitions files can be replayed"));
    }
    let t = Transitions::read_csv(path).map_err(|e| bad(e.to_string()))?;
    if t.len() > MAX_TRAJECTORY_ROWS {
        return Err(bad(format!(
            "{} has {} rows; the label page takes at most {MAX_TRAJECTORY_ROWS}",
            path.display(),
            t.len()
        )));
    }
    let rows: Vec<Row<'_>> = (0..t.len())
        .map(|i| Row {
            ids: t.ids(i),
            t: t.t(i),
            state: t.state(i),
            input: t.input(i),
            action: t.action(i),
            next_state: t.next_state(i),
        })
        .collect();
    let d = t.dims();
    serde_json::to_string(&json!({
        "path": path.to_string_lossy(),
        "id_columns": t.id_columns(),
        "state_dim": d.state, "input_dim": d.input, "action_dim": d.action,
        "next_state_dim": d.next_state,
        "rows": rows,
    }))
    .map_err(|e| bad(e.to_string()))
}

async fn trajectory(Query(q): Query<TrajectoryQuery>) -> Reply {
    let body = tokio::task::spawn_blocking(move || trajectory_json(Path::new(&q.path)))
        .await
        .map_err(|e| bad(e.to_string()))??;
    Ok((
        [(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/json"),
        )],
        body,
    )
        .into_response())
}

/// One labelled query of the label page.
#[derive(Debug, Deserialize)]
struct Label {
    #[serde(default)]
    group: String,
    #[serde(default)]
    traj: String,
    t: u64,
    state: Vec<f64>,
    /// The joystick position the person clicked.
    input: Vec<f64>,
    /// The recorded (intended) action.
    action: Vec<f64>,
    #[serde(default)]
    next_state: Vec<f64>,
    /// Seconds from showing the motion to the click.
    seconds: f64,
}

#[derive(Debug, Deserialize)]
struct LabelsRequest {
    person: String,
    #[serde(default)]
    source: String,
    labels: Vec<Label>,
}

/// Per person: queries and seconds, from the cost summary file.
fn cost_table(dir: &Path) -> Vec<Value> {
    let text = std::fs::read_to_string(dir.join("labeling-cost.csv")).unwrap_or_default();
    let mut people: Vec<(String, u64, f64)> = Vec::new();
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() < 4 {
            continue;
        }
        let (Ok(n), Ok(secs)) = (f[2].parse::<u64>(), f[3].parse::<f64>()) else {
            continue;
        };
        match people.iter_mut().find(|p| p.0 == f[0]) {
            Some(p) => {
                p.1 += n;
                p.2 += secs;
            }
            None => people.push((f[0].to_string(), n, secs)),
        }
    }
    people
        .into_iter()
        .map(|(person, n, secs)| {
            json!({"person": person, "queries": n, "seconds": secs,
                   "seconds_per_query": if n > 0 { secs / n as f64 } else { 0.0 }})
        })
        .collect()
}

fn write_labels(dir: &Path, req: &LabelsRequest) -> Result<Value> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| Error::Io { path, source }
    };
    let first = req.labels.first().ok_or(Error::InvalidConfig {
        reason: "no labels to save",
    })?;
    let (s, l, a, n) = (
        first.state.len(),
        first.input.len(),
        first.action.len(),
        first.next_state.len(),
    );
    let mut b = TransitionsBuilder::new(&["user", "group", "traj"], s, l, a, n);
    for x in &req.labels {
        b.push(
            &[&req.person, &x.group, &x.traj],
            x.t,
            &x.state,
            &x.input,
            &x.action,
            &x.next_state,
        )
        .map_err(|_| Error::InvalidConfig {
            reason: "every label must have the widths of the first and finite values",
        })?;
        if !(x.seconds.is_finite() && x.seconds >= 0.0) {
            return Err(Error::InvalidConfig {
                reason: "seconds must be finite and non-negative",
            });
        }
    }
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let stamp = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis());
    let csv = dir.join(format!("{}-{stamp}.csv", req.person));
    b.build()
        .write_csv(&csv)
        .map_err(|_| Error::InvalidConfig {
            reason: "could not write the labels CSV",
        })?;
    let cost = dir.join(format!("{}-{stamp}-cost.csv", req.person));
    let mut text = String::from("person,query,group,traj,t,seconds\n");
    for (i, x) in req.labels.iter().enumerate() {
        text.push_str(&format!(
            "{},{i},{},{},{},{}\n",
            req.person, x.group, x.traj, x.t, x.seconds
        ));
    }
    teleop_data::write_atomic(&cost, |w| w.write_all(text.as_bytes())).map_err(io(&cost))?;
    let total: f64 = req.labels.iter().map(|x| x.seconds).sum();
    let queries = req.labels.len();
    let summary = dir.join("labeling-cost.csv");
    let mut line = String::new();
    if !summary.exists() {
        line.push_str("person,file,queries,seconds,seconds_per_query,source\n");
    }
    line.push_str(&format!(
        "{},{},{queries},{total},{},{}\n",
        req.person,
        csv.file_name()
            .map_or_else(String::new, |f| f.to_string_lossy().into_owned()),
        total / queries as f64,
        req.source.replace([',', '\n', '\r'], " "),
    ));
    {
        use std::io::Write;
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&summary)
            .map_err(io(&summary))?;
        f.write_all(line.as_bytes()).map_err(io(&summary))?;
    }
    Ok(json!({
        "csv": csv.to_string_lossy(),
        "cost": cost.to_string_lossy(),
        "queries": queries,
        "seconds": total,
        "seconds_per_query": total / queries as f64,
        "table": cost_table(dir),
    }))
}

fn valid_person(p: &str) -> bool {
    (1..=64).contains(&p.len())
        && p.bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_')
}

async fn save_labels(State(s): State<Arc<UiState>>, body: axum::body::Bytes) -> Reply {
    let req: LabelsRequest =
        serde_json::from_slice(&body).map_err(|e| bad(format!("malformed request: {e}")))?;
    if !valid_person(&req.person) {
        return Err(bad(
            "person must be 1 to 64 characters from A-Z a-z 0-9 - _",
        ));
    }
    let dir = s.config.labels.clone();
    let out = tokio::task::spawn_blocking(move || write_labels(&dir, &req))
        .await
        .map_err(|e| bad(e.to_string()))?
        .map_err(|e| from_error(&e))?;
    Ok(Json(out).into_response())
}

async fn label_cost(State(s): State<Arc<UiState>>) -> Response {
    Json(json!({"table": cost_table(&s.config.labels)})).into_response()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_rows_mark_walls_and_free_cells() {
        let rows = grid_rows(GridMap::LatentPreferences);
        assert_eq!(rows.len(), 25);
        assert_eq!(rows[12].as_bytes()[0], b'.');
        assert_eq!(rows[0].as_bytes()[0], b'#');
    }

    #[test]
    fn labels_write_a_csv_that_reads_back_and_a_cost_table() {
        let dir = tempfile::tempdir().unwrap();
        let label = |t| Label {
            group: "006".into(),
            traj: "1".into(),
            t,
            state: vec![0.1; 7],
            input: vec![0.5, -0.5],
            action: vec![0.001; 7],
            next_state: vec![],
            seconds: 2.0,
        };
        let req = LabelsRequest {
            person: "ann".into(),
            source: "x.csv".into(),
            labels: vec![label(0), label(1), label(2)],
        };
        let out = write_labels(dir.path(), &req).unwrap();
        let t = Transitions::read_csv(out["csv"].as_str().unwrap()).unwrap();
        assert_eq!(t.len(), 3);
        assert_eq!(t.input(1), &[0.5, -0.5]);
        let table = &out["table"][0];
        assert_eq!(table["person"], "ann");
        assert!((table["seconds_per_query"].as_f64().unwrap() - 2.0).abs() < 1e-12);
    }

    #[test]
    fn person_names_are_checked() {
        assert!(valid_person("alice_1"));
        assert!(!valid_person("../x"));
        assert!(!valid_person(""));
    }
}
