//! The smallest "bring your own system": a point robot in the plane whose velocity is the action,
//! implemented here as an [`Env`] (spec, state, reset, step; nothing else is asked of it), driven
//! by an [`Agent`] with the built-in goal cost, its memory saved and loaded between sessions.
//!
//! `cargo run --release -p mneme --example bring_your_own -- [SEED]` prints each episode's
//! decision and final distance; `crates/mneme/tests/examples.rs` runs it.

use mneme::agent::{Agent, AgentConfig};
use mneme::env::{Env, EnvSpec, GoalCost, InputTransform};
use mneme::memory::{Decision, DecisionKind};
use rand::{Rng, RngCore, SeedableRng};

/// Position (m); action: velocity in [-1, 1] m/s per axis, held for 0.1 s.
struct PointRobot {
    spec: EnvSpec,
    position: Vec<f64>,
}

impl PointRobot {
    fn new() -> Self {
        Self {
            spec: EnvSpec {
                name: "point robot".into(),
                state_dim: 2,
                action_dim: 2,
                action_low: vec![-1.0; 2],
                action_high: vec![1.0; 2],
                dt: 0.1,
                angle_dims: vec![],
            },
            position: vec![0.0; 2],
        }
    }
}

impl Env for PointRobot {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn state(&self) -> &[f64] {
        &self.position
    }

    fn reset(&mut self, rng: &mut dyn RngCore) -> Vec<f64> {
        self.position = vec![rng.random_range(-0.1..0.1), rng.random_range(-0.1..0.1)];
        self.position.clone()
    }

    fn step(&mut self, action: &[f64]) -> mneme::Result<Vec<f64>> {
        if action.len() != 2 {
            return Err(mneme::Error::dims("point robot action", 2, action.len()));
        }
        for (x, u) in self.position.iter_mut().zip(action) {
            if !u.is_finite() {
                return Err(mneme::Error::non_finite("point robot action"));
            }
            *x += u.clamp(-1.0, 1.0) * self.spec.dt;
        }
        Ok(self.position.clone())
    }
}

/// Control steps per episode (3 s).
pub const STEPS: usize = 30;

/// Runs `episodes` episodes towards random goals in [-1, 1]^2, saving the memory to `dir`
/// after the first and continuing from the saved memory; returns each episode's decision and
/// final distance to its goal (m).
pub fn run(
    seed: u64,
    episodes: usize,
    dir: &std::path::Path,
) -> mneme::Result<Vec<(Decision, f64)>> {
    let mut config = AgentConfig {
        seed,
        ..Default::default()
    };
    config.exploration.steps = STEPS;
    let mut env = PointRobot::new();
    let spec = env.spec().clone();
    let cost = || GoalCost::new(vec![0, 1], 0.01); // |p - goal|^2 + 0.01 |u|^2
    let mut agent = Agent::new(config.clone(), &spec, InputTransform::new(&spec), cost()?)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::new();
    for episode in 0..episodes {
        if episode == 1 {
            // A later session: the memory from disk, the episode count continuing.
            agent.save(dir)?;
            agent = Agent::load(
                config.clone(),
                &spec,
                InputTransform::new(&spec),
                cost()?,
                dir,
            )?;
        }
        let goal = [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)];
        let mut state = env.reset(&mut rng);
        for _ in 0..STEPS {
            let action = agent.act(&state, &goal)?;
            let next = env.step(&action)?;
            agent.observe(&state, &action, &next)?;
            state = next;
        }
        let distance = (state[0] - goal[0]).hypot(state[1] - goal[1]);
        out.push((agent.end_episode()?, distance));
    }
    Ok(out)
}

#[allow(dead_code)] // the tests include this file for `run` only
fn main() -> mneme::Result<()> {
    let seed = std::env::args()
        .nth(1)
        .map(|s| {
            s.parse::<u64>()
                .map_err(|e| mneme::Error::config("seed", format!("`{s}`: {e}")))
        })
        .transpose()?
        .unwrap_or(0);
    let dir = std::env::temp_dir().join(format!("mneme-bring-your-own-{}", std::process::id()));
    for (i, (d, distance)) in run(seed, 4, &dir)?.iter().enumerate() {
        let verb = if d.action == DecisionKind::Merged {
            "merged into"
        } else {
            "inserted as"
        };
        println!(
            "episode {i}: {verb} block {}, final distance {distance:.3} m",
            d.block
        );
    }
    std::fs::remove_dir_all(&dir).map_err(|e| mneme::Error::io(&dir, e))?;
    Ok(())
}
