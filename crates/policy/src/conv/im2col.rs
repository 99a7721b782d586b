//! The im2col convolution: `im2col` + one GEMM forward, two GEMMs + `col2im` backward, in one
//! custom op over chunks of the batch; candle's `conv2d` on a non-CPU device.

use candle_core::{CpuStorage, CustomOp2, CustomOp3, DType, Device, Layout, Module, Shape, Tensor};
use candle_nn::VarBuilder;
use rayon::prelude::*;

use super::elementwise::{ColSumOp, ReluBwdOp, bias_add, bias_relu_in_place, relu};
use super::{f32_slice, with_f32};
use crate::gemm::{MatRef, sgemm};

/// Largest column buffer (f32 elements) built at once: 4 Mi floats = 16 MiB. Below glibc's
/// largest dynamic mmap threshold (32 MiB), so after the first iterations the buffers come
/// from the heap: 64 MiB buffers were mmapped afresh every call, and their page faults were
/// most of the im2col time (profile in docs/bench/policy.md).
const MAX_COLS_ELEMS: usize = 4 << 20;

/// Geometry of one 2-D convolution on an `N, H, W, C` input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct ConvGeom {
    pub h: usize,
    pub w: usize,
    pub c: usize,
    pub kh: usize,
    pub kw: usize,
    pub stride: usize,
    pub pad: usize,
}

impl ConvGeom {
    pub fn out_hw(&self) -> (usize, usize) {
        (
            (self.h + 2 * self.pad - self.kh) / self.stride + 1,
            (self.w + 2 * self.pad - self.kw) / self.stride + 1,
        )
    }
    /// Columns of the im2col matrix: `KH * KW * C`, ordered `(kh, kw, c)`.
    pub fn k(&self) -> usize {
        self.kh * self.kw * self.c
    }
    /// Rows of the im2col matrix per image: `OH * OW`.
    pub fn rows_per_image(&self) -> usize {
        let (oh, ow) = self.out_hw();
        oh * ow
    }
    fn is_pointwise(&self) -> bool {
        self.kh == 1 && self.kw == 1 && self.stride == 1 && self.pad == 0
    }
    /// Images per chunk so that a chunk's column buffer stays under [`MAX_COLS_ELEMS`].
    fn chunk(&self, n: usize) -> usize {
        let per_image = self.rows_per_image() * self.k();
        (MAX_COLS_ELEMS / per_image.max(1)).clamp(1, n.max(1))
    }
}

/// Fills `cols` (`images * OH * OW` rows of `K`) from `x` (`images` contiguous NHWC images).
fn im2col(g: &ConvGeom, x: &[f32], cols: &mut [f32]) {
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
fn col2im(g: &ConvGeom, cols: &[f32], x: &mut [f32]) {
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
fn with_scratch<R>(len: usize, f: impl FnOnce(&mut [f32]) -> R) -> R {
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
fn take_columns(len: usize) -> Vec<f32> {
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
fn give_back_columns(bufs: impl IntoIterator<Item = Vec<f32>>) {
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
fn weight_rows<'a>(g: &ConvGeom, w: &'a [f32]) -> std::borrow::Cow<'a, [f32]> {
    match g.kh * g.kw {
        1 => std::borrow::Cow::Borrowed(w),
        khw => std::borrow::Cow::Owned(transpose_in_rows(w, g.c, khw)),
    }
}

/// The inverse of [`weight_rows`]: `(Cout, KH·KW·Cin)` rows → `(Cout, Cin, KH, KW)`.
fn weight_from_rows(g: &ConvGeom, m: Vec<f32>) -> Vec<f32> {
    match g.kh * g.kw {
        1 => m,
        khw => transpose_in_rows(&m, khw, g.c),
    }
}

/// The convolution itself: `(x NHWC, weight (Cout, Cin, KH, KW))` → `y (N, OH, OW, Cout)`.
///
/// Forward, per chunk of images: `im2col` into a reused buffer, then one GEMM
/// `cols (rows × K) · W (K × Cout)` written straight into the output. Backward, per chunk:
/// `dW (Cout × K) += dYᵀ · cols` and `dcols = dY · W`, then `col2im`.
struct ConvOp {
    geom: ConvGeom,
    /// False for a network's first layer: its input is data, so `col2im` is skipped.
    input_grad: bool,
    /// The forward pass's column chunks, kept for the backward pass (which otherwise rebuilds
    /// them); `None` when nothing needs a gradient or the columns are too large to keep.
    cache: Option<std::sync::Mutex<Vec<Vec<f32>>>>,
}

impl Drop for ConvOp {
    /// Columns a forward pass kept for a backward pass that never ran go back to the pool.
    fn drop(&mut self) {
        if let Some(cache) = self.cache.take()
            && let Ok(cols) = cache.into_inner()
        {
            give_back_columns(cols);
        }
    }
}

/// Convolution, bias and ReLU as one op, `max(conv(x, w) + b, 0)`: the bias and the ReLU are
/// applied to the GEMM's output in place, and the backward pass sees one output tensor instead
/// of three (candle's backward allocates, zeroes and adds a gradient buffer for every node:
/// ≈ 14 % of the quickstart PPO pass, `perf`). The same f32 arithmetic as
/// `relu(bias_add(conv(x, w), b))`, so results do not change.
struct ConvBiasReluOp(ConvOp);

impl CustomOp3 for ConvBiasReluOp {
    fn name(&self) -> &'static str {
        "conv2d-bias-relu-im2col-nhwc"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let b = f32_slice(s3, l3)?;
        if b.len() != l2.dims()[0] {
            candle_core::bail!(
                "conv bias relu: bias {:?} does not match weight {:?}",
                l3.dims(),
                l2.dims()
            );
        }
        let (mut out, shape) = self
            .0
            .forward(f32_slice(s1, l1)?, l1, f32_slice(s2, l2)?, l2);
        bias_relu_in_place(&mut out, b);
        Ok((CpuStorage::F32(out), shape))
    }

    fn bwd(
        &self,
        x: &Tensor,
        weight: &Tensor,
        b: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        // the ReLU's and the bias add's backward passes, then the convolution's
        let gz = res.apply_op2_no_bwd(&grad.contiguous()?, &ReluBwdOp)?;
        let gb = gz.apply_op1_no_bwd(&ColSumOp(b.elem_count()))?;
        let (gx, gw) = self.0.bwd(x, weight, res, &gz)?;
        Ok((gx, gw, Some(gb)))
    }
}

/// Most column elements one convolution keeps from its forward pass for the backward pass
/// (32 Mi floats = 128 MiB); above it the backward pass rebuilds them chunk by chunk.
const MAX_CACHED_COLS: usize = 32 << 20;

impl ConvOp {
    /// The forward pass on `x` (NHWC) and the weight: the output and its shape.
    fn forward(&self, x: &[f32], l1: &Layout, w: &[f32], l2: &Layout) -> (Vec<f32>, Shape) {
        let g = self.geom;
        let n = l1.dims()[0];
        let cout = l2.dims()[0];
        let (oh, ow) = g.out_hw();
        let (rpi, k) = (g.rows_per_image(), g.k());
        let w_rows = weight_rows(&g, w);
        let rhs = MatRef::transposed(&w_rows, k);
        let mut out = vec![0f32; n * rpi * cout];
        let chunk = g.chunk(n);
        let img_in = g.h * g.w * g.c;
        let mut cached = Vec::new();
        for (ci, dst) in out.chunks_mut(chunk * rpi * cout).enumerate() {
            let start = ci * chunk;
            let len = chunk.min(n - start);
            let rows = len * rpi;
            let xs = &x[start * img_in..(start + len) * img_in];
            if g.is_pointwise() {
                sgemm(dst, (rows, cout, k), MatRef::rows(xs, k), rhs, false);
            } else if self.cache.is_some() {
                let mut cols = take_columns(rows * k);
                im2col(&g, xs, &mut cols);
                sgemm(dst, (rows, cout, k), MatRef::rows(&cols, k), rhs, false);
                cached.push(cols);
            } else {
                with_scratch(rows * k, |cols| {
                    im2col(&g, xs, cols);
                    sgemm(dst, (rows, cout, k), MatRef::rows(cols, k), rhs, false);
                });
            }
        }
        if let Some(cache) = &self.cache
            && let Ok(mut c) = cache.lock()
        {
            *c = cached;
        }
        (out, Shape::from((n, oh, ow, cout)))
    }
}

impl CustomOp2 for ConvOp {
    fn name(&self) -> &'static str {
        "conv2d-im2col-nhwc"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (out, shape) = self.forward(f32_slice(s1, l1)?, l1, f32_slice(s2, l2)?, l2);
        Ok((CpuStorage::F32(out), shape))
    }

    fn bwd(
        &self,
        x: &Tensor,
        weight: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let g = self.geom;
        let n = x.dim(0)?;
        let cout = weight.dim(0)?;
        let (rpi, k) = (g.rows_per_image(), g.k());
        let img_in = g.h * g.w * g.c;
        let chunk = g.chunk(n);
        let mut cached: Vec<Vec<f32>> = match &self.cache {
            Some(c) => c
                .lock()
                .map(|mut v| std::mem::take(&mut *v))
                .unwrap_or_default(),
            None => Vec::new(),
        };
        if cached.len() != n.div_ceil(chunk) {
            give_back_columns(cached.drain(..));
        }
        let mut cached = cached.into_iter();
        let mut gw_rows = vec![0f32; cout * k];
        let mut gx = vec![0f32; if self.input_grad { n * img_in } else { 0 }];
        with_f32(x, |x| {
            with_f32(weight, |w| {
                with_f32(grad, |gy| {
                    let w_rows = weight_rows(&g, w);
                    for start in (0..n).step_by(chunk) {
                        let len = chunk.min(n - start);
                        let rows = len * rpi;
                        let gy = &gy[start * rpi * cout..(start + len) * rpi * cout];
                        let xs = &x[start * img_in..(start + len) * img_in];
                        // dW (Cout × K) += dYᵀ (Cout × rows) · cols (rows × K)
                        let mut weight_grad = |cols: &[f32]| {
                            sgemm(
                                &mut gw_rows,
                                (cout, k, rows),
                                MatRef::transposed(gy, cout),
                                MatRef::rows(cols, k),
                                start > 0,
                            )
                        };
                        if g.is_pointwise() {
                            weight_grad(xs);
                        } else {
                            match cached.next() {
                                Some(cols) => {
                                    weight_grad(&cols);
                                    give_back_columns([cols]);
                                }
                                None => with_scratch(rows * k, |cols| {
                                    im2col(&g, xs, cols);
                                    weight_grad(cols);
                                }),
                            }
                        }
                        if !self.input_grad {
                            continue;
                        }
                        // dcols (rows × K) = dY (rows × Cout) · W (Cout × K), then col2im
                        let gxs = &mut gx[start * img_in..(start + len) * img_in];
                        let rhs = MatRef::rows(&w_rows, k);
                        if g.is_pointwise() {
                            sgemm(gxs, (rows, k, cout), MatRef::rows(gy, cout), rhs, false);
                        } else {
                            with_scratch(rows * k, |gcols| {
                                sgemm(gcols, (rows, k, cout), MatRef::rows(gy, cout), rhs, false);
                                col2im(&g, gcols, gxs);
                            });
                        }
                    }
                })
            })
        })???;
        let gw = Tensor::from_vec(
            weight_from_rows(&g, gw_rows),
            (cout, g.c, g.kh, g.kw),
            &Device::Cpu,
        )?;
        let gx = if self.input_grad {
            Some(Tensor::from_vec(gx, (n, g.h, g.w, g.c), &Device::Cpu)?)
        } else {
            None
        };
        Ok((gx, Some(gw)))
    }
}

/// A 2-D convolution on `N, H, W, C` tensors, weight `Cout, Cin, KH, KW` (PyTorch layout).
#[derive(Debug, Clone)]
pub(crate) struct Conv2d {
    weight: Tensor,
    bias: Option<Tensor>,
    kernel: usize,
    stride: usize,
    pad: usize,
    input_grad: bool,
    candle: bool,
}

/// Options of [`Conv2d::new`].
#[derive(Debug, Clone, Copy)]
pub(crate) struct ConvSpec {
    pub cin: usize,
    pub cout: usize,
    pub kernel: usize,
    pub stride: usize,
    pub pad: usize,
    pub bias: bool,
    /// False for the first layer (input is data, never needs a gradient).
    pub input_grad: bool,
    /// Candle's own conv2d instead of im2col.
    pub candle: bool,
}

impl Conv2d {
    pub fn new(s: ConvSpec, vb: VarBuilder) -> candle_core::Result<Self> {
        let fan_in = s.cin * s.kernel * s.kernel;
        // Kaiming-uniform as PyTorch's default `Conv2d` init.
        let bound = 1.0 / (fan_in as f64).sqrt();
        let weight = vb.get_with_hints(
            (s.cout, s.cin, s.kernel, s.kernel),
            "weight",
            candle_nn::Init::Uniform {
                lo: -bound,
                up: bound,
            },
        )?;
        let bias = if s.bias {
            Some(vb.get_with_hints(
                s.cout,
                "bias",
                candle_nn::Init::Uniform {
                    lo: -bound,
                    up: bound,
                },
            )?)
        } else {
            None
        };
        Ok(Self {
            weight,
            bias,
            kernel: s.kernel,
            stride: s.stride,
            pad: s.pad,
            input_grad: s.input_grad,
            candle: s.candle,
        })
    }

    pub fn out_hw(&self, h: usize, w: usize) -> (usize, usize) {
        (
            (h + 2 * self.pad - self.kernel) / self.stride + 1,
            (w + 2 * self.pad - self.kernel) / self.stride + 1,
        )
    }
}

impl Module for Conv2d {
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        self.forward_t(x, true)
    }
}

impl Conv2d {
    /// The convolution; `train = false` (acting) builds no autograd node and keeps no columns
    /// for a backward pass. The weights are `Var`s, so without it every acting step allocated,
    /// zeroed and cached its column buffers (9 % of a ResNet acting step, docs/bench/policy.md).
    /// An explicit argument, not a thread-local flag: a rayon worker waiting inside one call can
    /// run another caller's job (another test, another thread's update) meanwhile.
    pub fn forward_t(&self, x: &Tensor, train: bool) -> candle_core::Result<Tensor> {
        let y = match self.im2col_op(x, train)? {
            Some((x, weight, op)) => x.apply_op2(&weight, op)?,
            None => x
                .permute((0, 3, 1, 2))?
                .conv2d(&self.weight, self.pad, self.stride, 1, 1)?
                .permute((0, 2, 3, 1))?,
        };
        match &self.bias {
            Some(b) => bias_add(&y, b),
            None => Ok(y),
        }
    }

    /// `relu(self.forward_t(x, train))`; on the im2col path with a bias, one fused op
    /// (`ConvBiasReluOp`: same values, one output tensor instead of three).
    pub fn forward_relu_t(&self, x: &Tensor, train: bool) -> candle_core::Result<Tensor> {
        match (&self.bias, self.im2col_op(x, train)?) {
            (Some(b), Some((x, weight, op))) => {
                let b = if train { b.clone() } else { b.detach() };
                x.apply_op3(&weight, &b.contiguous()?, ConvBiasReluOp(op))
            }
            _ => relu(&self.forward_t(x, train)?),
        }
    }

    /// The im2col op and its contiguous operands when it applies (an f32 CPU tensor and
    /// `conv = im2col`), else `None` (candle's own `conv2d`).
    fn im2col_op(
        &self,
        x: &Tensor,
        train: bool,
    ) -> candle_core::Result<Option<(Tensor, Tensor, ConvOp)>> {
        if self.candle || !x.device().is_cpu() || x.dtype() != DType::F32 {
            return Ok(None);
        }
        let (_, h, w, c) = x.dims4()?;
        let geom = ConvGeom {
            h,
            w,
            c,
            kh: self.kernel,
            kw: self.kernel,
            stride: self.stride,
            pad: self.pad,
        };
        // the op reorders the weight itself (a tight loop; candle's strided permute copy
        // of every weight was 17 % of a ResNet acting step)
        let (x, weight) = if !train {
            (x.detach(), self.weight.detach())
        } else {
            (x.clone(), self.weight.clone())
        };
        let op = ConvOp {
            geom,
            input_grad: self.input_grad,
            cache: ((x.track_op() || weight.track_op())
                && !geom.is_pointwise()
                && x.dim(0)? * geom.rows_per_image() * geom.k() <= MAX_CACHED_COLS)
                .then(|| std::sync::Mutex::new(Vec::new())),
        };
        Ok(Some((x.contiguous()?, weight.contiguous()?, op)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::{GradTol, assert_grads_match, max_abs_diff};
    use candle_nn::VarMap;

    /// The fused convolution + bias + ReLU gives bit for bit the values and gradients of the
    /// three ops it replaces (`relu(forward_t(x))`), with and without autograd.
    #[test]
    fn fused_conv_bias_relu_equals_the_three_ops_bit_for_bit() -> candle_core::Result<()> {
        let dev = Device::Cpu;
        for &(k, s, p, cin, cout, hw, input_grad) in &[
            (8, 4, 0, 4, 32, 64, false),
            (4, 2, 0, 32, 64, 15, true),
            (3, 1, 1, 5, 3, 7, true),
            (1, 1, 0, 3, 2, 5, true),
        ] {
            let vm = VarMap::new();
            let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
            let spec = ConvSpec {
                cin,
                cout,
                kernel: k,
                stride: s,
                pad: p,
                bias: true,
                input_grad,
                candle: false,
            };
            let conv = Conv2d::new(spec, vb.pp("c"))?;
            let x =
                candle_core::Var::from_tensor(&Tensor::randn(0f32, 1.0, (3, hw, hw, cin), &dev)?)?;
            let ctx = format!("k{k} s{s} p{p} c{cin}");
            let fused = conv.forward_relu_t(&x, true)?;
            let three = relu(&conv.forward_t(&x, true)?)?;
            let bits = |t: &Tensor| -> candle_core::Result<Vec<u32>> {
                Ok(t.flatten_all()?
                    .to_vec1::<f32>()?
                    .iter()
                    .map(|v| v.to_bits())
                    .collect())
            };
            assert_eq!(bits(&fused)?, bits(&three)?, "forward {ctx}");
            assert_eq!(
                bits(&conv.forward_relu_t(&x, false)?)?,
                bits(&three)?,
                "acting {ctx}"
            );
            let proj = Tensor::randn(0f32, 1.0, fused.shape(), &dev)?;
            let g_fused = (fused * &proj)?.sum_all()?.backward()?;
            let g_three = (three * &proj)?.sum_all()?.backward()?;
            let mut vars = vec![("w", &conv.weight), ("b", conv.bias.as_ref().unwrap())];
            if input_grad {
                vars.push(("x", x.as_tensor()));
            }
            for (name, v) in vars {
                let (a, b) = (g_fused.get(v).unwrap(), g_three.get(v).unwrap());
                // ±0 may differ in sign (candle adds each gradient onto a zero buffer)
                let norm = |t: &Tensor| -> candle_core::Result<Vec<u32>> {
                    Ok(t.flatten_all()?
                        .to_vec1::<f32>()?
                        .iter()
                        .map(|v| if *v == 0.0 { 0 } else { v.to_bits() })
                        .collect())
                };
                assert_eq!(norm(a)?, norm(b)?, "gradient of {name} {ctx}");
            }
        }
        Ok(())
    }

    /// The im2col convolution and its gradients equal candle's own `conv2d` (NCHW).
    #[test]
    fn im2col_conv_matches_candle_conv2d_and_gradients() -> candle_core::Result<()> {
        let dev = Device::Cpu;
        // the last case has 2.4 Mi column elements an image: two chunks of one image each
        for &(k, s, p, cin, cout, hw) in &[
            (3, 1, 1, 3, 4, 7),
            (3, 2, 1, 2, 5, 7),
            (1, 2, 0, 3, 2, 7),
            (4, 2, 0, 2, 3, 7),
            (1, 1, 0, 3, 2, 7),
            (7, 2, 3, 4, 3, 9),
            (3, 1, 1, 64, 2, 64),
        ] {
            let vm = VarMap::new();
            let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
            let conv = Conv2d::new(
                ConvSpec {
                    cin,
                    cout,
                    kernel: k,
                    stride: s,
                    pad: p,
                    bias: true,
                    input_grad: true,
                    candle: false,
                },
                vb.pp("c"),
            )?;
            let xn =
                candle_core::Var::from_tensor(&Tensor::randn(0f32, 1.0, (2, cin, hw, hw), &dev)?)?;
            let x_nhwc = xn.permute((0, 2, 3, 1))?;
            let y = conv.forward(&x_nhwc)?;
            let y_ref = xn
                .conv2d(&conv.weight, p, s, 1, 1)?
                .broadcast_add(&conv.bias.clone().unwrap().reshape((1, cout, 1, 1))?)?
                .permute((0, 2, 3, 1))?;
            let ctx = format!("k{k} s{s} p{p} c{cin}");
            let diff = max_abs_diff(&y, &y_ref)?;
            assert!(diff < 1e-4, "forward {ctx}: {diff}");
            // acting (`train = false`): the columns go to a reused scratch buffer instead of
            // the cache (twice: the second call reuses the first call's buffer)
            for _ in 0..2 {
                let diff = max_abs_diff(&conv.forward_t(&x_nhwc, false)?, &y_ref)?;
                assert!(diff < 1e-4, "forward without grad {ctx}: {diff}");
            }
            let wproj = Tensor::randn(0f32, 1.0, y.shape(), &dev)?;
            let loss = (y * &wproj)?.sum_all()?;
            // first backward: columns cached by the forward pass; second: rebuilt
            let g1 = loss.backward()?;
            let g1_rebuilt = loss.backward()?;
            let g2 = (y_ref * &wproj)?.sum_all()?.backward()?;
            let vars = [
                ("x", xn.as_tensor()),
                ("w", &conv.weight),
                ("b", conv.bias.as_ref().unwrap()),
            ];
            for g in [&g1, &g1_rebuilt] {
                assert_grads_match(&ctx, g, &g2, &vars, GradTol::Scaled(1e-4))?;
            }
        }
        Ok(())
    }
}
