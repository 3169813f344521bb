//! Run-time dispatch of the hot kernels on the CPU's vector instruction sets.
//!
//! A crate that depends on mneme is built for its target's baseline (plain x86-64: SSE2, no
//! FMA) unless it asks for more, so the network's training and inference and the rollout are
//! written once, in safe portable code that auto-vectorises, and `dispatch` runs them compiled
//! for the widest [`Level`] this CPU has: AVX-512, else AVX2 with FMA, else as built. Only code
//! inlined into `Kernel::run` (`#[inline(always)]` all the way down) is compiled for the
//! chosen level; anything it calls out of line runs as built (matrixmultiply and faer dispatch
//! on their own).
//!
//! Every level does the same IEEE operations per element in the same order: vector width does
//! not change a lane's arithmetic, the compiler does not reassociate floating-point sums, and
//! fused multiply-adds are written as `mul_add`, which is one rounding at every level (an FMA
//! instruction where the level has one, a call to the correctly rounded `fmaf` where it does
//! not). So the levels give bitwise the same results, and a seed gives the same run on any CPU;
//! the as-built level is only slow where FMA is missing.
//!
//! The environment variable `MNEME_KERNEL` (`avx512`, `avx2` or `baseline`) caps the level, for
//! measuring one against another; a level above what the CPU has is never used.

use std::sync::OnceLock;

/// A vector instruction set the hot kernels can run compiled for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Level {
    /// As built: the compile-time target's features (plain x86-64, SSE2, unless `RUSTFLAGS`
    /// asks for more; NEON on aarch64).
    Baseline,
    /// x86-64 AVX2 with FMA (8 f32 lanes, 16 registers).
    Avx2,
    /// x86-64 AVX-512 F/VL/BW/DQ (16 f32 lanes, 32 registers).
    Avx512,
}

impl Level {
    /// Every level, lowest first.
    pub const ALL: [Level; 3] = [Level::Baseline, Level::Avx2, Level::Avx512];

    /// The level's name, as `MNEME_KERNEL` spells it.
    pub fn name(self) -> &'static str {
        match self {
            Level::Baseline => "baseline",
            Level::Avx2 => "avx2",
            Level::Avx512 => "avx512",
        }
    }

    /// Whether this CPU can run code compiled for the level.
    pub fn supported(self) -> bool {
        match self {
            Level::Baseline => true,
            #[cfg(target_arch = "x86_64")]
            Level::Avx2 => {
                std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
            }
            #[cfg(target_arch = "x86_64")]
            Level::Avx512 => {
                Level::Avx2.supported()
                    && std::is_x86_feature_detected!("avx512f")
                    && std::is_x86_feature_detected!("avx512vl")
                    && std::is_x86_feature_detected!("avx512bw")
                    && std::is_x86_feature_detected!("avx512dq")
            }
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// The level named `name` (see [`Self::name`]), if any.
    pub fn from_name(name: &str) -> Option<Level> {
        Level::ALL.into_iter().find(|l| l.name() == name)
    }
}

/// The level `dispatch` runs the kernels at: the highest this CPU supports, capped by
/// `MNEME_KERNEL` where that names a level (an unknown name is logged and ignored). Detected
/// once per process.
pub fn level() -> Level {
    static LEVEL: OnceLock<Level> = OnceLock::new();
    *LEVEL.get_or_init(|| {
        let best = Level::ALL
            .into_iter()
            .rev()
            .find(|l| l.supported())
            .unwrap_or(Level::Baseline);
        match std::env::var("MNEME_KERNEL") {
            Ok(name) => match Level::from_name(name.trim()) {
                Some(cap) => best.min(cap),
                None => {
                    tracing::warn!(
                        "MNEME_KERNEL={name:?} names no kernel level (avx512, avx2, baseline); using {}",
                        best.name()
                    );
                    best
                }
            },
            Err(_) => best,
        }
    })
}

/// Code that `dispatch` runs compiled for a [`Level`].
pub(crate) trait Kernel {
    /// What the kernel returns.
    type Output;
    /// Runs the kernel; `WIDE`: compiled for AVX-512 (16-lane registers, 32 of them), so that a
    /// kernel can choose its register blocks by it.
    fn run<const WIDE: bool>(self) -> Self::Output;
}

/// A closure as a [`Kernel`] that does not depend on the vector width: see `vectorized`.
struct Closure<F>(F);

impl<R, F: FnOnce() -> R> Kernel for Closure<F> {
    type Output = R;

    #[inline(always)]
    fn run<const WIDE: bool>(self) -> R {
        (self.0)()
    }
}

/// Runs `f` compiled for [`level`]; `f` should be an `#[inline(always)]` closure over code that
/// is `#[inline(always)]` too (see the module docs).
#[inline(always)]
pub(crate) fn vectorized<R>(f: impl FnOnce() -> R) -> R {
    dispatch(Closure(f))
}

/// Runs `kernel` compiled for [`level`].
#[inline(always)]
pub(crate) fn dispatch<K: Kernel>(kernel: K) -> K::Output {
    dispatch_at(level(), kernel)
}

/// Runs `kernel` compiled for `level`, or as built where this CPU does not support `level`.
#[inline(always)]
pub(crate) fn dispatch_at<K: Kernel>(level: Level, kernel: K) -> K::Output {
    #[cfg(target_arch = "x86_64")]
    match level {
        Level::Avx512 if Level::Avx512.supported() => {
            #[allow(unsafe_code)]
            // SAFETY: `run_avx512` only enables target features, and `supported` just checked
            // that this CPU has every one of them; the kernel itself is safe code.
            return unsafe { run_avx512(kernel) };
        }
        Level::Avx2 if Level::Avx2.supported() => {
            #[allow(unsafe_code)]
            // SAFETY: as above, for `run_avx2`'s features.
            return unsafe { run_avx2(kernel) };
        }
        _ => {}
    }
    kernel.run::<false>()
}

/// `Kernel::run` compiled with AVX-512 (and the AVX2 and FMA it extends) enabled.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,avx512f,avx512vl,avx512bw,avx512dq")]
fn run_avx512<K: Kernel>(kernel: K) -> K::Output {
    kernel.run::<true>()
}

/// `Kernel::run` compiled with AVX2 and FMA enabled.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn run_avx2<K: Kernel>(kernel: K) -> K::Output {
    kernel.run::<false>()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_are_ordered_named_and_the_detected_one_is_supported() {
        assert!(Level::Baseline < Level::Avx2 && Level::Avx2 < Level::Avx512);
        for l in Level::ALL {
            assert_eq!(Level::from_name(l.name()), Some(l));
        }
        assert_eq!(Level::from_name("sse9"), None);
        assert!(Level::Baseline.supported());
        assert!(level().supported());
        if Level::Avx512.supported() {
            assert!(Level::Avx2.supported(), "AVX-512 implies the AVX2 level");
        }
    }

    /// A closure with fused multiply-adds gives the same bits at every level, supported or not
    /// (an unsupported one runs as built).
    #[test]
    fn every_level_gives_the_same_bits() {
        let x: Vec<f32> = (0..1000).map(|i| (i as f32 * 0.37).sin() * 3.0).collect();
        let run = |l: Level| {
            dispatch_at(
                l,
                Closure(
                    #[inline(always)]
                    || {
                        x.iter()
                            .map(|&v| v.mul_add(1.0 / (1.0 + (-v).exp()), 0.25 * v))
                            .collect::<Vec<f32>>()
                    },
                ),
            )
        };
        let base = run(Level::Baseline);
        for l in [Level::Avx2, Level::Avx512] {
            assert_eq!(run(l), base, "{}", l.name());
        }
    }
}
