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
    if threads > 1 && k >= SPLIT_K_RATIO * m.max(n) && m * n * k >= SPLIT_K_MIN_WORK {
        split_k(dst, (m, n, k), lhs, rhs, accumulate, threads);
        return;
    }
    let parallelism = if threads > 1 {
        gemm::Parallelism::Rayon(threads)
    } else {
        gemm::Parallelism::None
    };
    raw(dst, (m, n, k), lhs, rhs, accumulate, parallelism);
}

/// A product is split along `k` when `k ≥ SPLIT_K_RATIO · max(m, n)` …
const SPLIT_K_RATIO: usize = 4;
/// … and it has at least this many multiply-adds.
const SPLIT_K_MIN_WORK: usize = 1 << 20;

/// `dst (+)= lhs · rhs` for a small output and a long inner dimension — a convolution's weight
/// gradient, `dW (Cout × K) = dYᵀ · cols` over every output pixel of the batch. `gemm` splits
/// only the output among threads, so such a product ran mostly on one thread; here each thread
/// multiplies its own slice of `k` into a private buffer and the buffers are summed.
fn split_k(
    dst: &mut [f32],
    (m, n, k): (usize, usize, usize),
    lhs: MatRef<'_>,
    rhs: MatRef<'_>,
    accumulate: bool,
    parts: usize,
) {
    use rayon::prelude::*;
    let kc = k.div_ceil(parts);
    let partials: Vec<Vec<f32>> = (0..parts)
        .into_par_iter()
        .filter(|p| p * kc < k)
        .map(|p| {
            let (k0, k1) = (p * kc, ((p + 1) * kc).min(k));
            let mut buf = vec![0f32; m * n];
            let l = MatRef {
                data: &lhs.data[k0 * lhs.cs..],
                ..lhs
            };
            let r = MatRef {
                data: &rhs.data[k0 * rhs.rs..],
                ..rhs
            };
            raw(
                &mut buf,
                (m, n, k1 - k0),
                l,
                r,
                false,
                gemm::Parallelism::None,
            );
            buf
        })
        .collect();
    let dst = &mut dst[..m * n];
    if !accumulate {
        dst.fill(0.0);
    }
    dst.par_chunks_mut(4096).enumerate().for_each(|(i, d)| {
        let (o, len) = (i * 4096, d.len());
        for part in &partials {
            for (a, b) in d.iter_mut().zip(&part[o..o + len]) {
                *a += *b;
            }
        }
    });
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

    /// A long inner dimension on two threads takes the split-k path; same result.
    #[test]
    fn split_k_product_matches_naive_product() {
        let (m, n, k) = (8, 24, 6000);
        let a: Vec<f32> = (0..m * k)
            .map(|i| ((i * 7919) % 101) as f32 / 50.0 - 1.0)
            .collect();
        let b: Vec<f32> = (0..k * n)
            .map(|i| ((i * 104729) % 97) as f32 / 48.0 - 1.0)
            .collect();
        let (lhs, rhs) = (MatRef::transposed(&a, m), MatRef::rows(&b, n));
        let want = naive(m, n, k, lhs, rhs);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(3)
            .build()
            .unwrap();
        let mut got = vec![1f32; m * n];
        pool.install(|| sgemm(&mut got, (m, n, k), lhs, rhs, true));
        for (g, w) in got.iter().zip(&want) {
            assert!((g - 1.0 - w).abs() < 1e-2, "{g} vs 1 + {w}");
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
