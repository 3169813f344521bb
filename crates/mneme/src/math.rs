//! Scalar kernels (the network's activations, fast exp/ln, sines and cosines, normal draws),
//! written so that loops over them vectorise; shared by the models and the environments.

/// Numerically safe softplus `ln(1 + e^x)`.
#[inline(always)]
pub(crate) fn softplus(x: f32) -> f32 {
    x.max(0.0) + ln_f32(1.0 + exp_f32(-x.abs()))
}

/// Natural logarithm of a positive normal f32 without a libm call (Cephes `logf`: exponent split,
/// mantissa in `[sqrt(1/2), sqrt(2))`, degree-9 polynomial; relative error below 2e-7), with
/// explicit fused multiply-adds (see [`exp_f32`]).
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
    let poly = C[1..].iter().fold(C[0], |p, &c| p.mul_add(m, c));
    let y = e.mul_add(-2.121_944_4e-4, (poly * m).mul_add(z, -0.5 * z));
    e.mul_add(0.693_359_4, m + y)
}

/// `e^x` in f32 without a libm call, so loops over activations vectorise: Cody-Waite range
/// reduction `x = k ln2 + r`, a degree-5 polynomial on `|r| <= ln2 / 2` (a near-minimax
/// relative-error fit by Lawson iterations: 7.5e-8 before f32 rounding, 2.0e-7 after, measured
/// over `[-87, 88]`; the degree-6 Taylor polynomial it replaces had 2.3e-7 with one FMA more),
/// and `2^k` built from the exponent bits. Inputs are clamped to `[-87, 88]`, where `e^x` is a
/// normal f32.
///
/// Written with explicit fused multiply-adds: Rust never contracts `a * b + c`, and the FMA form
/// halves the instructions (the SiLU of a 125 x 64 block went from 3.2 to 2.1 us with AVX-512).
#[inline(always)]
pub(crate) fn exp_f32(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    // 1.5 * 2^23: adding it rounds to an integer held in the low mantissa bits, which gives k
    // as an integer by a bit cast (a float-to-int `as` cast is saturating and does not vectorise).
    const MAGIC: f32 = 12_582_912.0;
    // Coefficients of r^5 .. r^0 (Horner).
    const C: [f32; 6] = [
        8.297_65e-3,
        4.191_538e-2,
        1.666_757_5e-1,
        4.999_889_5e-1,
        9.999_997e-1,
        1.000_000_1,
    ];
    #[allow(clippy::manual_clamp)] // plain max/min: maps to vmaxps/vminps in vectorised loops
    let x = x.max(-87.0).min(88.0);
    let t = x.mul_add(LOG2E, MAGIC);
    let k = t - MAGIC;
    let ki = t.to_bits().wrapping_sub(MAGIC.to_bits());
    let r = k.mul_add(-LN2_LO, k.mul_add(-LN2_HI, x));
    let p = C[1..].iter().fold(C[0], |p, &c| p.mul_add(r, c));
    f32::from_bits(ki.wrapping_add(127) << 23) * p
}

/// Logistic sigmoid.
#[inline(always)]
pub(crate) fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp_f32(-x))
}

/// SiLU `x sigmoid(x)`, as `x / (1 + e^-x)` with one division (a division-free reciprocal, by
/// Newton steps from a bit-trick estimate, was measured 1.4x slower than `vdivps` here).
#[inline(always)]
pub(crate) fn silu(x: f32) -> f32 {
    x / (1.0 + exp_f32(-x))
}

/// `(sin, cos)` of the angle `2 pi t / 2^24` for `t < 2^24`, without a libm call: the nearest
/// quarter turn is split off exactly in integers, then [`sin_cos_quadrant`], so that loops over
/// it vectorise.
#[inline(always)]
pub(crate) fn sin_cos_turns(t: u32) -> (f32, f32) {
    // Quarter turns q (0..=4; 4 is a full turn, which the signs treat as 0).
    let q = (t + (1 << 21)) >> 22;
    let f = (t as i32) - ((q << 22) as i32);
    sin_cos_quadrant(f as f32 * (std::f32::consts::TAU / 16_777_216.0), q)
}

/// Largest `|x|` that [`sin_cos`] reduces itself; beyond it (and for non-finite `x`) it calls libm.
pub(crate) const SIN_COS_FAST_MAX: f32 = 65_536.0;

/// `(sin x, cos x)` in f32 with an absolute error below 2e-7 (libm's `sin_cos` is correctly
/// rounded to about 6e-8): the nearest multiple `q pi/2` is split off by Cody-Waite reduction
/// with a three-part pi/2 and fused multiply-adds (exact to well below the f32 rounding for
/// `|x| <=` [`SIN_COS_FAST_MAX`]), then [`sin_cos_quadrant`]. Branch-free up to the libm
/// fallback for larger or non-finite `x`, so that the compiler vectorises loops over it when the
/// fallback is taken out of the loop, as [`sin_cos_lanes`] does.
#[inline(always)]
pub(crate) fn sin_cos(x: f32) -> (f32, f32) {
    if x.abs() <= SIN_COS_FAST_MAX {
        sin_cos_reduced(x)
    } else {
        x.sin_cos()
    }
}

/// [`sin_cos`] of 16 values at a time: the reduction and polynomials as one vectorised pass,
/// then libm for the rare lanes out of range.
#[inline(always)]
pub(crate) fn sin_cos_lanes(x: &[f32; 16], sin: &mut [f32; 16], cos: &mut [f32; 16]) {
    for i in 0..16 {
        (sin[i], cos[i]) = sin_cos_reduced(x[i]);
    }
    if !x.iter().all(|v| v.abs() <= SIN_COS_FAST_MAX) {
        for i in 0..16 {
            (sin[i], cos[i]) = sin_cos(x[i]);
        }
    }
}

/// The reduction of [`sin_cos`] without its range check (wrong beyond [`SIN_COS_FAST_MAX`]).
#[inline(always)]
fn sin_cos_reduced(x: f32) -> (f32, f32) {
    // pi/2 = PIO2_1 + PIO2_2 + PIO2_3 (each part exact in f32, about 72 bits together).
    const PIO2_1: f32 = 1.570_796_4;
    const PIO2_2: f32 = -4.371_139e-8;
    const PIO2_3: f32 = -1.715_124_5e-15;
    // See exp_f32: adding 1.5 * 2^23 rounds to an integer held in the low mantissa bits.
    const MAGIC: f32 = 12_582_912.0;
    let t = x.mul_add(std::f32::consts::FRAC_2_PI, MAGIC);
    let k = t - MAGIC;
    let q = t.to_bits().wrapping_sub(MAGIC.to_bits());
    let r = (-k).mul_add(PIO2_3, (-k).mul_add(PIO2_2, (-k).mul_add(PIO2_1, x)));
    sin_cos_quadrant(r, q)
}

/// `(sin, cos)` of `q pi/2 + x` for `|x| <= pi/4` (a little beyond is fine) and any `q` (only
/// `q mod 4` matters): odd/even Taylor polynomials of degree 9/8 in `x` (absolute error below
/// 1e-7, the f32 rounding), then the quadrant's swap and signs as selects.
#[inline(always)]
fn sin_cos_quadrant(x: f32, q: u32) -> (f32, f32) {
    let x2 = x * x;
    let sin_p = [1.0 / 362_880.0, -1.0 / 5040.0, 1.0 / 120.0, -1.0 / 6.0, 1.0]
        .iter()
        .fold(0.0f32, |p, &c| p.mul_add(x2, c));
    let s = x * sin_p;
    let c = [1.0 / 40_320.0, -1.0 / 720.0, 1.0 / 24.0, -0.5, 1.0]
        .iter()
        .fold(0.0f32, |p, &c| p.mul_add(x2, c));
    let (s, c) = if q & 1 == 1 { (c, s) } else { (s, c) };
    // sin(q pi/2 + x) is negative-signed for q = 2, 3 (mod 4); cos(q pi/2 + x) for q = 1, 2.
    let sin = f32::from_bits(s.to_bits() ^ ((q & 2) << 30));
    let cos = f32::from_bits(c.to_bits() ^ ((q.wrapping_add(1) & 2) << 30));
    (sin, cos)
}

/// SplitMix64 (Steele, Lea and Flood 2014; the generator that seeds the xoshiro family, and one
/// that passes BigCrush) as a bulk source of random bits: output i of a stream is a 64-bit
/// finaliser of `seed + i * gamma`, so a block of outputs is one branch-free pass that
/// vectorises. ChaCha8, drawn 32 words at a time, took 0.36 ms of a 13 ms control step for the
/// rollout's normals.
#[derive(Clone, Debug)]
pub(crate) struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// The stream seeded with `seed`.
    pub(crate) fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    /// The next 16 outputs, low halves in `out[..16]` and high halves in `out[16..]`.
    #[inline(always)]
    pub(crate) fn fill(&mut self, out: &mut [u32; 32]) {
        const GAMMA: u64 = 0x9e37_79b9_7f4a_7c15;
        for i in 0..16 {
            let mut z = self.state.wrapping_add((i as u64 + 1).wrapping_mul(GAMMA));
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            z ^= z >> 31;
            out[i] = z as u32;
            out[i + 16] = (z >> 32) as u32;
        }
        self.state = self.state.wrapping_add(16u64.wrapping_mul(GAMMA));
    }
}

/// Fills `out` with independent standard normal samples from `bits`.
///
/// The Box-Muller transform of pairs of uniforms, 16 pairs at a time from one block of 16 random
/// u64, with [`ln_f32`] and [`sin_cos_turns`] so that it vectorises: about 10x faster than
/// rand_distr's ziggurat drawn one at a time (which cost a fifth of a world-model rollout
/// step). The radius uses a 23-bit uniform in (0, 1) (odd multiples of 2^-24) from the low half
/// of an output, so samples are bounded by sqrt(48 ln 2) = 5.77 (probability 8e-9 beyond); the
/// angle is a 24-bit uniform from the high half. Deterministic for a given stream state; it
/// consumes 16 outputs per 32 samples (a partial last block still consumes a whole one).
/// Inlined, so that it runs in the AVX-512 instantiation of the rollout step (16 pairs: one
/// 16-lane vector per quantity).
#[inline(always)]
pub(crate) fn fill_standard_normals(bits: &mut SplitMix64, out: &mut [f32]) {
    const PAIRS: usize = 16;
    let mut words = [0u32; 2 * PAIRS];
    let mut z = [0.0f32; 2 * PAIRS];
    for chunk in out.chunks_mut(2 * PAIRS) {
        bits.fill(&mut words);
        let (radius, angle) = words.split_at(PAIRS);
        let (zc, zs) = z.split_at_mut(PAIRS);
        for i in 0..PAIRS {
            let u = ((radius[i] >> 9) as i32 as f32 + 0.5) * (1.0 / 8_388_608.0);
            let r = (-2.0 * ln_f32(u)).sqrt();
            let (s, c) = sin_cos_turns(angle[i] >> 8);
            zc[i] = r * c;
            zs[i] = r * s;
        }
        chunk.copy_from_slice(&z[..chunk.len()]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against the f64 formula over the whole useful range (beyond it the result is 0 or x to
    /// f32 rounding): within 1e-6 relative, or 1e-30 absolute where it underflows.
    #[test]
    fn silu_matches_the_exact_function() {
        let mut worst = 0.0f64;
        for i in 0..=400_000 {
            let x = -100.0 + 200.0 * i as f32 / 400_000.0;
            let want = f64::from(x) / (1.0 + (-f64::from(x)).exp());
            let got = f64::from(silu(x));
            worst = worst.max((got - want).abs() / want.abs().max(1e-30));
        }
        assert!(worst < 1e-6, "worst relative error {worst:e}");
        assert_eq!(silu(0.0), 0.0);
        assert!(silu(f32::NAN).is_nan());
    }

    /// Every 97th of the 2^24 angles (all quadrant boundaries included) against f64 libm.
    #[test]
    fn sin_cos_turns_matches_libm() {
        let mut worst = 0.0f64;
        let ts = (0..1u32 << 24)
            .step_by(97)
            .chain((0..=4).map(|q| (q << 22).min((1 << 24) - 1)));
        for t in ts {
            let angle = std::f64::consts::TAU * f64::from(t) / 16_777_216.0;
            let (s, c) = sin_cos_turns(t);
            worst = worst
                .max((f64::from(s) - angle.sin()).abs())
                .max((f64::from(c) - angle.cos()).abs());
        }
        assert!(worst < 2e-7, "worst absolute error {worst:e}");
    }

    /// Dense around the quadrant boundaries near 0 and spread over the fast range, against f64
    /// libm; beyond it and for non-finite inputs, libm's own f32 results.
    #[test]
    fn sin_cos_matches_libm() {
        let mut worst = 0.0f64;
        let near: Vec<f32> = (-200_000..=200_000).map(|i| i as f32 * 5e-5).collect();
        let wide = (0..=200_000).map(|i| (i as f32 / 200_000.0 - 0.5) * 2.0 * SIN_COS_FAST_MAX);
        let quadrants = (-8..=8).map(|q| q as f32 * std::f32::consts::FRAC_PI_2);
        for x in near.iter().copied().chain(wide).chain(quadrants) {
            let (s, c) = sin_cos(x);
            let (ws, wc) = f64::from(x).sin_cos();
            worst = worst
                .max((f64::from(s) - ws).abs())
                .max((f64::from(c) - wc).abs());
        }
        assert!(worst < 2e-7, "worst absolute error {worst:e}");
        for x in [1e5f32, -3e7, 1e30, f32::MAX] {
            assert_eq!(sin_cos(x), x.sin_cos(), "{x}");
        }
        for x in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            let (s, c) = sin_cos(x);
            assert!(s.is_nan() && c.is_nan(), "{x}");
        }
        // The lanes agree with the scalar function, with and without a lane out of range.
        for chunk in near.chunks_exact(16).step_by(997) {
            let mut x: [f32; 16] = std::array::from_fn(|i| chunk[i]);
            for fallback in [false, true] {
                if fallback {
                    x[7] = 1e9;
                }
                let (mut s, mut c) = ([0.0; 16], [0.0; 16]);
                sin_cos_lanes(&x, &mut s, &mut c);
                for i in 0..16 {
                    assert_eq!((s[i], c[i]), sin_cos(x[i]));
                }
            }
        }
    }

    /// The reference outputs of SplitMix64 for seed 1234567 (Vigna's `splitmix64.c`), and the
    /// stream continuing across blocks.
    #[test]
    fn splitmix64_matches_the_reference() {
        let want: [u64; 5] = [
            6_457_827_717_110_365_317,
            3_203_168_211_198_807_973,
            9_817_491_932_198_370_423,
            4_593_380_528_125_082_431,
            16_408_922_859_458_223_821,
        ];
        let mut bits = SplitMix64::new(1_234_567);
        let mut out = [0u32; 32];
        bits.fill(&mut out);
        for (i, &w) in want.iter().enumerate() {
            assert_eq!(
                u64::from(out[i]) | u64::from(out[i + 16]) << 32,
                w,
                "output {i}"
            );
        }
        let mut next = [0u32; 32];
        bits.fill(&mut next);
        let mut skip =
            SplitMix64::new(1_234_567u64.wrapping_add(0x9e37_79b9_7f4a_7c15u64.wrapping_mul(16)));
        let mut again = [0u32; 32];
        skip.fill(&mut again);
        assert_eq!(next, again);
    }

    /// One million samples: mean, variance, skewness and kurtosis within 5 standard errors of
    /// 0, 1, 0 and 3 (standard errors 1e-3, 1.4e-3, 2.4e-3, 4.9e-3), lag-1 correlation of the
    /// stream (it interleaves the two outputs of each pair in blocks) within 5e-3, and the
    /// Kolmogorov-Smirnov distance to the normal CDF below 1.63 / sqrt(n) (the 1% critical value).
    #[test]
    fn fill_standard_normals_is_standard_normal() {
        use statrs::distribution::{ContinuousCDF, Normal};

        let n = 1_000_000;
        let mut z = vec![0.0f32; n];
        fill_standard_normals(&mut SplitMix64::new(11), &mut z);
        let x: Vec<f64> = z.iter().map(|&v| f64::from(v)).collect();
        let moment = |k: i32| x.iter().map(|v| v.powi(k)).sum::<f64>() / n as f64;
        let (m1, m2, m3, m4) = (moment(1), moment(2), moment(3), moment(4));
        assert!(m1.abs() < 5e-3, "mean {m1}");
        assert!((m2 - 1.0).abs() < 7e-3, "variance {m2}");
        assert!(m3.abs() < 1.2e-2, "skewness {m3}");
        assert!((m4 - 3.0).abs() < 2.5e-2, "kurtosis {m4}");
        for lag in [1, 16] {
            let r = x.windows(lag + 1).map(|w| w[0] * w[lag]).sum::<f64>() / n as f64;
            assert!(r.abs() < 5e-3, "lag-{lag} correlation {r}");
        }
        let mut sorted = x.clone();
        sorted.sort_by(f64::total_cmp);
        let normal = Normal::standard();
        let ks = sorted
            .iter()
            .enumerate()
            .map(|(i, &v)| {
                let f = normal.cdf(v);
                (f - i as f64 / n as f64)
                    .abs()
                    .max(((i + 1) as f64 / n as f64 - f).abs())
            })
            .fold(0.0, f64::max);
        assert!(ks < 1.63 / (n as f64).sqrt(), "KS distance {ks}");
        // Same seed, same samples, also when drawn in pieces of whole blocks.
        let mut again = vec![0.0f32; n];
        let mut bits = SplitMix64::new(11);
        for piece in again.chunks_mut(320) {
            fill_standard_normals(&mut bits, piece);
        }
        assert_eq!(z, again);
    }
}
