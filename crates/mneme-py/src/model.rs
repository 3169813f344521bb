//! `mneme.WorldModel`: a network with an exact Bayesian last layer, fitted and queried from
//! NumPy.

use mneme::model::{Dataset, ModelConfig};
use numpy::{AllowTypeChange, PyArray1, PyArray2, PyArray3, PyArrayLike2};
use pyo3::prelude::*;

use crate::array::{matrix, out1, shaped};
use crate::config::parse_config;
use crate::{MnemeError, to_py};

/// A world model `y = f(x) + noise`: a feature network whose last layer is an exact Bayesian
/// linear regression with heteroskedastic noise, so its predictive splits into aleatoric
/// (noise) and epistemic (model) covariance.
#[pyclass(module = "mneme._mneme", frozen)]
pub struct WorldModel {
    inner: mneme::model::WorldModel,
}

#[pymethods]
impl WorldModel {
    /// Fits a model to inputs `X` `(n, D)` and targets `Y` `(n, p)`. `episodes` lists the
    /// lengths in rows of the consecutive episodes in the data (for the calibration's
    /// cross-fit; default: one episode). `seed` overrides `config`'s training seed.
    #[staticmethod]
    #[pyo3(signature = (x, y, *, config = None, seed = None, episodes = None))]
    fn fit(
        py: Python<'_>,
        x: PyArrayLike2<'_, f64, AllowTypeChange>,
        y: PyArrayLike2<'_, f64, AllowTypeChange>,
        config: Option<&Bound<'_, PyAny>>,
        seed: Option<u64>,
        episodes: Option<Vec<usize>>,
    ) -> PyResult<Self> {
        let mut config: ModelConfig = parse_config(
            py,
            config,
            "model config",
            ModelConfig::from_toml,
            ModelConfig::validate,
        )?;
        if let Some(seed) = seed {
            config.train.seed = seed;
        }
        let (x, n, d) = matrix("X", x, None)?;
        let (y, m, p) = matrix("Y", y, None)?;
        if n != m {
            return Err(MnemeError::new_err(format!("X has {n} rows but Y has {m}")));
        }
        let data = Dataset::new(x, y, d, p).map_err(to_py)?;
        let episodes = episodes.unwrap_or_else(|| vec![n]);
        let (inner, _, _) = py
            .detach(|| mneme::model::WorldModel::fit_calibrated(&config, &data, &episodes))
            .map_err(to_py)?;
        Ok(Self { inner })
    }

    /// The predictive at inputs `X` `(n, D)`: `(mean (n, p), aleatoric (n, p, p),
    /// epistemic (n, p, p))`, in the targets' units.
    #[allow(clippy::type_complexity)]
    fn predict<'py>(
        &self,
        py: Python<'py>,
        x: PyArrayLike2<'py, f64, AllowTypeChange>,
    ) -> PyResult<(
        Bound<'py, PyArray2<f64>>,
        Bound<'py, PyArray3<f64>>,
        Bound<'py, PyArray3<f64>>,
    )> {
        let (x, n, _) = matrix("X", x, Some(self.inner.input_dim()))?;
        let pred = py.detach(|| self.inner.predict(&x)).map_err(to_py)?;
        let p = pred.output_dim;
        Ok((
            shaped(py, pred.mean, [n, p])?,
            shaped(py, pred.aleatoric, [n, p, p])?,
            shaped(py, pred.epistemic, [n, p, p])?,
        ))
    }

    /// Per-row predictive log-density (nats) of targets `Y` `(n, p)` at inputs `X` `(n, D)`.
    fn log_likelihood<'py>(
        &self,
        py: Python<'py>,
        x: PyArrayLike2<'py, f64, AllowTypeChange>,
        y: PyArrayLike2<'py, f64, AllowTypeChange>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let (x, n, _) = matrix("X", x, Some(self.inner.input_dim()))?;
        let (y, m, _) = matrix("Y", y, Some(self.inner.output_dim()))?;
        if n != m {
            return Err(MnemeError::new_err(format!("X has {n} rows but Y has {m}")));
        }
        let ll = self
            .inner
            .row_log_likelihoods(&x, &y, None)
            .map_err(to_py)?;
        Ok(out1(py, ll))
    }

    /// Saves the model to folder `path` (the format of `mneme train`).
    fn save(&self, path: std::path::PathBuf) -> PyResult<()> {
        self.inner.save(&path).map_err(to_py)
    }

    /// Reads a model saved by `save` or `mneme train`.
    #[staticmethod]
    fn load(path: std::path::PathBuf) -> PyResult<Self> {
        Ok(Self {
            inner: mneme::model::WorldModel::load(&path).map_err(to_py)?,
        })
    }

    /// Input dimension D.
    #[getter]
    fn input_dim(&self) -> usize {
        self.inner.input_dim()
    }

    /// Output dimension p.
    #[getter]
    fn output_dim(&self) -> usize {
        self.inner.output_dim()
    }

    fn __repr__(&self) -> String {
        format!(
            "WorldModel(input_dim={}, output_dim={})",
            self.inner.input_dim(),
            self.inner.output_dim()
        )
    }
}
