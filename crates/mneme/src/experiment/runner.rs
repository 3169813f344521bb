//! The episode runner (DESIGN.md §1): exploration, then MPC with per-step model selection and
//! an end-of-episode memory update, while the environment changes without notice.

use std::path::Path;
use std::time::Instant;

use super::calibrate::calibration_study;
use super::checkpoint::{self, RunState, Streams};
use super::config::{AgentKind, ExperimentConfig, MergeBy};
use super::metrics::{EpisodeRecord, RunInfo, summarise};
use crate::Result;
use crate::agent::{Agent, exploration_actions, stream, training_seed};
use crate::env::arm::reach::ReachingTask;
use crate::env::arm::{Arm3, ArmConfig, Variant};
use crate::env::{Env, Task};
use crate::memory::Memory;
use crate::report::{EpisodeKind, EpisodeTiming, RunData, StepRecord, resident_mib};

/// Episodes of each environment the run's calibration study fits on (the default of
/// `mneme calibrate --fit-episodes`): three, as a block of the default schedule holds after
/// its environment's first stay.
pub const CALIBRATION_FIT_EPISODES: usize = 3;

/// What a run produced: the record (summary + steps) and the final memory.
pub struct RunOutput {
    /// `summary.json` and `steps.csv` contents.
    pub record: RunData,
    /// The memory at the end.
    pub memory: Memory,
}

/// Progress of a run, reported after each episode.
#[derive(Clone, Debug)]
pub struct Progress {
    /// Episodes finished.
    pub done: usize,
    /// Episodes in the schedule.
    pub total: usize,
    /// One line about the episode just finished.
    pub message: String,
}

/// Runs the experiment; `progress` is called after every episode.
pub fn run(config: &ExperimentConfig, progress: &mut dyn FnMut(Progress)) -> Result<RunOutput> {
    run_checkpointed(config, None, progress)
}

/// [`run`], continuing from the checkpoint in folder `checkpoint` when there is one, and
/// writing one there after every episode: a run killed at any point and run again with the
/// same config and folder ends with the same record (`summary.json`) as one never interrupted.
/// The finished episodes' records stay in the checkpoint's episodes file until the run's end,
/// not in memory.
pub fn run_checkpointed(
    config: &ExperimentConfig,
    checkpoint: Option<&Path>,
    progress: &mut dyn FnMut(Progress),
) -> Result<RunOutput> {
    config.validate()?;
    let started = Instant::now();
    let schedule = config.schedule.resolve(config.seed)?;
    let arm_for = |v: Variant| {
        Arm3::new(ArmConfig {
            variant: v,
            ..config.arm.clone()
        })
    };
    let probe = arm_for(Variant::E1)?;
    let task = ReachingTask::new(config.task.clone(), probe.params())?;
    let spec = probe.spec().clone();
    let agent_config = config.agent();
    let resumed = match checkpoint {
        Some(dir) => checkpoint::load(dir, config.seed)?,
        None => None,
    };
    let (mut agent, state) = match resumed {
        Some((state, memory)) => (
            Agent::with_memory(
                agent_config,
                &spec,
                probe.input_transform(),
                task.clone(),
                memory,
            )?,
            Some(state),
        ),
        None => (
            Agent::new(agent_config, &spec, probe.input_transform(), task.clone())?,
            None,
        ),
    };
    let (mut env_rng, mut task_rng) = (stream(config.seed, 1), stream(config.seed, 2));
    // The oracle baseline plans over the true simulator with its own planner (the agent's
    // planning stream), the agent only observing.
    let mut oracle = match config.agent_kind {
        AgentKind::OracleDynamics => Some((
            crate::plan::Mpc::new(&config.mpc, &spec)?,
            stream(config.seed, 3),
        )),
        _ => None,
    };
    // The single block of the one-model baselines.
    let mut only_block: Option<usize> = None;
    // The finished episodes' records, kept here only without a checkpoint (with one they are
    // in its episodes file, read back at the end), and their count.
    let mut logs: Vec<EpisodeRecord> = Vec::new();
    let mut finished = 0;
    // The block of each environment, for the known-environment baseline only.
    let mut env_blocks: Vec<(Variant, usize)> = Vec::new();
    if let Some(state) = state {
        let s = &state.streams;
        Streams::seek(&mut env_rng, &s.env)?;
        Streams::seek(&mut task_rng, &s.task)?;
        let [plan, explore] = agent.streams_mut();
        Streams::seek(plan, &s.plan)?;
        Streams::seek(explore, &s.explore)?;
        if let (Some((_, rng)), Some(pos)) = (&mut oracle, &s.oracle) {
            Streams::seek(rng, pos)?;
        }
        only_block = state.only_block;
        env_blocks = state.env_blocks;
        finished = state.episodes;
        if finished > schedule.len() {
            return Err(crate::Error::config(
                "checkpoint",
                format!(
                    "it holds {finished} episodes, the schedule has {}",
                    schedule.len()
                ),
            ));
        }
    }
    let mut timings = Vec::new();
    for (episode, &variant) in schedule.iter().enumerate().skip(finished) {
        let episode_clock = Instant::now();
        let mut env = arm_for(variant)?;
        let goal = task.sample_goal(&mut task_rng);
        let mut state = env.reset(&mut env_rng);
        // The oracle's model of this episode: only the simulator's pure transition is used.
        let mut truth = oracle.as_mut().map(|(mpc, _)| {
            mpc.reset();
            crate::plan::Oracle::new(env.clone())
        });
        let mut steps = Vec::new();
        let mut reached = None;
        let dt = env.spec().dt;
        let record = |step: usize,
                      block: usize,
                      lls: Vec<Option<f64>>,
                      s: &[f64],
                      u: &[f64],
                      plan_ms: f64,
                      env: &Arm3| StepRecord {
            episode,
            step,
            env: variant.to_string(),
            block,
            log_likelihoods: lls,
            state: s.to_vec(),
            action: u.to_vec(),
            ee: env.end_effector(s).to_vec(),
            target: goal.clone(),
            distance_m: task.distance(s, &goal),
            plan_ms,
        };
        // Episode 0 explores with actions drawn from the environment's stream (the agent's own
        // exploration serves callers that do not drive it); later episodes ask the agent.
        let (kind, explore) = if episode == 0 {
            let actions = exploration_actions(&config.exploration, &spec, &mut env_rng)?;
            (EpisodeKind::Explore, Some(actions))
        } else {
            (EpisodeKind::Mpc, None)
        };
        let n = explore
            .as_ref()
            .map_or(config.task.episode_steps, |a| a.len());
        for t in 0..n {
            let (u, block, plan_ms) = match &explore {
                Some(actions) => (actions[t].clone(), agent.memory().next_id(), 0.0),
                None => {
                    let clock = Instant::now();
                    let u = match (&mut oracle, &mut truth) {
                        (Some((mpc, rng)), Some(truth)) => {
                            mpc.act(truth, &task, &state, &goal, rng)?.to_vec()
                        }
                        _ => agent.act(&state, &goal)?,
                    };
                    let plan_ms = clock.elapsed().as_secs_f64() * 1e3;
                    // No block drives while CUSUM's new dynamics do: the id they would get.
                    let block = agent
                        .selected_block()
                        .unwrap_or_else(|| agent.memory().next_id());
                    (u, block, plan_ms)
                }
            };
            steps.push(record(
                t,
                block,
                agent.scores().to_vec(),
                &state,
                &u,
                plan_ms,
                &env,
            ));
            let next = env.step(&u)?;
            agent.observe(&state, &u, &next)?;
            state = next;
            if reached.is_none() && task.is_success(&state, &goal) {
                reached = Some((t + 1) as f64 * dt);
            }
        }
        let faults = agent.faults().to_vec();
        let update_clock = Instant::now();
        let decision = match config.agent_kind {
            AgentKind::SingleModel => agent.end_episode_known(only_block)?,
            AgentKind::LatestModel => agent.end_episode_replacing(only_block)?,
            _ if config.merge_by == MergeBy::KnownEnv => {
                let same_as = env_blocks.iter().find(|(v, _)| *v == variant).map(|e| e.1);
                agent.end_episode_known(same_as)?
            }
            _ => agent.end_episode()?,
        };
        let update_s = update_clock.elapsed().as_secs_f64();
        only_block.get_or_insert(decision.block);
        if !env_blocks.iter().any(|(v, _)| *v == variant) {
            env_blocks.push((variant, decision.block));
        }
        let final_distance_m = task.distance(&state, &goal);
        progress(Progress {
            done: episode + 1,
            total: schedule.len(),
            message: format!(
                "ep {episode} {variant}: {} ({:.3} m), {:?} block {}",
                reached.map_or("missed".to_string(), |t| format!("reached in {t:.2} s")),
                final_distance_m,
                decision.action,
                decision.block
            ),
        });
        let record = EpisodeRecord {
            env: variant.to_string(),
            kind,
            target: goal,
            steps,
            time_to_target_s: reached,
            final_distance_m,
            decision,
            faults,
        };
        if let Some(dir) = checkpoint {
            let [plan, explore] = agent.streams_mut();
            let streams = Streams {
                env: Streams::position(&env_rng),
                task: Streams::position(&task_rng),
                plan: Streams::position(plan),
                explore: Streams::position(explore),
                oracle: oracle.as_ref().map(|(_, rng)| Streams::position(rng)),
            };
            let state = RunState {
                seed: config.seed,
                streams,
                only_block,
                env_blocks: env_blocks.clone(),
                episodes: finished + 1,
            };
            // The record is on disk now: the run's memory does not grow with its episodes.
            checkpoint::save(dir, &state, agent.memory(), &record)?;
        } else {
            logs.push(record);
        }
        finished += 1;
        release_freed_memory();
        timings.push(EpisodeTiming {
            episode,
            episode_s: episode_clock.elapsed().as_secs_f64(),
            update_s,
            rss_mib: resident_mib(),
            heap_mib: heap_mib(),
        });
    }
    if let Some(dir) = checkpoint {
        logs = checkpoint::episode_records(dir, finished)?;
    }
    // How calibrated the models are on later episodes of each environment (the report's
    // reliability diagrams): the first CALIBRATION_FIT_EPISODES of each, fitted as the memory
    // fits its blocks.
    let names: Vec<String> = schedule.iter().map(ToString::to_string).collect();
    let memory = agent.into_memory();
    let calibration = calibration_study(
        &memory,
        &names,
        &config.memory.model,
        CALIBRATION_FIT_EPISODES,
        training_seed(config.seed, schedule.len()),
    )?;
    let info = RunInfo {
        seed: config.seed,
        dt_s: spec.dt,
        state_names: probe.state_names(),
        link_lengths: Some(probe.params().link_lengths.to_vec()),
        merge_test: config.memory.merge_test,
    };
    let mut record = summarise(info, logs, started.elapsed().as_secs_f64());
    if let Some(timing) = record.timing.as_mut() {
        timing.episodes = timings;
    }
    record.calibration = Some(calibration);
    Ok(RunOutput { record, memory })
}

/// Hands the allocator's free pages back to the system (glibc's `malloc_trim`; nothing
/// elsewhere), once per episode. glibc raises its mmap threshold as large buffers are freed,
/// so later ones (training batches, the last-layer fit over a block's rows) come from the heap
/// and stay resident once freed: a 120-episode run held 178 MiB resident after its last
/// episode, against 38 MiB with the threshold fixed (docs/EXPERIMENTS.md, "Long runs").
/// A foreign call, hence `unsafe` (the `libc` crate declares the same function, no safer).
#[allow(unsafe_code)]
fn release_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        unsafe extern "C" {
            fn malloc_trim(pad: usize) -> std::ffi::c_int;
        }
        // SAFETY: malloc_trim takes no pointer and only returns free memory of glibc's arenas
        // to the system; it may be called at any time from any thread.
        unsafe {
            malloc_trim(0);
        }
    }
}

/// The bytes the allocator has handed out and not had back, MiB: glibc's `mallinfo`, the
/// heap's allocated chunks (`uordblks`) plus the mmapped ones (`hblkhd`), all arenas; `None`
/// off glibc. Its fields are C ints, read as unsigned: right up to 4 GiB each (`mallinfo2`,
/// which has no such limit, needs glibc 2.33). A foreign call, hence `unsafe`.
#[allow(unsafe_code)]
fn heap_mib() -> Option<f64> {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        use std::ffi::c_int;
        /// glibc's `struct mallinfo`, field for field (its layout: two fields are read).
        #[repr(C)]
        #[allow(dead_code)]
        struct Mallinfo {
            arena: c_int,
            ordblks: c_int,
            smblks: c_int,
            hblks: c_int,
            hblkhd: c_int,
            usmblks: c_int,
            fsmblks: c_int,
            uordblks: c_int,
            fordblks: c_int,
            keepcost: c_int,
        }
        unsafe extern "C" {
            fn mallinfo() -> Mallinfo;
        }
        // SAFETY: mallinfo takes nothing and returns a struct by value; it only reads the
        // allocator's statistics, under its locks, and may be called from any thread.
        let m = unsafe { mallinfo() };
        let bytes = |v: c_int| f64::from(u32::from_ne_bytes(v.to_ne_bytes()));
        Some((bytes(m.uordblks) + bytes(m.hblkhd)) / (1024.0 * 1024.0))
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    None
}
