//! The calibration study of a run (`mneme calibrate`): per environment, a model fitted on its
//! first episodes, evaluated on its later episodes (same dynamics, data it has not seen) and on
//! the other environments' episodes, uncalibrated and under every calibration method.

use crate::memory::Memory;
use crate::model::{Calibration, CrossFit, Dataset, ModelConfig, WorldModel};
use crate::report::{CalibrationStudy, EnvCalibration, MethodEvaluation};
use crate::{Error, Result};

/// Runs the study on `memory`'s episodes, whose environments `schedule` names (index =
/// episode), fitting with `config` (training seed `seed`).
pub fn calibration_study(
    memory: &Memory,
    schedule: &[String],
    config: &ModelConfig,
    fit_episodes: usize,
    seed: u64,
) -> Result<CalibrationStudy> {
    if fit_episodes == 0 {
        return Err(Error::config(
            "calibrate",
            "--fit-episodes must be at least 1",
        ));
    }
    let episodes = memory.episodes()?;
    let env_of = |e: usize| {
        schedule.get(e).cloned().ok_or_else(|| {
            Error::config(
                "calibrate",
                format!("episode {e} of the memory is not in the run's schedule"),
            )
        })
    };
    let mut envs: Vec<String> = Vec::new();
    for (e, _, _) in &episodes {
        let env = env_of(*e)?;
        if !envs.contains(&env) {
            envs.push(env);
        }
    }
    let mut out = Vec::new();
    for env in envs {
        let mine: Vec<&(usize, usize, Dataset)> = episodes
            .iter()
            .filter(|(e, _, _)| schedule[*e] == env)
            .collect();
        if mine.len() < fit_episodes {
            continue;
        }
        let (fit, later) = mine.split_at(fit_episodes);
        let fit_parts: Vec<&Dataset> = fit.iter().map(|e| &e.2).collect();
        let Some(fit_data) = Dataset::concat(&fit_parts)? else {
            continue;
        };
        let lengths: Vec<usize> = fit_parts.iter().map(|d| d.rows()).collect();
        let mut cfg = config.clone();
        cfg.train.seed = seed;
        let (model, _) = WorldModel::fit(&cfg, &fit_data)?;
        let cross = CrossFit::new(&cfg, &fit_data, &lengths)?;
        let later_data = Dataset::concat(&later.iter().map(|e| &e.2).collect::<Vec<_>>())?;
        let other: Vec<&Dataset> = episodes
            .iter()
            .filter(|(e, _, _)| schedule[*e] != env)
            .map(|e| &e.2)
            .collect();
        let other_data = Dataset::concat(&other)?;
        let mut methods = Vec::new();
        for method in [
            Calibration::None,
            Calibration::Likelihood,
            Calibration::Median,
        ] {
            let scale = cross.scale(method, fit_data.output_dim())?;
            let mut m = model.clone();
            m.set_calibration_scale(scale)?;
            methods.push(MethodEvaluation {
                method,
                scale,
                later: later_data.as_ref().map(|d| m.evaluate(d)).transpose()?,
                other: other_data.as_ref().map(|d| m.evaluate(d)).transpose()?,
            });
        }
        out.push(EnvCalibration {
            env,
            fit_episodes: fit.iter().map(|e| e.0).collect(),
            later_episodes: later.iter().map(|e| e.0).collect(),
            methods,
        });
    }
    Ok(CalibrationStudy {
        fit_episodes,
        configured: config.calibration,
        envs: out,
    })
}
