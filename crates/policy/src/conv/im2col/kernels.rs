//! The convolution's host kernels: `im2col` / `col2im` over one image chunk, the scratch and
//! column-buffer pools, and the weight layout changes between `(Cout, Cin, KH, KW)` and GEMM
//! rows.

use rayon::prelude::*;

use super::ConvGeom;

/// Fills `cols` (`images * OH * OW` rows of `K`) from `x` (`images` contiguous NHWC images).
pub(super) fn im2col(g: &ConvGeom, x: &[f32], cols: &mut [f32]) {
    let (oh, ow) = g.out_hw();
    let k = g.k();
    let img_in = g.h * g.w * g.c;
    let img_cols = oh * ow * k;
    cols.par_chunks_mut(img_cols)
        .zip(x.par_chunks(img_in))
        .for_each(|(dst, src)| {
            for oy in 0..oh {
                for ox in 0..ow {
                    let row = &mut dst[(oy * ow + ox) * k..(oy * ow + ox + 1) * k];
                    for ky in 0..g.kh {
                        let iy = (oy * g.stride + ky) as isize - g.pad as isize;
                        let seg = &mut row[ky * g.kw * g.c..(ky + 1) * g.kw * g.c];
                        if iy < 0 || iy >= g.h as isize {
                            seg.fill(0.0);
                            continue;
                        }
                        let iy = iy as usize;
                        let ix0 = (ox * g.stride) as isize - g.pad as isize;
                        if ix0 >= 0 && ix0 as usize + g.kw <= g.w {
                            // the whole kernel row is inside the image: one contiguous copy
                            let s = (iy * g.w + ix0 as usize) * g.c;
                            seg.copy_from_slice(&src[s..s + g.kw * g.c]);
                            continue;
                        }
                        for kx in 0..g.kw {
                            let ix = ix0 + kx as isize;
                            let d = &mut seg[kx * g.c..(kx + 1) * g.c];
                            if ix < 0 || ix >= g.w as isize {
                                d.fill(0.0);
                            } else {
                                let s = (iy * g.w + ix as usize) * g.c;
                                d.copy_from_slice(&src[s..s + g.c]);
                            }
                        }
                    }
                }
            }
        });
}

/// Adds the columns back onto the image grid (the adjoint of [`im2col`]); `x` is overwritten.
pub(super) fn col2im(g: &ConvGeom, cols: &[f32], x: &mut [f32]) {
    let (oh, ow) = g.out_hw();
    let k = g.k();
    let img_in = g.h * g.w * g.c;
    let img_cols = oh * ow * k;
    x.par_chunks_mut(img_in)
        .zip(cols.par_chunks(img_cols))
        .for_each(|(dst, src)| {
            dst.fill(0.0);
            for oy in 0..oh {
                for ox in 0..ow {
                    let row = &src[(oy * ow + ox) * k..(oy * ow + ox + 1) * k];
                    for ky in 0..g.kh {
                        let iy = (oy * g.stride + ky) as isize - g.pad as isize;
                        if iy < 0 || iy >= g.h as isize {
                            continue;
                        }
                        let iy = iy as usize;
                        let ix0 = (ox * g.stride) as isize - g.pad as isize;
                        // kernel columns inside the image: one contiguous run of the row
                        let kx_lo = (-ix0).max(0) as usize;
                        let kx_hi = ((g.w as isize - ix0).min(g.kw as isize)).max(0) as usize;
                        if kx_lo >= kx_hi {
                            continue;
                        }
                        let s = (iy * g.w + (ix0 + kx_lo as isize) as usize) * g.c;
                        let len = (kx_hi - kx_lo) * g.c;
                        let r0 = (ky * g.kw + kx_lo) * g.c;
                        for (d, v) in dst[s..s + len].iter_mut().zip(&row[r0..r0 + len]) {
                            *d += *v;
                        }
                    }
                }
            }
        });
}

thread_local! {
    /// Column buffers reused between calls on this thread (see [`with_scratch`]).
    static SCRATCH: std::cell::RefCell<Vec<Vec<f32>>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Runs `f` on a reused buffer of `len` floats with unspecified contents. A fresh `vec![0; n]`
/// per call was zeroed by `memset` (9 % of a ResNet acting step) and, above glibc's mmap
/// threshold, page-faulted afresh. The buffer is taken out of the thread's pool while `f`
/// runs, so a nested or stolen rayon job on the same thread simply gets another one.
pub(super) fn with_scratch<R>(len: usize, f: impl FnOnce(&mut [f32]) -> R) -> R {
    let mut buf = SCRATCH.with(|s| s.borrow_mut().pop()).unwrap_or_default();
    if buf.len() < len {
        buf.resize(len, 0.0);
    }
    let r = f(&mut buf[..len]);
    SCRATCH.with(|s| {
        let mut pool = s.borrow_mut();
        if pool.len() < 4 {
            pool.push(buf);
        }
    });
    r
}

/// Column buffers a training forward pass keeps for its backward pass come from this pool and
/// go back to it once the backward pass has read them (or the op is dropped): a fresh
/// `vec![0; n]` per layer and minibatch was zeroed by `memset` and page-faulted afresh above
/// glibc's mmap threshold (5.5 % and ≈ 2 % of the quickstart PPO pass, `perf`). Every element
/// of a taken buffer is overwritten by `im2col` before it is read, so reuse changes no result.
static COLUMN_POOL: std::sync::Mutex<Vec<Vec<f32>>> = std::sync::Mutex::new(Vec::new());

/// Most floats the pool keeps (256 MiB): the quickstart pass needs ≈ 22 Mi.
const COLUMN_POOL_MAX: usize = 64 << 20;

/// A buffer of `len` floats with unspecified contents: the pool's smallest whose capacity
/// suffices (no reallocation, no copy), else a new one.
pub(super) fn take_columns(len: usize) -> Vec<f32> {
    let pooled = COLUMN_POOL.lock().ok().and_then(|mut pool| {
        let fit = (0..pool.len())
            .filter(|&i| pool[i].capacity() >= len)
            .min_by_key(|&i| pool[i].capacity())?;
        Some(pool.swap_remove(fit))
    });
    match pooled {
        Some(mut buf) => {
            // within the capacity: shortens, or zero-fills only the part past the old length
            buf.resize(len, 0.0);
            buf
        }
        None => vec![0f32; len],
    }
}

/// Returns buffers to the pool, dropping what would take it past [`COLUMN_POOL_MAX`].
pub(super) fn give_back_columns(bufs: impl IntoIterator<Item = Vec<f32>>) {
    if let Ok(mut pool) = COLUMN_POOL.lock() {
        let mut held: usize = pool.iter().map(Vec::capacity).sum();
        for b in bufs {
            if held + b.capacity() <= COLUMN_POOL_MAX {
                held += b.capacity();
                pool.push(b);
            }
        }
    }
}

/// Each row of `m` (rows of `a·b` floats) read as an `a × b` matrix and transposed to `b × a`,
/// rows in parallel.
fn transpose_in_rows(m: &[f32], a: usize, b: usize) -> Vec<f32> {
    let mut t = vec![0f32; m.len()];
    t.par_chunks_mut((a * b).max(1))
        .zip(m.par_chunks((a * b).max(1)))
        .for_each(|(dst, src)| {
            for i in 0..a {
                for j in 0..b {
                    dst[j * a + i] = src[i * b + j];
                }
            }
        });
    t
}

/// Weight `(Cout, Cin, KH, KW)` → rows `(Cout, KH·KW·Cin)` in im2col's `(kh, kw, c)` order: a
/// small transpose inside each output channel's row (none for 1×1 kernels).
/// The GEMM reads the result transposed, as the `K × Cout` right-hand side.
pub(super) fn weight_rows<'a>(g: &ConvGeom, w: &'a [f32]) -> std::borrow::Cow<'a, [f32]> {
    match g.kh * g.kw {
        1 => std::borrow::Cow::Borrowed(w),
        khw => std::borrow::Cow::Owned(transpose_in_rows(w, g.c, khw)),
    }
}

/// The inverse of [`weight_rows`]: `(Cout, KH·KW·Cin)` rows → `(Cout, Cin, KH, KW)`.
pub(super) fn weight_from_rows(g: &ConvGeom, m: Vec<f32>) -> Vec<f32> {
    match g.kh * g.kw {
        1 => m,
        khw => transpose_in_rows(&m, khw, g.c),
    }
}
