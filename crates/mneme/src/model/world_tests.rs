//! The world model (network + Bayesian last layer): calibration, epistemic behaviour,
//! window likelihoods and persistence.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use super::synthetic::{sample, true_mean};
use super::world::z_rows;
use super::{Dataset, ModelConfig, Network, Workspace, WorldModel};
use crate::Result;

fn config() -> ModelConfig {
    let mut cfg = ModelConfig::default();
    cfg.train.seed = 3;
    cfg
}

/// Fraction of rows whose targets fall inside the central interval of each level, per output,
/// under the full predictive marginal (aleatoric + epistemic).
fn coverage(model: &WorldModel, data: &Dataset) -> Result<Vec<[f64; 3]>> {
    coverage_of(model, data, true)
}

/// [`coverage`], with or without the epistemic part of the marginal variance.
fn coverage_of(model: &WorldModel, data: &Dataset, epistemic: bool) -> Result<Vec<[f64; 3]>> {
    let pred = model.predict(data.inputs())?;
    let p = pred.output_dim;
    let z = [
        0.674_489_750_196_081_7,
        1.644_853_626_951_472_2,
        1.959_963_984_540_054,
    ];
    let mut hits = vec![[0.0; 3]; p];
    for i in 0..pred.rows {
        for j in 0..p {
            let e = if epistemic {
                pred.epistemic[i * p * p + j * p + j]
            } else {
                0.0
            };
            let var = pred.aleatoric[i * p * p + j * p + j] + e;
            let r = (data.targets()[i * p + j] - pred.mean[i * p + j]).abs();
            for (h, zz) in hits[j].iter_mut().zip(z) {
                *h += f64::from(u8::from(r <= zz * var.sqrt())) / pred.rows as f64;
            }
        }
    }
    Ok(hits)
}

/// Held-out coverage of the central 50/90/95% intervals is within 3 points of nominal
/// (4000 training and 4000 test rows: the binomial standard error at 50% is 0.8 points).
#[test]
fn predictive_intervals_are_calibrated_on_heteroskedastic_data() -> Result<()> {
    let (model, _) = WorldModel::fit(&config(), &sample(4000, 21))?;
    let cov = coverage(&model, &sample(4000, 22))?;
    eprintln!("held-out coverage (50/90/95) per output: {cov:?}");
    for per_output in &cov {
        for (got, nominal) in per_output.iter().zip([0.5, 0.9, 0.95]) {
            assert!(
                (got - nominal).abs() <= 0.03,
                "coverage {got} vs {nominal}: {cov:?}"
            );
        }
    }
    Ok(())
}

/// Targets of a system that `net`'s features represent everywhere: `y = B^T phi(x) + e` with
/// `B` the last-layer weights `weights` (d x p row-major, z-scored units) and `e` drawn from the
/// network's own heteroskedastic, correlated covariance head Sigma(x); original units.
fn represented(
    net: &Network,
    inputs: &[f64],
    weights: &[f64],
    rng: &mut ChaCha8Rng,
) -> Result<Dataset> {
    let (d, p) = (net.feature_dim(), net.output_dim());
    let rows = z_rows(net, inputs, &mut Workspace::default())?;
    let norm = net.normalizer();
    let n = inputs.len() / net.input_dim();
    let mut y = vec![0.0; n * p];
    for i in 0..n {
        let phi = &rows.phi[i * d..(i + 1) * d];
        let l = &rows.chol[i * p * p..(i + 1) * p * p];
        // Noise L^-T eps with Sigma = (L L^T)^-1: back substitution through L^T.
        let eps: Vec<f64> = (0..p).map(|_| rng.sample(StandardNormal)).collect();
        let mut noise = vec![0.0; p];
        for j in (0..p).rev() {
            let s: f64 = (j + 1..p).map(|k| l[k * p + j] * noise[k]).sum();
            noise[j] = (eps[j] - s) / l[j * p + j];
        }
        for j in 0..p {
            let mean: f64 = (0..d).map(|k| phi[k] * weights[k * p + j]).sum();
            y[i * p + j] = norm.y_mean[j] + norm.y_std[j] * (mean + noise[j]);
        }
    }
    Dataset::new(inputs.to_vec(), y, net.input_dim(), p)
}

/// Off the training region, on a system the features represent there too, the predictive
/// intervals hold their nominal coverage within 0.04 (issue 14): the network is trained on
/// the synthetic heteroskedastic system over x in [-2, 2]^2; then, for each of 100 draws of
/// last-layer weights from the prior the evidence chose, targets `B^T phi(x)` plus noise from
/// the network's covariance head (known, heteroskedastic, correlated) are generated at the
/// 1000 training inputs and at 1000 inputs with x1 in [2.5, 4] (outside the data). The last
/// layer is refitted on the training rows (evidence as by default) and scored on the others,
/// pooled over the draws: the average over the prior is what a Bayesian predictive promises.
/// Without the epistemic term the same 90% intervals fall short there (0.73-0.83 over outputs
/// in four seed triples), so the test sees it. Measured in those four: per output and level
/// within 0.013 of nominal, joint 90% 0.876-0.895.
#[test]
fn intervals_hold_their_coverage_off_the_training_region_the_features_represent() -> Result<()> {
    let cfg = config();
    let (fitted, _) = WorldModel::fit(&cfg, &sample(1000, 41))?;
    let net = fitted.network().clone();
    let prior = fitted.posterior().prior()?;
    let train_x = sample(1000, 42).inputs().to_vec();
    let mut rng = ChaCha8Rng::seed_from_u64(43);
    let off_x: Vec<f64> = (0..1000)
        .flat_map(|_| [rng.random_range(2.5..4.0), rng.random_range(-2.0..2.0)])
        .collect();
    let draws = 100;
    let (mut full, mut aleatoric, mut joint) = (vec![[0.0; 3]; 2], vec![[0.0; 3]; 2], 0.0);
    for _ in 0..draws {
        let weights = prior.sample_weights(1, &mut rng);
        let train = represented(&net, &train_x, &weights, &mut rng)?;
        let off = represented(&net, &off_x, &weights, &mut rng)?;
        let model = WorldModel::from_network(net.clone(), &train, &cfg.blr)?;
        for (sum, epistemic) in [(&mut full, true), (&mut aleatoric, false)] {
            for (s, c) in sum.iter_mut().zip(coverage_of(&model, &off, epistemic)?) {
                for (a, b) in s.iter_mut().zip(c) {
                    *a += b / draws as f64;
                }
            }
        }
        joint += model.evaluate(&off)?.mahalanobis_coverage_90 / draws as f64;
    }
    eprintln!("off the region: full {full:?}, joint 90% {joint:.3}; aleatoric only {aleatoric:?}");
    for (j, c) in full.iter().enumerate() {
        for (got, nominal) in c.iter().zip([0.5, 0.9, 0.95]) {
            assert!(
                (got - nominal).abs() <= 0.04,
                "output {j}, {nominal}: {got:.3}"
            );
        }
    }
    let without = aleatoric.iter().map(|c| c[1]).sum::<f64>() / aleatoric.len() as f64;
    assert!(without < 0.86, "aleatoric only, 90%: {without:.3}");
    assert!((joint - 0.9).abs() <= 0.04, "joint 90%: {joint:.3}");
    Ok(())
}

fn mean_epistemic_var(model: &WorldModel, inputs: &[f64]) -> Result<f64> {
    let pred = model.predict(inputs)?;
    let p = pred.output_dim;
    let mut total = 0.0;
    for i in 0..pred.rows {
        total += (0..p)
            .map(|j| pred.epistemic[i * p * p + j * p + j])
            .sum::<f64>()
            / p as f64;
    }
    Ok(total / pred.rows as f64)
}

#[test]
fn epistemic_variance_shrinks_with_data_and_grows_away_from_it() -> Result<()> {
    let full = sample(4000, 31);
    let (model, _) = WorldModel::fit(&config(), &full)?;
    let net = model.network().clone();
    let few = Dataset::new(
        full.inputs()[..2 * 100].to_vec(),
        full.targets()[..2 * 100].to_vec(),
        2,
        2,
    )?;
    let small = WorldModel::from_network(net, &few, model.blr_config())?;
    let inside: Vec<f64> = sample(500, 32).inputs().to_vec();
    let (e_small, e_full) = (
        mean_epistemic_var(&small, &inside)?,
        mean_epistemic_var(&model, &inside)?,
    );
    eprintln!("epistemic variance: {e_small:.3e} (100 rows) vs {e_full:.3e} (4000 rows)");
    assert!(e_full < 0.5 * e_small, "{e_full} vs {e_small}");
    // Far outside the training box [-2, 2]^2.
    let outside: Vec<f64> = inside.iter().map(|v| 3.0 * v.signum() + v).collect();
    let e_out = mean_epistemic_var(&model, &outside)?;
    eprintln!("epistemic variance outside the data: {e_out:.3e}");
    assert!(e_out > 10.0 * e_full, "{e_out} vs {e_full}");
    Ok(())
}

/// The joint window log-likelihood of transitions from the generating dynamics is higher under
/// the model trained on them than under a model of the sign-flipped dynamics.
#[test]
fn window_likelihood_prefers_the_generating_model() -> Result<()> {
    let data = sample(2000, 41);
    let flipped_targets: Vec<f64> = data
        .inputs()
        .chunks_exact(2)
        .zip(data.targets().chunks_exact(2))
        .flat_map(|(x, y)| {
            let m = true_mean(x);
            [y[0] - 2.0 * m[0], y[1] - 2.0 * m[1]] // -m + the same noise
        })
        .collect();
    let flipped = Dataset::new(data.inputs().to_vec(), flipped_targets, 2, 2)?;
    let (right, _) = WorldModel::fit(&config(), &data)?;
    let (wrong, _) = WorldModel::fit(&config(), &flipped)?;
    let test = sample(200, 42);
    let mut wins = 0;
    for w in 0..20 {
        let (x, y) = (
            &test.inputs()[w * 20..w * 20 + 20],
            &test.targets()[w * 20..w * 20 + 20],
        );
        if right.log_likelihood(x, y)? > wrong.log_likelihood(x, y)? {
            wins += 1;
        }
    }
    assert_eq!(
        wins, 20,
        "the generating model won {wins} of 20 windows of 10"
    );
    Ok(())
}

#[test]
fn save_load_round_trip_is_exact_and_corruption_is_refused() -> Result<()> {
    let mut cfg = config();
    cfg.train.max_epochs = 5;
    let (model, _) = WorldModel::fit(&cfg, &sample(300, 51))?;
    let dir = tempfile::tempdir().map_err(|e| crate::Error::io("tempdir", e))?;
    model.save(dir.path())?;
    let loaded = WorldModel::load(dir.path())?;
    let x = sample(50, 52);
    assert_eq!(model.predict(x.inputs())?, loaded.predict(x.inputs())?);
    assert_eq!(
        model.log_likelihood(x.inputs(), x.targets())?.to_bits(),
        loaded.log_likelihood(x.inputs(), x.targets())?.to_bits()
    );
    let path = dir.path().join(super::POSTERIOR_WEIGHTS_FILE);
    let bytes = std::fs::read(&path).map_err(|e| crate::Error::io(&path, e))?;
    std::fs::write(&path, &bytes[..bytes.len() / 2]).map_err(|e| crate::Error::io(&path, e))?;
    match WorldModel::load(dir.path()) {
        Err(crate::Error::Corrupt { path: p, .. }) => assert_eq!(p, path),
        other => panic!("truncated posterior loaded: {other:?}"),
    }
    Ok(())
}

/// Held-out NLL per row under the full per-row predictive (aleatoric + epistemic), 2 outputs.
fn heldout_nll(model: &WorldModel, test: &Dataset) -> Result<f64> {
    let pred = model.predict(test.inputs())?;
    let mut nll = 0.0;
    for i in 0..pred.rows {
        let s: Vec<f64> = (0..4)
            .map(|t| pred.aleatoric[i * 4 + t] + pred.epistemic[i * 4 + t])
            .collect();
        let det = s[0] * s[3] - s[1] * s[2];
        let r0 = test.targets()[2 * i] - pred.mean[2 * i];
        let r1 = test.targets()[2 * i + 1] - pred.mean[2 * i + 1];
        let quad = (s[3] * r0 * r0 - 2.0 * s[1] * r0 * r1 + s[0] * r1 * r1) / det;
        nll += 0.5 * (2.0 * (2.0 * std::f64::consts::PI).ln() + det.ln() + quad);
    }
    Ok(nll / pred.rows as f64)
}

/// Why the prior is centred on zero by default: centring it on the trained head uses the
/// training data twice (once to fit the head, once as evidence), so the evidence picks a huge
/// alpha and the posterior is overconfident. Measured (held-out NLL per row, seeds 1 and 2):
/// n = 100: head 0.32 / 0.50, zero -0.12 / 0.04; n = 1000: head -1.121 / -1.098, zero -1.134 /
/// -1.113; n = 4000: head -1.198 / -1.143, zero -1.200 / -1.147.
#[test]
fn zero_prior_mean_beats_the_trained_head_on_held_out_data() -> Result<()> {
    use super::blr::{BlrConfig, PriorMean};
    let data = sample(100, 61);
    let test = sample(2000, 71);
    let mut cfg = config();
    cfg.train.seed = 1;
    let (net, _) = cfg.fit(&data)?;
    let nll = |prior_mean| -> Result<f64> {
        let blr = BlrConfig {
            prior_mean,
            ..Default::default()
        };
        heldout_nll(&WorldModel::from_network(net.clone(), &data, &blr)?, &test)
    };
    let (head, zero) = (nll(PriorMean::TrainedHead)?, nll(PriorMean::Zero)?);
    eprintln!("held-out NLL at n = 100: trained head {head:.3}, zero {zero:.3}");
    assert!(zero < head - 0.1, "zero {zero} vs head {head}");
    assert_eq!(BlrConfig::default().prior_mean, PriorMean::Zero);
    Ok(())
}

/// Per-row densities against the closed forms for p = 2: the Gaussian and the Student t of the
/// marginal predictive (mean, aleatoric + epistemic covariance), and the t tends to the
/// Gaussian as its degrees of freedom grow.
#[test]
fn row_log_likelihoods_match_the_gaussian_and_student_t_densities() -> Result<()> {
    let mut cfg = config();
    cfg.train.max_epochs = 20;
    let (model, _) = WorldModel::fit(&cfg, &sample(300, 11))?;
    let test = sample(20, 12);
    let pred = model.predict(test.inputs())?;
    let gauss = model.row_log_likelihoods(test.inputs(), test.targets(), None)?;
    let nu = 4.0;
    let student = model.row_log_likelihoods(test.inputs(), test.targets(), Some(nu))?;
    let near = model.row_log_likelihoods(test.inputs(), test.targets(), Some(1e9))?;
    use statrs::function::gamma::ln_gamma;
    let pi = std::f64::consts::PI;
    for i in 0..test.rows() {
        let s: Vec<f64> = (0..4)
            .map(|t| pred.aleatoric[4 * i + t] + pred.epistemic[4 * i + t])
            .collect();
        let det = s[0] * s[3] - s[1] * s[2];
        let r = [
            test.targets()[2 * i] - pred.mean[2 * i],
            test.targets()[2 * i + 1] - pred.mean[2 * i + 1],
        ];
        let quad = (s[3] * r[0] * r[0] - (s[1] + s[2]) * r[0] * r[1] + s[0] * r[1] * r[1]) / det;
        let want_gauss = -(2.0 * pi).ln() - 0.5 * det.ln() - 0.5 * quad;
        let want_t = ln_gamma((nu + 2.0) / 2.0)
            - ln_gamma(nu / 2.0)
            - (nu * pi).ln()
            - 0.5 * det.ln()
            - 0.5 * (nu + 2.0) * (1.0 + quad / nu).ln();
        assert!(
            (gauss[i] - want_gauss).abs() < 1e-9 * (1.0 + want_gauss.abs()),
            "row {i}"
        );
        assert!(
            (student[i] - want_t).abs() < 1e-9 * (1.0 + want_t.abs()),
            "row {i}"
        );
        assert!(
            (near[i] - gauss[i]).abs() < 1e-6 * (1.0 + gauss[i].abs()),
            "row {i}"
        );
    }
    Ok(())
}

/// Conditioning a model on further transitions ([`WorldModel::condition`]) predicts as the same
/// network's last layer fitted on all of them at the same prior, and rejects mismatched rows.
#[test]
fn conditioning_on_transitions_equals_fitting_on_all_of_them() -> Result<()> {
    use super::blr::{BlrConfig, PriorOutputCov};
    let data = sample(300, 61);
    let (trained, _) = WorldModel::fit(&config(), &data)?;
    let blr = BlrConfig {
        alpha: Some(trained.posterior().alpha()),
        prior_output_cov: PriorOutputCov::Identity,
        ..trained.blr_config().clone()
    };
    let rows = |lo: usize, hi: usize| {
        Dataset::new(
            data.inputs()[2 * lo..2 * hi].to_vec(),
            data.targets()[2 * lo..2 * hi].to_vec(),
            2,
            2,
        )
    };
    let (first, rest) = (rows(0, 200)?, rows(200, 300)?);
    let mut conditioned = WorldModel::from_network(trained.network().clone(), &first, &blr)?;
    conditioned.condition(rest.inputs(), rest.targets())?;
    let refit = WorldModel::from_network(trained.network().clone(), &data, &blr)?;
    let probe = sample(50, 62);
    let (a, b) = (
        conditioned.predict(probe.inputs())?,
        refit.predict(probe.inputs())?,
    );
    for (x, y) in a
        .mean
        .iter()
        .zip(&b.mean)
        .chain(a.epistemic.iter().zip(&b.epistemic))
    {
        assert!((x - y).abs() <= 1e-8 * (1.0 + y.abs()), "{x} vs {y}");
    }
    assert!(conditioned.condition(&[0.0; 3], &[0.0; 2]).is_err());
    assert!(conditioned.condition(&[0.0; 2], &[0.0; 3]).is_err());
    Ok(())
}
