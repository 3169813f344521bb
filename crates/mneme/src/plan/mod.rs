//! Planning: iCEM with trajectory sampling over any dynamics model.
//!
//! The split follows mbrl-lib: a [`Planner`] ([`Icem`], plain CEM as an [`IcemSettings`] preset,
//! [`RandomShooting`]) optimises any [`Objective`] over action sequences and knows nothing of
//! models; a [`Rollout`] turns a [`DynamicsModel`] (the learned world model, or the [`Oracle`]
//! that steps the true simulator) plus a [`crate::env::Task`] into that objective; [`Mpc`] puts
//! the two together as a receding-horizon controller. [`ColoredNoise`] samples the power-law
//! noise iCEM draws its action sequences from.

mod icem;
mod model;
mod mpc;
mod noise;
mod planner;
mod rollout;
mod shooting;

#[cfg(test)]
mod control_tests;
#[cfg(test)]
mod planner_tests;
#[cfg(test)]
mod rollout_tests;

pub use icem::{Execute, Icem, IcemSettings};
pub use model::{DynamicsModel, Oracle, Scratch};
pub use mpc::{Mpc, MpcSettings, PlannerSettings};
pub use noise::ColoredNoise;
pub use planner::{ActionBounds, FnObjective, NON_FINITE_COST, Objective, Planner};
pub use rollout::{Rollout, RolloutObjective, RolloutSettings};
pub use shooting::{RandomShooting, RandomShootingSettings};
