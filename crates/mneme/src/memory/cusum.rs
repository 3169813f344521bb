//! CUSUM change detection, as in MBCD (Alegre et al. 2021), the `cusum` baseline of the
//! window argmax: one hypothesis is active; every other hypothesis h keeps the statistic
//! S_h = max(0, S_h + log p_h(y_t) - log p_active(y_t)) of one-step predictive log-densities,
//! and when the largest exceeds the threshold h* it becomes active and every S restarts at 0.
//! The hypotheses are the memory's blocks and *new dynamics*: the network of the block active
//! at the episode's start with a last layer that has seen nothing, conditioned on each
//! transition after scoring it (its density is prequential, so it gains no credit for data it
//! has seen). At the episode's end the active hypothesis decides: its block takes the episode,
//! or new dynamics insert it.
//!
//! h* = -ln(alpha), alpha the memory's `p_value_threshold` (0.05: 3.0 nats): by Wald's
//! inequality a likelihood ratio of a true hypothesis against the active one, started at 1,
//! ever reaches 1 / alpha with probability at most alpha, so each excursion of S_h falsely
//! alarms with probability at most alpha when the active hypothesis is the true one.

use super::window::WindowScorer;
use crate::model::{Workspace, WorldModel};
use crate::{Error, Result};

/// The CUSUM state of one episode.
#[derive(Clone, Debug)]
pub(crate) struct Cusum {
    /// h*, nats.
    threshold: f64,
    /// The new-dynamics hypothesis: its model, conditioned on the episode so far.
    fresh: WorldModel,
    /// A window of one transition over `fresh`, for its one-step density.
    scorer: WindowScorer,
    workspace: Workspace,
    /// S per hypothesis: the blocks in the selector's lane order, then new dynamics.
    stats: Vec<f64>,
    /// The active hypothesis (an index into `stats`).
    active: usize,
    /// (step, hypothesis) of every change of the active hypothesis (steps counted from 1).
    switches: Vec<(usize, usize)>,
    steps: usize,
}

impl Cusum {
    /// Starts an episode over `blocks` block hypotheses with block `active` (a lane index)
    /// active, whose `model` gives new dynamics their network; `alpha` in (0, 1) sets h*.
    pub(crate) fn new(
        model: &WorldModel,
        blocks: usize,
        active: usize,
        alpha: f64,
    ) -> Result<Self> {
        if !(alpha > 0.0 && alpha < 1.0) || active >= blocks {
            return Err(Error::config(
                "memory.change_detection",
                format!("CUSUM needs alpha in (0, 1) and an active block, got {alpha}, {active}"),
            ));
        }
        Ok(Self {
            threshold: -alpha.ln(),
            fresh: model.with_prior_last_layer()?,
            scorer: WindowScorer::for_model(model, 1)?,
            workspace: Workspace::default(),
            stats: vec![0.0; blocks + 1],
            active,
            switches: Vec::new(),
            steps: 0,
        })
    }

    /// One transition `(x, y)` (original units) with each block's one-step log-density `lls`
    /// (lane order; `None` for a block that skipped the step): scores new dynamics, then
    /// conditions them on it, updates every S and switches when one exceeds h*. A skipped
    /// block's S keeps its value; when the active hypothesis has no density, the one with the
    /// highest density becomes active. New dynamics meeting a numerical fault have no density
    /// for the step either. Returns new dynamics' log-density.
    pub(crate) fn observe(
        &mut self,
        lls: &[Option<f64>],
        x: &[f64],
        y: &[f64],
    ) -> Result<Option<f64>> {
        crate::error::check_len("CUSUM block log-densities", self.stats.len() - 1, lls.len())?;
        let fresh = match self.score_fresh(x, y) {
            Ok(ll) => Some(ll),
            Err(e) if e.is_numerical() => None,
            Err(e) => return Err(e),
        };
        let density = |h: usize| if h < lls.len() { lls[h] } else { fresh };
        self.steps += 1;
        let Some(reference) = density(self.active) else {
            // An active hypothesis that cannot score the step is not kept: the best of those
            // that can takes over.
            let best = (0..self.stats.len())
                .filter_map(|h| density(h).map(|ll| (h, ll)))
                .max_by(|a, b| a.1.total_cmp(&b.1));
            if let Some((h, _)) = best {
                self.activate(h);
            }
            return Ok(fresh);
        };
        for (h, s) in self.stats.iter_mut().enumerate() {
            *s = match density(h) {
                _ if h == self.active => 0.0,
                Some(ll) => (*s + ll - reference).max(0.0),
                None => *s,
            };
        }
        let best = self
            .stats
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map(|(h, s)| (h, *s));
        if let Some((h, _)) = best.filter(|&(_, s)| s > self.threshold) {
            self.activate(h);
        }
        Ok(fresh)
    }

    /// Makes hypothesis `h` active, every S restarting at 0.
    fn activate(&mut self, h: usize) {
        self.active = h;
        self.stats.fill(0.0);
        self.switches.push((self.steps, h));
    }

    /// New dynamics' one-step density of `(x, y)`, then their conditioning on it.
    fn score_fresh(&mut self, x: &[f64], y: &[f64]) -> Result<f64> {
        let (rows, y_z) = self.fresh.z_transition(x, y, &mut self.workspace)?;
        self.fresh.check_conditioning(&rows, &y_z)?;
        self.scorer.clear();
        self.scorer.push_z(&self.fresh, &rows, &y_z)?;
        let ll = self.scorer.log_likelihood()?;
        self.fresh.condition_z(&rows, &y_z)?;
        Ok(ll)
    }

    /// The active block's lane index, `None` while new dynamics are active.
    pub(crate) fn active(&self) -> Option<usize> {
        (self.active < self.stats.len() - 1).then_some(self.active)
    }

    /// The new-dynamics hypothesis's model (what plans while it is active).
    pub(crate) fn fresh_model(&self) -> &WorldModel {
        &self.fresh
    }

    /// Why the active hypothesis is what it is, with `name` naming a lane's block.
    pub(crate) fn reason(&self, name: impl Fn(usize) -> String) -> String {
        let what = |h: usize| {
            if h < self.stats.len() - 1 {
                name(h)
            } else {
                "new dynamics".to_string()
            }
        };
        let history = if self.switches.is_empty() {
            "no CUSUM statistic passed the threshold in the episode".to_string()
        } else {
            let moves: Vec<String> = self
                .switches
                .iter()
                .map(|&(t, h)| format!("{} at step {t}", what(h)))
                .collect();
            format!("switched to {}", moves.join(", then "))
        };
        format!(
            "CUSUM (threshold {:.2} nats): {} active at the end; {history}",
            self.threshold,
            what(self.active)
        )
    }
}
