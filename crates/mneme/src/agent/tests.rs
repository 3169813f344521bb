use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::env::point_mass::{PointMass, PointMassTask};
use crate::env::{Env, InputTransform};
use crate::memory::DecisionKind;

/// A small model and planner: the tests check the loop, not control quality.
fn small_config(seed: u64) -> AgentConfig {
    let mut c = AgentConfig {
        seed,
        ..Default::default()
    };
    c.memory.model.network.hidden_width = 8;
    c.memory.model.train.max_epochs = 40;
    c.exploration.steps = 15;
    if let crate::plan::PlannerSettings::Icem(s) = &mut c.mpc.planner {
        s.population_size = 32;
        s.num_elites = 4;
        s.horizon = 8;
        s.num_iterations = 2;
    }
    c.mpc.rollout.num_particles = 2;
    c
}

fn point_mass_agent(seed: u64) -> (PointMass, Agent) {
    let env = PointMass::new(Default::default()).unwrap();
    let spec = env.spec().clone();
    let agent = Agent::new(
        small_config(seed),
        &spec,
        InputTransform::new(&spec),
        PointMassTask::default(),
    )
    .unwrap();
    (env, agent)
}

/// Runs one episode of `steps` steps towards `goal`; returns the actions.
fn episode(env: &mut PointMass, agent: &mut Agent, steps: usize, goal: f64) -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(agent.episode() as u64);
    let mut state = env.reset(&mut rng);
    let mut actions = Vec::new();
    for _ in 0..steps {
        let u = agent.act(&state, &[goal]).unwrap();
        let next = env.step(&u).unwrap();
        agent.observe(&state, &u, &next).unwrap();
        actions.push(u);
        state = next;
    }
    actions
}

/// The loop from outside: the first episode explores within the bounds and is inserted, the
/// second plans over that block (which drives and is scored every step), and the episode
/// counter and decisions follow.
#[test]
fn explores_then_plans_over_the_memory() {
    let (mut env, mut agent) = point_mass_agent(3);
    assert_eq!(agent.selected_block(), None);
    let explore = episode(&mut env, &mut agent, 20, 0.3);
    assert!(explore.iter().flatten().all(|u| (-1.0..=1.0).contains(u)));
    // Colored noise, not a constant: the exploration moves the system.
    assert!(explore.windows(2).any(|w| w[0] != w[1]));
    assert!(agent.scores().is_empty(), "no block scores while exploring");
    assert_eq!(agent.transitions(), 20);
    let first = agent.end_episode().unwrap();
    assert_eq!(first.action, DecisionKind::Inserted);
    assert_eq!(first.reason, "the memory was empty");
    assert_eq!(agent.episode(), 1);
    assert_eq!(agent.memory().blocks().len(), 1);
    episode(&mut env, &mut agent, 5, 0.3);
    assert_eq!(agent.selected_block(), Some(first.block));
    assert_eq!(agent.scores().len(), 1);
    assert!(agent.scores()[0].is_some_and(f64::is_finite));
    let second = agent.end_episode().unwrap();
    assert_eq!(
        second.tests.len(),
        1,
        "the episode was tested against the block"
    );
    assert_eq!(agent.episode(), 2);
}

/// Same seed, same actions; another seed, other exploration.
#[test]
fn same_seed_same_actions() {
    let run = |seed| {
        let (mut env, mut agent) = point_mass_agent(seed);
        let mut all = episode(&mut env, &mut agent, 15, -0.2);
        agent.end_episode().unwrap();
        all.extend(episode(&mut env, &mut agent, 4, -0.2));
        all
    };
    let a = run(5);
    assert_eq!(a, run(5));
    assert_ne!(a[..15], run(6)[..15]);
}

/// Exploration maps the noise onto any action bounds.
#[test]
fn exploration_respects_asymmetric_bounds() {
    let spec = EnvSpec {
        name: "asymmetric".into(),
        state_dim: 1,
        action_dim: 2,
        action_low: vec![0.0, -3.0],
        action_high: vec![2.0, -1.0],
        dt: 0.1,
        angle_dims: vec![],
    };
    let config = ExplorationConfig {
        steps: 50,
        amplitude: 5.0, // saturates often, to reach both bounds
        ..Default::default()
    };
    let actions = exploration_actions(&config, &spec, &mut ChaCha8Rng::seed_from_u64(1)).unwrap();
    assert_eq!(actions.len(), 50);
    for (j, (lo, hi)) in [(0.0, 2.0), (-3.0, -1.0)].into_iter().enumerate() {
        let col: Vec<f64> = actions.iter().map(|u| u[j]).collect();
        assert!(col.iter().all(|v| (lo..=hi).contains(v)), "component {j}");
        assert!(
            col.contains(&lo) && col.contains(&hi),
            "component {j} saturates"
        );
    }
}

/// Wrong lengths, non-finite values, a mismatched transform and an empty episode are errors
/// naming what was wrong, and leave the agent usable.
#[test]
fn bad_input_is_an_error_naming_it() {
    let (mut env, mut agent) = point_mass_agent(1);
    let msg = |e: Error| e.to_string();
    assert!(msg(agent.act(&[0.0], &[0.1]).unwrap_err()).contains("agent state"));
    assert!(msg(agent.act(&[0.0, f64::NAN], &[0.1]).unwrap_err()).contains("agent state"));
    assert!(msg(agent.act(&[0.0, 0.0], &[]).unwrap_err()).contains("agent goal"));
    let e = agent.observe(&[0.0, 0.0], &[0.0, 1.0], &[0.0, 0.0]);
    assert!(msg(e.unwrap_err()).contains("observed action"));
    let e = agent.observe(&[0.0, 0.0], &[0.5], &[f64::INFINITY, 0.0]);
    assert!(msg(e.unwrap_err()).contains("observed next state"));
    let e = agent.end_episode().unwrap_err();
    assert!(matches!(e, Error::OutOfOrder { .. }), "{e}");
    assert!(msg(e).contains("no transition"));
    // Still usable.
    episode(&mut env, &mut agent, 3, 0.1);
    assert!(agent.end_episode().is_ok());

    let spec = env.spec().clone();
    let other = EnvSpec {
        state_dim: 3,
        ..spec.clone()
    };
    let e = Agent::new(
        small_config(0),
        &spec,
        InputTransform::new(&other),
        PointMassTask::default(),
    );
    assert!(msg(e.err().unwrap()).contains("input transform"));
}

/// Saved and loaded, the agent keeps its blocks and numbers the next episode after them.
#[test]
fn save_and_load_continue_the_memory() {
    let (mut env, mut agent) = point_mass_agent(2);
    episode(&mut env, &mut agent, 15, 0.2);
    agent.end_episode().unwrap();
    let dir = tempfile::tempdir().unwrap();
    agent.save(dir.path()).unwrap();
    let spec = env.spec().clone();
    let loaded = Agent::load(
        small_config(2),
        &spec,
        InputTransform::new(&spec),
        PointMassTask::default(),
        dir.path(),
    )
    .unwrap();
    assert_eq!(loaded.episode(), 1);
    assert_eq!(loaded.memory().blocks().len(), 1);
    assert_eq!(loaded.selected_block(), Some(0));
}

/// The model input is the user's: the same transform behind `Arc<dyn ModelInput>` (chosen at
/// run time) gives the same actions as the concrete one, and a map of one's own drives the loop.
#[test]
fn any_model_input_drives_the_agent() {
    use crate::env::ModelInput;
    use std::sync::Arc;

    let two_episodes = |agent: &mut Agent| {
        let mut env = PointMass::new(Default::default()).unwrap();
        let mut all = episode(&mut env, agent, 15, 0.2);
        agent.end_episode().unwrap();
        all.extend(episode(&mut env, agent, 4, 0.2));
        all
    };
    let (_, mut concrete) = point_mass_agent(4);
    let spec = concrete.spec.clone();
    let shared: Arc<dyn ModelInput> = Arc::new(InputTransform::new(&spec));
    let mut dynamic = Agent::new(small_config(4), &spec, shared, PointMassTask::default()).unwrap();
    assert_eq!(two_episodes(&mut concrete), two_episodes(&mut dynamic));

    /// x = [x, v, x v, u]: a feature the standard transform lacks.
    struct WithProduct;
    impl ModelInput for WithProduct {
        fn state_dim(&self) -> usize {
            2
        }
        fn action_dim(&self) -> usize {
            1
        }
        fn input_dim(&self) -> usize {
            4
        }
        fn apply_batch(&self, states: &[f32], actions: &[f32], out: &mut [f32]) {
            for ((o, s), u) in out
                .chunks_exact_mut(4)
                .zip(states.chunks_exact(2))
                .zip(actions)
            {
                o.copy_from_slice(&[s[0], s[1], s[0] * s[1], *u]);
            }
        }
    }
    let own_map: Arc<dyn ModelInput> = Arc::new(WithProduct);
    let mut own = Agent::new(small_config(4), &spec, own_map, PointMassTask::default()).unwrap();
    let actions = two_episodes(&mut own);
    assert!(actions.iter().flatten().all(|u| u.is_finite()));
    assert_eq!(own.memory().blocks()[0].model.input_dim(), 4);
}

/// Injected faults: the only block's network gives non-finite features, so its window cannot
/// score a step and its plans fail (every planned sample's cost is non-finite). The agent sends
/// the centre of the action bounds, records (and logs) every step's faults, and the episode
/// ends with its decision.
#[test]
fn a_model_gone_non_finite_never_sends_a_non_finite_action() {
    let (mut env, mut agent) = point_mass_agent(4);
    episode(&mut env, &mut agent, 15, 0.2);
    let first = agent.end_episode().unwrap();
    let block = agent.memory.block_mut(first.block).unwrap();
    block.model.network_mut().params[0] = f32::NAN;
    let actions = episode(&mut env, &mut agent, 6, 0.2);
    assert!(
        actions
            .iter()
            .flatten()
            .all(|u| u.is_finite() && (-1.0..=1.0).contains(u)),
        "{actions:?}"
    );
    // Each step: the plan fails (a non-finite cost of every sample at the first step, a
    // non-finite feature in the offset's prediction after) and the block skips the step.
    let faults = agent.faults();
    assert_eq!(faults.len(), 12, "{faults:?}");
    assert!(
        faults[0].starts_with("step 1: planning over block 0 failed (non-finite value in the cost of every planned sample)"),
        "{faults:?}"
    );
    assert!(faults[1].starts_with("step 1: block 0 skipped the step: non-finite"));
    assert!(faults[2].starts_with("step 2: planning over block 0 failed"));
    assert!(
        actions.iter().all(|u| u == &[0.0]),
        "the centre of the bounds: {actions:?}"
    );
    assert_eq!(agent.scores(), &[None]);
    let decision = agent.end_episode();
    assert!(decision.is_ok(), "{decision:?}");
    assert!(
        agent.faults().is_empty(),
        "a new episode starts without faults"
    );
}
