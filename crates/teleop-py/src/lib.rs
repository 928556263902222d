//! `conformal_teleop`: the Python package of conformal-teleop (pyo3 + rust-numpy).
//!
//! The Rust crates do the work; this crate only converts: numpy arrays in
//! (float32 or float64, any memory order or strides; a wrong shape names the
//! argument and the shape), numpy arrays and plain objects out, and every
//! Rust error raised as [`CalibrationError`] (a `ValueError`) with the Rust
//! message. Nothing panics into the interpreter.
//!
//! One file per concept: `arrays` (conversions), `calibrator`
//! (`Calibrator`, `Interval`, `Step`), `monitor` (`Monitor`), `controller`
//! (`load_controller`, `Controller`), `replay` (`replay`, `published_runs`),
//! `session` (`Session`, `Decision`), `live` (a session in memory or in
//! the store, each step committed as it ends).

use pyo3::prelude::*;

mod arrays;
mod calibrator;
mod controller;
mod errors;
mod monitor;
mod replay;
mod session;

pub use errors::CalibrationError;

/// The method names, the same strings as `cteleop replay --method`.
#[pyfunction]
fn methods() -> Vec<&'static str> {
    conformal::MethodKind::ALL
        .iter()
        .map(|m| m.name())
        .collect()
}

/// Calibrators, the uncertainty monitor, controllers, replays and live
/// sessions of conformal-teleop, computed in Rust.
#[pymodule]
fn conformal_teleop(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("CalibrationError", m.py().get_type::<CalibrationError>())?;
    m.add_function(wrap_pyfunction!(methods, m)?)?;
    m.add_class::<calibrator::Calibrator>()?;
    m.add_class::<calibrator::Interval>()?;
    m.add_class::<calibrator::Step>()?;
    m.add_class::<monitor::Monitor>()?;
    m.add_class::<controller::Controller>()?;
    m.add_function(wrap_pyfunction!(controller::load_controller, m)?)?;
    m.add_function(wrap_pyfunction!(replay::replay, m)?)?;
    m.add_function(wrap_pyfunction!(replay::published_runs, m)?)?;
    m.add_class::<session::Session>()?;
    m.add_class::<session::Decision>()?;
    Ok(())
}
