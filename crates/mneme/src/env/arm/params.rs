//! Physical parameters, variants and the validated configuration of the arm.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use super::dynamics::DOF;
use crate::{Error, Result};

/// Physical parameters of the arm, SI units, one entry per link/joint from the base outwards.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ArmParams {
    /// Link lengths l (m).
    pub link_lengths: [f64; DOF],
    /// Link masses m (kg).
    pub link_masses: [f64; DOF],
    /// Distance r of each link's centre of mass from its joint (m).
    pub com_offsets: [f64; DOF],
    /// Moment of inertia I of each link about its centre of mass (kg m^2).
    pub link_inertias: [f64; DOF],
    /// Rotor inertia added to each joint (kg m^2).
    pub armature: [f64; DOF],
    /// Viscous joint damping b (N m s/rad).
    pub damping: [f64; DOF],
    /// Torque at action +-1 per actuator (N m).
    pub torque_limits: [f64; DOF],
    /// Control period (s); the action is held over it.
    pub dt: f64,
    /// RK4 sub-steps per control period.
    pub substeps: usize,
}

impl Default for ArmParams {
    /// Uniform rods l = (0.40, 0.30, 0.20) m, m = (1.0, 0.8, 0.5) kg (r = l/2, I = m l^2/12),
    /// armature 0.01, damping (0.3, 0.2, 0.1), torque limits calibrated so that the
    /// Jacobian-transpose PD baseline reaches >= 95% of targets within 0.8 s
    /// (see [`super::pd::evaluate`]), dt = 0.01 s with 4 RK4 sub-steps.
    fn default() -> Self {
        let l = [0.40, 0.30, 0.20];
        let m = [1.0, 0.8, 0.5];
        Self {
            link_lengths: l,
            link_masses: m,
            com_offsets: std::array::from_fn(|i| l[i] / 2.0),
            link_inertias: std::array::from_fn(|i| m[i] * l[i] * l[i] / 12.0),
            armature: [0.01; DOF],
            damping: [0.3, 0.2, 0.1],
            torque_limits: [12.0, 6.0, 2.0],
            dt: 0.01,
            substeps: 4,
        }
    }
}

impl ArmParams {
    /// Checks every value: finite; lengths, masses, inertias, torque limits, dt positive;
    /// COM offsets within [0, l]; armature and damping non-negative; substeps >= 1.
    pub fn validate(&self) -> Result<()> {
        let groups: [(&str, &[f64; DOF], bool); 7] = [
            ("link_lengths", &self.link_lengths, true),
            ("link_masses", &self.link_masses, true),
            ("com_offsets", &self.com_offsets, false),
            ("link_inertias", &self.link_inertias, true),
            ("armature", &self.armature, false),
            ("damping", &self.damping, false),
            ("torque_limits", &self.torque_limits, true),
        ];
        for (name, values, strictly_positive) in groups {
            for (i, &v) in values.iter().enumerate() {
                let bad = !v.is_finite() || v < 0.0 || (strictly_positive && v == 0.0);
                if bad {
                    let need = if strictly_positive {
                        "positive"
                    } else {
                        "non-negative"
                    };
                    return Err(Error::config(
                        format!("arm.{name}[{i}]"),
                        format!("must be {need} and finite, got {v}"),
                    ));
                }
            }
        }
        for i in 0..DOF {
            if self.com_offsets[i] > self.link_lengths[i] {
                return Err(Error::config(
                    format!("arm.com_offsets[{i}]"),
                    format!(
                        "centre of mass {} m lies beyond the link's length {} m",
                        self.com_offsets[i], self.link_lengths[i]
                    ),
                ));
            }
        }
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return Err(Error::config(
                "arm.dt",
                format!("must be positive and finite, got {}", self.dt),
            ));
        }
        if self.substeps == 0 {
            return Err(Error::config("arm.substeps", "must be at least 1"));
        }
        Ok(())
    }
}

/// Which actuation matrix P_e the arm has: the paper's switchable dynamics.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum Variant {
    /// P = I.
    #[default]
    E1,
    /// P = diag(-1, -1, 1): actuators 1 and 2 reversed (the seed's switch).
    E2,
    /// P = diag(1, -1, -1).
    E3,
    /// P = diag(-1, 1, -1).
    E4,
}

impl Variant {
    /// All variants in order.
    pub const ALL: [Variant; 4] = [Variant::E1, Variant::E2, Variant::E3, Variant::E4];

    /// The signs on the diagonal of P_e.
    pub fn signs(self) -> [f64; DOF] {
        match self {
            Variant::E1 => [1.0, 1.0, 1.0],
            Variant::E2 => [-1.0, -1.0, 1.0],
            Variant::E3 => [1.0, -1.0, -1.0],
            Variant::E4 => [-1.0, 1.0, -1.0],
        }
    }

    /// The actuation matrix P_e (rows).
    pub fn actuation(self) -> [[f64; DOF]; DOF] {
        let s = self.signs();
        std::array::from_fn(|i| std::array::from_fn(|j| if i == j { s[i] } else { 0.0 }))
    }

    /// The short name (`e1` .. `e4`).
    pub fn name(self) -> &'static str {
        match self {
            Variant::E1 => "e1",
            Variant::E2 => "e2",
            Variant::E3 => "e3",
            Variant::E4 => "e4",
        }
    }
}

impl fmt::Display for Variant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Variant {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        Variant::ALL
            .into_iter()
            .find(|v| v.name().eq_ignore_ascii_case(s.trim()))
            .ok_or_else(|| {
                Error::config(
                    "variant",
                    format!("unknown variant `{s}` (expected e1, e2, e3 or e4)"),
                )
            })
    }
}

/// Everything that defines one arm environment: base parameters, variant and overrides.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ArmConfig {
    /// Base physical parameters.
    pub params: ArmParams,
    /// Actuation variant.
    pub variant: Variant,
    /// Point mass (kg) carried at the end effector; folded into link 3.
    pub payload_mass: f64,
    /// Multiplier on every joint's damping.
    pub damping_scale: f64,
    /// Nominal initial joint angles (rad); the arm starts at rest.
    pub initial_q: [f64; DOF],
    /// Half-width (rad) of the uniform noise added to `initial_q` on reset.
    pub initial_q_noise: f64,
    /// Actuator noise: Gaussian torque noise drawn once per control period, with standard
    /// deviation `tau_max (floor + gain |u|)` per actuator (see [`ActuatorNoise`]).
    pub actuator_noise: ActuatorNoise,
}

/// Signal-dependent actuator noise (Harris and Wolpert 1998): each actuator's torque gets
/// Gaussian noise with standard deviation `tau_max (floor + gain |u|)`, held over the control
/// period. Through M(q)^-1 this makes the transition noise of the joint rates heteroskedastic
/// and correlated across joints, the noise model the seed paper assumes
/// (y = f_e(x) + n_e(x), n_e(x) ~ N(0, Sigma_e(x))). Both zero gives the deterministic arm.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ActuatorNoise {
    /// Noise at zero action, as a fraction of the torque limit.
    pub floor: f64,
    /// Noise growth per unit |u|, as a fraction of the torque limit.
    pub gain: f64,
}

impl ActuatorNoise {
    /// No noise: the deterministic arm (the default).
    pub const NONE: Self = Self {
        floor: 0.0,
        gain: 0.0,
    };

    /// A motor-like level: 2% of the torque limit at rest, growing by 10% of it per unit |u|.
    pub const MOTOR: Self = Self {
        floor: 0.02,
        gain: 0.1,
    };

    /// Whether any noise is drawn.
    pub fn is_active(&self) -> bool {
        self.floor > 0.0 || self.gain > 0.0
    }
}

impl Default for ArmConfig {
    fn default() -> Self {
        Self {
            params: ArmParams::default(),
            variant: Variant::E1,
            payload_mass: 0.0,
            damping_scale: 1.0,
            initial_q: [0.0, 0.8, 0.8],
            initial_q_noise: 0.05,
            actuator_noise: ActuatorNoise::NONE,
        }
    }
}

impl ArmConfig {
    /// Validates parameters and overrides.
    pub fn validate(&self) -> Result<()> {
        self.params.validate()?;
        for (field, v) in [
            ("arm.payload_mass", self.payload_mass),
            ("arm.damping_scale", self.damping_scale),
            ("arm.initial_q_noise", self.initial_q_noise),
            ("arm.actuator_noise.floor", self.actuator_noise.floor),
            ("arm.actuator_noise.gain", self.actuator_noise.gain),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::config(
                    field,
                    format!("must be non-negative and finite, got {v}"),
                ));
            }
        }
        if let Some(i) = self.initial_q.iter().position(|v| !v.is_finite()) {
            return Err(Error::config(
                format!("arm.initial_q[{i}]"),
                "must be finite",
            ));
        }
        Ok(())
    }

    /// The parameters the simulator uses: the payload folded into link 3 (mass, centre of mass
    /// and inertia about the new centre by the parallel-axis theorem) and damping scaled.
    pub fn effective_params(&self) -> ArmParams {
        let mut p = self.params.clone();
        let mp = self.payload_mass;
        if mp > 0.0 {
            let (m3, r3, l3) = (p.link_masses[2], p.com_offsets[2], p.link_lengths[2]);
            let m = m3 + mp;
            let r = (m3 * r3 + mp * l3) / m;
            p.link_inertias[2] += m3 * (r3 - r).powi(2) + mp * (l3 - r).powi(2);
            p.link_masses[2] = m;
            p.com_offsets[2] = r;
        }
        for b in &mut p.damping {
            *b *= self.damping_scale;
        }
        p
    }
}
