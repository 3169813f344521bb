//! `mneme bench --suite blr`: the Bayesian last layer. Posterior build (`Posterior::fit`) for
//! n = 100/1000/10000 rows at d = 64 and 200, p = 6; the joint log-likelihood of a window of
//! W = 10 and 50 transitions (`Posterior::log_likelihood`, both methods, and the incremental
//! `WindowScorer` per step); rows/s of the planner's batched sampling step (`WorldDynamics::step`)
//! on a default-size world model. Synthetic data, built outside the timed closures.

use anyhow::Context;
use mneme::bench::{Timing, time};
use mneme::env::arm::{Arm3, ArmConfig};
use mneme::env::{Env, InputTransform};

use mneme::model::blr::{Batch, BlrConfig, Method, Posterior};
use mneme::model::{ModelConfig, WorldModel};
use mneme::plan::{DynamicsModel, Scratch};
use mneme::plan::{RolloutNoise, WorldDynamics};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::bench_network::{INPUT_DIM, OUTPUT_DIM, synthetic};

const P: usize = 6;

/// Synthetic last-layer rows: features (n x d, constant 1 last), lower precision factors with a
/// diagonal in [0.5, 2] and small off-diagonals (n x p x p), targets (n x p).
pub(crate) struct Rows {
    pub phi: Vec<f64>,
    pub chol: Vec<f64>,
    pub y: Vec<f64>,
}

pub(crate) fn rows(n: usize, d: usize, p: usize, seed: u64) -> Rows {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut phi = Vec::with_capacity(n * d);
    let mut chol = vec![0.0; n * p * p];
    for i in 0..n {
        phi.extend((0..d - 1).map(|_| rng.random_range(-1.0..1.0)));
        phi.push(1.0);
        for j in 0..p {
            for k in 0..j {
                chol[i * p * p + j * p + k] = rng.random_range(-0.1..0.1);
            }
            chol[i * p * p + j * p + j] = rng.random_range(0.5..2.0);
        }
    }
    let y = (0..n * p).map(|_| rng.random_range(-1.0..1.0)).collect();
    Rows { phi, chol, y }
}

/// Times `f`, choosing the sample count from one untimed call so a case takes about
/// `budget_ms` (3 to 30 samples).
pub(crate) fn time_budget(budget_ms: f64, mut f: impl FnMut()) -> Timing {
    let start = std::time::Instant::now();
    f();
    let once = start.elapsed().as_secs_f64() * 1e3;
    let samples = ((budget_ms / once.max(1e-6)) as usize).clamp(3, 30);
    time(0, samples, f)
}

#[derive(Serialize)]
struct FitRow {
    n: usize,
    d: usize,
    p: usize,
    timing_ms: Timing,
}

#[derive(Serialize)]
struct WindowRow {
    window: usize,
    d: usize,
    p: usize,
    direct_ms: Timing,
    woodbury_ms: Timing,
    /// One `WindowScorer::push` + `log_likelihood` on a full window (steady state).
    incremental_step_ms: Timing,
}

#[derive(Serialize)]
struct StepRow {
    noise: RolloutNoise,
    particles: usize,
    sequences: usize,
    rows: usize,
    timing_ms: Timing,
    mean_ms: f64,
    rows_per_s_median: f64,
    rows_per_s_mean: f64,
}

#[derive(Serialize)]
struct Report {
    /// The kernels that ran.
    kernels: super::Kernels,
    posterior_fit: Vec<FitRow>,
    window_log_likelihood: Vec<WindowRow>,
    sampling_step: Vec<StepRow>,
}

fn fit(rows: &Rows, d: usize) -> anyhow::Result<Posterior> {
    let batch = Batch::new(d, P, &rows.phi, &rows.chol)?;
    Ok(Posterior::fit(
        &batch,
        &rows.y,
        None,
        &BlrConfig::default(),
    )?)
}

fn bench_fit() -> anyhow::Result<Vec<FitRow>> {
    let mut out = Vec::new();
    for d in [64, 200] {
        for n in [100, 1000, 10000] {
            let data = rows(n, d, P, 11);
            let mut failed = None;
            let timing_ms = time_budget(3000.0, || {
                if let Err(e) = fit(&data, d) {
                    failed = Some(e);
                }
            });
            if let Some(e) = failed {
                return Err(e.context(format!("posterior fit n = {n}, d = {d}")));
            }
            out.push(FitRow {
                n,
                d,
                p: P,
                timing_ms,
            });
        }
    }
    Ok(out)
}

fn bench_window() -> anyhow::Result<Vec<WindowRow>> {
    // The default network's feature dimension: 64 hidden units + the constant.
    let d = 65;
    let post = fit(&rows(1000, d, P, 12), d)?;
    let mut out = Vec::new();
    for w in [10, 50] {
        let win = rows(w, d, P, 13 + w as u64);
        let batch = Batch::new(d, P, &win.phi, &win.chol)?;
        let mut failed = None;
        let mut run = |m: Method| {
            time_budget(1500.0, || {
                if let Err(e) = post.log_likelihood(&batch, &win.y, m) {
                    failed = Some(e);
                }
            })
        };
        let direct_ms = run(Method::Direct);
        let woodbury_ms = run(Method::Woodbury);
        if let Some(e) = failed {
            return Err(anyhow::Error::new(e).context(format!("window log-likelihood W = {w}")));
        }
        // Noise covariances of the window rows (the scorer takes covariances, not factors).
        let stream = rows(2 * w, d, P, 99);
        let noise: Vec<f64> = (0..P * P)
            .map(|t| if t % (P + 1) == 0 { 0.5 } else { 0.0 })
            .collect();
        let mut scorer = mneme::memory::WindowScorer::new(&post, w, 0.0, 1.0)?;
        for i in 0..w {
            scorer.push(
                &post,
                &stream.phi[i * d..(i + 1) * d],
                &noise,
                &stream.y[i * P..(i + 1) * P],
            )?;
        }
        let mut i = 0;
        let mut failed = None;
        let reps = 20;
        let t = time_budget(1500.0, || {
            for _ in 0..reps {
                let k = w + i % w;
                i += 1;
                let r = scorer
                    .push(
                        &post,
                        &stream.phi[k * d..(k + 1) * d],
                        &noise,
                        &stream.y[k * P..(k + 1) * P],
                    )
                    .and_then(|()| scorer.log_likelihood());
                if let Err(e) = r {
                    failed = Some(e);
                }
            }
        });
        if let Some(e) = failed {
            return Err(anyhow::Error::new(e).context(format!("window scorer W = {w}")));
        }
        out.push(WindowRow {
            window: w,
            d,
            p: P,
            direct_ms,
            woodbury_ms,
            incremental_step_ms: per_rep(t, reps),
        });
    }
    Ok(out)
}

/// A timing of `reps` repetitions, per repetition.
pub(crate) fn per_rep(t: Timing, reps: usize) -> Timing {
    let r = reps as f64;
    Timing {
        median: t.median / r,
        p95: t.p95 / r,
        min: t.min / r,
        samples: t.samples,
    }
}

fn bench_step() -> anyhow::Result<Vec<StepRow>> {
    // A default-architecture world model of the arm's sizes; a few epochs (speed depends on
    // size, not on quality).
    let mut cfg = ModelConfig::default();
    cfg.train.max_epochs = 5;
    let (model, _) = WorldModel::fit(&cfg, &synthetic(2000, 21)?).context("training")?;
    let arm = Arm3::new(ArmConfig::default())?;
    // The full transform (cos/sin of all three angles, D = 12) the suite was sized for; the arm's
    // models leave out the base angle (`Arm3::input_transform`, D = 10), which made this check
    // fail and the suite stop.
    let transform = InputTransform::new(arm.spec());
    anyhow::ensure!(
        transform.input_dim() == INPUT_DIM && transform.state_dim() == OUTPUT_DIM,
        "the arm's model sizes changed"
    );
    let (particles, sequences) = (5, 244);
    let n = particles * sequences;
    let mut rng = ChaCha8Rng::seed_from_u64(22);
    let states: Vec<f32> = (0..n * OUTPUT_DIM)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let actions: Vec<f32> = (0..n * transform.action_dim())
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let mut out = Vec::new();
    for noise in [
        RolloutNoise::Full,
        RolloutNoise::NoAleatoric,
        RolloutNoise::MeanOnly,
    ] {
        let mut dynamics = WorldDynamics::new(&model, transform.clone(), noise)?;
        dynamics.begin_rollout(particles, &mut rng)?;
        let mut next = vec![0.0f32; n * OUTPUT_DIM];
        let mut scratch = Scratch::default();
        let reps = 10;
        let mut failed = None;
        let mut all = Vec::new();
        let t = time(3, 30, || {
            let start = std::time::Instant::now();
            for _ in 0..reps {
                if let Err(e) = dynamics.step(
                    &states,
                    &actions,
                    particles,
                    &mut next,
                    &mut scratch,
                    &mut rng,
                ) {
                    failed = Some(e);
                }
            }
            all.push(start.elapsed().as_secs_f64() * 1e3 / reps as f64);
        });
        if let Some(e) = failed {
            return Err(anyhow::Error::new(e).context("sampling step"));
        }
        std::hint::black_box(&next);
        let timing_ms = per_rep(t, reps);
        // The last 30 entries are the timed samples (the first 3 were warm-up).
        let timed = &all[all.len().saturating_sub(30)..];
        let mean_ms = timed.iter().sum::<f64>() / timed.len().max(1) as f64;
        out.push(StepRow {
            noise,
            particles,
            sequences,
            rows: n,
            rows_per_s_median: n as f64 / (timing_ms.median / 1e3),
            rows_per_s_mean: n as f64 / (mean_ms / 1e3),
            timing_ms,
            mean_ms,
        });
    }
    Ok(out)
}

/// Runs the suite and prints a table or JSON.
pub fn run(json: bool) -> anyhow::Result<()> {
    let report = Report {
        kernels: super::Kernels::current(),
        posterior_fit: bench_fit()?,
        window_log_likelihood: bench_window()?,
        sampling_step: bench_step()?,
    };
    if json {
        outln!("{}", serde_json::to_string_pretty(&report)?)?;
        return Ok(());
    }
    outln!("posterior build (Posterior::fit, evidence-maximised alpha), p = {P}:")?;
    outln!("      n     d   median ms      p95 ms  samples")?;
    for r in &report.posterior_fit {
        outln!(
            "  {:>5} {:>5} {:>11.2} {:>11.2} {:>8}",
            r.n,
            r.d,
            r.timing_ms.median,
            r.timing_ms.p95,
            r.timing_ms.samples
        )?;
    }
    outln!("joint window log-likelihood, d = 65, p = {P} (median / p95 ms):")?;
    outln!("      W        direct      woodbury   incremental step")?;
    for r in &report.window_log_likelihood {
        let f = |t: &Timing| format!("{:.3}/{:.3}", t.median, t.p95);
        outln!(
            "  {:>5} {:>13} {:>13} {:>18}",
            r.window,
            f(&r.direct_ms),
            f(&r.woodbury_ms),
            f(&r.incremental_step_ms)
        )?;
    }
    outln!("batched sampling step (WorldDynamics::step, default 3x64 network, D = 12, p = 6):")?;
    for r in &report.sampling_step {
        outln!(
            "  {:<13} {} particles x {} rows: median {:.3} ms (p95 {:.3}), {:.0} rows/s (mean over repeats {:.0})",
            format!("{:?}", r.noise),
            r.particles,
            r.sequences,
            r.timing_ms.median,
            r.timing_ms.p95,
            r.rows_per_s_median,
            r.rows_per_s_mean
        )?;
    }
    Ok(())
}
