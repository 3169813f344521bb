//! The world model as the planner's dynamics model: trajectory sampling with one posterior
//! weight sample per particle held for the whole horizon (PETS TS-infinity), plus aleatoric
//! noise from the covariance head. The hot path is f32: one network forward pass for all rows,
//! one head GEMM per particle, and a p x p triangular solve per row for the noise.

use rand::{Rng, RngCore};
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use super::WorldModel;
use super::gemm::{Mat, MatMut, gemm};
use super::layout::{tri_index, tri_len};
use crate::env::InputTransform;
use crate::plan::{DynamicsModel, Scratch};
use crate::{Error, Result};

/// Largest state dimension a rollout supports (the noise solve uses a stack buffer).
pub const MAX_OUTPUTS: usize = 32;

/// What a rollout samples.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RolloutNoise {
    /// A posterior weight sample per particle and aleatoric noise every step.
    #[default]
    Full,
    /// A posterior weight sample per particle, no aleatoric noise (epistemic only).
    NoAleatoric,
    /// The posterior mean weights and no noise: a deterministic model.
    MeanOnly,
}

/// [`WorldModel`] + the environment's input transform, as a [`DynamicsModel`].
///
/// ```
/// use mneme::env::{Env, InputTransform, point_mass::PointMass};
/// use mneme::model::{Dataset, ModelConfig, RolloutNoise, WorldDynamics, WorldModel};
/// use mneme::plan::{DynamicsModel, Scratch};
/// use rand::SeedableRng;
///
/// let env = PointMass::new(Default::default())?;
/// let transform = InputTransform::new(env.spec());
/// // Transitions of the point mass: x = (pos, vel, u), y = s' - s.
/// let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
/// let (mut xs, mut ys) = (Vec::new(), Vec::new());
/// for i in 0..400 {
///     let s = [(i % 20) as f64 / 10.0 - 1.0, (i % 7) as f64 / 7.0 - 0.5];
///     let u = [((i * 37) % 11) as f64 / 5.0 - 1.0];
///     let mut next = [0.0; 2];
///     env.transition(&s, &u, &mut next)?;
///     xs.extend([s[0], s[1], u[0]]);
///     ys.extend([next[0] - s[0], next[1] - s[1]]);
/// }
/// let mut cfg = ModelConfig::default();
/// cfg.network.hidden_width = 16;
/// cfg.train.max_epochs = 20;
/// let (model, _) = WorldModel::fit(&cfg, &Dataset::new(xs, ys, 3, 2)?)?;
/// let mut dynamics = WorldDynamics::new(&model, transform, RolloutNoise::MeanOnly)?;
/// dynamics.begin_rollout(2, &mut rng)?; // two particles
/// let states = [0.0f32, 0.0, 0.0, 0.0];
/// let mut next = [0.0f32; 4];
/// dynamics.step(&states, &[1.0, 1.0], 2, &mut next, &mut Scratch::default(), &mut rng)?;
/// assert_eq!(next[0..2], next[2..4]); // mean-only: both particles agree
/// # Ok::<(), mneme::Error>(())
/// ```
#[derive(Clone, Debug)]
pub struct WorldDynamics<'m> {
    model: &'m WorldModel,
    transform: InputTransform,
    noise: RolloutNoise,
    /// Per-particle head weights B^(k) (d x p, row-major), z-scored units.
    weights: Vec<f32>,
    mean_weights: Vec<f32>,
    y_mean: Vec<f32>,
    y_std: Vec<f32>,
}

impl<'m> WorldDynamics<'m> {
    /// Wraps `model`; `transform` maps (state, action) to the model input and must match its
    /// input and output dimensions.
    pub fn new(
        model: &'m WorldModel,
        transform: InputTransform,
        noise: RolloutNoise,
    ) -> Result<Self> {
        crate::error::check_len(
            "model input dimension",
            transform.input_dim(),
            model.input_dim(),
        )?;
        crate::error::check_len(
            "model output (state) dimension",
            transform.state_dim(),
            model.output_dim(),
        )?;
        if model.output_dim() > MAX_OUTPUTS {
            return Err(Error::dims(
                "world-model outputs (at most MAX_OUTPUTS)",
                MAX_OUTPUTS,
                model.output_dim(),
            ));
        }
        let norm = model.network().normalizer();
        Ok(Self {
            mean_weights: model.posterior().mean().iter().map(|&v| v as f32).collect(),
            weights: Vec::new(),
            y_mean: norm.y_mean.iter().map(|&v| v as f32).collect(),
            y_std: norm.y_std.iter().map(|&v| v as f32).collect(),
            model,
            transform,
            noise,
        })
    }
}

impl DynamicsModel for WorldDynamics<'_> {
    fn state_dim(&self) -> usize {
        self.transform.state_dim()
    }

    fn action_dim(&self) -> usize {
        self.transform.action_dim()
    }

    fn begin_rollout(&mut self, num_particles: usize, rng: &mut dyn RngCore) -> Result<()> {
        self.weights.clear();
        match self.noise {
            RolloutNoise::MeanOnly => {
                for _ in 0..num_particles {
                    self.weights.extend_from_slice(&self.mean_weights);
                }
            }
            RolloutNoise::Full | RolloutNoise::NoAleatoric => {
                let mut rng = rng;
                let samples = self
                    .model
                    .posterior()
                    .sample_weights(num_particles, &mut rng);
                self.weights.extend(samples.iter().map(|&v| v as f32));
            }
        }
        Ok(())
    }

    fn step(
        &self,
        states: &[f32],
        actions: &[f32],
        num_particles: usize,
        next: &mut [f32],
        scratch: &mut Scratch,
        rng: &mut dyn RngCore,
    ) -> Result<()> {
        let (p, a) = (self.state_dim(), self.action_dim());
        let n = states.len() / p;
        if states.len() != n * p || actions.len() != n * a || next.len() != n * p {
            return Err(Error::dims("world-model step rows", n * p, next.len()));
        }
        let dp = self.model.network().feature_dim() * p;
        if num_particles == 0 || n % num_particles != 0 || self.weights.len() != num_particles * dp
        {
            return Err(Error::config(
                "rollout",
                format!(
                    "{n} rows do not split into {num_particles} particles with sampled weights \
                     (call begin_rollout first)"
                ),
            ));
        }
        let dim = self.transform.input_dim();
        let Scratch { f32: buf, net, .. } = scratch;
        if buf.len() < n * (dim + p) {
            buf.resize(n * (dim + p), 0.0);
        }
        let (x, y_z) = buf.split_at_mut(n * dim);
        let y_z = &mut y_z[..n * p];
        self.transform.apply_batch(states, actions, x);
        // A diverged state gives non-finite inputs: such rows get a NaN next state (ranked last
        // by the planner) instead of failing the whole batch.
        let diverged = |s: &[f32]| s.iter().any(|v| !v.is_finite());
        for (row, s) in x.chunks_exact_mut(dim).zip(states.chunks_exact(p)) {
            if diverged(s) || row.iter().any(|v| !v.is_finite()) {
                row.fill(0.0);
            }
        }
        let f = self.model.network().forward(x, net)?;
        let (d, m) = (f.feature_dim, n / num_particles);
        for k in 0..num_particles {
            gemm(
                1.0,
                Mat::new(&f.features[k * m * d..(k + 1) * m * d], m, d),
                Mat::new(&self.weights[k * dp..(k + 1) * dp], d, p),
                0.0,
                MatMut::new(&mut y_z[k * m * p..(k + 1) * m * p], m, p),
            );
        }
        if self.noise == RolloutNoise::Full {
            let q = tri_len(p);
            let mut eps = [0.0f32; MAX_OUTPUTS];
            for (i, row) in y_z.chunks_exact_mut(p).enumerate() {
                let c = &f.precision_chol[i * q..(i + 1) * q];
                // e = C^-T eps: back substitution with the packed lower factor.
                for j in (0..p).rev() {
                    let z: f32 = rng.sample(StandardNormal);
                    let s: f32 = (j + 1..p).map(|k| c[tri_index(k, j)] * eps[k]).sum();
                    eps[j] = (z - s) / c[tri_index(j, j)];
                }
                for (v, e) in row.iter_mut().zip(&eps) {
                    *v += e;
                }
            }
        }
        for (i, (out, s)) in next
            .chunks_exact_mut(p)
            .zip(states.chunks_exact(p))
            .enumerate()
        {
            if diverged(s) {
                out.fill(f32::NAN);
                continue;
            }
            for j in 0..p {
                out[j] = s[j] + self.y_mean[j] + self.y_std[j] * y_z[i * p + j];
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::env::EnvSpec;
    use crate::model::synthetic::sample;
    use crate::model::{ModelConfig, WorldModel};

    /// The synthetic data as a 2-state, 0-action system: next = x + y.
    fn fixture() -> Result<(WorldModel, InputTransform)> {
        let mut cfg = ModelConfig::default();
        cfg.train.max_epochs = 40;
        let (model, _) = WorldModel::fit(&cfg, &sample(1000, 81))?;
        let spec = EnvSpec {
            name: "synthetic".into(),
            state_dim: 2,
            action_dim: 0,
            action_low: vec![],
            action_high: vec![],
            dt: 1.0,
            angle_dims: vec![],
        };
        Ok((model, InputTransform::new(&spec)))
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
        let mut next = vec![0.0f32; 6];
        dynamics.step(
            &states,
            &[],
            3,
            &mut next,
            &mut Scratch::default(),
            &mut rng,
        )?;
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
        let mut next = vec![0.0f32; 2 * n];
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut full = WorldDynamics::new(&model, transform.clone(), RolloutNoise::Full)?;
        full.begin_rollout(1, &mut rng)?;
        full.step(
            &states,
            &[],
            1,
            &mut next,
            &mut Scratch::default(),
            &mut rng,
        )?;
        let (_, c) = moments(&next);
        for t in [0, 1, 3] {
            let want = pred.aleatoric[t];
            let scale = (pred.aleatoric[0] * pred.aleatoric[3]).sqrt();
            assert!(
                (c[t] - want).abs() < 0.1 * scale,
                "aleatoric[{t}]: {} vs {want}",
                c[t]
            );
        }
        let mut epi = WorldDynamics::new(&model, transform, RolloutNoise::NoAleatoric)?;
        epi.begin_rollout(n, &mut rng)?;
        epi.step(
            &states,
            &[],
            n,
            &mut next,
            &mut Scratch::default(),
            &mut rng,
        )?;
        let (m, c) = moments(&next);
        for t in [0, 1, 3] {
            let want = pred.epistemic[t];
            let scale = (pred.epistemic[0] * pred.epistemic[3]).sqrt();
            assert!(
                (c[t] - want).abs() < 0.1 * scale,
                "epistemic[{t}]: {} vs {want}",
                c[t]
            );
        }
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
        let mut next = vec![0.0f32; 4];
        dynamics.step(
            &[f32::NAN, 0.0, 0.1, 0.2],
            &[],
            1,
            &mut next,
            &mut Scratch::default(),
            &mut rng,
        )?;
        assert!(next[0].is_nan() && next[1].is_nan());
        assert!(next[2].is_finite() && next[3].is_finite());
        Ok(())
    }
}
