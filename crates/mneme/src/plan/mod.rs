//! Planning: iCEM with trajectory sampling over any dynamics model.
//!
//! [`DynamicsModel`] is the batched one-step interface rollouts call (the learned world model, or
//! the [`Oracle`] that steps the true simulator); [`ColoredNoise`] samples the power-law noise
//! iCEM draws its action sequences from.

mod model;
mod noise;

pub use model::{DynamicsModel, Oracle, Scratch};
pub use noise::ColoredNoise;
