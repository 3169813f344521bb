//! The Bayesian last layer against brute-force dense Kronecker computations.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use super::predictive::Method;
use super::*;

/// A random problem: features, precision factors, targets and a trained head.
#[derive(Clone)]
struct Problem {
    n: usize,
    d: usize,
    p: usize,
    phi: Vec<f64>,
    chol: Vec<f64>,
    y: Vec<f64>,
    head: Vec<f64>,
}

fn normal(rng: &mut ChaCha8Rng) -> f64 {
    rng.sample(StandardNormal)
}

fn random_chol(rng: &mut ChaCha8Rng, p: usize) -> Vec<f64> {
    let mut c = vec![0.0; p * p];
    for j in 0..p {
        for m in 0..j {
            c[j * p + m] = 0.3 * normal(rng);
        }
        c[j * p + j] = rng.random_range(0.5..2.0);
    }
    c
}

fn problem(seed: u64, n: usize, d: usize, p: usize) -> Problem {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let phi = (0..n * d).map(|_| normal(&mut rng)).collect();
    let chol = (0..n).flat_map(|_| random_chol(&mut rng, p)).collect();
    let y = (0..n * p).map(|_| normal(&mut rng)).collect();
    let head = (0..d * p).map(|_| 0.5 * normal(&mut rng)).collect();
    Problem {
        n,
        d,
        p,
        phi,
        chol,
        y,
        head,
    }
}

type Dense = Vec<Vec<f64>>;

fn zeros(r: usize, c: usize) -> Dense {
    vec![vec![0.0; c]; r]
}

fn matmul(a: &Dense, b: &Dense) -> Dense {
    let mut out = zeros(a.len(), b[0].len());
    for i in 0..a.len() {
        for k in 0..b.len() {
            for j in 0..b[0].len() {
                out[i][j] += a[i][k] * b[k][j];
            }
        }
    }
    out
}

fn transpose(a: &Dense) -> Dense {
    (0..a[0].len())
        .map(|j| (0..a.len()).map(|i| a[i][j]).collect())
        .collect()
}

/// Gauss-Jordan inverse and log|det| with partial pivoting: independent of faer.
fn inverse_logdet(a: &Dense) -> (Dense, f64) {
    let n = a.len();
    let mut m: Dense = a
        .iter()
        .enumerate()
        .map(|(i, r)| {
            let mut row = r.clone();
            row.extend((0..n).map(|j| if i == j { 1.0 } else { 0.0 }));
            row
        })
        .collect();
    let mut logdet = 0.0;
    for c in 0..n {
        let piv = (c..n)
            .max_by(|&i, &j| m[i][c].abs().total_cmp(&m[j][c].abs()))
            .unwrap_or(c);
        m.swap(c, piv);
        let d = m[c][c];
        logdet += d.abs().ln();
        for v in m[c].iter_mut() {
            *v /= d;
        }
        for r in 0..n {
            if r != c {
                let f = m[r][c];
                let pivot_row = m[c].clone();
                for (v, pv) in m[r].iter_mut().zip(&pivot_row) {
                    *v -= f * pv;
                }
            }
        }
    }
    (m.into_iter().map(|r| r[n..].to_vec()).collect(), logdet)
}

fn precision_block(chol: &[f64], p: usize) -> Dense {
    let mut out = zeros(p, p);
    for j in 0..p {
        for m in 0..p {
            out[j][m] = (0..p).map(|k| chol[j * p + k] * chol[m * p + k]).sum();
        }
    }
    out
}

/// Dense Phi_I (np x dp), S^-1 (np x np) and S (np x np).
fn dense_design(pr: &Problem) -> (Dense, Dense, Dense) {
    let (n, d, p) = (pr.n, pr.d, pr.p);
    let mut design = zeros(n * p, d * p);
    let mut s_inv = zeros(n * p, n * p);
    let mut s = zeros(n * p, n * p);
    for i in 0..n {
        for j in 0..p {
            for k in 0..d {
                design[i * p + j][k * p + j] = pr.phi[i * d + k];
            }
        }
        let block = precision_block(&pr.chol[i * p * p..(i + 1) * p * p], p);
        let (cov, _) = inverse_logdet(&block);
        for j in 0..p {
            for m in 0..p {
                s_inv[i * p + j][i * p + m] = block[j][m];
                s[i * p + j][i * p + m] = cov[j][m];
            }
        }
    }
    (design, s_inv, s)
}

fn prior_cov(d: usize, v0: &[f64], p: usize, alpha: f64) -> Dense {
    let mut out = zeros(d * p, d * p);
    for k in 0..d {
        for j in 0..p {
            for m in 0..p {
                out[k * p + j][k * p + m] = v0[j * p + m] / alpha;
            }
        }
    }
    out
}

fn gauss_logpdf(y: &[f64], mean: &[f64], cov: &Dense) -> f64 {
    let (inv, logdet) = inverse_logdet(cov);
    let r: Vec<f64> = y.iter().zip(mean).map(|(a, b)| a - b).collect();
    let quad: f64 = (0..r.len())
        .map(|i| (0..r.len()).map(|j| r[i] * inv[i][j] * r[j]).sum::<f64>())
        .sum();
    -0.5 * (r.len() as f64 * (2.0 * std::f64::consts::PI).ln() + logdet + quad)
}

fn fit(pr: &Problem, config: &BlrConfig) -> Result<Posterior> {
    let batch = Batch::new(pr.d, pr.p, &pr.phi, &pr.chol)?;
    Posterior::fit(&batch, &pr.y, Some(&pr.head), config)
}

fn assert_close(a: &[f64], b: &[f64], tol: f64, what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert!(
            (x - y).abs() <= tol * (1.0 + y.abs()),
            "{what}[{i}]: {x} vs {y}"
        );
    }
}

/// Posterior mean and covariance of the brute-force dense computation.
fn dense_posterior(pr: &Problem, post: &Posterior) -> (Vec<f64>, Dense) {
    let (design, s_inv, _) = dense_design(pr);
    let prior = prior_cov(pr.d, &post.prior_output_cov(), pr.p, post.alpha());
    let (prior_prec, _) = inverse_logdet(&prior);
    let dt = transpose(&design);
    let data = matmul(&matmul(&dt, &s_inv), &design);
    let lambda: Dense = data
        .iter()
        .zip(&prior_prec)
        .map(|(a, b)| a.iter().zip(b).map(|(x, y)| x + y).collect())
        .collect();
    let (cov, _) = inverse_logdet(&lambda);
    let y: Dense = pr.y.iter().map(|v| vec![*v]).collect();
    let beta0: Dense = post.prior_mean().iter().map(|v| vec![*v]).collect();
    let eta1 = matmul(&matmul(&dt, &s_inv), &y);
    let eta2 = matmul(&prior_prec, &beta0);
    let eta: Dense = eta1
        .iter()
        .zip(&eta2)
        .map(|(a, b)| vec![a[0] + b[0]])
        .collect();
    let mean = matmul(&cov, &eta).into_iter().map(|r| r[0]).collect();
    (mean, cov)
}

#[test]
fn posterior_equals_dense_kronecker_computation() -> Result<()> {
    for (seed, prior_mean) in [(1, PriorMean::TrainedHead), (2, PriorMean::Zero)] {
        let pr = problem(seed, 6, 4, 3);
        let config = BlrConfig {
            alpha: Some(0.7),
            prior_mean,
            ..Default::default()
        };
        let post = fit(&pr, &config)?;
        let (mean, cov) = dense_posterior(&pr, &post);
        assert_close(post.mean(), &mean, 1e-9, "posterior mean");
        let flat: Vec<f64> = cov.into_iter().flatten().collect();
        assert_close(&post.covariance(), &flat, 1e-9, "posterior covariance");
    }
    Ok(())
}

#[test]
fn joint_predictive_and_likelihood_equal_dense_computation() -> Result<()> {
    let pr = problem(3, 8, 4, 3);
    let post = fit(&pr, &BlrConfig::default())?;
    let (_, post_cov) = dense_posterior(&pr, &post);
    // A window of new inputs: 3 rows (np = 9 <= dp = 12) and 7 rows (np = 21 > dp).
    for rows in [3usize, 7] {
        let w = problem(10 + rows as u64, rows, 4, 3);
        let (design, _, s) = dense_design(&w);
        let beta: Dense = post.mean().iter().map(|v| vec![*v]).collect();
        let mean: Vec<f64> = matmul(&design, &beta).into_iter().map(|r| r[0]).collect();
        let epi = matmul(&matmul(&design, &post_cov), &transpose(&design));
        let cov: Dense = epi
            .iter()
            .zip(&s)
            .map(|(a, b)| a.iter().zip(b).map(|(x, y)| x + y).collect())
            .collect();
        let batch = Batch::new(4, 3, &w.phi, &w.chol)?;
        let joint = post.joint_predictive(&batch)?;
        assert_close(&joint.mean, &mean, 1e-9, "joint mean");
        let flat: Vec<f64> = cov.iter().flatten().copied().collect();
        assert_close(&joint.cov, &flat, 1e-9, "joint covariance");
        let brute = gauss_logpdf(&w.y, &mean, &cov);
        for method in [Method::Direct, Method::Woodbury, Method::Auto] {
            let ll = post.log_likelihood(&batch, &w.y, method)?;
            assert!(
                (ll - brute).abs() < 1e-9 * brute.abs().max(1.0),
                "{method:?}: {ll} vs {brute}"
            );
        }
        // Per-row parts add up to the joint diagonal blocks.
        let parts = post.predict(&batch)?;
        for (i, part) in parts.iter().enumerate() {
            for j in 0..3 {
                for m in 0..3 {
                    let total = part.aleatoric[j * 3 + m] + part.epistemic[j * 3 + m];
                    assert!((total - cov[i * 3 + j][i * 3 + m]).abs() < 1e-9);
                }
            }
        }
    }
    Ok(())
}

#[test]
fn homoskedastic_case_equals_matrix_normal_closed_form() -> Result<()> {
    let (n, d, p, alpha) = (12, 3, 2, 1.3);
    let mut pr = problem(4, n, d, p);
    let c = random_chol(&mut ChaCha8Rng::seed_from_u64(9), p);
    pr.chol = (0..n).flat_map(|_| c.clone()).collect();
    let config = BlrConfig {
        alpha: Some(alpha),
        prior_mean: PriorMean::TrainedHead,
        ..Default::default()
    };
    let post = fit(&pr, &config)?;
    // V0 = mean Sigma = Sigma; posterior MN(M, U_n, Sigma), U_n = (Phi^T Phi + alpha I)^-1,
    // M = U_n (Phi^T Y + alpha B0).
    let phi: Dense = (0..n)
        .map(|i| pr.phi[i * d..(i + 1) * d].to_vec())
        .collect();
    let y: Dense = (0..n).map(|i| pr.y[i * p..(i + 1) * p].to_vec()).collect();
    let b0: Dense = (0..d)
        .map(|k| pr.head[k * p..(k + 1) * p].to_vec())
        .collect();
    let mut gram = matmul(&transpose(&phi), &phi);
    for (k, row) in gram.iter_mut().enumerate() {
        row[k] += alpha;
    }
    let (u_n, _) = inverse_logdet(&gram);
    let rhs: Dense = matmul(&transpose(&phi), &y)
        .iter()
        .zip(&b0)
        .map(|(a, b)| a.iter().zip(b).map(|(x, y)| x + alpha * y).collect())
        .collect();
    let m = matmul(&u_n, &rhs);
    let flat_m: Vec<f64> = m.into_iter().flatten().collect();
    assert_close(post.mean(), &flat_m, 1e-9, "matrix-normal mean");
    let sigma = inverse_logdet(&precision_block(&c, p)).0;
    let cov = post.covariance();
    for k in 0..d {
        for l in 0..d {
            for j in 0..p {
                for mm in 0..p {
                    let expected = u_n[k][l] * sigma[j][mm];
                    let got = cov[(k * p + j) * d * p + l * p + mm];
                    assert!(
                        (got - expected).abs() < 1e-9,
                        "U_n (x) Sigma at {k},{l},{j},{mm}"
                    );
                }
            }
        }
    }
    Ok(())
}

#[test]
fn evidence_equals_brute_force_marginal_likelihood() -> Result<()> {
    let pr = problem(5, 7, 3, 2);
    for alpha in [Some(0.2), Some(5.0), None] {
        let post = fit(
            &pr,
            &BlrConfig {
                alpha,
                ..Default::default()
            },
        )?;
        let (design, _, s) = dense_design(&pr);
        let prior = prior_cov(pr.d, &post.prior_output_cov(), pr.p, post.alpha());
        let marginal_cov: Dense = matmul(&matmul(&design, &prior), &transpose(&design))
            .iter()
            .zip(&s)
            .map(|(a, b)| a.iter().zip(b).map(|(x, y)| x + y).collect())
            .collect();
        let beta0: Dense = post.prior_mean().iter().map(|v| vec![*v]).collect();
        let mean: Vec<f64> = matmul(&design, &beta0).into_iter().map(|r| r[0]).collect();
        let brute = gauss_logpdf(&pr.y, &mean, &marginal_cov);
        let got = post.log_evidence();
        assert!(
            (got - brute).abs() < 1e-9 * brute.abs(),
            "alpha {alpha:?}: {got} vs {brute}"
        );
    }
    // The search found the maximum: nearby alphas have lower evidence.
    let best = fit(&pr, &BlrConfig::default())?;
    for factor in [0.8, 1.25] {
        let other = fit(
            &pr,
            &BlrConfig {
                alpha: Some(best.alpha() * factor),
                ..Default::default()
            },
        )?;
        assert!(other.log_evidence() < best.log_evidence());
    }
    Ok(())
}

/// Data from a known Bayesian linear model: B ~ MN(0, alpha^-1 I, Sigma), y = B^T phi + noise.
fn bayesian_linear_data(seed: u64, n: usize, d: usize, p: usize, alpha: f64) -> Problem {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let c = random_chol(&mut rng, p);
    let sigma = inverse_logdet(&precision_block(&c, p)).0;
    // Lower Cholesky of Sigma for sampling.
    let mut ls = zeros(p, p);
    for j in 0..p {
        for m in 0..=j {
            let s: f64 = (0..m).map(|k| ls[j][k] * ls[m][k]).sum();
            ls[j][m] = if j == m {
                (sigma[j][j] - s).sqrt()
            } else {
                (sigma[j][m] - s) / ls[m][m]
            };
        }
    }
    let draw = |rng: &mut ChaCha8Rng, scale: f64| -> Vec<f64> {
        let z: Vec<f64> = (0..p).map(|_| normal(rng)).collect();
        (0..p)
            .map(|j| scale * (0..=j).map(|k| ls[j][k] * z[k]).sum::<f64>())
            .collect()
    };
    let b: Vec<f64> = (0..d)
        .flat_map(|_| draw(&mut rng, alpha.powf(-0.5)))
        .collect();
    let phi: Vec<f64> = (0..n * d).map(|_| normal(&mut rng)).collect();
    let mut y = Vec::with_capacity(n * p);
    for i in 0..n {
        let e = draw(&mut rng, 1.0);
        for j in 0..p {
            let mean: f64 = (0..d).map(|k| phi[i * d + k] * b[k * p + j]).sum();
            y.push(mean + e[j]);
        }
    }
    Problem {
        n,
        d,
        p,
        phi,
        chol: (0..n).flat_map(|_| c.clone()).collect(),
        y,
        head: b,
    }
}

#[test]
fn evidence_maximisation_recovers_the_generating_prior_precision() -> Result<()> {
    for (seed, alpha_true) in [(1, 0.25), (2, 4.0), (3, 30.0)] {
        let pr = bayesian_linear_data(seed, 400, 30, 3, alpha_true);
        let post = fit(
            &pr,
            &BlrConfig {
                prior_mean: PriorMean::Zero,
                ..Default::default()
            },
        )?;
        let ratio = post.alpha() / alpha_true;
        assert!(
            (0.5..2.0).contains(&ratio),
            "alpha {} vs true {alpha_true}",
            post.alpha()
        );
    }
    Ok(())
}

#[test]
fn rank_deficient_features_still_factor() -> Result<()> {
    // n < d and a duplicated column.
    let mut pr = problem(6, 3, 5, 2);
    for i in 0..pr.n {
        pr.phi[i * 5 + 4] = pr.phi[i * 5];
    }
    let post = fit(&pr, &BlrConfig::default())?;
    assert!(post.data_rank() < 10, "rank {}", post.data_rank());
    assert!(post.mean().iter().all(|v| v.is_finite()));
    assert!(post.alpha() > 0.0 && post.log_evidence().is_finite());
    Ok(())
}

#[test]
fn weight_samples_have_the_posterior_mean_and_covariance() -> Result<()> {
    let pr = problem(7, 10, 3, 2);
    let post = fit(&pr, &BlrConfig::default())?;
    let k = 20000;
    let dp = 6;
    let samples = post.sample_weights(k, &mut ChaCha8Rng::seed_from_u64(11));
    let cov = post.covariance();
    let mean: Vec<f64> = (0..dp)
        .map(|r| (0..k).map(|c| samples[c * dp + r]).sum::<f64>() / k as f64)
        .collect();
    for r in 0..dp {
        let se = (cov[r * dp + r] / k as f64).sqrt();
        assert!((mean[r] - post.mean()[r]).abs() < 4.0 * se, "mean[{r}]");
    }
    for a in 0..dp {
        for b in 0..dp {
            let emp: f64 = (0..k)
                .map(|c| (samples[c * dp + a] - mean[a]) * (samples[c * dp + b] - mean[b]))
                .sum::<f64>()
                / (k - 1) as f64;
            let (caa, cbb, cab) = (cov[a * dp + a], cov[b * dp + b], cov[a * dp + b]);
            let se = ((caa * cbb + cab * cab) / k as f64).sqrt();
            assert!((emp - cab).abs() < 5.0 * se, "cov[{a},{b}]: {emp} vs {cab}");
        }
    }
    Ok(())
}

#[test]
fn bad_inputs_are_rejected() {
    let pr = problem(8, 4, 3, 2);
    let mut phi = pr.phi.clone();
    phi[7] = f64::NAN;
    assert!(
        matches!(Batch::new(3, 2, &phi, &pr.chol), Err(Error::NonFinite { what }) if what.contains("row 2"))
    );
    let mut chol = pr.chol.clone();
    chol[4 + 3] = -1.0; // row 1's second diagonal entry
    assert!(
        matches!(Batch::new(3, 2, &pr.phi, &chol), Err(Error::NonFinite { what }) if what.contains("row 1"))
    );
    assert!(matches!(
        Batch::new(3, 2, &pr.phi[..5], &pr.chol),
        Err(Error::DimensionMismatch { .. })
    ));
    let batch = Batch::new(3, 2, &pr.phi, &pr.chol).ok();
    let wants_head = BlrConfig {
        prior_mean: PriorMean::TrainedHead,
        ..Default::default()
    };
    let no_head = batch.map(|b| Posterior::fit(&b, &pr.y, None, &wants_head));
    assert!(matches!(no_head, Some(Err(Error::InvalidConfig { .. }))));
}

#[test]
fn low_rank_mahalanobis_equals_dense_computation() -> Result<()> {
    use super::lowrank::{EpistemicTerm, mahalanobis_low_rank};
    // Two models with different feature sizes on the same 6 rows, p = 2.
    let (n, p) = (6, 2);
    let (pa, pb) = (problem(20, 9, 3, p), problem(21, 9, 4, p));
    let (ma, mb) = (
        fit(&pa, &BlrConfig::default())?,
        fit(&pb, &BlrConfig::default())?,
    );
    let (wa, wb) = (problem(22, n, 3, p), problem(23, n, 4, p));
    let (sa, sb) = ([0.7, 1.9], [1.3, 0.4]);
    // Noise: S_i from wa's precision factors, in "original" units.
    let (_, s_inv_rows, s_rows) = dense_design(&wa);
    let noise_precision: Vec<f64> = (0..n)
        .flat_map(|i| {
            let rows = &s_inv_rows;
            (0..p * p).map(move |t| rows[i * p + t / p][i * p + t % p])
        })
        .collect();
    let epistemic = |w: &Problem, post: &Posterior, scale: &[f64; 2]| -> Dense {
        let (design, _, _) = dense_design(w);
        let dp = w.d * p;
        let cov: Dense = (0..dp)
            .map(|r| post.covariance()[r * dp..(r + 1) * dp].to_vec())
            .collect();
        let mut e = matmul(&matmul(&design, &cov), &transpose(&design));
        for (r, row) in e.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                *v *= scale[r % p] * scale[c % p];
            }
        }
        e
    };
    let (ea, eb) = (epistemic(&wa, &ma, &sa), epistemic(&wb, &mb, &sb));
    let r: Vec<f64> = wa.y.clone();
    for both in [false, true] {
        let cov: Dense = (0..n * p)
            .map(|i| {
                (0..n * p)
                    .map(|j| s_rows[i][j] + ea[i][j] + if both { eb[i][j] } else { 0.0 })
                    .collect()
            })
            .collect();
        let (inv, _) = inverse_logdet(&cov);
        let brute: f64 = (0..n * p)
            .map(|i| (0..n * p).map(|j| r[i] * inv[i][j] * r[j]).sum::<f64>())
            .sum();
        let mut terms = vec![EpistemicTerm {
            posterior: &ma,
            phi: &wa.phi,
            scale: &sa,
        }];
        if both {
            terms.push(EpistemicTerm {
                posterior: &mb,
                phi: &wb.phi,
                scale: &sb,
            });
        }
        let got = mahalanobis_low_rank(&noise_precision, &r, &terms)?;
        assert!(
            (got - brute).abs() < 1e-9 * brute.abs(),
            "both={both}: {got} vs {brute}"
        );
    }
    Ok(())
}

/// Leverages are the epistemic variance in noise units, and they add up to the effective number
/// of parameters: sum_i p h_i = tr(Lambda^-1 sum_i A_i^T P_i A_i) = d p - tr(Lambda^-1 Lambda_0).
#[test]
fn leverages_sum_to_the_effective_number_of_parameters() -> Result<()> {
    let pr = problem(11, 40, 5, 3);
    let post = fit(&pr, &BlrConfig::default())?;
    assert_eq!(post.jitter(), 0.0, "the identity needs the exact posterior");
    let batch = Batch::new(pr.d, pr.p, &pr.phi, &pr.chol)?;
    let h = post.leverage(&batch)?;
    let (_, cov) = dense_posterior(&pr, &post);
    let prior = prior_cov(pr.d, &post.prior_output_cov(), pr.p, post.alpha());
    let (prior_prec, _) = inverse_logdet(&prior);
    let dp = pr.d * pr.p;
    let prior_part: f64 = (0..dp)
        .map(|i| (0..dp).map(|j| cov[i][j] * prior_prec[j][i]).sum::<f64>())
        .sum();
    let total: f64 = h.iter().map(|v| v * pr.p as f64).sum();
    assert!(
        (total + prior_part - dp as f64).abs() < 1e-8 * dp as f64,
        "sum p h = {total}, prior part {prior_part}, d p = {dp}"
    );
    // Per row, h = tr(P E) / p with E the epistemic covariance of `predict`.
    for (i, part) in post.predict(&batch)?.iter().enumerate() {
        let mut prec = vec![0.0; pr.p * pr.p];
        batch.precision_row(i, &mut prec);
        let trace: f64 = (0..pr.p * pr.p).map(|t| prec[t] * part.epistemic[t]).sum();
        assert!((h[i] - trace / pr.p as f64).abs() < 1e-10 * (1.0 + h[i]));
    }
    // Far from the data the leverage is far above every training row's.
    let far: Vec<f64> = pr.phi[..pr.d].iter().map(|v| 50.0 * v).collect();
    let far_batch = Batch::new(pr.d, pr.p, &far, &pr.chol[..pr.p * pr.p])?;
    let h_far = post.leverage(&far_batch)?[0];
    let h_max = h.iter().copied().fold(0.0, f64::max);
    assert!(h_far > 10.0 * h_max, "far {h_far} vs training max {h_max}");
    Ok(())
}

/// Conditioning a fit on further rows one at a time equals the brute-force posterior of all the
/// rows at the fitted prior (mean and covariance), and rejects bad rows without changing it.
#[test]
fn conditioning_on_rows_equals_the_posterior_of_all_rows() -> Result<()> {
    for prior_mean in [PriorMean::TrainedHead, PriorMean::Zero] {
        let (n, d, p, first) = (10, 4, 3, 6);
        let all = problem(5, n, d, p);
        let head = Problem {
            n: first,
            phi: all.phi[..first * d].to_vec(),
            chol: all.chol[..first * p * p].to_vec(),
            y: all.y[..first * p].to_vec(),
            ..problem(5, n, d, p)
        };
        let config = BlrConfig {
            alpha: Some(0.7),
            prior_mean,
            prior_output_cov: PriorOutputCov::Identity,
            ..Default::default()
        };
        let mut post = fit(&head, &config)?;
        for i in first..n {
            post.condition_row(
                &all.phi[i * d..(i + 1) * d],
                &all.chol[i * p * p..(i + 1) * p * p],
                &all.y[i * p..(i + 1) * p],
            )?;
        }
        let (mean, cov) = dense_posterior(&all, &post);
        assert_close(post.mean(), &mean, 1e-9, "conditioned mean");
        let flat: Vec<f64> = cov.into_iter().flatten().collect();
        assert_close(&post.covariance(), &flat, 1e-9, "conditioned covariance");
        // The stored precision is the factored one: the same as refitting all rows.
        let refit = fit(&all, &config)?;
        assert_close(
            &post.to_parts().lambda,
            &refit.to_parts().lambda,
            1e-9,
            "conditioned precision",
        );
        let before = post.mean().to_vec();
        let nan_target = [f64::NAN, 0.0, 0.0];
        assert!(
            post.condition_row(&all.phi[..d], &all.chol[..p * p], &nan_target)
                .is_err()
        );
        assert!(
            post.condition_row(&all.phi[..d - 1], &all.chol[..p * p], &all.y[..p])
                .is_err()
        );
        assert_eq!(
            post.mean(),
            &before[..],
            "a rejected row leaves the posterior as it was"
        );
    }
    Ok(())
}

/// The prior of a fit, conditioned on the fit's own rows one at a time, is the fit (at the
/// fitted alpha and V0), and before any row it has the prior mean and covariance.
#[test]
fn the_prior_conditioned_on_the_data_is_the_posterior() -> Result<()> {
    let (n, d, p) = (12, 3, 2);
    let pr = problem(8, n, d, p);
    let config = BlrConfig {
        prior_mean: PriorMean::TrainedHead,
        prior_output_cov: PriorOutputCov::MeanNoise,
        ..Default::default()
    };
    let post = fit(&pr, &config)?;
    let mut prior = post.prior()?;
    assert_eq!(prior.mean(), post.prior_mean());
    let v0 = post.prior_output_cov();
    let want: Vec<f64> = prior_cov(d, &v0, p, post.alpha())
        .into_iter()
        .flatten()
        .collect();
    assert_close(&prior.covariance(), &want, 1e-9, "prior covariance");
    for i in 0..n {
        prior.condition_row(
            &pr.phi[i * d..(i + 1) * d],
            &pr.chol[i * p * p..(i + 1) * p * p],
            &pr.y[i * p..(i + 1) * p],
        )?;
    }
    assert_close(prior.mean(), post.mean(), 1e-9, "conditioned prior mean");
    assert_close(
        &prior.covariance(),
        &post.covariance(),
        1e-9,
        "conditioned prior covariance",
    );
    Ok(())
}

#[test]
fn a_likelihood_power_of_one_over_k_makes_k_copies_of_the_rows_count_as_one() -> Result<()> {
    let pr = problem(21, 7, 4, 3);
    let k = 4;
    let copies = Problem {
        n: k * pr.n,
        phi: pr.phi.repeat(k),
        chol: pr.chol.repeat(k),
        y: pr.y.repeat(k),
        ..pr.clone()
    };
    for alpha in [Some(0.7), None] {
        // V0 = I: the mean-noise V0 of tempered rows is 1 / eta times wider.
        let exact = BlrConfig {
            alpha,
            prior_output_cov: PriorOutputCov::Identity,
            ..Default::default()
        };
        let tempered = BlrConfig {
            likelihood_power: 1.0 / k as f64,
            ..exact.clone()
        };
        let (one, many) = (fit(&pr, &exact)?, fit(&copies, &tempered)?);
        assert!(
            (one.alpha() - many.alpha()).abs() <= 1e-6 * one.alpha(),
            "alpha {alpha:?}"
        );
        assert_close(many.mean(), one.mean(), 1e-8, "posterior mean");
        assert_close(
            &many.covariance(),
            &one.covariance(),
            1e-8,
            "posterior covariance",
        );
        // The same k copies at full weight: a narrower posterior.
        let full = fit(&copies, &exact)?;
        let trace = |post: &Posterior| -> f64 {
            let c = post.covariance();
            (0..pr.d * pr.p).map(|i| c[i * pr.d * pr.p + i]).sum()
        };
        assert!(trace(&full) < 0.9 * trace(&many), "alpha {alpha:?}");
    }
    for eta in [0.0, -0.5, 1.5, f64::NAN] {
        let config = BlrConfig {
            likelihood_power: eta,
            ..Default::default()
        };
        assert!(
            matches!(fit(&pr, &config), Err(Error::InvalidConfig { ref field, .. }) if field == "blr.likelihood_power"),
            "eta {eta}"
        );
    }
    Ok(())
}
