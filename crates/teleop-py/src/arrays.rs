//! numpy arrays in and out. Inputs may be float32 or float64 (or anything
//! `numpy.asarray` turns into float64, e.g. a list), C- or Fortran-ordered or
//! strided: they are read through their strides, never assumed contiguous.
//! A wrong shape is an error naming the argument, the shape expected and the
//! shape given.

use numpy::ndarray::{Array1, Array2};
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArrayDyn, PyReadonlyArrayDyn, PyUntypedArrayMethods,
};
use pyo3::prelude::*;

use crate::errors::CalibrationError;

/// The values of `obj` in row-major order, and its shape.
fn read_any(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<(Vec<usize>, Vec<f64>)> {
    // A C-contiguous array is copied as one slice; any other layout is read
    // element by element through its strides (in row-major order).
    if let Ok(a) = obj.extract::<PyReadonlyArrayDyn<'_, f64>>() {
        let v = match a.as_slice() {
            Ok(s) if a.is_c_contiguous() => s.to_vec(),
            _ => a.as_array().iter().copied().collect(),
        };
        return Ok((a.shape().to_vec(), v));
    }
    if let Ok(a) = obj.extract::<PyReadonlyArrayDyn<'_, f32>>() {
        let v = match a.as_slice() {
            Ok(s) if a.is_c_contiguous() => s.iter().map(|v| f64::from(*v)).collect(),
            _ => a.as_array().iter().map(|v| f64::from(*v)).collect(),
        };
        return Ok((a.shape().to_vec(), v));
    }
    if obj.downcast::<PyArrayDyn<f64>>().is_err() && obj.hasattr("dtype")? {
        let dtype = obj.getattr("dtype")?.str()?.to_string();
        return Err(CalibrationError::new_err(format!(
            "{name}: expected a float32 or float64 array, got dtype {dtype}"
        )));
    }
    // A list or a scalar: as numpy would read it.
    let np = obj.py().import("numpy")?;
    let arr = np
        .call_method1("asarray", (obj, "float64"))
        .map_err(|e| CalibrationError::new_err(format!("{name}: not an array of numbers ({e})")))?;
    let a = arr.extract::<PyReadonlyArrayDyn<'_, f64>>()?;
    Ok((a.shape().to_vec(), a.as_array().iter().copied().collect()))
}

/// A shape as Python writes it: `(3,)`, `(2, 7)`.
fn shape_text(shape: &[usize]) -> String {
    let parts: Vec<String> = shape.iter().map(usize::to_string).collect();
    match parts.as_slice() {
        [one] => format!("({one},)"),
        _ => format!("({})", parts.join(", ")),
    }
}

/// The first finite value beyond the `f32` range the controllers compute in
/// (the Rust session refuses them too); NaN and infinities are left to the
/// calibrator, whose errors name them.
fn beyond_f32(v: &[f64]) -> Option<(usize, f64)> {
    v.iter()
        .position(|x| x.is_finite() && x.abs() > f64::from(f32::MAX))
        .map(|i| (i, v[i]))
}

/// A vector of `len` values (any `len` when `None`).
pub(crate) fn vector(obj: &Bound<'_, PyAny>, name: &str, len: Option<usize>) -> PyResult<Vec<f64>> {
    let (shape, v) = read_any(obj, name)?;
    if let Some((i, x)) = beyond_f32(&v) {
        return Err(CalibrationError::new_err(format!(
            "{name}[{i}] = {x:e} is beyond the float32 range (|x| <= 3.4e38)"
        )));
    }
    match (shape.as_slice(), len) {
        ([n], Some(l)) if *n == l => Ok(v),
        ([_], None) => Ok(v),
        (_, Some(l)) => Err(CalibrationError::new_err(format!(
            "{name}: expected shape ({l},), got {}",
            shape_text(&shape)
        ))),
        (_, None) => Err(CalibrationError::new_err(format!(
            "{name}: expected a vector, got shape {}",
            shape_text(&shape)
        ))),
    }
}

/// A `(rows, cols)` matrix, row-major; `rows` and `cols` checked when given.
pub(crate) fn matrix(
    obj: &Bound<'_, PyAny>,
    name: &str,
    rows: Option<usize>,
    cols: Option<usize>,
) -> PyResult<(usize, usize, Vec<f64>)> {
    let (shape, v) = read_any(obj, name)?;
    let expected = format!(
        "({}, {})",
        rows.map_or("T".into(), |r| r.to_string()),
        cols.map_or("A".into(), |c| c.to_string())
    );
    match shape.as_slice() {
        [r, c] if rows.is_none_or(|x| x == *r) && cols.is_none_or(|x| x == *c) => {
            if let Some((i, x)) = beyond_f32(&v) {
                return Err(CalibrationError::new_err(format!(
                    "{name}[{}, {}] = {x:e} is beyond the float32 range (|x| <= 3.4e38)",
                    i / c,
                    i % c
                )));
            }
            Ok((*r, *c, v))
        }
        _ => Err(CalibrationError::new_err(format!(
            "{name}: expected shape {expected}, got {}",
            shape_text(&shape)
        ))),
    }
}

/// `v` as a 1-D float64 numpy array.
pub(crate) fn out1<'py>(py: Python<'py>, v: Vec<f64>) -> Bound<'py, PyArray1<f64>> {
    Array1::from_vec(v).into_pyarray(py)
}

/// `v` (row-major, `cols` wide) as a `(len / cols, cols)` float64 numpy array.
pub(crate) fn out2<'py>(
    py: Python<'py>,
    v: Vec<f64>,
    cols: usize,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let rows = v.len().checked_div(cols).unwrap_or(0);
    let a = Array2::from_shape_vec((rows, cols), v)
        .map_err(|e| CalibrationError::new_err(e.to_string()))?;
    Ok(a.into_pyarray(py))
}
