//! `mneme.RunRecorder`: a run driven from Python recorded as `mneme run` records its runs
//! (`summary.json`, `steps.csv`, the memory, the figure and the report), so that
//! `mneme table` and `mneme report` read it.

use std::time::Instant;

use mneme::experiment::{EpisodeRecord, RunInfo, calibration_study, summarise};
use mneme::report::{EpisodeKind, StepRecord};
use numpy::{AllowTypeChange, PyArrayLike1};
use pyo3::prelude::*;

use crate::agent::Agent;
use crate::array::vector;
use crate::{MnemeError, to_py};

/// The episode being recorded.
struct Episode {
    /// The agent's index of the episode (it counts on from a loaded memory's episodes).
    agent_episode: usize,
    env: String,
    target: Vec<f64>,
    steps: Vec<StepRecord>,
    explored: bool,
}

/// Records a run step by step: call `step` after every `Agent.act` (before `observe`), and
/// `end_episode` after every `Agent.end_episode`; `save` writes the run folder.
///
/// `env` names each episode's true dynamics (e.g. the polarity regime): the metrics score the
/// memory's blocks against it; the agent never sees it. Distances are in the task's units;
/// `dt` is the control period in seconds.
#[pyclass(module = "mneme._mneme")]
pub struct RunRecorder {
    dt: f64,
    state_names: Option<Vec<String>>,
    episodes: Vec<EpisodeRecord>,
    /// The agent's index of the first recorded episode (0 unless it began from a memory).
    first_agent_episode: Option<usize>,
    current: Option<Episode>,
    started: Instant,
}

#[pymethods]
impl RunRecorder {
    #[new]
    #[pyo3(signature = (dt, *, state_names = None))]
    fn new(dt: f64, state_names: Option<Vec<String>>) -> PyResult<Self> {
        if !(dt > 0.0 && dt.is_finite()) {
            return Err(MnemeError::new_err(format!(
                "run recorder: dt must be finite and > 0 seconds, got {dt}"
            )));
        }
        Ok(Self {
            dt,
            state_names,
            episodes: Vec::new(),
            first_agent_episode: None,
            current: None,
            started: Instant::now(),
        })
    }

    /// Records one step of `agent`'s current episode in environment `env`: the observation it
    /// acted on, the action, the episode's target and the distance to it, the planning time
    /// in ms, and optionally the steered point (in the target's space).
    #[pyo3(signature = (agent, env, obs, action, target, distance, *, plan_ms = 0.0, point = None))]
    #[allow(clippy::too_many_arguments)]
    fn step(
        &mut self,
        agent: PyRef<'_, Agent>,
        env: String,
        obs: PyArrayLike1<'_, f64, AllowTypeChange>,
        action: PyArrayLike1<'_, f64, AllowTypeChange>,
        target: PyArrayLike1<'_, f64, AllowTypeChange>,
        distance: f64,
        plan_ms: f64,
        point: Option<PyArrayLike1<'_, f64, AllowTypeChange>>,
    ) -> PyResult<()> {
        let inner = agent.inner();
        let target = vector("target", target, None)?;
        let state = vector("observation", obs, None)?;
        if let Some(names) = &self.state_names {
            if names.len() != state.len() {
                return Err(MnemeError::new_err(format!(
                    "run recorder: {} state names for an observation of {}",
                    names.len(),
                    state.len()
                )));
            }
        }
        let (episode, recorded) = (inner.episode(), self.episodes.len());
        let cur = self.current.get_or_insert_with(|| Episode {
            agent_episode: episode,
            env: env.clone(),
            target: target.clone(),
            steps: Vec::new(),
            explored: false,
        });
        if cur.env != env {
            return Err(MnemeError::new_err(format!(
                "run recorder: episode {episode} began in {:?} and now says {env:?}; call \
                 end_episode between episodes",
                cur.env
            )));
        }
        let selected = inner.selected_block();
        cur.explored |= inner.exploring();
        cur.steps.push(StepRecord {
            // The record numbers its own episodes from 0.
            episode: recorded,
            step: cur.steps.len(),
            env,
            block: selected.unwrap_or(inner.memory().next_id()),
            log_likelihoods: inner.scores().to_vec(),
            state,
            action: vector("action", action, None)?,
            ee: point
                .map(|p| vector("point", p, None))
                .transpose()?
                .unwrap_or_default(),
            target,
            distance_m: distance,
            plan_ms,
        });
        Ok(())
    }

    /// Closes the episode after `agent.end_episode()`: `reached_s` is the time (s) at which
    /// the target was first reached (`None`: never), `final_distance` the distance at the end.
    #[pyo3(signature = (agent, reached_s, final_distance))]
    fn end_episode(
        &mut self,
        agent: PyRef<'_, Agent>,
        reached_s: Option<f64>,
        final_distance: f64,
    ) -> PyResult<()> {
        let cur = self.current.take().ok_or_else(|| {
            MnemeError::new_err("run recorder: end_episode before any step of the episode")
        })?;
        // The agent's episode counter has moved past the recorded episode's.
        let Some(decision) = agent
            .last_decision()
            .filter(|_| agent.inner().episode() == cur.agent_episode + 1)
        else {
            self.current = Some(cur);
            return Err(MnemeError::new_err(
                "run recorder: call agent.end_episode() before recorder.end_episode()",
            ));
        };
        self.first_agent_episode.get_or_insert(cur.agent_episode);
        self.episodes.push(EpisodeRecord {
            env: cur.env,
            kind: if cur.explored {
                EpisodeKind::Explore
            } else {
                EpisodeKind::Mpc
            },
            target: cur.target,
            steps: cur.steps,
            time_to_target_s: reached_s,
            final_distance_m: final_distance,
            faults: agent.last_faults().to_vec(),
            decision: decision.clone(),
        });
        Ok(())
    }

    /// Episodes recorded.
    #[getter]
    fn episodes(&self) -> usize {
        self.episodes.len()
    }

    /// Writes the run folder `path` (which must not exist; it appears complete or not at all):
    /// `summary.json`, `steps.csv`, `config.toml` (the agent's settings), the memory, the
    /// calibration study of environments with at least `calibration_fit_episodes + 1`
    /// episodes (when the agent began with an empty memory, so that the memory's episodes are
    /// the recorded ones), the figure and the report.
    #[pyo3(signature = (path, agent, *, calibration_fit_episodes = 3))]
    fn save(
        &self,
        py: Python<'_>,
        path: std::path::PathBuf,
        agent: PyRef<'_, Agent>,
        calibration_fit_episodes: usize,
    ) -> PyResult<()> {
        if self.current.is_some() {
            return Err(MnemeError::new_err(
                "run recorder: an episode is still open; call end_episode first",
            ));
        }
        if self.episodes.is_empty() {
            return Err(MnemeError::new_err("run recorder: no episode recorded"));
        }
        let inner = agent.inner();
        let p = self.episodes[0].steps.first().map_or(0, |s| s.state.len());
        let info = RunInfo {
            seed: inner.config().seed,
            dt_s: self.dt,
            state_names: self
                .state_names
                .clone()
                .unwrap_or_else(|| mneme::env::default_state_names(p)),
            link_lengths: None,
            merge_test: inner.memory().config().merge_test,
        };
        let episodes = self.episodes.clone();
        let from_empty = self.first_agent_episode == Some(0);
        let runtime = self.started.elapsed().as_secs_f64();
        let config = toml::to_string(inner.config())
            .map_err(|e| MnemeError::new_err(format!("agent config as TOML: {e}")))?;
        py.detach(|| -> mneme::Result<()> {
            let names: Vec<String> = episodes.iter().map(|e| e.env.clone()).collect();
            let mut record = summarise(info, episodes, runtime);
            let memory = inner.memory();
            if from_empty {
                record.calibration = Some(calibration_study(
                    memory,
                    &names,
                    &memory.config().model,
                    calibration_fit_episodes,
                    inner.config().seed,
                )?);
            }
            write_folder(&path, &config, &record, memory)
        })
        .map_err(to_py)
    }
}

/// Writes the run folder through `.NAME.partial` beside it, renamed into place at the end.
fn write_folder(
    path: &std::path::Path,
    config: &str,
    record: &mneme::report::RunData,
    memory: &mneme::memory::Memory,
) -> mneme::Result<()> {
    let exists = |p: &std::path::Path| {
        mneme::Error::io(
            p,
            std::io::Error::new(
                std::io::ErrorKind::AlreadyExists,
                "the run folder exists already; runs are never overwritten",
            ),
        )
    };
    if path.exists() {
        return Err(exists(path));
    }
    let name = path
        .file_name()
        .ok_or_else(|| mneme::Error::config("run recorder", "the run folder needs a name"))?;
    let parent = path.parent().filter(|p| !p.as_os_str().is_empty());
    if let Some(parent) = parent {
        std::fs::create_dir_all(parent).map_err(|e| mneme::Error::io(parent, e))?;
    }
    let partial = parent
        .unwrap_or(std::path::Path::new("."))
        .join(format!(".{}.partial", name.to_string_lossy()));
    if partial.exists() {
        std::fs::remove_dir_all(&partial).map_err(|e| mneme::Error::io(&partial, e))?;
    }
    std::fs::create_dir(&partial).map_err(|e| mneme::Error::io(&partial, e))?;
    mneme::io::atomic_write(
        &partial.join(mneme::experiment::CONFIG_FILE),
        config.as_bytes(),
    )?;
    mneme::report::save_run(&partial, record)?;
    memory.save(&partial.join(mneme::experiment::MEMORY_DIR))?;
    mneme::report::render(record, &partial)?;
    if path.exists() {
        return Err(exists(path));
    }
    std::fs::rename(&partial, path).map_err(|e| mneme::Error::io(path, e))
}
