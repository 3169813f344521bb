//! `mneme bench --suite agent`: the whole control step of the arm's agent as `mneme run` takes
//! it, the memory's work and the planning together: `Agent::act` (the selected block's adapted
//! model brought up to date, then iCEM over it) and `Agent::observe` of the transition that
//! follows (every block's window likelihood, the selection), with a memory of 4, 16, 32 and 64
//! blocks, on one thread and on the default threads, along 100-step closed-loop episodes of the
//! true arm. Issue 18 asks for this step within the 10 ms control period with 32 blocks on two
//! cores. The blocks are trained for a few epochs on random exploration of the arm: the cost
//! depends on sizes, not on the models' quality.

use std::time::Instant;

use anyhow::Context;
use mneme::agent::Agent;
use mneme::bench::Timing;
use mneme::env::arm::reach::{ReachConfig, ReachingTask};
use mneme::env::arm::{Arm3, ArmConfig};
use mneme::env::{Env, Task};
use mneme::experiment::ExperimentConfig;
use mneme::memory::{Memory, MemoryConfig};
use mneme::model::ModelConfig;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::bench_control::{bar, exploration};

/// Blocks in the memory of each case.
const BLOCKS: [usize; 4] = [4, 16, 32, 64];
/// Timed episodes per case, of the arm task's default length.
const EPISODES: usize = 3;

#[derive(Serialize)]
struct StepRow {
    blocks: usize,
    /// Threads of the planner and of the memory's per-step work.
    threads: usize,
    /// `act` then `observe`, per control step.
    step_ms: Timing,
    /// `act` alone: the planning block's adaptation and the planning.
    act_ms: Timing,
    /// `observe` alone: the memory's per-step selection.
    observe_ms: Timing,
}

#[derive(Serialize)]
struct Report {
    /// The kernels that ran.
    kernels: super::Kernels,
    /// The default threads.
    threads: usize,
    /// Control steps per episode.
    episode_steps: usize,
    rows: Vec<StepRow>,
}

/// A memory of `blocks` blocks, each trained for 2 epochs on 200 transitions of random
/// exploration of the arm (its own seed), with the experiment's memory settings otherwise.
fn memory_of(blocks: usize) -> anyhow::Result<Memory> {
    let mut model = ModelConfig::default();
    model.train.max_epochs = 2;
    let mut memory = Memory::new(MemoryConfig {
        model,
        ..ExperimentConfig::default().memory
    })?;
    for b in 0..blocks {
        let data = exploration(200, 1000 + b as u64).context("random exploration")?;
        memory
            .insert(data, b, b as u64)
            .with_context(|| format!("inserting block {b}"))?;
    }
    Ok(memory)
}

/// Times every control step of [`EPISODES`] closed-loop episodes of the arm's agent over
/// `memory`, its planner and memory on `threads` threads (0: the default). Between episodes the
/// episode joins the first block (not timed).
fn time_agent(memory: Memory, threads: usize) -> anyhow::Result<StepRow> {
    let mut arm = Arm3::new(ArmConfig::default())?;
    let reach = ReachConfig::default();
    let steps = reach.episode_steps;
    let task = ReachingTask::new(reach, arm.params())?;
    let mut config = ExperimentConfig::default().agent();
    config.mpc.rollout.threads = threads;
    let blocks = memory.blocks().len();
    let first = memory.blocks().first().map(|b| b.id);
    let spec = arm.spec().clone();
    let mut agent = Agent::with_memory(config, &spec, arm.input_transform(), task.clone(), memory)?;
    let mut rng = ChaCha8Rng::seed_from_u64(0x5eed_a9e7);
    let (mut step, mut act, mut observe) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..EPISODES {
        let mut state = arm.reset(&mut rng);
        let goal = task.sample_goal(&mut rng);
        for _ in 0..steps {
            let start = Instant::now();
            let u = agent.act(&state, &goal)?;
            let acted = start.elapsed().as_secs_f64() * 1e3;
            let next = arm.step(&u)?;
            let start = Instant::now();
            agent.observe(&state, &u, &next)?;
            let observed = start.elapsed().as_secs_f64() * 1e3;
            act.push(acted);
            observe.push(observed);
            step.push(acted + observed);
            state = next;
        }
        agent
            .end_episode_known(first)
            .context("ending a timed episode")?;
    }
    let threads = agent.config().mpc.rollout.resolved_threads();
    Ok(StepRow {
        blocks,
        threads,
        step_ms: Timing::from_samples(step),
        act_ms: Timing::from_samples(act),
        observe_ms: Timing::from_samples(observe),
    })
}

/// Runs the suite and prints a table or JSON.
pub fn run(json: bool) -> anyhow::Result<()> {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut rows = Vec::new();
    let pb = bar(2 * BLOCKS.len() as u64, "agent cases");
    for blocks in BLOCKS {
        // Trained once per size; each case runs on its own copy, which its episodes change.
        let memory = memory_of(blocks)?;
        for t in [1, 0] {
            let row = time_agent(memory.clone(), t)
                .with_context(|| format!("{blocks} blocks, threads {t}"))?;
            rows.push(row);
            pb.inc(1);
        }
    }
    pb.finish_and_clear();
    let report = Report {
        kernels: super::Kernels::current(),
        threads,
        episode_steps: ReachConfig::default().episode_steps,
        rows,
    };
    if json {
        outln!("{}", serde_json::to_string_pretty(&report)?)?;
        return Ok(());
    }
    outln!(
        "control step of the arm's agent (Agent::act + Agent::observe), {} episodes of {} steps \
         per case (ms):",
        EPISODES,
        report.episode_steps
    )?;
    outln!("  blocks  threads  step median    p95     act median  observe median  vs 1 thread")?;
    // Each case runs on one thread, then on the default threads: the default threads' speedup
    // over one shows a machine whose other cores are busy with other load (a shared virtual
    // machine), as against a slow build.
    for case in report.rows.chunks(2) {
        let one_thread = case[0].step_ms.median;
        for r in case {
            let speedup = if r.threads > 1 {
                format!("{:.2}x", one_thread / r.step_ms.median)
            } else {
                String::new()
            };
            let line = format!(
                "  {:>6} {:>8} {:>12.2} {:>6.2} {:>14.2} {:>15.2} {:>12}",
                r.blocks,
                r.threads,
                r.step_ms.median,
                r.step_ms.p95,
                r.act_ms.median,
                r.observe_ms.median,
                speedup
            );
            outln!("{}", line.trim_end())?;
        }
    }
    Ok(())
}
