//! Colored (power-law) Gaussian noise along the planning horizon.
//!
//! The construction is that of `colorednoise.powerlaw_psd_gaussian` (Timmer & König 1995), which
//! iCEM uses: independent Gaussian Fourier coefficients with amplitude `f^(-beta/2)` at the
//! frequencies `f = k / n` (the zero frequency gets the amplitude of the lowest non-zero one),
//! followed by an inverse real DFT. For the short horizons of MPC the inverse DFT is done exactly
//! as one precomputed `n x n` matrix times a vector of standard normals, which is also the exact
//! covariance factor of the process: each sample is stationary with unit variance exactly.

use rand::{Rng, RngCore};
use rand_distr::StandardNormal;

use crate::{Error, Result};

/// A sampler of length-`n` sequences with power spectral density proportional to `f^-beta`.
///
/// `beta = 0` is white noise, `beta = 1` pink, `beta = 2` brown (red). Every component has unit
/// variance.
///
/// ```
/// use mneme::plan::ColoredNoise;
/// use rand::SeedableRng;
///
/// let noise = ColoredNoise::new(2.0, 30)?;
/// let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
/// let mut x = [0.0f32; 30];
/// noise.sample(&mut rng, &mut x);
/// // Brown noise is smooth: neighbouring steps differ much less than unit-variance white noise.
/// let rough: f32 = x.windows(2).map(|w| (w[1] - w[0]).powi(2)).sum::<f32>() / 29.0;
/// assert!(rough < 0.5);
/// # Ok::<(), mneme::Error>(())
/// ```
#[derive(Clone, Debug)]
pub struct ColoredNoise {
    len: usize,
    beta: f64,
    /// Column-major `len x len`: column j maps standard normal j onto the sequence.
    basis: Vec<f32>,
}

impl ColoredNoise {
    /// A sampler for sequences of length `len >= 1` with PSD exponent `beta` (finite, `>= 0`).
    pub fn new(beta: f64, len: usize) -> Result<Self> {
        if !(beta.is_finite() && beta >= 0.0) {
            return Err(Error::config(
                "colored_noise_exponent",
                format!("must be finite and >= 0, got {beta}"),
            ));
        }
        if len == 0 {
            return Err(Error::config("horizon", "must be at least 1"));
        }
        let n = len;
        let amp = |k: usize| (k.max(1) as f64 / n as f64).powf(-beta / 2.0);
        let mut cols: Vec<Vec<f64>> = Vec::with_capacity(n);
        // Zero frequency (real coefficient only, doubled variance as in colorednoise).
        cols.push(vec![std::f64::consts::SQRT_2 * amp(0); n]);
        let tau = std::f64::consts::TAU;
        for k in 1..n.div_ceil(2) {
            let w = 2.0 * amp(k);
            let phase = |t: usize| tau * (k * t % n) as f64 / n as f64;
            cols.push((0..n).map(|t| w * phase(t).cos()).collect());
            cols.push((0..n).map(|t| -w * phase(t).sin()).collect());
        }
        if n % 2 == 0 && n > 1 {
            // Nyquist frequency: real coefficient only, doubled variance.
            let w = std::f64::consts::SQRT_2 * amp(n / 2);
            cols.push((0..n).map(|t| if t % 2 == 0 { w } else { -w }).collect());
        }
        assert_eq!(cols.len(), n);
        // The process is stationary, so every row has the same sum of squares; normalise to 1.
        let var: f64 = cols.iter().map(|c| c[0] * c[0]).sum();
        let scale = 1.0 / var.sqrt();
        let basis = cols.iter().flatten().map(|&v| (v * scale) as f32).collect();
        Ok(Self { len, beta, basis })
    }

    /// Sequence length n.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the sequence length is zero (never: construction requires `len >= 1`).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The PSD exponent beta.
    pub fn exponent(&self) -> f64 {
        self.beta
    }

    /// Fills `out` (length [`Self::len`]) with one sequence.
    ///
    /// # Panics
    /// If `out` has the wrong length (a programming error).
    pub fn sample<R: RngCore + ?Sized>(&self, rng: &mut R, out: &mut [f32]) {
        assert_eq!(out.len(), self.len, "colored noise output length");
        out.fill(0.0);
        for col in self.basis.chunks_exact(self.len) {
            let z: f32 = rng.sample(StandardNormal);
            out.iter_mut().zip(col).for_each(|(o, &c)| *o += z * c);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// Mean periodogram |DFT_k|^2 over `reps` sequences, for k = 0..=n/2.
    fn mean_periodogram(beta: f64, n: usize, reps: usize) -> Result<(Vec<f64>, f64)> {
        let noise = ColoredNoise::new(beta, n)?;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut x = vec![0.0f32; n];
        let mut psd = vec![0.0; n / 2 + 1];
        let mut sum_sq = 0.0;
        let tab: Vec<(f64, f64)> = (0..n)
            .map(|j| (std::f64::consts::TAU * j as f64 / n as f64).sin_cos())
            .collect();
        for _ in 0..reps {
            noise.sample(&mut rng, &mut x);
            sum_sq += x.iter().map(|&v| f64::from(v).powi(2)).sum::<f64>();
            for (k, p) in psd.iter_mut().enumerate() {
                let (mut re, mut im) = (0.0, 0.0);
                for (t, &v) in x.iter().enumerate() {
                    let (sin, cos) = tab[k * t % n];
                    re += f64::from(v) * cos;
                    im -= f64::from(v) * sin;
                }
                *p += (re * re + im * im) / reps as f64;
            }
        }
        Ok((psd, sum_sq / (reps * n) as f64))
    }

    /// Least-squares slope of log PSD against log frequency over k = 1..n/2 - 1.
    fn loglog_slope(psd: &[f64], n: usize) -> f64 {
        let pts: Vec<(f64, f64)> = (1..n / 2)
            .map(|k| ((k as f64 / n as f64).ln(), psd[k].ln()))
            .collect();
        let m = pts.len() as f64;
        let (mx, my) = pts
            .iter()
            .fold((0.0, 0.0), |(a, b), (x, y)| (a + x / m, b + y / m));
        let sxy: f64 = pts.iter().map(|(x, y)| (x - mx) * (y - my)).sum();
        let sxx: f64 = pts.iter().map(|(x, _)| (x - mx).powi(2)).sum();
        sxy / sxx
    }

    #[test]
    fn spectrum_has_requested_power_law_slope_and_unit_variance() -> Result<()> {
        // 2000 sequences of length 64: each periodogram ordinate is a mean of 2000 exponential
        // draws (relative sd 2%), so the fitted slope over 31 frequencies is within ~0.02 of
        // -beta; 0.1 leaves margin while still rejecting a wrong exponent by 0.5 or white noise.
        for beta in [0.0, 1.0, 2.0, 2.5] {
            let (psd, var) = mean_periodogram(beta, 64, 2000)?;
            let slope = loglog_slope(&psd, 64);
            assert!((slope + beta).abs() < 0.1, "beta {beta}: slope {slope}");
            // 2000 x 64 values (strongly correlated within a sequence for large beta, so only a
            // few thousand effective draws): sample variance within 10% of 1.
            assert!((var - 1.0).abs() < 0.1, "beta {beta}: variance {var}");
        }
        Ok(())
    }

    #[test]
    fn variance_is_exactly_one_per_step() -> Result<()> {
        for (beta, n) in [(0.0, 1), (2.0, 30), (2.5, 31), (1.0, 2)] {
            let noise = ColoredNoise::new(beta, n)?;
            for t in 0..n {
                let v: f64 = noise
                    .basis
                    .chunks_exact(n)
                    .map(|c| f64::from(c[t]).powi(2))
                    .sum();
                assert!((v - 1.0).abs() < 1e-5, "beta {beta} n {n} t {t}: {v}");
            }
        }
        Ok(())
    }

    #[test]
    fn beta_zero_is_white() -> Result<()> {
        // Covariance of white noise is the identity: lag-1 autocorrelation of the exact
        // covariance (basis times its transpose) is zero, and for beta = 2 it is large.
        let lag1 = |beta: f64| -> Result<f64> {
            let n = 30;
            let noise = ColoredNoise::new(beta, n)?;
            Ok(noise
                .basis
                .chunks_exact(n)
                .map(|c| f64::from(c[0]) * f64::from(c[1]))
                .sum())
        };
        assert!(lag1(0.0)?.abs() < 1e-5);
        assert!(lag1(2.0)? > 0.8);
        assert!(ColoredNoise::new(-1.0, 5).is_err());
        assert!(ColoredNoise::new(1.0, 0).is_err());
        Ok(())
    }
}
