//! Planning: iCEM with trajectory sampling over any dynamics model.
//!
//! The split follows mbrl-lib: a [`Planner`] ([`Icem`], plain CEM via [`CemSettings`],
//! [`RandomShooting`]) optimises any [`Objective`] over action sequences and knows nothing of
//! models; a [`Rollout`] turns a [`DynamicsModel`] (the learned world model, or the [`Oracle`]
//! that steps the true simulator) plus a [`crate::env::Task`] into that objective; [`Mpc`] puts
//! the two together as a receding-horizon controller. [`ColoredNoise`] samples the power-law
//! noise iCEM draws its action sequences from.
//!
//! # Plugging in a model
//! Implement [`DynamicsModel`]: `begin_rollout` is called once per planner iteration with the
//! number of particles (draw one posterior weight sample per particle there and keep it for the
//! horizon); `step(&self, ..)` is then called once per time step of the horizon for each chunk of
//! the population, with `num_particles` contiguous blocks of rows (block j = particle j), from
//! several threads at once, so the model must be `Sync` and keep its mutable buffers in the
//! caller's [`Scratch`]. Random numbers (aleatoric noise) must come from the `rng` argument: it
//! is a per-chunk stream derived from the planner's seed, which makes results independent of
//! the thread count.
//!
//! # Determinism
//! All randomness flows from the `rng` passed to [`Planner::plan`] / [`Mpc::act`]; the rollout
//! derives one stream per chunk ([`RolloutSettings::num_chunks`]) from it, so the same seed gives
//! the same actions with 1, 2 or more threads.

mod cem;
mod ensemble;
mod icem;
mod model;
mod mpc;
mod noise;
mod planner;
mod rollout;
mod shooting;
mod world;

#[cfg(test)]
mod alloc_tests;
#[cfg(test)]
mod control_tests;
#[cfg(test)]
mod planner_tests;
#[cfg(test)]
mod rollout_tests;

pub use cem::CemSettings;
pub use ensemble::EnsembleDynamics;
pub use icem::{Execute, Icem, IcemSettings};
pub use model::{DynamicsModel, Oracle, Scratch};
pub use mpc::{Mpc, MpcSettings, PlannerSettings};
pub use noise::ColoredNoise;
pub use planner::{ActionBounds, FnObjective, NON_FINITE_COST, Objective, Planner};
pub use rollout::{Rollout, RolloutObjective, RolloutSettings};
pub use shooting::{RandomShooting, RandomShootingSettings};
pub use world::{RolloutNoise, WorldDynamics};
