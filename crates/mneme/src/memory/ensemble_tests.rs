//! The ensemble memory (`memory.ensemble` > 1, the `ensemble_memory` baseline) on the synthetic
//! sign-flip dynamics: its blocks' members, selection by the moment-matched window, the merge
//! test on the ensemble's densities, persistence, and the settings it refuses.

use faer::{Mat, Side};

use super::tests::{assert_same_memory, flip_data, small_config};
use super::*;
use crate::model::{CrossFit, EnsembleMoments, Predictive, Workspace, WorldModel, member_seed};
use crate::{Error, Result};

fn ensemble_config(members: usize) -> MemoryConfig {
    MemoryConfig {
        ensemble: members,
        ..small_config()
    }
}

/// The joint log-density of `targets` (rows of p) at `inputs` (rows of 3) under the ensemble
/// `members`, built densely from each row's moments: mean the stacked means, covariance
/// blockdiag(average aleatoric) + 1/N sum_k g_k g_k^T with member k's deviations stacked.
fn dense_window(members: &[&WorldModel], inputs: &[f64], targets: &[f64]) -> Result<f64> {
    let (p, dim) = (2, 3);
    let n = targets.len() / p;
    let rows: Vec<EnsembleMoments> = (0..n)
        .map(|i| {
            let x = &inputs[i * dim..(i + 1) * dim];
            EnsembleMoments::new(members, x, &mut Workspace::default())
        })
        .collect::<Result<_>>()?;
    let size = n * p;
    let mut c = Mat::<f64>::zeros(size, size);
    let mut r = Mat::<f64>::zeros(size, 1);
    for (i, m) in rows.iter().enumerate() {
        for j in 0..p {
            r[(i * p + j, 0)] = targets[i * p + j] - m.mean[j];
            for l in 0..p {
                c[(i * p + j, i * p + l)] += m.aleatoric[j * p + l];
            }
        }
    }
    let count = members.len();
    for k in 0..count {
        let g: Vec<f64> = rows
            .iter()
            .flat_map(|m| m.deviations[k * p..(k + 1) * p].to_vec())
            .collect();
        for a in 0..size {
            for b in 0..size {
                c[(a, b)] += g[a] * g[b] / count as f64;
            }
        }
    }
    let llt = c.llt(Side::Lower).map_err(|_| Error::NotPositiveDefinite {
        what: "dense ensemble window".into(),
    })?;
    faer::linalg::triangular_solve::solve_lower_triangular_in_place(
        llt.L(),
        r.as_mut(),
        faer::Par::Seq,
    );
    let log_det: f64 = (0..size).map(|i| 2.0 * llt.L()[(i, i)].ln()).sum();
    let quad: f64 = (0..size).map(|i| r[(i, 0)].powi(2)).sum();
    Ok(-0.5 * (size as f64 * (2.0 * std::f64::consts::PI).ln() + log_det + quad))
}

/// Each block holds N models trained with the derived seeds (member k is what training with
/// `member_seed(seed, k)` gives, so the same seed gives the same ensemble); the merge test
/// scores the block with its ensemble's moment-matched densities (the recorded test is
/// `held_out_test` on the episode's own half-models against `Predictive::Ensemble`, and not
/// the one against member 0 alone); the same dynamics merge (all members retrained on the
/// union), the flipped ones insert a new ensemble block.
#[test]
fn an_ensemble_block_holds_its_members_and_merges_on_their_densities() -> Result<()> {
    let config = ensemble_config(3);
    let mut memory = Memory::new(config.clone())?;
    let id = memory.insert(flip_data(1.0, 300, 3), 0, 3)?;
    let block = memory.block(id).ok_or(Error::NoBlock { id })?.clone();
    assert_eq!(block.members.len(), 2);
    let probe = flip_data(1.0, 10, 77);
    let means: Vec<Vec<f64>> = block
        .ensemble()
        .iter()
        .map(|m| m.predict_mean(probe.inputs()))
        .collect::<Result<_>>()?;
    assert!(means[0] != means[1] && means[1] != means[2] && means[0] != means[2]);
    let mut member_config = config.model.clone();
    member_config.train.seed = member_seed(3, 2);
    let (again, _) = WorldModel::fit(&member_config, &block.data)?;
    assert_eq!(again.predict_mean(probe.inputs())?, means[2]);

    let episode = flip_data(1.0, 100, 4);
    let same = memory.clone().end_episode(episode.clone(), 1, 4)?;
    assert_eq!(same.action, DecisionKind::Merged, "{}", same.reason);
    let mut half_config = config.model.clone();
    half_config.train.seed = 4;
    let [first, second] = CrossFit::new(&half_config, &episode, &[100])?.folds;
    let settings = HeldOutSettings {
        student_dof: None,
        tolerance: config.held_out_tolerance,
        start_rows: config.held_out_start_rows,
    };
    let folds = HeldOutFolds::new([second, first], settings)?;
    assert_eq!(
        same.tests[0],
        held_out_test(&folds, id, &block.predictive())?
    );
    let alone = held_out_test(&folds, id, &Predictive::Bayesian(&block.model))?;
    assert_ne!(same.tests[0].effect, alone.effect);

    let mut merged = memory.clone();
    merged.end_episode(episode, 1, 4)?;
    let after = merged.block(id).ok_or(Error::NoBlock { id })?;
    assert_eq!((after.members.len(), after.data.rows()), (2, 400));
    assert_ne!(after.members[1].predict_mean(probe.inputs())?, means[2]);

    let flipped = memory.end_episode(flip_data(-1.0, 100, 5), 1, 5)?;
    assert_eq!(flipped.action, DecisionKind::Inserted, "{}", flipped.reason);
    let new = memory
        .block(flipped.block)
        .ok_or(Error::NoBlock { id: flipped.block })?;
    assert_eq!(new.members.len(), 2);
    Ok(())
}

/// Every step, each block's score is the dense moment-matched joint Gaussian of the window
/// (growing to 5 transitions, then sliding 7 times); the ensemble block of the true dynamics
/// ends selected and plans with its members; adaptation is refused.
#[test]
fn ensemble_selection_scores_the_dense_moment_matched_window() -> Result<()> {
    let w = 5;
    let mut memory = Memory::new(MemoryConfig {
        window: w,
        ..ensemble_config(3)
    })?;
    let plus = memory.insert(flip_data(1.0, 300, 1), 0, 1)?;
    let minus = memory.insert(flip_data(-1.0, 300, 2), 1, 2)?;
    memory.mark_used(plus, 2)?;
    let mut selector = Selector::new(&memory)?;
    let episode = flip_data(-1.0, 12, 40);
    for t in 0..12 {
        let x = &episode.inputs()[3 * t..3 * t + 3];
        let y = &episode.targets()[2 * t..2 * t + 2];
        let scores = selector.observe(&memory, x, y)?;
        let lo = (t + 1).saturating_sub(w);
        for (id, score) in selector.block_ids().zip(scores) {
            let got = score.map_err(|e| Error::config("test", e))?;
            let block = memory.block(id).ok_or(Error::NoBlock { id })?;
            let want = dense_window(
                &block.ensemble(),
                &episode.inputs()[3 * lo..3 * (t + 1)],
                &episode.targets()[2 * lo..2 * (t + 1)],
            )?;
            assert!(
                (got - want).abs() < 1e-8 * want.abs().max(1.0),
                "block {id}, t={t}: {got} vs {want}"
            );
        }
    }
    assert_eq!(selector.selected(), Some(minus));
    match selector.planning(&memory)? {
        (Some(id), Predictive::Ensemble(members)) => {
            assert_eq!((id, members.len()), (minus, 3));
        }
        (id, _) => panic!("block {id:?} plans without its ensemble"),
    }
    let refused = Selector::new(&memory)?.with_adaptation(&memory);
    assert!(
        matches!(&refused, Err(Error::InvalidConfig { field, .. }) if field == "adapt_in_episode"),
        "{:?}",
        refused.err()
    );
    Ok(())
}

/// Members are saved and loaded with the memory (`members/K` beside each block's model, the
/// count in the manifest); a manifest whose member count disagrees with `memory.ensemble` is
/// refused; the method's memories keep the format they had (no `members` key) and one written
/// before the setting existed (no `ensemble` key either) still loads.
#[test]
fn ensemble_memory_round_trips_and_old_memories_load() -> Result<()> {
    let dir = tempfile::tempdir().map_err(|e| Error::io("tempdir", e))?;
    let mut memory = Memory::new(ensemble_config(3))?;
    memory.insert(flip_data(1.0, 120, 1), 0, 1)?;
    memory.insert(flip_data(-1.0, 120, 2), 1, 2)?;
    memory.save(dir.path())?;
    let loaded = Memory::load(dir.path())?;
    assert_same_memory(&memory, &loaded)?;
    assert!(loaded.blocks().iter().all(|b| b.members.len() == 2));
    let manifest = read_manifest(dir.path())?;
    assert!(manifest.blocks.iter().all(|b| b.members == 2));
    assert!(manifest.checksums.keys().any(|k| k.contains("/members/2/")));

    let path = dir.path().join(MANIFEST_FILE);
    let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
    let fewer = text.replacen("\"members\": 2", "\"members\": 1", 1);
    assert_ne!(fewer, text);
    std::fs::write(&path, fewer).map_err(|e| Error::io(&path, e))?;
    let err = Memory::load(dir.path()).expect_err("a block with a member missing");
    assert!(err.to_string().contains("memory.ensemble = 3"), "{err}");

    let old = tempfile::tempdir().map_err(|e| Error::io("tempdir", e))?;
    let mut method = Memory::new(small_config())?;
    method.insert(flip_data(1.0, 120, 1), 0, 1)?;
    method.save(old.path())?;
    let path = old.path().join(MANIFEST_FILE);
    let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
    assert!(!text.contains("\"members\""));
    let before = text.replacen("\n    \"ensemble\": 1,", "", 1);
    assert_ne!(before, text);
    std::fs::write(&path, before).map_err(|e| Error::io(&path, e))?;
    assert_same_memory(&method, &Memory::load(old.path())?)?;
    Ok(())
}

/// `ensemble` is at least 1, and an ensemble memory refuses the settings of one model's
/// Bayesian last layer, naming the one at fault.
#[test]
fn ensemble_settings_are_validated() {
    let field = |c: MemoryConfig| match c.validate() {
        Err(Error::InvalidConfig { field, .. }) => field,
        other => panic!("{other:?}"),
    };
    assert_eq!(field(ensemble_config(0)), "memory.ensemble");
    let cusum = MemoryConfig {
        change_detection: ChangeDetection::Cusum,
        ..ensemble_config(5)
    };
    assert_eq!(field(cusum), "memory.change_detection");
    let ablated = MemoryConfig {
        window_likelihood: WindowLikelihood::Independent,
        ..ensemble_config(5)
    };
    assert_eq!(field(ablated), "memory.window_likelihood");
    let literal = MemoryConfig {
        merge_test: MergeTest::Literal,
        ..ensemble_config(5)
    };
    assert_eq!(field(literal), "memory.merge_test");
    assert!(ensemble_config(5).validate().is_ok());
    assert!(
        MemoryConfig {
            merge_test: MergeTest::Literal,
            ..ensemble_config(1)
        }
        .validate()
        .is_ok()
    );
}
