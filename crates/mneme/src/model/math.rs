//! Scalar functions of the network, written so that loops over them vectorise.

use super::config::Activation;

/// Numerically safe softplus `ln(1 + e^x)`.
#[inline(always)]
pub(crate) fn softplus(x: f32) -> f32 {
    x.max(0.0) + ln_f32(1.0 + exp_f32(-x.abs()))
}

/// Natural logarithm of a positive normal f32 without a libm call (Cephes `logf`: exponent split,
/// mantissa in `[sqrt(1/2), sqrt(2))`, degree-9 polynomial; relative error below 2e-7).
#[inline(always)]
pub(crate) fn ln_f32(x: f32) -> f32 {
    const C: [f32; 9] = [
        7.037_683_6e-2,
        -1.151_461e-1,
        1.167_699_9e-1,
        -1.242_014_1e-1,
        1.424_932_3e-1,
        -1.666_805_8e-1,
        2.000_071_4e-1,
        -2.499_999_4e-1,
        3.333_333e-1,
    ];
    let bits = x.to_bits();
    let e = ((bits >> 23) & 0xff) as i32 - 126;
    let m = f32::from_bits((bits & 0x007f_ffff) | 0x3f00_0000);
    let small = m < std::f32::consts::FRAC_1_SQRT_2;
    let e = (if small { e - 1 } else { e }) as f32;
    let m = if small { m + m - 1.0 } else { m - 1.0 };
    let z = m * m;
    let mut poly = C[0];
    for c in &C[1..] {
        poly = poly * m + c;
    }
    let y = poly * m * z - 2.121_944_4e-4 * e - 0.5 * z;
    m + y + 0.693_359_4 * e
}

/// `e^x` in f32 without a libm call, so loops over activations vectorise: Cody-Waite range
/// reduction `x = k ln2 + r`, a degree-6 Taylor polynomial on `|r| <= ln2 / 2` (relative error
/// below 2e-7, about the f32 rounding), and `2^k` built from the exponent bits. Inputs are
/// clamped to `[-87, 88]`, where `e^x` is a normal f32.
#[inline(always)]
pub(crate) fn exp_f32(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    // 1.5 * 2^23: adding it rounds to an integer held in the low mantissa bits, which gives k
    // as an integer by a bit cast (a float-to-int `as` cast is saturating and does not vectorise).
    const MAGIC: f32 = 12_582_912.0;
    #[allow(clippy::manual_clamp)] // plain max/min: maps to vmaxps/vminps in vectorised loops
    let x = x.max(-87.0).min(88.0);
    let t = x * LOG2E + MAGIC;
    let k = t - MAGIC;
    let ki = t.to_bits().wrapping_sub(MAGIC.to_bits());
    let r = x - k * LN2_HI - k * LN2_LO;
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
    f32::from_bits(ki.wrapping_add(127) << 23) * p
}

/// Logistic sigmoid.
#[inline(always)]
pub(crate) fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp_f32(-x))
}

impl Activation {
    pub(crate) fn apply(self, x: f32) -> f32 {
        match self {
            Activation::Silu => x * sigmoid(x),
            Activation::Tanh => x.tanh(),
            Activation::Relu => x.max(0.0),
        }
    }

    /// Derivative with respect to the pre-activation `x`.
    pub(crate) fn derivative(self, x: f32) -> f32 {
        match self {
            Activation::Silu => {
                let s = sigmoid(x);
                s * (1.0 + x * (1.0 - s))
            }
            Activation::Tanh => {
                let t = x.tanh();
                1.0 - t * t
            }
            Activation::Relu => {
                if x > 0.0 {
                    1.0
                } else {
                    0.0
                }
            }
        }
    }
}
