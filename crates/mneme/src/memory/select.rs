//! Per-step model selection: every block scores the current episode's last W transitions by
//! its joint predictive log-likelihood, and the best block drives the next step. Optionally,
//! every block's last layer is also conditioned on each transition (in-episode adaptation), and
//! the selected block plans with its conditioned model. The blocks' per-step work is
//! independent, so it is spread over threads (results do not depend on how many).

use super::block::{ChangeDetection, Memory};
use super::cusum::Cusum;
use super::ensemble::EnsembleWindow;
use super::window::WindowScorer;
use crate::model::{Predictive, Workspace, WorldModel};
use crate::{Error, Result};

/// A block's window: its model's joint predictive, or an ensemble block's moment-matched
/// Gaussian.
#[derive(Clone, Debug)]
enum Scorer {
    Model(WindowScorer),
    Ensemble(EnsembleWindow),
}

impl Scorer {
    /// Transitions in the window.
    fn len(&self) -> usize {
        match self {
            Self::Model(s) => s.len(),
            Self::Ensemble(s) => s.len(),
        }
    }
}

/// One block's per-episode state.
#[derive(Clone, Debug)]
struct Lane {
    id: usize,
    scorer: Scorer,
    /// The block's model conditioned on the episode's transitions so far (when adapting).
    adapted: Option<WorldModel>,
    workspace: Workspace,
}

/// Window scorers (and adapted models) for every block of a memory, for one episode.
#[derive(Clone, Debug)]
pub struct Selector {
    lanes: Vec<Lane>,
    selected: usize,
    min_window: usize,
    threads: usize,
    /// The CUSUM detector, when the memory detects changes that way (the windows then hold
    /// one transition: each block's one-step density).
    cusum: Option<Cusum>,
}

impl Selector {
    /// Starts an episode: empty windows, the memory's last-used block selected, no adaptation,
    /// one thread.
    pub fn new(memory: &Memory) -> Result<Self> {
        let selected = memory
            .last_used()
            .ok_or_else(|| Error::config("memory", "selection needs at least one block"))?;
        let config = memory.config();
        let cusum = config.change_detection == ChangeDetection::Cusum;
        let window = if cusum { 1 } else { config.window };
        let lanes: Vec<Lane> = memory
            .blocks()
            .iter()
            .map(|b| {
                let scorer = if b.members.is_empty() {
                    Scorer::Model(
                        WindowScorer::for_model(&b.model, window)?
                            .with_likelihood(config.window_likelihood),
                    )
                } else {
                    Scorer::Ensemble(EnsembleWindow::new(
                        b.members.len() + 1,
                        b.model.output_dim(),
                        window,
                    )?)
                };
                Ok(Lane {
                    id: b.id,
                    scorer,
                    adapted: None,
                    workspace: Workspace::default(),
                })
            })
            .collect::<Result<_>>()?;
        let cusum = if cusum {
            let lane = lanes
                .iter()
                .position(|l| l.id == selected)
                .ok_or(Error::NoBlock { id: selected })?;
            let model = &memory
                .block(selected)
                .ok_or(Error::NoBlock { id: selected })?
                .model;
            Some(Cusum::new(
                model,
                lanes.len(),
                lane,
                config.p_value_threshold,
            )?)
        } else {
            None
        };
        Ok(Self {
            lanes,
            selected,
            min_window: config.min_window,
            threads: 1,
            cusum,
        })
    }

    /// Also conditions every block's last layer on each observed transition
    /// ([`WorldModel::condition`]), for [`Selector::planning_model`]. An error for a memory
    /// of ensemble blocks, whose members are used without their Bayesian last layer.
    pub fn with_adaptation(mut self, memory: &Memory) -> Result<Self> {
        for lane in &mut self.lanes {
            let block = memory
                .block(lane.id)
                .ok_or(Error::NoBlock { id: lane.id })?;
            if !block.members.is_empty() {
                return Err(Error::config(
                    "adapt_in_episode",
                    format!(
                        "block {} is an ensemble (memory.ensemble > 1), whose members are \
                         used without the Bayesian last layer that adaptation conditions",
                        block.id
                    ),
                ));
            }
            lane.adapted = Some(block.model.clone());
        }
        Ok(self)
    }

    /// Spreads the blocks' per-step work over up to `threads` threads (at least one).
    pub fn with_threads(mut self, threads: usize) -> Self {
        self.threads = threads.max(1);
        self
    }

    /// The block that drives the next step; `None` while CUSUM's new-dynamics hypothesis does.
    pub fn selected(&self) -> Option<usize> {
        match &self.cusum {
            Some(c) if c.active().is_none() => None,
            _ => Some(self.selected),
        }
    }

    /// Block ids in scoring order.
    pub fn block_ids(&self) -> impl Iterator<Item = usize> + '_ {
        self.lanes.iter().map(|l| l.id)
    }

    /// The model block `id` plans with: its adapted model when adapting, else the stored one.
    pub fn planning_model<'a>(&'a self, memory: &'a Memory, id: usize) -> Result<&'a WorldModel> {
        if let Some(m) = self
            .lanes
            .iter()
            .find(|l| l.id == id)
            .and_then(|l| l.adapted.as_ref())
        {
            return Ok(m);
        }
        memory
            .block(id)
            .map(|b| &b.model)
            .ok_or(Error::NoBlock { id })
    }

    /// What drives the next step: the selected block and what it plans with (its planning
    /// model, [`Selector::planning_model`], or an ensemble block's members), or (no block)
    /// CUSUM's new-dynamics model.
    pub fn planning<'a>(&'a self, memory: &'a Memory) -> Result<(Option<usize>, Predictive<'a>)> {
        match (self.selected(), &self.cusum) {
            (Some(id), _) => {
                let block = memory.block(id).ok_or(Error::NoBlock { id })?;
                let predictive = if block.members.is_empty() {
                    Predictive::Bayesian(self.planning_model(memory, id)?)
                } else {
                    block.predictive()
                };
                Ok((Some(id), predictive))
            }
            (None, Some(c)) => Ok((None, Predictive::Bayesian(c.fresh_model()))),
            (None, None) => Err(Error::NoBlock { id: self.selected }),
        }
    }

    /// CUSUM's end-of-episode verdict: the active block (`None`: new dynamics, insert) and why.
    /// `None` when changes are detected by the window (the merge test decides).
    pub fn verdict(&self) -> Option<(Option<usize>, String)> {
        let c = self.cusum.as_ref()?;
        let reason = c.reason(|lane| format!("block {}", self.lanes[lane].id));
        Some((c.active().map(|lane| self.lanes[lane].id), reason))
    }

    /// Adds the transition `(x, y)` (model input, state displacement; original units) to every
    /// block's window (and adapted model), re-selects, and returns each block's [`Score`] (in
    /// [`Selector::block_ids`] order). A block whose model meets a numerical fault on the
    /// transition (a non-finite feature, prediction or likelihood, a covariance that does not
    /// factor) skips the step: its window and adapted model stay as they were, it is not
    /// selected for it, and its score says why. Other errors end the step.
    pub fn observe(&mut self, memory: &Memory, x: &[f64], y: &[f64]) -> Result<Vec<Score>> {
        let per_thread = self.lanes.len().div_ceil(self.threads).max(1);
        let observe_lanes = |lanes: &mut [Lane]| -> Result<Vec<Score>> {
            lanes
                .iter_mut()
                .map(|lane| {
                    let block = memory
                        .block(lane.id)
                        .ok_or(Error::NoBlock { id: lane.id })?;
                    // One forward pass for the window and the adaptation: the adapted model
                    // is a copy of this block's model with another last layer.
                    let step = |lane: &mut Lane| -> Result<f64> {
                        let scorer = match &mut lane.scorer {
                            Scorer::Model(scorer) => scorer,
                            Scorer::Ensemble(window) => {
                                let members = block.ensemble();
                                window.push_transition(&members, x, y, &mut lane.workspace)?;
                                return window.log_likelihood();
                            }
                        };
                        let (rows, y_z) = block.model.z_transition(x, y, &mut lane.workspace)?;
                        if let Some(m) = &lane.adapted {
                            // Checked before the window takes the row, so that a fault leaves
                            // both as they were.
                            m.check_conditioning(&rows, &y_z)?;
                        }
                        scorer.push_z(&block.model, &rows, &y_z)?;
                        if let Some(m) = &mut lane.adapted {
                            m.condition_z(&rows, &y_z)?;
                        }
                        scorer.log_likelihood()
                    };
                    match step(lane) {
                        Ok(ll) => Ok(Ok(ll)),
                        Err(e) if e.is_numerical() => {
                            Ok(Err(format!("block {} skipped the step: {e}", lane.id)))
                        }
                        Err(e) => Err(e),
                    }
                })
                .collect()
        };
        let results: Vec<Result<Vec<Score>>> = if self.threads == 1 || self.lanes.len() < 2 {
            vec![observe_lanes(&mut self.lanes)]
        } else {
            std::thread::scope(|scope| {
                let handles: Vec<_> = self
                    .lanes
                    .chunks_mut(per_thread)
                    .map(|chunk| scope.spawn(move || observe_lanes(chunk)))
                    .collect();
                handles
                    .into_iter()
                    .map(|h| {
                        h.join().unwrap_or_else(|_| {
                            Err(Error::WorkerPanicked {
                                what: "per-step selection".into(),
                            })
                        })
                    })
                    .collect()
            })
        };
        let mut scores = Vec::with_capacity(self.lanes.len());
        for r in results {
            scores.extend(r?);
        }
        let lls: Vec<Option<f64>> = scores.iter().map(|s| s.as_ref().ok().copied()).collect();
        if let Some(c) = &mut self.cusum {
            c.observe(&lls, x, y)?;
            if let Some(lane) = c.active() {
                self.selected = self.lanes[lane].id;
            }
            return Ok(scores);
        }
        let filled = self.lanes.first().map_or(0, |l| l.scorer.len());
        if filled >= self.min_window {
            let best = lls
                .iter()
                .enumerate()
                .filter_map(|(i, ll)| ll.map(|v| (i, v)))
                .max_by(|a, b| a.1.total_cmp(&b.1));
            if let Some((i, _)) = best {
                self.selected = self.lanes[i].id;
            }
        }
        Ok(scores)
    }
}

/// One block's score of a transition: its window log-likelihood (nats), or why it skipped the
/// step (a numerical fault of its model there).
pub type Score = std::result::Result<f64, String>;
