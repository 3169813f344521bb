//! Memory development on synthetic dynamics with known sign flips; persistence and crash safety.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use super::*;
use crate::model::{Dataset, ModelConfig, Predictive, WorldModel};
use crate::{Error, Result};

/// Transitions of s' - s = [0.3 s2 + 0.5 sign u, -0.3 s1 + 0.4 sign u] + noise (sd 0.05), with
/// s uniform on [-1, 1]^2 and u on [-1, 1]: the action's effect flips with `sign`.
pub(crate) fn flip_data(sign: f64, n: usize, seed: u64) -> Dataset {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut xs, mut ys) = (Vec::new(), Vec::new());
    for _ in 0..n {
        let (s1, s2, u): (f64, f64, f64) = (
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let e: [f64; 2] = [rng.sample(StandardNormal), rng.sample(StandardNormal)];
        xs.extend([s1, s2, u]);
        ys.extend([
            0.3 * s2 + 0.5 * sign * u + 0.05 * e[0],
            -0.3 * s1 + 0.4 * sign * u + 0.05 * e[1],
        ]);
    }
    Dataset::new(xs, ys, 3, 2).unwrap_or_else(|e| panic!("{e}"))
}

/// A small memory for the synthetic system, with the held-out test (most tests here are of its
/// rules; the default test has its own in `same_function_tests.rs`). Its held-out tolerance is sized to that system,
/// as a user sizes it to theirs: flipping the sign of u moves the mean by (u, 0.8 u) against a
/// noise sd of 0.05, about 109 nats per row on average (E[u^2] = 1/3), so 30 stays well below
/// what a flip costs (the arm's default, 125, is in the arm's units: see
/// [`MemoryConfig::held_out_tolerance`]).
pub(crate) fn small_config() -> MemoryConfig {
    let mut model = ModelConfig::default();
    model.network.hidden_layers = 2;
    model.network.hidden_width = 32;
    model.train.max_epochs = 60;
    MemoryConfig {
        model,
        merge_test: MergeTest::HeldOut,
        held_out_tolerance: 30.0,
        ..Default::default()
    }
}

#[test]
fn selection_finds_the_remembered_dynamics_within_two_steps() -> Result<()> {
    let mut memory = Memory::new(small_config())?;
    let plus = memory.insert(flip_data(1.0, 400, 1), 0, 1)?;
    let minus = memory.insert(flip_data(-1.0, 400, 2), 1, 2)?;
    let mut switched_within = Vec::new();
    for (trial, (truth, start)) in [(plus, minus), (minus, plus), (plus, minus), (minus, plus)]
        .into_iter()
        .enumerate()
    {
        memory.mark_used(start, 2)?;
        let mut selector = Selector::new(&memory)?;
        assert_eq!(selector.selected(), Some(start));
        let sign = if truth == plus { 1.0 } else { -1.0 };
        let episode = flip_data(sign, 10, 100 + trial as u64);
        let mut first = None;
        for t in 0..10 {
            let x = &episode.inputs()[3 * t..3 * t + 3];
            let y = &episode.targets()[2 * t..2 * t + 2];
            let lls = selector.observe(&memory, x, y)?;
            assert_eq!(lls.len(), 2);
            if selector.selected() == Some(truth) && first.is_none() {
                first = Some(t + 1);
            }
        }
        assert_eq!(
            selector.selected(),
            Some(truth),
            "trial {trial}: ends on the right block"
        );
        switched_within.push(first.unwrap_or(usize::MAX));
    }
    assert!(
        switched_within.iter().all(|&t| t <= 2),
        "steps to switch: {switched_within:?}"
    );
    Ok(())
}

/// CUSUM change detection (the `cusum` baseline): from the `plus` block, an episode of the
/// remembered `minus` dynamics switches to its block within two steps and ends there; one of
/// `plus` stays on `plus` with no alarm; one whose action has no effect (dynamics no block
/// has seen) ends on the new-dynamics hypothesis, which then plans with its own model.
#[test]
fn cusum_switches_to_the_remembered_block_or_to_new_dynamics() -> Result<()> {
    let mut memory = Memory::new(MemoryConfig {
        change_detection: ChangeDetection::Cusum,
        ..small_config()
    })?;
    let plus = memory.insert(flip_data(1.0, 400, 1), 0, 1)?;
    let minus = memory.insert(flip_data(-1.0, 400, 2), 1, 2)?;
    for (sign, want) in [(-1.0, Some(minus)), (1.0, Some(plus)), (0.0, None)] {
        memory.mark_used(plus, 2)?;
        let mut selector = Selector::new(&memory)?;
        let episode = flip_data(sign, 30, 50);
        let mut first = None;
        for t in 0..30 {
            let x = &episode.inputs()[3 * t..3 * t + 3];
            let y = &episode.targets()[2 * t..2 * t + 2];
            // The windows hold one transition: each block's one-step density.
            let lls = selector.observe(&memory, x, y)?;
            let (block, _) = selector.planning(&memory)?;
            if block == want && first.is_none() {
                first = Some(t + 1);
            }
            if t == 0 {
                let one = memory
                    .block(plus)
                    .map(|b| &b.model)
                    .ok_or(Error::NoBlock { id: plus })?;
                let ll = lls[0].clone().map_err(|e| Error::config("test", e))?;
                assert!((ll - one.log_likelihood(x, y)?).abs() < 1e-9);
            }
        }
        let (block, reason) = selector.verdict().expect("CUSUM decides");
        assert_eq!(block, want, "sign {sign}: {reason}");
        assert!(
            first.is_some_and(|t| t <= 2),
            "sign {sign}: first at {first:?}; {reason}"
        );
        if sign == 1.0 {
            assert!(reason.contains("no CUSUM statistic passed"), "{reason}");
        } else {
            assert!(reason.contains("switched to"), "{reason}");
        }
        assert_eq!(selector.selected(), want);
    }
    Ok(())
}

/// A block whose network gives non-finite features (an injected fault) skips every step: the
/// other block is scored and selected, the fault's score says which block and why, and its
/// window stays empty; nothing ends the episode. With CUSUM, the faulty active block hands
/// over too.
#[test]
fn a_block_with_non_finite_features_skips_the_step() -> Result<()> {
    for detection in [ChangeDetection::Window, ChangeDetection::Cusum] {
        let mut memory = Memory::new(MemoryConfig {
            change_detection: detection,
            ..small_config()
        })?;
        let plus = memory.insert(flip_data(1.0, 400, 1), 0, 1)?;
        let minus = memory.insert(flip_data(-1.0, 400, 2), 1, 2)?;
        let poisoned = memory
            .block_mut(minus)
            .ok_or(Error::NoBlock { id: minus })?;
        poisoned.model.network_mut().params[0] = f32::NAN;
        memory.mark_used(minus, 2)?;
        let mut selector = Selector::new(&memory)?.with_adaptation(&memory)?;
        let episode = flip_data(1.0, 10, 60);
        for t in 0..10 {
            let x = &episode.inputs()[3 * t..3 * t + 3];
            let y = &episode.targets()[2 * t..2 * t + 2];
            let scores = selector.observe(&memory, x, y)?;
            assert!(scores[0].as_ref().is_ok_and(|ll| ll.is_finite()));
            let fault = scores[1].as_ref().expect_err("the poisoned block skips");
            assert!(
                fault.starts_with("block 1 skipped the step: non-finite value"),
                "{fault}"
            );
        }
        assert_eq!(selector.selected(), Some(plus), "{detection:?}");
    }
    Ok(())
}

/// The adapting selector: its threads change nothing (likelihoods, selections and the
/// planning models' predictions are bitwise those of one thread), the planning model of each
/// block is the stored model conditioned on the episode so far (bitwise, whether it was
/// brought up to date once at the end or also halfway, and for a block that never drove a
/// step), and without adaptation it is the stored model itself.
#[test]
fn adapting_selector_is_the_same_on_any_threads() -> Result<()> {
    let mut memory = Memory::new(small_config())?;
    let plus = memory.insert(flip_data(1.0, 200, 11), 0, 11)?;
    let minus = memory.insert(flip_data(-1.0, 200, 12), 1, 12)?;
    let _third = memory.insert(flip_data(0.5, 200, 13), 2, 13)?;
    let episode = flip_data(-1.0, 12, 14);
    type Picks = Vec<Option<usize>>;
    let run = |threads: usize| -> Result<(Vec<Vec<Score>>, Picks, Selector)> {
        let mut selector = Selector::new(&memory)?
            .with_threads(threads)
            .with_adaptation(&memory)?;
        let (mut lls, mut picks) = (Vec::new(), Vec::new());
        for t in 0..12 {
            let (x, y) = (
                &episode.inputs()[3 * t..3 * t + 3],
                &episode.targets()[2 * t..2 * t + 2],
            );
            lls.push(selector.observe(&memory, x, y)?);
            picks.push(selector.selected());
            if threads == 2 && t == 5 {
                selector.planning_model(&memory, minus)?;
            }
        }
        Ok((lls, picks, selector))
    };
    let (one, picks_one, mut sel_one) = run(1)?;
    let (two, picks_two, mut sel_two) = run(2)?;
    assert_eq!(one, two);
    assert_eq!(picks_one, picks_two);
    assert_eq!(picks_one.last(), Some(&Some(minus)));
    let stored = |id: usize| {
        memory
            .block(id)
            .map(|b| &b.model)
            .ok_or_else(|| Error::config("test", format!("no block {id}")))
    };
    let probe = flip_data(-1.0, 5, 15);
    for id in [minus, plus] {
        let mut by_hand = stored(id)?.clone();
        for t in 0..12 {
            // Row by row, as the selector sees them (a batched forward pass rounds
            // differently).
            by_hand.condition(
                &episode.inputs()[3 * t..3 * t + 3],
                &episode.targets()[2 * t..2 * t + 2],
            )?;
        }
        for selector in [&mut sel_one, &mut sel_two] {
            let adapted = selector.planning_model(&memory, id)?;
            assert_eq!(
                adapted.predict_mean(probe.inputs())?,
                by_hand.predict_mean(probe.inputs())?,
                "block {id}"
            );
        }
    }
    let mut plain = Selector::new(&memory)?;
    assert!(std::ptr::eq(
        plain.planning_model(&memory, plus)?,
        stored(plus)?
    ));
    Ok(())
}

/// Joint window likelihood vs the product of per-step marginals. With little data per block
/// (40 transitions) the epistemic errors of consecutive predictions are correlated, which the
/// product ignores. Measured here: both select the right block after the first transition in
/// every trial, and the joint log-likelihood ratio (mean 44.3 nats after 10 steps vs 50.2) between the right and the wrong block is
/// smaller than the product's (the product over-counts shared epistemic error), so on this
/// task the joint likelihood is the better-calibrated score but not the faster switch.
/// A window of a calibrated model scores the model's joint density of the same transitions
/// (its kappa included).
#[test]
fn window_scores_the_calibrated_joint_density() -> Result<()> {
    let (mut model, _) = WorldModel::fit(&small_config().model, &flip_data(1.0, 200, 3))?;
    model.set_calibration_scale(2.5)?;
    let test = flip_data(1.0, 6, 4);
    let mut window = WindowScorer::for_model(&model, 8)?;
    let mut ws = crate::model::Workspace::default();
    for i in 0..test.rows() {
        let (x, y) = (
            &test.inputs()[i * 3..(i + 1) * 3],
            &test.targets()[i * 2..(i + 1) * 2],
        );
        window.push_transition(&model, x, y, &mut ws)?;
    }
    let (win, joint) = (
        window.log_likelihood()?,
        model.log_likelihood(test.inputs(), test.targets())?,
    );
    assert!(
        (win - joint).abs() < 1e-6 * joint.abs().max(1.0),
        "{win} vs {joint}"
    );
    Ok(())
}

#[test]
fn joint_window_likelihood_versus_product_of_marginals() -> Result<()> {
    let mut memory = Memory::new(small_config())?;
    let plus = memory.insert(flip_data(1.0, 40, 5), 0, 5)?;
    let minus = memory.insert(flip_data(-1.0, 40, 6), 1, 6)?;
    let (mut joint_first, mut product_first) = (Vec::new(), Vec::new());
    let (mut joint_margin, mut product_margin) = (0.0, 0.0);
    for trial in 0..6u64 {
        let (truth, wrong, sign) = if trial % 2 == 0 {
            (plus, minus, 1.0)
        } else {
            (minus, plus, -1.0)
        };
        let episode = flip_data(sign, 10, 300 + trial);
        let w = memory.config().window;
        let (mut jf, mut pf) = (None, None);
        for t in 1..=10usize {
            let lo = t.saturating_sub(w);
            let (x, y) = (
                &episode.inputs()[3 * lo..3 * t],
                &episode.targets()[2 * lo..2 * t],
            );
            let score = |id: usize, joint: bool| -> Result<f64> {
                let m = &memory
                    .block(id)
                    .ok_or_else(|| Error::config("memory", "missing block"))?
                    .model;
                if joint {
                    m.log_likelihood(x, y)
                } else {
                    (0..t - lo)
                        .map(|i| m.log_likelihood(&x[3 * i..3 * i + 3], &y[2 * i..2 * i + 2]))
                        .sum()
                }
            };
            let (j, p) = (
                score(truth, true)? - score(wrong, true)?,
                score(truth, false)? - score(wrong, false)?,
            );
            if j > 0.0 && jf.is_none() {
                jf = Some(t);
            }
            if p > 0.0 && pf.is_none() {
                pf = Some(t);
            }
            if t == 10 {
                joint_margin += j;
                product_margin += p;
            }
        }
        joint_first.push(jf.unwrap_or(usize::MAX));
        product_first.push(pf.unwrap_or(usize::MAX));
    }
    eprintln!(
        "transitions until the right block wins: joint {joint_first:?}, product {product_first:?}; \
         mean log-likelihood margin after 10: joint {:.1}, product {:.1}",
        joint_margin / 6.0,
        product_margin / 6.0
    );
    assert!(joint_first.iter().all(|&t| t <= 2), "joint {joint_first:?}");
    assert!(
        joint_first.iter().zip(&product_first).all(|(j, p)| j <= p),
        "joint slower than product"
    );
    assert!(
        joint_margin < product_margin,
        "the product should over-count shared epistemic error"
    );
    Ok(())
}

#[test]
fn chi_square_statistic_matches_dense_computation() -> Result<()> {
    let cfg = small_config();
    let (a, b) = (flip_data(1.0, 60, 3), flip_data(1.0, 40, 4));
    let (ma, _) = crate::model::WorldModel::fit(&cfg.model, &a)?;
    let (mb, _) = crate::model::WorldModel::fit(&cfg.model, &b)?;
    let test = chi_square_test(&mb, &b, 0, &ma, &a, MergeTest::Literal)?;
    // Dense: r^T C^-1 r with C the joint predictive covariance of `ma` on a's inputs.
    let joint = ma.joint_predictive(a.inputs())?;
    let (n, p) = (a.rows(), 2);
    let r: Vec<f64> = mb
        .predict_mean(a.inputs())?
        .iter()
        .zip(&joint.mean)
        .map(|(x, y)| x - y)
        .collect();
    let brute = dense_quadratic(&joint.cov, &r);
    assert!(
        (test.stat_forward - brute).abs() < 1e-8 * brute,
        "{} vs {brute}",
        test.stat_forward
    );
    // With the candidate's epistemic covariance added.
    let both = chi_square_test(&mb, &b, 0, &ma, &a, MergeTest::BothEpistemic)?;
    let cand = mb.joint_predictive(a.inputs())?;
    let cand_aleatoric = mb.predict(a.inputs())?.aleatoric;
    let mut cov = joint.cov.clone();
    for i in 0..n * p {
        for j in 0..n * p {
            let mut e = cand.cov[i * n * p + j];
            if i / p == j / p {
                e -= cand_aleatoric[(i / p) * p * p + (i % p) * p + j % p];
            }
            cov[i * n * p + j] += e;
        }
    }
    let brute_both = dense_quadratic(&cov, &r);
    assert!(
        (both.stat_forward - brute_both).abs() < 1e-8 * brute_both,
        "{} vs {brute_both}",
        both.stat_forward
    );
    assert!(both.stat_forward < test.stat_forward);
    assert_eq!(test.dof_forward, n * p);
    Ok(())
}

/// Candidates from the same dynamics merge, candidates from the flipped dynamics are inserted,
/// for every variant of the test, over 20 seeds with 300-row blocks and 100-row candidates (one
/// episode). Measured on this synthetic system (noise sd 0.05): both variants 0/20 false merges
/// and 0/20 false inserts (same-dynamics p-values are ~1: the statistic compares two models'
/// means, whose difference is far below the aleatoric noise the predictive covariance holds).
/// The bounds allow one error in twenty either way.
#[test]
fn merge_and_insert_rates_over_seeds() -> Result<()> {
    let seeds = 20;
    for test in [
        MergeTest::HeldOut,
        MergeTest::Supported,
        MergeTest::BothEpistemic,
        MergeTest::Literal,
    ] {
        let cfg = MemoryConfig {
            merge_test: test,
            ..small_config()
        };
        let (mut false_insert, mut false_merge) = (0, 0);
        for seed in 0..seeds {
            let mut memory = Memory::new(cfg.clone())?;
            memory.insert(flip_data(1.0, 300, 10 + seed), 0, seed)?;
            let same = memory
                .clone()
                .end_episode(flip_data(1.0, 100, 50 + seed), 1, 100 + seed)?;
            let other = memory.end_episode(flip_data(-1.0, 100, 80 + seed), 1, 200 + seed)?;
            false_insert += usize::from(same.action == DecisionKind::Inserted);
            false_merge += usize::from(other.action == DecisionKind::Merged);
        }
        eprintln!(
            "{test:?}: false-insert rate {false_insert}/{seeds}, false-merge rate {false_merge}/{seeds}"
        );
        assert!(
            false_merge <= 1,
            "{test:?}: false merges {false_merge}/{seeds}"
        );
        assert!(
            false_insert <= 1,
            "{test:?}: false inserts {false_insert}/{seeds}"
        );
    }
    Ok(())
}

/// The held-out test's statistic and p-value against the data it was built from: a block that
/// predicts the held-out half as well as the half-episode model does (the same dynamics) gets a
/// p-value far above the threshold; the flipped dynamics one near 0, and the block's p-values
/// are both those of the two folds. Without a tolerance or a start check (these rows are
/// i.i.d., with no common start): the statistic itself.
#[test]
fn held_out_test_separates_the_same_and_the_flipped_dynamics() -> Result<()> {
    let cfg = small_config();
    let mut memory = Memory::new(MemoryConfig {
        merge_test: MergeTest::HeldOut,
        held_out_tolerance: 0.0,
        held_out_start_rows: 0,
        ..cfg
    })?;
    memory.insert(flip_data(1.0, 300, 3), 0, 3)?;
    let same = memory.clone().end_episode(flip_data(1.0, 100, 4), 1, 4)?;
    let flipped = memory.end_episode(flip_data(-1.0, 100, 5), 1, 5)?;
    let (s, f) = (&same.tests[0], &flipped.tests[0]);
    assert_eq!((s.dof_forward, s.dof_backward), (50, 50));
    assert!(s.min_p() > 0.2, "same dynamics: {s:?}");
    assert!(f.p_forward < 1e-6 && f.p_backward < 1e-6, "flipped: {f:?}");
    assert!(
        f.stat_forward < -5.0 && f.stat_backward < -5.0,
        "flipped: {f:?}"
    );
    assert_eq!(same.action, DecisionKind::Merged);
    assert_eq!(flipped.action, DecisionKind::Inserted);
    Ok(())
}

/// The tolerance delta shifts each fold's z by `sqrt(n) delta / sd(d)`: linear in delta, so
/// the shifts at 2 delta are twice those at delta, and the same folds (same seeds) give the
/// same sd. The fixture's tolerance still inserts the flipped dynamics (they fall short by
/// more), one far above their cost merges them.
#[test]
fn held_out_tolerance_is_a_margin_on_the_mean_difference() -> Result<()> {
    let decide = |tolerance: f64, sign: f64| -> Result<Decision> {
        let mut memory = Memory::new(MemoryConfig {
            held_out_tolerance: tolerance,
            ..small_config()
        })?;
        memory.insert(flip_data(1.0, 300, 3), 0, 3)?;
        memory.end_episode(flip_data(sign, 100, 5), 1, 5)
    };
    let stats = |d: &Decision| (d.tests[0].stat_forward, d.tests[0].stat_backward);
    let (z0, z1, z2) = (
        stats(&decide(0.0, -1.0)?),
        stats(&decide(10.0, -1.0)?),
        stats(&decide(20.0, -1.0)?),
    );
    for (a, b, c) in [(z0.0, z1.0, z2.0), (z0.1, z1.1, z2.1)] {
        assert!(b > a, "a margin raises z: {a} -> {b}");
        assert!(
            ((c - a) - 2.0 * (b - a)).abs() < 1e-9 * (c - a).abs(),
            "z is linear in the margin: {a}, {b}, {c}"
        );
    }
    let fixture = small_config().held_out_tolerance;
    assert!(fixture > 0.0);
    assert_eq!(decide(fixture, -1.0)?.action, DecisionKind::Inserted);
    assert_eq!(decide(fixture, 1.0)?.action, DecisionKind::Merged);
    // A margin above what the flip costs per row merges it: the margin is an effect size.
    assert_eq!(decide(1000.0, -1.0)?.action, DecisionKind::Merged);
    Ok(())
}

/// The start check is the mean log-density difference over the episode's first k transitions
/// (held out in the backward fold); a block passes with both p-values above the threshold and
/// a start shortfall within the tolerance, or with no start shortfall at all.
#[test]
fn held_out_start_check_is_the_mean_over_the_first_transitions() -> Result<()> {
    let cfg = small_config();
    let fit = |d: &Dataset| -> Result<WorldModel> { Ok(WorldModel::fit(&cfg.model, d)?.0) };
    let block = fit(&flip_data(1.0, 300, 3))?;
    let episode = flip_data(-1.0, 40, 4);
    let [a, b] = halves(&episode)?;
    let (on_a, on_b) = (fit(&a)?, fit(&b)?);
    let own_first = on_b.row_log_likelihoods(a.inputs(), a.targets(), None)?;
    let theirs_first = block.row_log_likelihoods(a.inputs(), a.targets(), None)?;
    let k = 5;
    let want = (0..k).map(|i| theirs_first[i] - own_first[i]).sum::<f64>() / k as f64;
    let settings = |start_rows| HeldOutSettings {
        student_dof: None,
        tolerance: 0.0,
        start_rows,
    };
    let folds = HeldOutFolds::new(
        [(b.clone(), on_a.clone()), (a.clone(), on_b.clone())],
        settings(k),
    )?;
    let test = held_out_test(&folds, 0, &Predictive::Bayesian(&block))?;
    let got = test.start_effect.expect("a start check");
    assert!(
        (got - want).abs() < 1e-9 * want.abs().max(1.0),
        "{got} vs {want}"
    );
    assert!(
        got < 0.0,
        "the flipped dynamics fall short at the start: {got}"
    );
    assert!(
        !test.passes(0.0, -got * 0.5),
        "a shortfall beyond the tolerance fails"
    );
    let lenient = ChiSquareTest {
        p_forward: 1.0,
        p_backward: 1.0,
        ..test.clone()
    };
    assert!(lenient.passes(0.05, -got * 2.0));
    assert!(!lenient.passes(0.05, -got * 0.5));
    // A block that explains the start as well as the episode's own model passes whatever the
    // folds say.
    let good_start = ChiSquareTest {
        p_forward: 0.0,
        p_backward: 0.0,
        start_effect: Some(0.0),
        ..test.clone()
    };
    assert!(good_start.passes(0.05, 0.0));
    let no_check = ChiSquareTest {
        start_effect: None,
        fault: None,
        ..good_start
    };
    assert!(!no_check.passes(0.05, 1e9));
    let unchecked = held_out_test(
        &HeldOutFolds::new([(b, on_a), (a, on_b)], settings(0))?,
        0,
        &Predictive::Bayesian(&block),
    )?;
    assert_eq!(unchecked.start_effect, None);
    assert_eq!(
        (unchecked.stat_forward, unchecked.stat_backward),
        (test.stat_forward, test.stat_backward)
    );
    Ok(())
}

#[test]
fn held_out_tolerance_must_be_finite_and_not_negative() {
    for bad in [-1.0, f64::NAN, f64::INFINITY] {
        let cfg = MemoryConfig {
            held_out_tolerance: bad,
            ..small_config()
        };
        let err = cfg.validate();
        assert!(
            matches!(&err, Err(e) if e.to_string().contains("memory.held_out_tolerance")),
            "{bad}: {err:?}"
        );
    }
    let pure = MemoryConfig {
        held_out_tolerance: 0.0,
        ..small_config()
    };
    assert!(pure.validate().is_ok());
}

#[test]
fn held_out_dof_must_be_positive() {
    for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let cfg = MemoryConfig {
            held_out_dof: Some(bad),
            ..small_config()
        };
        let err = cfg.validate();
        assert!(
            matches!(&err, Err(e) if e.to_string().contains("memory.held_out_dof")),
            "{bad}: {err:?}"
        );
    }
    let student = MemoryConfig {
        held_out_dof: Some(4.0),
        ..small_config()
    };
    assert!(student.validate().is_ok());
}

#[test]
fn held_out_test_needs_four_transitions() -> Result<()> {
    let mut memory = Memory::new(MemoryConfig {
        merge_test: MergeTest::HeldOut,
        ..small_config()
    })?;
    memory.insert(flip_data(1.0, 100, 3), 0, 3)?;
    let err = memory.end_episode(flip_data(1.0, 3, 4), 1, 4);
    assert!(
        matches!(&err, Err(e) if e.to_string().contains("at least 4 transitions")),
        "{err:?}"
    );
    Ok(())
}

/// The Gaussian-process Bayes factor needs two transitions of an episode; with one the memory
/// says so and is left as it was.
#[test]
fn gp_bayes_factor_needs_two_transitions() -> Result<()> {
    let mut memory = Memory::new(MemoryConfig {
        merge_test: MergeTest::GpBayesFactor,
        ..small_config()
    })?;
    memory.insert(flip_data(1.0, 100, 3), 0, 3)?;
    let err = memory.end_episode(flip_data(1.0, 1, 4), 1, 4);
    assert!(
        matches!(&err, Err(e) if e.to_string().contains("gp_bayes_factor fits a Gaussian process and needs at least 2 transitions, got 1")),
        "{err:?}"
    );
    assert_eq!(memory.blocks().len(), 1);
    assert_eq!(memory.blocks()[0].data.rows(), 100);
    Ok(())
}

/// r^T C^-1 r by Gaussian elimination with partial pivoting (C dense, row-major).
fn dense_quadratic(c: &[f64], r: &[f64]) -> f64 {
    let n = r.len();
    let mut a: Vec<Vec<f64>> = (0..n)
        .map(|i| {
            let mut row = c[i * n..(i + 1) * n].to_vec();
            row.push(r[i]);
            row
        })
        .collect();
    for col in 0..n {
        let piv = (col..n)
            .max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))
            .unwrap_or(col);
        a.swap(col, piv);
        for row in col + 1..n {
            let f = a[row][col] / a[col][col];
            let pivot_row = a[col].clone();
            for (v, pv) in a[row].iter_mut().zip(&pivot_row).skip(col) {
                *v -= f * pv;
            }
        }
    }
    let mut z = vec![0.0; n];
    for i in (0..n).rev() {
        let s: f64 = (i + 1..n).map(|j| a[i][j] * z[j]).sum();
        z[i] = (a[i][n] - s) / a[i][i];
    }
    r.iter().zip(&z).map(|(x, y)| x * y).sum()
}

pub(crate) fn assert_same_memory(a: &Memory, b: &Memory) -> Result<()> {
    assert_eq!(a.blocks().len(), b.blocks().len());
    assert_eq!((a.last_used(), a.next_id()), (b.last_used(), b.next_id()));
    assert_eq!(a.config(), b.config());
    let probe = flip_data(1.0, 20, 999);
    for (x, y) in a.blocks().iter().zip(b.blocks()) {
        assert_eq!(x.id, y.id);
        assert_eq!(x.data, y.data);
        assert_eq!(x.history, y.history);
        assert_eq!(x.train_loss.to_bits(), y.train_loss.to_bits());
        assert_eq!(x.last_used_episode, y.last_used_episode);
        let bits = |v: &[f64]| v.iter().map(|r| r.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&x.reference), bits(&y.reference));
        assert_eq!(x.members.len(), y.members.len());
        for (mx, my) in x.ensemble().into_iter().zip(y.ensemble()) {
            assert_eq!(mx.predict(probe.inputs())?, my.predict(probe.inputs())?);
        }
    }
    Ok(())
}

#[test]
fn persistence_round_trip_is_exact_and_interrupted_saves_lose_nothing() -> Result<()> {
    let dir = tempfile::tempdir().map_err(|e| Error::io("tempdir", e))?;
    let mut memory = Memory::new(small_config())?;
    memory.insert(flip_data(1.0, 120, 1), 0, 1)?;
    memory.mark_used(0, 3)?;
    memory.save(dir.path())?;
    let saved = Memory::load(dir.path())?;
    assert_same_memory(&memory, &saved)?;
    // A bigger memory whose save fails before each file in turn.
    let mut bigger = memory.clone();
    bigger.insert(flip_data(-1.0, 120, 2), 1, 2)?;
    let mut calls = 0;
    bigger.save_with_hook(
        &tempfile::tempdir()
            .map_err(|e| Error::io("tempdir", e))?
            .path()
            .join("m"),
        &mut |_| {
            calls += 1;
            Ok(())
        },
    )?;
    for fail_at in 0..calls {
        let mut k = 0;
        let result = bigger.save_with_hook(dir.path(), &mut |path| {
            k += 1;
            if k == fail_at + 1 {
                Err(Error::io(path, std::io::Error::other("simulated crash")))
            } else {
                Ok(())
            }
        });
        assert!(result.is_err(), "save should fail at file {fail_at}");
        assert_same_memory(&memory, &Memory::load(dir.path())?)?;
    }
    bigger.save(dir.path())?;
    assert_same_memory(&bigger, &Memory::load(dir.path())?)?;
    let generations = std::fs::read_dir(dir.path())
        .map_err(|e| Error::io(dir.path(), e))?
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with("gen-"))
        .count();
    assert_eq!(
        generations, 1,
        "old generations are removed after a successful save"
    );
    Ok(())
}

#[test]
fn corrupt_truncated_and_foreign_directories_are_refused() -> Result<()> {
    let dir = tempfile::tempdir().map_err(|e| Error::io("tempdir", e))?;
    let mut memory = Memory::new(small_config())?;
    memory.insert(flip_data(1.0, 80, 1), 0, 1)?;
    memory.save(dir.path())?;
    let manifest = read_manifest(dir.path())?;
    let npy = dir.path().join(&manifest.blocks[0].dir).join("inputs.npy");
    let original = std::fs::read(&npy).map_err(|e| Error::io(&npy, e))?;
    let mut flipped = original.clone();
    let last = flipped.len() - 1;
    flipped[last] ^= 1;
    std::fs::write(&npy, &flipped).map_err(|e| Error::io(&npy, e))?;
    match Memory::load(dir.path()) {
        Err(Error::Corrupt { path, reason }) => {
            assert_eq!(path, npy);
            assert!(reason.contains("checksum"), "{reason}");
        }
        other => panic!("a corrupted block loaded: {other:?}"),
    }
    std::fs::write(&npy, &original).map_err(|e| Error::io(&npy, e))?;
    let mpath = dir.path().join(MANIFEST_FILE);
    let text = std::fs::read(&mpath).map_err(|e| Error::io(&mpath, e))?;
    std::fs::write(&mpath, &text[..text.len() / 2]).map_err(|e| Error::io(&mpath, e))?;
    assert!(matches!(Memory::load(dir.path()), Err(Error::Corrupt { path, .. }) if path == mpath));
    let foreign = String::from_utf8_lossy(&text).replace(MEMORY_FORMAT_NAME, "something-else");
    std::fs::write(&mpath, foreign.as_bytes()).map_err(|e| Error::io(&mpath, e))?;
    assert!(matches!(Memory::load(dir.path()), Err(Error::Corrupt { path, .. }) if path == mpath));
    let empty = tempfile::tempdir().map_err(|e| Error::io("tempdir", e))?;
    assert!(
        matches!(Memory::load(empty.path()), Err(Error::Io { path, .. }) if path.ends_with(MANIFEST_FILE))
    );
    Ok(())
}

/// The supported test compares two models only where both have data: on samples of the same
/// input distribution it keeps most rows; on disjoint inputs it keeps none and cannot merge.
#[test]
fn supported_test_compares_only_inside_both_data_hulls() -> Result<()> {
    let cfg = small_config();
    let a = flip_data(1.0, 200, 1);
    let b = flip_data(1.0, 100, 2);
    let shifted = {
        let mut x = b.inputs().to_vec();
        for row in x.chunks_exact_mut(3) {
            row[0] += 20.0;
            row[1] += 20.0;
        }
        Dataset::new(x, b.targets().to_vec(), 3, 2)?
    };
    let (ma, _) = crate::model::WorldModel::fit(&cfg.model, &a)?;
    let (mb, _) = crate::model::WorldModel::fit(&cfg.model, &b)?;
    let (ms, _) = crate::model::WorldModel::fit(&cfg.model, &shifted)?;
    let same = chi_square_test(&mb, &b, 0, &ma, &a, MergeTest::Supported)?;
    assert!(
        same.dof_forward >= a.rows() && same.dof_backward >= b.rows(),
        "same inputs keep at least half of the rows: {same:?}"
    );
    let apart = chi_square_test(&ms, &shifted, 0, &ma, &a, MergeTest::Supported)?;
    assert_eq!((apart.dof_forward, apart.dof_backward), (0, 0), "{apart:?}");
    assert_eq!(apart.min_p(), 0.0);
    Ok(())
}

/// The decision's reason names the rule that decided: a good start overriding failing folds, a
/// start shortfall beyond the tolerance failing passing folds, passing or failing folds; and the
/// memory's reasons say which block passed or which came closest and why it failed.
#[test]
fn decision_reasons_state_what_decided() -> Result<()> {
    let base = ChiSquareTest {
        block: 3,
        stat_forward: 0.0,
        dof_forward: 50,
        p_forward: 0.5,
        stat_backward: 0.0,
        dof_backward: 50,
        p_backward: 0.4,
        effect: -1.0,
        start_effect: None,
        log_density: None,
        log_bayes_factor: None,
        alternative: None,
        per_output: None,
        fault: None,
    };
    let with = |p: f64, start: Option<f64>| ChiSquareTest {
        p_forward: p,
        start_effect: start,
        ..base.clone()
    };
    let verdict = |t: &ChiSquareTest| t.verdict(0.05, 10.0);
    let override_ = verdict(&with(0.001, Some(2.0)));
    assert!(
        matches!(&override_, Ok(w) if w.contains("whatever the folds say") && w.contains("0.001")),
        "{override_:?}"
    );
    let short = verdict(&with(0.9, Some(-25.0)));
    assert!(
        matches!(&short, Err(w) if w.contains("25.0 nats each, more than the tolerance 10")),
        "{short:?}"
    );
    let pass = verdict(&with(0.9, Some(-3.0)));
    assert!(
        matches!(&pass, Ok(w) if w.contains("exceed 0.05") && w.contains("within the tolerance")),
        "{pass:?}"
    );
    let fail = verdict(&with(0.01, None));
    assert!(
        matches!(&fail, Err(w) if w.contains("0.010 (forward)") && w.contains("not both above 0.05")),
        "{fail:?}"
    );
    assert_eq!(with(0.01, None).passes(0.05, 10.0), fail.is_ok());

    let mut memory = Memory::new(small_config())?;
    memory.insert(flip_data(1.0, 200, 31), 0, 31)?;
    let merged = memory.end_episode(flip_data(1.0, 100, 32), 1, 32)?;
    assert_eq!(merged.action, DecisionKind::Merged);
    assert!(
        merged.reason.starts_with("block 0 passes: "),
        "{}",
        merged.reason
    );
    let inserted = memory.end_episode(flip_data(-1.0, 100, 33), 2, 33)?;
    assert_eq!(inserted.action, DecisionKind::Inserted);
    assert!(
        inserted
            .reason
            .starts_with("no block passes the held_out test; the best, block 0")
            && inserted.reason.contains("fails: "),
        "{}",
        inserted.reason
    );
    Ok(())
}

/// Rescaling the state's units (every input and target times 1000) changes no merge decision
/// of a fixed scenario, for the default held-out test, the block-features test (shared
/// features, decisions revisited, no constant in the system's units), the seed's
/// chi-square test and the Gaussian-process Bayes factor (on standardised rows): the models are fitted on z-scored data, and the tests compare
/// log-densities of the same rows (their ratios do not change with the units) or Mahalanobis
/// distances, which a change of units leaves alone.
#[test]
fn merge_decisions_do_not_depend_on_the_units() -> Result<()> {
    let scaled = |d: Dataset, c: f64| -> Result<Dataset> {
        let x = d.inputs().iter().map(|v| v * c).collect();
        let y = d.targets().iter().map(|v| v * c).collect();
        Dataset::new(x, y, d.input_dim(), d.output_dim())
    };
    let literal = MemoryConfig {
        merge_test: MergeTest::Literal,
        ..small_config()
    };
    let gp = MemoryConfig {
        merge_test: MergeTest::GpBayesFactor,
        ..small_config()
    };
    for (name, config) in [
        ("default", small_config()),
        ("block features", block_features_config()),
        ("literal", literal),
        ("gp bayes factor", gp),
    ] {
        // Each decision, the blocks consolidation absorbed after it, and the final blocks'
        // episodes.
        type Decisions = Vec<(DecisionKind, usize, Vec<(usize, usize)>)>;
        let run = |c: f64| -> Result<(Decisions, Vec<Vec<usize>>)> {
            let mut memory = Memory::new(config.clone())?;
            memory.insert(scaled(flip_data(1.0, 150, 41), c)?, 0, 41)?;
            let mut out = Vec::new();
            for (k, sign) in [1.0, -1.0, -1.0, 1.0].into_iter().enumerate() {
                let seed = 42 + k as u64;
                let episode = scaled(flip_data(sign, 100, seed), c)?;
                let d = memory.end_episode(episode, k + 1, seed)?;
                out.push((d.action, d.block, absorbed_pairs(&d)));
            }
            let mut blocks: Vec<Vec<usize>> = (memory.blocks().iter())
                .map(|b| {
                    let mut e: Vec<usize> = b.history.iter().map(|h| h.episode).collect();
                    e.sort_unstable();
                    e
                })
                .collect();
            blocks.sort();
            Ok((out, blocks))
        };
        let (plain, thousand) = (run(1.0)?, run(1000.0)?);
        assert_eq!(plain, thousand, "{name}");
        // The scenario exercises both outcomes: episodes of the same dynamics end in one
        // block, the flipped ones in another.
        assert_eq!(
            plain.1,
            [vec![0, 1, 4], vec![2, 3]],
            "{name}: {:?}",
            plain.0
        );
    }
    Ok(())
}

/// A block id the memory does not hold is its own error, naming the id.
#[test]
fn unknown_block_ids_are_named() -> Result<()> {
    let mut memory = Memory::new(small_config())?;
    let e = memory.mark_used(3, 0).unwrap_err();
    assert!(matches!(e, Error::NoBlock { id: 3 }), "{e}");
    assert_eq!(e.to_string(), "the memory has no block 3");
    Ok(())
}

/// A block whose predictive cannot be evaluated on the episode's rows (here a covariance
/// scaled to underflow, as a block far from its data can overflow) is untestable: it fails
/// with the fault as its reason and ranks below every testable block, and the memory goes on.
#[test]
fn an_untestable_block_fails_with_its_fault_and_ranks_last() -> Result<()> {
    let cfg = small_config();
    let fit = |d: &Dataset| -> Result<WorldModel> { Ok(WorldModel::fit(&cfg.model, d)?.0) };
    let good = fit(&flip_data(1.0, 300, 3))?;
    let mut broken = good.clone();
    broken.set_calibration_scale(1e-320)?;
    let [a, b] = halves(&flip_data(1.0, 100, 4))?;
    let (on_a, on_b) = (fit(&a)?, fit(&b)?);
    let folds = HeldOutFolds::new(
        [(b, on_a), (a, on_b)],
        HeldOutSettings {
            student_dof: None,
            tolerance: cfg.held_out_tolerance,
            start_rows: cfg.held_out_start_rows,
        },
    )?;
    let bad = held_out_test(&folds, 1, &Predictive::Bayesian(&broken))?;
    let fault = bad.fault.clone().expect("a fault");
    assert!(
        fault.contains("non-finite") || fault.contains("not both finite"),
        "{fault}"
    );
    let why = bad
        .verdict(cfg.threshold(), cfg.held_out_tolerance)
        .expect_err("an untestable block fails");
    assert!(
        why.starts_with(&format!("it could not be tested: {fault}")),
        "{why}"
    );
    let ok = held_out_test(&folds, 0, &Predictive::Bayesian(&good))?;
    assert!(ok.fault.is_none() && ok.passes(cfg.threshold(), cfg.held_out_tolerance));
    assert_eq!(
        bad.compare(&ok, MergeTest::HeldOut),
        std::cmp::Ordering::Less
    );
    // Its record round-trips through summary.json (NaN and -inf as null, read back as NaN).
    let json = serde_json::to_string(&bad).map_err(|e| Error::config("json", e.to_string()))?;
    let back: ChiSquareTest =
        serde_json::from_str(&json).map_err(|e| Error::config("json", e.to_string()))?;
    assert_eq!(back.fault, bad.fault);
    Ok(())
}

#[test]
fn refit_subsets_spread_from_the_first_to_the_newest_episode() {
    assert_eq!(super::block::refit_subset(3, 5), vec![0, 1, 2]);
    assert_eq!(super::block::refit_subset(7, 1), vec![6]);
    assert_eq!(super::block::refit_subset(5, 2), vec![0, 4]);
    assert_eq!(super::block::refit_subset(10, 4), vec![0, 3, 6, 9]);
    for n in 1..60 {
        for limit in 1..12 {
            let kept = super::block::refit_subset(n, limit);
            assert_eq!(kept.len(), n.min(limit), "{n} episodes, limit {limit}");
            assert!(kept.windows(2).all(|w| w[0] < w[1]), "{kept:?}");
            assert_eq!(kept.last(), Some(&(n - 1)), "the newest is kept");
            if limit > 1 {
                assert_eq!(kept[0], 0, "the first is kept");
            }
        }
    }
}

#[test]
fn a_block_past_the_refit_limit_trains_on_its_subset_and_fits_the_last_layer_on_all() -> Result<()>
{
    let mut memory = Memory::new(MemoryConfig {
        refit_episodes: 2,
        ..small_config()
    })?;
    let episodes: Vec<Dataset> = (0..3).map(|e| flip_data(1.0, 80, 20 + e)).collect();
    let id = memory.insert(episodes[0].clone(), 0, 7)?;
    memory.end_episode_known(episodes[1].clone(), 1, 8, Some(id))?;
    memory.end_episode_known(episodes[2].clone(), 2, 9, Some(id))?;
    let block = memory.block(id).ok_or(Error::NoBlock { id })?;
    assert_eq!(block.data.rows(), 240, "the block keeps every transition");
    // The network: trained as the memory trains, on the first and the newest episode only.
    let mut config = memory.config().model.clone();
    config.train.seed = 9;
    let subset = Dataset::concat(&[&episodes[0], &episodes[2]])?.expect("two episodes");
    let (expected, _, _) = WorldModel::fit_calibrated(&config, &subset, &[80, 80])?;
    // The last layer: the exact posterior on all 240 transitions with that network.
    let expected = WorldModel::from_network(expected.network().clone(), &block.data, &config.blr)?;
    let probe = flip_data(1.0, 20, 99);
    let (got, want) = (
        block.model.predict(probe.inputs())?,
        expected.predict(probe.inputs())?,
    );
    assert_eq!(got.mean, want.mean);
    assert_eq!(got.epistemic, want.epistemic);
    // And not the posterior of the subset alone: its epistemic variance is larger.
    let on_subset = WorldModel::from_network(expected.network().clone(), &subset, &config.blr)?;
    let narrower = on_subset.predict(probe.inputs())?.epistemic;
    assert!(
        // The first output's variance, element (0, 0) of each row's 2 x 2 covariance.
        got.epistemic
            .iter()
            .step_by(4)
            .zip(narrower.iter().step_by(4))
            .all(|(a, b)| a < b),
        "the posterior on all the data is tighter than on the subset"
    );
    Ok(())
}

/// A block past `keep_episodes` drops the transitions of the episodes it took in first: its
/// history marks them forgotten, its data, references and last layer are those of the newest
/// episodes alone, and it saves and loads so; a manifest whose history disagrees with its data
/// is refused.
#[test]
fn a_block_past_keep_episodes_forgets_its_first_episodes() -> Result<()> {
    let mut memory = Memory::new(MemoryConfig {
        keep_episodes: 2,
        ..small_config()
    })?;
    let episodes: Vec<Dataset> = (0..4usize)
        .map(|e| flip_data(1.0, 60 + 10 * e, 40 + e as u64))
        .collect();
    let id = memory.insert(episodes[0].clone(), 0, 7)?;
    for e in 1..4 {
        memory.end_episode_known(episodes[e].clone(), e, 7 + e as u64, Some(id))?;
    }
    let block = memory.block(id).ok_or(Error::NoBlock { id })?;
    let forgotten: Vec<bool> = block.history.iter().map(|e| e.forgotten).collect();
    assert_eq!(forgotten, [true, true, false, false]);
    assert_eq!(block.held_lengths(), [80, 90]);
    let newest = Dataset::concat(&[&episodes[2], &episodes[3]])?.ok_or(Error::NoBlock { id })?;
    assert_eq!(
        block.data, newest,
        "the newest two episodes' rows, in order"
    );
    assert_eq!(block.reference.len(), newest.rows());
    let stored: Vec<usize> = memory.episodes()?.iter().map(|e| e.0).collect();
    assert_eq!(stored, [2, 3], "only the held episodes are rebuilt");
    // The last layer: the exact posterior on the held rows with the block's network.
    let blr = memory.config().last_layer(2);
    let want = WorldModel::from_network(block.model.network().clone(), &newest, &blr)?;
    let probe = flip_data(1.0, 20, 99);
    assert_eq!(
        block.model.predict(probe.inputs())?,
        want.predict(probe.inputs())?
    );
    let dir = tempfile::tempdir().map_err(|e| Error::io("tempdir", e))?;
    memory.save(dir.path())?;
    assert_same_memory(&memory, &Memory::load(dir.path())?)?;
    // A manifest that claims the forgotten episodes are held no longer matches its data.
    let path = dir.path().join(MANIFEST_FILE);
    let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
    std::fs::write(
        &path,
        text.replace("\"forgotten\": true", "\"forgotten\": false"),
    )
    .map_err(|e| Error::io(&path, e))?;
    match Memory::load(dir.path()) {
        Err(Error::Corrupt { path: p, reason }) => {
            assert_eq!(p, path);
            assert!(reason.contains("history holds 300 transitions"), "{reason}");
        }
        other => panic!("a manifest at odds with its data loaded: {other:?}"),
    }
    assert!(matches!(
        Memory::new(MemoryConfig {
            keep_episodes: 0,
            ..small_config()
        }),
        Err(Error::InvalidConfig { field, .. }) if field == "memory.keep_episodes"
    ));
    Ok(())
}

/// With `power_per_episode` a block of E episodes has its last layer fitted at the model's
/// likelihood power over E, on its own network or on shared features, merged past the refit
/// limit or not: a block of one episode keeps the model's power, and the tempered block is
/// wider than the exact posterior on the same network and rows.
#[test]
fn power_per_episode_fits_a_block_of_e_episodes_at_the_power_over_e() -> Result<()> {
    let base = 0.5;
    let config = |shared_features, power_per_episode| {
        let mut c = MemoryConfig {
            refit_episodes: 2,
            shared_features,
            power_per_episode,
            ..small_config()
        };
        c.model.blr.likelihood_power = base;
        c
    };
    let probe = flip_data(1.0, 20, 99);
    for shared in [false, true] {
        let mut memory = Memory::new(config(shared, true))?;
        let episodes: Vec<Dataset> = (0..3).map(|e| flip_data(1.0, 80, 20 + e)).collect();
        let three = memory.insert(episodes[0].clone(), 0, 7)?;
        let one = memory.insert(flip_data(-1.0, 80, 30), 1, 8)?;
        memory.end_episode_known(episodes[1].clone(), 2, 9, Some(three))?;
        memory.end_episode_known(episodes[2].clone(), 3, 10, Some(three))?;
        for (id, e) in [(three, 3), (one, 1)] {
            let block = memory.block(id).ok_or(Error::NoBlock { id })?;
            assert_eq!(
                block.history.len(),
                e,
                "shared {shared}: block {id}'s episodes"
            );
            let power = block.model.blr_config().likelihood_power;
            assert_eq!(power, base / e as f64, "shared {shared}: block {id}");
            let mut blr = memory.config().model.blr.clone();
            blr.likelihood_power = power;
            let want = WorldModel::from_network(block.model.network().clone(), &block.data, &blr)?;
            assert_eq!(
                block.model.predict(probe.inputs())?,
                want.predict(probe.inputs())?,
                "shared {shared}: block {id}'s last layer is fitted on all its rows at that power"
            );
        }
        let block = memory.block(three).ok_or(Error::NoBlock { id: three })?;
        let at_model_power = WorldModel::from_network(
            block.model.network().clone(),
            &block.data,
            &memory.config().model.blr,
        )?;
        let (tempered, at_model_power) = (
            block.model.predict(probe.inputs())?.epistemic,
            at_model_power.predict(probe.inputs())?.epistemic,
        );
        assert!(
            tempered
                .iter()
                .step_by(4)
                .zip(at_model_power.iter().step_by(4))
                .all(|(t, x)| t > x),
            "shared {shared}: the tempered block is wider than at the model's power"
        );
    }
    // Off, every block keeps the model's power.
    let mut memory = Memory::new(config(false, false))?;
    let id = memory.insert(flip_data(1.0, 80, 20), 0, 7)?;
    memory.end_episode_known(flip_data(1.0, 80, 21), 1, 8, Some(id))?;
    let block = memory.block(id).ok_or(Error::NoBlock { id })?;
    assert_eq!(block.model.blr_config().likelihood_power, base);
    Ok(())
}

/// With shared features every block holds the one network trained on all blocks' coded
/// transitions, its code held fixed, and a last layer on its own transitions: exactly what
/// that training gives by hand; the blocks' networks differ only in the first layer's and the
/// heads' biases; each block explains its own sign better than the other's.
#[test]
fn shared_features_give_every_block_the_shared_network_with_its_code() -> Result<()> {
    let mut memory = Memory::new(MemoryConfig {
        shared_features: true,
        ..small_config()
    })?;
    let (plus, minus) = (flip_data(1.0, 200, 31), flip_data(-1.0, 200, 32));
    let a = memory.insert(plus.clone(), 0, 5)?;
    let b = memory.insert(minus.clone(), 1, 6)?;
    assert_eq!(memory.blocks().len(), 2);
    // By hand: the network of the last insert's seed on both blocks' coded rows.
    let mut config = memory.config().model.clone();
    config.train.seed = 6;
    let coded = Dataset::concat(&[&plus.with_one_hot(0, 2)?, &minus.with_one_hot(1, 2)?])?
        .expect("two blocks");
    let (net, _) = config.fit(&coded)?;
    for (id, data, code) in [(a, &plus, [1.0, 0.0]), (b, &minus, [0.0, 1.0])] {
        let block = memory.block(id).ok_or(Error::NoBlock { id })?;
        let own = net.with_inputs_fixed(&[(3, code[0]), (4, code[1])])?;
        assert_eq!(block.model.network(), &own, "block {id}'s network");
        let want = WorldModel::from_network(own, data, &config.blr)?;
        let probe = flip_data(1.0, 10, 40);
        assert_eq!(
            block.model.predict(probe.inputs())?,
            want.predict(probe.inputs())?,
            "block {id}'s last layer is fitted on its own rows"
        );
    }
    // One network: the deeper layers are the same; the first layer's bias carries the code.
    let (na, nb) = (
        memory
            .block(a)
            .ok_or(Error::NoBlock { id: a })?
            .model
            .network(),
        memory
            .block(b)
            .ok_or(Error::NoBlock { id: b })?
            .model
            .network(),
    );
    let tensor = |n: &crate::model::Network, name: &str| -> Vec<f32> {
        let t = n.tensors().iter().find(|t| t.name == name).expect("tensor");
        n.params()[t.offset..t.offset + t.len()].to_vec()
    };
    assert_eq!(tensor(na, "hidden.1.weight"), tensor(nb, "hidden.1.weight"));
    assert_eq!(tensor(na, "hidden.0.weight"), tensor(nb, "hidden.0.weight"));
    assert_ne!(tensor(na, "hidden.0.bias"), tensor(nb, "hidden.0.bias"));
    // Each block explains fresh data of its own sign better than the other block does.
    for (sign, own, other) in [(1.0, a, b), (-1.0, b, a)] {
        let fresh = flip_data(sign, 100, 50);
        let ll = |id: usize| -> Result<f64> {
            let m = &memory.block(id).ok_or(Error::NoBlock { id })?.model;
            m.log_likelihood(fresh.inputs(), fresh.targets())
        };
        assert!(ll(own)? > ll(other)?, "sign {sign}");
    }
    // A merge retrains the shared network too: the merged block keeps its code.
    let decision = memory.end_episode(flip_data(1.0, 100, 33), 2, 7)?;
    assert_eq!(
        (decision.action, decision.block),
        (DecisionKind::Merged, a),
        "{}",
        decision.reason
    );
    assert_eq!(
        memory.block(a).ok_or(Error::NoBlock { id: a })?.data.rows(),
        300
    );
    // Settings it cannot serve are refused.
    for bad in [
        MemoryConfig {
            shared_features: true,
            ensemble: 3,
            ..small_config()
        },
        MemoryConfig {
            shared_features: true,
            model: ModelConfig {
                calibration: crate::model::Calibration::Likelihood,
                ..small_config().model
            },
            ..small_config()
        },
    ] {
        let err = Memory::new(bad).expect_err("refused");
        assert!(err.to_string().contains("shared_features"), "{err}");
    }
    Ok(())
}

/// [`small_config`] with decisions revisited ([`MemoryConfig::consolidate`]) and the held-out
/// test at no margin: a block passes unless it predicts a half significantly worse than the
/// episode's own half-model does.
/// Each of a decision's absorptions as (absorbed block, block it joined), in order.
fn absorbed_pairs(d: &Decision) -> Vec<(usize, usize)> {
    d.absorbed.iter().map(|a| (a.block, a.into)).collect()
}

fn consolidating_config() -> MemoryConfig {
    MemoryConfig {
        consolidate: true,
        held_out_tolerance: 0.0,
        held_out_start_rows: 0,
        ..small_config()
    }
}

#[test]
fn a_blocks_reference_is_its_episodes_held_out_test_kept_for_later() -> Result<()> {
    let config = consolidating_config();
    let mut memory = Memory::new(config.clone())?;
    let data = flip_data(1.0, 100, 3);
    let id = memory.insert(data.clone(), 0, 7)?;
    // Each half's rows under the model of the other half, in the episode's order.
    let mut model = config.model.clone();
    model.train.seed = 7;
    let cross = crate::model::CrossFit::new(&model, &data, &[100])?;
    let [(first, of_second), (second, of_first)] = cross.folds;
    let mut want = of_second.row_log_likelihoods(first.inputs(), first.targets(), None)?;
    want.extend(of_first.row_log_likelihoods(second.inputs(), second.targets(), None)?);
    let block = memory.block(id).ok_or(Error::NoBlock { id })?.clone();
    assert_eq!(block.reference, want);
    // Tested again against a block, the episode's kept reference gives the test it had.
    let other = memory.insert(flip_data(1.0, 200, 4), 1, 8)?;
    let against = memory.block(other).ok_or(Error::NoBlock { id: other })?;
    let settings = HeldOutSettings {
        student_dof: None,
        tolerance: 0.0,
        start_rows: 0,
    };
    let folds = HeldOutFolds::new([(second, of_first), (first, of_second)], settings)?;
    let direct = held_out_test(&folds, other, &against.predictive())?;
    let (again, pooled) = absorb_test(
        other,
        &against.predictive(),
        &block.data,
        &block.reference,
        &[100],
        settings,
    )?;
    assert_eq!(direct, again);
    // The pooled p-value is Vuong's over both halves' differences at once.
    let d: Vec<f64> = against
        .predictive()
        .row_log_likelihoods(block.data.inputs(), block.data.targets(), None)?
        .iter()
        .zip(&block.reference)
        .map(|(a, b)| a - b)
        .collect();
    let mean = d.iter().sum::<f64>() / 100.0;
    let sd = (d.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / 99.0).sqrt();
    let z = 10.0 * mean / sd;
    let want_p = 0.5 * statrs::function::erf::erfc(-z / std::f64::consts::SQRT_2);
    assert!((pooled - want_p).abs() < 1e-9, "{pooled} {want_p}");
    // Bad shapes are named.
    let e = absorb_test(
        other,
        &against.predictive(),
        &block.data,
        &want[..99],
        &[100],
        settings,
    )
    .err()
    .map(|e| e.to_string())
    .unwrap_or_default();
    assert!(e.contains("reference log-densities"), "{e}");
    Ok(())
}

#[test]
fn consolidation_absorbs_a_block_of_the_same_dynamics_and_keeps_the_flipped_apart() -> Result<()> {
    let mut memory = Memory::new(consolidating_config())?;
    memory.insert(flip_data(1.0, 100, 1), 0, 1)?;
    // A second episode of the same dynamics kept apart by the caller, as a young memory's test
    // may keep it: a redundant block. A caller's decision is not revisited at once.
    let kept = memory.end_episode_chosen(flip_data(1.0, 100, 2), 1, 2, None, "kept apart")?;
    assert_eq!(kept.action, DecisionKind::Inserted);
    assert!(kept.absorbed.is_empty());
    assert_eq!(memory.blocks().len(), 2);
    // The next decision of the test revisits it: the flipped episode is a block of its own,
    // the redundant block joins the first.
    let d = memory.end_episode(flip_data(-1.0, 100, 3), 2, 3)?;
    assert_eq!(
        (d.action, d.block),
        (DecisionKind::Inserted, 2),
        "{}",
        d.reason
    );
    let pairs = absorbed_pairs(&d);
    assert_eq!(pairs, [(1, 0)]);
    let a = &d.absorbed[0];
    assert!(a.reason.contains("absorbed into block 0"), "{}", a.reason);
    let ids: Vec<usize> = memory.blocks().iter().map(|b| b.id).collect();
    assert_eq!(ids, [0, 2]);
    let first = memory.block(0).ok_or(Error::NoBlock { id: 0 })?;
    let episodes: Vec<usize> = first.history.iter().map(|e| e.episode).collect();
    assert_eq!(episodes, [0, 1]);
    assert_eq!(first.data.rows(), 200);
    assert!(first.reference.len() == 200 && first.reference.iter().all(|r| r.is_finite()));
    // The consolidated memory round-trips with its references.
    let dir = tempfile::tempdir().map_err(|e| Error::io("tempdir", e))?;
    memory.save(dir.path())?;
    assert_same_memory(&memory, &Memory::load(dir.path())?)?;
    // Consolidation revisits the held-out test and needs it.
    let e = Memory::new(MemoryConfig {
        merge_test: MergeTest::Literal,
        ..consolidating_config()
    })
    .err()
    .map(|e| e.to_string())
    .unwrap_or_default();
    assert!(
        e.contains("memory.consolidate") && e.contains("held_out"),
        "{e}"
    );
    Ok(())
}

#[test]
fn with_consolidation_a_candidate_joins_the_largest_block_it_passes() -> Result<()> {
    let mut memory = Memory::new(consolidating_config())?;
    memory.insert(flip_data(1.0, 100, 1), 0, 1)?;
    memory.end_episode_chosen(flip_data(1.0, 100, 2), 1, 2, Some(0), "merged")?;
    memory.end_episode_chosen(flip_data(1.0, 100, 3), 2, 3, None, "kept apart")?;
    let d = memory.end_episode(flip_data(1.0, 100, 4), 3, 4)?;
    let passing: Vec<usize> = d
        .tests
        .iter()
        .filter(|t| t.passes(0.05, 0.0))
        .map(|t| t.block)
        .collect();
    assert_eq!(passing, [0, 1], "{}", d.reason);
    assert_eq!((d.action, d.block), (DecisionKind::Merged, 0));
    assert!(
        d.reason.contains("as the largest (2 episodes)"),
        "{}",
        d.reason
    );
    Ok(())
}

/// [`BlockChoice::Likelihood`]: of the blocks a candidate passes it joins the one whose
/// predictive gives its held-out rows the highest log-density, not the largest, and the reason
/// says so.
#[test]
fn by_likelihood_a_candidate_joins_the_block_that_explains_it_best() -> Result<()> {
    let config = MemoryConfig {
        choose_block: BlockChoice::Likelihood,
        ..consolidating_config()
    };
    let mut memory = Memory::new(config)?;
    memory.insert(flip_data(1.0, 100, 1), 0, 1)?;
    memory.end_episode_chosen(flip_data(1.0, 100, 2), 1, 2, Some(0), "merged")?;
    memory.end_episode_chosen(flip_data(1.0, 300, 3), 2, 3, None, "kept apart")?;
    let d = memory.end_episode(flip_data(1.0, 100, 4), 3, 4)?;
    let passing: Vec<&ChiSquareTest> = d.tests.iter().filter(|t| t.passes(0.5, 0.0)).collect();
    assert_eq!(passing.len(), 2, "{}", d.reason);
    let density = |t: &ChiSquareTest| t.log_density.expect("a held-out log-density");
    let best = passing
        .iter()
        .max_by(|a, b| density(a).total_cmp(&density(b)))
        .expect("passing blocks");
    assert_eq!((d.action, d.block), (DecisionKind::Merged, best.block));
    assert!(
        d.reason
            .contains("by its mean log-density of the held-out rows")
            && !d.reason.contains("as the largest"),
        "{}",
        d.reason
    );
    // The block of one 300-row episode explains the candidate better than the block of two
    // 100-row episodes: the choice differs from the largest.
    assert_eq!(best.block, 1, "{:?}", d.tests);
    let e = Memory::new(MemoryConfig {
        merge_test: MergeTest::Literal,
        consolidate: false,
        choose_block: BlockChoice::Likelihood,
        ..small_config()
    })
    .err()
    .map(|e| e.to_string())
    .unwrap_or_default();
    assert!(e.contains("memory.choose_block"), "{e}");
    Ok(())
}

/// With `absorb_equal = false` consolidation does not join two blocks of one episode each; once
/// a third episode has joined one of them, the other is absorbed into it.
#[test]
fn without_absorb_equal_a_single_episode_waits_for_a_larger_block() -> Result<()> {
    let mut memory = Memory::new(MemoryConfig {
        absorb_equal: false,
        ..consolidating_config()
    })?;
    memory.insert(flip_data(1.0, 100, 1), 0, 1)?;
    memory.end_episode_chosen(flip_data(1.0, 100, 2), 1, 2, None, "kept apart")?;
    let d = memory.end_episode(flip_data(-1.0, 100, 3), 2, 3)?;
    assert_eq!(d.action, DecisionKind::Inserted, "{}", d.reason);
    assert!(d.absorbed.is_empty(), "{:?}", d.absorbed);
    assert_eq!(memory.blocks().len(), 3);
    let d = memory.end_episode(flip_data(1.0, 100, 4), 3, 4)?;
    assert_eq!(d.action, DecisionKind::Merged, "{}", d.reason);
    let pairs = absorbed_pairs(&d);
    let other = 1 - d.block;
    assert_eq!(pairs, [(other, d.block)], "{}", d.reason);
    assert_eq!(memory.blocks().len(), 2);
    Ok(())
}

/// With `retest_unchanged = false` consolidation tests only pairs one of whose blocks gained
/// data at this episode's end: two blocks of one dynamics that a decision kept apart stay apart
/// while an episode of other dynamics is inserted (by default that episode's consolidation
/// joins them), and join once one of them has grown.
#[test]
fn without_retest_unchanged_a_pair_waits_for_new_evidence() -> Result<()> {
    let kept_apart = |retest_unchanged| -> Result<Memory> {
        let mut memory = Memory::new(MemoryConfig {
            retest_unchanged,
            ..consolidating_config()
        })?;
        let a = memory.insert(flip_data(1.0, 100, 1), 0, 1)?;
        memory.end_episode_chosen(flip_data(1.0, 100, 2), 1, 2, Some(a), "same")?;
        memory.end_episode_chosen(flip_data(1.0, 100, 3), 2, 3, None, "kept apart")?;
        Ok(memory)
    };
    let mut memory = kept_apart(true)?;
    let d = memory.end_episode(flip_data(-1.0, 100, 4), 3, 4)?;
    assert_eq!(d.action, DecisionKind::Inserted, "{}", d.reason);
    assert_eq!(absorbed_pairs(&d), [(1, 0)], "{:?}", d.absorbed);

    let mut memory = kept_apart(false)?;
    let d = memory.end_episode(flip_data(-1.0, 100, 4), 3, 4)?;
    assert_eq!(d.action, DecisionKind::Inserted, "{}", d.reason);
    assert!(d.absorbed.is_empty(), "{:?}", d.absorbed);
    assert_eq!(memory.blocks().len(), 3);
    let d = memory.end_episode(flip_data(1.0, 100, 5), 4, 5)?;
    assert_eq!(d.action, DecisionKind::Merged, "{}", d.reason);
    let joined = absorbed_pairs(&d);
    assert!(
        matches!(joined[..], [(0, 1)] | [(1, 0)]),
        "{:?}",
        d.absorbed
    );
    assert_eq!(memory.blocks().len(), 2);
    Ok(())
}

/// [`MemoryConfig::absorb_folds`]: a block whose episode follows block A's dynamics in its
/// first half and the flipped dynamics in its second passes A on both halves pooled (the first
/// half's reference, a model of the flipped half, explains it far worse than A does) though A
/// predicts the flipped half worse than its reference does: pooled, consolidation
/// absorbs it into A; by folds it stays apart, while a block of A's dynamics still joins A.
#[test]
fn by_folds_consolidation_absorbs_only_a_block_each_of_whose_halves_passes() -> Result<()> {
    let consolidated = |absorb_folds, kept: Dataset| -> Result<(Memory, Decision)> {
        // Between the mixed block's flipped fold (p = 0.101) and the same-dynamics block's
        // folds (1.000 and 0.981).
        let mut memory = Memory::new(MemoryConfig {
            absorb_folds,
            held_out_threshold: 0.25,
            ..consolidating_config()
        })?;
        let a = memory.insert(flip_data(1.0, 100, 1), 0, 1)?;
        memory.end_episode_chosen(flip_data(1.0, 100, 2), 1, 2, Some(a), "same")?;
        memory.end_episode_chosen(kept, 2, 3, None, "kept apart")?;
        let d = memory.end_episode(flip_data(-1.0, 100, 6), 3, 6)?;
        assert_eq!(d.action, DecisionKind::Inserted, "{}", d.reason);
        Ok((memory, d))
    };
    let mixed = || -> Result<Dataset> {
        Dataset::concat(&[&flip_data(1.0, 50, 3), &flip_data(-1.0, 50, 4)])?
            .ok_or_else(|| Error::config("test", "no rows"))
    };
    let (_, pooled) = consolidated(false, mixed()?)?;
    assert_eq!(absorbed_pairs(&pooled), [(1, 0)], "{:?}", pooled.absorbed);
    let reason = &pooled.absorbed[0].reason;
    assert!(
        reason.contains("0.101 (forward) and 1.000 (backward)"),
        "{reason}"
    );
    let (memory, by_folds) = consolidated(true, mixed()?)?;
    assert!(by_folds.absorbed.is_empty(), "{:?}", by_folds.absorbed);
    assert_eq!(memory.blocks().len(), 3);
    let (memory, same) = consolidated(true, flip_data(1.0, 100, 5))?;
    assert_eq!(absorbed_pairs(&same), [(1, 0)], "{:?}", same.absorbed);
    assert_eq!(memory.blocks().len(), 2);
    Ok(())
}

/// [`HeldOutReference::BlockFeatures`]: each held-out half is compared with the block's own
/// network and a last layer fitted on the other half. The folds' densities are exactly that;
/// a retest's reference ([`reference_on_features`]) is the same per episode, so a retest of
/// one episode gives the test it had.
#[test]
fn the_block_features_reference_is_a_last_layer_on_the_other_half() -> Result<()> {
    let cfg = small_config();
    let fit = |d: &Dataset| -> Result<WorldModel> { Ok(WorldModel::fit(&cfg.model, d)?.0) };
    let block = fit(&flip_data(1.0, 300, 3))?;
    let episode = flip_data(1.0, 40, 4);
    let [a, b] = halves(&episode)?;
    let settings = HeldOutSettings {
        student_dof: None,
        tolerance: 0.0,
        start_rows: 0,
    };
    let folds = HeldOutFolds::new([(b.clone(), fit(&a)?), (a.clone(), fit(&b)?)], settings)?;
    let on = folds
        .on_features(&block, HeldOutReference::BlockFeatures)?
        .map_err(Error::non_finite)?;
    let layer = |given: &Dataset| {
        WorldModel::from_network(block.network().clone(), given, block.blr_config())
    };
    let ll = |m: &WorldModel, d: &Dataset| m.row_log_likelihoods(d.inputs(), d.targets(), None);
    let (of_a, of_b) = (ll(&layer(&b)?, &a)?, ll(&layer(&a)?, &b)?);
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let d_forward: Vec<f64> = ll(&block, &b)?
        .iter()
        .zip(&of_b)
        .map(|(x, y)| x - y)
        .collect();
    let d_backward: Vec<f64> = ll(&block, &a)?
        .iter()
        .zip(&of_a)
        .map(|(x, y)| x - y)
        .collect();
    let test = held_out_test(&on, 0, &Predictive::Bayesian(&block))?;
    let want = 0.5 * (mean(&d_forward) + mean(&d_backward));
    assert!(
        (test.effect - want).abs() < 1e-9 * want.abs().max(1.0),
        "{test:?} {want}"
    );
    // The block's own log-density of both held-out halves, what choosing by likelihood uses.
    let own = mean(&[ll(&block, &b)?, ll(&block, &a)?].concat());
    let got = test.log_density.expect("a held-out log-density");
    assert!((got - own).abs() < 1e-9 * own.abs().max(1.0), "{got} {own}");
    assert_ne!(
        test,
        held_out_test(&folds, 0, &Predictive::Bayesian(&block))?
    );
    // The same folds without half-models: the same test on the block's features.
    let bare = HeldOutFolds::unreferenced(&episode, settings)?;
    assert!(bare.reference().iter().all(|v| v.is_nan()));
    let on_bare = bare
        .on_features(&block, HeldOutReference::BlockFeatures)?
        .map_err(Error::non_finite)?;
    assert_eq!(
        held_out_test(&on_bare, 0, &Predictive::Bayesian(&block))?,
        test
    );
    // A retest's reference, episode by episode, in the rows' order.
    let on_block = |d: &Dataset, lengths: &[usize]| {
        reference_on_features(&block, d, lengths, None, HeldOutReference::BlockFeatures)
    };
    let mut want = of_a.clone();
    want.extend(&of_b);
    let got = on_block(&episode, &[40])?.map_err(Error::non_finite)?;
    assert_eq!(got, want);
    let (again, _) = absorb_test(
        0,
        &Predictive::Bayesian(&block),
        &episode,
        &got,
        &[40],
        settings,
    )?;
    assert_eq!(again, test);
    // Several episodes (computed on several threads): each episode's own reference, in order.
    let (second, third) = (flip_data(1.0, 30, 5), flip_data(-1.0, 20, 6));
    let two = Dataset::concat(&[&episode, &second])?.expect("rows");
    let both = on_block(&two, &[40, 30])?.map_err(Error::non_finite)?;
    assert_eq!(&both[..40], &want[..]);
    let three = Dataset::concat(&[&episode, &second, &third])?.expect("rows");
    let all = on_block(&three, &[40, 30, 20])?.map_err(Error::non_finite)?;
    let alone =
        |d: &Dataset| -> Result<Vec<f64>> { on_block(d, &[d.rows()])?.map_err(Error::non_finite) };
    assert_eq!(all[..70], both[..]);
    assert_eq!(all[70..], alone(&third)?[..]);
    assert_eq!(both[40..], alone(&second)?[..]);
    let e = on_block(&two, &[40, 31])
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(e.contains("episode lengths"), "{e}");
    Ok(())
}

/// [`HeldOutReference::BlockPrior`]: each held-out half is compared with the block's network
/// and the prior of a last layer fitted on the other half, which has seen no row of the
/// episode; on the synthetic system the memory merges the same dynamics and inserts the
/// flipped against it.
#[test]
fn the_block_prior_reference_is_the_last_layers_prior() -> Result<()> {
    let config = MemoryConfig {
        held_out_reference: HeldOutReference::BlockPrior,
        shared_features: false,
        ..block_features_config()
    };
    let block = WorldModel::fit(&config.model, &flip_data(1.0, 300, 3))?.0;
    let episode = flip_data(1.0, 40, 4);
    let [a, b] = halves(&episode)?;
    let prior = |given: &Dataset| -> Result<WorldModel> {
        WorldModel::from_network(block.network().clone(), given, block.blr_config())?
            .with_prior_last_layer()
    };
    let ll = |m: &WorldModel, d: &Dataset| m.row_log_likelihoods(d.inputs(), d.targets(), None);
    let mut want = ll(&prior(&b)?, &a)?;
    want.extend(ll(&prior(&a)?, &b)?);
    let on_block = |r: HeldOutReference| -> Result<Vec<f64>> {
        reference_on_features(&block, &episode, &[40], None, r)?.map_err(Error::non_finite)
    };
    let got = on_block(HeldOutReference::BlockPrior)?;
    assert_eq!(got, want);
    // The prior knows less of the episode than a last layer fitted on its other half.
    let fitted = on_block(HeldOutReference::BlockFeatures)?;
    assert!(got.iter().sum::<f64>() < fitted.iter().sum::<f64>());

    same_merges_and_flipped_inserts(config)?;
    Ok(())
}

/// A memory of `config` with one block of 300 rows: an episode of the same dynamics merges
/// into it (tested on a clone), a flipped one is inserted. Returns the memory after the
/// flipped episode and the two decisions.
fn same_merges_and_flipped_inserts(config: MemoryConfig) -> Result<(Memory, [Decision; 2])> {
    let mut memory = Memory::new(config)?;
    memory.insert(flip_data(1.0, 300, 3), 0, 3)?;
    let same = memory.clone().end_episode(flip_data(1.0, 100, 4), 1, 4)?;
    assert_eq!(
        (same.action, same.block),
        (DecisionKind::Merged, 0),
        "{}",
        same.reason
    );
    let flipped = memory.end_episode(flip_data(-1.0, 100, 5), 1, 5)?;
    assert_eq!(flipped.action, DecisionKind::Inserted, "{}", flipped.reason);
    Ok((memory, [same, flipped]))
}

/// [`consolidating_config`] with the held-out test that has no constant in the system's units
/// (`configs/merge-tests/block-features.toml`): the block's network with a last layer on the
/// other half as the reference, p = 0.5, on shared features.
fn block_features_config() -> MemoryConfig {
    MemoryConfig {
        held_out_reference: HeldOutReference::BlockFeatures,
        held_out_threshold: 0.5,
        shared_features: true,
        ..consolidating_config()
    }
}

/// The memory with [`HeldOutReference::BlockFeatures`] merges the same dynamics and inserts the
/// flipped, at no margin; settings it cannot serve are refused with the setting's name.
#[test]
fn with_the_block_features_reference_the_memory_merges_the_same_and_inserts_the_flipped()
-> Result<()> {
    let config = MemoryConfig {
        shared_features: false,
        ..block_features_config()
    };
    let (memory, [same, flipped]) = same_merges_and_flipped_inserts(config.clone())?;
    // A block of one episode: the candidate's model must explain it too, and the reason says so.
    let back = "its one episode is explained by the candidate's model too";
    assert!(same.reason.contains(back), "{}", same.reason);
    assert!(flipped.tests[0].effect < -5.0, "{:?}", flipped.tests[0]);
    // The other way's evidence: a model of the same dynamics explains the block's episode
    // (trained on more rows than the reference's half episode), the flipped one does not.
    let block = memory.block(0).ok_or(Error::NoBlock { id: 0 })?.clone();
    let fit = |sign: f64| -> Result<WorldModel> {
        Ok(WorldModel::fit(&config.model, &flip_data(sign, 1000, 8))?.0)
    };
    let retest = memory.retested(&block)?;
    let (same, flipped) = (
        memory.explains(&fit(1.0)?, &retest)?,
        memory.explains(&fit(-1.0)?, &retest)?,
    );
    assert!(same > 0.5 && flipped < 1e-6, "{same} {flipped}");
    for bad in [
        MemoryConfig {
            merge_test: MergeTest::Literal,
            consolidate: false,
            ..config.clone()
        },
        MemoryConfig {
            ensemble: 3,
            ..config
        },
    ] {
        let e = Memory::new(bad)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.contains("memory.held_out_reference"), "{e}");
    }
    Ok(())
}
