//! A small timing harness for `mneme bench`: repeated samples, medians and percentiles.
//!
//! Benchmarks live here and in the CLI, never in timed unit tests; this machine is shared and
//! noisy, so we report medians and ratios measured in one run.

use std::time::Instant;

use serde::Serialize;

/// Summary of repeated timings of one operation, in milliseconds.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Timing {
    /// Median over samples.
    pub median: f64,
    /// 95th percentile over samples.
    pub p95: f64,
    /// Fastest sample.
    pub min: f64,
    /// Number of samples.
    pub samples: usize,
}

impl Timing {
    /// Summarises sample durations given in milliseconds.
    ///
    /// ```
    /// let t = mneme::bench::Timing::from_samples(vec![3.0, 1.0, 2.0, 10.0]);
    /// assert_eq!(t.min, 1.0);
    /// assert_eq!(t.median, 2.5);
    /// assert_eq!(t.samples, 4);
    /// ```
    pub fn from_samples(mut ms: Vec<f64>) -> Self {
        ms.sort_by(f64::total_cmp);
        let n = ms.len();
        if n == 0 {
            return Self {
                median: f64::NAN,
                p95: f64::NAN,
                min: f64::NAN,
                samples: 0,
            };
        }
        let median = if n % 2 == 1 {
            ms[n / 2]
        } else {
            0.5 * (ms[n / 2 - 1] + ms[n / 2])
        };
        let p95 = ms[((0.95 * n as f64).ceil() as usize).clamp(1, n) - 1];
        Self {
            median,
            p95,
            min: ms[0],
            samples: n,
        }
    }
}

/// Runs `f` `warmup` times untimed, then `samples` times timed, and summarises the samples.
///
/// ```
/// let mut x = 0u64;
/// let t = mneme::bench::time(1, 5, || x = x.wrapping_add(1));
/// assert_eq!(t.samples, 5);
/// assert_eq!(x, 6);
/// ```
pub fn time(warmup: usize, samples: usize, mut f: impl FnMut()) -> Timing {
    for _ in 0..warmup {
        f();
    }
    let ms = (0..samples)
        .map(|_| {
            let start = Instant::now();
            f();
            start.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    Timing::from_samples(ms)
}
