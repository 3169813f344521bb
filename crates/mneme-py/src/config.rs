//! Settings from Python: `None` (the defaults), a dict (the TOML file's keys, unknown keys are
//! errors) or the path of a TOML file.

use pyo3::prelude::*;
use pyo3::types::PyDict;
use serde::de::DeserializeOwned;

use crate::{MnemeError, to_py};

/// Settings `T` from `config`; `what` names them in errors, `from_toml` parses (and validates)
/// a file's text, `validate` checks a dict's.
pub(crate) fn parse_config<T: DeserializeOwned + Default>(
    py: Python<'_>,
    config: Option<&Bound<'_, PyAny>>,
    what: &str,
    from_toml: fn(&str, &str) -> mneme::Result<T>,
    validate: fn(&T) -> mneme::Result<()>,
) -> PyResult<T> {
    let Some(config) = config.filter(|c| !c.is_none()) else {
        return Ok(T::default());
    };
    if let Ok(dict) = config.cast::<PyDict>() {
        let text: String = py
            .import("json")?
            .call_method1("dumps", (dict,))?
            .extract()?;
        let cfg: T =
            serde_json::from_str(&text).map_err(|e| MnemeError::new_err(format!("{what}: {e}")))?;
        validate(&cfg).map_err(to_py)?;
        return Ok(cfg);
    }
    let path: std::path::PathBuf = config.extract().map_err(|_| {
        MnemeError::new_err(format!(
            "{what}: expected a dict, the path of a TOML file, or None"
        ))
    })?;
    let text = std::fs::read_to_string(&path).map_err(|e| to_py(mneme::Error::io(&path, e)))?;
    from_toml(&text, &path.display().to_string()).map_err(to_py)
}
