//! Every Rust error reaches Python as a `CalibrationError`, a `ValueError`.

use pyo3::PyErr;
use pyo3::create_exception;
use pyo3::exceptions::PyValueError;

create_exception!(
    conformal_teleop,
    CalibrationError,
    PyValueError,
    "A refused value, setting, file or step; the message is the Rust library's. A subclass of ValueError."
);

/// `e` as a `CalibrationError` with its whole chain of causes.
pub(crate) fn raise(e: impl std::fmt::Display) -> PyErr {
    CalibrationError::new_err(e.to_string())
}

/// An anyhow error with its context chain (`a: b: c`).
pub(crate) fn raise_chain(e: &anyhow::Error) -> PyErr {
    CalibrationError::new_err(format!("{e:#}"))
}
