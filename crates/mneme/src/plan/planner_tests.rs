//! Planner tests on known objectives: quadratics against the baselines, NaN costs.
//! thread counts, and oracle MPC on the point mass.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::Result;

fn bounds(a: usize) -> Result<ActionBounds> {
    ActionBounds::new(vec![-1.0; a], vec![1.0; a])
}

/// A smooth target sequence inside the bounds, horizon h, a components.
fn target(h: usize, a: usize) -> Vec<f32> {
    (0..h * a)
        .map(|k| 0.8 * ((k / a) as f32 * 0.3 + (k % a) as f32).sin())
        .collect()
}

fn quadratic(h: usize, a: usize) -> impl FnMut(&[f32]) -> f32 {
    let t = target(h, a);
    move |s: &[f32]| s.iter().zip(&t).map(|(u, v)| (u - v).powi(2)).sum()
}

/// Mean over seeds of the cost a planner reaches in one (cold) planning call.
fn one_shot(planner: &mut dyn Planner, h: usize, a: usize, seeds: u64) -> Result<f32> {
    let mut total = 0.0;
    for seed in 0..seeds {
        planner.reset();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut obj = FnObjective(quadratic(h, a));
        planner.plan(&mut obj, &mut rng)?;
        total += quadratic(h, a)(planner.sequence());
    }
    Ok(total / seeds as f32)
}

#[test]
fn icem_minimises_a_quadratic_better_than_cem_and_random_shooting() -> Result<()> {
    let (h, a) = (15, 2);
    let icem = IcemSettings {
        horizon: h,
        ..Default::default()
    };
    let budget = Icem::new(icem.clone(), bounds(a)?)?.budget();
    assert_eq!(budget, 100 + 80 + 64);
    let cem = IcemSettings {
        horizon: h,
        ..IcemSettings::plain_cem(budget / 3, 10, 3)
    };
    let rs = RandomShootingSettings {
        population_size: budget,
        horizon: h,
    };
    let c_icem = one_shot(&mut Icem::new(icem, bounds(a)?)?, h, a, 10)?;
    let c_cem = one_shot(&mut Icem::new(cem, bounds(a)?)?, h, a, 10)?;
    let c_rs = one_shot(&mut RandomShooting::new(rs, bounds(a)?)?, h, a, 10)?;
    eprintln!("quadratic one-shot: icem {c_icem} cem {c_cem} rs {c_rs}");
    assert!(c_icem < 0.8 * c_cem, "icem {c_icem} vs cem {c_cem}");
    assert!(c_cem < c_rs, "cem {c_cem} vs rs {c_rs}");
    Ok(())
}

#[test]
fn icem_reaches_stated_tolerances_on_quadratics() -> Result<()> {
    // Constant target (0.5, -0.3) over H = 15, a = 2: a 30-dimensional quadratic whose optimum
    // is smooth, as the brown-noise prior assumes. CEM-type methods shrink their std
    // geometrically, so 12 iterations reach an RMS error of about 0.07 (measured, seed 0) rather
    // than machine precision; 0.1 is the stated tolerance, and the start (the midpoint) is at 0.41.
    let f = |s: &[f32]| -> f32 {
        s.chunks(2)
            .map(|u| (u[0] - 0.5).powi(2) + (u[1] + 0.3).powi(2))
            .sum()
    };
    let settings = IcemSettings {
        horizon: 15,
        num_iterations: 12,
        ..Default::default()
    };
    let mut planner = Icem::new(settings, bounds(2)?)?;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    planner.plan(&mut FnObjective(f), &mut rng)?;
    let rms = (f(planner.sequence()) / 30.0).sqrt();
    assert!(rms < 0.1, "rms {rms}");
    // In two dimensions (H = 1) the same iterations pin the optimum to 1e-2 per component.
    let settings = IcemSettings {
        horizon: 1,
        num_iterations: 12,
        ..Default::default()
    };
    let mut planner = Icem::new(settings, bounds(2)?)?;
    planner.plan(&mut FnObjective(f), &mut rng)?;
    let u = planner.sequence();
    assert!(
        (u[0] - 0.5).abs() < 1e-2 && (u[1] + 0.3).abs() < 1e-2,
        "{u:?}"
    );
    Ok(())
}

#[test]
fn a_sequence_whose_cost_is_nan_is_never_chosen() -> Result<()> {
    // The unconstrained optimum (every action 0.5) lies where the objective is NaN (first
    // action above 0.2) or +inf / -inf (other regions): the planner must stay where it is finite.
    let f = |s: &[f32]| -> f32 {
        if s[0] > 0.2 {
            f32::NAN
        } else if s[0] < -0.9 {
            f32::NEG_INFINITY
        } else {
            s.iter().map(|u| (u - 0.5).powi(2)).sum()
        }
    };
    for execute in [Execute::Best, Execute::Mean] {
        let settings = IcemSettings {
            horizon: 5,
            execute,
            ..Default::default()
        };
        let mut planner = Icem::new(settings, bounds(1)?)?;
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..20 {
            let u = planner.plan(&mut FnObjective(f), &mut rng)?[0];
            assert!((-0.9..=0.2).contains(&u), "{execute:?}: chose {u}");
            if execute == Execute::Best {
                assert!(planner.cost().is_finite() && planner.cost() < NON_FINITE_COST);
                assert!(
                    (u - 0.2).abs() < 0.1,
                    "best should press against 0.2, got {u}"
                );
            }
        }
    }
    let mut rs = RandomShooting::new(
        RandomShootingSettings {
            population_size: 50,
            horizon: 5,
        },
        bounds(1)?,
    )?;
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for _ in 0..20 {
        let u = rs.plan(&mut FnObjective(f), &mut rng)?[0];
        assert!((-0.9..=0.2).contains(&u), "random shooting chose {u}");
    }
    // All-NaN: the planner still returns an in-bounds action and reports the penalty.
    let mut planner = Icem::new(IcemSettings::default(), bounds(1)?)?;
    let u = planner.plan(&mut FnObjective(|_: &[f32]| f32::NAN), &mut rng)?[0];
    assert!((-1.0..=1.0).contains(&u));
    assert_eq!(planner.cost(), NON_FINITE_COST);
    Ok(())
}
