//! `mneme bench --suite memory`: per-step selection cost (`Selector::observe`) for 4/16/32/64
//! blocks at W = 100 (the default: the whole episode) and for 4 blocks over episodes (and
//! windows) of 1000 and 10 000 steps, split into the steps that fill the window (t <= W) and 40
//! steps after (t > W, the window sliding); the per-step in-episode adaptation
//! (`WorldModel::condition` on one transition, per block); the whole per-step memory work with
//! adaptation (scoring every block, then bringing the selected block's adapted model up to
//! date) for 4 blocks (the experiment's defaults) and 32, on one and on the default threads;
//! and the end-of-episode chi^2 test
//! (`chi_square_test`, both variants) for n = 100/1000/10000 transitions per block. Models have
//! the default architecture but are trained for a few epochs on synthetic data: the cost depends
//! on sizes, not on quality.

use std::time::Instant;

use anyhow::Context;
use mneme::bench::Timing;
use mneme::memory::{Memory, MemoryConfig, MergeTest, Selector, chi_square_test};
use mneme::model::{Dataset, ModelConfig, WorldModel};
use serde::Serialize;

use super::bench_blr::time_budget;
use super::bench_network::{INPUT_DIM, OUTPUT_DIM, synthetic};

#[derive(Serialize)]
struct SelectRow {
    blocks: usize,
    window: usize,
    /// `observe` during steps 1..=W (the window filling).
    filling_ms: Timing,
    /// `observe` during steps W+1..=W+min(2W, 40) (a full, sliding window).
    full_ms: Timing,
    /// `full_ms.median / blocks`.
    per_block_ms: f64,
}

/// The whole per-step memory work with adaptation: `Selector::observe`, then
/// `Selector::planning_model` of the selected block, over 100-step episodes at W = 100.
#[derive(Serialize)]
struct StepRow {
    blocks: usize,
    threads: usize,
    timing_ms: Timing,
}

#[derive(Serialize)]
struct TestRow {
    n: usize,
    test: MergeTest,
    timing_ms: Timing,
}

#[derive(Serialize)]
struct Report {
    /// The kernels that ran.
    kernels: super::Kernels,
    hidden_layers: usize,
    hidden_width: usize,
    input_dim: usize,
    output_dim: usize,
    selection: Vec<SelectRow>,
    /// `WorldModel::condition` on one transition, per block, over the steps of an episode.
    adaptation_ms_per_block: Timing,
    /// The default threads.
    threads: usize,
    /// The whole per-step memory work with adaptation at W = 100.
    step: Vec<StepRow>,
    chi_square: Vec<TestRow>,
}

fn quick_model_config(epochs: usize) -> ModelConfig {
    let mut cfg = ModelConfig::default();
    cfg.train.max_epochs = epochs;
    cfg
}

fn memory_of(blocks: usize, window: usize) -> anyhow::Result<Memory> {
    let mut memory = Memory::new(MemoryConfig {
        window,
        min_window: 1,
        model: quick_model_config(2),
        ..MemoryConfig::default()
    })?;
    for b in 0..blocks {
        memory
            .insert(synthetic(200, 100 + b as u64)?, b, b as u64)
            .with_context(|| format!("inserting block {b}"))?;
    }
    Ok(memory)
}

/// Row `r` of `stream`: model input and target.
fn transition(stream: &Dataset, r: usize) -> (&[f64], &[f64]) {
    (
        &stream.inputs()[r * INPUT_DIM..(r + 1) * INPUT_DIM],
        &stream.targets()[r * OUTPUT_DIM..(r + 1) * OUTPUT_DIM],
    )
}

fn bench_selection() -> anyhow::Result<Vec<SelectRow>> {
    let stream = synthetic(1000, 7)?;
    let mut out = Vec::new();
    // Blocks at the default window (the whole 100-step episode), then episodes (and windows)
    // of 100, 1000 and 10 000 steps at 4 blocks.
    let cases = [4, 16, 32, 64]
        .map(|b| (100, b))
        .into_iter()
        .chain([(1000, 4), (10000, 4)]);
    for (window, blocks) in cases {
        let memory = memory_of(blocks, window)?;
        let (mut filling, mut full) = (Vec::new(), Vec::new());
        // Three episodes for the small cases, one for the long ones.
        let episodes = if blocks <= 4 && window <= 100 { 3 } else { 1 };
        // The window fills (every step of an episode as long as the window), then slides for
        // 40 steps.
        let steps = window + 40;
        for e in 0..episodes {
            let mut selector = Selector::new(&memory)?;
            for t in 0..steps {
                let (x, y) = transition(&stream, (e * steps + t) % stream.rows());
                let start = Instant::now();
                let lls = selector.observe(&memory, x, y)?;
                let ms = start.elapsed().as_secs_f64() * 1e3;
                std::hint::black_box(lls);
                if t < window {
                    filling.push(ms);
                } else {
                    full.push(ms);
                }
            }
        }
        let full_ms = Timing::from_samples(full);
        out.push(SelectRow {
            blocks,
            window,
            filling_ms: Timing::from_samples(filling),
            per_block_ms: full_ms.median / blocks as f64,
            full_ms,
        });
    }
    Ok(out)
}

/// `Selector::observe` with adaptation, then the selected block's planning model, over three
/// 100-step episodes of a memory of `memory` at W = 100, on `threads` threads.
fn bench_step_work(memory: &Memory, threads: usize) -> anyhow::Result<Timing> {
    let stream = synthetic(300, 9)?;
    let mut ms = Vec::with_capacity(stream.rows());
    for episode in 0..3 {
        let mut selector = Selector::new(memory)?
            .with_threads(threads)
            .with_adaptation(memory)?;
        for r in episode * 100..(episode + 1) * 100 {
            let (x, y) = transition(&stream, r);
            let start = Instant::now();
            std::hint::black_box(selector.observe(memory, x, y)?);
            if let Some(id) = selector.selected() {
                std::hint::black_box(selector.planning_model(memory, id)?);
            }
            ms.push(start.elapsed().as_secs_f64() * 1e3);
        }
    }
    Ok(Timing::from_samples(ms))
}

fn bench_steps(default_threads: usize) -> anyhow::Result<Vec<StepRow>> {
    let mut out = Vec::new();
    for blocks in [4, 32] {
        let memory = memory_of(blocks, 100)?;
        for threads in [1, default_threads] {
            out.push(StepRow {
                blocks,
                threads,
                timing_ms: bench_step_work(&memory, threads)?,
            });
        }
    }
    Ok(out)
}

/// Conditions a model on the transitions of three 100-step episodes, one at a time, timing each.
fn bench_adaptation() -> anyhow::Result<Timing> {
    let stream = synthetic(300, 8)?;
    let memory = memory_of(1, 10)?;
    let block = memory.blocks().first().context("one block")?;
    let mut ms = Vec::with_capacity(stream.rows());
    for episode in 0..3 {
        let mut model = block.model.clone();
        for r in episode * 100..(episode + 1) * 100 {
            let (x, y) = transition(&stream, r);
            let start = Instant::now();
            model.condition(x, y)?;
            ms.push(start.elapsed().as_secs_f64() * 1e3);
        }
    }
    Ok(Timing::from_samples(ms))
}

fn bench_chi_square() -> anyhow::Result<Vec<TestRow>> {
    let cfg = quick_model_config(1);
    let mut out = Vec::new();
    for n in [100, 1000, 10000] {
        let (cand_data, block_data) = (synthetic(n, 31)?, synthetic(n, 32)?);
        let (cand, _) = WorldModel::fit(&cfg, &cand_data).context("training the candidate")?;
        let (block, _) = WorldModel::fit(&cfg, &block_data).context("training the block")?;
        for test in [MergeTest::Literal, MergeTest::BothEpistemic] {
            let mut failed = None;
            let timing_ms = time_budget(4000.0, || {
                if let Err(e) = chi_square_test(&cand, &cand_data, 0, &block, &block_data, test) {
                    failed = Some(e);
                }
            });
            if let Some(e) = failed {
                return Err(anyhow::Error::new(e).context(format!("chi-square test n = {n}")));
            }
            out.push(TestRow { n, test, timing_ms });
        }
    }
    Ok(out)
}

/// Runs the suite and prints a table or JSON.
pub fn run(json: bool) -> anyhow::Result<()> {
    let cfg = ModelConfig::default();
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let report = Report {
        kernels: super::Kernels::current(),
        hidden_layers: cfg.network.hidden_layers,
        hidden_width: cfg.network.hidden_width,
        input_dim: INPUT_DIM,
        output_dim: OUTPUT_DIM,
        selection: bench_selection()?,
        adaptation_ms_per_block: bench_adaptation()?,
        threads,
        step: bench_steps(threads)?,
        chi_square: bench_chi_square()?,
    };
    if json {
        outln!("{}", serde_json::to_string_pretty(&report)?)?;
        return Ok(());
    }
    outln!(
        "per-step selection (Selector::observe), {}x{} network, D = {INPUT_DIM}, p = {OUTPUT_DIM} (ms):",
        report.hidden_layers,
        report.hidden_width
    )?;
    outln!("      W  blocks  t<=W median    p95   t>W median    p95   per block")?;
    for r in &report.selection {
        outln!(
            "  {:>5} {:>7} {:>12.3} {:>6.3} {:>12.3} {:>6.3} {:>11.4}",
            r.window,
            r.blocks,
            r.filling_ms.median,
            r.filling_ms.p95,
            r.full_ms.median,
            r.full_ms.p95,
            r.per_block_ms
        )?;
    }
    let a = &report.adaptation_ms_per_block;
    outln!(
        "in-episode adaptation (WorldModel::condition, one transition), per block: median {:.3} \
         ms, p95 {:.3} ms",
        a.median,
        a.p95
    )?;
    for r in &report.step {
        outln!(
            "per-step memory work with adaptation (W = 100), {} blocks, {} thread(s): median \
             {:.3} ms, p95 {:.3} ms",
            r.blocks,
            r.threads,
            r.timing_ms.median,
            r.timing_ms.p95
        )?;
    }
    outln!("end-of-episode chi^2 test (chi_square_test, both directions), n per block (ms):")?;
    for r in &report.chi_square {
        outln!(
            "  n = {:>5} {:<15} median {:>9.2}  p95 {:>9.2}  ({} samples)",
            r.n,
            format!("{:?}", r.test),
            r.timing_ms.median,
            r.timing_ms.p95,
            r.timing_ms.samples
        )?;
    }
    Ok(())
}
