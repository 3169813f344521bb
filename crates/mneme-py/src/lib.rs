//! `mneme` for Python: the agent loop, MPC over given dynamics, world models and run records
//! over NumPy arrays
//! (PyO3, abi3). The Python package (`python/mneme`) re-exports these classes and adds the
//! Gymnasium wrappers and the Reacher benchmark.

mod agent;
mod array;
mod config;
mod cost;
mod memory;
mod model;
mod mpc;
mod record;

use pyo3::exceptions::{PyOSError, PyValueError};
use pyo3::prelude::*;

pyo3::create_exception!(
    _mneme,
    MnemeError,
    PyValueError,
    "An error from mneme (bad shapes, non-finite values, bad settings, corrupt files): the Rust \
     library's message. A subclass of ValueError; file-system errors are OSError."
);

/// A mneme error as a Python exception: file-system errors become `OSError`, everything else
/// `MnemeError` (a `ValueError`), with the library's message.
pub(crate) fn to_py(e: mneme::Error) -> PyErr {
    match e {
        mneme::Error::Io { .. } => PyOSError::new_err(e.to_string()),
        other => MnemeError::new_err(other.to_string()),
    }
}

/// A `serde` value as the Python object `json.loads` makes of it (dicts, lists, numbers).
pub(crate) fn to_python<T: serde::Serialize>(py: Python<'_>, value: &T) -> PyResult<Py<PyAny>> {
    let text = serde_json::to_string(value).map_err(|e| MnemeError::new_err(e.to_string()))?;
    Ok(py.import("json")?.call_method1("loads", (text,))?.unbind())
}

/// The extension module `mneme._mneme`.
#[pymodule]
fn _mneme(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("MnemeError", m.py().get_type::<MnemeError>())?;
    m.add_class::<agent::Agent>()?;
    m.add_class::<cost::GoalCost>()?;
    m.add_class::<memory::Memory>()?;
    m.add_class::<model::WorldModel>()?;
    m.add_class::<mpc::Mpc>()?;
    m.add_class::<record::RunRecorder>()?;
    m.add_function(wrap_pyfunction!(agent::default_config, m)?)?;
    Ok(())
}
