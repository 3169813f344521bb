//! The calibration study of a run (`mneme calibrate`): per environment, a model fitted on its
//! first episodes, evaluated on its later episodes (same dynamics, data it has not seen) and on
//! the other environments' episodes, uncalibrated and under every calibration method.

use crate::memory::Memory;
use crate::model::{Calibration, CrossFit, Dataset, ModelConfig, WorldModel};
use crate::report::{CalibrationStudy, EnvCalibration, MethodEvaluation};
use crate::{Error, Result};

/// Runs the study on `memory`'s episodes ([`Memory::episodes`]: those its blocks still keep,
/// see [`crate::memory::MemoryConfig::keep_episodes`]), whose environments `schedule` names
/// (index = episode), fitting with `config` (training seed `seed`). A numerical fault in one
/// environment's study leaves that environment out, recorded in
/// [`CalibrationStudy::faults`] (and logged): the study is an analysis of the run, and never
/// the reason a run is lost.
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
    let (out, faults) = each_env(&envs, |env| {
        study_env(&episodes, schedule, env, config, fit_episodes, seed)
    })?;
    Ok(CalibrationStudy {
        fit_episodes,
        configured: config.calibration,
        envs: out,
        faults,
    })
}

/// `study` of every environment in `envs`, in order: the studies made, and a fault line
/// (`env: fault`) for each environment a numerical fault stopped; any other error ends it.
fn each_env(
    envs: &[String],
    study: impl Fn(&str) -> Result<Option<EnvCalibration>>,
) -> Result<(Vec<EnvCalibration>, Vec<String>)> {
    let (mut out, mut faults) = (Vec::new(), Vec::new());
    for env in envs {
        match study(env) {
            Ok(Some(s)) => out.push(s),
            Ok(None) => {}
            Err(e) if e.is_numerical() => {
                tracing::warn!("calibration study: {env} left out: {e}");
                faults.push(format!("{env}: {e}"));
            }
            Err(e) => return Err(e),
        }
    }
    Ok((out, faults))
}

/// The study of environment `env` (see [`calibration_study`]); `None` when it has fewer than
/// `fit_episodes` episodes.
fn study_env(
    episodes: &[(usize, usize, Dataset)],
    schedule: &[String],
    env: &str,
    config: &ModelConfig,
    fit_episodes: usize,
    seed: u64,
) -> Result<Option<EnvCalibration>> {
    let mine: Vec<&(usize, usize, Dataset)> = episodes
        .iter()
        .filter(|(e, _, _)| schedule[*e] == env)
        .collect();
    if mine.len() < fit_episodes {
        return Ok(None);
    }
    let (fit, later) = mine.split_at(fit_episodes);
    let fit_parts: Vec<&Dataset> = fit.iter().map(|e| &e.2).collect();
    let Some(fit_data) = Dataset::concat(&fit_parts)? else {
        return Ok(None);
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
    Ok(Some(EnvCalibration {
        env: env.to_string(),
        fit_episodes: fit.iter().map(|e| e.0).collect(),
        later_episodes: later.iter().map(|e| e.0).collect(),
        methods,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A numerical fault leaves its environment out, named with its fault; the others' studies
    /// stand; any other error still ends the study.
    #[test]
    fn a_numerical_fault_leaves_one_environment_out() -> Result<()> {
        let envs: Vec<String> = ["e1", "e2", "e3"].iter().map(|e| e.to_string()).collect();
        let made = |env: &str| EnvCalibration {
            env: env.to_string(),
            fit_episodes: vec![0],
            later_episodes: vec![],
            methods: vec![],
        };
        let (out, faults) = each_env(&envs, |env| match env {
            "e2" => Err(Error::NotPositiveDefinite {
                what: "predictive covariance of evaluation row 5".into(),
            }),
            "e3" => Ok(None),
            _ => Ok(Some(made(env))),
        })?;
        assert_eq!(out, vec![made("e1")]);
        assert_eq!(faults.len(), 1);
        assert!(
            faults[0].starts_with("e2: ") && faults[0].contains("evaluation row 5"),
            "{faults:?}"
        );
        let e = each_env(&envs, |_| Err(Error::config("calibrate", "bad"))).err();
        assert!(e.is_some_and(|e| !e.is_numerical()));
        Ok(())
    }
}
