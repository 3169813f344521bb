//! One module per subcommand.

pub mod env;
pub mod rollout;
pub mod run;
