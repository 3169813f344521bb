//! One module per subcommand.

pub mod env;
pub mod report;
pub mod rollout;
pub mod run;
