//! Reproducibility, persistence, error reporting and allocation-free inference.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::synthetic::sample;
use super::*;
use crate::Error;

fn quick() -> ModelConfig {
    let mut cfg = ModelConfig::default();
    cfg.network.hidden_width = 16;
    cfg.train.max_epochs = 5;
    cfg
}

#[test]
fn same_seed_gives_bitwise_identical_weights_and_another_seed_does_not() -> crate::Result<()> {
    let data = sample(300, 1);
    let (a, _) = quick().fit(&data)?;
    let (b, _) = quick().fit(&data)?;
    let bits = |n: &Network| n.params().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&a), bits(&b));
    let mut other = quick();
    other.train.seed = 1;
    let (c, _) = other.fit(&data)?;
    assert_ne!(bits(&a), bits(&c));
    Ok(())
}

#[test]
fn save_load_round_trip_is_bitwise() -> crate::Result<()> {
    let (net, _) = quick().fit(&sample(200, 2))?;
    let dir = tempfile::tempdir().map_err(|e| Error::io("tempdir", e))?;
    net.save(dir.path())?;
    let back = Network::load(dir.path())?;
    assert_eq!(back, net);
    let bits = |n: &Network| n.params().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&back), bits(&net));
    let norm_bits = |n: &Network| {
        n.normalizer()
            .y_std
            .iter()
            .map(|v| v.to_bits())
            .collect::<Vec<_>>()
    };
    assert_eq!(norm_bits(&back), norm_bits(&net));
    Ok(())
}

fn expect_corrupt(dir: &std::path::Path, file: &str, needle: &str) {
    match Network::load(dir) {
        Err(Error::Corrupt { path, reason }) => {
            assert!(path.ends_with(file), "{path:?}");
            assert!(reason.contains(needle), "{reason}");
        }
        other => panic!("expected Corrupt({file}), got {other:?}"),
    }
}

#[test]
fn foreign_truncated_and_mismatched_files_are_named() -> crate::Result<()> {
    let (net, _) = quick().fit(&sample(100, 3))?;
    let dir = tempfile::tempdir().map_err(|e| Error::io("tempdir", e))?;
    let d = dir.path();
    let weights = d.join(WEIGHTS_FILE);
    let meta = d.join(METADATA_FILE);
    let write = |p: &std::path::Path, b: &[u8]| std::fs::write(p, b).map_err(|e| Error::io(p, e));
    net.save(d)?;
    let good = std::fs::read(&weights).map_err(|e| Error::io(&weights, e))?;
    write(&weights, &good[..good.len() - 10])?;
    expect_corrupt(d, WEIGHTS_FILE, "not a valid safetensors");
    write(&weights, b"PK\x03\x04 definitely a zip file")?;
    expect_corrupt(d, WEIGHTS_FILE, "not a valid safetensors");
    // Weights of another architecture.
    let mut wide = quick();
    wide.network.hidden_width = 8;
    let (other, _) = wide.fit(&sample(100, 3))?;
    let other_dir = tempfile::tempdir().map_err(|e| Error::io("tempdir", e))?;
    other.save(other_dir.path())?;
    std::fs::copy(other_dir.path().join(WEIGHTS_FILE), &weights)
        .map_err(|e| Error::io(&weights, e))?;
    expect_corrupt(d, WEIGHTS_FILE, "has shape");
    write(&meta, b"{\"hello\": 1}")?;
    expect_corrupt(d, METADATA_FILE, "not mneme network metadata");
    net.save(d)?;
    let text = std::fs::read_to_string(&meta).map_err(|e| Error::io(&meta, e))?;
    write(
        &meta,
        text.replace("\"format_version\": 1", "\"format_version\": 99")
            .as_bytes(),
    )?;
    expect_corrupt(d, METADATA_FILE, "version 99");
    std::fs::remove_file(&weights).map_err(|e| Error::io(&weights, e))?;
    net.save(d)?;
    std::fs::remove_file(&weights).map_err(|e| Error::io(&weights, e))?;
    assert!(matches!(Network::load(d), Err(Error::Io { .. })));
    Ok(())
}

#[test]
fn non_finite_data_and_inputs_name_the_row() -> crate::Result<()> {
    let mut x = vec![0.0; 10];
    x[7] = f64::NAN;
    match Dataset::new(x, vec![0.0; 5], 2, 1) {
        Err(Error::NonFinite { what }) => assert_eq!(what, "dataset inputs row 3 column 2"),
        other => panic!("{other:?}"),
    }
    match Dataset::new(vec![0.0; 4], vec![0.0, f64::INFINITY], 2, 1) {
        Err(Error::NonFinite { what }) => assert_eq!(what, "dataset targets row 1 column 1"),
        other => panic!("{other:?}"),
    }
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let net = Network::init(
        &NetworkConfig::default(),
        Normalizer::identity(2, 2),
        &mut rng,
    )?;
    let mut ws = Workspace::default();
    match net.forward(&[0.0, 1.0, 2.0, f32::NAN], &mut ws) {
        Err(Error::NonFinite { what }) => assert_eq!(what, "network input row 1 column 2"),
        other => panic!("{other:?}"),
    }
    match predict(&net, &[0.0, 1.0, f64::NEG_INFINITY, 0.0], &mut ws) {
        Err(Error::NonFinite { what }) => assert_eq!(what, "prediction input row 1 column 1"),
        other => panic!("{other:?}"),
    }
    Ok(())
}

#[test]
fn forward_reuses_the_workspace_and_rows_are_independent() -> crate::Result<()> {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let norm = Normalizer {
        x_mean: vec![1.0, -1.0],
        x_std: vec![2.0, 0.5],
        y_mean: vec![0.0; 3],
        y_std: vec![1.0; 3],
    };
    let net = Network::init(&NetworkConfig::default(), norm, &mut rng)?;
    let x: Vec<f32> = (0..2000).map(|i| (i as f32 * 0.37).sin()).collect();
    let mut ws = Workspace::default();
    let all = net.forward(&x, &mut ws)?.precision_chol.to_vec();
    let ptr = ws.phi.as_ptr();
    // A smaller batch: same buffers, and each row's output does not depend on the batch.
    let few = net.forward(&x[..20], &mut ws)?;
    assert_eq!(few.precision_chol, &all[..10 * 6]);
    assert_eq!(ws.phi.as_ptr(), ptr, "no reallocation");
    // One row takes the small-batch GEMM loop: equal to f32 rounding.
    let one = net.forward(&x[..2], &mut ws)?;
    for (a, b) in one.precision_chol.iter().zip(&all[..6]) {
        assert!((a - b).abs() <= 1e-5 * (1.0 + b.abs()), "{a} vs {b}");
    }
    Ok(())
}

#[test]
fn model_toml_parses_and_rejects_unknown_fields() {
    let cfg = ModelConfig::from_toml(
        "[network]\nhidden_width = 32\n[train]\nseed = 3\n",
        "m.toml",
    );
    assert!(
        matches!(&cfg, Ok(c) if c.network.hidden_width == 32 && c.train.seed == 3),
        "{cfg:?}"
    );
    match ModelConfig::from_toml("[train]\nseed = 3\nlearning_rat = 0.1\n", "m.toml") {
        Err(Error::Parse { line, reason, .. }) => {
            assert_eq!(line, 3);
            assert!(reason.contains("learning_rat"), "{reason}");
        }
        other => panic!("{other:?}"),
    }
    assert!(matches!(
        ModelConfig::from_toml("[train]\nbatch_size = 0\n", "m.toml"),
        Err(Error::InvalidConfig { field, .. }) if field == "train.batch_size"
    ));
}

#[test]
fn shipped_model_toml_is_the_default() -> crate::Result<()> {
    let text = include_str!("../../../../configs/model.toml");
    assert_eq!(
        ModelConfig::from_toml(text, "configs/model.toml")?,
        ModelConfig::default()
    );
    Ok(())
}

/// A network with inputs held at constants gives, on the remaining inputs, the features, the
/// mean and the covariance head of the full network with those columns put back (to f32
/// rounding), with and without hidden layers and the input skip; bad fixings are errors.
#[test]
fn fixing_inputs_folds_them_into_the_biases() -> crate::Result<()> {
    use rand::Rng;
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let (dim, p, n) = (5, 3, 40);
    let x: Vec<f64> = (0..n * dim).map(|_| rng.random_range(-2.0..2.0)).collect();
    let y: Vec<f64> = (0..n * p).map(|_| rng.random_range(-1.0..1.0)).collect();
    let fixed = [(1, 0.7), (3, -2.5)];
    for (layers, skip) in [(3, true), (2, false), (0, false)] {
        let mut cfg = ModelConfig::default().network;
        (cfg.hidden_layers, cfg.hidden_width, cfg.input_skip) = (layers, 16, skip);
        let norm = Normalizer::fit(&x, dim, &y, p);
        let mut net = Network::init(&cfg, norm, &mut rng)?;
        // Trained-looking weights everywhere, the heads and biases included.
        let params: Vec<f32> = net
            .params()
            .iter()
            .map(|_| rng.random_range(-0.5..0.5))
            .collect();
        net = Network::from_parts(&cfg, net.normalizer().clone(), params)?;
        let folded = net.with_inputs_fixed(&fixed)?;
        assert_eq!(folded.input_dim(), dim - 2);
        let kept: Vec<f32> = x
            .chunks_exact(dim)
            .flat_map(|r| [r[0], r[2], r[4]])
            .map(|v| v as f32)
            .collect();
        let full: Vec<f32> = x
            .chunks_exact(dim)
            .flat_map(|r| [r[0], 0.7, r[2], -2.5, r[4]])
            .map(|v| v as f32)
            .collect();
        let (mut wa, mut wb) = (Workspace::default(), Workspace::default());
        let (a, b) = (
            net.forward(&full, &mut wa)?,
            folded.forward(&kept, &mut wb)?,
        );
        let close = |u: &[f32], v: &[f32], what: &str| {
            for (i, (s, t)) in u.iter().zip(v).enumerate() {
                assert!(
                    (s - t).abs() <= 1e-4 * (1.0 + s.abs()),
                    "{layers} {skip} {what} {i}: {s} {t}"
                );
            }
        };
        close(a.mean, b.mean, "mean");
        close(a.precision_chol, b.precision_chol, "precision factor");
        // The features less the fixed inputs' skip entries.
        let w = if layers == 0 { 0 } else { cfg.hidden_width };
        let keep_feature = |k: usize| {
            let skipped = layers == 0 || skip;
            !(skipped && (k == w + 1 || k == w + 3) && k < a.feature_dim - 1)
        };
        let want: Vec<f32> = a
            .features
            .chunks_exact(a.feature_dim)
            .flat_map(|r| {
                r.iter()
                    .enumerate()
                    .filter(|(k, _)| keep_feature(*k))
                    .map(|(_, v)| *v)
            })
            .collect();
        assert_eq!(want.len(), b.features.len());
        close(&want, b.features, "features");
    }
    let (net, _) = quick().fit(&sample(100, 3))?;
    assert!(
        net.with_inputs_fixed(&[(2, 0.0)]).is_err(),
        "column out of range"
    );
    assert!(
        net.with_inputs_fixed(&[(0, 0.0), (0, 1.0)]).is_err(),
        "listed twice"
    );
    assert!(
        net.with_inputs_fixed(&[(0, f64::NAN)]).is_err(),
        "not finite"
    );
    assert!(
        net.with_inputs_fixed(&[(0, 0.0), (1, 0.0)]).is_err(),
        "every input"
    );
    Ok(())
}

/// `network.linear_inputs`: the listed inputs do not reach the hidden features, so after
/// training the features change only in those inputs' skip entries, and the mean is affine in
/// them; a stored network whose listed rows are not zero, an index out of range, a repeated
/// index or the option without the input skip are errors; fixing an input renumbers the rest.
#[test]
fn linear_inputs_reach_the_features_only_through_the_skip() -> crate::Result<()> {
    let mut cfg = quick();
    cfg.network.linear_inputs = vec![1];
    let (net, _) = cfg.fit(&sample(300, 3))?;
    let h = cfg.network.hidden_width;
    let mut ws = Workspace::default();
    let rows = [0.3f32, -0.7, 0.3, 0.2, 0.3, 1.1];
    let f = net.forward(&rows, &mut ws)?;
    let (d, p) = (f.feature_dim, f.output_dim);
    let (feats, mean) = (f.features.to_vec(), f.mean.to_vec());
    for r in 1..3 {
        assert_eq!(
            feats[..h],
            feats[r * d..r * d + h],
            "hidden features of row {r}"
        );
        assert_ne!(feats[h + 1], feats[r * d + h + 1], "skip entry of row {r}");
    }
    // Equal steps in the linear input give equal steps in the mean (to f32 rounding).
    for j in 0..p {
        let (m0, m1, m2) = (mean[j], mean[p + j], mean[2 * p + j]);
        assert!(
            ((m1 - m0) - (m2 - m1)).abs() < 1e-4 * (1.0 + m0.abs()),
            "output {j}"
        );
    }
    let fixed = net.with_inputs_fixed(&[(0, 0.3)])?;
    assert_eq!(fixed.config().linear_inputs, [0]);

    let mut params = net.params().to_vec();
    let first = net.tensors()[0].offset;
    params[first + h] = 0.5; // row 1 of the first hidden layer's weight
    let err = Network::from_parts(net.config(), net.normalizer().clone(), params)
        .expect_err("non-zero row");
    assert!(err.to_string().contains("linear_inputs"), "{err}");

    let data = sample(50, 4);
    for (list, skip, needle) in [
        (vec![2], true, "below the input dimension"),
        (vec![1, 1], true, "twice"),
        (vec![1], false, "input_skip"),
    ] {
        let mut bad = quick();
        bad.network.linear_inputs = list;
        bad.network.input_skip = skip;
        let err = bad.fit(&data).expect_err(needle);
        assert!(err.to_string().contains(needle), "{err}");
    }
    Ok(())
}

/// `refit_covariance`: the hidden layers and the mean head stay bitwise; refitted on residuals
/// twice the training rows' own, the predicted variances are about 4 times those refitted on
/// the rows' own residuals; bad shapes are errors.
#[test]
fn covariance_refit_learns_the_given_residuals_and_holds_the_rest() -> crate::Result<()> {
    let cfg = quick();
    let data = sample(400, 7);
    let (net, _) = cfg.fit(&data)?;
    let (x, p) = (data.inputs(), data.output_dim());
    let mut ws = Workspace::default();
    let xf: Vec<f32> = x.iter().map(|v| *v as f32).collect();
    let f = net.forward(&xf, &mut ws)?;
    let mut mean = f.mean.to_vec();
    net.normalizer().denormalize_targets_f32(&mut mean);
    let scaled = |factor: f64| -> Vec<f64> {
        let y = data.targets().iter().zip(&mean);
        y.map(|(y, &m)| factor * (y - f64::from(m))).collect()
    };
    let doubled = scaled(2.0);
    let mut longer = cfg.clone();
    longer.train.max_epochs = 200;
    let (wide, _) = refit_covariance(&net, x, &doubled, &longer)?;
    let (same, _) = refit_covariance(&net, x, &scaled(1.0), &longer)?;
    for t in net.tensors() {
        let (a, b) = (
            &net.params()[t.offset..t.offset + t.len()],
            &wide.params()[t.offset..t.offset + t.len()],
        );
        match t.name.as_str() {
            "cov_head" => assert_ne!(a, b, "the covariance head is trained"),
            "log_precision_bounds" => {}
            _ => assert_eq!(a, b, "{} is held", t.name),
        }
    }
    let variance = |n: &Network| -> crate::Result<f64> {
        let mut ws = Workspace::default();
        let f = n.forward(&xf, &mut ws)?;
        let (q, mut total) = (tri_len(p), 0.0);
        let mut cov = vec![0.0; p * p];
        for c in f.precision_chol.chunks_exact(q) {
            let c: Vec<f64> = c.iter().map(|&v| f64::from(v)).collect();
            covariance_from_precision_chol(&c, p, &mut cov);
            total += (0..p).map(|j| cov[j * p + j]).sum::<f64>();
        }
        Ok(total)
    };
    let ratio = variance(&wide)? / variance(&same)?;
    eprintln!("variance ratio {ratio}");
    assert!((3.0..5.0).contains(&ratio), "variance ratio {ratio}");
    assert!(refit_covariance(&net, &x[..3], &doubled[..2], &cfg).is_err());
    assert!(refit_covariance(&net, x, &doubled[..4], &cfg).is_err());
    Ok(())
}
