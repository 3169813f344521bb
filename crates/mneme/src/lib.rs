//! mneme: model-based control that remembers.
//!
//! Probabilistic world models with closed-form uncertainty (a neural feature map whose last layer
//! is an exact Bayesian linear regression with heteroskedastic noise), a memory of one model per
//! kind of dynamics met, per-step recognition of the remembered dynamics, and MPC (iCEM with
//! trajectory sampling) over the recognised model.
//!
//! Modules by concept: [`env`](mod@env) (environments and tasks), [`model`] (world models: the
//! probabilistic network and its Bayesian last layer), [`memory`] (blocks, window selection,
//! merging), [`plan`] (iCEM MPC over any dynamics model), [`report`] (the run record, the figure
//! and the HTML report), [`io`] (files), [`bench`](mod@bench) (timing harness).

pub mod agent;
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

pub use error::{Error, Result};
