//! The Gaussian-process Bayes factor of `same_function`: same function in another region of
//! the inputs, the action's sign flipped, units, the row budget and bad input.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use super::same_function::{
    Alternative, GaussianProcesses, SameFunction, SameFunctionSettings, log_bayes_factor,
};
use crate::Error;
use crate::model::Dataset;

/// `n` rows of y = (0.5 x1 + sign u, sin(2 x2) + 0.8 sign u) plus noise of sd 0.05, with x1 in
/// `lo..hi`, x2 and u in -1..1: `sign` is the actuator's polarity, `lo..hi` the region.
fn rows(sign: f64, lo: f64, hi: f64, n: usize, seed: u64) -> Dataset {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut x, mut y) = (Vec::new(), Vec::new());
    for _ in 0..n {
        let (x1, x2, u): (f64, f64, f64) = (
            rng.random_range(lo..hi),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let e: [f64; 2] = [rng.sample(StandardNormal), rng.sample(StandardNormal)];
        x.extend([x1, x2, u]);
        y.extend([
            0.5 * x1 + sign * u + 0.05 * e[0],
            (2.0 * x2).sin() + 0.8 * sign * u + 0.05 * e[1],
        ]);
    }
    Dataset::new(x, y, 3, 2).unwrap_or_else(|e| panic!("{e}"))
}

/// The same function seen in two regions that overlap only in part is one function (log BF >
/// 0); with the action's sign flipped it is two (log BF < 0).
#[test]
fn the_same_function_in_another_region_is_one_and_a_flipped_action_two() -> crate::Result<()> {
    let s = SameFunctionSettings::default();
    let block = rows(1.0, -1.0, 0.3, 60, 1);
    let same = log_bayes_factor(&block, &rows(1.0, -0.3, 1.0, 60, 2), &s)?;
    let flipped = log_bayes_factor(&block, &rows(-1.0, -0.3, 1.0, 60, 3), &s)?;
    assert!(same.log_bf > 0.0, "same dynamics: {}", same.log_bf);
    assert!(flipped.log_bf < 0.0, "flipped: {}", flipped.log_bf);
    assert_eq!(same.rows, [60, 60]);
    Ok(())
}

/// The outputs' factors sum to the factor; against "some outputs two" the log odds are those of
/// the mixture over the non-empty sets of outputs, enumerated here, stable where the factors
/// are thousands of nats, and decided by one output that two functions explain far better.
#[test]
fn some_outputs_weighs_every_set_of_differing_outputs() -> crate::Result<()> {
    let s = SameFunctionSettings::default();
    let flipped = log_bayes_factor(
        &rows(1.0, -1.0, 0.3, 40, 1),
        &rows(-1.0, -0.3, 1.0, 40, 3),
        &s,
    )?;
    assert_eq!(flipped.per_output.len(), 2);
    let sum: f64 = flipped.per_output.iter().sum();
    assert!((sum - flipped.log_bf).abs() <= 1e-12 * sum.abs().max(1.0));
    assert_eq!(flipped.log_odds(Alternative::EveryOutput), flipped.log_bf);
    // log p(same) / p(different), p(different) the mean over the non-empty sets S of
    // prod_{j in S} p2_j prod_{j not in S} p1_j, relative to prod_j p1_j: e^-b_j for j in S.
    let enumerated = |b: &[f64]| {
        let p = b.len();
        let mean = (1..1usize << p)
            .map(|set| {
                let log: f64 = (0..p).filter(|j| set >> j & 1 == 1).map(|j| -b[j]).sum();
                log.exp()
            })
            .sum::<f64>()
            / ((1usize << p) - 1) as f64;
        -mean.ln()
    };
    let of = |b: &[f64]| SameFunction {
        log_bf: b.iter().sum(),
        per_output: b.to_vec(),
        rows: [50, 50],
    };
    for b in [
        vec![3.0, -2.0, 0.5],
        vec![0.0, 0.0],
        vec![40.0, 35.0, 20.0, 31.0],
        vec![-20.0, 15.0],
        vec![1e-9, -1e-9, 2.0],
    ] {
        let (got, want) = (of(&b).log_odds(Alternative::SomeOutputs), enumerated(&b));
        assert!(
            (got - want).abs() <= 1e-9 * want.abs().max(1.0),
            "{b:?}: {got} against {want}"
        );
    }
    // Factors of thousands of nats: finite, and one output far below 0 decides.
    let strong = of(&[2000.0, 3000.0, 2500.0]).log_odds(Alternative::SomeOutputs);
    assert!(strong.is_finite() && strong > 1000.0, "{strong}");
    let one_differs = of(&[2000.0, 3000.0, -40.0]);
    assert!(one_differs.log_bf > 0.0);
    let odds = one_differs.log_odds(Alternative::SomeOutputs);
    assert!((odds - (7f64.ln() - 40.0)).abs() < 1e-9, "{odds}");
    Ok(())
}

/// Scaling and shifting every input and output (new units) leaves the factor unchanged: the
/// process sees standardised rows.
#[test]
fn the_factor_does_not_depend_on_the_units() -> crate::Result<()> {
    let s = SameFunctionSettings {
        iterations: 40,
        ..SameFunctionSettings::default()
    };
    let rescaled = |d: &Dataset| -> crate::Result<Dataset> {
        let x = d.inputs().iter().map(|v| 1000.0 * v + 3.0).collect();
        let y = d.targets().iter().map(|v| 1000.0 * v - 7.0).collect();
        Dataset::new(x, y, d.input_dim(), d.output_dim())
    };
    let (a, b) = (rows(1.0, -1.0, 0.3, 40, 4), rows(-1.0, -0.3, 1.0, 40, 5));
    let plain = log_bayes_factor(&a, &b, &s)?.log_bf;
    let thousand = log_bayes_factor(&rescaled(&a)?, &rescaled(&b)?, &s)?.log_bf;
    assert!(
        (plain - thousand).abs() <= 1e-6 * plain.abs().max(1.0),
        "{plain} against {thousand}"
    );
    Ok(())
}

/// A long episode is thinned to `max_rows` rows and a large block gives as many, those nearest
/// to the episode's inputs: here the block's rows in the episode's region, so the factor
/// still finds one function.
#[test]
fn the_rows_compared_stay_within_the_budget() -> crate::Result<()> {
    let s = SameFunctionSettings {
        max_rows: 30,
        ..SameFunctionSettings::default()
    };
    let block = Dataset::concat(&[&rows(1.0, -1.0, -0.5, 200, 6), &rows(1.0, 0.5, 1.0, 40, 7)])?
        .expect("rows");
    let same = log_bayes_factor(&block, &rows(1.0, 0.5, 1.0, 90, 8), &s)?;
    assert_eq!(same.rows, [30, 30]);
    assert!(same.log_bf > 0.0, "{}", same.log_bf);
    Ok(())
}

/// Bad settings and data sets are errors that name what was wrong.
#[test]
fn bad_input_is_named() {
    let a = rows(1.0, -1.0, 1.0, 10, 9);
    let zero = SameFunctionSettings {
        iterations: 0,
        ..SameFunctionSettings::default()
    };
    let e = log_bayes_factor(&a, &a, &zero).unwrap_err();
    assert!(e.to_string().contains("same_function.iterations"), "{e}");
    let one = SameFunctionSettings {
        max_rows: 1,
        ..SameFunctionSettings::default()
    };
    let e = log_bayes_factor(&a, &a, &one).unwrap_err();
    assert!(e.to_string().contains("same_function.max_rows"), "{e}");
    let narrow = Dataset::new(vec![0.0; 20], vec![0.0; 10], 2, 1).expect("rows");
    assert!(matches!(
        log_bayes_factor(&a, &narrow, &SameFunctionSettings::default()),
        Err(Error::DimensionMismatch { .. })
    ));
    let single = a.slice_rows(0..1).expect("a row");
    let e = log_bayes_factor(&single, &a, &SameFunctionSettings::default()).unwrap_err();
    assert!(e.to_string().contains("at least 2 transitions"), "{e}");
}

/// The processes fitted by their evidence are calibrated where they have data: on fresh rows of
/// the training region each output's 90% interval covers within 0.05 of 0.90 (800 rows, so
/// about 3.5 binomial standard deviations), and their variance grows away from the data (in
/// every input: each output ignores one of them).
#[test]
fn the_processes_are_calibrated_on_their_region_and_widen_off_it() -> crate::Result<()> {
    let s = SameFunctionSettings {
        max_rows: 150,
        ..SameFunctionSettings::default()
    };
    let gp = GaussianProcesses::fit(&rows(1.0, -1.0, 1.0, 150, 10), &s)?;
    let fresh = rows(1.0, -1.0, 1.0, 800, 11);
    let (mean, var) = gp.predict(fresh.inputs())?;
    for j in 0..2 {
        let inside = (0..fresh.rows())
            .filter(|&i| {
                (fresh.targets()[2 * i + j] - mean[2 * i + j]).abs()
                    <= 1.645 * var[2 * i + j].sqrt()
            })
            .count() as f64
            / fresh.rows() as f64;
        assert!((inside - 0.9).abs() <= 0.05, "output {j}: {inside}");
    }
    let (_, far) = gp.predict(&[4.0, 4.0, 4.0])?;
    let (_, near) = gp.predict(&[0.0, 0.0, 0.0])?;
    for j in 0..2 {
        assert!(
            far[j] > 10.0 * near[j],
            "output {j}: {} against {}",
            far[j],
            near[j]
        );
    }
    Ok(())
}

/// Inputs of the wrong width and a data set of one row are errors that say so.
#[test]
fn the_processes_reject_bad_input() -> crate::Result<()> {
    let s = SameFunctionSettings::default();
    let gp = GaussianProcesses::fit(&rows(1.0, -1.0, 1.0, 20, 12), &s)?;
    assert!(matches!(
        gp.predict(&[0.0, 0.0]),
        Err(Error::DimensionMismatch { .. })
    ));
    let one = rows(1.0, -1.0, 1.0, 1, 13);
    let err = GaussianProcesses::fit(&one, &s)
        .err()
        .map(|e| e.to_string());
    assert!(err.is_some_and(|e| e.contains("at least 2")), "one row");
    Ok(())
}
