//! World models: the Bayesian last layer ([`blr`]).

pub mod blr;
