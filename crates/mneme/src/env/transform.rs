//! The model input: the map from state and action to the network input x ([`ModelInput`]), and
//! its usual form ([`InputTransform`]: angles as cosine and sine).

use std::sync::Arc;

use super::EnvSpec;
use crate::math::{sin_cos, sin_cos_lanes};
use crate::simd::vectorized;

/// How a world model sees `(state, action)`: the map to its input `x`, given by the user of an
/// agent. [`InputTransform`] (angles as cosine and sine, the rest as is) is one implementation.
/// The model's target stays the raw displacement `s' - s`.
///
/// ```
/// use mneme::env::ModelInput;
///
/// /// x = [s, s^2, u] for a 1-D state: a user's own features.
/// struct Squares;
/// impl ModelInput for Squares {
///     fn state_dim(&self) -> usize { 1 }
///     fn action_dim(&self) -> usize { 1 }
///     fn input_dim(&self) -> usize { 3 }
///     fn apply_batch(&self, states: &[f32], actions: &[f32], out: &mut [f32]) {
///         for ((o, s), u) in out.chunks_exact_mut(3).zip(states).zip(actions) {
///             o.copy_from_slice(&[*s, s * s, *u]);
///         }
///     }
/// }
/// let mut x = [0.0f32; 6];
/// Squares.apply_batch(&[2.0, -1.0], &[0.5, 0.0], &mut x);
/// assert_eq!(x, [2.0, 4.0, 0.5, -1.0, 1.0, 0.0]);
/// ```
pub trait ModelInput: Send + Sync {
    /// Dimension p of the state.
    fn state_dim(&self) -> usize;
    /// Dimension a of the action.
    fn action_dim(&self) -> usize;
    /// Dimension D of the model input.
    fn input_dim(&self) -> usize;
    /// Writes the inputs of n rows: `states` is n x p, `actions` n x a, `out` n x D, row-major.
    /// Called once per planned step for the whole population; a row's input must not depend on
    /// the other rows.
    fn apply_batch(&self, states: &[f32], actions: &[f32], out: &mut [f32]);
}

impl ModelInput for InputTransform {
    #[inline(always)]
    fn state_dim(&self) -> usize {
        InputTransform::state_dim(self)
    }
    #[inline(always)]
    fn action_dim(&self) -> usize {
        InputTransform::action_dim(self)
    }
    #[inline(always)]
    fn input_dim(&self) -> usize {
        InputTransform::input_dim(self)
    }
    #[inline(always)]
    fn apply_batch(&self, states: &[f32], actions: &[f32], out: &mut [f32]) {
        InputTransform::apply_batch(self, states, actions, out);
    }
}

/// A shared map, e.g. `Arc<dyn ModelInput>` for a map chosen at run time.
impl<T: ModelInput + ?Sized> ModelInput for Arc<T> {
    fn state_dim(&self) -> usize {
        (**self).state_dim()
    }
    fn action_dim(&self) -> usize {
        (**self).action_dim()
    }
    fn input_dim(&self) -> usize {
        (**self).input_dim()
    }
    fn apply_batch(&self, states: &[f32], actions: &[f32], out: &mut [f32]) {
        (**self).apply_batch(states, actions, out);
    }
}

/// Maps `(state, action)` to the model input `x = [cos(angles), sin(angles), other state, action]`.
///
/// Angles are encoded as (cos, sin) so that the model sees a continuous, bounded input; the model
/// target stays the raw displacement `s' - s`.
///
/// ```
/// use mneme::env::{InputTransform, EnvSpec};
///
/// let spec = EnvSpec {
///     name: "pendulum".into(), state_dim: 2, action_dim: 1,
///     action_low: vec![-1.0], action_high: vec![1.0], dt: 0.01, angle_dims: vec![0],
/// };
/// let t = InputTransform::new(&spec);
/// assert_eq!(t.input_dim(), 4); // cos q, sin q, qdot, u
/// let mut x = [0.0f32; 4];
/// t.apply(&[0.0, 2.0], &[0.5], &mut x);
/// assert_eq!(x, [1.0, 0.0, 2.0, 0.5]);
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct InputTransform {
    state_dim: usize,
    action_dim: usize,
    angle_dims: Vec<usize>,
    other_dims: Vec<usize>,
}

impl InputTransform {
    /// The transform for an environment's spec.
    pub fn new(spec: &EnvSpec) -> Self {
        let other_dims = (0..spec.state_dim)
            .filter(|i| !spec.angle_dims.contains(i))
            .collect();
        Self {
            state_dim: spec.state_dim,
            action_dim: spec.action_dim,
            angle_dims: spec.angle_dims.clone(),
            other_dims,
        }
    }

    /// The same transform without the state components `dims`: for a symmetry of the
    /// environment (dynamics that do not depend on those components, e.g. the base angle of an
    /// arm moving in the horizontal plane) the model need not learn the invariance from data.
    ///
    /// ```
    /// use mneme::env::{InputTransform, EnvSpec};
    ///
    /// let spec = EnvSpec {
    ///     name: "two links".into(), state_dim: 4, action_dim: 1,
    ///     action_low: vec![-1.0], action_high: vec![1.0], dt: 0.01, angle_dims: vec![0, 1],
    /// };
    /// let t = InputTransform::new(&spec).without(&[0]);
    /// assert_eq!(t.input_dim(), 5); // cos q2, sin q2, qd1, qd2, u
    /// let mut x = [0.0f32; 5];
    /// t.apply(&[1.0, 0.0, 2.0, 3.0], &[0.5], &mut x);
    /// assert_eq!(x, [1.0, 0.0, 2.0, 3.0, 0.5]);
    /// ```
    pub fn without(mut self, dims: &[usize]) -> Self {
        self.angle_dims.retain(|i| !dims.contains(i));
        self.other_dims.retain(|i| !dims.contains(i));
        self
    }

    /// Dimension D of the model input.
    pub fn input_dim(&self) -> usize {
        2 * self.angle_dims.len() + self.other_dims.len() + self.action_dim
    }

    /// State dimension p this transform expects.
    pub fn state_dim(&self) -> usize {
        self.state_dim
    }

    /// Action dimension a this transform expects.
    pub fn action_dim(&self) -> usize {
        self.action_dim
    }

    /// Writes the model input for one `(state, action)` into `out` (length [`Self::input_dim`]).
    /// Sines and cosines are f32 polynomials (absolute error below 2e-7), bitwise those of
    /// [`Self::apply_batch`].
    ///
    /// # Panics
    /// If a slice has the wrong length (a programming error, not a data error).
    pub fn apply(&self, state: &[f32], action: &[f32], out: &mut [f32]) {
        assert_eq!(state.len(), self.state_dim, "state length");
        assert_eq!(action.len(), self.action_dim, "action length");
        assert_eq!(out.len(), self.input_dim(), "input length");
        let k = self.angle_dims.len();
        for (j, &i) in self.angle_dims.iter().enumerate() {
            (out[k + j], out[j]) = sin_cos(state[i]);
        }
        self.copy_rest(state, action, out);
    }

    /// [`Self::apply`] for n rows: `states` is n x p, `actions` n x a, `out` n x D, row-major.
    /// The angles go 16 rows at a time through one vectorised sine/cosine pass: row by row,
    /// libm's `sin_cos` took about 0.4 ms of a 15 ms control step.
    ///
    /// # Panics
    /// If the slices do not hold the same number of rows.
    pub fn apply_batch(&self, states: &[f32], actions: &[f32], out: &mut [f32]) {
        vectorized(
            #[inline(always)]
            || self.apply_batch_body(states, actions, out),
        );
    }

    /// The body of [`Self::apply_batch`], inlined into each [`crate::simd`] level.
    #[inline(always)]
    fn apply_batch_body(&self, states: &[f32], actions: &[f32], out: &mut [f32]) {
        const LANES: usize = 16;
        let (p, a, d) = (self.state_dim, self.action_dim, self.input_dim());
        let n = states.len() / p.max(1);
        assert!(
            states.len() == n * p && actions.len() == n * a && out.len() == n * d,
            "batch lengths"
        );
        let k = self.angle_dims.len();
        let (mut x, mut sin, mut cos) = ([0.0f32; LANES], [0.0; LANES], [0.0; LANES]);
        for start in (0..n).step_by(LANES) {
            let rows = LANES.min(n - start);
            let o = &mut out[start * d..(start + rows) * d];
            let (s, u) = (
                &states[start * p..(start + rows) * p],
                &actions[start * a..],
            );
            for (j, &i) in self.angle_dims.iter().enumerate() {
                for r in 0..rows {
                    x[r] = s[r * p + i];
                }
                sin_cos_lanes(&x, &mut sin, &mut cos);
                for r in 0..rows {
                    (o[r * d + j], o[r * d + k + j]) = (cos[r], sin[r]);
                }
            }
            // The other columns one at a time too: row by row, the short copies (a memcpy
            // call for the action) took longer than the sines and cosines.
            for (c, &i) in self.other_dims.iter().enumerate() {
                for r in 0..rows {
                    o[r * d + 2 * k + c] = s[r * p + i];
                }
            }
            let first_action = 2 * k + self.other_dims.len();
            for c in 0..a {
                for r in 0..rows {
                    o[r * d + first_action + c] = u[r * a + c];
                }
            }
        }
    }

    /// The non-angle state components and the action into their places in `out`.
    fn copy_rest(&self, state: &[f32], action: &[f32], out: &mut [f32]) {
        let mut o = 2 * self.angle_dims.len();
        for &i in &self.other_dims {
            out[o] = state[i];
            o += 1;
        }
        out[o..].copy_from_slice(action);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The batch (with a partial block of rows and an angle far out of range) bitwise equals
    /// the row-by-row transform, whose sines and cosines are within 2e-7 of f64 libm.
    #[test]
    fn batch_matches_rows_and_libm() {
        let spec = EnvSpec {
            name: "three links".into(),
            state_dim: 5,
            action_dim: 2,
            action_low: vec![-1.0; 2],
            action_high: vec![1.0; 2],
            dt: 0.01,
            angle_dims: vec![0, 2],
        };
        let t = InputTransform::new(&spec);
        let n = 37;
        let mut states: Vec<f32> = (0..n * 5).map(|i| (i as f32 * 0.731).sin() * 7.0).collect();
        states[21 * 5 + 2] = 3e6;
        let actions: Vec<f32> = (0..n * 2).map(|i| i as f32 * 0.01).collect();
        let mut batch = vec![0.0f32; n * 9];
        t.apply_batch(&states, &actions, &mut batch);
        let mut row = [0.0f32; 9];
        for i in 0..n {
            let s = &states[i * 5..(i + 1) * 5];
            t.apply(s, &actions[i * 2..(i + 1) * 2], &mut row);
            assert_eq!(row, batch[i * 9..(i + 1) * 9], "row {i}");
            for (j, &a) in [0usize, 2].iter().enumerate() {
                let (ws, wc) = f64::from(s[a]).sin_cos();
                assert!((f64::from(row[j]) - wc).abs() < 2e-7, "cos, row {i}");
                assert!((f64::from(row[2 + j]) - ws).abs() < 2e-7, "sin, row {i}");
            }
            assert_eq!(
                row[4..],
                [s[1], s[3], s[4], actions[2 * i], actions[2 * i + 1]]
            );
        }
    }
}
