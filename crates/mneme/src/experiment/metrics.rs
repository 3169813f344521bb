//! From episode logs to the run record: per-episode summaries, block purity and the headline
//! metrics (success rate, redundant blocks, switch detection).

use std::collections::BTreeMap;

use crate::memory::{Decision, DecisionKind, MergeTest};
use crate::report::{
    BlockEnv, EpisodeKind, EpisodeSummary, MemoryAction, MemoryDecision, MemorySummary, Metrics,
    RunData, RunTiming, StepRecord, Summary, SwitchDetection, SwitchEpisode, resolve,
};

/// Everything one episode produced: what [`summarise`] turns into the run record. Any runner
/// fills it (the arm experiment's, or a caller's loop over its own system).
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct EpisodeRecord {
    /// The name of the episode's true dynamics (the schedule's entry, e.g. `e2`): the label
    /// the metrics score blocks against; the agent never sees it.
    pub env: String,
    /// Exploration or MPC.
    pub kind: EpisodeKind,
    /// The episode's goal vector.
    pub target: Vec<f64>,
    /// Its steps, in order.
    pub steps: Vec<StepRecord>,
    /// Seconds until the goal was first reached; `None` if it never was.
    pub time_to_target_s: Option<f64>,
    /// Distance to the goal at the end of the episode (the task's units).
    pub final_distance_m: f64,
    /// The memory's decision at the end of the episode.
    pub decision: Decision,
    /// The numerical faults met in the episode ([`crate::agent::Agent::faults`]).
    #[serde(default)]
    pub faults: Vec<String>,
}

/// What a run record says about the run beyond its episodes.
#[derive(Clone, Debug, PartialEq)]
pub struct RunInfo {
    /// The run's seed.
    pub seed: u64,
    /// Control period in seconds.
    pub dt_s: f64,
    /// Names of the state's components (the columns of `steps.csv`).
    pub state_names: Vec<String>,
    /// The arm's link lengths, for drawing postures; `None` for other systems.
    pub link_lengths: Option<Vec<f64>>,
    /// The memory's merge test (it orders the tests an insert reports).
    pub merge_test: MergeTest,
}

/// The blocks absorbed into others by the end of the first `episodes` episodes: absorbed id
/// -> the id it joined.
fn absorptions(logs: &[EpisodeRecord], episodes: usize) -> BTreeMap<usize, usize> {
    logs[..episodes]
        .iter()
        .flat_map(|l| &l.decision.absorbed)
        .map(|a| (a.block, a.into))
        .collect()
}

/// Transitions per environment in each block, after the first `episodes` episodes (an
/// absorbed block's in the block that absorbed it).
fn composition(logs: &[EpisodeRecord], episodes: usize) -> BTreeMap<usize, BTreeMap<&str, usize>> {
    let absorbed = absorptions(logs, episodes);
    let mut out: BTreeMap<usize, BTreeMap<&str, usize>> = BTreeMap::new();
    for log in &logs[..episodes] {
        *out.entry(resolve(&absorbed, log.decision.block))
            .or_default()
            .entry(log.env.as_str())
            .or_default() += log.steps.len();
    }
    out
}

/// Majority environment and its share of a block's transitions.
fn majority<'a>(counts: &BTreeMap<&'a str, usize>) -> Option<(&'a str, f64)> {
    let total: usize = counts.values().sum();
    counts
        .iter()
        .max_by_key(|(_, c)| **c)
        .map(|(v, c)| (*v, *c as f64 / total.max(1) as f64))
}

/// The record of one decision; an insert reports the p-values of the block the memory ranked
/// best (the one its reason names), by the same ordering ([`crate::memory::ChiSquareTest::compare`]).
fn decision_record(d: &Decision, test: MergeTest) -> MemoryDecision {
    let tests = d.tests.clone();
    let chosen = match d.action {
        DecisionKind::Merged => d.tests.iter().find(|t| t.block == d.block),
        DecisionKind::Inserted => d.tests.iter().max_by(|a, b| a.compare(b, test)),
    };
    MemoryDecision {
        action: match d.action {
            DecisionKind::Merged => MemoryAction::Merged,
            DecisionKind::Inserted => MemoryAction::Inserted,
        },
        block: d.block,
        p_forward: chosen.map(|t| t.p_forward),
        p_backward: chosen.map(|t| t.p_backward),
        tests,
        reason: d.reason.clone(),
        absorbed: d.absorbed.clone(),
    }
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

/// Episodes that follow a change into an environment seen before, with the first step from
/// which that environment's block (majority env among the blocks existing then) drives every
/// remaining step.
fn switch_detection(logs: &[EpisodeRecord]) -> SwitchDetection {
    let mut episodes = Vec::new();
    for e in 1..logs.len() {
        let env = logs[e].env.as_str();
        let changed = logs[e - 1].env != env;
        let remembered = logs[..e].iter().any(|l| l.env == env);
        if !(changed && remembered && logs[e].kind == EpisodeKind::Mpc) {
            continue;
        }
        let block = composition(logs, e)
            .into_iter()
            .filter_map(|(b, counts)| {
                majority(&counts)
                    .filter(|(v, _)| *v == env)
                    .map(|(_, share)| (b, share, counts.values().sum::<usize>()))
            })
            .max_by(|a, b| a.2.cmp(&b.2).then(a.1.total_cmp(&b.1)))
            .map(|(b, _, _)| b);
        let used: Vec<usize> = logs[e].steps.iter().map(|s| s.block).collect();
        let step = block.and_then(|b| {
            let first_other = used.iter().rposition(|&u| u != b);
            match first_other {
                None => Some(0),
                Some(i) if i + 1 < used.len() => Some(i + 1),
                Some(_) => None,
            }
        });
        let first_selected = block.and_then(|b| used.iter().position(|&u| u == b));
        episodes.push(SwitchEpisode {
            episode: e,
            env: env.to_string(),
            block,
            step,
            first_selected,
        });
    }
    let median = median(
        episodes
            .iter()
            .filter_map(|s| s.step.map(|t| t as f64))
            .collect(),
    );
    SwitchDetection { episodes, median }
}

/// Assembles the run record (`summary.json`'s metrics, blocks scored against each episode's
/// `env` label, and the steps) from the episodes in order and the run's wall-clock time.
pub fn summarise(info: RunInfo, logs: Vec<EpisodeRecord>, runtime_s: f64) -> RunData {
    let final_blocks = composition(&logs, logs.len());
    let block_envs: Vec<BlockEnv> = final_blocks
        .iter()
        .filter_map(|(b, counts)| {
            majority(counts).map(|(v, purity)| BlockEnv {
                block: *b,
                env: v.to_string(),
                purity,
            })
        })
        .collect();
    let distinct_envs = {
        let mut v: Vec<&str> = logs.iter().map(|l| l.env.as_str()).collect();
        v.sort();
        v.dedup();
        v.len()
    };
    let mpc: Vec<&EpisodeRecord> = logs.iter().filter(|l| l.kind == EpisodeKind::Mpc).collect();
    let success_rate = if mpc.is_empty() {
        f64::NAN
    } else {
        mpc.iter().filter(|l| l.time_to_target_s.is_some()).count() as f64 / mpc.len() as f64
    };
    let metrics = Metrics {
        success_rate,
        redundant_blocks: final_blocks.len() as i64 - distinct_envs as i64,
        switch_detection_steps: switch_detection(&logs),
    };
    let episodes = logs
        .iter()
        .enumerate()
        .map(|(index, l)| EpisodeSummary {
            index,
            env: l.env.clone(),
            kind: l.kind,
            target: l.target.clone(),
            success: l.time_to_target_s.is_some(),
            time_to_target_s: l.time_to_target_s,
            final_distance_m: l.final_distance_m,
            blocks_used: l.steps.iter().map(|s| s.block).collect(),
            memory_decision: decision_record(&l.decision, info.merge_test),
            faults: l.faults.clone(),
        })
        .collect();
    let summary = Summary {
        seed: info.seed,
        schedule: logs.iter().map(|l| l.env.clone()).collect(),
        link_lengths: info.link_lengths,
        dt_s: info.dt_s,
        episodes,
        memory: MemorySummary {
            blocks: final_blocks.len(),
            block_envs,
            absorbed: absorptions(&logs, logs.len()),
        },
        metrics,
    };
    let steps = logs.into_iter().flat_map(|l| l.steps).collect();
    RunData {
        summary,
        state_names: info.state_names,
        steps,
        timing: Some(RunTiming {
            runtime_s,
            episodes: Vec::new(),
        }),
        calibration: None,
    }
}
