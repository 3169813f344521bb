//! `calibration.json`: the calibration study of a run (see `mneme calibrate` and
//! [`crate::experiment::calibration_study`]), shown in the report as reliability diagrams.

use serde::{Deserialize, Serialize};

use crate::model::{Calibration, Evaluation};

/// File name of the study inside a run folder.
pub const CALIBRATION_FILE: &str = "calibration.json";

/// One calibration method's scale and evaluations.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MethodEvaluation {
    /// The method.
    pub method: Calibration,
    /// Its kappa from the cross-fit of the fitting episodes.
    pub scale: f64,
    /// On the environment's later episodes (`None` when there are none).
    pub later: Option<Evaluation>,
    /// On every other environment's episodes (`None` when there are none).
    pub other: Option<Evaluation>,
}

/// The study of one environment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EnvCalibration {
    /// The environment, e.g. `e1`.
    pub env: String,
    /// The episodes the model was fitted on.
    pub fit_episodes: Vec<usize>,
    /// Its later episodes, evaluated as `later`.
    pub later_episodes: Vec<usize>,
    /// Every method, [`Calibration::None`] first.
    pub methods: Vec<MethodEvaluation>,
}

/// `calibration.json`: the study of every environment met at least `fit_episodes` times.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CalibrationStudy {
    /// Episodes of an environment the model is fitted on (its first ones).
    pub fit_episodes: usize,
    /// The method the run's models use (`memory.model.calibration`).
    pub configured: Calibration,
    /// One entry per environment, in order of first appearance.
    pub envs: Vec<EnvCalibration>,
    /// The environments left out because a numerical fault stopped their study (a model whose
    /// predictive is not finite or not positive definite on some row), each with the fault;
    /// absent from the JSON when there is none.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub faults: Vec<String>,
}
