//! Forward kinematics and the end-effector Jacobian of the planar 3-link arm.

use super::dynamics::{DOF, absolute};
use crate::math::sin_cos_lanes;

/// Positions of the base, the two elbows and the end effector, in metres.
pub fn joint_positions(lengths: &[f64; DOF], q: &[f64; DOF]) -> [[f64; 2]; DOF + 1] {
    let phi = absolute(q);
    let mut points = [[0.0; 2]; DOF + 1];
    for a in 0..DOF {
        let (s, c) = phi[a].sin_cos();
        points[a + 1] = [points[a][0] + lengths[a] * c, points[a][1] + lengths[a] * s];
    }
    points
}

/// End-effector position p(q) = sum_a l_a (cos phi_a, sin phi_a).
pub fn end_effector(lengths: &[f64; DOF], q: &[f64; DOF]) -> [f64; 2] {
    joint_positions(lengths, q)[DOF]
}

/// Jacobian dp/dq (2 x 3): column j is sum_{a >= j} l_a (-sin phi_a, cos phi_a).
pub fn jacobian(lengths: &[f64; DOF], q: &[f64; DOF]) -> [[f64; DOF]; 2] {
    let phi = absolute(q);
    let mut jac = [[0.0; DOF]; 2];
    for j in 0..DOF {
        for a in j..DOF {
            let (s, c) = phi[a].sin_cos();
            jac[0][j] -= lengths[a] * s;
            jac[1][j] += lengths[a] * c;
        }
    }
    jac
}

/// Rows [`end_effector_lanes`] computes at a time.
pub const LANES: usize = 16;

/// End-effector position in f32 from the first three state components (the planner's cost),
/// with f32 polynomial sines and cosines (absolute error below 2e-7): bitwise lane 0 of
/// [`end_effector_lanes`].
pub fn end_effector_f32(lengths: &[f32; DOF], q: &[f32]) -> [f32; 2] {
    let mut lanes = [[0.0f32; LANES]; DOF];
    for a in 0..DOF {
        lanes[a][0] = q[a];
    }
    let (x, y) = end_effector_lanes(lengths, &lanes);
    [x[0], y[0]]
}

/// End-effector positions `(x, y)` of [`LANES`] rows at once from their joint angles (`q[a][r]`:
/// joint a of row r), as one vectorised pass (row by row with libm's `sin_cos`, the planner's
/// stage cost took about 1 ms of a 15 ms control step).
#[inline(always)]
pub fn end_effector_lanes(
    lengths: &[f32; DOF],
    q: &[[f32; LANES]; DOF],
) -> ([f32; LANES], [f32; LANES]) {
    let (mut phi, mut x, mut y) = ([0.0f32; LANES], [0.0f32; LANES], [0.0f32; LANES]);
    let (mut s, mut c) = ([0.0f32; LANES], [0.0f32; LANES]);
    for a in 0..DOF {
        for r in 0..LANES {
            phi[r] += q[a][r];
        }
        sin_cos_lanes(&phi, &mut s, &mut c);
        for r in 0..LANES {
            x[r] += lengths[a] * c[r];
            y[r] += lengths[a] * s[r];
        }
    }
    (x, y)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jacobian_matches_finite_differences() {
        let l = [0.4, 0.3, 0.2];
        let q = [0.3, -1.1, 0.7];
        let jac = jacobian(&l, &q);
        let h = 1e-6;
        for j in 0..DOF {
            let (mut qp, mut qm) = (q, q);
            qp[j] += h;
            qm[j] -= h;
            let (pp, pm) = (end_effector(&l, &qp), end_effector(&l, &qm));
            for i in 0..2 {
                let fd = (pp[i] - pm[i]) / (2.0 * h);
                assert!(
                    (fd - jac[i][j]).abs() < 1e-8,
                    "J[{i}][{j}] = {} vs {fd}",
                    jac[i][j]
                );
            }
        }
    }

    #[test]
    fn straight_arm_reaches_total_length() {
        let l = [0.4, 0.3, 0.2];
        let p = end_effector(&l, &[0.0; 3]);
        assert!((p[0] - 0.9).abs() < 1e-15 && p[1].abs() < 1e-15);
        let pf = end_effector_f32(&[0.4, 0.3, 0.2], &[0.5, 0.2, -0.3]);
        let pd = end_effector(&l, &[0.5, 0.2, -0.3]);
        assert!((pf[0] as f64 - pd[0]).abs() < 1e-6 && (pf[1] as f64 - pd[1]).abs() < 1e-6);
    }
}
