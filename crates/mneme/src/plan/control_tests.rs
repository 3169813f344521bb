//! Control tests: oracle and particle-model MPC on the point mass, planners compared at an equal
//! budget, thread-count independence, diverging models.

use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use super::*;
use crate::Result;
use crate::env::point_mass::{PointMass, PointMassParams, PointMassTask};
use crate::env::{Cost, Env, Task};

fn bounds(a: usize) -> Result<ActionBounds> {
    ActionBounds::new(vec![-1.0; a], vec![1.0; a])
}

/// A point-mass-like model with a per-particle force gain (drawn per rollout) and aleatoric
/// velocity noise: exercises particles and the per-chunk random streams.
struct NoisyPointMass {
    gains: Vec<f32>,
    sigma: f32,
}

impl DynamicsModel for NoisyPointMass {
    fn state_dim(&self) -> usize {
        2
    }
    fn action_dim(&self) -> usize {
        1
    }
    fn begin_rollout(&mut self, num_particles: usize, rng: &mut dyn RngCore) -> Result<()> {
        self.gains.clear();
        for _ in 0..num_particles {
            let z: f32 = rng.sample(StandardNormal);
            self.gains.push(1.0 + 0.1 * z);
        }
        Ok(())
    }
    fn step(
        &self,
        states: &[f32],
        actions: &[f32],
        num_particles: usize,
        next: &mut [f32],
        _scratch: &mut Scratch,
        rng: &mut dyn RngCore,
    ) -> Result<()> {
        let m = actions.len() / num_particles;
        for (r, (s, o)) in states.chunks(2).zip(next.chunks_mut(2)).enumerate() {
            let z: f32 = rng.sample(StandardNormal);
            o[0] = s[0] + 0.05 * s[1];
            o[1] = s[1] + 0.05 * self.gains[r / m] * actions[r] + self.sigma * z;
        }
        Ok(())
    }
}

/// Runs one point-mass episode from x = 0 towards `goal`; returns the final distance and the
/// summed true stage cost.
fn episode(
    settings: &MpcSettings,
    model: &mut (dyn DynamicsModel + Sync),
    goal: f64,
    steps: usize,
    seed: u64,
) -> Result<(f64, f64)> {
    let mut env = PointMass::new(PointMassParams::default())?;
    let task = PointMassTask::default();
    let mut mpc = Mpc::new(settings, env.spec())?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    env.reset(&mut rng);
    mpc.reset();
    let mut total = 0.0;
    for _ in 0..steps {
        let state = env.state().to_vec();
        let u = mpc.act(model, &task, &state, &[goal], &mut rng)?.to_vec();
        let s = env.step(&u)?;
        let f = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<_>>();
        total += f64::from(task.stage_cost(&f(&s), &f(&u), &[goal as f32]));
    }
    Ok((task.distance(env.state(), &[goal]), total))
}

fn oracle() -> Result<Oracle<PointMass>> {
    Ok(Oracle::new(PointMass::new(PointMassParams::default())?))
}

fn with_planner(planner: PlannerSettings) -> MpcSettings {
    MpcSettings {
        planner,
        rollout: RolloutSettings {
            num_particles: 1,
            ..Default::default()
        },
    }
}

#[test]
fn oracle_mpc_reaches_point_mass_goals() -> Result<()> {
    // 80 steps = 4 s; a 1 m move at 1 m/s^2 takes 2 s bang-bang, so every goal in [-1, 1] is
    // reachable with time to settle inside the 2 cm success radius.
    let settings = with_planner(PlannerSettings::default());
    let task = PointMassTask::default();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for seed in 0..4 {
        let goal = task.sample_goal(&mut rng)[0];
        let (dist, _) = episode(&settings, &mut oracle()?, goal, 80, seed)?;
        assert!(
            dist <= task.success_radius,
            "goal {goal}: final distance {dist}"
        );
    }
    Ok(())
}

#[test]
fn icem_controls_the_point_mass_better_than_cem_and_random_shooting() -> Result<()> {
    // A small budget (population 20, 2 elites: 20 + 16 + 13 = 49 sequences per step) is
    // where sample efficiency shows; at the default budget the 1-D point mass is easy for all.
    // Score: summed true stage cost over 3 s plus 100 x final distance, over 4 seeded goals.
    // Measured on three goal sets: iCEM/CEM 0.84-0.90, iCEM/RS 0.49-0.64; asserted with margin.
    let icem = IcemSettings {
        population_size: 20,
        num_elites: 2,
        ..Default::default()
    };
    let budget = Icem::new(icem.clone(), bounds(1)?)?.budget();
    assert_eq!(budget, 20 + 16 + 13);
    let planners = [
        PlannerSettings::Icem(icem),
        PlannerSettings::Icem(IcemSettings::plain_cem(budget / 3, 2, 3)),
        PlannerSettings::RandomShooting(RandomShootingSettings {
            population_size: budget,
            horizon: 30,
        }),
    ];
    let mut rng = ChaCha8Rng::seed_from_u64(100);
    let task = PointMassTask::default();
    let goals: Vec<f64> = (0..4).map(|_| task.sample_goal(&mut rng)[0]).collect();
    let mut totals = [0.0; 3];
    for (total, planner) in totals.iter_mut().zip(planners) {
        for (seed, &goal) in goals.iter().enumerate() {
            let settings = with_planner(planner.clone());
            let (dist, cost) = episode(&settings, &mut oracle()?, goal, 60, seed as u64)?;
            *total += cost + 100.0 * dist;
        }
    }
    assert!(totals[0] < 0.95 * totals[1], "icem vs cem: {totals:?}");
    assert!(
        totals[0] < 0.8 * totals[2],
        "icem vs random shooting: {totals:?}"
    );
    Ok(())
}

#[test]
fn same_seed_same_actions_with_one_and_two_threads() -> Result<()> {
    let run = |threads: usize| -> Result<Vec<f32>> {
        let settings = MpcSettings {
            rollout: RolloutSettings {
                threads,
                num_particles: 3,
                ..Default::default()
            },
            ..Default::default()
        };
        let mut model = NoisyPointMass {
            gains: vec![],
            sigma: 0.01,
        };
        let mut mpc = Mpc::new(
            &settings,
            PointMass::new(PointMassParams::default())?.spec(),
        )?;
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let task = PointMassTask::default();
        let mut state = vec![0.0, 0.0];
        let mut actions = Vec::new();
        for _ in 0..5 {
            let u = mpc.act(&mut model, &task, &state, &[0.7], &mut rng)?[0];
            actions.push(u as f32);
            actions.extend_from_slice(mpc.planner().sequence());
            state[1] += 0.05 * u;
            state[0] += 0.05 * state[1];
        }
        Ok(actions)
    };
    let one = run(1)?;
    assert_eq!(one, run(2)?);
    assert_eq!(one, run(3)?);
    Ok(())
}

#[test]
fn a_model_that_diverges_is_never_followed() -> Result<()> {
    // A model whose next state is NaN whenever the action exceeds 0.3 (and stays NaN): the goal
    // at +1 pulls towards large actions, but every executed and planned action stays <= 0.3.
    struct Diverging(Oracle<PointMass>);
    impl DynamicsModel for Diverging {
        fn state_dim(&self) -> usize {
            2
        }
        fn action_dim(&self) -> usize {
            1
        }
        fn step(
            &self,
            states: &[f32],
            actions: &[f32],
            np: usize,
            next: &mut [f32],
            scratch: &mut Scratch,
            rng: &mut dyn RngCore,
        ) -> Result<()> {
            self.0.step(states, actions, np, next, scratch, rng)?;
            for (o, &u) in next.chunks_mut(2).zip(actions) {
                if u > 0.3 {
                    o[0] = f32::NAN;
                }
            }
            Ok(())
        }
    }
    let settings = with_planner(PlannerSettings::default());
    let mut mpc = Mpc::new(
        &settings,
        PointMass::new(PointMassParams::default())?.spec(),
    )?;
    let mut model = Diverging(oracle()?);
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let task = PointMassTask::default();
    for _ in 0..10 {
        let u = mpc.act(&mut model, &task, &[0.0, 0.0], &[1.0], &mut rng)?[0];
        assert!(u <= 0.3, "executed {u}");
        assert!(mpc.planner().sequence().iter().all(|&v| v <= 0.3));
        assert!(mpc.planner().cost().is_finite() && mpc.planner().cost() < NON_FINITE_COST);
    }
    Ok(())
}

#[test]
fn mpc_with_an_uncertain_particle_model_still_reaches_the_goal() -> Result<()> {
    // Five particles whose force gains differ by ~10% and velocity noise of 1 cm/s per step: the
    // planner averages over them and the true point mass still ends inside the 2 cm success
    // radius (measured 4-6 mm for these seeds).
    let settings = MpcSettings {
        rollout: RolloutSettings {
            num_particles: 5,
            ..Default::default()
        },
        ..Default::default()
    };
    for (seed, goal) in [(0, 0.7), (1, -0.5)] {
        let mut model = NoisyPointMass {
            gains: vec![],
            sigma: 0.01,
        };
        let (dist, _) = episode(&settings, &mut model, goal, 80, seed)?;
        assert!(dist <= 0.02, "goal {goal}: final distance {dist}");
    }
    Ok(())
}

/// The world model (posterior weight samples per particle, aleatoric noise from the per-chunk
/// streams) gives the same actions for the same seed with 1, 2 and 3 threads.
#[test]
fn world_model_mpc_same_seed_same_actions_with_one_and_two_threads() -> Result<()> {
    use crate::env::InputTransform;
    use crate::env::arm::reach::{ReachConfig, ReachingTask};
    use crate::env::arm::{Arm3, ArmConfig};
    use crate::model::{Dataset, ModelConfig, WorldModel};
    use crate::plan::{RolloutNoise, WorldDynamics};

    let mut arm = Arm3::new(ArmConfig::default())?;
    let transform = InputTransform::new(arm.spec());
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let (mut xs, mut ys) = (Vec::new(), Vec::new());
    let mut x = vec![0.0f32; transform.input_dim()];
    let mut state = arm.reset(&mut rng);
    for _ in 0..300 {
        let u: Vec<f64> = (0..3).map(|_| rng.random_range(-1.0..1.0)).collect();
        let s32: Vec<f32> = state.iter().map(|&v| v as f32).collect();
        let u32: Vec<f32> = u.iter().map(|&v| v as f32).collect();
        transform.apply(&s32, &u32, &mut x);
        let next = arm.step(&u)?;
        xs.extend(x.iter().map(|&v| f64::from(v)));
        ys.extend(next.iter().zip(&state).map(|(a, b)| a - b));
        state = next;
    }
    let mut cfg = ModelConfig::default();
    cfg.network.hidden_width = 20; // not a multiple of the kernel's column block
    cfg.train.max_epochs = 3;
    let (model, _) = WorldModel::fit(&cfg, &Dataset::new(xs, ys, transform.input_dim(), 6)?)?;
    let task = ReachingTask::new(ReachConfig::default(), arm.params())?;
    let run = |threads: usize| -> Result<Vec<f32>> {
        let settings = MpcSettings {
            planner: PlannerSettings::Icem(IcemSettings {
                population_size: 30,
                horizon: 8,
                ..Default::default()
            }),
            rollout: RolloutSettings {
                threads,
                num_particles: 3,
                ..Default::default()
            },
        };
        let mut dynamics = WorldDynamics::new(&model, transform.clone(), RolloutNoise::Full)?;
        let mut env = Arm3::new(ArmConfig::default())?;
        let mut mpc = Mpc::new(&settings, env.spec())?;
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let goal = task.sample_goal(&mut rng);
        env.reset(&mut rng);
        mpc.reset();
        let mut actions = Vec::new();
        for _ in 0..4 {
            let s = env.state().to_vec();
            let u = mpc.act(&mut dynamics, &task, &s, &goal, &mut rng)?.to_vec();
            actions.extend(u.iter().map(|&v| v as f32));
            actions.extend_from_slice(mpc.planner().sequence());
            env.step(&u)?;
        }
        Ok(actions)
    };
    let one = run(1)?;
    assert!(one.iter().all(|v| v.is_finite()));
    assert_eq!(one, run(2)?);
    assert_eq!(one, run(3)?);
    Ok(())
}
