//! Trajectory sampling: a dynamics model plus a task cost, as an [`Objective`] over action
//! sequences, split over worker threads deterministically.

use std::sync::atomic::{AtomicUsize, Ordering};

use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::model::{DynamicsModel, Scratch};
use super::planner::Objective;
use crate::env::Cost;
use crate::{Error, Result};

/// Settings of [`Rollout`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RolloutSettings {
    /// Particles P per action sequence (trajectory sampling); the cost is their mean.
    pub num_particles: usize,
    /// Weight of a terminal cost `stage_cost(s_H, 0, goal)` added to the summed stage costs.
    pub terminal_weight: f64,
    /// Worker threads; 0 = the available parallelism (the experiment runner also spreads the
    /// memory's per-step work over as many).
    pub threads: usize,
    /// The population is cut into this many chunks, each with its own random stream derived from
    /// the planner's; results depend on it but never on `threads`. Workers take chunks as they
    /// become free, so more chunks balance better when another process holds a core; the
    /// default 8 (12-13 sequences each at population 100) gave a median default-threads control
    /// step of 14.6 ms against 16.3 ms with 4 (p95 20 against 24), interleaved runs with the
    /// machine's load at 5, for about 0.2 ms more single-thread CPU (smaller batches).
    pub num_chunks: usize,
}

impl Default for RolloutSettings {
    fn default() -> Self {
        Self {
            num_particles: 5,
            terminal_weight: 0.0,
            threads: 0,
            num_chunks: 8,
        }
    }
}

impl RolloutSettings {
    /// The threads to use: `threads`, or the available parallelism for 0.
    pub fn resolved_threads(&self) -> usize {
        match self.threads {
            0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
            t => t,
        }
    }

    /// Checks every range; errors name the field.
    pub fn validate(&self) -> Result<()> {
        if self.num_particles == 0 {
            return Err(Error::config("num_particles", "must be at least 1"));
        }
        if self.num_chunks == 0 {
            return Err(Error::config("num_chunks", "must be at least 1"));
        }
        if !(self.terminal_weight.is_finite() && self.terminal_weight >= 0.0) {
            return Err(Error::config("terminal_weight", "must be finite and >= 0"));
        }
        Ok(())
    }
}

/// Buffers of one worker thread (grown on first use, reused afterwards).
#[derive(Debug, Default)]
struct Worker {
    states: Vec<f32>,
    next: Vec<f32>,
    actions: Vec<f32>,
    row_costs: Vec<f32>,
    terminal: Vec<f32>,
    /// Sequence costs of this worker's chunks, indexed by sequence.
    out: Vec<f32>,
    /// The chunks this worker ran in the current call.
    done: Vec<usize>,
    scratch: Scratch,
    error: Option<Error>,
}

fn grow(v: &mut Vec<f32>, len: usize) -> &mut [f32] {
    if v.len() < len {
        v.resize(len, 0.0);
    }
    &mut v[..len]
}

/// Rolls action sequences through a [`DynamicsModel`] and scores them with a [`Cost`]: the cost of
/// a sequence is the mean over particles of the summed stage costs `c(s_{t+1}, u_t, goal)`,
/// t = 0..H, plus `terminal_weight c(s_H, 0, goal)`.
#[derive(Debug)]
pub struct Rollout {
    s: RolloutSettings,
    workers: Vec<Worker>,
    start: Vec<f32>,
    goal: Vec<f32>,
}

impl Rollout {
    /// Validates the settings and sets up the workers.
    pub fn new(settings: RolloutSettings) -> Result<Self> {
        settings.validate()?;
        let workers = (0..settings.resolved_threads().min(settings.num_chunks))
            .map(|_| Worker::default())
            .collect();
        Ok(Self {
            s: settings,
            workers,
            start: Vec::new(),
            goal: Vec::new(),
        })
    }

    /// The settings in use.
    pub fn settings(&self) -> &RolloutSettings {
        &self.s
    }

    /// The objective of one control step: `model` and `task` from state `start` towards `goal`.
    pub fn objective<'a, M, T>(
        &'a mut self,
        model: &'a mut M,
        task: &'a T,
        start: &[f64],
        goal: &[f64],
    ) -> Result<RolloutObjective<'a, M, T>>
    where
        M: DynamicsModel + Sync + ?Sized,
        T: Cost + Sync + ?Sized,
    {
        crate::error::check_len("rollout start state", model.state_dim(), start.len())?;
        crate::error::check_len("rollout goal", task.goal_dim(), goal.len())?;
        crate::error::check_finite("rollout start state", start)?;
        self.start.clear();
        self.start.extend(start.iter().map(|&v| v as f32));
        self.goal.clear();
        self.goal.extend(goal.iter().map(|&v| v as f32));
        Ok(RolloutObjective {
            rollout: self,
            model,
            task,
        })
    }
}

/// [`Rollout`] bound to a model, a task, a start state and a goal: an [`Objective`].
pub struct RolloutObjective<'a, M: ?Sized, T: ?Sized> {
    rollout: &'a mut Rollout,
    model: &'a mut M,
    task: &'a T,
}

impl<M, T> Objective for RolloutObjective<'_, M, T>
where
    M: DynamicsModel + Sync + ?Sized,
    T: Cost + Sync + ?Sized,
{
    fn evaluate(
        &mut self,
        sequences: &[f32],
        horizon: usize,
        costs: &mut [f32],
        rng: &mut dyn RngCore,
    ) -> Result<()> {
        let n = costs.len();
        let d = horizon * self.model.action_dim();
        crate::error::check_len("rollout action sequences", n * d, sequences.len())?;
        if n == 0 {
            return Ok(());
        }
        let (p, np) = (self.model.state_dim(), self.rollout.s.num_particles);
        let seed = rng.next_u64();
        self.model.begin_rollout(np, rng)?;
        let job = Job {
            model: &*self.model,
            task: self.task,
            start: &self.rollout.start,
            goal: &self.rollout.goal,
            sequences,
            horizon,
            p,
            np,
            terminal_weight: self.rollout.s.terminal_weight as f32,
            seed,
            chunk: n.div_ceil(self.rollout.s.num_chunks.min(n)),
            n,
            next_chunk: AtomicUsize::new(0),
        };
        let workers = &mut self.rollout.workers;
        if workers.len() == 1 {
            job.run(&mut workers[0]);
        } else {
            std::thread::scope(|scope| {
                let (first, rest) = workers.split_at_mut(1);
                for worker in rest.iter_mut() {
                    let job = &job;
                    scope.spawn(move || job.run(worker));
                }
                job.run(&mut first[0]);
            });
        }
        // Clear every worker's error (not just the first) so none leaks into the next call.
        let mut error = None;
        for worker in workers.iter_mut() {
            if let Some(e) = worker.error.take() {
                error.get_or_insert(e);
            }
        }
        if let Some(e) = error {
            return Err(e);
        }
        for worker in workers.iter() {
            for &c in &worker.done {
                let r = c * job.chunk..((c + 1) * job.chunk).min(n);
                costs[r.clone()].copy_from_slice(&worker.out[r]);
            }
        }
        Ok(())
    }
}

/// One batch evaluation, shared read-only by the workers.
struct Job<'a, M: ?Sized, T: ?Sized> {
    model: &'a M,
    task: &'a T,
    start: &'a [f32],
    goal: &'a [f32],
    sequences: &'a [f32],
    horizon: usize,
    p: usize,
    np: usize,
    terminal_weight: f32,
    seed: u64,
    /// Sequences per chunk.
    chunk: usize,
    n: usize,
    /// The next chunk to hand out: workers take chunks as they become free, so a worker slowed
    /// down by other processes on its core does not hold the others up. Which worker runs a chunk
    /// never changes its result (its random stream is derived from the chunk index).
    next_chunk: AtomicUsize,
}

impl<M: DynamicsModel + ?Sized, T: Cost + ?Sized> Job<'_, M, T> {
    /// Runs chunks on `worker` until none is left, recording the first error.
    fn run(&self, worker: &mut Worker) {
        grow(&mut worker.out, self.n);
        worker.done.clear();
        let chunks = self.n.div_ceil(self.chunk);
        if worker.done.capacity() < chunks {
            worker.done.reserve(chunks);
        }
        loop {
            let c = self.next_chunk.fetch_add(1, Ordering::Relaxed);
            if c >= chunks {
                return;
            }
            worker.done.push(c);
            let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
            rng.set_stream(c as u64);
            let seqs = c * self.chunk..((c + 1) * self.chunk).min(self.n);
            if let Err(e) = self.run_chunk(worker, seqs, &mut rng) {
                worker.error = Some(e);
                return;
            }
        }
    }

    fn run_chunk(
        &self,
        w: &mut Worker,
        seqs: std::ops::Range<usize>,
        rng: &mut ChaCha8Rng,
    ) -> Result<()> {
        let (p, a, np) = (self.p, self.model.action_dim(), self.np);
        let d = self.horizon * a;
        let m = seqs.len();
        let rows = m * np;
        for row in grow(&mut w.states, rows * p).chunks_exact_mut(p) {
            row.copy_from_slice(self.start);
        }
        grow(&mut w.next, rows * p);
        grow(&mut w.actions, rows * a);
        grow(&mut w.row_costs, rows).fill(0.0);
        let my_seqs = &self.sequences[seqs.start * d..seqs.end * d];
        for t in 0..self.horizon {
            // Every particle block gets the same actions: gather block 0 from the sequences
            // (one short copy per sequence), then copy it whole into the other blocks.
            let (first, others) = w.actions[..rows * a].split_at_mut(m * a);
            for (dst, seq) in first.chunks_exact_mut(a).zip(my_seqs.chunks_exact(d)) {
                dst.copy_from_slice(&seq[t * a..(t + 1) * a]);
            }
            for block in others.chunks_exact_mut(m * a) {
                block.copy_from_slice(first);
            }
            let (s, u) = (&w.states[..rows * p], &w.actions[..rows * a]);
            let next = &mut w.next[..rows * p];
            self.model.step(s, u, np, next, &mut w.scratch, rng)?;
            let rc = &mut w.row_costs[..rows];
            self.task.add_stage_costs(next, u, self.goal, rc);
            std::mem::swap(&mut w.states, &mut w.next);
        }
        if self.terminal_weight > 0.0 {
            grow(&mut w.actions, rows * a).fill(0.0);
            let term = grow(&mut w.terminal, rows);
            term.fill(0.0);
            let s = &w.states[..rows * p];
            self.task
                .add_stage_costs(s, &w.actions[..rows * a], self.goal, term);
            for (c, t) in w.row_costs[..rows].iter_mut().zip(term.iter()) {
                *c += self.terminal_weight * t;
            }
        }
        let inv = 1.0 / np as f32;
        for (i, out) in w.out[seqs].iter_mut().enumerate() {
            *out = (0..np).map(|j| w.row_costs[j * m + i]).sum::<f32>() * inv;
        }
        Ok(())
    }
}
