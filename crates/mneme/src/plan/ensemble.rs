//! A probabilistic ensemble of world models as the planner's dynamics model: PETS' trajectory
//! sampling TS-infinity (Chua et al. 2018). Each particle follows one member for the whole
//! horizon, with the member's posterior-mean weights and its aleatoric noise (no Bayesian weight
//! sample, [`RolloutNoise::AleatoricOnly`]). Members take the particles in contiguous, equal
//! runs (particles `0..P` split into N runs whose sizes differ by at most one, the first
//! members taking the larger), so that each member steps its own rows of the batch in place
//! through the world model's rollout path ([`WorldDynamics`]), unchanged.

use std::sync::Arc;

use rand::RngCore;

use super::{DynamicsModel, RolloutNoise, Scratch, WorldDynamics};
use crate::env::ModelInput;
use crate::model::WorldModel;
use crate::{Error, Result};

/// An ensemble of [`WorldModel`]s + the environment's input transform, as a
/// [`DynamicsModel`].
///
/// ```
/// use std::sync::Arc;
/// use mneme::env::{Env, InputTransform, Simulator, point_mass::PointMass};
/// use mneme::model::{Dataset, ModelConfig, WorldModel, member_seed};
/// use mneme::plan::{DynamicsModel, EnsembleDynamics, RolloutNoise, Scratch};
/// use rand::SeedableRng;
///
/// let env = PointMass::new(Default::default())?;
/// let (mut xs, mut ys) = (Vec::new(), Vec::new());
/// for i in 0..300 {
///     let s = [(i % 20) as f64 / 10.0 - 1.0, (i % 7) as f64 / 7.0 - 0.5];
///     let u = [((i * 37) % 11) as f64 / 5.0 - 1.0];
///     let mut next = [0.0; 2];
///     env.transition(&s, &u, &mut next)?;
///     xs.extend([s[0], s[1], u[0]]);
///     ys.extend([next[0] - s[0], next[1] - s[1]]);
/// }
/// let data = Dataset::new(xs, ys, 3, 2)?;
/// let mut cfg = ModelConfig::default();
/// cfg.network.hidden_width = 16;
/// cfg.train.max_epochs = 20;
/// let members: Vec<WorldModel> = (0..2)
///     .map(|k| {
///         cfg.train.seed = member_seed(0, k);
///         Ok(WorldModel::fit(&cfg, &data)?.0)
///     })
///     .collect::<mneme::Result<_>>()?;
/// let refs: Vec<&WorldModel> = members.iter().collect();
/// let transform = Arc::new(InputTransform::new(env.spec()));
/// let mut dynamics = EnsembleDynamics::new(&refs, transform, RolloutNoise::MeanOnly)?;
/// let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
/// dynamics.begin_rollout(2, &mut rng)?; // particle 0 follows member 0, particle 1 member 1
/// let mut next = [0.0f32; 4];
/// dynamics.step(&[0.0; 4], &[1.0, 1.0], 2, &mut next, &mut Scratch::default(), &mut rng)?;
/// assert_ne!(next[0..2], next[2..4]); // the members disagree
/// # Ok::<(), mneme::Error>(())
/// ```
#[derive(Clone)]
pub struct EnsembleDynamics<'m> {
    members: Vec<WorldDynamics<'m>>,
    /// Particles of each member in the current rollout.
    particles: Vec<usize>,
}

impl<'m> EnsembleDynamics<'m> {
    /// Wraps `members` (at least one, all for `transform`'s dimensions). `noise` is the
    /// agent's rollout noise without its weight samples
    /// ([`RolloutNoise::without_weight_samples`]): `full` and `aleatoric_only` roll out each
    /// member's mean weights with its aleatoric noise (PETS), `no_aleatoric` and `mean_only`
    /// its mean weights alone.
    pub fn new(
        members: &[&'m WorldModel],
        transform: Arc<dyn ModelInput>,
        noise: RolloutNoise,
    ) -> Result<Self> {
        if members.is_empty() {
            return Err(Error::config("ensemble", "needs at least one member"));
        }
        let noise = noise.without_weight_samples();
        Ok(Self {
            members: members
                .iter()
                .map(|m| WorldDynamics::with_shared(m, Arc::clone(&transform), noise))
                .collect::<Result<_>>()?,
            particles: Vec::new(),
        })
    }

    /// Adds `offset` (original target units) to every member's predicted displacement (see
    /// [`WorldDynamics::set_output_offset`]).
    pub fn set_output_offset(&mut self, offset: &[f64]) -> Result<()> {
        self.members
            .iter_mut()
            .try_for_each(|m| m.set_output_offset(offset))
    }
}

impl DynamicsModel for EnsembleDynamics<'_> {
    fn state_dim(&self) -> usize {
        self.members[0].state_dim()
    }

    fn action_dim(&self) -> usize {
        self.members[0].action_dim()
    }

    fn begin_rollout(&mut self, num_particles: usize, rng: &mut dyn RngCore) -> Result<()> {
        let n = self.members.len();
        self.particles = (0..n)
            .map(|j| num_particles / n + usize::from(j < num_particles % n))
            .collect();
        for (member, &count) in self.members.iter_mut().zip(&self.particles) {
            if count > 0 {
                member.begin_rollout(count, rng)?;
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
        let total: usize = self.particles.iter().sum();
        if num_particles == 0 || total != num_particles || states.len() % num_particles != 0 {
            return Err(Error::config(
                "rollout",
                format!(
                    "{} rows do not split into {num_particles} particles of this ensemble's \
                     rollout (call begin_rollout first)",
                    states.len() / p.max(1)
                ),
            ));
        }
        let m = states.len() / p / num_particles;
        let mut start = 0;
        for (member, &count) in self.members.iter().zip(&self.particles) {
            if count == 0 {
                continue;
            }
            let rows = start * m..(start + count) * m;
            member.step(
                &states[rows.start * p..rows.end * p],
                &actions[rows.start * a..rows.end * a],
                count,
                &mut next[rows.start * p..rows.end * p],
                scratch,
                rng,
            )?;
            start += count;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::model::synthetic::sample;
    use crate::model::{ModelConfig, member_seed};
    use crate::plan::world::tests::synthetic_transform;

    /// Each particle's rows step exactly as its member's own mean-weight rollout would, with
    /// 7 particles over 3 members (runs of 3, 2 and 2); with aleatoric noise the members'
    /// rows spread around those means.
    #[test]
    fn each_particle_follows_one_member() -> Result<()> {
        let data = sample(300, 5);
        let mut cfg = ModelConfig::default();
        cfg.network.hidden_width = 16;
        cfg.train.max_epochs = 10;
        let models: Vec<WorldModel> = (0..3)
            .map(|k| {
                cfg.train.seed = member_seed(9, k);
                Ok(WorldModel::fit(&cfg, &data)?.0)
            })
            .collect::<Result<_>>()?;
        let refs: Vec<&WorldModel> = models.iter().collect();
        let transform: Arc<dyn ModelInput> = Arc::new(synthetic_transform());
        let (np, m, p) = (7, 4, 2);
        let states: Vec<f32> = (0..np * m * p).map(|i| (i as f32 * 0.31).sin()).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut ens = EnsembleDynamics::new(&refs, Arc::clone(&transform), RolloutNoise::MeanOnly)?;
        ens.begin_rollout(np, &mut rng)?;
        let mut next = vec![0.0f32; states.len()];
        ens.step(
            &states,
            &[],
            np,
            &mut next,
            &mut Scratch::default(),
            &mut rng,
        )?;
        let owner = [0, 0, 0, 1, 1, 2, 2];
        for (k, &j) in owner.iter().enumerate() {
            let mut one = WorldDynamics::with_shared(
                refs[j],
                Arc::clone(&transform),
                RolloutNoise::MeanOnly,
            )?;
            one.begin_rollout(1, &mut rng)?;
            let rows = k * m * p..(k + 1) * m * p;
            let mut want = vec![0.0f32; m * p];
            one.step(
                &states[rows.clone()],
                &[],
                1,
                &mut want,
                &mut Scratch::default(),
                &mut rng,
            )?;
            assert_eq!(next[rows], want[..], "particle {k}");
        }
        // The members differ, so particles of different members do too.
        assert_ne!(next[..m * p], next[3 * m * p..4 * m * p]);
        // `full` rolls out the members' aleatoric noise: the same rows, now spread.
        let mut noisy = EnsembleDynamics::new(&refs, transform, RolloutNoise::Full)?;
        noisy.begin_rollout(np, &mut rng)?;
        let mut spread = vec![0.0f32; states.len()];
        noisy.step(
            &states,
            &[],
            np,
            &mut spread,
            &mut Scratch::default(),
            &mut rng,
        )?;
        assert!(spread.iter().zip(&next).all(|(a, b)| a != b));
        // A batch that does not match the rollout's particles is refused.
        let mut short = vec![0.0f32; 2 * p];
        assert!(
            ens.step(
                &states[..2 * p],
                &[],
                2,
                &mut short,
                &mut Scratch::default(),
                &mut rng
            )
            .is_err()
        );
        assert!(
            EnsembleDynamics::new(&[], Arc::new(synthetic_transform()), RolloutNoise::Full)
                .is_err()
        );
        Ok(())
    }
}
