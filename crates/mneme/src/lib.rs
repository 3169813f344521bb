//! mneme: model-based control that remembers.
//!
//! Probabilistic world models with closed-form uncertainty (a neural feature map whose last layer
//! is an exact Bayesian linear regression with heteroskedastic noise), a memory of one model per
//! kind of dynamics met, per-step recognition of the remembered dynamics, and MPC (iCEM with
//! trajectory sampling) over the recognised model.
//!
//! The loop, on a system of one's own: it implements [`env::Env`] (spec, state, reset, step;
//! nothing else is asked of it) and the agent plans to minimise any [`env::Cost`]:
//!
//! ```
//! use mneme::agent::{Agent, AgentConfig};
//! use mneme::env::{Env, EnvSpec, GoalCost, InputTransform};
//! use rand::{Rng, RngCore, SeedableRng};
//!
//! /// A cart whose velocity is the action: x' = x + 0.5 u dt.
//! struct Cart { spec: EnvSpec, x: Vec<f64> }
//! impl Env for Cart {
//!     fn spec(&self) -> &EnvSpec { &self.spec }
//!     fn state(&self) -> &[f64] { &self.x }
//!     fn reset(&mut self, rng: &mut dyn RngCore) -> Vec<f64> {
//!         self.x = vec![rng.random_range(-0.1..0.1)];
//!         self.x.clone()
//!     }
//!     fn step(&mut self, u: &[f64]) -> mneme::Result<Vec<f64>> {
//!         self.x[0] += 0.5 * u[0].clamp(-1.0, 1.0) * self.spec.dt;
//!         Ok(self.x.clone())
//!     }
//! }
//!
//! let spec = EnvSpec {
//!     name: "cart".into(), state_dim: 1, action_dim: 1,
//!     action_low: vec![-1.0], action_high: vec![1.0], dt: 0.1, angle_dims: vec![],
//! };
//! let mut env = Cart { spec: spec.clone(), x: vec![0.0] };
//! let mut config = AgentConfig::default();
//! config.memory.model.network.hidden_width = 8; // a small model keeps the example quick
//! config.exploration.steps = 20;
//! let cost = GoalCost::new(vec![0], 0.01)?; // (x - goal)^2 + 0.01 u^2
//! let mut agent = Agent::new(config, &spec, InputTransform::new(&spec), cost)?;
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
//! let goal = [0.3];
//! for _episode in 0..2 {
//!     let mut state = env.reset(&mut rng);
//!     for _ in 0..20 {
//!         let action = agent.act(&state, &goal)?; // explores while the memory is empty
//!         let next = env.step(&action)?;
//!         agent.observe(&state, &action, &next)?;
//!         state = next;
//!     }
//!     let decision = agent.end_episode()?; // merge into a block or insert a new one
//!     println!("{:?} block {}: {}", decision.action, decision.block, decision.reason);
//! }
//! assert!(!agent.memory().blocks().is_empty());
//! # Ok::<(), mneme::Error>(())
//! ```
//!
//! `examples/pendulum.rs` does the same for a pendulum whose motor polarity flips between
//! regimes; the arm experiment ([`experiment`]) drives an [`agent::Agent`] the same way.
//!
//! Modules by layer (ARCHITECTURE.md): [`env`](mod@env) (systems, costs and tasks), [`model`]
//! (world models: the probabilistic network and its Bayesian last layer), [`memory`] (blocks,
//! window selection, merging), [`plan`] (iCEM MPC over any dynamics model), [`agent`] (the loop),
//! [`report`] (the run record; the figure and the HTML report with the default cargo feature
//! `report`), [`experiment`] (the arm experiment), [`io`] (files), and `bench` (the timing
//! harness of `mneme bench`, with the cargo feature `bench`).

pub mod agent;
#[cfg(feature = "bench")]
pub mod bench;
pub mod env;
pub mod error;
pub mod experiment;
pub mod io;
pub(crate) mod math;
pub mod memory;
pub mod model;
pub mod plan;
pub mod report;
pub mod simd;

pub use error::{Error, Result};
