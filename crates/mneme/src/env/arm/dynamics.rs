//! Closed-form Lagrangian dynamics of the planar 3-link arm and its RK4 integrator (f64).
//!
//! Absolute link angles phi = S q (S lower-triangular ones), absolute rates w = S qdot. With
//! T_a = sum_{i>a} m_i, h_a = m_a r_a + l_a T_a, c_aa = I_a + m_a r_a^2 + l_a^2 T_a and
//! c_ab = l_a h_b (a < b, symmetric), the kinetic energy is w^T D w / 2 with
//! D_ab = c_ab cos(phi_a - phi_b), and Lagrange's equations give
//! M(q) qdd = tau - b qdot - S^T n, with M = S^T D S + diag(armature) and
//! n_a = sum_b c_ab sin(phi_a - phi_b) w_b^2.

use super::ArmParams;

/// Number of joints.
pub const DOF: usize = 3;

/// Joint-space state (q, qdot).
pub type JointState = ([f64; DOF], [f64; DOF]);

/// The arm's inertial coefficients and passive parameters, precomputed from [`ArmParams`].
#[derive(Clone, Debug, PartialEq)]
pub struct ArmDynamics {
    c: [[f64; DOF]; DOF],
    armature: [f64; DOF],
    damping: [f64; DOF],
}

impl ArmDynamics {
    /// Precomputes the coefficients c_ab of the kinetic energy.
    pub fn new(p: &ArmParams) -> Self {
        let (l, m, r, inertia) = (
            p.link_lengths,
            p.link_masses,
            p.com_offsets,
            p.link_inertias,
        );
        let beyond = |a: usize| -> f64 { m[a + 1..].iter().sum() };
        let h = |a: usize| m[a] * r[a] + l[a] * beyond(a);
        let mut c = [[0.0; DOF]; DOF];
        for a in 0..DOF {
            c[a][a] = inertia[a] + m[a] * r[a] * r[a] + l[a] * l[a] * beyond(a);
            for b in a + 1..DOF {
                c[a][b] = l[a] * h(b);
                c[b][a] = c[a][b];
            }
        }
        Self {
            c,
            armature: p.armature,
            damping: p.damping,
        }
    }

    /// Joint-space mass matrix M(q) = S^T D(q) S + diag(armature).
    pub fn mass_matrix(&self, q: &[f64; DOF]) -> [[f64; DOF]; DOF] {
        let phi = absolute(q);
        let mut m = [[0.0; DOF]; DOF];
        // (S^T D S)_ij = sum_{a >= i, b >= j} D_ab; upper triangle, mirrored so M is exactly
        // symmetric.
        for i in 0..DOF {
            for j in i..DOF {
                let mut mij = 0.0;
                for a in i..DOF {
                    for b in j..DOF {
                        mij += self.c[a][b] * (phi[a] - phi[b]).cos();
                    }
                }
                m[i][j] = mij;
                m[j][i] = mij;
            }
            m[i][i] += self.armature[i];
        }
        m
    }

    /// Joint accelerations under joint torques `tau`.
    pub fn acceleration(&self, q: &[f64; DOF], qd: &[f64; DOF], tau: &[f64; DOF]) -> [f64; DOF] {
        let phi = absolute(q);
        let w = absolute(qd);
        let mut n = [0.0; DOF];
        for (a, na) in n.iter_mut().enumerate() {
            for b in 0..DOF {
                *na += self.c[a][b] * (phi[a] - phi[b]).sin() * w[b] * w[b];
            }
        }
        let mut rhs = [0.0; DOF];
        for i in 0..DOF {
            let stn: f64 = n[i..].iter().sum();
            rhs[i] = tau[i] - self.damping[i] * qd[i] - stn;
        }
        solve_spd3(&self.mass_matrix(q), &rhs)
    }

    /// Kinetic energy qdot^T M(q) qdot / 2 (armature included).
    pub fn energy(&self, q: &[f64; DOF], qd: &[f64; DOF]) -> f64 {
        let m = self.mass_matrix(q);
        0.5 * (0..DOF)
            .map(|i| (0..DOF).map(|j| qd[i] * m[i][j] * qd[j]).sum::<f64>())
            .sum::<f64>()
    }

    /// Angular momentum about the base joint, (M(q) qdot)_1: conserved when tau_1 = b_1 = 0.
    pub fn base_momentum(&self, q: &[f64; DOF], qd: &[f64; DOF]) -> f64 {
        let m = self.mass_matrix(q);
        (0..DOF).map(|j| m[0][j] * qd[j]).sum()
    }

    /// Dissipated-plus-input power qdot^T (tau - b qdot), which equals dE/dt.
    pub fn power(&self, qd: &[f64; DOF], tau: &[f64; DOF]) -> f64 {
        (0..DOF)
            .map(|i| qd[i] * (tau[i] - self.damping[i] * qd[i]))
            .sum()
    }

    /// Integrates `duration` seconds with `substeps` classical RK4 steps, torque held constant.
    pub fn rk4(
        &self,
        state: JointState,
        tau: &[f64; DOF],
        duration: f64,
        substeps: usize,
    ) -> JointState {
        let h = duration / substeps as f64;
        let f = |q: &[f64; DOF], qd: &[f64; DOF]| (*qd, self.acceleration(q, qd, tau));
        let axpy = |x: &[f64; DOF], a: f64, y: &[f64; DOF]| -> [f64; DOF] {
            std::array::from_fn(|i| x[i] + a * y[i])
        };
        let (mut q, mut qd) = state;
        for _ in 0..substeps {
            let (k1q, k1v) = f(&q, &qd);
            let (k2q, k2v) = f(&axpy(&q, h / 2.0, &k1q), &axpy(&qd, h / 2.0, &k1v));
            let (k3q, k3v) = f(&axpy(&q, h / 2.0, &k2q), &axpy(&qd, h / 2.0, &k2v));
            let (k4q, k4v) = f(&axpy(&q, h, &k3q), &axpy(&qd, h, &k3v));
            for i in 0..DOF {
                q[i] += h / 6.0 * (k1q[i] + 2.0 * k2q[i] + 2.0 * k3q[i] + k4q[i]);
                qd[i] += h / 6.0 * (k1v[i] + 2.0 * k2v[i] + 2.0 * k3v[i] + k4v[i]);
            }
        }
        (q, qd)
    }
}

/// Absolute angles (or rates) from relative ones: cumulative sum, phi = S q.
pub fn absolute(q: &[f64; DOF]) -> [f64; DOF] {
    [q[0], q[0] + q[1], q[0] + q[1] + q[2]]
}

/// Solves M x = b for a symmetric positive-definite 3x3 M by Cholesky (M is SPD by
/// construction: a Gram matrix of link velocities plus positive armature).
fn solve_spd3(m: &[[f64; DOF]; DOF], b: &[f64; DOF]) -> [f64; DOF] {
    let l00 = m[0][0].sqrt();
    let l10 = m[1][0] / l00;
    let l20 = m[2][0] / l00;
    let l11 = (m[1][1] - l10 * l10).sqrt();
    let l21 = (m[2][1] - l20 * l10) / l11;
    let l22 = (m[2][2] - l20 * l20 - l21 * l21).sqrt();
    let y0 = b[0] / l00;
    let y1 = (b[1] - l10 * y0) / l11;
    let y2 = (b[2] - l20 * y0 - l21 * y1) / l22;
    let x2 = y2 / l22;
    let x1 = (y1 - l21 * x2) / l11;
    let x0 = (y0 - l10 * x1 - l20 * x2) / l00;
    [x0, x1, x2]
}
