//! A bounds-checked, safe wrapper around the `gemm` crate's `f32` matrix product — the same
//! kernel candle's CPU `matmul` runs, called directly so the fused convolution writes straight
//! into its own output buffer (candle's `matmul` allocates and zeroes a fresh result, which the
//! op then had to copy out again: 12 % of a ResNet acting step, docs/bench/policy.md) and reads
//! the weight in any stride order without a reordering copy.

/// A read-only strided matrix view: element `(i, j)` is `data[i * rs + j * cs]`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct MatRef<'a> {
    pub data: &'a [f32],
    pub rs: usize,
    pub cs: usize,
}

impl<'a> MatRef<'a> {
    /// A row-major matrix with `cols` columns.
    pub fn rows(data: &'a [f32], cols: usize) -> Self {
        Self {
            data,
            rs: cols,
            cs: 1,
        }
    }
    /// The transpose of a row-major matrix with `cols` columns (element `(i, j)` is
    /// `data[j * cols + i]`).
    pub fn transposed(data: &'a [f32], cols: usize) -> Self {
        Self {
            data,
            rs: 1,
            cs: cols,
        }
    }
    /// Whether every element of an `r × c` view lies inside `data`.
    fn covers(&self, r: usize, c: usize) -> bool {
        r == 0 || c == 0 || (r - 1) * self.rs + (c - 1) * self.cs < self.data.len()
    }
}

/// The instruction set of the f32 GEMM kernels this build runs on this CPU (the `gemm` crate
/// chooses at run time): `"avx512f"` where the CPU has AVX-512F and the `avx512` feature is
/// on (the default), `"avx2+fma"` on other x86-64 CPUs with FMA, else `"neon"` / `"scalar"`.
/// Candle's own matmuls run the same kernels. Benchmarks print it beside their figures.
pub fn gemm_isa() -> &'static str {
    #[cfg(any(target_arch = "x86", target_arch = "x86_64"))]
    {
        if cfg!(feature = "avx512") && std::arch::is_x86_feature_detected!("avx512f") {
            return "avx512f";
        }
        if std::arch::is_x86_feature_detected!("fma") {
            return "avx2+fma";
        }
    }
    #[cfg(target_arch = "aarch64")]
    {
        if std::arch::is_aarch64_feature_detected!("neon") {
            return "neon";
        }
    }
    "scalar"
}

/// `dst (m × n, row-major) = lhs (m × k) · rhs (k × n)`, or `dst += …` when `accumulate`.
/// Uses rayon's current pool when it has more than one thread (as candle's `matmul`).
///
/// # Panics
/// When a view is too short for its dimensions (a bug in the caller, never data-dependent).
pub(crate) fn sgemm(
    dst: &mut [f32],
    (m, n, k): (usize, usize, usize),
    lhs: MatRef<'_>,
    rhs: MatRef<'_>,
    accumulate: bool,
) {
    assert!(
        dst.len() >= m * n,
        "sgemm: dst holds {} < {m}×{n}",
        dst.len()
    );
    assert!(lhs.covers(m, k), "sgemm: lhs too short for {m}×{k}");
    assert!(rhs.covers(k, n), "sgemm: rhs too short for {k}×{n}");
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            dst[..m * n].fill(0.0);
        }
        return;
    }
    let threads = rayon::current_num_threads();
    let parallelism = if threads > 1 {
        gemm::Parallelism::Rayon(threads)
    } else {
        gemm::Parallelism::None
    };
    raw(dst, (m, n, k), lhs, rhs, accumulate, parallelism);
}

/// The `gemm` call itself, after the checks of [`sgemm`] (`m, n, k > 0`).
fn raw(
    dst: &mut [f32],
    (m, n, k): (usize, usize, usize),
    lhs: MatRef<'_>,
    rhs: MatRef<'_>,
    accumulate: bool,
    parallelism: gemm::Parallelism,
) {
    assert!(dst.len() >= m * n && lhs.covers(m, k) && rhs.covers(k, n));
    // SAFETY: the asserts above keep every element `gemm` reads (`lhs` over m × k, `rhs` over
    // k × n, with their strides) and writes (`dst` over m × n, row stride n) inside the three
    // slices; `dst` is borrowed mutably, so it aliases neither input.
    #[allow(unsafe_code)]
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            lhs.data.as_ptr(),
            lhs.cs as isize,
            lhs.rs as isize,
            rhs.data.as_ptr(),
            rhs.cs as isize,
            rhs.rs as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            parallelism,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(m: usize, n: usize, k: usize, a: MatRef<'_>, b: MatRef<'_>) -> Vec<f32> {
        let mut c = vec![0f32; m * n];
        for i in 0..m {
            for j in 0..n {
                c[i * n + j] = (0..k)
                    .map(|p| a.data[i * a.rs + p * a.cs] * b.data[p * b.rs + j * b.cs])
                    .sum();
            }
        }
        c
    }

    #[test]
    fn sgemm_matches_naive_product_for_every_stride_order() {
        let (m, n, k) = (37, 19, 53);
        let a: Vec<f32> = (0..m * k)
            .map(|i| ((i * 7919) % 101) as f32 / 50.0 - 1.0)
            .collect();
        let b: Vec<f32> = (0..k * n)
            .map(|i| ((i * 104729) % 97) as f32 / 48.0 - 1.0)
            .collect();
        for (lhs, rhs) in [
            (MatRef::rows(&a, k), MatRef::rows(&b, n)),
            (MatRef::transposed(&a, m), MatRef::rows(&b, n)),
            (MatRef::rows(&a, k), MatRef::transposed(&b, k)),
            (MatRef::transposed(&a, m), MatRef::transposed(&b, k)),
        ] {
            let want = naive(m, n, k, lhs, rhs);
            let mut got = vec![f32::NAN; m * n];
            sgemm(&mut got, (m, n, k), lhs, rhs, false);
            for (g, w) in got.iter().zip(&want) {
                assert!((g - w).abs() < 1e-4, "{g} vs {w}");
            }
            // accumulate adds onto what is there
            sgemm(&mut got, (m, n, k), lhs, rhs, true);
            for (g, w) in got.iter().zip(&want) {
                assert!((g - 2.0 * w).abs() < 2e-4, "{g} vs 2×{w}");
            }
        }
    }

    #[test]
    #[should_panic(expected = "lhs too short")]
    fn sgemm_rejects_a_short_view() {
        let a = vec![0f32; 5];
        let b = vec![0f32; 6];
        let mut c = vec![0f32; 6];
        sgemm(
            &mut c,
            (2, 3, 3),
            MatRef::rows(&a, 3),
            MatRef::rows(&b, 3),
            false,
        );
    }
}
