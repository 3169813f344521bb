//! Memory development (DESIGN.md §4): blocks of (model, data), per-step selection by the joint
//! predictive likelihood of a sliding window, end-of-episode merging by a held-out
//! likelihood-ratio test (or the bidirectional chi^2 tests, or a Gaussian-process Bayes factor), and a crash-safe directory format.
//! A block holds one Bayesian world model (the method) or, with `memory.ensemble` > 1, a
//! probabilistic ensemble of them (the `ensemble_memory` baseline, see [`EnsembleWindow`]).

mod block;
mod cusum;
mod ensemble;
mod kalman;
mod merge;
mod npy;
mod persist;
mod same_function;
mod select;
mod window;

pub use block::{
    Absorption, Block, BlockChoice, BlockEvent, ChangeDetection, Decision, DecisionKind, EventKind,
    Memory, MemoryConfig,
};
pub use ensemble::EnsembleWindow;
pub use merge::{
    ChiSquareTest, HeldOutFolds, HeldOutReference, HeldOutSettings, MergeTest, absorb_test,
    chi_square_test, chi2_sf, halves, held_out_test, reference_on_features,
};
pub use npy::{from_npy, to_npy};
pub use persist::{
    BlockManifest, MANIFEST_FILE, MEMORY_FORMAT_NAME, MEMORY_FORMAT_VERSION, Manifest,
    read_manifest,
};
pub use same_function::{
    Alternative, GaussianProcesses, SameFunction, SameFunctionSettings, log_bayes_factor,
};
pub use select::{Score, Selector};
pub use window::{WindowLikelihood, WindowScorer};
#[cfg(test)]
mod ensemble_tests;
#[cfg(test)]
mod same_function_tests;
#[cfg(test)]
mod tests;
