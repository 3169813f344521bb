//! `mneme bench --suite control` (the default suite): the latency of one control step (iCEM over
//! a world model of the default size, trajectory sampling with posterior weight samples and
//! aleatoric noise), single-thread and with the default threads; the model's row-step rate as a
//! fraction of the single-core GEMM rate at the rollout's shapes, timed between the single-thread
//! control steps (and of the GEMM kernel's peak at larger shapes); where the time goes; and,
//! with `--oracle-targets N`, the success rate of iCEM over the true arm (the [`Oracle`]) on N
//! seeded targets per variant.

use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use anyhow::Context;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use mneme::bench::Timing;
use mneme::env::arm::reach::{ReachConfig, ReachingTask};
use mneme::env::arm::{Arm3, ArmConfig, Variant};
use mneme::env::{Env, Task};
use mneme::model::{Dataset, GemmProbe, ModelConfig, WorldModel, gemm_gflops_1core, tri_len};
use mneme::plan::{
    DynamicsModel, IcemSettings, Mpc, MpcSettings, Oracle, PlannerSettings, RolloutNoise,
    RolloutSettings, Scratch, WorldDynamics,
};
use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

/// Flags of the control suite (ignored by the other suites).
#[derive(Args, Debug, Clone)]
pub struct ControlArgs {
    /// Timed control steps per thread setting.
    #[arg(long, default_value_t = 60)]
    pub samples: usize,
    /// Random-exploration transitions of the arm the benchmark's world model is trained on.
    #[arg(long, default_value_t = 2000)]
    pub transitions: usize,
    /// Training epochs of that model (the timing depends on its size, not its quality).
    #[arg(long, default_value_t = 5)]
    pub epochs: usize,
    /// Override the planner's population size (default: iCEM's 100).
    #[arg(long)]
    pub population: Option<usize>,
    /// Override the planning horizon (default: 30).
    #[arg(long)]
    pub horizon: Option<usize>,
    /// Override the particles per sequence (default: 5).
    #[arg(long)]
    pub particles: Option<usize>,
    /// Also run iCEM over the true arm on this many seeded targets per variant (0 = skip).
    #[arg(long, default_value_t = 0)]
    pub oracle_targets: usize,
    /// The one seed of the suite (data, model, planner, targets).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

#[derive(Serialize)]
struct Latency {
    median: f64,
    p95: f64,
    min: f64,
    samples: usize,
}

impl From<Timing> for Latency {
    fn from(t: Timing) -> Self {
        Self {
            median: t.median,
            p95: t.p95,
            min: t.min,
            samples: t.samples,
        }
    }
}

#[derive(Serialize)]
struct Settings {
    mpc: MpcSettings,
    default_threads: usize,
    hidden_layers: usize,
    hidden_width: usize,
    input_dim: usize,
    state_dim: usize,
    transitions: usize,
    epochs: usize,
    seed: u64,
}

/// Milliseconds of one single-thread control step spent in each part of the model step,
/// timed alone (fastest of many calls) on a batch of the rollout's shape and scaled by the rows per control
/// step; the rest of the step's CPU time is the planner, the task cost and the rollout's
/// bookkeeping.
#[derive(Serialize)]
struct Profile {
    /// Input transform (sin/cos), z-scoring and the hidden layers.
    features_ms: f64,
    /// The per-particle fused heads `[B^(k) | W_c]`.
    heads_ms: f64,
    /// Precision diagonal, standard normals, triangular solves, next state.
    noise_and_output_ms: f64,
    /// The single-thread control step's median minus the three parts above.
    planner_and_rest_ms: f64,
}

#[derive(Serialize)]
struct OracleRow {
    success_rate: f64,
    successes: usize,
    targets: usize,
    median_time_s: Option<f64>,
    mean_control_step_ms: f64,
}

#[derive(Serialize)]
struct Report {
    /// The kernels that ran.
    kernels: super::Kernels,
    control_step_ms: Latency,
    control_step_ms_1thread: Latency,
    /// Model row-steps of one control step (sum over iterations of population x particles x H).
    rows_per_control_step: usize,
    /// Row-steps per second of single-thread control (planner included): rows per control step
    /// over the single-thread median.
    rollout_rows_per_s: f64,
    /// The same over the default-threads median.
    rollout_rows_per_s_default_threads: f64,
    /// Row-steps per second of the model step alone (fastest calls of its parts, one thread).
    model_step_rows_per_s: f64,
    /// See [`flop_per_row_step`].
    flop_per_row_step: f64,
    /// Single-core GEMM rate (GFLOP/s, the network's kernel) at the products of one batched
    /// model step ([`gemm_shapes`]), each timing between two single-thread control steps (as
    /// many passes as one step's FLOP), median over them: the same conditions as the steps.
    gemm_gflops_1core: f64,
    /// The shapes `(m, k, n)` behind `gemm_gflops_1core`.
    gemm_shapes: Vec<(usize, usize, usize)>,
    /// `rollout_rows_per_s x flop_per_row_step / gemm_gflops_1core`.
    rollout_fraction_of_gemm: f64,
    /// `model_step_rows_per_s x flop_per_row_step / gemm_gflops_1core`.
    model_step_fraction_of_gemm: f64,
    /// The GEMM kernel's peak: its best rate over larger shapes ([`gemm_gflops_1core`]), timed
    /// before the control steps.
    gemm_gflops_1core_peak: f64,
    /// `rollout_rows_per_s x flop_per_row_step / gemm_gflops_1core_peak`.
    rollout_fraction_of_gemm_peak: f64,
    profile_1thread: Profile,
    settings: Settings,
    #[serde(skip_serializing_if = "Option::is_none")]
    oracle_success: Option<std::collections::BTreeMap<String, f64>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    oracle_details: Option<std::collections::BTreeMap<String, OracleRow>>,
    load_average: Option<String>,
}

/// FLOP of one model row-step (multiply and add counted as two), from the architecture: the
/// hidden layers `2 (D w + (L - 1) w^2)`, the covariance head `2 d q` (q = p(p+1)/2 entries of
/// the precision factor, d = w + 1 features with the constant, w + D + 1 with the input skip),
/// the sampled mean head `2 d p` and the noise's triangular solve `p^2`. Element-wise work (activations, the diagonal's
/// exp/log, normalisation, random numbers) is not counted; nor is the trained mean head
/// `Z^T phi` that the network's fused head GEMM also computes and the world model discards
/// (another `2 d p`), since a row-step does not need it.
fn flop_per_row_step(cfg: &ModelConfig, input_dim: usize, p: usize) -> f64 {
    let gemm: usize = gemm_shapes(cfg, input_dim, p, 1, 1)
        .iter()
        .map(|&(m, k, n)| 2 * m * k * n)
        .sum();
    (gemm + p * p) as f64
}

/// The GEMMs of one model step over all `population x particles` rows of a time step, as a
/// batched library call would do them: each hidden layer over all rows, then one head product
/// `[B^(k) | W_c]` (d x (p + q)) per particle over its `population` rows (d as in
/// [`flop_per_row_step`], which counts these products for one row).
fn gemm_shapes(
    cfg: &ModelConfig,
    input_dim: usize,
    p: usize,
    population: usize,
    particles: usize,
) -> Vec<(usize, usize, usize)> {
    let (l, w) = (cfg.network.hidden_layers, cfg.network.hidden_width);
    let rows = population * particles;
    let mut shapes = Vec::new();
    if l > 0 {
        shapes.push((rows, input_dim, w));
        shapes.extend(std::iter::repeat_n((rows, w, w), l - 1));
    }
    let d = match (l, cfg.network.input_skip) {
        (0, _) => input_dim + 1,
        (_, false) => w + 1,
        (_, true) => w + input_dim + 1,
    };
    shapes.extend(std::iter::repeat_n(
        (population, d, p + tri_len(p)),
        particles,
    ));
    shapes
}

/// A [`DynamicsModel`] that counts the rows it steps.
struct Counting<M> {
    inner: M,
    rows: AtomicUsize,
}

impl<M: DynamicsModel> DynamicsModel for Counting<M> {
    fn state_dim(&self) -> usize {
        self.inner.state_dim()
    }
    fn action_dim(&self) -> usize {
        self.inner.action_dim()
    }
    fn begin_rollout(&mut self, num_particles: usize, rng: &mut dyn RngCore) -> mneme::Result<()> {
        self.inner.begin_rollout(num_particles, rng)
    }
    fn step(
        &self,
        states: &[f32],
        actions: &[f32],
        num_particles: usize,
        next: &mut [f32],
        scratch: &mut Scratch,
        rng: &mut dyn RngCore,
    ) -> mneme::Result<()> {
        self.rows
            .fetch_add(states.len() / self.inner.state_dim(), Ordering::Relaxed);
        self.inner
            .step(states, actions, num_particles, next, scratch, rng)
    }
}

/// `count` transitions of the arm under uniform random actions, in episodes of 100 steps from
/// seeded resets: model inputs through the arm's input transform, targets `s' - s`.
pub(super) fn exploration(count: usize, seed: u64) -> anyhow::Result<Dataset> {
    let mut arm = Arm3::new(ArmConfig::default())?;
    let transform = arm.input_transform();
    let (dim, p) = (transform.input_dim(), arm.spec().state_dim);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut xs, mut ys) = (
        Vec::with_capacity(count * dim),
        Vec::with_capacity(count * p),
    );
    let mut x = vec![0.0f32; dim];
    let mut state = arm.reset(&mut rng);
    for i in 0..count {
        if i % 100 == 0 {
            state = arm.reset(&mut rng);
        }
        let u: Vec<f64> = (0..3).map(|_| rng.random_range(-1.0..1.0)).collect();
        let s32: Vec<f32> = state.iter().map(|&v| v as f32).collect();
        let u32: Vec<f32> = u.iter().map(|&v| v as f32).collect();
        transform.apply(&s32, &u32, &mut x);
        let next = arm.step(&u)?;
        xs.extend(x.iter().map(|&v| f64::from(v)));
        ys.extend(next.iter().zip(&state).map(|(a, b)| a - b));
        state = next;
    }
    Ok(Dataset::new(xs, ys, dim, p)?)
}

/// A progress bar on stderr of `len` steps, labelled `what`.
pub(super) fn bar(len: u64, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(len);
    pb.set_style(
        ProgressStyle::with_template(
            "{msg:>28} [{bar:30}] {pos}/{len} {elapsed_precise} eta {eta}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    pb.set_message(what.to_string());
    pb
}

fn mpc_settings(args: &ControlArgs, threads: usize) -> MpcSettings {
    let mut icem = IcemSettings::default();
    if let Some(n) = args.population {
        icem.population_size = n;
        icem.num_elites = icem.num_elites.min(n);
    }
    if let Some(h) = args.horizon {
        icem.horizon = h;
    }
    let mut rollout = RolloutSettings {
        threads,
        ..Default::default()
    };
    if let Some(p) = args.particles {
        rollout.num_particles = p;
    }
    MpcSettings {
        planner: PlannerSettings::Icem(icem),
        rollout,
    }
}

/// Timings of [`time_control`].
struct ControlTiming {
    /// Wall-clock time of a control step (ms).
    steps: Timing,
    /// Model rows stepped per control step.
    rows: usize,
    /// GFLOP/s of the probe over the median of its timings between the steps, if one was given.
    gemm_gflops: Option<f64>,
}

/// Times `samples` control steps of the world-model MPC along a closed-loop episode of the true
/// arm (with a fresh target every 100 steps). With a `probe` of FLOP `flop_per_row` per model
/// row, each step is followed by a timing of as many probe passes as that step's FLOP.
fn time_control(
    args: &ControlArgs,
    model: &WorldModel,
    threads: usize,
    pb: &ProgressBar,
    mut probe: Option<(&mut GemmProbe, f64)>,
) -> anyhow::Result<ControlTiming> {
    let mut arm = Arm3::new(ArmConfig::default())?;
    let task = ReachingTask::new(ReachConfig::default(), arm.params())?;
    let dynamics = WorldDynamics::new(model, arm.input_transform(), RolloutNoise::Full)?;
    let mut counting = Counting {
        inner: dynamics,
        rows: AtomicUsize::new(0),
    };
    let mut mpc = Mpc::new(&mpc_settings(args, threads), arm.spec())?;
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed ^ 0x5eed);
    let mut goal = task.sample_goal(&mut rng);
    let warmup = 3;
    let mut ms = Vec::with_capacity(args.samples);
    let mut gemm_s = Vec::with_capacity(args.samples);
    let mut rows = 0;
    for i in 0..warmup + args.samples {
        if i % 100 == 0 {
            arm.reset(&mut rng);
            mpc.reset();
            goal = task.sample_goal(&mut rng);
        }
        let state = arm.state().to_vec();
        counting.rows.store(0, Ordering::Relaxed);
        let start = Instant::now();
        let u = mpc
            .act(&mut counting, &task, &state, &goal, &mut rng)?
            .to_vec();
        let elapsed = start.elapsed().as_secs_f64() * 1e3;
        if i >= warmup {
            ms.push(elapsed);
            rows = counting.rows.load(Ordering::Relaxed);
            pb.inc(1);
            if let Some((probe, flop_per_row)) = probe.as_mut() {
                let passes = (rows as f64 * *flop_per_row / probe.flop())
                    .round()
                    .max(1.0);
                let secs: f64 = (0..passes as usize).map(|_| probe.time_once()).sum();
                gemm_s.push(secs / passes);
            }
        }
        arm.step(&u)?;
    }
    gemm_s.sort_by(f64::total_cmp);
    let gemm_gflops = match (&probe, gemm_s.get(gemm_s.len() / 2)) {
        (Some((probe, _)), Some(median)) => Some(probe.flop() / median / 1e9),
        _ => None,
    };
    Ok(ControlTiming {
        steps: Timing::from_samples(ms),
        rows,
        gemm_gflops,
    })
}

/// Times the parts of a world-model step (seconds per row: transform + feature map, heads,
/// noise + output) on the batch one rollout worker steps: a chunk of the population times the
/// particles, from states along random action sequences.
fn time_parts(model: &WorldModel, rows: usize, particles: usize) -> anyhow::Result<[f64; 3]> {
    let arm = Arm3::new(ArmConfig::default())?;
    let transform = arm.input_transform();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let rows = rows.div_ceil(particles) * particles;
    let states: Vec<f32> = (0..rows * 6).map(|_| rng.random_range(-1.0..1.0)).collect();
    let actions: Vec<f32> = (0..rows * 3).map(|_| rng.random_range(-1.0..1.0)).collect();
    let mut dynamics = WorldDynamics::new(model, transform, RolloutNoise::Full)?;
    dynamics.begin_rollout(particles, &mut rng)?;
    let mut next = vec![0.0f32; rows * 6];
    let samples = (400_000 / rows).max(50);
    Ok(dynamics.profile_step(
        &states,
        &actions,
        particles,
        &mut next,
        &mut Scratch::default(),
        &mut rng,
        samples,
    )?)
}

/// Runs one oracle episode (at most the task's episode length); returns the time to reach the
/// target, if reached, and the summed planning time in ms.
fn oracle_episode(
    args: &ControlArgs,
    variant: Variant,
    target: usize,
) -> anyhow::Result<(Option<f64>, f64, usize)> {
    let mut arm = Arm3::new(ArmConfig {
        variant,
        ..Default::default()
    })?;
    let task = ReachingTask::new(ReachConfig::default(), arm.params())?;
    let mut model = Oracle::new(arm.clone());
    let mut mpc = Mpc::new(&mpc_settings(args, 1), arm.spec())?;
    // One stream per target, the same for every variant (targets and resets match across them).
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    rng.set_stream(target as u64 + 1);
    let goal = task.sample_goal(&mut rng);
    let mut state = arm.reset(&mut rng);
    mpc.reset();
    let mut ms = 0.0;
    for step in 1..=task.config().episode_steps {
        let start = Instant::now();
        let u = mpc
            .act(&mut model, &task, &state, &goal, &mut rng)?
            .to_vec();
        ms += start.elapsed().as_secs_f64() * 1e3;
        state = arm.step(&u)?;
        if task.is_success(&state, &goal) {
            return Ok((Some(step as f64 * arm.spec().dt), ms, step));
        }
    }
    Ok((None, ms, task.config().episode_steps))
}

/// iCEM over the oracle on `args.oracle_targets` targets per variant, episodes spread over all
/// cores (each single-threaded and seeded per target, so the result does not depend on them).
fn oracle_success(
    args: &ControlArgs,
) -> anyhow::Result<std::collections::BTreeMap<String, OracleRow>> {
    let n = args.oracle_targets;
    let jobs: Vec<(Variant, usize)> = Variant::ALL
        .iter()
        .flat_map(|&v| (0..n).map(move |t| (v, t)))
        .collect();
    let pb = bar(jobs.len() as u64, "oracle episodes");
    let next = AtomicUsize::new(0);
    let results = Mutex::new(Vec::with_capacity(jobs.len()));
    let workers = std::thread::available_parallelism().map_or(1, |n| n.get());
    std::thread::scope(|scope| {
        for _ in 0..workers {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&(variant, target)) = jobs.get(i) else {
                        break;
                    };
                    let r = oracle_episode(args, variant, target);
                    if let Ok(mut all) = results.lock() {
                        all.push((variant, target, r));
                    }
                    pb.inc(1);
                }
            });
        }
    });
    pb.finish_and_clear();
    let results = results
        .into_inner()
        .map_err(|_| anyhow::anyhow!("an oracle worker panicked"))?;
    let mut out = std::collections::BTreeMap::new();
    for variant in Variant::ALL {
        let (mut times, mut ms, mut steps) = (Vec::new(), 0.0, 0usize);
        for (v, t, r) in &results {
            if *v != variant {
                continue;
            }
            let (reached, m, s) = r
                .as_ref()
                .map_err(|e| anyhow::anyhow!("{variant} target {t}: {e:#}"))?;
            times.extend(*reached);
            ms += m;
            steps += s;
        }
        times.sort_by(f64::total_cmp);
        out.insert(
            variant.name().to_string(),
            OracleRow {
                success_rate: times.len() as f64 / n.max(1) as f64,
                successes: times.len(),
                targets: n,
                median_time_s: times.get(times.len() / 2).copied(),
                mean_control_step_ms: ms / steps.max(1) as f64,
            },
        );
    }
    Ok(out)
}

/// Runs the suite and prints a table or JSON.
pub fn run(args: &ControlArgs, json: bool) -> anyhow::Result<()> {
    let load_average = std::fs::read_to_string("/proc/loadavg")
        .ok()
        .map(|s| s.trim().to_string());
    // Best of three probes: on a shared machine one probe can land while another process has
    // the core, which would understate the peak and overstate the fraction.
    let peak = (0..3).map(|_| gemm_gflops_1core()).fold(0.0, f64::max);
    let data = exploration(args.transitions, args.seed).context("random exploration")?;
    let mut cfg = ModelConfig::default();
    cfg.train.max_epochs = args.epochs;
    cfg.train.seed = args.seed;
    let spin = ProgressBar::new_spinner();
    spin.set_message(format!(
        "training the world model ({} transitions, {} epochs)",
        args.transitions, args.epochs
    ));
    spin.enable_steady_tick(std::time::Duration::from_millis(200));
    let (model, _) = WorldModel::fit(&cfg, &data).context("training the world model")?;
    spin.finish_and_clear();

    let default_threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let settings = mpc_settings(args, 0);
    let particles = settings.rollout.num_particles;
    let population = match &settings.planner {
        PlannerSettings::Icem(s) => s.population_size,
        _ => 0,
    };
    let flop = flop_per_row_step(&cfg, model.input_dim(), model.output_dim());
    let shapes = gemm_shapes(
        &cfg,
        model.input_dim(),
        model.output_dim(),
        population,
        particles,
    );
    let mut probe = GemmProbe::new(&shapes);
    let pb = bar(2 * args.samples as u64, "control steps");
    let one = time_control(args, &model, 1, &pb, Some((&mut probe, flop)))?;
    let many = time_control(args, &model, 0, &pb, None)?;
    pb.finish_and_clear();
    let gemm = one
        .gemm_gflops
        .context("no GEMM timing between the control steps")?;
    let (rows, one, many) = (one.rows, one.steps, many.steps);

    let chunk_rows = population.div_ceil(settings.rollout.num_chunks) * particles;
    let [features, heads, noise] = time_parts(&model, chunk_rows, particles)?;
    let rows_per_s = rows as f64 / (one.median / 1e3);
    let model_rows_per_s = 1.0 / (features + heads + noise);
    let step_ms = |per_row_s: f64| per_row_s * 1e3 * rows as f64;
    let report = Report {
        kernels: super::Kernels::current(),
        control_step_ms: many.into(),
        control_step_ms_1thread: one.into(),
        rows_per_control_step: rows,
        rollout_rows_per_s: rows_per_s,
        rollout_rows_per_s_default_threads: rows as f64 / (many.median / 1e3),
        model_step_rows_per_s: model_rows_per_s,
        model_step_fraction_of_gemm: model_rows_per_s * flop / 1e9 / gemm,
        flop_per_row_step: flop,
        gemm_gflops_1core: gemm,
        gemm_shapes: shapes,
        rollout_fraction_of_gemm: rows_per_s * flop / 1e9 / gemm,
        gemm_gflops_1core_peak: peak,
        rollout_fraction_of_gemm_peak: rows_per_s * flop / 1e9 / peak,
        profile_1thread: Profile {
            features_ms: step_ms(features),
            heads_ms: step_ms(heads),
            noise_and_output_ms: step_ms(noise),
            planner_and_rest_ms: one.median - step_ms(features + heads + noise),
        },
        settings: Settings {
            mpc: settings,
            default_threads,
            hidden_layers: cfg.network.hidden_layers,
            hidden_width: cfg.network.hidden_width,
            input_dim: model.input_dim(),
            state_dim: model.output_dim(),
            transitions: args.transitions,
            epochs: args.epochs,
            seed: args.seed,
        },
        oracle_success: None,
        oracle_details: None,
        load_average,
    };
    let report = if args.oracle_targets > 0 {
        let details = oracle_success(args)?;
        Report {
            oracle_success: Some(
                details
                    .iter()
                    .map(|(k, v)| (k.clone(), v.success_rate))
                    .collect(),
            ),
            oracle_details: Some(details),
            ..report
        }
    } else {
        report
    };
    if json {
        outln!("{}", serde_json::to_string_pretty(&report)?)?;
        return Ok(());
    }
    print_table(&report)?;
    Ok(())
}

fn print_table(r: &Report) -> std::io::Result<()> {
    let s = &r.settings;
    outln!(
        "world model {}x{} (D = {}, p = {}), {} rows/control step; single-core GEMM {:.1} GFLOP/s \
         at the rollout's shapes, {:.1} peak",
        s.hidden_layers,
        s.hidden_width,
        s.input_dim,
        s.state_dim,
        r.rows_per_control_step,
        r.gemm_gflops_1core,
        r.gemm_gflops_1core_peak
    )?;
    for (name, t) in [
        ("1 thread", &r.control_step_ms_1thread),
        ("default threads", &r.control_step_ms),
    ] {
        outln!(
            "  control step, {name:<16}: median {:>7.2} ms, p95 {:>7.2} ms",
            t.median,
            t.p95
        )?;
    }
    outln!(
        "  rollout {:.0} rows/s (1 thread) x {:.0} flop/row = {:.1}% of the GEMM rate ({:.1}% of \
         the peak)",
        r.rollout_rows_per_s,
        r.flop_per_row_step,
        100.0 * r.rollout_fraction_of_gemm,
        100.0 * r.rollout_fraction_of_gemm_peak
    )?;
    let p = &r.profile_1thread;
    outln!(
        "  1-thread split (ms): features {:.2}, heads {:.2}, noise+output {:.2}, planner+rest {:.2}",
        p.features_ms,
        p.heads_ms,
        p.noise_and_output_ms,
        p.planner_and_rest_ms
    )?;
    if let Some(d) = &r.oracle_details {
        for (v, row) in d {
            outln!(
                "  oracle {v}: {}/{} reached ({:.1}%), median time {:?} s",
                row.successes,
                row.targets,
                100.0 * row.success_rate,
                row.median_time_s
            )?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The reference GEMMs do the products one row-step counts: per row of the batch, the same
    /// FLOP as [`flop_per_row_step`] less the triangular solve's `p^2`.
    #[test]
    fn gemm_shapes_do_the_row_steps_products() {
        for (layers, skip) in [(3, true), (2, false), (0, false)] {
            let mut cfg = ModelConfig::default();
            cfg.network.hidden_layers = layers;
            cfg.network.input_skip = skip;
            let (dim, p, population, particles) = (10, 6, 100, 5);
            let shapes = gemm_shapes(&cfg, dim, p, population, particles);
            let probe = GemmProbe::new(&shapes);
            let rows = (population * particles) as f64;
            let want = flop_per_row_step(&cfg, dim, p) - (p * p) as f64;
            assert_eq!(probe.flop() / rows, want, "{layers} layers, skip {skip}");
            assert_eq!(shapes.len(), layers + particles);
        }
    }
}
