//! The batched dynamics-model interface the rollout steps, and the oracle that steps a true [`Simulator`].

use rand::RngCore;

use crate::env::Simulator;
use crate::{Error, Result};

/// Caller-owned scratch memory for [`DynamicsModel::step`], one per worker thread.
///
/// A model grows the vectors it needs on its first call and reuses them afterwards, so the rollout's
/// inner loop allocates nothing once warm.
#[derive(Clone, Debug, Default)]
pub struct Scratch {
    /// Single-precision scratch (network activations, ...).
    pub f32: Vec<f32>,
    /// Double-precision scratch (simulator states, ...).
    pub f64: Vec<f64>,
    /// Network buffers for models that run the probabilistic network.
    pub net: crate::model::Workspace,
}

/// A one-step dynamics model that the planner's rollout calls once per time step with all rows
/// (population x particles) of a batch.
///
/// # Row layout
/// A batch of `n` rows holds `num_particles` contiguous blocks of `n / num_particles` rows each:
/// rows `j * m .. (j + 1) * m` (with `m = n / num_particles`) belong to particle `j`, and a model that
/// draws per-particle state in [`DynamicsModel::begin_rollout`] (e.g. one posterior weight sample per
/// particle, held for the whole horizon) uses particle `j`'s state for block `j`. Within a block,
/// row `i` is candidate action sequence `i` of the batch. States are `n x state_dim`, actions
/// `n x action_dim`, row-major `f32`.
///
/// [`DynamicsModel::step`] takes `&self` so that worker threads can share one model; everything
/// mutable lives in the caller's [`Scratch`] and random numbers come from the caller's `rng` (a
/// per-chunk stream, so results do not depend on the thread count).
///
/// ```
/// use mneme::plan::{DynamicsModel, Scratch};
/// use rand::{RngCore, SeedableRng};
///
/// /// x' = x + u, with particle j adding a fixed offset drawn at the start of each rollout.
/// struct Drift { offsets: Vec<f32> }
///
/// impl DynamicsModel for Drift {
///     fn state_dim(&self) -> usize { 1 }
///     fn action_dim(&self) -> usize { 1 }
///     fn begin_rollout(&mut self, num_particles: usize, rng: &mut dyn RngCore) -> mneme::Result<()> {
///         self.offsets = (0..num_particles).map(|_| (rng.next_u32() % 2) as f32).collect();
///         Ok(())
///     }
///     fn step(&self, states: &[f32], actions: &[f32], num_particles: usize, next: &mut [f32],
///             _scratch: &mut Scratch, _rng: &mut dyn RngCore) -> mneme::Result<()> {
///         let m = states.len() / num_particles;
///         for (r, out) in next.iter_mut().enumerate() {
///             *out = states[r] + actions[r] + self.offsets[r / m];
///         }
///         Ok(())
///     }
/// }
///
/// let mut model = Drift { offsets: vec![] };
/// let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
/// model.begin_rollout(2, &mut rng)?;
/// let mut next = [0.0f32; 4]; // 2 sequences x 2 particles
/// model.step(&[0.0; 4], &[1.0; 4], 2, &mut next, &mut Scratch::default(), &mut rng)?;
/// assert_eq!(next[0], 1.0 + model.offsets[0]);
/// assert_eq!(next[3], 1.0 + model.offsets[1]);
/// # Ok::<(), mneme::Error>(())
/// ```
pub trait DynamicsModel {
    /// Dimension p of the state.
    fn state_dim(&self) -> usize;

    /// Dimension a of the action.
    fn action_dim(&self) -> usize;

    /// Called once before each batch rollout (every planner iteration) with the number of
    /// particles; a model draws its per-particle state here (the default does nothing).
    fn begin_rollout(&mut self, num_particles: usize, rng: &mut dyn RngCore) -> Result<()> {
        let _ = (num_particles, rng);
        Ok(())
    }

    /// Writes into `next` the predicted next state of every row (see the row layout above).
    fn step(
        &self,
        states: &[f32],
        actions: &[f32],
        num_particles: usize,
        next: &mut [f32],
        scratch: &mut Scratch,
        rng: &mut dyn RngCore,
    ) -> Result<()>;
}

/// The oracle model: steps an environment's true, pure [`Simulator::transition`] (f64 inside, f32 at
/// the interface). It is deterministic and ignores particles; it is the upper bound that every
/// learned model is compared against.
///
/// A row whose state is already non-finite (a diverged rollout) gets a NaN next state instead of
/// an error, so that the planner can rank that sequence last.
///
/// Because it is deterministic, particle blocks whose states and actions equal those of block 0
/// (as in every rollout, where all particles start from the same state) are copied from block 0
/// instead of being simulated again: the result is bitwise the same, at the cost of one particle.
#[derive(Clone, Debug)]
pub struct Oracle<E> {
    env: E,
    state_dim: usize,
    action_dim: usize,
}

impl<E: Simulator> Oracle<E> {
    /// Wraps an environment; only its pure transition is used.
    pub fn new(env: E) -> Self {
        let spec = env.spec();
        let (state_dim, action_dim) = (spec.state_dim, spec.action_dim);
        Self {
            env,
            state_dim,
            action_dim,
        }
    }

    /// The wrapped environment.
    pub fn env(&self) -> &E {
        &self.env
    }
}

impl<E: Simulator> DynamicsModel for Oracle<E> {
    fn state_dim(&self) -> usize {
        self.state_dim
    }

    fn action_dim(&self) -> usize {
        self.action_dim
    }

    fn step(
        &self,
        states: &[f32],
        actions: &[f32],
        num_particles: usize,
        next: &mut [f32],
        scratch: &mut Scratch,
        _rng: &mut dyn RngCore,
    ) -> Result<()> {
        let (p, a) = (self.state_dim, self.action_dim);
        let n = states.len() / p;
        check_batch(p, a, n, states.len(), actions.len(), next.len())?;
        // Blocks identical to block 0 (bitwise) get block 0's next states.
        let np = num_particles.max(1);
        let m = n / np;
        if np > 1 && m * np == n {
            let same = |k: usize| {
                let eq =
                    |x: &[f32], y: &[f32]| x.iter().zip(y).all(|(u, v)| u.to_bits() == v.to_bits());
                eq(&states[k * m * p..(k + 1) * m * p], &states[..m * p])
                    && eq(&actions[k * m * a..(k + 1) * m * a], &actions[..m * a])
            };
            if (1..np).all(same) {
                let (first, rest) = next.split_at_mut(m * p);
                self.simulate(&states[..m * p], &actions[..m * a], first, scratch)?;
                for block in rest.chunks_exact_mut(m * p) {
                    block.copy_from_slice(first);
                }
                return Ok(());
            }
        }
        self.simulate(states, actions, next, scratch)
    }
}

impl<E: Simulator> Oracle<E> {
    /// Steps every row through the true transition.
    fn simulate(
        &self,
        states: &[f32],
        actions: &[f32],
        next: &mut [f32],
        scratch: &mut Scratch,
    ) -> Result<()> {
        let (p, a) = (self.state_dim, self.action_dim);
        scratch.f64.resize(2 * p + a, 0.0);
        let (s64, rest) = scratch.f64.split_at_mut(p);
        let (a64, n64) = rest.split_at_mut(a);
        for ((s, u), out) in states
            .chunks_exact(p)
            .zip(actions.chunks_exact(a))
            .zip(next.chunks_exact_mut(p))
        {
            if s.iter().any(|v| !v.is_finite()) {
                out.fill(f32::NAN);
                continue;
            }
            s64.iter_mut().zip(s).for_each(|(d, &v)| *d = f64::from(v));
            a64.iter_mut().zip(u).for_each(|(d, &v)| *d = f64::from(v));
            self.env.transition(s64, a64, n64)?;
            out.iter_mut()
                .zip(n64.iter())
                .for_each(|(d, &v)| *d = v as f32);
        }
        Ok(())
    }
}

/// Checks the lengths of one batch step: `n` rows of `p` state and `a` action components.
pub(crate) fn check_batch(
    p: usize,
    a: usize,
    n: usize,
    states: usize,
    actions: usize,
    next: usize,
) -> Result<()> {
    if states != n * p {
        return Err(Error::dims("model step states", n * p, states));
    }
    if actions != n * a {
        return Err(Error::dims("model step actions", n * a, actions));
    }
    if next != n * p {
        return Err(Error::dims("model step next states", n * p, next));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::point_mass::{PointMass, PointMassParams};
    use rand::SeedableRng;

    #[test]
    fn oracle_matches_transition_and_flags_diverged_rows() -> Result<()> {
        let env = PointMass::new(PointMassParams::default())?;
        let oracle = Oracle::new(env.clone());
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let states = [0.1f32, 0.2, f32::NAN, 0.0];
        let mut next = [0.0f32; 4];
        oracle.step(
            &states,
            &[0.5, 0.5],
            1,
            &mut next,
            &mut Scratch::default(),
            &mut rng,
        )?;
        let mut want = [0.0; 2];
        env.transition(&[0.1f32 as f64, 0.2f32 as f64], &[0.5], &mut want)?;
        assert_eq!(next[0], want[0] as f32);
        assert_eq!(next[1], want[1] as f32);
        assert!(next[2].is_nan() && next[3].is_nan());
        let bad = oracle.step(
            &states,
            &[0.5],
            1,
            &mut next,
            &mut Scratch::default(),
            &mut rng,
        );
        assert!(matches!(bad, Err(Error::DimensionMismatch { .. })));
        Ok(())
    }

    #[test]
    fn identical_particle_blocks_give_the_same_next_states_as_simulating_each() -> Result<()> {
        let env = PointMass::new(PointMassParams::default())?;
        let oracle = Oracle::new(env);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let mut scratch = Scratch::default();
        // Two sequences x three particles, all particles alike (as in a rollout) ...
        let block = [0.1f32, 0.2, -0.3, 0.0];
        let states: Vec<f32> = block.iter().copied().cycle().take(12).collect();
        let actions: Vec<f32> = [0.5f32, -1.0].iter().copied().cycle().take(6).collect();
        let (mut shared, mut each) = (vec![0.0f32; 12], vec![0.0f32; 12]);
        oracle.step(&states, &actions, 3, &mut shared, &mut scratch, &mut rng)?;
        oracle.step(&states, &actions, 1, &mut each, &mut scratch, &mut rng)?;
        assert_eq!(shared, each);
        // ... and with one particle's state different, that block is simulated on its own.
        let mut states = states;
        states[8] = 0.7;
        oracle.step(&states, &actions, 3, &mut shared, &mut scratch, &mut rng)?;
        oracle.step(&states, &actions, 1, &mut each, &mut scratch, &mut rng)?;
        assert_eq!(shared, each);
        assert_ne!(shared[8], shared[0]);
        Ok(())
    }
}
