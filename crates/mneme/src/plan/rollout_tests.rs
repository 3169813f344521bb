//! Rollout tests: costs against a brute-force per-sequence loop, the particle block layout,
//! thread-count independence, settings validation.

use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use super::*;
use crate::Result;
use crate::env::Cost;
use crate::env::point_mass::PointMassTask;

/// x' = x + dt v, v' = v + dt g_j u (+ noise), with particle j's gain g_j = 1 + j / 2.
struct Gains {
    gains: Vec<f32>,
    sigma: f32,
}

impl DynamicsModel for Gains {
    fn state_dim(&self) -> usize {
        2
    }
    fn action_dim(&self) -> usize {
        1
    }
    fn begin_rollout(&mut self, num_particles: usize, _rng: &mut dyn RngCore) -> Result<()> {
        self.gains = (0..num_particles).map(|j| 1.0 + 0.5 * j as f32).collect();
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
            let z: f32 = if self.sigma > 0.0 {
                rng.sample(StandardNormal)
            } else {
                0.0
            };
            o[0] = s[0] + 0.05 * s[1];
            o[1] = s[1] + 0.05 * self.gains[r / m] * actions[r] + self.sigma * z;
        }
        Ok(())
    }
}

fn sequences(n: usize, h: usize, seed: u64) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n * h).map(|_| rng.random_range(-1.0..=1.0)).collect()
}

fn evaluate(settings: RolloutSettings, sigma: f32, seqs: &[f32], h: usize) -> Result<Vec<f32>> {
    let mut rollout = Rollout::new(settings)?;
    let mut model = Gains {
        gains: vec![],
        sigma,
    };
    let task = PointMassTask::default();
    let mut obj = rollout.objective(&mut model, &task, &[0.1, -0.2], &[0.5])?;
    let mut costs = vec![0.0; seqs.len() / h];
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    obj.evaluate(seqs, h, &mut costs, &mut rng)?;
    Ok(costs)
}

#[test]
fn costs_equal_a_brute_force_loop_over_sequences_and_particles() -> Result<()> {
    let (n, h, np, w) = (7, 6, 3, 2.0f32);
    let seqs = sequences(n, h, 1);
    let task = PointMassTask::default();
    for (threads, num_chunks) in [(1, 1), (2, 3), (3, 7)] {
        let settings = RolloutSettings {
            num_particles: np,
            terminal_weight: f64::from(w),
            threads,
            num_chunks,
        };
        let costs = evaluate(settings, 0.0, &seqs, h)?;
        for (i, &c) in costs.iter().enumerate() {
            let mut want = 0.0;
            for j in 0..np {
                let g = 1.0 + 0.5 * j as f32;
                let (mut x, mut v, mut sum) = (0.1f32, -0.2f32, 0.0f32);
                for &u in &seqs[i * h..(i + 1) * h] {
                    (x, v) = (x + 0.05 * v, v + 0.05 * g * u);
                    sum += task.stage_cost(&[x, v], &[u], &[0.5]);
                }
                want += sum + w * task.stage_cost(&[x, v], &[0.0], &[0.5]);
            }
            want /= np as f32;
            assert!(
                (c - want).abs() <= 1e-5 * want.abs(),
                "seq {i}: {c} vs {want}"
            );
        }
    }
    Ok(())
}

#[test]
fn stochastic_costs_do_not_depend_on_the_thread_count() -> Result<()> {
    let (h, seqs) = (10, sequences(50, 10, 2));
    let with = |threads: usize, num_chunks: usize| {
        let settings = RolloutSettings {
            num_particles: 4,
            threads,
            num_chunks,
            ..Default::default()
        };
        evaluate(settings, 0.05, &seqs, h)
    };
    let one = with(1, 4)?;
    assert_eq!(one, with(2, 4)?);
    assert_eq!(one, with(3, 4)?);
    // The chunking does define the noise streams (and is a setting for that reason).
    assert_ne!(one, with(1, 5)?);
    Ok(())
}

#[test]
fn wrong_shapes_and_settings_are_named_errors() -> Result<()> {
    let mut rollout = Rollout::new(RolloutSettings::default())?;
    let mut model = Gains {
        gains: vec![],
        sigma: 0.0,
    };
    let task = PointMassTask::default();
    assert!(
        rollout
            .objective(&mut model, &task, &[0.0], &[0.5])
            .is_err()
    );
    assert!(
        rollout
            .objective(&mut model, &task, &[0.0, f64::NAN], &[0.5])
            .is_err()
    );
    let mut obj = rollout.objective(&mut model, &task, &[0.0, 0.0], &[0.5])?;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let bad = obj.evaluate(&[0.0; 5], 2, &mut [0.0; 3], &mut rng);
    assert!(matches!(bad, Err(crate::Error::DimensionMismatch { .. })));
    let named = |s: RolloutSettings| match Rollout::new(s) {
        Err(crate::Error::InvalidConfig { field, .. }) => field,
        _ => String::new(),
    };
    let zero_particles = RolloutSettings {
        num_particles: 0,
        ..Default::default()
    };
    assert_eq!(named(zero_particles), "num_particles");
    let negative = RolloutSettings {
        terminal_weight: -1.0,
        ..Default::default()
    };
    assert_eq!(named(negative), "terminal_weight");
    Ok(())
}

#[test]
fn settings_defaults_validate_and_unknown_fields_are_rejected() -> Result<()> {
    let d = IcemSettings::default();
    d.validate()?;
    assert_eq!(
        (d.population_size, d.num_elites, d.num_iterations),
        (100, 10, 3)
    );
    assert_eq!((d.horizon, d.num_kept()), (30, 3));
    assert_eq!(
        (0..3).map(|i| d.population_at(i)).collect::<Vec<_>>(),
        [100, 80, 64]
    );
    let mpc: MpcSettings = toml::from_str(
        "[planner.icem]\nhorizon = 12\nexecute = \"mean\"\n[rollout]\nnum_particles = 2\n",
    )
    .map_err(|e| crate::Error::config("toml", e.to_string()))?;
    let PlannerSettings::Icem(ref icem) = mpc.planner else {
        panic!("expected icem, got {:?}", mpc.planner);
    };
    assert_eq!((icem.horizon, icem.execute), (12, Execute::Mean));
    assert_eq!(icem.population_size, 100);
    assert_eq!(mpc.rollout.num_particles, 2);
    let cem: MpcSettings = toml::from_str("[planner.cem]\npopulation_size = 30\n")
        .map_err(|e| crate::Error::config("toml", e.to_string()))?;
    let planner = cem
        .planner
        .build(ActionBounds::new(vec![-1.0], vec![1.0])?)?;
    assert_eq!(planner.budget(), 90);
    assert_eq!(CemSettings::default().to_icem().population_size * 3, 243);
    assert!(toml::from_str::<CemSettings>("colored_noise_exponent = 2.0").is_err());
    assert!(toml::from_str::<IcemSettings>("populaton_size = 5").is_err());
    assert!(toml::from_str::<RolloutSettings>("particles = 5").is_err());
    let field = |s: IcemSettings| match s.validate() {
        Err(crate::Error::InvalidConfig { field, .. }) => field,
        _ => String::new(),
    };
    let cases = [
        (
            "num_elites",
            IcemSettings {
                num_elites: 101,
                ..d.clone()
            },
        ),
        (
            "alpha",
            IcemSettings {
                alpha: 1.0,
                ..d.clone()
            },
        ),
        (
            "keep_elite_frac",
            IcemSettings {
                keep_elite_frac: 1.5,
                ..d.clone()
            },
        ),
        (
            "population_decay_factor",
            IcemSettings {
                population_decay_factor: 0.5,
                ..d.clone()
            },
        ),
        (
            "colored_noise_exponent",
            IcemSettings {
                colored_noise_exponent: -1.0,
                ..d.clone()
            },
        ),
        (
            "init_std_frac",
            IcemSettings {
                init_std_frac: 0.0,
                ..d.clone()
            },
        ),
        (
            "horizon",
            IcemSettings {
                horizon: 0,
                ..d.clone()
            },
        ),
    ];
    for (name, s) in cases {
        assert_eq!(field(s), name);
    }
    Ok(())
}

/// Fails on rows whose first action is above 0.5, on every chunk that has one.
struct Picky;

impl DynamicsModel for Picky {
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
        _np: usize,
        next: &mut [f32],
        _scratch: &mut Scratch,
        _rng: &mut dyn RngCore,
    ) -> Result<()> {
        if actions.iter().any(|&u| u > 0.5) {
            return Err(crate::Error::non_finite("picky model"));
        }
        next.copy_from_slice(states);
        Ok(())
    }
}

#[test]
fn model_errors_surface_once_and_do_not_leak_into_the_next_call() -> Result<()> {
    let settings = RolloutSettings {
        threads: 2,
        num_chunks: 2,
        ..Default::default()
    };
    let mut rollout = Rollout::new(settings)?;
    let task = PointMassTask::default();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut model = Picky;
    let mut obj = rollout.objective(&mut model, &task, &[0.0, 0.0], &[0.5])?;
    let mut costs = [0.0f32; 4];
    // Both chunks (sequences 0-1 and 2-3) fail.
    let bad = [0.9, 0.0, 0.9, 0.9];
    assert!(obj.evaluate(&bad, 1, &mut costs, &mut rng).is_err());
    obj.evaluate(&[0.1; 4], 1, &mut costs, &mut rng)?;
    assert!(costs.iter().all(|c| c.is_finite()));
    Ok(())
}
