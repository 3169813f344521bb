//! An agent driven by a system defined here, through the public API only: a velocity-controlled
//! cart whose actuator polarity flips between regimes (it implements [`Env`] alone; no pure
//! transition or state setting, as hardware could not give them), planning with the built-in
//! goal cost.

use mneme::agent::{Agent, AgentConfig};
use mneme::env::{Env, EnvSpec, GoalCost, InputTransform};
use mneme::memory::DecisionKind;
use rand::{Rng, RngCore, SeedableRng};

/// x' = x + sign * 0.5 u dt, with u in [-1, 1], dt = 0.1 s.
struct Cart {
    spec: EnvSpec,
    state: Vec<f64>,
    sign: f64,
}

impl Cart {
    fn new(sign: f64) -> Self {
        Self {
            spec: EnvSpec {
                name: "cart".into(),
                state_dim: 1,
                action_dim: 1,
                action_low: vec![-1.0],
                action_high: vec![1.0],
                dt: 0.1,
                angle_dims: vec![],
            },
            state: vec![0.0],
            sign,
        }
    }
}

impl Env for Cart {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }
    fn state(&self) -> &[f64] {
        &self.state
    }
    fn reset(&mut self, rng: &mut dyn RngCore) -> Vec<f64> {
        self.state = vec![rng.random_range(-0.1..=0.1)];
        self.state.clone()
    }
    fn step(&mut self, action: &[f64]) -> mneme::Result<Vec<f64>> {
        let u = action[0].clamp(-1.0, 1.0);
        self.state[0] += self.sign * 0.5 * u * self.spec.dt;
        Ok(self.state.clone())
    }
}

/// Two regimes, three episodes each, then one more of each: the memory keeps one block per
/// regime, and the last episode of every stay reaches its goal. (Measured on seeds 1-7 with the
/// held-out merge test, the default then: every seed gave these decisions and reached in
/// episodes 2, 5, 6 and 7; the second episode of the flipped regime missed in one seed, so it is
/// not asserted. With the Gaussian-process Bayes factor, the default since 2026-12-25, the
/// test's seed passes; the other seeds were not run again.)
#[test]
fn a_user_system_gets_one_block_per_regime() -> mneme::Result<()> {
    let mut config = AgentConfig::default();
    config.memory.model.network.hidden_width = 16;
    config.exploration.steps = 30;
    let spec = Cart::new(1.0).spec().clone();
    // Reach x = goal: (x - g)^2 + 0.01 u^2; success within 2 cm.
    let cost = GoalCost::new(vec![0], 0.01)?;
    let mut agent = Agent::new(config, &spec, InputTransform::new(&spec), cost)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let schedule = [1.0, 1.0, 1.0, -1.0, -1.0, -1.0, 1.0, -1.0];
    let mut blocks_of = [Vec::new(), Vec::new()];
    let mut reached = Vec::new();
    for &sign in &schedule {
        let mut env = Cart::new(sign);
        let goal = vec![rng.random_range(-0.5..=0.5)];
        let mut state = env.reset(&mut rng);
        for _ in 0..30 {
            let u = agent.act(&state, &goal)?;
            let next = env.step(&u)?;
            agent.observe(&state, &u, &next)?;
            state = next;
        }
        reached.push((state[0] - goal[0]).abs() <= 0.02);
        let d = agent.end_episode()?;
        blocks_of[usize::from(sign < 0.0)].push((d.action, d.block));
    }
    println!("{blocks_of:?} reached {reached:?}");
    assert_eq!(agent.memory().blocks().len(), 2, "{blocks_of:?}");
    let first = |k: usize| blocks_of[k][0].1;
    assert_ne!(first(0), first(1));
    for (k, visits) in blocks_of.iter().enumerate() {
        assert_eq!(visits[0].0, DecisionKind::Inserted);
        for v in &visits[1..] {
            assert_eq!(
                *v,
                (DecisionKind::Merged, first(k)),
                "regime {k}: {visits:?}"
            );
        }
    }
    for i in [2, 5, 6, 7] {
        assert!(reached[i], "episode {i} should reach its goal: {reached:?}");
    }
    Ok(())
}
