//! The model-input transform: state and action to the network input x.

use super::EnvSpec;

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
    ///
    /// # Panics
    /// If a slice has the wrong length (a programming error, not a data error).
    pub fn apply(&self, state: &[f32], action: &[f32], out: &mut [f32]) {
        assert_eq!(state.len(), self.state_dim, "state length");
        assert_eq!(action.len(), self.action_dim, "action length");
        assert_eq!(out.len(), self.input_dim(), "input length");
        let k = self.angle_dims.len();
        for (j, &i) in self.angle_dims.iter().enumerate() {
            let (s, c) = state[i].sin_cos();
            out[j] = c;
            out[k + j] = s;
        }
        let mut o = 2 * k;
        for &i in &self.other_dims {
            out[o] = state[i];
            o += 1;
        }
        out[o..].copy_from_slice(action);
    }

    /// [`Self::apply`] for n rows: `states` is n x p, `actions` n x a, `out` n x D, row-major.
    pub fn apply_batch(&self, states: &[f32], actions: &[f32], out: &mut [f32]) {
        let (p, a, d) = (self.state_dim, self.action_dim, self.input_dim());
        for i in 0..states.len() / p.max(1) {
            self.apply(
                &states[i * p..(i + 1) * p],
                &actions[i * a..(i + 1) * a],
                &mut out[i * d..(i + 1) * d],
            );
        }
    }
}
