//! z-scoring of inputs and targets, fitted on training data and stored with the model.

use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// Per-column means and standard deviations of the inputs and targets (f64, original units).
///
/// The network works in z-scored units: `x_z = (x - x_mean) / x_std`, `y_z = (y - y_mean) / y_std`.
/// A constant column gets standard deviation 1, so it maps to 0 rather than to infinity.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Normalizer {
    /// Input means.
    pub x_mean: Vec<f64>,
    /// Input standard deviations (> 0).
    pub x_std: Vec<f64>,
    /// Target means.
    pub y_mean: Vec<f64>,
    /// Target standard deviations (> 0).
    pub y_std: Vec<f64>,
}

/// Mean and standard deviation of each column of a row-major `rows x cols` matrix.
fn column_stats(data: &[f64], cols: usize) -> (Vec<f64>, Vec<f64>) {
    let rows = data.len() / cols.max(1);
    let mut mean = vec![0.0; cols];
    let mut std = vec![1.0; cols];
    if rows == 0 {
        return (mean, std);
    }
    for (j, m) in mean.iter_mut().enumerate() {
        *m = (0..rows).map(|i| data[i * cols + j]).sum::<f64>() / rows as f64;
    }
    for (j, s) in std.iter_mut().enumerate() {
        let var = (0..rows)
            .map(|i| (data[i * cols + j] - mean[j]).powi(2))
            .sum::<f64>()
            / rows as f64;
        let sd = var.sqrt();
        // A (numerically) constant column: leave it unscaled.
        *s = if sd > 1e-12 * (1.0 + mean[j].abs()) {
            sd
        } else {
            1.0
        };
    }
    (mean, std)
}

impl Normalizer {
    /// Fits the statistics of row-major inputs (`rows x input_dim`) and targets (`rows x output_dim`).
    pub fn fit(inputs: &[f64], input_dim: usize, targets: &[f64], output_dim: usize) -> Self {
        let (x_mean, x_std) = column_stats(inputs, input_dim);
        let (y_mean, y_std) = column_stats(targets, output_dim);
        Self {
            x_mean,
            x_std,
            y_mean,
            y_std,
        }
    }

    /// The identity transform for the given sizes.
    pub fn identity(input_dim: usize, output_dim: usize) -> Self {
        Self {
            x_mean: vec![0.0; input_dim],
            x_std: vec![1.0; input_dim],
            y_mean: vec![0.0; output_dim],
            y_std: vec![1.0; output_dim],
        }
    }

    /// Number of input columns.
    pub fn input_dim(&self) -> usize {
        self.x_mean.len()
    }

    /// Number of target columns.
    pub fn output_dim(&self) -> usize {
        self.y_mean.len()
    }

    /// Checks sizes, finiteness and positive scales (used when loading a model).
    pub fn validate(&self) -> Result<()> {
        if self.x_std.len() != self.x_mean.len() {
            return Err(Error::dims(
                "normalizer x_std",
                self.x_mean.len(),
                self.x_std.len(),
            ));
        }
        if self.y_std.len() != self.y_mean.len() {
            return Err(Error::dims(
                "normalizer y_std",
                self.y_mean.len(),
                self.y_std.len(),
            ));
        }
        for (name, v, positive) in [
            ("x_mean", &self.x_mean, false),
            ("x_std", &self.x_std, true),
            ("y_mean", &self.y_mean, false),
            ("y_std", &self.y_std, true),
        ] {
            if let Some(i) = v
                .iter()
                .position(|a| !a.is_finite() || (positive && *a <= 0.0))
            {
                return Err(Error::non_finite(format!("normalizer {name}[{i}]")));
            }
        }
        Ok(())
    }

    /// Sum of `log y_std`: the log-Jacobian that converts a z-scored log-density of one target
    /// row into original units (`log p(y) = log p_z(y_z) - sum_j log y_std_j`).
    pub fn log_jacobian(&self) -> f64 {
        self.y_std.iter().map(|s| s.ln()).sum()
    }

    /// z-scores one input row into `out` (f32, as the network consumes it).
    pub fn normalize_input(&self, x: &[f32], out: &mut [f32]) {
        for (j, (o, v)) in out.iter_mut().zip(x).enumerate() {
            *o = ((*v as f64 - self.x_mean[j]) / self.x_std[j]) as f32;
        }
    }

    /// z-scores one target row (f64 in, f32 out).
    pub fn normalize_target(&self, y: &[f64], out: &mut [f32]) {
        for (j, (o, v)) in out.iter_mut().zip(y).enumerate() {
            *o = ((v - self.y_mean[j]) / self.y_std[j]) as f32;
        }
    }

    /// Maps one z-scored target row back to original units.
    pub fn denormalize_target(&self, y_z: &[f32], out: &mut [f64]) {
        for (j, (o, v)) in out.iter_mut().zip(y_z).enumerate() {
            *o = self.y_mean[j] + self.y_std[j] * *v as f64;
        }
    }

    /// Maps row-major z-scored targets (`n x p`, e.g. [`super::Forward::mean`] copied out) back to
    /// original units in place, in f32 (the planner's rollouts).
    pub fn denormalize_targets_f32(&self, y_z: &mut [f32]) {
        let p = self.output_dim().max(1);
        for row in y_z.chunks_exact_mut(p) {
            for (j, v) in row.iter_mut().enumerate() {
                *v = (self.y_mean[j] + self.y_std[j] * *v as f64) as f32;
            }
        }
    }

    /// Converts one packed precision factor from z-scored to original units in place:
    /// `P = D^-1 C C^T D^-1` with `D = diag(y_std)`, so row `j` of `C` is divided by `y_std_j`.
    pub fn precision_chol_to_original(&self, chol: &mut [f64]) {
        let mut idx = 0;
        for (j, s) in self.y_std.iter().enumerate() {
            for _ in 0..=j {
                chol[idx] /= s;
                idx += 1;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fit_gives_zero_mean_unit_std_and_leaves_constants() {
        let x = [1.0, 5.0, 3.0, 5.0, 5.0, 5.0];
        let y = [2.0, 4.0, 6.0];
        let n = Normalizer::fit(&x, 2, &y, 1);
        assert_eq!(n.x_mean, vec![3.0, 5.0]);
        assert!((n.x_std[0] - (8.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert_eq!(n.x_std[1], 1.0, "constant column is not scaled");
        let mut out = [0.0f32; 2];
        n.normalize_input(&[3.0, 5.0], &mut out);
        assert_eq!(out, [0.0, 0.0]);
        assert!(n.validate().is_ok());
        let mut y = [0.5f32, -1.0, 0.0];
        n.denormalize_targets_f32(&mut y);
        let want = [4.0 + 0.5 * n.y_std[0], 4.0 - n.y_std[0], 4.0];
        for (a, b) in y.iter().zip(want) {
            assert_eq!(*a, b as f32, "computed in f64, rounded once");
        }
    }
}
