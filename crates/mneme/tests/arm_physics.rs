//! Physical invariants of the simulated arm: energy, power balance, symmetries, momentum,
//! polarity, input validation, and the PD baseline's calibration.

use mneme::Error;
use mneme::env::arm::dynamics::ArmDynamics;
use mneme::env::arm::pd::{JacobianPd, evaluate};
use mneme::env::arm::reach::{ReachConfig, ReachingTask};
use mneme::env::arm::{ActuatorNoise, Arm3, ArmConfig, ArmParams, Variant};
use mneme::env::{Env, Simulator, Task};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

type R = anyhow::Result<()>;

fn arm_with(params: ArmParams, variant: Variant) -> anyhow::Result<Arm3> {
    Ok(Arm3::new(ArmConfig {
        params,
        variant,
        ..Default::default()
    })?)
}

fn random_actions(rng: &mut ChaCha8Rng, n: usize) -> Vec<[f64; 3]> {
    (0..n)
        .map(|_| std::array::from_fn(|_| rng.random_range(-1.0..=1.0)))
        .collect()
}

#[test]
fn energy_is_conserved_without_damping_or_torque() -> R {
    let params = ArmParams {
        damping: [0.0; 3],
        ..Default::default()
    };
    let arm = arm_with(params, Variant::E1)?;
    let dynamics = arm.dynamics();
    let mut state = vec![0.3, 0.8, -0.5, 2.0, -3.0, 4.0];
    let (q, qd) = split(&state);
    let e0 = dynamics.energy(&q, &qd);
    let mut worst: f64 = 0.0;
    for _ in 0..1000 {
        // 10 s at the default dt
        let mut next = vec![0.0; 6];
        arm.transition(&state, &[0.0; 3], &mut next)?;
        state = next;
        let (q, qd) = split(&state);
        worst = worst.max((dynamics.energy(&q, &qd) - e0).abs() / e0);
    }
    println!("relative energy drift over 10 s: {worst:.3e}");
    assert!(worst < 1e-6, "relative energy drift {worst:e}");
    Ok(())
}

#[test]
fn energy_change_equals_the_work_of_torques_and_damping() -> R {
    let arm = Arm3::new(ArmConfig::default())?;
    let dynamics: &ArmDynamics = arm.dynamics();
    let p = arm.params();
    let h = p.dt / p.substeps as f64;
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (mut q, mut qd) = ([0.1, 0.5, 0.9], [0.0; 3]);
    let e0 = dynamics.energy(&q, &qd);
    let (mut work, mut abs_work) = (0.0, 0.0);
    for u in random_actions(&mut rng, 200) {
        let tau = arm.torques(&u)?;
        for _ in 0..p.substeps {
            // Simpson's rule on the power over each sub-step, midpoint from a half step.
            let mid = dynamics.rk4((q, qd), &tau, h / 2.0, 1);
            let end = dynamics.rk4((q, qd), &tau, h, 1);
            let dw = h / 6.0
                * (dynamics.power(&qd, &tau)
                    + 4.0 * dynamics.power(&mid.1, &tau)
                    + dynamics.power(&end.1, &tau));
            work += dw;
            abs_work += dw.abs();
            (q, qd) = end;
        }
    }
    let de = dynamics.energy(&q, &qd) - e0;
    println!("dE = {de:.6} J, work = {work:.6} J, |work| summed = {abs_work:.3} J");
    assert!(
        (de - work).abs() < 1e-6 * abs_work,
        "dE {de} vs work {work}"
    );
    Ok(())
}

#[test]
fn mass_matrix_is_spd_and_independent_of_the_base_angle() -> R {
    let arm = Arm3::new(ArmConfig::default())?;
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for _ in 0..200 {
        let q: [f64; 3] = std::array::from_fn(|_| rng.random_range(-4.0..4.0));
        let m = arm.dynamics().mass_matrix(&q);
        for i in 0..3 {
            for j in 0..3 {
                assert_eq!(m[i][j], m[j][i], "symmetric");
            }
        }
        // Sylvester's criterion: all leading principal minors positive.
        let d1 = m[0][0];
        let d2 = m[0][0] * m[1][1] - m[0][1] * m[1][0];
        let d3 = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
        assert!(
            d1 > 0.0 && d2 > 0.0 && d3 > 0.0,
            "{q:?}: minors {d1} {d2} {d3}"
        );
        let shifted = arm.dynamics().mass_matrix(&[q[0] + 1.234, q[1], q[2]]);
        for i in 0..3 {
            for j in 0..3 {
                assert!((shifted[i][j] - m[i][j]).abs() < 1e-12);
            }
        }
    }
    Ok(())
}

fn split(s: &[f64]) -> ([f64; 3], [f64; 3]) {
    (
        std::array::from_fn(|i| s[i]),
        std::array::from_fn(|i| s[3 + i]),
    )
}

fn simulate(arm: &Arm3, start: &[f64], actions: &[[f64; 3]]) -> anyhow::Result<Vec<Vec<f64>>> {
    let mut states = vec![start.to_vec()];
    for u in actions {
        let mut next = vec![0.0; 6];
        arm.transition(&states[states.len() - 1], u, &mut next)?;
        states.push(next);
    }
    Ok(states)
}

#[test]
fn rotating_the_base_rotates_the_trajectory() -> R {
    let arm = Arm3::new(ArmConfig::default())?;
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let actions = random_actions(&mut rng, 100);
    let c = 0.9;
    let a = simulate(&arm, &[0.2, 0.7, -0.4, 0.3, 0.0, -1.0], &actions)?;
    let b = simulate(&arm, &[0.2 + c, 0.7, -0.4, 0.3, 0.0, -1.0], &actions)?;
    for (sa, sb) in a.iter().zip(&b) {
        assert!((sb[0] - sa[0] - c).abs() < 1e-9);
        for i in 1..6 {
            assert!((sb[i] - sa[i]).abs() < 1e-9);
        }
        let (pa, pb) = (arm.end_effector(sa), arm.end_effector(sb));
        let rotated = [
            c.cos() * pa[0] - c.sin() * pa[1],
            c.sin() * pa[0] + c.cos() * pa[1],
        ];
        assert!((rotated[0] - pb[0]).abs() < 1e-9 && (rotated[1] - pb[1]).abs() < 1e-9);
    }
    Ok(())
}

#[test]
fn mirrored_state_and_torque_mirror_the_trajectory() -> R {
    let arm = Arm3::new(ArmConfig::default())?;
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let actions = random_actions(&mut rng, 100);
    let mirrored: Vec<[f64; 3]> = actions.iter().map(|u| u.map(|x| -x)).collect();
    let start = [0.2, 0.7, -0.4, 0.3, 0.5, -1.0];
    let a = simulate(&arm, &start, &actions)?;
    let b = simulate(&arm, &start.map(|x| -x), &mirrored)?;
    for (sa, sb) in a.iter().zip(&b) {
        for i in 0..6 {
            assert!((sa[i] + sb[i]).abs() < 1e-12, "{sa:?} vs {sb:?}");
        }
    }
    Ok(())
}

/// RK4 does not conserve the (non-linear) momentum invariant exactly, so the test checks that
/// its drift is small at the default step and shrinks at the fourth order of the step size.
#[test]
fn base_momentum_is_conserved_without_base_torque_or_damping() -> R {
    let drift = |substeps: usize| -> anyhow::Result<(f64, f64)> {
        let params = ArmParams {
            damping: [0.0, 0.2, 0.1],
            substeps,
            ..Default::default()
        };
        let arm = arm_with(params, Variant::E1)?;
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let actions: Vec<[f64; 3]> = random_actions(&mut rng, 200)
            .into_iter()
            .map(|u| [0.0, u[1], u[2]])
            .collect();
        let states = simulate(&arm, &[0.0, 0.5, 0.5, 1.0, -1.0, 0.5], &actions)?;
        // Not vacuous: the joints did move a lot.
        assert!((states[200][1] - states[0][1]).abs() > 0.1);
        let momentum = |s: &Vec<f64>| {
            let (q, qd) = split(s);
            arm.dynamics().base_momentum(&q, &qd)
        };
        let l0 = momentum(&states[0]);
        let worst = states
            .iter()
            .map(|s| (momentum(s) - l0).abs())
            .fold(0.0, f64::max);
        Ok((worst, l0.abs()))
    };
    let (coarse, l0) = drift(4)?;
    let (fine, _) = drift(8)?;
    println!("momentum drift over 2 s: {coarse:.3e} (4 sub-steps), {fine:.3e} (8), |L0| = {l0:.3}");
    assert!(coarse < 1e-6 * l0, "momentum drift {coarse:e} vs |L0| {l0}");
    assert!(
        fine < coarse / 8.0,
        "drift {coarse:e} -> {fine:e} is not fourth order"
    );
    Ok(())
}

#[test]
fn a_variant_equals_identity_actuation_with_flipped_actions_exactly() -> R {
    let e1 = Arm3::new(ArmConfig::default())?;
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let actions = random_actions(&mut rng, 100);
    for variant in Variant::ALL {
        let arm = arm_with(ArmParams::default(), variant)?;
        let signs = variant.signs();
        let flipped: Vec<[f64; 3]> = actions
            .iter()
            .map(|u| std::array::from_fn(|i| signs[i] * u[i]))
            .collect();
        let start = [0.1, 0.2, 0.3, 0.0, 0.0, 0.0];
        assert_eq!(
            simulate(&arm, &start, &actions)?,
            simulate(&e1, &start, &flipped)?,
            "{variant}"
        );
    }
    // And the variants really differ from each other.
    let e2 = arm_with(ArmParams::default(), Variant::E2)?;
    let start = [0.1, 0.2, 0.3, 0.0, 0.0, 0.0];
    assert_ne!(
        simulate(&e1, &start, &actions)?,
        simulate(&e2, &start, &actions)?
    );
    Ok(())
}

#[test]
fn actions_are_clipped_and_non_finite_actions_rejected() -> R {
    let arm = Arm3::new(ArmConfig::default())?;
    let s = arm.state().to_vec();
    let (mut a, mut b) = (vec![0.0; 6], vec![0.0; 6]);
    arm.transition(&s, &[3.0, -7.0, 0.5], &mut a)?;
    arm.transition(&s, &[1.0, -1.0, 0.5], &mut b)?;
    assert_eq!(a, b);
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let err = arm.transition(&s, &[0.0, bad, 0.0], &mut a);
        assert!(matches!(err, Err(Error::NonFinite { .. })), "{err:?}");
    }
    assert!(matches!(
        arm.transition(&s, &[0.0, 0.0], &mut a),
        Err(Error::DimensionMismatch { .. })
    ));
    Ok(())
}

#[test]
fn invalid_parameters_are_named() {
    let cases: Vec<(ArmConfig, &str)> = vec![
        (
            ArmConfig {
                params: ArmParams {
                    link_lengths: [0.4, 0.0, 0.2],
                    ..Default::default()
                },
                ..Default::default()
            },
            "arm.link_lengths[1]",
        ),
        (
            ArmConfig {
                params: ArmParams {
                    link_masses: [1.0, -0.8, 0.5],
                    ..Default::default()
                },
                ..Default::default()
            },
            "arm.link_masses[1]",
        ),
        (
            ArmConfig {
                params: ArmParams {
                    damping: [f64::NAN, 0.2, 0.1],
                    ..Default::default()
                },
                ..Default::default()
            },
            "arm.damping[0]",
        ),
        (
            ArmConfig {
                params: ArmParams {
                    com_offsets: [0.2, 0.15, 0.5],
                    ..Default::default()
                },
                ..Default::default()
            },
            "arm.com_offsets[2]",
        ),
        (
            ArmConfig {
                params: ArmParams {
                    substeps: 0,
                    ..Default::default()
                },
                ..Default::default()
            },
            "arm.substeps",
        ),
        (
            ArmConfig {
                payload_mass: f64::INFINITY,
                ..Default::default()
            },
            "arm.payload_mass",
        ),
        (
            ArmConfig {
                actuator_noise: ActuatorNoise {
                    floor: 0.02,
                    gain: -0.1,
                },
                ..Default::default()
            },
            "arm.actuator_noise.gain",
        ),
    ];
    for (config, field) in cases {
        match Arm3::new(config) {
            Err(Error::InvalidConfig { field: f, .. }) => assert_eq!(f, field),
            other => panic!("{field}: expected InvalidConfig, got {other:?}"),
        }
    }
}

#[test]
fn payload_moves_the_last_link_centre_of_mass_outwards() -> R {
    let arm = Arm3::new(ArmConfig {
        payload_mass: 0.5,
        damping_scale: 2.0,
        ..Default::default()
    })?;
    let p = arm.params();
    assert!((p.link_masses[2] - 1.0).abs() < 1e-15);
    assert!((p.com_offsets[2] - 0.15).abs() < 1e-15); // (0.5 * 0.1 + 0.5 * 0.2) / 1.0
    // Rod about its new COM plus the point mass: 0.5*0.04/12 + 0.5*0.05^2 + 0.5*0.05^2.
    let expected = 0.5 * 0.04 / 12.0 + 2.0 * 0.5 * 0.0025;
    assert!((p.link_inertias[2] - expected).abs() < 1e-15);
    assert_eq!(p.damping, [0.6, 0.4, 0.2]);
    Ok(())
}

/// The calibration the torque limits were chosen by: the Jacobian-transpose PD baseline reaches
/// at least 95% of 200 seeded targets within 0.8 s (it knows the actuation, so every variant
/// gives the same figure; two are checked).
#[test]
fn pd_baseline_reaches_95_percent_of_targets_within_0_8_s() -> R {
    for variant in [Variant::E1, Variant::E2] {
        let mut arm = arm_with(ArmParams::default(), variant)?;
        let task = ReachingTask::new(ReachConfig::default(), arm.params())?;
        let report = evaluate(
            &mut arm,
            &task,
            &JacobianPd::default(),
            200,
            0.8,
            0,
            &mut || (),
        )?;
        println!("{variant}: {report:?}");
        assert!(report.success_rate >= 0.95, "{variant}: {report:?}");
        // The targets were not trivially close: the arm had to move.
        assert!(report.median_time_s.is_some_and(|t| t > 0.1));
    }
    // With the polarity wrong, the same controller fails: the switch matters.
    let mut e2 = arm_with(ArmParams::default(), Variant::E2)?;
    let task = ReachingTask::new(ReachConfig::default(), e2.params())?;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let e1 = Arm3::new(ArmConfig::default())?;
    let mut reached = 0;
    for _ in 0..50 {
        let goal = task.sample_goal(&mut rng);
        let mut s = e2.reset(&mut rng);
        for _ in 0..80 {
            s = e2.step(&JacobianPd::default().action(&e1, &s, &goal))?;
            if task.is_success(&s, &goal) {
                reached += 1;
                break;
            }
        }
    }
    assert!(reached < 25, "a mismatched controller reached {reached}/50");
    Ok(())
}

/// Actuator noise: none (the default) gives `step == transition` bitwise; the motor level's spread of the joint
/// rates after one step grows with |u| as (floor + gain |u|)^2 (6^2 = 36 from u = 0 to |u| = 1:
/// the noise enters linearly through M^-1 over one 10 ms period); a seed fixes it.
#[test]
fn actuator_noise_is_signal_dependent_and_seeded() -> R {
    let quiet = Arm3::new(ArmConfig::default())?;
    let mut env = quiet.clone();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let s0 = env.reset(&mut rng);
    let mut expected = vec![0.0; 6];
    quiet.transition(&s0, &[0.4, -0.7, 0.2], &mut expected)?;
    assert_eq!(env.step(&[0.4, -0.7, 0.2])?, expected);

    let noisy = Arm3::new(ArmConfig {
        actuator_noise: ActuatorNoise::MOTOR,
        ..Default::default()
    })?;
    let start = [0.1, 0.8, 0.8, 0.5, -0.5, 1.0];
    let spread = |u: f64| -> anyhow::Result<f64> {
        let mut env = noisy.clone();
        env.reset(&mut ChaCha8Rng::seed_from_u64(7));
        let mut mean = vec![0.0; 6];
        noisy.transition(&start, &[u, u, -u], &mut mean)?;
        let n = 4000;
        let mut total = 0.0;
        for _ in 0..n {
            env.set_state(&start)?;
            let next = env.step(&[u, u, -u])?;
            total += (3..6).map(|i| (next[i] - mean[i]).powi(2)).sum::<f64>();
        }
        Ok(total / n as f64)
    };
    let ratio = spread(1.0)? / spread(0.0)?;
    assert!((30.0..43.0).contains(&ratio), "variance ratio {ratio}");

    let run = |seed: u64| -> anyhow::Result<Vec<f64>> {
        let mut env = noisy.clone();
        env.reset(&mut ChaCha8Rng::seed_from_u64(seed));
        (0..20).try_fold(Vec::new(), |_, _| Ok(env.step(&[0.5, 0.5, 0.5])?))
    };
    assert_eq!(run(1)?, run(1)?);
    assert_ne!(run(1)?, run(2)?);
    Ok(())
}
