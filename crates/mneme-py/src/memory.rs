//! `mneme.Memory`: a copy of an agent's memory, to inspect, save and load.

use pyo3::prelude::*;

use crate::{to_py, to_python};

/// A memory of world models: one block per kind of dynamics met, each with its episodes.
/// `Agent.memory` returns a copy; `Memory.load(path)` reads one saved by `Agent.save`,
/// `Memory.save` or `mneme run`.
#[pyclass(module = "mneme._mneme", frozen)]
pub struct Memory {
    pub(crate) inner: mneme::memory::Memory,
}

#[pymethods]
impl Memory {
    /// Reads a memory folder.
    #[staticmethod]
    fn load(path: std::path::PathBuf) -> PyResult<Self> {
        Ok(Self {
            inner: mneme::memory::Memory::load(&path).map_err(to_py)?,
        })
    }

    /// Writes the memory to folder `path` (never half-written: a failed save leaves what was
    /// there).
    fn save(&self, path: std::path::PathBuf) -> PyResult<()> {
        self.inner.save(&path).map_err(to_py)
    }

    /// The blocks: a list of dicts with `id`, `transitions` (the rows it keeps), `episodes`
    /// (the episode indices it took in, in order) and `history` (`created`/`merged` events with
    /// their episode and transitions, and `forgotten: true` where the block no longer keeps
    /// them, past `memory.keep_episodes`).
    #[getter]
    fn blocks(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        #[derive(serde::Serialize)]
        struct BlockInfo<'a> {
            id: usize,
            transitions: usize,
            episodes: Vec<usize>,
            history: &'a [mneme::memory::BlockEvent],
        }
        let blocks: Vec<BlockInfo> = self
            .inner
            .blocks()
            .iter()
            .map(|b| BlockInfo {
                id: b.id,
                transitions: b.data.rows(),
                episodes: b.history.iter().map(|e| e.episode).collect(),
                history: &b.history,
            })
            .collect();
        to_python(py, &blocks)
    }

    /// The memory's settings, as a dict.
    #[getter]
    fn config(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        to_python(py, self.inner.config())
    }

    fn __len__(&self) -> usize {
        self.inner.blocks().len()
    }

    fn __repr__(&self) -> String {
        format!("Memory(blocks={})", self.inner.blocks().len())
    }
}
