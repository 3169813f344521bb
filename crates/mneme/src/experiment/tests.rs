//! The experiment runner: configuration errors, the run folder rules, and determinism of a
//! short seeded run.

use super::*;
use crate::env::arm::Variant;
use crate::plan::{IcemSettings, PlannerSettings};
use crate::report::MemoryAction;
use crate::{Error, Result};

/// A run small enough for a unit test: 3 episodes of 20 steps, a tiny model and planner.
fn tiny_config(seed: u64) -> ExperimentConfig {
    let mut c = ExperimentConfig {
        seed,
        ..Default::default()
    };
    c.schedule.kind = ScheduleKind::Explicit;
    c.schedule.envs = vec![Variant::E1, Variant::E1, Variant::E2];
    c.exploration.steps = 50;
    c.task.episode_steps = 20;
    c.memory.model.network.hidden_layers = 1;
    c.memory.model.network.hidden_width = 16;
    c.memory.model.train.max_epochs = 10;
    c.mpc.planner = PlannerSettings::Icem(IcemSettings {
        population_size: 20,
        num_elites: 4,
        horizon: 8,
        ..Default::default()
    });
    c.mpc.rollout.num_particles = 2;
    c.mpc.rollout.threads = 1;
    c
}

/// `out` without its wall-clock fields (timing.json, each step's planning time): the only ones
/// two runs of the same seed may differ in.
fn without_clocks(out: &mut RunOutput) {
    out.record.timing = None;
    for s in &mut out.record.steps {
        s.plan_ms = 0.0;
    }
}

#[test]
fn same_seed_gives_the_same_run() -> Result<()> {
    let run_once = |seed| -> Result<RunOutput> { run(&tiny_config(seed), &mut |_| {}) };
    let (mut a, mut b) = (run_once(7)?, run_once(7)?);
    assert_eq!(a.record.summary.episodes.len(), 3);
    assert_eq!(a.record.steps.len(), 50 + 20 + 20);
    assert!(
        a.record.summary.episodes[1..]
            .iter()
            .all(|e| e.blocks_used.len() == 20)
    );
    // summary.json is identical byte for byte; wall-clock fields (timing.json, each step's
    // planning time) are the only ones allowed to differ.
    let json = |o: &RunOutput| serde_json::to_string(&o.record.summary).unwrap_or_default();
    assert_eq!(json(&a), json(&b));
    // timing.json times every episode: the update is part of the episode.
    let timing = a.record.timing.as_ref().expect("the runner times the run");
    let indices: Vec<usize> = timing.episodes.iter().map(|t| t.episode).collect();
    assert_eq!(indices, [0, 1, 2]);
    for t in &timing.episodes {
        assert!(t.update_s > 0.0 && t.update_s <= t.episode_s, "{t:?}");
        assert!(t.episode_s <= timing.runtime_s, "{t:?}");
        if cfg!(target_os = "linux") {
            assert!(t.rss_mib.is_some_and(|m| m > 1.0), "{t:?}");
        }
        if cfg!(all(target_os = "linux", target_env = "gnu")) {
            // The allocator's bytes in use: the run's memory and records at least.
            assert!(t.heap_mib.is_some_and(|m| m > 0.1), "{t:?}");
        }
    }
    without_clocks(&mut a);
    without_clocks(&mut b);
    assert_eq!(a.record, b.record);
    let c = run_once(8)?;
    assert_ne!(
        a.record.summary.episodes[0].target,
        c.record.summary.episodes[0].target
    );
    Ok(())
}

#[test]
fn a_checkpointed_run_reads_its_steps_back_into_the_same_record() -> Result<()> {
    // A checkpointed run keeps its finished episodes' steps on disk only (so that its memory
    // does not grow with them) and must end with the record a run in memory ends with.
    let config = tiny_config(7);
    let dir = tempfile::tempdir().map_err(|e| Error::io("tempdir", e))?;
    let checkpoint = dir.path().join("checkpoint");
    let mut a = run(&config, &mut |_| {})?;
    let mut b = run_checkpointed(&config, Some(&checkpoint), &mut |_| {})?;
    assert_eq!(b.record.steps.len(), 50 + 20 + 20);
    without_clocks(&mut a);
    without_clocks(&mut b);
    assert_eq!(a.record, b.record);
    Ok(())
}

#[test]
fn a_run_killed_before_its_first_checkpoint_starts_over() -> Result<()> {
    // A kill after the first episode's record was appended but before its checkpoint was
    // swapped in leaves a line that belongs to no checkpoint: it must not become episode 0.
    let config = tiny_config(7);
    let dir = tempfile::tempdir().map_err(|e| Error::io("tempdir", e))?;
    let checkpoint = dir.path().join("checkpoint");
    let episodes = dir.path().join("checkpoint.episodes.jsonl");
    std::fs::write(&episodes, b"{\"episode\": 0}\n").map_err(|e| Error::io(&episodes, e))?;
    let mut a = run(&config, &mut |_| {})?;
    let mut b = run_checkpointed(&config, Some(&checkpoint), &mut |_| {})?;
    without_clocks(&mut a);
    without_clocks(&mut b);
    assert_eq!(a.record, b.record);
    Ok(())
}

#[test]
fn bad_configs_name_what_is_wrong() {
    let err = |text: &str| {
        ExperimentConfig::from_toml(text, "x.toml")
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default()
    };
    assert!(err("sead = 3").contains("sead"), "{}", err("sead = 3"));
    assert!(err("[schedule]\nkind = \"explicit\"\nenvs = [\"e1\", \"e9\"]").contains("e9"));
    assert!(err("[memory]\nwindow = -2").contains("window"));
    let zero = err("[memory]\nwindow = 0\nmin_window = 0");
    assert!(
        zero.contains("memory.window") || zero.contains("memory.min_window"),
        "{zero}"
    );
    assert!(
        err("[schedule]\nkind = \"explicit\"\nenvs = [\"e1\"]").contains("at least 2 episodes")
    );
    assert!(
        ExperimentConfig::from_toml("", "empty.toml").is_ok(),
        "defaults need no file"
    );
}

#[test]
fn resolved_config_round_trips_through_toml() -> Result<()> {
    let c = tiny_config(3);
    let back = ExperimentConfig::from_toml(&c.to_toml()?, "config.toml")?;
    assert_eq!(back, c);
    Ok(())
}

#[test]
fn schedules_resolve_as_documented() -> Result<()> {
    let paper = ScheduleConfig::default().resolve(0)?;
    assert_eq!(paper, PAPER_SCHEDULE.to_vec());
    let random = ScheduleConfig {
        kind: ScheduleKind::Random,
        episodes: 30,
        ..Default::default()
    };
    let (r1, r2) = (random.resolve(5)?, random.resolve(5)?);
    assert_eq!(r1, r2);
    assert_eq!(r1.len(), 30);
    assert_ne!(r1, random.resolve(6)?);
    Ok(())
}

#[test]
fn a_run_folder_is_never_overwritten() -> Result<()> {
    let root = tempfile::tempdir().map_err(|e| Error::io("tempdir", e))?;
    let dir = root.path().join("run");
    std::fs::create_dir(&dir).map_err(|e| Error::io(&dir, e))?;
    std::fs::write(dir.join("keep.txt"), "x").map_err(|e| Error::io(&dir, e))?;
    let config = tiny_config(1);
    let output = RunOutput {
        record: crate::report::sample_run(),
        memory: crate::memory::Memory::new(config.memory.clone())?,
    };
    assert!(matches!(
        write_run_folder(&dir, &config, &output),
        Err(Error::Io { .. })
    ));
    assert!(dir.join("keep.txt").exists());
    Ok(())
}

/// The known-environment baseline keeps exactly one pure block per environment met, whatever
/// the tests say (so it is at least as pure as the method on the same episodes), and still
/// records every test.
#[test]
fn known_environment_baseline_keeps_one_block_per_environment() -> Result<()> {
    let mut config = tiny_config(4);
    config.merge_by = MergeBy::KnownEnv;
    config.schedule.envs = vec![Variant::E1, Variant::E1, Variant::E2, Variant::E1];
    let out = run(&config, &mut |_| {})?;
    let memory = &out.record.summary.memory;
    assert_eq!(memory.blocks, 2);
    assert!(memory.block_envs.iter().all(|b| b.purity == 1.0));
    let decisions: Vec<_> = out.record.summary.episodes[1..]
        .iter()
        .map(|e| (e.memory_decision.action, e.memory_decision.block))
        .collect();
    assert_eq!(
        decisions,
        [
            (MemoryAction::Merged, 0),
            (MemoryAction::Inserted, 1),
            (MemoryAction::Merged, 0)
        ]
    );
    assert!(
        out.record.summary.episodes[1..]
            .iter()
            .all(|e| !e.memory_decision.tests.is_empty())
    );
    let method = run(
        &ExperimentConfig {
            merge_by: MergeBy::Test,
            ..config
        },
        &mut |_| {},
    )?;
    let min_purity = |o: &RunOutput| {
        o.record
            .summary
            .memory
            .block_envs
            .iter()
            .map(|b| b.purity)
            .fold(1.0, f64::min)
    };
    assert!(min_purity(&out) >= min_purity(&method));
    Ok(())
}

/// `configs/experiment.toml` documents the defaults: it must parse to exactly them.
#[test]
fn documented_config_file_equals_the_defaults() -> Result<()> {
    let text = include_str!("../../../../configs/experiment.toml");
    let parsed = ExperimentConfig::from_toml(text, "configs/experiment.toml")?;
    assert_eq!(parsed, ExperimentConfig::default());
    Ok(())
}

/// The configs the README's merge-test table was made with parse, and change only what they say.
#[test]
fn merge_test_configs_parse() -> Result<()> {
    use crate::memory::{BlockChoice, HeldOutReference, MergeTest};
    use crate::model::Calibration;
    let files = [
        (
            "random30",
            include_str!("../../../../configs/merge-tests/random30.toml"),
        ),
        (
            "literal",
            include_str!("../../../../configs/merge-tests/literal.toml"),
        ),
        (
            "literal-random30",
            include_str!("../../../../configs/merge-tests/literal-random30.toml"),
        ),
        (
            "literal-calibrated",
            include_str!("../../../../configs/merge-tests/literal-calibrated.toml"),
        ),
        (
            "literal-calibrated-random30",
            include_str!("../../../../configs/merge-tests/literal-calibrated-random30.toml"),
        ),
        (
            "consolidated",
            include_str!("../../../../configs/merge-tests/consolidated.toml"),
        ),
        (
            "consolidated-random30",
            include_str!("../../../../configs/merge-tests/consolidated-random30.toml"),
        ),
        (
            "block-features",
            include_str!("../../../../configs/merge-tests/block-features.toml"),
        ),
        (
            "block-features-random30",
            include_str!("../../../../configs/merge-tests/block-features-random30.toml"),
        ),
        (
            "block-prior",
            include_str!("../../../../configs/merge-tests/block-prior.toml"),
        ),
        (
            "block-prior-random30",
            include_str!("../../../../configs/merge-tests/block-prior-random30.toml"),
        ),
        (
            "block-prior-likelihood",
            include_str!("../../../../configs/merge-tests/block-prior-likelihood.toml"),
        ),
        (
            "block-prior-likelihood-random30",
            include_str!("../../../../configs/merge-tests/block-prior-likelihood-random30.toml"),
        ),
        (
            "block-prior-new-evidence",
            include_str!("../../../../configs/merge-tests/block-prior-new-evidence.toml"),
        ),
        (
            "block-prior-new-evidence-random30",
            include_str!("../../../../configs/merge-tests/block-prior-new-evidence-random30.toml"),
        ),
        (
            "block-prior-folds",
            include_str!("../../../../configs/merge-tests/block-prior-folds.toml"),
        ),
        (
            "block-prior-folds-random30",
            include_str!("../../../../configs/merge-tests/block-prior-folds-random30.toml"),
        ),
        (
            "block-features-tempered",
            include_str!("../../../../configs/merge-tests/block-features-tempered.toml"),
        ),
        (
            "block-features-tempered-random30",
            include_str!("../../../../configs/merge-tests/block-features-tempered-random30.toml"),
        ),
        (
            "block-features-per-episode",
            include_str!("../../../../configs/merge-tests/block-features-per-episode.toml"),
        ),
        (
            "block-features-per-episode-random30",
            include_str!(
                "../../../../configs/merge-tests/block-features-per-episode-random30.toml"
            ),
        ),
        (
            "block-prior-folds-tempered",
            include_str!("../../../../configs/merge-tests/block-prior-folds-tempered.toml"),
        ),
        (
            "block-prior-folds-tempered-random30",
            include_str!(
                "../../../../configs/merge-tests/block-prior-folds-tempered-random30.toml"
            ),
        ),
        (
            "block-prior-equal-new-evidence",
            include_str!("../../../../configs/merge-tests/block-prior-equal-new-evidence.toml"),
        ),
        (
            "block-prior-equal-new-evidence-random30",
            include_str!(
                "../../../../configs/merge-tests/block-prior-equal-new-evidence-random30.toml"
            ),
        ),
        (
            "held-out",
            include_str!("../../../../configs/merge-tests/held-out.toml"),
        ),
        (
            "held-out-random30",
            include_str!("../../../../configs/merge-tests/held-out-random30.toml"),
        ),
    ];
    for (name, text) in files {
        let c = ExperimentConfig::from_toml(text, name)?;
        let literal = name.starts_with("literal");
        let test = if literal {
            MergeTest::Literal
        } else if name == "random30" {
            MergeTest::GpBayesFactor
        } else {
            MergeTest::HeldOut
        };
        assert_eq!(c.memory.merge_test, test, "{name}");
        assert_eq!(
            c.memory.model.calibration == Calibration::Likelihood,
            name.contains("calibrated"),
            "{name}"
        );
        let reference = if name.starts_with("block-features") {
            HeldOutReference::BlockFeatures
        } else if name.starts_with("block-prior") {
            HeldOutReference::BlockPrior
        } else {
            HeldOutReference::Halves
        };
        let consolidated = name.starts_with("consolidated") || reference.on_block_network();
        let m = &c.memory;
        assert_eq!(m.held_out_reference, reference, "{name}");
        let folds = name.contains("folds");
        assert_eq!(m.absorb_folds, folds, "{name}");
        let new_evidence = name.contains("new-evidence") || folds;
        let likelihood = name.contains("likelihood") || new_evidence;
        let equal = !likelihood || name.contains("equal");
        assert_eq!(
            (m.choose_block == BlockChoice::Likelihood, m.absorb_equal),
            (likelihood, equal),
            "{name}"
        );
        assert_eq!(m.retest_unchanged, !new_evidence, "{name}");
        assert_eq!(
            (m.consolidate, m.shared_features),
            (consolidated, consolidated),
            "{name}"
        );
        if consolidated {
            assert_eq!(
                (
                    m.held_out_tolerance,
                    m.held_out_start_rows,
                    m.held_out_threshold
                ),
                (0.0, 0, 0.5),
                "{name}"
            );
        }
        let power = if name.contains("tempered") { 0.1 } else { 1.0 };
        assert_eq!(m.model.blr.likelihood_power, power, "{name}");
        assert_eq!(m.power_per_episode, name.contains("per-episode"), "{name}");
        let random = name.ends_with("random30");
        assert_eq!(
            c.schedule.kind == super::ScheduleKind::Random,
            random,
            "{name}"
        );
        if random {
            assert_eq!(
                (
                    c.schedule.episodes,
                    c.schedule.min_stay,
                    c.schedule.max_stay
                ),
                (30, 1, 3)
            );
        }
    }
    Ok(())
}

/// Every agent runs the identical episodes (environments, targets, start states, exploration),
/// the selection ablations score with their own likelihoods, each one-model baseline keeps
/// one block: all transitions (`single_model`) or the last
/// episode's (`latest_model`), and the ensemble memory's blocks hold five networks each and
/// score (and act) otherwise than the method, the same way again from the same seed.
#[test]
fn every_agent_runs_the_identical_episodes() -> Result<()> {
    let run_as = |kind: AgentKind| -> Result<RunOutput> {
        let mut c = tiny_config(5);
        c.agent_kind = kind;
        run(&c, &mut |_| {})
    };
    let kinds = AgentKind::ALL;
    assert_eq!(kinds[0], AgentKind::Memory);
    let outs: Vec<RunOutput> = kinds.into_iter().map(run_as).collect::<Result<_>>()?;
    let first_states = |o: &RunOutput| -> Vec<(String, Vec<f64>, Vec<f64>)> {
        o.record
            .steps
            .iter()
            .filter(|s| s.step == 0)
            .map(|s| (s.env.clone(), s.target.clone(), s.state.clone()))
            .collect()
    };
    let explore = |o: &RunOutput| -> Vec<Vec<f64>> {
        o.record
            .episode_steps(0)
            .map(|s| s.action.clone())
            .collect()
    };
    for o in &outs[1..] {
        assert_eq!(first_states(o), first_states(&outs[0]));
        assert_eq!(explore(o), explore(&outs[0]));
        assert_eq!(o.record.summary.schedule, outs[0].record.summary.schedule);
    }
    // The one-model baselines: one block, holding everything or the last episode.
    let rows: usize = outs[0].record.steps.len();
    let single = &outs[2].memory;
    assert_eq!(single.blocks().len(), 1);
    assert_eq!(single.blocks()[0].data.rows(), rows);
    let latest = &outs[3].memory;
    assert_eq!(latest.blocks().len(), 1);
    assert_eq!(latest.blocks()[0].data.rows(), 20);
    assert_eq!(latest.blocks()[0].history.len(), 1);
    assert_eq!(latest.episodes()?.len(), 1);
    // The oracle's actions differ from the method's (it plans over the true arm).
    assert_ne!(
        outs[1].record.steps[60].action,
        outs[0].record.steps[60].action
    );
    // The ablations score the same first block (episode 0 is the same for all) each its own
    // way, and all differently from the joint window.
    let score = |o: &RunOutput| o.record.steps[60].log_likelihoods[0].expect("scored");
    let ablated: Vec<f64> = outs[4..7].iter().map(score).collect();
    for (i, a) in ablated.iter().enumerate() {
        assert_ne!(*a, score(&outs[0]), "{:?}", kinds[4 + i]);
        assert!(ablated[..i].iter().all(|b| b != a), "{:?}", kinds[4 + i]);
    }
    // The ensemble memory: five networks per block, its own window scores and actions.
    let at = |k: AgentKind| kinds.iter().position(|&x| x == k).expect("listed");
    let ensemble = &outs[at(AgentKind::EnsembleMemory)];
    assert_eq!(ensemble.memory.config().ensemble, ENSEMBLE_MEMBERS);
    assert!(!ensemble.memory.blocks().is_empty());
    for b in ensemble.memory.blocks() {
        assert_eq!(b.ensemble().len(), ENSEMBLE_MEMBERS);
    }
    assert_ne!(score(ensemble), score(&outs[0]));
    assert_ne!(
        ensemble.record.steps[60].action,
        outs[0].record.steps[60].action
    );
    let again = run_as(AgentKind::EnsembleMemory)?;
    let json = |o: &RunOutput| serde_json::to_string(&o.record.summary).unwrap_or_default();
    assert!(!json(ensemble).is_empty());
    assert_eq!(json(&again), json(ensemble));
    Ok(())
}

/// The ensemble agent runs without in-episode adaptation (it conditions a Bayesian last layer
/// the ensemble does not use); asking for both is refused, naming the setting.
#[test]
fn the_ensemble_memory_turns_adaptation_off_and_refuses_it() -> Result<()> {
    let mut c = tiny_config(0);
    c.agent_kind = AgentKind::EnsembleMemory;
    assert!(c.adapt_in_episode);
    let agent = c.agent();
    assert!(!agent.adapt_in_episode);
    assert_eq!(agent.memory.ensemble, ENSEMBLE_MEMBERS);
    c.validate()?;
    c.agent_kind = AgentKind::Memory;
    c.memory.ensemble = 3;
    match c.validate() {
        Err(Error::InvalidConfig { field, .. }) => assert_eq!(field, "adapt_in_episode"),
        other => panic!("{other:?}"),
    }
    c.adapt_in_episode = false;
    c.validate()
}

/// Every agent's name parses back to it and is the one its config key takes.
#[test]
fn agent_names_round_trip() -> Result<()> {
    for kind in AgentKind::ALL {
        assert_eq!(kind.name().parse::<AgentKind>()?, kind);
        let c = ExperimentConfig::from_toml(&format!("agent = {:?}", kind.name()), "test")?;
        assert_eq!(c.agent_kind, kind);
    }
    let err = "memroy".parse::<AgentKind>().expect_err("a typo");
    assert!(err.to_string().contains("memroy") && err.to_string().contains("single_model"));
    Ok(())
}

/// After a switch (e1, e1, then e2, e2) MPC over the true simulator ends the e2 episodes
/// nearer the target than one model refitted on everything. Measured with this tiny config over
/// seeds 0-7: the oracle's mean final distance over the two e2 episodes was 0.40-0.61 of the
/// single model's (0.30-0.67 m against 0.59-1.18 m), so the test asks for below 0.8.
#[test]
fn the_oracle_beats_a_single_model_after_a_switch() -> Result<()> {
    let mean_after_switch = |kind: AgentKind| -> Result<f64> {
        let mut c = tiny_config(3);
        c.schedule.envs = vec![Variant::E1, Variant::E1, Variant::E2, Variant::E2];
        c.agent_kind = kind;
        let o = run(&c, &mut |_| {})?;
        let after = &o.record.summary.episodes[2..];
        Ok(after.iter().map(|e| e.final_distance_m).sum::<f64>() / after.len() as f64)
    };
    let (oracle, single) = (
        mean_after_switch(AgentKind::OracleDynamics)?,
        mean_after_switch(AgentKind::SingleModel)?,
    );
    assert!(
        oracle < 0.8 * single,
        "oracle {oracle} m, single model {single} m"
    );
    Ok(())
}
