//! A small synthetic run record for tests and for trying the report out (the cargo feature
//! `bench`).
//!
//! Nothing here is simulated or learned: the postures are smooth interpolations and the
//! likelihoods are made up to tell the paper's story (8 episodes, 3 blocks).

use super::record::{
    BlockEnv, ChiSquareTest, EpisodeKind, EpisodeSummary, MemoryAction, MemoryDecision,
    MemorySummary, Metrics, RunData, RunTiming, Summary, SwitchDetection, SwitchEpisode,
};
use super::steps::StepRecord;
use crate::env::arm::kinematics::end_effector;

/// Control period of the synthetic run, seconds.
const DT: f64 = 0.01;
const STEPS: usize = 60;
const LENGTHS: [f64; 3] = [0.40, 0.30, 0.20];
const Q0: [f64; 3] = [0.2, 0.9, 0.6];

/// One synthetic episode: environment, block of that environment, reached at this step
/// (or never), and the blocks selected (first `switch_after` steps use `early_block`).
struct Plan {
    env: &'static str,
    kind: EpisodeKind,
    reach_step: Option<usize>,
    early_block: Option<(usize, usize)>,
    block: usize,
    blocks_existing: usize,
    decision: (MemoryAction, usize),
}

/// A synthetic 8-episode run with 3 blocks: e1 (exploration, then two MPC episodes), e2 three
/// times (the first with only block 0, missed; a new block 1 reaches after), back to e1 (block 1
/// for 2 steps, then block 0 re-engaged), then e3 (missed, block 2 inserted).
pub fn sample_run() -> RunData {
    use EpisodeKind::{Explore, Mpc};
    use MemoryAction::{Inserted, Merged};
    let plans = [
        plan("e1", Explore, None, None, 0, 0, (Inserted, 0)),
        plan("e1", Mpc, Some(48), None, 0, 1, (Merged, 0)),
        plan("e1", Mpc, Some(31), None, 0, 1, (Merged, 0)),
        plan("e2", Mpc, None, None, 0, 1, (Inserted, 1)),
        plan("e2", Mpc, Some(52), Some((0, 3)), 1, 2, (Merged, 1)),
        plan("e2", Mpc, Some(29), Some((0, 1)), 1, 2, (Merged, 1)),
        plan("e1", Mpc, Some(35), Some((1, 2)), 0, 2, (Merged, 0)),
        plan("e3", Mpc, None, None, 0, 2, (Inserted, 2)),
    ];
    let mut episodes = Vec::new();
    let mut steps = Vec::new();
    for (k, p) in plans.iter().enumerate() {
        let (summary, mut records) = episode(k, p);
        episodes.push(summary);
        steps.append(&mut records);
    }
    let mpc: Vec<&EpisodeSummary> = episodes.iter().filter(|e| e.kind == Mpc).collect();
    let success_rate = mpc.iter().filter(|e| e.success).count() as f64 / mpc.len() as f64;
    let summary = Summary {
        seed: 7,
        schedule: plans.iter().map(|p| p.env.to_string()).collect(),
        link_lengths: Some(LENGTHS.to_vec()),
        dt_s: DT,
        episodes,
        memory: MemorySummary {
            blocks: 3,
            block_envs: vec![
                block_env(0, "e1", 1.0),
                block_env(1, "e2", 0.97),
                block_env(2, "e3", 1.0),
            ],
            absorbed: Default::default(),
        },
        metrics: Metrics {
            success_rate,
            redundant_blocks: 0,
            switch_detection_steps: SwitchDetection {
                episodes: vec![SwitchEpisode {
                    episode: 6,
                    env: "e1".into(),
                    block: Some(0),
                    step: Some(2),
                    first_selected: Some(1),
                }],
                median: Some(2.0),
            },
        },
    };
    RunData {
        summary,
        state_names: ["q1", "q2", "q3", "qd1", "qd2", "qd3"]
            .map(String::from)
            .to_vec(),
        steps,
        timing: Some(RunTiming {
            runtime_s: 12.5,
            episodes: Vec::new(),
        }),
        calibration: None,
    }
}

fn plan(
    env: &'static str,
    kind: EpisodeKind,
    reach_step: Option<usize>,
    early_block: Option<(usize, usize)>,
    block: usize,
    blocks_existing: usize,
    decision: (MemoryAction, usize),
) -> Plan {
    Plan {
        env,
        kind,
        reach_step,
        early_block,
        block,
        blocks_existing,
        decision,
    }
}

fn block_env(block: usize, env: &str, purity: f64) -> BlockEnv {
    BlockEnv {
        block,
        env: env.into(),
        purity,
    }
}

/// The block made from each environment's data in this story.
fn env_block(env: &str) -> Option<usize> {
    match env {
        "e1" => Some(0),
        "e2" => Some(1),
        "e3" => Some(2),
        _ => None,
    }
}

fn smoothstep(t: f64) -> f64 {
    let t = t.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

fn episode(k: usize, p: &Plan) -> (EpisodeSummary, Vec<StepRecord>) {
    let kf = k as f64;
    let goal = [
        0.2 + 1.6 * (1.3 * kf).sin(),
        0.5 + 0.6 * (0.7 * kf).cos(),
        0.3 - 0.5 * (1.1 * kf).sin(),
    ];
    let target = end_effector(&LENGTHS, &goal);
    let q_at = |t: usize| -> [f64; 3] {
        let tf = t as f64;
        match (p.kind, p.reach_step) {
            (EpisodeKind::Explore, _) => [
                Q0[0] + 0.5 * (0.21 * tf).sin(),
                Q0[1] + 0.4 * (0.17 * tf + 1.0).sin() - 0.2,
                Q0[2] + 0.6 * (0.29 * tf).sin(),
            ],
            (_, Some(r)) => {
                std::array::from_fn(|j| Q0[j] + (goal[j] - Q0[j]) * smoothstep(tf / r as f64))
            }
            // Missed: the arm moves the wrong way and wanders.
            (_, None) => [
                Q0[0] - 0.8 * smoothstep(tf / 40.0) + 0.1 * (0.3 * tf).sin(),
                Q0[1] + 0.5 * smoothstep(tf / 30.0),
                Q0[2] - 0.4 * (0.15 * tf).sin(),
            ],
        }
    };
    let mut records = Vec::with_capacity(STEPS);
    let mut blocks_used = Vec::with_capacity(STEPS);
    let mut first_hit = None;
    for t in 0..STEPS {
        let q = q_at(t);
        let q_next = q_at(t + 1);
        let qd: [f64; 3] = std::array::from_fn(|j| (q_next[j] - q[j]) / DT);
        let ee = end_effector(&LENGTHS, &q);
        let distance_m = ((ee[0] - target[0]).powi(2) + (ee[1] - target[1]).powi(2)).sqrt();
        if distance_m < 0.02 && first_hit.is_none() && p.kind == EpisodeKind::Mpc {
            first_hit = Some(t);
        }
        let block = match p.early_block {
            Some((b, n)) if t < n => b,
            _ => p.block,
        };
        // High likelihood for the block of the true environment (or, while the window is still
        // short, for the block the episode started with); low for the others.
        let favoured = match p.early_block {
            Some((b, n)) if t < n => Some(b),
            _ => env_block(p.env).filter(|&b| b < p.blocks_existing),
        };
        let log_likelihoods = (0..p.blocks_existing)
            .map(|j| {
                let tf = t as f64;
                let wiggle = 3.0 * (0.4 * tf + j as f64).sin();
                Some(if Some(j) == favoured {
                    35.0 + wiggle
                } else {
                    -40.0 - 6.0 * tf.min(20.0) + wiggle
                })
            })
            .collect();
        blocks_used.push(block);
        records.push(StepRecord {
            episode: k,
            step: t,
            env: p.env.to_string(),
            block,
            log_likelihoods,
            state: vec![q[0], q[1], q[2], qd[0], qd[1], qd[2]],
            action: (0..3)
                .map(|j| (0.3 * (t + j) as f64).sin().clamp(-1.0, 1.0))
                .collect(),
            ee: ee.to_vec(),
            target: target.to_vec(),
            distance_m,
            plan_ms: if p.kind == EpisodeKind::Mpc {
                7.0 + (t % 5) as f64 * 0.4
            } else {
                0.0
            },
        });
    }
    let final_distance_m = records.last().map_or(f64::NAN, |r| r.distance_m);
    let (action, block) = p.decision;
    let tests: Vec<ChiSquareTest> = (0..p.blocks_existing)
        .map(|j| {
            let same = action == MemoryAction::Merged && j == block;
            let dof = 6 * STEPS * (j + 1);
            let (stat, pv) = if same {
                (dof as f64 * 0.98, 0.41 + 0.05 * j as f64)
            } else {
                (dof as f64 * 4.7, 3.0e-12)
            };
            ChiSquareTest {
                block: j,
                stat_forward: stat,
                stat_backward: stat * 1.1,
                dof_forward: dof,
                dof_backward: 6 * STEPS,
                p_forward: pv,
                p_backward: pv * 0.8,
                effect: if same { 3.5 } else { -640.0 },
                start_effect: Some(if same { 8.0 } else { -2100.0 }),
                log_density: Some(if same { 21.0 } else { -619.0 }),
                log_bayes_factor: None,
                alternative: None,
                per_output: None,
                fault: None,
            }
        })
        .collect();
    let chosen = tests
        .iter()
        .find(|t| t.block == block)
        .or_else(|| tests.first());
    let reason = match (action, chosen) {
        (MemoryAction::Inserted, None) => "memory was empty: first block".to_string(),
        (MemoryAction::Inserted, Some(_)) => {
            "no block passed the test both ways (p <= 0.05): new block".to_string()
        }
        (MemoryAction::Merged, _) => format!("both p-values above 0.05 for block {block}: merged"),
    };
    let summary = EpisodeSummary {
        index: k,
        env: p.env.to_string(),
        kind: p.kind,
        target: target.to_vec(),
        success: first_hit.is_some(),
        time_to_target_s: first_hit.map(|t| t as f64 * DT),
        final_distance_m,
        blocks_used,
        memory_decision: MemoryDecision {
            action,
            block,
            p_forward: chosen.map(|t| t.p_forward),
            p_backward: chosen.map(|t| t.p_backward),
            tests,
            reason,
            absorbed: Vec::new(),
        },
        faults: Vec::new(),
    };
    (summary, records)
}
