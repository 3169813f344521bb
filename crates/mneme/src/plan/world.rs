//! The world model as the planner's dynamics model: trajectory sampling with one posterior
//! weight sample per particle held for the whole horizon (PETS TS-infinity), plus aleatoric
//! noise from the covariance head. The hot path is f32 and allocation-free once warm: the
//! network's feature map re-laid out for rollouts ([`RolloutNet`]: input z-scoring as one pass,
//! layer widths padded to the kernel's column block, a register-blocked GEMM with the bias
//! fused and the activation as one pass over its output), one feature pass for particle blocks
//! with identical inputs (the first step), one head GEMM per particle over `[B^(k) | W_c]` (the
//! sampled mean head and the covariance head together; the network's own trained mean head is
//! skipped), then the noise 16 rows at a time, transposed so that the precision diagonal's
//! transform (in closed form, one exponential) and the p x p back substitution vectorise across
//! rows, with standard normals in bulk (vectorised Box-Muller) from one SplitMix64 stream per
//! call seeded from the caller's `rng`, the next states written in the same pass. The input
//! transform's and the task cost's sines and cosines are vectorised f32 polynomials too. The
//! whole step runs compiled for the CPU's widest vector instructions (see [`crate::simd`]): one
//! control step of the default planner and model went from 24 to 15 ms of CPU on one core of
//! this machine, then to about 11 ms with the vectorised sines, the closed-form diagonal, the bulk
//! random bits and bounds-check-free noise loops.

use rand::RngCore;
use serde::{Deserialize, Serialize};

use super::{DynamicsModel, Scratch};
use std::sync::Arc;

use crate::env::ModelInput;
use crate::math::{SplitMix64, exp_f32, fill_standard_normals, softplus};
use crate::model::{WorldModel, tri_index, tri_len};
use crate::simd::{Kernel, dispatch};
use crate::{Error, Result};

mod net;

use net::{RolloutNet, dense, pad};

/// Largest state dimension a rollout supports.
pub const MAX_OUTPUTS: usize = 32;

/// Rows the noise of a step is computed for at a time (one 16-lane vector per quantity).
const NOISE_ROWS: usize = 16;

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
    /// The posterior mean weights and aleatoric noise every step: the rollout of one member of
    /// a probabilistic ensemble (PETS), without the Bayesian epistemic term.
    AleatoricOnly,
}

impl RolloutNoise {
    /// Whether the rollout draws a posterior weight sample per particle.
    fn samples_weights(self) -> bool {
        matches!(self, Self::Full | Self::NoAleatoric)
    }

    /// Whether every step adds aleatoric noise.
    fn aleatoric(self) -> bool {
        matches!(self, Self::Full | Self::AleatoricOnly)
    }

    /// The same noise without weight samples: what a probabilistic ensemble's member rolls out
    /// with (`full` and `aleatoric_only` keep the aleatoric noise, the others none).
    pub fn without_weight_samples(self) -> Self {
        if self.aleatoric() {
            Self::AleatoricOnly
        } else {
            Self::MeanOnly
        }
    }
}

/// [`WorldModel`] + the environment's input transform, as a [`DynamicsModel`].
///
/// ```
/// use mneme::env::{Env, InputTransform, Simulator, point_mass::PointMass};
/// use mneme::model::{Dataset, ModelConfig, WorldModel};
/// use mneme::plan::{DynamicsModel, RolloutNoise, Scratch, WorldDynamics};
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
#[derive(Clone)]
pub struct WorldDynamics<'m> {
    model: &'m WorldModel,
    /// The model-input map, shared: the rollout's hot loop is compiled here, not in the caller
    /// (a map generic over the caller's type was compiled with the caller's optimisation level;
    /// unoptimised, the arm's control-step benchmark test took 90 s instead of 5).
    transform: Arc<dyn ModelInput>,
    noise: RolloutNoise,
    net: RolloutNet,
    /// Per-particle fused heads `[B^(k) | W_c | 0]`: `(k_in + 1) x cols` each, bias row last.
    heads: Vec<f32>,
    num_particles: usize,
    mean_weights: Vec<f32>,
    y_mean: Vec<f32>,
    y_std: Vec<f32>,
    /// sqrt(kappa): the model's calibration factor on the aleatoric noise's and the weight
    /// samples' deviations (1 for an uncalibrated model, which leaves both bit for bit).
    noise_scale: f32,
}

impl<'m> WorldDynamics<'m> {
    /// Wraps `model`; `transform` (an [`crate::env::InputTransform`] or any [`ModelInput`]) maps
    /// (state, action) to the model input and must match its input and output dimensions.
    pub fn new(
        model: &'m WorldModel,
        transform: impl ModelInput + 'static,
        noise: RolloutNoise,
    ) -> Result<Self> {
        Self::with_shared(model, Arc::new(transform), noise)
    }

    /// [`WorldDynamics::new`] with a map already shared (no allocation: what an agent does at
    /// every control step).
    pub fn with_shared(
        model: &'m WorldModel,
        transform: Arc<dyn ModelInput>,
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
            net: RolloutNet::new(model.network()),
            heads: Vec::new(),
            num_particles: 0,
            y_mean: norm.y_mean.iter().map(|&v| v as f32).collect(),
            y_std: norm.y_std.iter().map(|&v| v as f32).collect(),
            noise_scale: model.calibration_scale().sqrt() as f32,
            model,
            transform,
            noise,
        })
    }

    /// Adds `offset` (original target units, one per state dimension) to every predicted
    /// displacement: the constant disturbance of offset-free MPC (see
    /// [`crate::model::OffsetEstimator`]). Replaces any earlier offset.
    pub fn set_output_offset(&mut self, offset: &[f64]) -> Result<()> {
        crate::error::check_len("output offset", self.y_mean.len(), offset.len())?;
        if let Some(bad) = offset.iter().find(|v| !v.is_finite()) {
            return Err(Error::non_finite(format!("output offset ({bad})")));
        }
        let base = &self.model.network().normalizer().y_mean;
        for ((m, b), o) in self.y_mean.iter_mut().zip(base).zip(offset) {
            *m = (b + o) as f32;
        }
        Ok(())
    }

    /// Columns of a fused head: the p mean outputs, then (with aleatoric noise) the q entries of
    /// the precision factor, padded to the dense kernel's column block.
    fn head_cols(&self) -> usize {
        let p = self.state_dim();
        if self.noise.aleatoric() {
            pad(p + tri_len(p))
        } else {
            pad(p)
        }
    }

    /// Builds particle `k`'s fused head from its weights `b` (`d x p`, z-scored, bias row last).
    fn push_head(&mut self, b: &[f32]) {
        let (p, cols) = (self.state_dim(), self.head_cols());
        let q = tri_len(p);
        let (k_in, k_real) = (self.net.k_in, self.net.k_real);
        let start = self.heads.len();
        self.heads.resize(start + (k_in + 1) * cols, 0.0);
        let h = &mut self.heads[start..];
        for l in 0..=k_real {
            // Feature l of the network is input row l of the head; the constant is the bias row.
            let row = if l == k_real {
                k_in
            } else {
                self.net.head_row(l)
            };
            let dst = &mut h[row * cols..(row + 1) * cols];
            dst[..p].copy_from_slice(&b[l * p..(l + 1) * p]);
            if self.noise.aleatoric() {
                dst[p..p + q].copy_from_slice(&self.net.cov[l * q..(l + 1) * q]);
            }
        }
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
        self.heads.clear();
        self.num_particles = num_particles;
        if self.noise.samples_weights() {
            let mut rng = rng;
            let posterior = self.model.posterior();
            let samples = posterior.sample_weights(num_particles, &mut rng);
            // Calibrated: mu + sqrt(kappa) (beta - mu), a draw from kappa Lambda^-1.
            let kappa_sqrt = self.model.calibration_scale().sqrt();
            let samples: Vec<f32> = if kappa_sqrt == 1.0 {
                samples.iter().map(|&v| v as f32).collect()
            } else {
                let mean = posterior.mean().iter().cycle();
                samples
                    .iter()
                    .zip(mean)
                    .map(|(&v, &m)| (m + kappa_sqrt * (v - m)) as f32)
                    .collect()
            };
            let dp = self.model.network().feature_dim() * self.state_dim();
            for k in 0..num_particles {
                self.push_head(&samples[k * dp..(k + 1) * dp]);
            }
        } else {
            let mean = std::mem::take(&mut self.mean_weights);
            for _ in 0..num_particles {
                self.push_head(&mean);
            }
            self.mean_weights = mean;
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
        self.step_timed(states, actions, num_particles, next, scratch, rng, None)
    }
}

impl WorldDynamics<'_> {
    /// [`DynamicsModel::step`], timing its parts when `times` is given: adds the seconds spent
    /// in the input transform and feature map, in the heads, and in the noise and the output to
    /// `times[0]`, `[1]`, `[2]`. Runs compiled for [`crate::simd::level`].
    #[allow(clippy::too_many_arguments)]
    fn step_timed(
        &self,
        states: &[f32],
        actions: &[f32],
        num_particles: usize,
        next: &mut [f32],
        scratch: &mut Scratch,
        rng: &mut dyn RngCore,
        times: Option<&mut [f64; 3]>,
    ) -> Result<()> {
        dispatch(StepKernel {
            dynamics: self,
            states,
            actions,
            num_particles,
            next,
            scratch,
            rng,
            times,
        })
    }

    /// The body of [`Self::step_timed`]; `WIDE`: see [`Kernel`].
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn step_impl<const WIDE: bool>(
        &self,
        states: &[f32],
        actions: &[f32],
        num_particles: usize,
        next: &mut [f32],
        scratch: &mut Scratch,
        rng: &mut dyn RngCore,
        mut times: Option<&mut [f64; 3]>,
    ) -> Result<()> {
        let mut clock = times.as_ref().map(|_| std::time::Instant::now());
        let mut lap = |times: &mut Option<&mut [f64; 3]>, part: usize| {
            if let (Some(t), Some(c)) = (times.as_deref_mut(), clock.as_mut()) {
                let now = std::time::Instant::now();
                t[part] += (now - *c).as_secs_f64();
                *c = now;
            }
        };
        let (p, a) = (self.state_dim(), self.action_dim());
        let n = states.len() / p;
        if states.len() != n * p || actions.len() != n * a || next.len() != n * p {
            return Err(Error::dims("world-model step rows", n * p, next.len()));
        }
        if num_particles == 0 || n % num_particles != 0 || self.num_particles != num_particles {
            return Err(Error::config(
                "rollout",
                format!(
                    "{n} rows do not split into {num_particles} particles with sampled weights \
                     (call begin_rollout first)"
                ),
            ));
        }
        let dim = self.transform.input_dim();
        let (w, cols) = (self.net.max_width(), self.head_cols());
        let m = n / num_particles;
        let full = self.noise.aleatoric();
        let noise = (tri_len(p) + 2 * p) * NOISE_ROWS;
        let skip = if self.net.skip > 0 { self.net.k_in } else { 0 };
        let need = n * (dim + 2 * w + skip + cols) + if full { noise } else { 0 };
        let buf = &mut scratch.f32;
        if buf.len() < need {
            buf.resize(need, 0.0);
        }
        let (x, rest) = buf.split_at_mut(n * dim);
        let (h0, rest) = rest.split_at_mut(n * w);
        let (h1, rest) = rest.split_at_mut(n * w);
        let (hs, rest) = rest.split_at_mut(n * skip);
        let (out, rest) = rest.split_at_mut(n * cols);
        // When every particle block has block 0's states and actions (the first step of every
        // rollout), their features are block 0's: computed once, bitwise the same (a row's
        // arithmetic does not depend on the other rows of the batch).
        let same = |u: &[f32], w: usize| {
            let (first, others) = u.split_at(m * w);
            w == 0
                || others
                    .chunks_exact(m * w)
                    .all(|b| b.iter().zip(first).all(|(x, y)| x.to_bits() == y.to_bits()))
        };
        let shared = num_particles > 1 && same(states, p) && same(actions, a);
        let rows = if shared { m } else { n };
        let x = &mut x[..rows * dim];
        self.transform
            .apply_batch(&states[..rows * p], &actions[..rows * a], x);
        // A diverged state gives non-finite inputs: such rows get a NaN next state (ranked last
        // by the planner) instead of failing the whole batch. Checked row by row only when one
        // branch-free pass over the batch finds a non-finite value (row by row always, the
        // checks took 0.4 ms of a 15 ms control step).
        let diverged = |s: &[f32]| !all_finite(s);
        let clean = all_finite(states) && all_finite(x);
        if !clean {
            for (row, s) in x.chunks_exact_mut(dim).zip(states.chunks_exact(p)) {
                if diverged(s) || diverged(row) {
                    row.fill(0.0);
                }
            }
        }
        let features = self.net.features::<WIDE>(x, h0, h1, hs);
        lap(&mut times, 0);
        let k_in = self.net.k_in;
        let head_len = (k_in + 1) * cols;
        for k in 0..num_particles {
            let head = &self.heads[k * head_len..(k + 1) * head_len];
            let (weight, bias) = head.split_at(k_in * cols);
            let block = if shared { 0 } else { k };
            dense::<WIDE>(
                &features[block * m * k_in..(block + 1) * m * k_in],
                k_in,
                weight,
                cols,
                bias,
                &mut out[k * m * cols..(k + 1) * m * cols],
                None,
            );
        }
        lap(&mut times, 1);
        if full {
            let mut bits = SplitMix64::new(rng.next_u64());
            self.add_noise(out, cols, states, next, &mut bits, &mut rest[..noise]);
        } else {
            for ((o, s), y) in next
                .chunks_exact_mut(p)
                .zip(states.chunks_exact(p))
                .zip(out.chunks_exact(cols))
            {
                let moments = self.y_mean.iter().zip(&self.y_std);
                for (((o, &s), &y), (&mean, &std)) in o.iter_mut().zip(s).zip(y).zip(moments) {
                    *o = next_state(s, mean, std, y);
                }
            }
        }
        if !clean {
            for (o, s) in next.chunks_exact_mut(p).zip(states.chunks_exact(p)) {
                if diverged(s) {
                    o.fill(f32::NAN);
                }
            }
        }
        lap(&mut times, 2);
        Ok(())
    }

    /// Where a step's time goes: the fastest (least disturbed by other processes on a shared
    /// machine) seconds per row, over `samples` timed calls of
    /// [`DynamicsModel::step`] on this batch (after one untimed call), of the input transform
    /// and feature map, the per-particle heads, and the noise and output. For `mneme bench`.
    #[cfg(feature = "bench")]
    #[allow(clippy::too_many_arguments)]
    pub fn profile_step(
        &self,
        states: &[f32],
        actions: &[f32],
        num_particles: usize,
        next: &mut [f32],
        scratch: &mut Scratch,
        rng: &mut dyn RngCore,
        samples: usize,
    ) -> Result<[f64; 3]> {
        self.step(states, actions, num_particles, next, scratch, rng)?;
        let mut parts: [Vec<f64>; 3] = Default::default();
        for _ in 0..samples {
            let mut t = [0.0; 3];
            self.step_timed(
                states,
                actions,
                num_particles,
                next,
                scratch,
                rng,
                Some(&mut t),
            )?;
            for (v, x) in parts.iter_mut().zip(t) {
                v.push(x);
            }
        }
        let rows = (states.len() / self.state_dim().max(1)).max(1) as f64;
        Ok(parts.map(|v| v.into_iter().fold(f64::INFINITY, f64::min) / rows))
    }
}

/// A next-state component from the state's `s`, the target normalisation's `mean` and `std`, and
/// the z-scored predicted change `y`.
#[inline(always)]
fn next_state(s: f32, mean: f32, std: f32, y: f32) -> f32 {
    s + mean + std * y
}

/// Whether every value is finite, as one branch-free pass (it vectorises, unlike `all`).
#[inline(always)]
fn all_finite(v: &[f32]) -> bool {
    v.iter()
        .fold(0u32, |bad, x| bad | u32::from(!x.is_finite()))
        == 0
}

/// The arguments of one [`WorldDynamics::step_timed`], as a [`Kernel`].
struct StepKernel<'a, 'm> {
    dynamics: &'a WorldDynamics<'m>,
    states: &'a [f32],
    actions: &'a [f32],
    num_particles: usize,
    next: &'a mut [f32],
    scratch: &'a mut Scratch,
    rng: &'a mut dyn RngCore,
    times: Option<&'a mut [f64; 3]>,
}

impl Kernel for StepKernel<'_, '_> {
    type Output = Result<()>;

    #[inline(always)]
    fn run<const WIDE: bool>(self) -> Result<()> {
        self.dynamics.step_impl::<WIDE>(
            self.states,
            self.actions,
            self.num_particles,
            self.next,
            self.scratch,
            self.rng,
            self.times,
        )
    }
}

impl WorldDynamics<'_> {
    /// Writes into `next` the next states from `states` and the p mean outputs of each row of
    /// `out` plus the aleatoric noise `e = C^-T z` (rows of `out` are `cols` long: the means,
    /// then the raw packed lower factor C of the precision, whose diagonal gets the network's
    /// transform here), with standard normals z from `bits`.
    ///
    /// Rows go [`NOISE_ROWS`] at a time, transposed into `work` (one vector of rows per factor
    /// entry, lanes past the last row zero), so that the diagonal transform and the back
    /// substitution vectorise across rows: row by row, with blocks of a particle's 16-25 rows
    /// per column, they cost 3.9 ms of a 16 ms control step (the transcendental functions
    /// mostly in scalar remainder loops). The normals are drawn in that layout, `p x`
    /// [`NOISE_ROWS`] per group of rows (`z[j][r]` for output j of row r), padding lanes
    /// included.
    #[inline(always)]
    fn add_noise(
        &self,
        out: &mut [f32],
        cols: usize,
        states: &[f32],
        next: &mut [f32],
        bits: &mut SplitMix64,
        work: &mut [f32],
    ) {
        const G: usize = NOISE_ROWS;
        let p = self.state_dim();
        let (ct, rest) = work.split_at_mut(tri_len(p) * G);
        let (zt, eps) = rest.split_at_mut(p * G);
        let groups = states.chunks(G * p).zip(next.chunks_mut(G * p));
        for (rows, (states, next)) in out.chunks_mut(G * cols).zip(groups) {
            let g = rows.len() / cols;
            if g < G {
                ct.fill(0.0);
            }
            for (r, row) in rows.chunks_exact(cols).enumerate() {
                for (v, &x) in ct.chunks_exact_mut(G).zip(&row[p..]) {
                    v[r] = x;
                }
            }
            fill_standard_normals(bits, zt);
            for j in 0..p {
                let d = tri_index(j, j) * G;
                self.inverse_diagonal(j, &mut ct[d..d + G]);
            }
            // Back substitution with the packed lower factor, whose diagonal holds 1 / C_jj, on
            // fixed-size copies of the lane vectors, so that each loop is one vector operation
            // (on slices of G, it took 0.4 ms of a 12.5 ms control step).
            let lane = |v: &[f32], i: usize| -> [f32; G] {
                let mut a = [0.0; G];
                a.copy_from_slice(&v[i * G..(i + 1) * G]);
                a
            };
            for j in (0..p).rev() {
                let mut e = lane(zt, j);
                for k in j + 1..p {
                    let (c, ek) = (lane(ct, tri_index(k, j)), lane(eps, k));
                    for r in 0..G {
                        e[r] = (-c[r]).mul_add(ek[r], e[r]);
                    }
                }
                let d = lane(ct, tri_index(j, j));
                for r in 0..G {
                    e[r] *= d[r];
                }
                eps[j * G..(j + 1) * G].copy_from_slice(&e);
            }
            let rows = rows.chunks_exact(cols).zip(states.chunks_exact(p));
            for (r, ((y, s), o)) in rows.zip(next.chunks_exact_mut(p)).enumerate() {
                let moments = self.y_mean.iter().zip(&self.y_std);
                let parts = o.iter_mut().zip(s).zip(y).zip(eps.chunks_exact(G));
                // The noise is linear in z, so the calibration scales it once here (exactly
                // y + e when kappa = 1).
                let k = self.noise_scale;
                for ((((o, &s), &y), e), (&mean, &std)) in parts.zip(moments) {
                    *o = next_state(s, mean, std, k.mul_add(e[r], y));
                }
            }
        }
    }

    /// Replaces raw diagonal entries `v` of output j's precision factor by `1 / C_jj`, with the
    /// network's diagonal transform in closed form (plain `for` loops, not `for_each`, a call that may stay out
    /// of line, outside the AVX-512 instantiation).
    #[inline(always)]
    fn inverse_diagonal(&self, j: usize, v: &mut [f32]) {
        match &self.net.bounds {
            None => {
                // C_jj = softplus(a) + floor.
                let floor = self.net.floor;
                for x in v {
                    *x = 1.0 / (softplus(*x) + floor);
                }
            }
            Some(b) => {
                let [hi, e_lo, e_hi] = b[j];
                for x in v {
                    *x = inverse_soft_bounded(*x, hi, e_lo, e_hi);
                }
            }
        }
    }
}

/// `1 / C_jj` for the soft-bounded log-precision diagonal `C_jj = exp(lo + softplus(hi -
/// softplus(hi - a) - lo))` of raw entry `a`, given `hi`, `e^lo` and `e^hi`. In closed form
/// `C_jj = e^lo + e^hi s(a - hi)` with s the logistic sigmoid, so `1 / C_jj = (1 + v) / (e^lo
/// (1 + v) + e^hi w)` with `v = e^-|a - hi|` and `w = v` for `a <= hi`, else 1: one exponential
/// and no overflow, where the softplus form took three exponentials and two logarithms (0.8 ms
/// of a 15 ms control step).
#[inline(always)]
fn inverse_soft_bounded(a: f32, hi: f32, e_lo: f32, e_hi: f32) -> f32 {
    let d = a - hi;
    let v = exp_f32(-d.abs());
    let n = 1.0 + v;
    let w = if d <= 0.0 { v } else { 1.0 };
    n / e_lo.mul_add(n, e_hi * w)
}

#[cfg(test)]
pub(super) mod tests;
