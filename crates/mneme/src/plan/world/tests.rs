//! Tests of the world model as a dynamics model: against the network's own forward pass, the
//! sampled covariances, diverged rows, and bitwise agreement of every instantiation.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::env::{EnvSpec, InputTransform};
use crate::model::synthetic::sample;
use crate::model::{ModelConfig, WorldModel};

/// The synthetic data as the transform of a 2-state, 0-action system (next state = x + y).
pub(crate) fn synthetic_transform() -> InputTransform {
    InputTransform::new(&EnvSpec {
        name: "synthetic".into(),
        state_dim: 2,
        action_dim: 0,
        action_low: vec![],
        action_high: vec![],
        dt: 1.0,
        angle_dims: vec![],
    })
}

/// The synthetic data as a 2-state, 0-action system: next = x + y.
fn fixture() -> Result<(WorldModel, InputTransform)> {
    let mut cfg = ModelConfig::default();
    cfg.train.max_epochs = 40;
    let (model, _) = WorldModel::fit(&cfg, &sample(1000, 81))?;
    Ok((model, synthetic_transform()))
}

/// One step of `dynamics` from `states` (no actions) with `particles` weight samples and a
/// fresh scratch: the next states.
fn step_states(
    dynamics: &WorldDynamics<'_>,
    states: &[f32],
    particles: usize,
    rng: &mut ChaCha8Rng,
) -> Result<Vec<f32>> {
    let mut next = vec![0.0f32; states.len()];
    dynamics.step(
        states,
        &[],
        particles,
        &mut next,
        &mut Scratch::default(),
        rng,
    )?;
    Ok(next)
}

/// Empirical mean and covariance (2 x 2) of rows of `v` (n x 2).
fn moments(v: &[f32]) -> ([f64; 2], [f64; 4]) {
    let n = v.len() / 2;
    let mut m = [0.0; 2];
    for r in v.chunks_exact(2) {
        m[0] += f64::from(r[0]) / n as f64;
        m[1] += f64::from(r[1]) / n as f64;
    }
    let mut c = [0.0; 4];
    for r in v.chunks_exact(2) {
        let d = [f64::from(r[0]) - m[0], f64::from(r[1]) - m[1]];
        for t in 0..4 {
            c[t] += d[t / 2] * d[t % 2] / (n - 1) as f64;
        }
    }
    (m, c)
}

#[test]
fn mean_only_step_is_the_posterior_mean_prediction() -> Result<()> {
    let (model, transform) = fixture()?;
    let mut dynamics = WorldDynamics::new(&model, transform, RolloutNoise::MeanOnly)?;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    dynamics.begin_rollout(3, &mut rng)?;
    let states: Vec<f32> = vec![0.3, -0.2, 1.0, 0.5, -1.5, 0.1];
    let next = step_states(&dynamics, &states, 3, &mut rng)?;
    let inputs: Vec<f64> = states.iter().map(|&v| f64::from(v)).collect();
    let mean = model.predict_mean(&inputs)?;
    for i in 0..6 {
        let expected = inputs[i] + mean[i];
        assert!(
            (f64::from(next[i]) - expected).abs() < 1e-4,
            "{i}: {} vs {expected}",
            next[i]
        );
    }
    Ok(())
}

/// An output offset shifts every mean-only next state by exactly the offset; bad offsets are
/// refused, and a zero offset restores the plain step.
#[test]
fn output_offset_shifts_the_predicted_displacement() -> Result<()> {
    let (model, transform) = fixture()?;
    let mut dynamics = WorldDynamics::new(&model, transform, RolloutNoise::MeanOnly)?;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    dynamics.begin_rollout(2, &mut rng)?;
    let states: Vec<f32> = vec![0.3, -0.2, 1.0, 0.5];
    let plain = step_states(&dynamics, &states, 2, &mut rng)?;
    dynamics.set_output_offset(&[0.25, -0.5])?;
    let shifted = step_states(&dynamics, &states, 2, &mut rng)?;
    for (i, (a, b)) in plain.iter().zip(&shifted).enumerate() {
        let want = if i % 2 == 0 { 0.25 } else { -0.5 };
        assert!((b - a - want).abs() < 1e-5, "{i}: {a} -> {b}");
    }
    assert!(dynamics.set_output_offset(&[0.1]).is_err());
    assert!(dynamics.set_output_offset(&[0.1, f64::NAN]).is_err());
    dynamics.set_output_offset(&[0.0, 0.0])?;
    assert_eq!(step_states(&dynamics, &states, 2, &mut rng)?, plain);
    Ok(())
}

/// The estimator's offset is the mean residual over the last `window` transitions only (older
/// ones dropped, none after a reset, always none with window 0).
#[test]
fn offset_estimator_averages_the_last_window_residuals() -> Result<()> {
    let (model, _) = fixture()?;
    let rows: [([f64; 2], [f64; 2]); 4] = [
        ([0.1, 0.2], [9.0, 9.0]),
        ([0.5, -0.3], [0.2, 0.1]),
        ([-1.0, 0.7], [-0.4, 0.3]),
        ([1.2, 1.1], [0.6, -0.2]),
    ];
    let mut est = crate::model::OffsetEstimator::new(3);
    assert_eq!(est.offset(&model)?, vec![0.0, 0.0]);
    for (x, y) in &rows {
        est.push(x, y);
    }
    let mut want = [0.0; 2];
    for (x, y) in &rows[1..] {
        let m = model.predict_mean(x)?;
        for j in 0..2 {
            want[j] += (y[j] - m[j]) / 3.0;
        }
    }
    let got = est.offset(&model)?;
    for j in 0..2 {
        assert!((got[j] - want[j]).abs() < 1e-12, "{j}: {got:?} vs {want:?}");
    }
    est.reset();
    assert_eq!(est.offset(&model)?, vec![0.0, 0.0]);
    let mut off = crate::model::OffsetEstimator::new(0);
    off.push(&rows[0].0, &rows[0].1);
    assert_eq!(off.offset(&model)?, vec![0.0, 0.0]);
    Ok(())
}

/// Each entry of an empirical 2 x 2 covariance within 10% of the scale of `want`.
fn assert_cov_close(c: &[f64; 4], want: &[f64], what: &str) {
    let scale = (want[0] * want[3]).sqrt();
    for t in [0, 1, 3] {
        assert!(
            (c[t] - want[t]).abs() < 0.1 * scale,
            "{what}[{t}]: {} vs {}",
            c[t],
            want[t]
        );
    }
}

/// With one weight sample for all rows, the spread of the next state is the aleatoric
/// covariance; with one particle per row and no aleatoric noise, it is the epistemic one.
/// 20000 draws: relative standard error of a variance about 1%, so 10% tolerances.
#[test]
fn sampled_steps_have_the_aleatoric_and_epistemic_covariances() -> Result<()> {
    let (model, transform) = fixture()?;
    let x = [0.4f32, -0.7];
    let pred = model.predict(&[0.4, -0.7])?;
    let n = 20000;
    let states: Vec<f32> = (0..n).flat_map(|_| x).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut full = WorldDynamics::new(&model, transform.clone(), RolloutNoise::Full)?;
    full.begin_rollout(1, &mut rng)?;
    let next = step_states(&full, &states, 1, &mut rng)?;
    let (_, c) = moments(&next);
    assert_cov_close(&c, &pred.aleatoric, "aleatoric");
    let mut epi = WorldDynamics::new(&model, transform, RolloutNoise::NoAleatoric)?;
    epi.begin_rollout(n, &mut rng)?;
    let next = step_states(&epi, &states, n, &mut rng)?;
    let (m, c) = moments(&next);
    assert_cov_close(&c, &pred.epistemic, "epistemic");
    for j in 0..2 {
        let want = f64::from(x[j]) + pred.mean[j];
        assert!((m[j] - want).abs() < 4.0 * (pred.epistemic[3 * j] / n as f64).sqrt() + 1e-5);
    }
    Ok(())
}

#[test]
fn diverged_rows_give_nan_and_do_not_fail_the_batch() -> Result<()> {
    let (model, transform) = fixture()?;
    let mut dynamics = WorldDynamics::new(&model, transform, RolloutNoise::Full)?;
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    dynamics.begin_rollout(1, &mut rng)?;
    let next = step_states(&dynamics, &[f32::NAN, 0.0, 0.1, 0.2], 1, &mut rng)?;
    assert!(next[0].is_nan() && next[1].is_nan());
    assert!(next[2].is_finite() && next[3].is_finite());
    Ok(())
}

/// The rollout's re-laid-out forward pass, fused heads, diagonal transform and noise solve
/// against the network's own forward pass with the same weight sample and the same normals,
/// for hidden widths that are and are not multiples of the kernel block, with and without the
/// input skip, and no hidden layer.
#[test]
fn full_step_matches_the_network_forward_pass() -> Result<()> {
    let data = sample(400, 82);
    for (layers, width, skip) in [
        (3, 64, false),
        (2, 20, false),
        (3, 64, true),
        (2, 20, true),
        (0, 0, false),
    ] {
        let mut cfg = ModelConfig::default();
        cfg.network.hidden_layers = layers;
        cfg.network.hidden_width = width;
        cfg.network.input_skip = skip;
        cfg.train.max_epochs = 5;
        let (model, _) = WorldModel::fit(&cfg, &data)?;
        let transform = synthetic_transform();
        let mut dynamics = WorldDynamics::new(&model, transform, RolloutNoise::Full)?;
        let (n, np, p): (usize, usize, usize) = (6, 2, 2);
        let states: Vec<f32> = (0..n * p).map(|i| (i as f32 * 0.37).sin()).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        dynamics.begin_rollout(np, &mut rng)?;
        let next = step_states(&dynamics, &states, np, &mut rng)?;

        let mut r = ChaCha8Rng::seed_from_u64(4);
        let weights = model.posterior().sample_weights(np, &mut r);
        // The normals as the step draws them: p x NOISE_ROWS per group of rows, output-major.
        let mut local = SplitMix64::new(r.next_u64());
        let mut z = vec![0.0f32; n.div_ceil(NOISE_ROWS) * p * NOISE_ROWS];
        for group in z.chunks_mut(p * NOISE_ROWS) {
            fill_standard_normals(&mut local, group);
        }
        let z_at = |i: usize, j: usize| {
            z[(i / NOISE_ROWS) * p * NOISE_ROWS + j * NOISE_ROWS + i % NOISE_ROWS]
        };
        let mut ws = crate::model::Workspace::default();
        let f = model.network().forward(&states, &mut ws)?;
        let (d, q, m) = (f.feature_dim, tri_len(p), n / np);
        let norm = model.network().normalizer();
        for i in 0..n {
            let w = &weights[(i / m) * d * p..(i / m + 1) * d * p];
            let c = &f.precision_chol[i * q..(i + 1) * q];
            let mut e = [0.0f64; 2];
            for j in (0..p).rev() {
                let s: f64 = (j + 1..p)
                    .map(|k| f64::from(c[tri_index(k, j)]) * e[k])
                    .sum();
                e[j] = (f64::from(z_at(i, j)) - s) / f64::from(c[tri_index(j, j)]);
            }
            for j in 0..p {
                let mean: f64 = (0..d)
                    .map(|l| f64::from(f.features[i * d + l]) * w[l * p + j])
                    .sum();
                let want =
                    f64::from(states[i * p + j]) + norm.y_mean[j] + norm.y_std[j] * (mean + e[j]);
                let got = f64::from(next[i * p + j]);
                assert!(
                    (got - want).abs() < 1e-4 * (1.0 + want.abs()),
                    "{layers}x{width} skip {skip} row {i} output {j}: {got} vs {want}"
                );
            }
        }
    }
    Ok(())
}

/// The step compiled for every [`crate::simd::Level`] this CPU has and as built, with the
/// wide and the narrow register blocks, gives bitwise the same next states, over random network
/// shapes and batch sizes (the portable kernel against the vector ones).
#[test]
fn every_instantiation_of_the_step_gives_the_same_bits() -> Result<()> {
    use crate::simd::{Level, dispatch_at};
    use rand::Rng;
    let data = sample(400, 83);
    let mut shapes = ChaCha8Rng::seed_from_u64(84);
    for case in 0..6 {
        let mut cfg = ModelConfig::default();
        cfg.network.hidden_layers = shapes.random_range(1..=3);
        cfg.network.hidden_width = shapes.random_range(4..=70);
        cfg.network.input_skip = shapes.random_bool(0.5);
        cfg.train.max_epochs = 2;
        let (model, _) = WorldModel::fit(&cfg, &data)?;
        let mut dynamics = WorldDynamics::new(&model, synthetic_transform(), RolloutNoise::Full)?;
        let (n, np) = (
            shapes.random_range(1..=60usize),
            shapes.random_range(1..=4usize),
        );
        let n = n.div_ceil(np) * np;
        let states: Vec<f32> = (0..2 * n).map(|i| (i as f32 * 0.29).cos()).collect();
        dynamics.begin_rollout(np, &mut ChaCha8Rng::seed_from_u64(5))?;
        let run = |how: Option<Level>, wide: bool| -> Result<Vec<f32>> {
            let mut next = vec![0.0f32; 2 * n];
            let mut scratch = Scratch::default();
            let mut rng = ChaCha8Rng::seed_from_u64(6);
            let kernel = StepKernel {
                dynamics: &dynamics,
                states: &states,
                actions: &[],
                num_particles: np,
                next: &mut next,
                scratch: &mut scratch,
                rng: &mut rng,
                times: None,
            };
            match (how, wide) {
                (Some(level), _) => dispatch_at(level, kernel),
                (None, true) => kernel.run::<true>(),
                (None, false) => kernel.run::<false>(),
            }?;
            Ok(next)
        };
        let shape = format!(
            "case {case}: {}x{} skip {}, {n} rows, {np} particles",
            cfg.network.hidden_layers, cfg.network.hidden_width, cfg.network.input_skip
        );
        let narrow = run(None, false)?;
        assert!(narrow.iter().all(|v| v.is_finite()), "{shape}");
        assert_eq!(narrow, run(None, true)?, "{shape}: wide blocks as built");
        for level in Level::ALL {
            assert_eq!(
                narrow,
                run(Some(level), false)?,
                "{shape}: {}",
                level.name()
            );
        }
    }
    Ok(())
}

/// Particle blocks with the same states (the first step of a rollout) share their
/// features: the next states are bitwise those of a batch whose blocks differ elsewhere.
#[test]
fn identical_particle_blocks_share_features_bit_for_bit() -> Result<()> {
    let (model, transform) = fixture()?;
    let mut dynamics = WorldDynamics::new(&model, transform, RolloutNoise::Full)?;
    dynamics.begin_rollout(3, &mut ChaCha8Rng::seed_from_u64(7))?;
    let block: Vec<f32> = (0..2 * 5).map(|i| (i as f32 * 0.41).sin()).collect();
    let mut states: Vec<f32> = block.repeat(3);
    let step =
        |states: &[f32]| step_states(&dynamics, states, 3, &mut ChaCha8Rng::seed_from_u64(8));
    let shared = step(&states)?;
    // One more row in block 2 differs: no sharing, and the other rows must not change.
    states[2 * 14] += 0.5;
    let separate = step(&states)?;
    assert_eq!(shared[..2 * 14], separate[..2 * 14]);
    assert_ne!(shared[2 * 14], separate[2 * 14]);
    Ok(())
}

/// The closed form of the soft-bounded diagonal against its definition in f64, over raw
/// entries far beyond both bounds: within 1e-6 relative.
#[test]
fn inverse_soft_bounded_matches_the_softplus_form() {
    let softplus = |x: f64| x.max(0.0) + (-x.abs()).exp().ln_1p();
    let mut worst = 0.0f64;
    for (lo, hi) in [(-1.0f32, 5.0f32), (-3.0, 0.5), (0.2, 9.0), (-8.0, -2.0)] {
        let e = |v: f32| f64::from(v).exp() as f32;
        for i in 0..=40_000 {
            let a = -100.0 + 200.0 * i as f32 / 40_000.0;
            let (l, h, x) = (f64::from(lo), f64::from(hi), f64::from(a));
            let want = (-(l + softplus(h - softplus(h - x) - l))).exp();
            let got = f64::from(inverse_soft_bounded(a, hi, e(lo), e(hi)));
            worst = worst.max((got - want).abs() / want);
        }
    }
    assert!(worst < 1e-6, "worst relative error {worst:e}");
}
