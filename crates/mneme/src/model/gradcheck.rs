//! Finite-difference check of the hand-written gradient, every parameter group.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::backward::{GradWorkspace, LossOptions, loss_and_grad};
use super::config::{Activation, NetworkConfig, PrecisionDiag};
use super::network::Network;
use super::norm::Normalizer;
use super::workspace::Workspace;

fn loss(net: &Network, x: &[f32], yz: &[f32], opts: LossOptions) -> f64 {
    let mut net = net.clone();
    net.refresh_heads();
    let mut ws = Workspace::default();
    let n = net.forward(x, &mut ws).map(|f| f.rows).unwrap_or(0);
    let mut g = vec![0.0; net.params.len()];
    loss_and_grad(
        &net,
        n,
        &ws,
        yz,
        opts,
        &mut GradWorkspace::default(),
        &mut g,
    )
}

/// Central differences in f32 with step 3e-3: the forward pass rounds at ~6e-8 relative per
/// operation and the loss is summed in f64, so difference noise is ~1e-4 of the gradient scale and
/// truncation ~1e-5; a 1e-2 relative tolerance per tensor leaves room for that, while a wrong
/// sign, index or factor in the backward pass gives errors of order 1.
#[allow(clippy::needless_range_loop)] // indexes params and grad in step
fn check(cfg: NetworkConfig, opts: LossOptions, seed: u64) {
    let (dim, p, n) = (3, 3, 6);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut net = Network::init(&cfg, Normalizer::identity(dim, p), &mut rng)
        .unwrap_or_else(|e| panic!("{e}"));
    // Move away from the initialisation so every term (off-diagonals, bounds) is active.
    for v in net.params.iter_mut() {
        *v += rng.random_range(-0.3f32..0.3);
    }
    net.refresh_heads();
    let x: Vec<f32> = (0..n * dim)
        .map(|_| rng.random_range(-1.5f32..1.5))
        .collect();
    let yz: Vec<f32> = (0..n * p).map(|_| rng.random_range(-2.0f32..2.0)).collect();
    let mut ws = Workspace::default();
    net.forward(&x, &mut ws).unwrap_or_else(|e| panic!("{e}"));
    let mut grad = vec![0.0; net.params.len()];
    loss_and_grad(
        &net,
        n,
        &ws,
        &yz,
        opts,
        &mut GradWorkspace::default(),
        &mut grad,
    );
    let eps = 3e-3f32;
    for t in net.tensors().to_vec() {
        let mut err2 = 0.0f64;
        let mut norm2 = 0.0f64;
        for i in t.offset..t.offset + t.len() {
            let orig = net.params[i];
            net.params[i] = orig + eps;
            let up = loss(&net, &x, &yz, opts);
            net.params[i] = orig - eps;
            let down = loss(&net, &x, &yz, opts);
            net.params[i] = orig;
            let fd = (up - down) / (2.0 * eps as f64);
            err2 += (fd - grad[i] as f64).powi(2);
            norm2 += (grad[i] as f64).powi(2);
        }
        let rel = err2.sqrt() / norm2.sqrt().max(1e-3);
        assert!(
            rel < 1e-2,
            "{}: relative gradient error {rel:.2e} (|g| = {:.3e}) for {cfg:?} {opts:?}",
            t.name,
            norm2.sqrt()
        );
        if !opts.mse || !t.name.starts_with("cov") && !t.name.starts_with("log_prec") {
            assert!(
                norm2 > 1e-8,
                "{}: gradient is zero, so the check proves nothing",
                t.name
            );
        }
    }
}

const NLL: LossOptions = LossOptions {
    beta_nll: 0.0,
    var_bound_penalty: 0.05,
    mse: false,
};

fn small(diag: PrecisionDiag, activation: Activation, layers: usize) -> NetworkConfig {
    NetworkConfig {
        hidden_layers: layers,
        hidden_width: 5,
        activation,
        precision_diag: diag,
        ..Default::default()
    }
}

#[test]
fn gradient_soft_bounded_log_silu_with_penalty() {
    check(
        small(PrecisionDiag::SoftBoundedLog, Activation::Silu, 2),
        NLL,
        1,
    );
}

#[test]
fn gradient_softplus_tanh() {
    check(small(PrecisionDiag::Softplus, Activation::Tanh, 2), NLL, 2);
}

#[test]
fn gradient_without_hidden_layers() {
    check(small(PrecisionDiag::Softplus, Activation::Silu, 0), NLL, 3);
}

#[test]
fn gradient_with_the_input_skip() {
    let cfg = NetworkConfig {
        input_skip: true,
        ..small(PrecisionDiag::SoftBoundedLog, Activation::Silu, 2)
    };
    check(cfg, NLL, 5);
}

#[test]
fn gradient_of_mse_warm_start() {
    check(
        small(PrecisionDiag::SoftBoundedLog, Activation::Silu, 2),
        LossOptions { mse: true, ..NLL },
        4,
    );
}

#[test]
fn fast_exp_matches_std_to_f32_rounding() {
    let mut worst = 0.0f64;
    for i in 0..=200_000 {
        let x = -87.0 + 175.0 * i as f32 / 200_000.0;
        let want = (x as f64).exp();
        let got = crate::math::exp_f32(x) as f64;
        worst = worst.max(((got - want) / want).abs());
    }
    assert!(worst < 5e-7, "worst relative error {worst:e}");
}

#[test]
fn fast_ln_matches_std_to_f32_rounding() {
    let mut worst = 0.0f64;
    for i in 0..=200_000 {
        let x = 10f32.powf(-30.0 + 60.0 * i as f32 / 200_000.0);
        let want = (x as f64).ln();
        let got = crate::math::ln_f32(x) as f64;
        worst = worst.max((got - want).abs() / want.abs().max(1.0));
    }
    assert!(worst < 5e-7, "worst error {worst:e}");
}

/// beta-NLL treats its weight `det(Sigma)^(beta/p)` as a constant, so a finite-difference check
/// does not apply; instead, on one row its gradient must be exactly the weight times the plain one.
#[test]
fn beta_nll_scales_the_plain_gradient_by_the_stopped_weight() {
    let cfg = small(PrecisionDiag::SoftBoundedLog, Activation::Silu, 2);
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let mut net =
        Network::init(&cfg, Normalizer::identity(3, 3), &mut rng).unwrap_or_else(|e| panic!("{e}"));
    for v in net.params.iter_mut() {
        *v += rng.random_range(-0.3f32..0.3);
    }
    net.refresh_heads();
    let mut ws = Workspace::default();
    let log_det_c: f32 = net
        .forward(&[0.3, -0.7, 1.1], &mut ws)
        .map(|f| f.log_diag.iter().sum())
        .unwrap_or_else(|e| panic!("{e}"));
    let plain = LossOptions {
        var_bound_penalty: 0.0,
        ..NLL
    };
    let beta = LossOptions {
        beta_nll: 0.5,
        ..plain
    };
    let (mut g0, mut g1) = (vec![0.0; net.params.len()], vec![0.0; net.params.len()]);
    let y = [0.5, -1.0, 2.0];
    let l0 = loss_and_grad(
        &net,
        1,
        &ws,
        &y,
        plain,
        &mut GradWorkspace::default(),
        &mut g0,
    );
    let l1 = loss_and_grad(
        &net,
        1,
        &ws,
        &y,
        beta,
        &mut GradWorkspace::default(),
        &mut g1,
    );
    let w = (-(2.0 * 0.5 / 3.0) * log_det_c).exp();
    assert!(
        (w - 1.0).abs() > 0.05,
        "weight {w} must differ from 1 for the test to mean anything"
    );
    assert!((l1 - w as f64 * l0).abs() < 1e-5 * l0.abs().max(1.0));
    for (a, b) in g0.iter().zip(&g1) {
        assert!(
            (b - w * a).abs() <= 1e-5 * (1.0 + a.abs()),
            "{b} vs {w} * {a}"
        );
    }
}
