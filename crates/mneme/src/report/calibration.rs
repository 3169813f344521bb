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
}

/// Side of a reliability diagram, SVG units.
const DIAGRAM: f64 = 220.0;

/// A reliability diagram of one environment (inline SVG): observed against nominal coverage on
/// its later episodes, the joint ellipsoid (solid) and the marginal intervals (dashed), for the
/// uncalibrated predictive (grey) and the configured calibration (`colour`); the diagonal is a
/// calibrated predictive. `None` without later episodes.
pub fn reliability_svg(
    env: &EnvCalibration,
    configured: Calibration,
    colour: &str,
) -> Option<String> {
    use super::style::{FONT_FAMILY, escape, px};
    use std::fmt::Write as _;
    let pick = |m: Calibration| env.methods.iter().find(|e| e.method == m);
    let raw = pick(Calibration::None)?.later.as_ref()?;
    let cal = pick(configured).and_then(|m| m.later.as_ref());
    let (left, top, side) = (34.0, 22.0, DIAGRAM - 46.0);
    let at = |level: f64, observed: f64| {
        format!(
            "{},{}",
            px(left + side * level),
            px(top + side * (1.0 - observed))
        )
    };
    let mut s = String::new();
    let _ = write!(
        s,
        r##"<svg class="reliability" data-env="{}" width="{DIAGRAM}" height="{DIAGRAM}" viewBox="0 0 {DIAGRAM} {DIAGRAM}" font-family="{FONT_FAMILY}, sans-serif" font-size="10"><rect x="0" y="0" width="{DIAGRAM}" height="{DIAGRAM}" fill="#fff" stroke="#ddd"/><rect x="{left}" y="{top}" width="{side}" height="{side}" fill="none" stroke="#ccc"/><path d="M{} L{}" stroke="#999" stroke-dasharray="2 2"/><text x="8" y="14" font-size="11" fill="#222">{} · later episodes</text>"##,
        escape(&env.env),
        at(0.0, 0.0),
        at(1.0, 1.0),
        escape(&env.env)
    );
    let mut line = |e: &crate::model::Evaluation, stroke: &str| {
        for (joint, dash) in [(true, ""), (false, r#" stroke-dasharray="4 3""#)] {
            let points: Vec<String> = e
                .calibration_curve
                .iter()
                .map(|c| at(c.level, if joint { c.joint } else { c.marginal }))
                .collect();
            let _ = write!(
                s,
                r#"<polyline fill="none" stroke="{stroke}" stroke-width="1.5"{dash} points="{}"/>"#,
                points.join(" ")
            );
        }
    };
    line(raw, "#aaa");
    if let Some(cal) = cal {
        line(cal, colour);
    }
    let _ = write!(
        s,
        r##"<text x="{left}" y="{}" fill="#555">0</text><text x="{}" y="{}" text-anchor="end" fill="#555">nominal 1</text><text x="{}" y="{}" text-anchor="end" fill="#555">1</text></svg>"##,
        px(DIAGRAM - 8.0),
        px(left + side),
        px(DIAGRAM - 8.0),
        px(left - 4.0),
        px(top + 8.0),
    );
    s.push('\n');
    Some(s)
}
