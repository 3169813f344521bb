//! The episode runner (DESIGN.md §1): exploration, then MPC with per-step model selection and
//! an end-of-episode memory update, while the environment changes without notice.

use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::calibrate::calibration_study;
use super::config::{ExperimentConfig, MergeBy};
use super::metrics::summarise;
use crate::Result;
use crate::env::arm::reach::ReachingTask;
use crate::env::arm::{Arm3, ArmConfig, Variant};
use crate::env::{Env, InputTransform, Task};
use crate::memory::{Decision, Memory, Selector};
use crate::model::{Dataset, OffsetEstimator, WorldDynamics};
use crate::plan::{ColoredNoise, Mpc};
use crate::report::{EpisodeKind, RunData, StepRecord};

/// Episodes of each environment the run's calibration study fits on (the default of
/// `mneme calibrate --fit-episodes`): three, as a block of the default schedule holds after
/// its environment's first stay.
pub const CALIBRATION_FIT_EPISODES: usize = 3;

/// Independent random streams derived from the experiment seed.
fn stream(seed: u64, k: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(k);
    rng
}

/// Training seed of the models made at the end of `episode`.
fn training_seed(seed: u64, episode: usize) -> u64 {
    seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (episode as u64 + 1).wrapping_mul(0xBF58_476D_1CE4_E5B9)
}

/// Everything one episode produced, before the memory update.
pub(crate) struct EpisodeLog {
    pub env: Variant,
    pub kind: EpisodeKind,
    pub target: [f64; 2],
    pub steps: Vec<StepRecord>,
    pub time_to_target_s: Option<f64>,
    pub final_distance_m: f64,
    pub decision: Decision,
}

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

/// Model input and target of one transition (original units, f64).
fn transition(
    transform: &InputTransform,
    s: &[f64],
    u: &[f64],
    next: &[f64],
) -> (Vec<f64>, Vec<f64>) {
    let sf: Vec<f32> = s.iter().map(|&v| v as f32).collect();
    let uf: Vec<f32> = u.iter().map(|&v| v as f32).collect();
    let mut x = vec![0.0f32; transform.input_dim()];
    transform.apply(&sf, &uf, &mut x);
    (
        x.iter().map(|&v| f64::from(v)).collect(),
        next.iter().zip(s).map(|(a, b)| a - b).collect(),
    )
}

/// Runs the experiment; `progress` is called after every episode.
pub fn run(config: &ExperimentConfig, progress: &mut dyn FnMut(Progress)) -> Result<RunOutput> {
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
    let transform = probe.input_transform();
    let mut memory = Memory::new(config.memory.clone())?;
    let mut mpc = Mpc::new(&config.mpc, probe.spec())?;
    // The blocks' per-step selection and adaptation use as many threads as the rollouts.
    let threads = config.mpc.rollout.resolved_threads();
    let (mut env_rng, mut task_rng, mut plan_rng) = (
        stream(config.seed, 1),
        stream(config.seed, 2),
        stream(config.seed, 3),
    );
    let mut logs: Vec<EpisodeLog> = Vec::with_capacity(schedule.len());
    // The block of each environment, for the known-environment baseline only.
    let mut env_blocks: Vec<(Variant, usize)> = Vec::new();
    for (episode, &variant) in schedule.iter().enumerate() {
        let mut env = arm_for(variant)?;
        let goal = task.sample_goal(&mut task_rng);
        let target = [goal[0], goal[1]];
        let mut state = env.reset(&mut env_rng);
        let (mut xs, mut ys) = (Vec::new(), Vec::new());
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
            state: std::array::from_fn(|i| s[i]),
            action: std::array::from_fn(|i| u[i]),
            ee: env.end_effector(s),
            target,
            distance_m: task.distance(s, &goal),
            plan_ms,
        };
        let kind = if episode == 0 {
            EpisodeKind::Explore
        } else {
            EpisodeKind::Mpc
        };
        if episode == 0 {
            let n = config.exploration.steps;
            let noise = ColoredNoise::new(config.exploration.colored_noise_exponent, n)?;
            let mut actions = vec![vec![0.0f32; n]; 3];
            for a in &mut actions {
                noise.sample(&mut env_rng, a);
            }
            for t in 0..n {
                let u: Vec<f64> = (0..3)
                    .map(|j| {
                        (config.exploration.amplitude * f64::from(actions[j][t])).clamp(-1.0, 1.0)
                    })
                    .collect();
                steps.push(record(
                    t,
                    memory.next_id(),
                    Vec::new(),
                    &state,
                    &u,
                    0.0,
                    &env,
                ));
                let next = env.step(&u)?;
                let (x, y) = transition(&transform, &state, &u, &next);
                xs.extend(x);
                ys.extend(y);
                state = next;
                if reached.is_none() && task.is_success(&state, &goal) {
                    reached = Some((t + 1) as f64 * dt);
                }
            }
        } else {
            let mut selector = Selector::new(&memory)?.with_threads(threads);
            if config.adapt_in_episode {
                selector = selector.with_adaptation(&memory)?;
            }
            let mut offset = OffsetEstimator::new(config.offset_window);
            mpc.reset();
            let mut lls: Vec<Option<f64>> = Vec::new();
            for t in 0..config.task.episode_steps {
                let block_id = selector.selected();
                memory.mark_used(block_id, episode)?;
                let model = selector.planning_model(&memory, block_id)?;
                let mut dynamics =
                    WorldDynamics::new(model, transform.clone(), config.rollout_noise)?;
                if config.offset_window > 0 {
                    dynamics.set_output_offset(&offset.offset(model)?)?;
                }
                let clock = Instant::now();
                let u = mpc
                    .act(&mut dynamics, &task, &state, &goal, &mut plan_rng)?
                    .to_vec();
                let plan_ms = clock.elapsed().as_secs_f64() * 1e3;
                steps.push(record(t, block_id, lls.clone(), &state, &u, plan_ms, &env));
                let next = env.step(&u)?;
                let (x, y) = transition(&transform, &state, &u, &next);
                let scores = selector.observe(&memory, &x, &y)?;
                offset.push(&x, &y);
                lls = vec![None; memory.next_id()];
                for (id, ll) in selector.block_ids().zip(scores) {
                    lls[id] = Some(ll);
                }
                xs.extend(x);
                ys.extend(y);
                state = next;
                if reached.is_none() && task.is_success(&state, &goal) {
                    reached = Some((t + 1) as f64 * dt);
                }
            }
        }
        let data = Dataset::new(xs, ys, transform.input_dim(), transform.state_dim())?;
        let seed = training_seed(config.seed, episode);
        let decision = if episode == 0 {
            let id = memory.insert(data, episode, seed)?;
            Decision {
                action: crate::memory::DecisionKind::Inserted,
                block: id,
                tests: Vec::new(),
                reason: "the memory was empty".into(),
            }
        } else if config.merge_by == MergeBy::KnownEnv {
            let same_as = env_blocks.iter().find(|(v, _)| *v == variant).map(|e| e.1);
            memory.end_episode_known(data, episode, seed, same_as)?
        } else {
            memory.end_episode(data, episode, seed)?
        };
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
        logs.push(EpisodeLog {
            env: variant,
            kind,
            target,
            steps,
            time_to_target_s: reached,
            final_distance_m,
            decision,
        });
    }
    // How calibrated the models are on later episodes of each environment (the report's
    // reliability diagrams): the first CALIBRATION_FIT_EPISODES of each, fitted as the memory
    // fits its blocks.
    let names: Vec<String> = schedule.iter().map(ToString::to_string).collect();
    let calibration = calibration_study(
        &memory,
        &names,
        &config.memory.model,
        CALIBRATION_FIT_EPISODES,
        training_seed(config.seed, schedule.len()),
    )?;
    let mut record = summarise(
        config,
        &probe,
        &schedule,
        logs,
        started.elapsed().as_secs_f64(),
    );
    record.calibration = Some(calibration);
    Ok(RunOutput { record, memory })
}
