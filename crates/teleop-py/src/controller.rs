//! `load_controller`: whatever controller file the CLI and the server take
//! (the paper's network, your own chain MLP with its sidecar, ONNX with the
//! `onnx` feature), predicting in batches with the GIL released.

use std::path::PathBuf;
use std::sync::Arc;

use numpy::PyArray2;
use pyo3::prelude::*;
use teleop_model::{
    AnyPredictor, Mlp, OutputLayout, Predictor, PredictorDims, QuantileOutput, forward_rows_fast,
};

use crate::arrays::{matrix, out2};
use crate::errors::{CalibrationError, raise};

/// `(lower, mean, upper)`, each `(N, A)`.
type Bounds<'py> = (
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
);

/// A controller loaded from a file: `predict(states, inputs)` over `(N, S)` and
/// `(N, L)` arrays gives `(lower, mean, upper)`, each `(N, A)`. `engine` says
/// what computes it (`paper-network`, `chain`, `onnx-fast-path`,
/// `onnx-tract`), `kind` whether it is a quantile or a point predictor.
#[pyclass(module = "conformal_teleop", frozen)]
pub struct Controller {
    pub(crate) net: Arc<AnyPredictor>,
    pub(crate) path: PathBuf,
}

/// Loads the controller at `path`: `.safetensors`, `.pt`/`.pth` (the paper's
/// network, or your own chain MLP when `<name>.json` sits beside it) or
/// `.onnx` (in a build with the `onnx` feature).
#[pyfunction]
pub fn load_controller(path: PathBuf) -> PyResult<Controller> {
    let net = AnyPredictor::load(&path).map_err(raise)?;
    Ok(Controller {
        net: Arc::new(net),
        path,
    })
}

#[pymethods]
impl Controller {
    /// `(lower, mean, upper)` for each row of `states` (N, S) and `inputs` (N, L).
    ///
    /// `exact=True` (the default) runs each row through the exact forward pass
    /// of the control loop (the same numbers as a `Session`'s decisions);
    /// `exact=False` runs the whole batch through the training kernels (`f32`
    /// products with fused fast activations; every engine but tract), faster on
    /// large batches and within about 1e-5 (relative to 1 + |output|) of the
    /// exact pass.
    #[pyo3(signature = (states, inputs, exact = true))]
    fn predict<'py>(
        &self,
        py: Python<'py>,
        states: &Bound<'py, PyAny>,
        inputs: &Bound<'py, PyAny>,
        exact: bool,
    ) -> PyResult<Bounds<'py>> {
        let d = self.net.dims();
        let (n, _, s) = matrix(states, "states", None, Some(d.state))?;
        let (_, _, u) = matrix(inputs, "inputs", Some(n), Some(d.input))?;
        let net = &self.net;
        if !exact && let Some((mlp, layout)) = net.batch_network() {
            let result = py.allow_threads(|| fast_batch(&mlp, layout, d, n, &s, &u));
            let (lo, me, hi) = result.map_err(CalibrationError::new_err)?;
            return Ok((
                out2(py, lo, d.action)?,
                out2(py, me, d.action)?,
                out2(py, hi, d.action)?,
            ));
        }
        let result = py.allow_threads(|| -> Result<_, String> {
            let (mut lo, mut me, mut hi) = (
                Vec::with_capacity(n * d.action),
                Vec::with_capacity(n * d.action),
                Vec::with_capacity(n * d.action),
            );
            let mut scratch = Default::default();
            let mut out = QuantileOutput::default();
            for k in 0..n {
                net.predict_into(
                    &s[k * d.state..(k + 1) * d.state],
                    &u[k * d.input..(k + 1) * d.input],
                    &mut scratch,
                    &mut out,
                )
                .map_err(|e| format!("row {k}: {e}"))?;
                lo.extend_from_slice(&out.lower);
                me.extend_from_slice(&out.mean);
                hi.extend_from_slice(&out.upper);
            }
            Ok((lo, me, hi))
        });
        let (lo, me, hi) = result.map_err(CalibrationError::new_err)?;
        Ok((
            out2(py, lo, d.action)?,
            out2(py, me, d.action)?,
            out2(py, hi, d.action)?,
        ))
    }

    /// State width S.
    #[getter]
    fn state_dim(&self) -> usize {
        self.net.dims().state
    }
    /// Input width L.
    #[getter]
    fn input_dim(&self) -> usize {
        self.net.dims().input
    }
    /// Action width A.
    #[getter]
    fn action_dim(&self) -> usize {
        self.net.dims().action
    }
    /// "quantile" or "point".
    #[getter]
    fn kind(&self) -> &'static str {
        self.net.kind().name()
    }
    /// What computes the predictions.
    #[getter]
    fn engine(&self) -> &'static str {
        self.net.engine().name()
    }
    /// The file it was loaded from.
    #[getter]
    fn path(&self) -> PathBuf {
        self.path.clone()
    }
    fn __repr__(&self) -> String {
        let d = self.net.dims();
        format!(
            "Controller({:?}, engine={}, kind={}, state_dim={}, input_dim={}, action_dim={})",
            self.path.display().to_string(),
            self.net.engine().name(),
            self.net.kind().name(),
            d.state,
            d.input,
            d.action
        )
    }
}

/// `(lower, mean, upper)`, row-major.
type Rows = (Vec<f64>, Vec<f64>, Vec<f64>);

/// The batch through [`teleop_model::forward_rows_fast`], split into
/// `(lower, mean, upper)` (a point predictor's three are its output).
fn fast_batch(
    mlp: &Mlp,
    layout: OutputLayout,
    d: PredictorDims,
    n: usize,
    s: &[f64],
    u: &[f64],
) -> Result<Rows, String> {
    let w = d.state + d.input;
    let mut x = Vec::with_capacity(n * w);
    for k in 0..n {
        for (what, v) in [
            ("states", &s[k * d.state..(k + 1) * d.state]),
            ("inputs", &u[k * d.input..(k + 1) * d.input]),
        ] {
            if let Some(j) = v.iter().position(|x| !x.is_finite()) {
                return Err(format!(
                    "row {k}: {what}[{k}, {j}] = {} is not finite",
                    v[j]
                ));
            }
            x.extend(v.iter().map(|v| *v as f32));
        }
    }
    let mut raw = Vec::new();
    forward_rows_fast(mlp, &x, &mut raw).map_err(|e| e.to_string())?;
    let a = d.action;
    let width = raw.len() / n.max(1);
    let widen = |k: usize, part: usize| {
        raw[k * width + part * a..k * width + (part + 1) * a]
            .iter()
            .map(|v| f64::from(*v))
    };
    let (mut lo, mut me, mut hi) = (
        Vec::with_capacity(n * a),
        Vec::with_capacity(n * a),
        Vec::with_capacity(n * a),
    );
    for k in 0..n {
        match layout {
            OutputLayout::Quantile => {
                lo.extend(widen(k, 0));
                me.extend(widen(k, 1));
                hi.extend(widen(k, 2));
            }
            OutputLayout::Point => {
                lo.extend(widen(k, 0));
                me.extend(widen(k, 0));
                hi.extend(widen(k, 0));
            }
        }
    }
    Ok((lo, me, hi))
}
