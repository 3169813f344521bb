//! A second system for the agent, written here: a damped pendulum under gravity whose motor
//! polarity flips between regimes (as the arm's actuators do), asked to hold a target angle.
//!
//! `cargo run --release -p mneme --example pendulum -- [SEED] [CONFIG]` runs the schedule
//! `+ + + - - - + -` (episode 0 explores) and prints each episode's decision, its reason and
//! final error; CONFIG, an experiment config file, sets the memory from its `[memory]` table
//! (e.g. `configs/merge-tests/block-features.toml`). The memory should form one block per
//! regime; `crates/mneme/tests/examples.rs` checks it at the defaults.

use mneme::agent::{Agent, AgentConfig};
use mneme::env::{Env, EnvSpec, GoalCost, InputTransform};
use mneme::memory::{DecisionKind, Memory, MemoryConfig};
use rand::{Rng, RngCore, SeedableRng};

/// Gravity (m/s^2), length (m), mass (kg), damping (N m s), torque limit (N m), period (s).
const G: f64 = 9.81;
const LENGTH: f64 = 0.5;
const MASS: f64 = 1.0;
const DAMPING: f64 = 0.1;
const TORQUE: f64 = 6.0;
const DT: f64 = 0.05;
/// RK4 sub-steps per control period.
const SUBSTEPS: usize = 5;

/// State (angle from hanging down in rad, angular rate in rad/s); action u in [-1, 1] gives the
/// torque `polarity * TORQUE * u`.
pub struct Pendulum {
    spec: EnvSpec,
    state: Vec<f64>,
    polarity: f64,
}

impl Pendulum {
    /// A pendulum whose motor turns the way `polarity` (+1 or -1) says.
    pub fn new(polarity: f64) -> Self {
        Self {
            spec: EnvSpec {
                name: "pendulum".into(),
                state_dim: 2,
                action_dim: 1,
                action_low: vec![-1.0],
                action_high: vec![1.0],
                dt: DT,
                angle_dims: vec![0],
            },
            state: vec![0.0, 0.0],
            polarity,
        }
    }

    fn rate(&self, s: [f64; 2], torque: f64) -> [f64; 2] {
        let inertia = MASS * LENGTH * LENGTH;
        let acc = (torque - MASS * G * LENGTH * s[0].sin() - DAMPING * s[1]) / inertia;
        [s[1], acc]
    }
}

impl Env for Pendulum {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn state(&self) -> &[f64] {
        &self.state
    }

    fn reset(&mut self, rng: &mut dyn RngCore) -> Vec<f64> {
        self.state = vec![rng.random_range(-0.05..=0.05), 0.0];
        self.state.clone()
    }

    fn step(&mut self, action: &[f64]) -> mneme::Result<Vec<f64>> {
        if action.len() != 1 {
            return Err(mneme::Error::dims("pendulum action", 1, action.len()));
        }
        if !action[0].is_finite() {
            return Err(mneme::Error::non_finite("pendulum action"));
        }
        let torque = self.polarity * TORQUE * action[0].clamp(-1.0, 1.0);
        let h = DT / SUBSTEPS as f64;
        let mut s = [self.state[0], self.state[1]];
        let add = |s: [f64; 2], k: [f64; 2], f: f64| [s[0] + f * k[0], s[1] + f * k[1]];
        for _ in 0..SUBSTEPS {
            let k1 = self.rate(s, torque);
            let k2 = self.rate(add(s, k1, h / 2.0), torque);
            let k3 = self.rate(add(s, k2, h / 2.0), torque);
            let k4 = self.rate(add(s, k3, h), torque);
            for i in 0..2 {
                s[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
        }
        self.state = s.to_vec();
        Ok(self.state.clone())
    }
}

/// One episode's outcome.
#[derive(Clone, Debug)]
pub struct EpisodeResult {
    /// The motor polarity of the episode.
    pub polarity: f64,
    /// Merged or inserted, and into which block.
    pub decision: (DecisionKind, usize),
    /// Why, and the blocks consolidation absorbed after it.
    pub reason: String,
    /// Mean |angle - target| over the episode's last [`SETTLE_STEPS`] steps (rad).
    pub final_error: f64,
}

/// Success: the final error within 0.1 rad (about 6 degrees) of the target.
pub const SUCCESS_RAD: f64 = 0.1;

/// Steps at the end of an episode over which the final error is averaged (0.5 s).
pub const SETTLE_STEPS: usize = 10;

/// The regimes of the episodes: episode 0 explores the first.
pub const SCHEDULE: [f64; 8] = [1.0, 1.0, 1.0, -1.0, -1.0, -1.0, 1.0, -1.0];

/// Control steps per episode (3 s).
pub const STEPS: usize = 60;

/// Runs [`SCHEDULE`] from `seed` with the default memory: targets uniform in [-1, 1] rad, cost
/// `(angle - target)^2 + 0.01 u^2`; returns every episode and the number of blocks at the end.
pub fn run(seed: u64) -> mneme::Result<(Vec<EpisodeResult>, usize)> {
    let (episodes, memory) = run_with(seed, MemoryConfig::default())?;
    Ok((episodes, memory.blocks().len()))
}

/// [`run`] with the memory configured by `memory`; returns the memory itself at the end.
pub fn run_with(seed: u64, memory: MemoryConfig) -> mneme::Result<(Vec<EpisodeResult>, Memory)> {
    let config = AgentConfig {
        seed,
        exploration: mneme::agent::ExplorationConfig {
            steps: STEPS,
            ..Default::default()
        },
        memory,
        ..Default::default()
    };
    let spec = Pendulum::new(1.0).spec().clone();
    let cost = GoalCost::new(vec![0], 0.01)?;
    let mut agent = Agent::new(config, &spec, InputTransform::new(&spec), cost)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::new();
    for &polarity in &SCHEDULE {
        let mut env = Pendulum::new(polarity);
        let goal = [rng.random_range(-1.0..=1.0)];
        let mut state = env.reset(&mut rng);
        let mut settle = 0.0;
        for t in 0..STEPS {
            let u = agent.act(&state, &goal)?;
            let next = env.step(&u)?;
            agent.observe(&state, &u, &next)?;
            state = next;
            if t + SETTLE_STEPS >= STEPS {
                settle += (state[0] - goal[0]).abs() / SETTLE_STEPS as f64;
            }
        }
        let d = agent.end_episode()?;
        let mut reason = d.reason.clone();
        for a in &d.absorbed {
            reason.push_str(&format!("; then {}", a.reason));
        }
        out.push(EpisodeResult {
            polarity,
            decision: (d.action, d.block),
            reason,
            final_error: settle,
        });
    }
    Ok((out, agent.memory().clone()))
}

#[allow(dead_code)] // the tests include this file for `run` only
fn main() -> mneme::Result<()> {
    let mut args = std::env::args().skip(1);
    let seed = args
        .next()
        .map(|s| {
            s.parse::<u64>()
                .map_err(|e| mneme::Error::config("seed", format!("`{s}`: {e}")))
        })
        .transpose()?
        .unwrap_or(0);
    let memory = match args.next() {
        Some(path) => {
            let text = std::fs::read_to_string(&path).map_err(|e| mneme::Error::io(&path, e))?;
            mneme::experiment::ExperimentConfig::from_toml(&text, &path)?.memory
        }
        None => MemoryConfig::default(),
    };
    let (episodes, memory) = run_with(seed, memory)?;
    for (i, e) in episodes.iter().enumerate() {
        println!(
            "episode {i} polarity {:+}: {:?} block {}, final error {:.3} rad{}\n  {}",
            e.polarity,
            e.decision.0,
            e.decision.1,
            e.final_error,
            if e.final_error <= SUCCESS_RAD {
                " (reached)"
            } else {
                ""
            },
            e.reason
        );
    }
    println!("{} blocks", memory.blocks().len());
    Ok(())
}
