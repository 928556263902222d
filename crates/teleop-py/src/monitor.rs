//! `Monitor`: flags the steps whose interval is too wide to act on (U > beta).

use conformal::UncertaintyMonitor;
use numpy::PyArray1;
use pyo3::prelude::*;

use crate::arrays::vector;
use crate::calibrator::Interval;
use crate::errors::raise;

/// The uncertainty monitor of paper eq. 11: a step is flagged, and the robot
/// should stop or ask for help, when its interval's U = ||upper - lower||_2
/// exceeds `beta` (>= 0, finite).
///
///     Monitor(beta=0.05).check(interval) -> bool
///     Monitor(beta=0.05).flags(uncertainty) -> numpy bool array
#[pyclass(module = "conformal_teleop", frozen)]
pub struct Monitor {
    inner: UncertaintyMonitor,
}

#[pymethods]
impl Monitor {
    #[new]
    #[pyo3(signature = (beta = 0.05))]
    fn new(beta: f64) -> PyResult<Self> {
        Ok(Self {
            inner: UncertaintyMonitor::new(beta).map_err(raise)?,
        })
    }

    /// The threshold.
    #[getter]
    fn beta(&self) -> f64 {
        self.inner.beta()
    }

    /// Whether `interval` is flagged (its U > beta; an unbounded one always is).
    fn check(&self, interval: &Interval) -> bool {
        self.inner.flags(interval.uncertainty)
    }

    /// The flag of each U in `uncertainty` (any shape of 1-D values; NaN is not flagged).
    fn flags<'py>(
        &self,
        py: Python<'py>,
        uncertainty: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<bool>>> {
        let u = vector(uncertainty, "uncertainty", None)?;
        let f: Vec<bool> = u.iter().map(|x| self.inner.flags(*x)).collect();
        Ok(PyArray1::from_vec(py, f))
    }

    fn __repr__(&self) -> String {
        format!("Monitor(beta={})", self.inner.beta())
    }
}
