//! NumPy arrays in and out: shapes checked with messages that name the argument.

use numpy::ndarray::IntoDimension;
use numpy::{AllowTypeChange, PyArray, PyArray1, PyArrayLike1, PyArrayLike2, PyArrayMethods};
use pyo3::prelude::*;

use crate::MnemeError;

/// A 1-D array-like (NumPy array of any real dtype, list, ...) as `f64`s; `len`, when given,
/// is checked.
pub(crate) fn vector(
    what: &str,
    value: PyArrayLike1<'_, f64, AllowTypeChange>,
    len: Option<usize>,
) -> PyResult<Vec<f64>> {
    let v = value.as_array().to_vec();
    if let Some(n) = len.filter(|&n| n != v.len()) {
        return Err(MnemeError::new_err(format!(
            "{what}: expected {n} values, got {}",
            v.len()
        )));
    }
    Ok(v)
}

/// A 2-D array-like as row-major `f64`s and its shape; `cols`, when given, is checked.
pub(crate) fn matrix(
    what: &str,
    value: PyArrayLike2<'_, f64, AllowTypeChange>,
    cols: Option<usize>,
) -> PyResult<(Vec<f64>, usize, usize)> {
    let a = value.as_array();
    let (rows, c) = a.dim();
    if let Some(n) = cols.filter(|&n| n != c) {
        return Err(MnemeError::new_err(format!(
            "{what}: expected {n} columns, got shape ({rows}, {c})"
        )));
    }
    Ok((a.iter().copied().collect(), rows, c))
}

/// `v` as a 1-D array.
pub(crate) fn out1(py: Python<'_>, v: Vec<f64>) -> Bound<'_, PyArray1<f64>> {
    PyArray1::from_vec(py, v)
}

/// Row-major `v` as an array of shape `dims` (e.g. `[n, p]` or `[n, p, p]`).
pub(crate) fn shaped<D: IntoDimension>(
    py: Python<'_>,
    v: Vec<f64>,
    dims: D,
) -> PyResult<Bound<'_, PyArray<f64, D::Dim>>> {
    PyArray1::from_vec(py, v).reshape(dims)
}
