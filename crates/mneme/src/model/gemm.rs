//! The audited unsafe code of the network's f32 GEMM: the wrapper around matrixmultiply (which
//! picks its own kernel for the CPU at run time) and the GEMM rate probes.
//!
//! matrixmultiply vs faer, measured on this machine, single core, f32, row-major operands at the
//! network's shapes (`m x k x n`, GFLOP/s, best of 7, two runs, `target-cpu=x86-64-v3`):
//!
//! | shape           | matrixmultiply 0.3.11 | faer 0.24.4 (`Par::Seq`) |
//! | --------------- | --------------------- | ------------------------ |
//! | 1 x 64 x 64     |   4-6                 |  28-29                   |
//! | 100 x 64 x 64   | 103-105               | 147-157                  |
//! | 1000 x 64 x 64  | 119-123               | 159-161                  |
//! | 10000 x 64 x 64 | 100-113               | 135-158                  |
//! | 1000 x 12 x 64  |  97-100               | 124-130                  |
//! | 1000 x 65 x 27  |  79-85                | 109-118                  |
//!
//! faer is 30-45% faster, and we tried it: but its small-matrix kernel
//! (`nano_gemm_f32::x86::f32::avx::matmul_1_1_7`, nano-gemm 0.2.2) wrote past the end of a
//! row-major 8 x 9 destination built with `MatMut::from_row_major_slice_with_stride_mut`
//! (valgrind: "0 bytes after a block of size 288"), corrupting the heap. A standalone crate
//! reproduces it (8 x 7 x 9, `Accum::Add`, `Par::Seq`, `x86-64-v3`) in dev and release builds,
//! for f32 and for f64 (an invalid `__m256d` write); with the unstrided `from_row_major_slice`
//! constructors the same product ran clean. Until that is fixed upstream we keep
//! matrixmultiply: memory-safe here (checked by the same tests), dependency-free, fast to
//! compile, general strides (transposes and the feature block of `[h, 1]` without copies). GEMM
//! is under half of the forward time (activations and the covariance transform are the rest),
//! so faer's edge would be ~10-15% end to end. matrixmultiply runs on the calling thread only (its
//! `threading` feature is off), so results are bitwise reproducible.

#[cfg(feature = "bench")]
use std::time::Instant;

/// A read-only strided view of a matrix stored in a slice.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Mat<'a> {
    data: &'a [f32],
    rows: usize,
    cols: usize,
    rs: usize,
    cs: usize,
}

/// A mutable strided view of a matrix stored in a slice.
#[derive(Debug)]
pub(crate) struct MatMut<'a> {
    data: &'a mut [f32],
    rows: usize,
    cols: usize,
    rs: usize,
    cs: usize,
}

/// Largest index a `rows x cols` view with strides `rs`, `cs` touches, plus one (0 if empty).
fn extent(rows: usize, cols: usize, rs: usize, cs: usize) -> usize {
    if rows == 0 || cols == 0 {
        0
    } else {
        (rows - 1) * rs + (cols - 1) * cs + 1
    }
}

impl<'a> Mat<'a> {
    /// A row-major `rows x cols` matrix with row stride `rs` (>= cols). Panics if `data` is short.
    pub(crate) fn strided(data: &'a [f32], rows: usize, cols: usize, rs: usize) -> Self {
        assert!(
            extent(rows, cols, rs, 1) <= data.len(),
            "matrix view out of bounds"
        );
        Self {
            data,
            rows,
            cols,
            rs,
            cs: 1,
        }
    }

    /// A dense row-major `rows x cols` matrix.
    pub(crate) fn new(data: &'a [f32], rows: usize, cols: usize) -> Self {
        Self::strided(data, rows, cols, cols)
    }

    /// The transpose (a view, no copy).
    pub(crate) fn t(self) -> Self {
        Self {
            rows: self.cols,
            cols: self.rows,
            rs: self.cs,
            cs: self.rs,
            ..self
        }
    }
}

impl<'a> MatMut<'a> {
    /// A row-major `rows x cols` matrix with row stride `rs` (>= cols). Panics if `data` is short.
    pub(crate) fn strided(data: &'a mut [f32], rows: usize, cols: usize, rs: usize) -> Self {
        assert!(rs >= cols || rows <= 1, "row stride shorter than a row");
        assert!(
            extent(rows, cols, rs, 1) <= data.len(),
            "matrix view out of bounds"
        );
        Self {
            data,
            rows,
            cols,
            rs,
            cs: 1,
        }
    }

    /// A dense row-major `rows x cols` matrix.
    pub(crate) fn new(data: &'a mut [f32], rows: usize, cols: usize) -> Self {
        Self::strided(data, rows, cols, cols)
    }
}

/// `c = alpha * a * b + beta * c`. Panics on mismatched shapes (a programming error, never
/// reachable from user data: every caller sizes its buffers from the network's layout). Inlined,
/// so that its few-row loop is compiled for the caller's [`crate::simd`] level.
#[inline(always)]
pub(crate) fn gemm(alpha: f32, a: Mat<'_>, b: Mat<'_>, beta: f32, c: MatMut<'_>) {
    assert_eq!(a.cols, b.rows, "gemm inner dimensions");
    assert_eq!(a.rows, c.rows, "gemm output rows");
    assert_eq!(b.cols, c.cols, "gemm output columns");
    let (m, k, n) = (a.rows, a.cols, b.cols);
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        for i in 0..m {
            for j in 0..n {
                let x = &mut c.data[i * c.rs + j * c.cs];
                *x = if beta == 0.0 { 0.0 } else { beta * *x };
            }
        }
        return;
    }
    if m <= SMALL_M && b.cs == 1 && c.cs == 1 {
        small_m(alpha, a, b, beta, c);
        return;
    }
    // Strides fit in isize: every view was checked to lie inside a slice, and slices are at most
    // isize::MAX bytes long.
    let s = |x: usize| x as isize;
    #[allow(unsafe_code)]
    // SAFETY: the constructors of `Mat`/`MatMut` checked that every element index
    // `(i, j) -> i * rs + j * cs` of each view lies inside its slice, and the asserts above
    // checked that the shapes agree, so matrixmultiply reads and writes only inside the three
    // slices; `c` is borrowed mutably, so it cannot alias `a` or `b`.
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            alpha,
            a.data.as_ptr(),
            s(a.rs),
            s(a.cs),
            b.data.as_ptr(),
            s(b.rs),
            s(b.cs),
            beta,
            c.data.as_mut_ptr(),
            s(c.rs),
            s(c.cs),
        );
    }
}

/// Up to this many rows, [`gemm`] runs a plain row-times-matrix loop: matrixmultiply packs both
/// operands into freshly allocated buffers on every call, which dominates a batch-1 forward pass.
const SMALL_M: usize = 4;

/// `c = alpha a b + beta c` for few rows of `a`, with `b` and `c` row-contiguous: each output row
/// accumulates `a_il * b_l` (a vectorisable axpy over the row).
#[inline(always)]
fn small_m(alpha: f32, a: Mat<'_>, b: Mat<'_>, beta: f32, c: MatMut<'_>) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    for i in 0..m {
        let row = &mut c.data[i * c.rs..i * c.rs + n];
        if beta == 0.0 {
            row.fill(0.0);
        } else if beta != 1.0 {
            row.iter_mut().for_each(|v| *v *= beta);
        }
        for l in 0..k {
            let s = alpha * a.data[i * a.rs + l * a.cs];
            let brow = &b.data[l * b.rs..l * b.rs + n];
            for (o, v) in row.iter_mut().zip(brow) {
                *o += s * v;
            }
        }
    }
}

#[cfg(feature = "bench")]
/// A set of f32 GEMM shapes `(m, k, n)` timed together on the calling thread with the kernel
/// the network uses (matrixmultiply), operands allocated once: the reference rate the benchmarks
/// compare against, at shapes they choose (a rollout's layer products, or larger ones for the
/// kernel's peak).
#[derive(Clone, Debug)]
pub struct GemmProbe {
    shapes: Vec<(usize, usize, usize)>,
    a: Vec<f32>,
    b: Vec<f32>,
    c: Vec<f32>,
}

#[cfg(feature = "bench")]
impl GemmProbe {
    /// A probe of `shapes`, each run once per [`Self::time_once`].
    pub fn new(shapes: &[(usize, usize, usize)]) -> Self {
        let most = |f: fn(&(usize, usize, usize)) -> usize| shapes.iter().map(f).max().unwrap_or(0);
        let (a_len, b_len, c_len) = (
            most(|s| s.0 * s.1),
            most(|s| s.1 * s.2),
            most(|s| s.0 * s.2),
        );
        Self {
            shapes: shapes.to_vec(),
            a: (0..a_len).map(|i| ((i % 17) as f32 - 8.0) * 0.01).collect(),
            b: (0..b_len).map(|i| ((i % 13) as f32 - 6.0) * 0.01).collect(),
            c: vec![0.0; c_len],
        }
    }

    /// Floating-point operations of one pass over the shapes (`2 m k n` each).
    pub fn flop(&self) -> f64 {
        self.shapes
            .iter()
            .map(|&(m, k, n)| 2.0 * (m * k * n) as f64)
            .sum()
    }

    /// Runs every product once; returns the wall-clock seconds.
    pub fn time_once(&mut self) -> f64 {
        let start = Instant::now();
        for &(m, k, n) in &self.shapes {
            gemm(
                1.0,
                Mat::new(&self.a[..m * k], m, k),
                Mat::new(&self.b[..k * n], k, n),
                0.0,
                MatMut::new(&mut self.c[..m * n], m, n),
            );
        }
        start.elapsed().as_secs_f64()
    }

    /// GFLOP/s from the median of `rounds` timed batches of passes (one untimed batch first),
    /// each batch about 0.02 s long.
    pub fn gflops(&mut self, rounds: usize) -> f64 {
        let reps = ((2.0e8 / self.flop().max(1.0)).ceil() as usize).max(1);
        let mut samples = Vec::with_capacity(rounds);
        for round in 0..=rounds {
            let secs: f64 = (0..reps).map(|_| self.time_once()).sum();
            if round > 0 {
                samples.push(secs / reps as f64);
            }
        }
        samples.sort_by(f64::total_cmp);
        samples
            .get(samples.len() / 2)
            .map_or(0.0, |median| self.flop() / median / 1e9)
    }
}

/// Measures the single-core f32 GEMM peak in GFLOP/s with the kernel the network uses: the best
/// over a tall 64-wide product and two wider square ones (each timed by its median over 7
/// batches), so the benchmarks can report what fraction of this peak the network reaches. Takes
/// about half a second.
#[cfg(feature = "bench")]
pub fn gemm_gflops_1core() -> f64 {
    [(4096, 64, 64), (1024, 128, 128), (256, 256, 256)]
        .into_iter()
        .map(|shape| GemmProbe::new(&[shape]).gflops(7))
        .fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gemm_matches_naive_with_transposes_and_strides() {
        let (m, k, n) = (5, 3, 4);
        let a: Vec<f32> = (0..m * k).map(|i| i as f32 * 0.5 - 2.0).collect();
        let b: Vec<f32> = (0..k * n).map(|i| 1.0 - i as f32 * 0.25).collect();
        // c = a^T^T * b, with a given as its transpose and c written with row stride n + 2.
        let at: Vec<f32> = (0..k * m).map(|i| a[(i % m) * k + i / m]).collect();
        let mut c = vec![7.0f32; m * (n + 2)];
        gemm(
            2.0,
            Mat::new(&at, k, m).t(),
            Mat::new(&b, k, n),
            0.0,
            MatMut::strided(&mut c, m, n, n + 2),
        );
        for i in 0..m {
            for j in 0..n {
                let want: f32 = (0..k).map(|l| 2.0 * a[i * k + l] * b[l * n + j]).sum();
                assert!((c[i * (n + 2) + j] - want).abs() < 1e-5);
            }
            assert_eq!(c[i * (n + 2) + n], 7.0, "padding untouched");
        }
    }

    #[cfg(feature = "bench")]
    #[test]
    fn probe_counts_its_flop_and_times_them() {
        let mut probe = GemmProbe::new(&[(30, 8, 16), (5, 40, 2)]);
        assert_eq!(probe.flop(), 2.0 * (30 * 8 * 16 + 5 * 40 * 2) as f64);
        assert!(probe.time_once() >= 0.0);
        let rate = probe.gflops(3);
        assert!(rate.is_finite() && rate > 0.0, "{rate}");
        // Every product ran: the last one's output is a * b of the shared operands.
        let want: f32 = (0..40)
            .map(|l| ((l % 17) as f32 - 8.0) * 0.01 * (((l * 2) % 13) as f32 - 6.0) * 0.01)
            .sum();
        assert!((probe.c[0] - want).abs() < 1e-6, "{} vs {want}", probe.c[0]);
    }

    #[test]
    fn small_row_path_matches_the_packed_kernel() {
        let (k, n) = (7, 9);
        let a: Vec<f32> = (0..8 * k).map(|i| (i as f32 * 0.3).sin()).collect();
        let b: Vec<f32> = (0..k * n).map(|i| (i as f32 * 0.7).cos()).collect();
        let mut big = vec![1.0f32; 8 * n];
        gemm(
            0.5,
            Mat::new(&a, 8, k),
            Mat::new(&b, k, n),
            2.0,
            MatMut::new(&mut big, 8, n),
        );
        for m in 1..=SMALL_M {
            let mut small = vec![1.0f32; m * n];
            gemm(
                0.5,
                Mat::new(&a[..m * k], m, k),
                Mat::new(&b, k, n),
                2.0,
                MatMut::new(&mut small, m, n),
            );
            for (x, y) in small.iter().zip(&big) {
                assert!((x - y).abs() < 1e-5, "{x} vs {y}");
            }
        }
    }
}
