//! `replay`: `cteleop replay` from Python, with the same settings and the
//! same JSON.

use std::path::PathBuf;

use anyhow::Context;
use conformal::MethodKind;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use teleop_experiments::{
    ReplayAbout, ReplayOptions, load_options_from, load_replay_model, locate_paper_data,
    needs_split, published_runs as runs, replay as run_replay, replay_settings,
    write_replay_report,
};
use teleop_import::Mappings;
use teleop_session::QueryPolicy;

use crate::controller::Controller;
use crate::errors::{raise, raise_chain};

/// The files a `model` argument names: a path, a list of paths (an
/// ensemble's members), or a `Controller`.
fn model_files(model: &Bound<'_, PyAny>) -> PyResult<Vec<PathBuf>> {
    if let Ok(c) = model.downcast::<Controller>() {
        return Ok(vec![c.get().path.clone()]);
    }
    if let Ok(p) = model.extract::<PathBuf>() {
        return Ok(vec![p]);
    }
    model
        .extract::<Vec<PathBuf>>()
        .map_err(|_| raise("model: a path, a list of paths (an ensemble) or a Controller"))
}

/// Replays a controller over recorded transitions, step by step as if the
/// person were driving, exactly as `cteleop replay` does; returns the same
/// dict as `cteleop replay --json` (coverage, mean_interval_size, the
/// t-tests, `predictor`, `score`, ...).
///
/// `model`: a controller file (or a `Controller`), or a list of ensemble
/// member files. `data`: a recording in any format `cteleop replay` reads (a
/// transitions CSV, a ROS 2 bag, an `.npz`, a LeRobot dataset in a build with
/// the `lerobot` feature), with each format's default mapping, its format
/// detected from the path. `method`: any name of `methods()`;
/// `paper_exact=True` runs the published loop of `acqr` or `qr` (the
/// published numbers). `gamma`: `None` for the method's default. `group`:
/// keep only rows whose `group` column equals it. `query` and `label_seed`:
/// which steps ask for the intended action, as `cteleop replay --query
/// POLICY --label-seed N` (`"always"`, `"random:P"`, `"flagged"`,
/// `"uncertainty:PMIN,PMAX"`, `"budget:LABELS,STEPS"`); a step not asked
/// ends with no label, the report's `labels` counts those asked and
/// `coverage` is over every step. `report`: a folder to write a
/// self-contained HTML page of the replay into (`report/report.html`, as
/// `cteleop replay --report DIR`); the dict then holds its path under
/// `report_html`.
#[pyfunction]
#[pyo3(signature = (model, data, method = "acqr", paper_exact = false, beta = 0.05, alpha = 0.1, gamma = None, group = None, query = "always", label_seed = 0, report = None))]
#[allow(clippy::too_many_arguments)]
pub fn replay<'py>(
    py: Python<'py>,
    model: &Bound<'py, PyAny>,
    data: PathBuf,
    method: &str,
    paper_exact: bool,
    beta: f64,
    alpha: f64,
    gamma: Option<f64>,
    group: Option<String>,
    query: &str,
    label_seed: u64,
    report: Option<PathBuf>,
) -> PyResult<Bound<'py, PyAny>> {
    let files = model_files(model)?;
    let kind: MethodKind = method.parse().map_err(raise)?;
    let policy: QueryPolicy = query
        .parse()
        .map_err(|e| raise(format!("query={query:?}: {e}")))?;
    let json = py.allow_threads(|| -> anyhow::Result<(String, Option<PathBuf>)> {
        let settings = replay_settings(kind, paper_exact, alpha, gamma, None, beta)?
            .with_query(policy, label_seed)
            .with_context(|| format!("query={query:?}"))?;
        let first = load_replay_model(&files, &teleop_model::LoadOptions::default());
        let mut rows =
            teleop_import::read_recording(&data, None, &Mappings::default())?.transitions;
        // An ONNX graph that does not say its split takes it from the recording.
        let model = match first {
            Err(e) if needs_split(&e) => load_replay_model(&files, &load_options_from(&rows))?,
            other => other?,
        };
        if let Some(g) = &group {
            rows = rows.filter_id("group", g)?;
        }
        let outcome = run_replay(&model, &rows, &ReplayOptions::new(settings))?;
        let page = match &report {
            Some(dir) => {
                let about = ReplayAbout {
                    model: files
                        .iter()
                        .map(|m| m.display().to_string())
                        .collect::<Vec<_>>()
                        .join(", "),
                    data: data.display().to_string(),
                    alpha,
                };
                Some(write_replay_report(&outcome, &about, dir)?)
            }
            None => None,
        };
        Ok((serde_json::to_string(&outcome.report)?, page))
    });
    let (json, page) = json.map_err(|e| raise_chain(&e))?;
    let out = py.import("json")?.call_method1("loads", (json,))?;
    if let Some(page) = page {
        out.set_item("report_html", page.display().to_string())?;
    }
    Ok(out)
}

/// The authors' 27 published runs under `root` (default: `CTELEOP_PAPER_DATA`
/// or `../shared/paper-data`), each a dict whose `model`, `data`, `method`,
/// `beta` and `group` are `replay`'s arguments for it (`method` is the
/// published loop, `acqr-paper` or `qr-paper`), with its `label` and the
/// `results` file of the published metrics.
#[pyfunction]
#[pyo3(signature = (root = None))]
pub fn published_runs<'py>(
    py: Python<'py>,
    root: Option<PathBuf>,
) -> PyResult<Vec<Bound<'py, PyDict>>> {
    let found = locate_paper_data(root.as_deref()).map_err(|e| raise(format!("{e:#}")))?;
    let Some(root) = found.map(|p| p.dir) else {
        return Err(raise(
            "no paper data: pass root=, or set CTELEOP_PAPER_DATA, or put it at ../shared/paper-data",
        ));
    };
    runs()
        .into_iter()
        .map(|r| {
            let d = PyDict::new(py);
            d.set_item("label", r.label())?;
            let files = r.model_files(&root);
            match files.as_slice() {
                [one] => d.set_item("model", one)?,
                many => d.set_item("model", many.to_vec())?,
            }
            d.set_item("data", root.join(&r.data))?;
            d.set_item("method", r.method.paper_method().name())?;
            d.set_item("beta", r.beta)?;
            d.set_item("group", r.group)?;
            d.set_item("results", root.join(&r.results))?;
            Ok(d)
        })
        .collect()
}
