//! The multi-run table: the memory's figures of many run folders (seeds, configs) gathered
//! into one row, as Markdown and JSON (`mneme table`).
//!
//! Per run, from its `summary.json`: blocks; redundant blocks (blocks minus environments met);
//! merges across environments (an episode merged into a block whose majority environment is
//! not the episode's); false inserts (an episode inserted while a block of its environment
//! existed); the smallest block purity; success of MPC episodes; success after each
//! environment's first two visits (a visit is an episode in that environment, episode 0
//! included); the median switch-detection steps. A row gives the median over runs with the
//! range, and pooled counts.

use std::collections::BTreeMap;

use serde::Serialize;

use super::record::{EpisodeKind, MemoryAction, Summary};

/// Purity every block of a run must reach for the run to count as pure (`>= 0.95`).
pub const PURE: f64 = 0.95;

/// A count of successes out of trials.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Count {
    /// Successes.
    pub ok: usize,
    /// Trials.
    pub n: usize,
}

impl Count {
    /// The two counts pooled.
    pub(crate) fn add(self, other: Count) -> Count {
        Count {
            ok: self.ok + other.ok,
            n: self.n + other.n,
        }
    }

    /// `ok / n`, `None` without trials.
    pub fn rate(self) -> Option<f64> {
        (self.n > 0).then(|| self.ok as f64 / self.n as f64)
    }
}

/// The figures of one run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunFigures {
    /// Where the run came from (its folder), as given.
    pub run: String,
    /// The run's seed.
    pub seed: u64,
    /// Blocks at the end.
    pub blocks: usize,
    /// Blocks minus environments met (negative: environments share a block).
    pub redundant: i64,
    /// Episodes merged into a block whose majority environment is another, directly or when
    /// the block they were inserted as was absorbed (`memory.consolidate`).
    pub cross_merges: usize,
    /// Episodes inserted as a new block while a block of their environment existed.
    pub false_inserts: usize,
    /// The smallest purity of any block (`None` without blocks).
    pub min_purity: Option<f64>,
    /// MPC episodes that reached the target.
    pub mpc_success: Count,
    /// MPC episodes after each environment's first two visits that reached the target.
    pub late_success: Count,
    /// Median steps to re-engage a remembered block after a switch (`None`: no such episode).
    pub detection_median: Option<f64>,
}

impl RunFigures {
    /// The figures of the run whose summary is `summary`, labelled `run`.
    pub fn of(run: impl Into<String>, summary: &Summary) -> Self {
        let env_of = |block: usize| summary.memory.env_of(block);
        let (mut cross_merges, mut false_inserts) = (0, 0);
        let mut existing: Vec<usize> = Vec::new();
        let mut visits: BTreeMap<&str, usize> = BTreeMap::new();
        let (mut mpc_success, mut late_success) = (Count::default(), Count::default());
        for e in &summary.episodes {
            let env = e.env.as_str();
            let seen = visits.entry(env).or_default();
            *seen += 1;
            if e.kind == EpisodeKind::Mpc {
                let this = Count {
                    ok: usize::from(e.success),
                    n: 1,
                };
                mpc_success = mpc_success.add(this);
                if *seen > 2 {
                    late_success = late_success.add(this);
                }
            }
            let d = &e.memory_decision;
            match d.action {
                MemoryAction::Merged if env_of(d.block) != Some(env) => cross_merges += 1,
                MemoryAction::Inserted => {
                    if existing.iter().any(|&b| env_of(b) == Some(env)) {
                        false_inserts += 1;
                    }
                    // A block absorbed later joined another block's episodes.
                    let absorbed = summary.memory.final_block(d.block) != d.block;
                    if absorbed && env_of(d.block) != Some(env) {
                        cross_merges += 1;
                    }
                    existing.push(d.block);
                }
                MemoryAction::Merged => {}
            }
        }
        let min_purity = summary
            .memory
            .block_envs
            .iter()
            .map(|b| b.purity)
            .reduce(f64::min);
        Self {
            run: run.into(),
            seed: summary.seed,
            blocks: summary.memory.blocks,
            redundant: summary.metrics.redundant_blocks,
            cross_merges,
            false_inserts,
            min_purity,
            mpc_success,
            late_success,
            detection_median: summary.metrics.switch_detection_steps.median,
        }
    }
}

/// Median and range of some values.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Spread {
    /// The median (the mean of the middle two for an even count).
    pub median: f64,
    /// The smallest value.
    pub min: f64,
    /// The largest value.
    pub max: f64,
}

impl Spread {
    /// The spread of `values`, `None` when empty.
    pub fn of(values: impl IntoIterator<Item = f64>) -> Option<Self> {
        let mut v: Vec<f64> = values.into_iter().collect();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        let n = v.len();
        let median = if n % 2 == 1 {
            v[n / 2]
        } else {
            0.5 * (v[n / 2 - 1] + v[n / 2])
        };
        Some(Self {
            median,
            min: v[0],
            max: v[n - 1],
        })
    }
}

/// One row of the table: a set of runs gathered.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TableRow {
    /// The row's label.
    pub label: String,
    /// Runs gathered.
    pub runs: usize,
    /// Blocks per run.
    pub blocks: Option<Spread>,
    /// Redundant blocks, summed over runs.
    pub redundant_total: i64,
    /// Redundant blocks per run.
    pub redundant: Option<Spread>,
    /// Merges across environments, summed over runs.
    pub cross_merges: usize,
    /// False inserts, summed over runs.
    pub false_inserts: usize,
    /// Runs whose every block is at least [`PURE`] pure.
    pub pure_runs: usize,
    /// MPC episodes that reached the target, pooled.
    pub mpc_success: Count,
    /// Late MPC episodes (after each environment's first two visits) that reached it, pooled.
    pub late_success: Count,
    /// The runs' median detection steps (runs without a return left out).
    pub detection: Option<Spread>,
    /// Every run's figures.
    pub per_run: Vec<RunFigures>,
}

impl TableRow {
    /// The row of `runs`, labelled `label`.
    pub fn new(label: impl Into<String>, runs: Vec<RunFigures>) -> Self {
        let spread = |f: &dyn Fn(&RunFigures) -> Option<f64>| Spread::of(runs.iter().filter_map(f));
        Self {
            label: label.into(),
            runs: runs.len(),
            blocks: spread(&|r| Some(r.blocks as f64)),
            redundant_total: runs.iter().map(|r| r.redundant).sum(),
            redundant: spread(&|r| Some(r.redundant as f64)),
            cross_merges: runs.iter().map(|r| r.cross_merges).sum(),
            false_inserts: runs.iter().map(|r| r.false_inserts).sum(),
            pure_runs: runs
                .iter()
                .filter(|r| r.min_purity.is_none_or(|p| p >= PURE))
                .count(),
            mpc_success: runs
                .iter()
                .fold(Count::default(), |c, r| c.add(r.mpc_success)),
            late_success: runs
                .iter()
                .fold(Count::default(), |c, r| c.add(r.late_success)),
            detection: spread(&|r| r.detection_median),
            per_run: runs,
        }
    }

    /// The Markdown header of [`Self::markdown`] rows (two lines, no trailing newline).
    pub fn markdown_header() -> &'static str {
        "| runs | blocks | redundant | merges across envs | false inserts | every block >= 95% pure \
         | success of MPC episodes | after two visits | switch detection, median steps |\n\
         | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
    }

    /// The row as one Markdown table line (no trailing newline).
    pub fn markdown(&self) -> String {
        let spread = |s: Option<Spread>| {
            s.map_or("-".to_string(), |s| {
                format!("{} ({}-{})", s.median, s.min, s.max)
            })
        };
        let pooled = |c: Count| {
            c.rate().map_or("-".to_string(), |r| {
                format!("{:.0}% ({} of {})", 100.0 * r, c.ok, c.n)
            })
        };
        format!(
            "| {} ({} runs) | {} | {} total, {} | {} | {} | {} of {} | {} | {} | {} |",
            self.label,
            self.runs,
            spread(self.blocks),
            self.redundant_total,
            spread(self.redundant),
            self.cross_merges,
            self.false_inserts,
            self.pure_runs,
            self.runs,
            pooled(self.mpc_success),
            pooled(self.late_success),
            spread(self.detection)
        )
    }
}

#[cfg(test)]
mod tests {
    use super::super::record::{
        BlockEnv, EpisodeSummary, MemoryDecision, MemorySummary, Metrics, SwitchDetection,
    };
    use super::*;

    /// A summary from `(env, kind is MPC, success, action, block)` per episode, its blocks'
    /// majority environments and purities, and the detection median.
    fn summary(
        episodes: &[(&str, bool, bool, MemoryAction, usize)],
        blocks: &[(&str, f64)],
        detection: Option<f64>,
    ) -> Summary {
        Summary {
            seed: 3,
            schedule: episodes.iter().map(|e| e.0.to_string()).collect(),
            link_lengths: None,
            dt_s: 0.01,
            episodes: episodes
                .iter()
                .enumerate()
                .map(
                    |(index, &(env, mpc, success, action, block))| EpisodeSummary {
                        index,
                        env: env.into(),
                        kind: if mpc {
                            EpisodeKind::Mpc
                        } else {
                            EpisodeKind::Explore
                        },
                        target: vec![0.0],
                        success,
                        time_to_target_s: None,
                        final_distance_m: 0.0,
                        blocks_used: vec![],
                        memory_decision: MemoryDecision {
                            action,
                            block,
                            p_forward: None,
                            p_backward: None,
                            tests: vec![],
                            reason: String::new(),
                            absorbed: Vec::new(),
                        },
                        faults: Vec::new(),
                    },
                )
                .collect(),
            memory: MemorySummary {
                blocks: blocks.len(),
                block_envs: blocks
                    .iter()
                    .enumerate()
                    .map(|(block, &(env, purity))| BlockEnv {
                        block,
                        env: env.into(),
                        purity,
                    })
                    .collect(),
                absorbed: Default::default(),
            },
            metrics: Metrics {
                success_rate: f64::NAN,
                redundant_blocks: blocks.len() as i64 - 2,
                switch_detection_steps: SwitchDetection {
                    episodes: vec![],
                    median: detection,
                },
            },
        }
    }

    /// Absorbed blocks (`memory.consolidate`) count where their episodes ended up.
    #[test]
    fn an_absorbed_block_counts_in_the_block_that_absorbed_it() {
        use MemoryAction::Inserted;
        // a, b, a, b: the second a is inserted as block 2 and absorbed into block 0 (a), the
        // second b as block 3 and absorbed into block 0 too: a merge across environments.
        let mut c = summary(
            &[
                ("a", false, false, Inserted, 0),
                ("b", true, false, Inserted, 1),
                ("a", true, true, Inserted, 2),
                ("b", true, true, Inserted, 3),
            ],
            &[("a", 0.75), ("b", 1.0)],
            None,
        );
        c.memory.absorbed = BTreeMap::from([(2, 0), (3, 0)]);
        assert_eq!(c.memory.final_block(3), 0);
        assert_eq!(c.memory.env_of(3), Some("a"));
        let f = RunFigures::of("C", &c);
        assert_eq!((f.cross_merges, f.false_inserts), (1, 2));
    }

    /// Two runs whose figures are counted by hand.
    #[test]
    fn a_known_pair_of_runs_gives_the_hand_counted_row() {
        use MemoryAction::{Inserted, Merged};
        // Run A: a, a, a, b, b, a, b. Block 0 (a), block 1 (b); e4 (b) merges into block 1,
        // e6 (b) merges into block 0: a merge across environments.
        let a = summary(
            &[
                ("a", false, false, Inserted, 0),
                ("a", true, true, Merged, 0),
                ("a", true, false, Merged, 0),
                ("b", true, false, Inserted, 1),
                ("b", true, true, Merged, 1),
                ("a", true, true, Merged, 0),
                ("b", true, true, Merged, 0),
            ],
            &[("a", 0.8), ("b", 1.0)],
            Some(2.0),
        );
        // Run B: a, b, a, b. A second block of a is inserted at e2 (a false insert).
        let b = summary(
            &[
                ("a", false, false, Inserted, 0),
                ("b", true, false, Inserted, 1),
                ("a", true, true, Inserted, 2),
                ("b", true, true, Merged, 1),
            ],
            &[("a", 1.0), ("b", 1.0), ("a", 1.0)],
            None,
        );
        let (fa, fb) = (RunFigures::of("A", &a), RunFigures::of("B", &b));
        assert_eq!((fa.cross_merges, fa.false_inserts), (1, 0));
        assert_eq!((fb.cross_merges, fb.false_inserts), (0, 1));
        // A: 6 MPC episodes, 4 reached; late = a's 3rd and 4th visits (e2 missed, e5 reached)
        // and b's 3rd (e6 reached).
        assert_eq!(fa.mpc_success, Count { ok: 4, n: 6 });
        assert_eq!(fa.late_success, Count { ok: 2, n: 3 });
        assert_eq!(fb.late_success, Count { ok: 0, n: 0 });
        assert_eq!(fa.min_purity, Some(0.8));
        let row = TableRow::new("pair", vec![fa, fb]);
        assert_eq!(row.pure_runs, 1);
        assert_eq!(row.redundant_total, 1);
        assert_eq!(
            row.markdown(),
            "| pair (2 runs) | 2.5 (2-3) | 1 total, 0.5 (0-1) | 1 | 1 | 1 of 2 | 67% (6 of 9) \
             | 67% (2 of 3) | 2 (2-2) |"
        );
        let empty = TableRow::new("none", vec![]);
        assert_eq!(
            empty.markdown(),
            "| none (0 runs) | - | 0 total, - | 0 | 0 | 0 of 0 | - | - | - |"
        );
    }
}
