//! Per-step model selection: every block scores the current episode's last W transitions by
//! its joint predictive log-likelihood, and the best block drives the next step. Optionally,
//! the block that plans does so with its last layer conditioned on the episode's transitions
//! so far (in-episode adaptation). That conditioning is brought up to date only for the block
//! that plans, when it plans: the same model as conditioning every block on every transition
//! (bit for bit), at the cost of one block's. The blocks' per-step work is independent, so it
//! is spread over threads (results do not depend on how many).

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
    /// The block's model conditioned on the episode's transitions it took, up to the last time
    /// it planned (when adapting; made the first time it plans).
    adapted: Option<WorldModel>,
    /// The episode's transitions (indices) it took since then, in order.
    unconditioned: Vec<usize>,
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
    /// The episode's transitions (model input, displacement; original units) when adapting.
    adaptation: Option<Transitions>,
}

/// The transitions of an episode, for the adaptation of the block that plans.
#[derive(Clone, Debug, Default)]
struct Transitions {
    inputs: Vec<Vec<f64>>,
    targets: Vec<Vec<f64>>,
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
                    unconditioned: Vec::new(),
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
            adaptation: None,
        })
    }

    /// Also conditions each block's last layer on the episode's transitions
    /// ([`WorldModel::condition`]) for [`Selector::planning_model`]. An error for a memory
    /// of ensemble blocks, whose members are used without their Bayesian last layer.
    pub fn with_adaptation(mut self, memory: &Memory) -> Result<Self> {
        for lane in &self.lanes {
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
        }
        self.adaptation = Some(Transitions::default());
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

    /// The model block `id` plans with: when adapting, its stored model conditioned on the
    /// episode's transitions it took (brought up to date now: a conditioning per transition
    /// since it last planned), else the stored one. A transition that fails to condition it (a
    /// numerical fault) is an error once and is then left out.
    pub fn planning_model<'a>(
        &'a mut self,
        memory: &'a Memory,
        id: usize,
    ) -> Result<&'a WorldModel> {
        let block = memory.block(id).ok_or(Error::NoBlock { id })?;
        let (Some(seen), Some(lane)) = (
            self.adaptation.as_ref(),
            self.lanes.iter_mut().find(|l| l.id == id),
        ) else {
            return Ok(&block.model);
        };
        let adapted = lane.adapted.get_or_insert_with(|| block.model.clone());
        let pending = std::mem::take(&mut lane.unconditioned);
        for (i, &t) in pending.iter().enumerate() {
            let conditioned = block
                .model
                .z_transition(&seen.inputs[t], &seen.targets[t], &mut lane.workspace)
                .and_then(|(rows, y_z)| adapted.condition_z(&rows, &y_z));
            if let Err(e) = conditioned {
                lane.unconditioned = pending[i + 1..].to_vec();
                return Err(e);
            }
        }
        Ok(adapted)
    }

    /// What drives the next step: the selected block and what it plans with (its planning
    /// model, [`Selector::planning_model`], or an ensemble block's members), or (no block)
    /// CUSUM's new-dynamics model.
    pub fn planning<'a>(
        &'a mut self,
        memory: &'a Memory,
    ) -> Result<(Option<usize>, Predictive<'a>)> {
        let Some(id) = self.selected() else {
            return match &self.cusum {
                Some(c) => Ok((None, Predictive::Bayesian(c.fresh_model()))),
                None => Err(Error::NoBlock { id: self.selected }),
            };
        };
        let block = memory.block(id).ok_or(Error::NoBlock { id })?;
        let predictive = if block.members.is_empty() {
            Predictive::Bayesian(self.planning_model(memory, id)?)
        } else {
            block.predictive()
        };
        Ok((Some(id), predictive))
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
        // The transition's index for the adaptation (kept only when adapting).
        let adapting = self.adaptation.as_mut().map(|seen| {
            seen.inputs.push(x.to_vec());
            seen.targets.push(y.to_vec());
            seen.inputs.len() - 1
        });
        let observe_lanes = |lanes: &mut [Lane]| -> Result<Vec<Score>> {
            lanes
                .iter_mut()
                .map(|lane| {
                    let block = memory
                        .block(lane.id)
                        .ok_or(Error::NoBlock { id: lane.id })?;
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
                        if adapting.is_some() {
                            // Checked before the window takes the row, so that a transition
                            // the block takes is one its adaptation can take.
                            block.model.check_conditioning(&rows, &y_z)?;
                        }
                        scorer.push_z(&block.model, &rows, &y_z)?;
                        lane.unconditioned.extend(adapting);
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
            // The first chunk on this thread, the others on threads of their own.
            std::thread::scope(|scope| {
                let mut chunks = self.lanes.chunks_mut(per_thread);
                let first = chunks.next();
                let handles: Vec<_> = chunks
                    .map(|chunk| scope.spawn(move || observe_lanes(chunk)))
                    .collect();
                let mut results = vec![first.map_or(Ok(Vec::new()), observe_lanes)];
                results.extend(handles.into_iter().map(|h| {
                    h.join().unwrap_or_else(|_| {
                        Err(Error::WorkerPanicked {
                            what: "per-step selection".into(),
                        })
                    })
                }));
                results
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
