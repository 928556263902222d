//! ONNX controllers (feature `onnx`): one prediction of the committed
//! fixtures `tests/fixtures/onnx`, the paper's network through the fast path
//! (our own network) and a graph that is not a chain through tract, on the
//! fixture's inputs; `bench/reference.py onnx` times onnxruntime on the same
//! files and inputs.

use std::hint::black_box;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use serde_json::json;
use teleop_model::{OnnxController, Predictor, QuantileOutput};

use crate::timing::{Record, time_per_iter};

/// The fixtures' folder.
pub fn onnx_fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/onnx")
}

/// The fixture's inputs (state ++ input rows).
fn inputs(name: &str) -> Result<Vec<Vec<f64>>> {
    let path = onnx_fixtures().join(format!("{name}.json"));
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let v: serde_json::Value = serde_json::from_str(&text)?;
    let rows = v["inputs"]
        .as_array()
        .context("no inputs")?
        .iter()
        .map(|r| {
            r.as_array()
                .map(|x| x.iter().filter_map(serde_json::Value::as_f64).collect())
                .unwrap_or_default()
        })
        .collect();
    Ok(rows)
}

/// One prediction (`predict_into`, one input) of each fixture.
pub fn onnx(reps: usize) -> Result<Vec<Record>> {
    let mut records = Vec::new();
    for (name, case, native) in [
        ("goal_acqr", "paper_network_fast_path", true),
        ("residual", "residual_layernorm_tract", false),
    ] {
        let path = onnx_fixtures().join(format!("{name}.onnx"));
        let net = OnnxController::load(&path)?;
        if net.is_native() != native {
            bail!(
                "{}: expected the {} engine",
                path.display(),
                if native { "fast-path" } else { "tract" }
            );
        }
        let rows = inputs(name)?;
        let s = net.dims().state;
        let mut scratch = Default::default();
        let mut out = QuantileOutput::default();
        let mut k = 0usize;
        let est = if native { 1_500.0 } else { 20_000.0 };
        let timing = time_per_iter(reps, (2e8 / est) as u64, || {
            k = (k + 1) % rows.len();
            let x = &rows[k];
            net.predict_into(
                black_box(&x[..s]),
                black_box(&x[s..]),
                &mut scratch,
                &mut out,
            )?;
            black_box(&out);
            Ok(())
        })?;
        records.push(Record::time(
            "onnx",
            case,
            &timing,
            json!({"model": format!("tests/fixtures/onnx/{name}.onnx"), "threads": 1,
                   "engine": if native { "onnx-fast-path" } else { "onnx-tract" },
                   "api": "OnnxController::predict_into"}),
        ));
    }
    Ok(records)
}
