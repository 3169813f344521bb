//! Memory development (DESIGN.md §4): blocks of (model, data), per-step selection by the joint
//! predictive likelihood of a sliding window, and end-of-episode merging by chi^2 tests.

mod window;

pub use window::WindowScorer;
