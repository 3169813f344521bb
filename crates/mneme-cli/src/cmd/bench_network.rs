//! `mneme bench --suite network`: training time at 100/1000/10000 rows and batched inference
//! rows/s at batch 1/100/1000/10000 as a fraction of the single-core GEMM rate measured in the
//! same run, at the default network size.

use std::time::Instant;

use anyhow::Context;
use mneme::bench::{Timing, time};
use mneme::model::{Dataset, ModelConfig, Network, Workspace, gemm_gflops_1core, train, tri_len};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

/// Model input and target sizes of the 3-dof arm (cos q, sin q, qdot, u -> dq, dqdot).
pub(crate) const INPUT_DIM: usize = 12;
pub(crate) const OUTPUT_DIM: usize = 6;

#[derive(Serialize)]
struct TrainRow {
    rows: usize,
    seconds: f64,
    epochs: usize,
    ms_per_epoch: f64,
}

#[derive(Serialize)]
struct InferRow {
    batch: usize,
    timing_ms: Timing,
    rows_per_s: f64,
    gflops: f64,
    fraction_of_gemm_peak: f64,
}

#[derive(Serialize)]
struct Report {
    /// The kernels that ran.
    kernels: super::Kernels,
    input_dim: usize,
    output_dim: usize,
    hidden_layers: usize,
    hidden_width: usize,
    gemm_gflops_1core: f64,
    forward_flop_per_row: f64,
    training: Vec<TrainRow>,
    inference: Vec<InferRow>,
}

/// A smooth random function with input-dependent noise, so training does real work.
pub(crate) fn synthetic(rows: usize, seed: u64) -> anyhow::Result<Dataset> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let w: Vec<f64> = (0..INPUT_DIM * OUTPUT_DIM)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let (mut xs, mut ys) = (Vec::new(), Vec::new());
    for _ in 0..rows {
        let x: Vec<f64> = (0..INPUT_DIM)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        for j in 0..OUTPUT_DIM {
            let a: f64 = (0..INPUT_DIM).map(|i| w[i * OUTPUT_DIM + j] * x[i]).sum();
            let noise: f64 = rng.random_range(-1.0..1.0) * (0.05 + 0.05 * x[j].abs());
            ys.push(a.sin() + noise);
        }
        xs.extend(x);
    }
    Ok(Dataset::new(xs, ys, INPUT_DIM, OUTPUT_DIM)?)
}

/// Multiply-adds x2 of one forward row: hidden layers plus both heads.
fn forward_flop_per_row(cfg: &ModelConfig) -> f64 {
    let (l, w) = (cfg.network.hidden_layers, cfg.network.hidden_width);
    let d = if l == 0 { INPUT_DIM + 1 } else { w + 1 };
    let hidden = if l == 0 {
        0
    } else {
        INPUT_DIM * w + (l - 1) * w * w
    };
    2.0 * (hidden + d * (OUTPUT_DIM + tri_len(OUTPUT_DIM))) as f64
}

/// Runs the suite and prints a table or JSON.
pub fn run(json: bool) -> anyhow::Result<()> {
    let cfg = ModelConfig::default();
    let peak = gemm_gflops_1core();
    let mut training = Vec::new();
    for rows in [100, 1000, 10000] {
        let data = synthetic(rows, 1)?;
        let start = Instant::now();
        let (_, report) = train(&data, &cfg, |_| {}).context("training")?;
        let seconds = start.elapsed().as_secs_f64();
        training.push(TrainRow {
            rows,
            seconds,
            epochs: report.epochs,
            ms_per_epoch: 1e3 * seconds / report.epochs as f64,
        });
    }
    let (net, _) = train(&synthetic(1000, 2)?, &cfg, |_| {})?;
    let flop = forward_flop_per_row(&cfg);
    let mut inference = Vec::new();
    for batch in [1usize, 100, 1000, 10000] {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let x: Vec<f32> = (0..batch * INPUT_DIM)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let mut ws = Workspace::default();
        let reps = (20_000 / batch).max(1);
        let mut sink = 0.0f32;
        let mut once = |net: &Network, ws: &mut Workspace| {
            for _ in 0..reps {
                if let Ok(f) = net.forward(&x, ws) {
                    sink += f.mean[0];
                }
            }
        };
        let t = time(2, 15, || once(&net, &mut ws));
        std::hint::black_box(sink);
        let per_call_s = t.median / 1e3 / reps as f64;
        let rows_per_s = batch as f64 / per_call_s;
        let gflops = rows_per_s * flop / 1e9;
        inference.push(InferRow {
            batch,
            timing_ms: Timing {
                median: t.median / reps as f64,
                p95: t.p95 / reps as f64,
                min: t.min / reps as f64,
                samples: t.samples,
            },
            rows_per_s,
            gflops,
            fraction_of_gemm_peak: gflops / peak,
        });
    }
    let report = Report {
        kernels: super::Kernels::current(),
        input_dim: INPUT_DIM,
        output_dim: OUTPUT_DIM,
        hidden_layers: cfg.network.hidden_layers,
        hidden_width: cfg.network.hidden_width,
        gemm_gflops_1core: peak,
        forward_flop_per_row: flop,
        training,
        inference,
    };
    if json {
        outln!("{}", serde_json::to_string_pretty(&report)?)?;
        return Ok(());
    }
    outln!(
        "network {}x{} SiLU, D = {INPUT_DIM}, p = {OUTPUT_DIM}; single-core GEMM peak {:.1} GFLOP/s",
        report.hidden_layers,
        report.hidden_width,
        peak
    )?;
    outln!("training (default config, early stopping):")?;
    for r in &report.training {
        outln!(
            "  {:>6} rows: {:>8.2} s, {:>4} epochs, {:>8.1} ms/epoch",
            r.rows,
            r.seconds,
            r.epochs,
            r.ms_per_epoch
        )?;
    }
    outln!("inference ({:.0} flop/row):", flop)?;
    for r in &report.inference {
        outln!(
            "  batch {:>6}: {:>12.0} rows/s, {:>6.2} GFLOP/s = {:>5.1}% of GEMM peak (median {:.4} ms/call)",
            r.batch,
            r.rows_per_s,
            r.gflops,
            100.0 * r.fraction_of_gemm_peak,
            r.timing_ms.median
        )?;
    }
    Ok(())
}
