//! Per-step model selection: every block scores the current episode's last W transitions by
//! its joint predictive log-likelihood, and the best block drives the next step.

use super::block::Memory;
use super::window::WindowScorer;
use crate::model::Workspace;
use crate::{Error, Result};

/// Window scorers for every block of a memory, for one episode.
#[derive(Clone, Debug)]
pub struct Selector {
    ids: Vec<usize>,
    scorers: Vec<WindowScorer>,
    selected: usize,
    min_window: usize,
    workspace: Workspace,
}

impl Selector {
    /// Starts an episode: empty windows, the memory's last-used block selected.
    pub fn new(memory: &Memory) -> Result<Self> {
        let selected = memory
            .last_used()
            .ok_or_else(|| Error::config("memory", "selection needs at least one block"))?;
        let window = memory.config().window;
        let mut ids = Vec::new();
        let mut scorers = Vec::new();
        for b in memory.blocks() {
            ids.push(b.id);
            scorers.push(b.model.window_scorer(window)?);
        }
        Ok(Self {
            ids,
            scorers,
            selected,
            min_window: memory.config().min_window,
            workspace: Workspace::default(),
        })
    }

    /// The block that drives the next step.
    pub fn selected(&self) -> usize {
        self.selected
    }

    /// Block ids in scoring order.
    pub fn block_ids(&self) -> &[usize] {
        &self.ids
    }

    /// Adds the transition `(x, y)` (model input, state displacement; original units) to every
    /// block's window, re-selects, and returns each block's window log-likelihood (in
    /// [`Selector::block_ids`] order).
    pub fn observe(&mut self, memory: &Memory, x: &[f64], y: &[f64]) -> Result<Vec<f64>> {
        let mut lls = Vec::with_capacity(self.ids.len());
        for (id, scorer) in self.ids.iter().zip(&mut self.scorers) {
            let block = memory
                .block(*id)
                .ok_or_else(|| Error::config("memory", format!("block {id} is gone")))?;
            block.model.push_window(scorer, x, y, &mut self.workspace)?;
            lls.push(scorer.log_likelihood()?);
        }
        let filled = self.scorers.first().map_or(0, WindowScorer::len);
        if filled >= self.min_window {
            if let Some((i, _)) = lls.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)) {
                self.selected = self.ids[i];
            }
        }
        Ok(lls)
    }
}
