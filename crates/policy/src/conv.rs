//! Convolution, pooling and group normalisation on channels-last (`N, H, W, C`) tensors.
//!
//! Candle's CPU `conv2d` backward runs `conv_transpose2d` (a direct loop) for the input gradient
//! and a dilated `conv2d` whose "kernel" is the whole output gradient for the weight gradient;
//! together they made a training step 2.5–3.6× slower than PyTorch (issue 6). Here a convolution
//! is `im2col` followed by one large GEMM (candle's `matmul`, i.e. the `gemm` crate), and its
//! backward is two GEMMs plus `col2im`, all inside one [`candle_core::CustomOp2`] that works on
//! chunks of the batch so the column buffer never holds the whole batch at once.
//!
//! Channels-last layout makes the GEMM output already `N, OH, OW, Cout`: no transposes between
//! layers. Weights are still stored in PyTorch's `Cout, Cin, KH, KW` layout under PyTorch names.
//! On a non-CPU device the same module falls back to candle's `conv2d` (with two permutes).

use candle_core::{CpuStorage, CustomOp2, DType, Device, Layout, Module, Shape, Tensor};
use candle_nn::VarBuilder;
use rayon::prelude::*;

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

/// The f32 values of a contiguous CPU tensor; `op` names the custom op in the error.
pub(crate) fn contiguous_f32<'a>(
    op: &str,
    s: &'a CpuStorage,
    l: &Layout,
) -> candle_core::Result<&'a [f32]> {
    let data = s.as_slice::<f32>()?;
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&data[a..b]),
        None => candle_core::bail!("{op}: expected a contiguous f32 tensor"),
    }
}

fn f32_slice<'a>(s: &'a CpuStorage, l: &Layout) -> candle_core::Result<&'a [f32]> {
    contiguous_f32("im2col conv", s, l)
}

/// Runs `f` on the f32 values of a CPU tensor (made contiguous first).
fn with_f32<R>(t: &Tensor, f: impl FnOnce(&[f32]) -> R) -> candle_core::Result<R> {
    let t = t.contiguous()?;
    let (s, l) = t.storage_and_layout();
    match &*s {
        candle_core::Storage::Cpu(c) => Ok(f(f32_slice(c, l)?)),
        _ => candle_core::bail!("im2col conv: expected a CPU tensor"),
    }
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

/// Most column elements one convolution keeps from its forward pass for the backward pass
/// (32 Mi floats = 128 MiB); above it the backward pass rebuilds them chunk by chunk.
const MAX_CACHED_COLS: usize = 32 << 20;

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
        let g = self.geom;
        let x = f32_slice(s1, l1)?;
        let w = f32_slice(s2, l2)?;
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
                let mut cols = vec![0f32; rows * k];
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
        Ok((CpuStorage::F32(out), Shape::from((n, oh, ow, cout))))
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
            cached.clear();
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
                                Some(cols) => weight_grad(&cols),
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

/// Images `(L, C, H, W)` (`true`) or `(L, H, W, C)` (`false`) → one `L, H, W, ΣC` f32 tensor,
/// channels in the order given; `u8` values are scaled by 1/255, other dtypes converted to f32.
/// One pass over the output, images in parallel.
pub(crate) fn images_nhwc(parts: &[(Tensor, bool)]) -> candle_core::Result<Tensor> {
    enum Src<'a> {
        U8(&'a [u8]),
        F32(&'a [f32]),
    }
    let Some((first, first_chw)) = parts.first() else {
        candle_core::bail!("images_nhwc: no image");
    };
    let d = first.dims4()?;
    let (l, h, w) = if *first_chw {
        (d.0, d.2, d.3)
    } else {
        (d.0, d.1, d.2)
    };
    let mut owned = Vec::with_capacity(parts.len());
    for (t, chw) in parts {
        let t = match t.dtype() {
            DType::U8 | DType::F32 => t.contiguous()?,
            _ => t.to_dtype(DType::F32)?.contiguous()?,
        };
        let (a, b, c, e) = t.dims4()?;
        let (tl, th, tw, tc) = if *chw { (a, c, e, b) } else { (a, b, c, e) };
        if (tl, th, tw) != (l, h, w) {
            candle_core::bail!("images_nhwc: image {:?} does not match {:?}", t.dims(), d);
        }
        owned.push((t, *chw, tc));
    }
    let guards: Vec<_> = owned
        .iter()
        .map(|(t, _, _)| t.storage_and_layout())
        .collect();
    let mut srcs = Vec::with_capacity(owned.len());
    for ((s, lay), (_, chw, c)) in guards.iter().zip(&owned) {
        let candle_core::Storage::Cpu(cpu) = &**s else {
            candle_core::bail!("images_nhwc: expected CPU tensors");
        };
        let (a, b) = lay
            .contiguous_offsets()
            .ok_or_else(|| candle_core::Error::Msg("images_nhwc: not contiguous".into()))?;
        let src = match cpu {
            CpuStorage::U8(v) => Src::U8(&v[a..b]),
            CpuStorage::F32(v) => Src::F32(&v[a..b]),
            _ => candle_core::bail!("images_nhwc: unexpected dtype"),
        };
        srcs.push((src, *chw, *c));
    }
    let ctot: usize = srcs.iter().map(|s| s.2).sum();
    let hw = h * w;
    let mut out = vec![0f32; l * hw * ctot];
    out.par_chunks_mut((hw * ctot).max(1))
        .enumerate()
        .for_each(|(img, dst)| {
            let mut off = 0;
            for (src, chw, c) in &srcs {
                let (c, base) = (*c, img * hw * *c);
                // (pixel, channel) → source index, per layout
                let at = |p: usize, ch: usize| {
                    if *chw {
                        base + ch * hw + p
                    } else {
                        base + p * c + ch
                    }
                };
                for p in 0..hw {
                    let row = &mut dst[p * ctot + off..p * ctot + off + c];
                    match src {
                        Src::U8(v) => {
                            for (ch, o) in row.iter_mut().enumerate() {
                                *o = f32::from(v[at(p, ch)]) * (1.0 / 255.0); // as candle's `/ 255.0` (an affine)
                            }
                        }
                        Src::F32(v) => {
                            for (ch, o) in row.iter_mut().enumerate() {
                                *o = v[at(p, ch)];
                            }
                        }
                    }
                }
                off += c;
            }
        });
    Tensor::from_vec(out, (l, h, w, ctot), &Device::Cpu)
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
        let (_, h, w, c) = x.dims4()?;
        let y = if !self.candle && x.device().is_cpu() && x.dtype() == DType::F32 {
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
            x.contiguous()?.apply_op2(
                &weight.contiguous()?,
                ConvOp {
                    geom,
                    input_grad: self.input_grad,
                    cache: ((x.track_op() || weight.track_op())
                        && !geom.is_pointwise()
                        && x.dim(0)? * geom.rows_per_image() * geom.k() <= MAX_CACHED_COLS)
                        .then(|| std::sync::Mutex::new(Vec::new())),
                },
            )?
        } else {
            x.permute((0, 3, 1, 2))?
                .conv2d(&self.weight, self.pad, self.stride, 1, 1)?
                .permute((0, 2, 3, 1))?
        };
        match &self.bias {
            Some(b) => bias_add(&y, b),
            None => Ok(y),
        }
    }
}

fn is_cpu_f32(x: &Tensor) -> bool {
    x.device().is_cpu() && x.dtype() == DType::F32
}

/// `x (…, C) + b (C)`. On the CPU one pass with a backward whose bias gradient is a contiguous
/// column sum: candle's `broadcast_add` backward reduces over the leading dims with a strided
/// `sum_keepdim`, which was 19 % of the quickstart training pass (docs/bench/policy.md).
pub(crate) fn bias_add(x: &Tensor, b: &Tensor) -> candle_core::Result<Tensor> {
    if is_cpu_f32(x) && is_cpu_f32(b) {
        x.contiguous()?.apply_op2(&b.contiguous()?, BiasAddOp)
    } else {
        x.broadcast_add(b)
    }
}

/// `max(x, 0)`; on the CPU one pass forward, one pass backward (candle's `relu` backward builds
/// a zero tensor, a comparison, a dtype cast and a product).
pub(crate) fn relu(x: &Tensor) -> candle_core::Result<Tensor> {
    if is_cpu_f32(x) {
        x.contiguous()?.apply_op1(ReluOp)
    } else {
        x.relu()
    }
}

/// Element-wise `out[i] = f(a[i], b[i])` into a fresh vector, in parallel chunks of
/// [`PAR_CHUNK`] when large (the fused element-wise ops ran on one thread of two: 4 % of a
/// ResNet acting step at 2 threads, docs/bench/policy.md).
fn par_zip_map(a: &[f32], b: &[f32], f: impl Fn(f32, f32) -> f32 + Sync) -> Vec<f32> {
    let mut out = vec![0f32; a.len()];
    let run = |(o, (a, b)): (&mut [f32], (&[f32], &[f32]))| {
        for ((o, a), b) in o.iter_mut().zip(a).zip(b) {
            *o = f(*a, *b);
        }
    };
    if a.len() <= PAR_CHUNK {
        run((&mut out, (a, b)));
    } else {
        out.par_chunks_mut(PAR_CHUNK)
            .zip(a.par_chunks(PAR_CHUNK).zip(b.par_chunks(PAR_CHUNK)))
            .for_each(run);
    }
    out
}

/// Elements per parallel chunk of the element-wise ops (256 KiB of f32).
const PAR_CHUNK: usize = 1 << 16;

struct BiasAddOp;

impl CustomOp2 for BiasAddOp {
    fn name(&self) -> &'static str {
        "bias-add"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let x = f32_slice(s1, l1)?;
        let b = f32_slice(s2, l2)?;
        let c = b.len();
        if c == 0 || *l1.dims().last().unwrap_or(&0) != c {
            candle_core::bail!(
                "bias add: bias {:?} does not match {:?}",
                l2.dims(),
                l1.dims()
            );
        }
        // whole rows per chunk, so the bias lines up with each chunk's start
        let rows = (PAR_CHUNK / c).max(1) * c;
        let mut y = vec![0f32; x.len()];
        y.par_chunks_mut(rows)
            .zip(x.par_chunks(rows))
            .for_each(|(y, x)| {
                for (yr, xr) in y.chunks_exact_mut(c).zip(x.chunks_exact(c)) {
                    for ((v, xv), bb) in yr.iter_mut().zip(xr).zip(b) {
                        *v = *xv + *bb;
                    }
                }
            });
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    fn bwd(
        &self,
        _x: &Tensor,
        b: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let gb = grad
            .contiguous()?
            .apply_op1_no_bwd(&ColSumOp(b.elem_count()))?;
        Ok((Some(grad.clone()), Some(gb)))
    }
}

/// Sums of the `C` columns of a contiguous `(…, C)` tensor → `(C)`.
struct ColSumOp(usize);

impl candle_core::CustomOp1 for ColSumOp {
    fn name(&self) -> &'static str {
        "col-sum"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let x = f32_slice(s, l)?;
        let c = self.0;
        let mut acc = vec![0f64; c];
        for row in x.chunks_exact(c.max(1)) {
            for (a, v) in acc.iter_mut().zip(row) {
                *a += f64::from(*v);
            }
        }
        let out: Vec<f32> = acc.into_iter().map(|v| v as f32).collect();
        Ok((CpuStorage::F32(out), Shape::from(c)))
    }
}

struct ReluOp;

impl candle_core::CustomOp1 for ReluOp {
    fn name(&self) -> &'static str {
        "relu-fused"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let x = f32_slice(s, l)?;
        let y = par_zip_map(x, x, |v, _| v.max(0.0));
        Ok((CpuStorage::F32(y), l.shape().clone()))
    }

    fn bwd(&self, _x: &Tensor, res: &Tensor, grad: &Tensor) -> candle_core::Result<Option<Tensor>> {
        Ok(Some(res.apply_op2_no_bwd(&grad.contiguous()?, &ReluBwdOp)?))
    }
}

/// `(relu output, dy)` → `dy · [output > 0]` (PyTorch's convention: gradient 0 at 0).
struct ReluBwdOp;

impl CustomOp2 for ReluBwdOp {
    fn name(&self) -> &'static str {
        "relu-fused-bwd"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let y = f32_slice(s1, l1)?;
        let g = f32_slice(s2, l2)?;
        let out = par_zip_map(y, g, |y, g| if y > 0.0 { g } else { 0.0 });
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }
}

/// Non-overlapping `k × k` max pooling on `N, H, W, C` (kernel == stride, odd remainders dropped).
/// On the CPU one fused op; its backward routes each gradient to the first maximum of its window.
pub(crate) fn max_pool_nhwc(x: &Tensor, k: usize) -> candle_core::Result<Tensor> {
    if is_cpu_f32(x) {
        x.dims4()?;
        x.contiguous()?.apply_op1(PoolOp { k, max: true })
    } else {
        max_pool_composed(x, k)
    }
}

fn max_pool_composed(x: &Tensor, k: usize) -> candle_core::Result<Tensor> {
    let (n, h, w, c) = x.dims4()?;
    let (oh, ow) = (h / k, w / k);
    x.narrow(1, 0, oh * k)?
        .narrow(2, 0, ow * k)?
        .reshape((n * oh, k, ow, k, c))?
        .max_keepdim(3)?
        .max_keepdim(1)?
        .reshape((n, oh, ow, c))
}

/// Non-overlapping `k × k` average pooling on `N, H, W, C` (as `F.avg_pool2d(x, k)`). On the CPU
/// one fused op: candle's strided `sum_keepdim`s took 12 % of a ResNet training step.
pub(crate) fn avg_pool_nhwc(x: &Tensor, k: usize) -> candle_core::Result<Tensor> {
    if is_cpu_f32(x) {
        x.dims4()?;
        x.contiguous()?.apply_op1(PoolOp { k, max: false })
    } else {
        avg_pool_composed(x, k)
    }
}

fn avg_pool_composed(x: &Tensor, k: usize) -> candle_core::Result<Tensor> {
    let (n, h, w, c) = x.dims4()?;
    let (oh, ow) = (h / k, w / k);
    x.narrow(1, 0, oh * k)?
        .narrow(2, 0, ow * k)?
        .reshape((n * oh, k, ow, k, c))?
        .sum_keepdim(3)?
        .sum_keepdim(1)?
        .reshape((n, oh, ow, c))?
        .affine(1.0 / (k * k) as f64, 0.0)
}

/// `k × k / k` pooling (max or mean) of a contiguous `N, H, W, C` tensor.
struct PoolOp {
    k: usize,
    max: bool,
}

/// Calls `f(output index, input index)` for every window element of one `H, W, C` image,
/// windows in output order (indices within the image).
fn pool_windows(h: usize, w: usize, c: usize, k: usize, mut f: impl FnMut(usize, usize)) {
    let (oh, ow) = (h / k, w / k);
    for oy in 0..oh {
        for ox in 0..ow {
            let o = (oy * ow + ox) * c;
            for ky in 0..k {
                for kx in 0..k {
                    f(o, ((oy * k + ky) * w + ox * k + kx) * c);
                }
            }
        }
    }
}

impl candle_core::CustomOp1 for PoolOp {
    fn name(&self) -> &'static str {
        if self.max {
            "max-pool-nhwc"
        } else {
            "avg-pool-nhwc"
        }
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let x = f32_slice(s, l)?;
        let d = l.dims();
        let (n, h, w, c) = (d[0], d[1], d[2], d[3]);
        let (k, max) = (self.k, self.max);
        let (oh, ow) = (h / k, w / k);
        let init = if max { f32::NEG_INFINITY } else { 0.0 };
        let mut y = vec![init; n * oh * ow * c];
        let s = 1.0 / (k * k) as f32;
        // images in parallel
        y.par_chunks_mut((oh * ow * c).max(1))
            .zip(x.par_chunks((h * w * c).max(1)))
            .for_each(|(y, x)| {
                pool_windows(h, w, c, k, |o, i| {
                    for (yo, xi) in y[o..o + c].iter_mut().zip(&x[i..i + c]) {
                        *yo = if max { yo.max(*xi) } else { *yo + *xi };
                    }
                });
                if !max {
                    y.iter_mut().for_each(|v| *v *= s);
                }
            });
        Ok((CpuStorage::F32(y), Shape::from((n, oh, ow, c))))
    }

    fn bwd(&self, x: &Tensor, res: &Tensor, grad: &Tensor) -> candle_core::Result<Option<Tensor>> {
        let inputs = Tensor::cat(&[x.flatten_all()?, res.flatten_all()?], 0)?;
        let gx = inputs.apply_op2_no_bwd(
            &grad.contiguous()?,
            &PoolBwdOp {
                k: self.k,
                max: self.max,
                dims: x.dims().to_vec(),
            },
        )?;
        Ok(Some(gx.reshape(x.shape())?))
    }
}

/// Backward of [`PoolOp`]: `([x, y] flattened, dy)` → `dx` (flattened).
struct PoolBwdOp {
    k: usize,
    max: bool,
    dims: Vec<usize>,
}

impl CustomOp2 for PoolBwdOp {
    fn name(&self) -> &'static str {
        "pool-nhwc-bwd"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let all = f32_slice(s1, l1)?;
        let g = f32_slice(s2, l2)?;
        let (h, w, c, k) = (self.dims[1], self.dims[2], self.dims[3], self.k);
        let nx: usize = self.dims.iter().product();
        let (x, y) = all.split_at(nx);
        let mut gx = vec![0f32; nx];
        let s = 1.0 / (k * k) as f32;
        let (img_in, img_out) = ((h * w * c).max(1), ((h / k) * (w / k) * c).max(1));
        // images in parallel
        gx.par_chunks_mut(img_in)
            .zip(x.par_chunks(img_in))
            .zip(y.par_chunks(img_out).zip(g.par_chunks(img_out)))
            .for_each(|((gx, x), (y, g))| {
                // max: the first window element equal to the maximum takes the gradient
                let mut taken = vec![false; if self.max { g.len() } else { 0 }];
                pool_windows(h, w, c, k, |o, i| {
                    for ci in 0..c {
                        if self.max {
                            if !taken[o + ci] && x[i + ci] == y[o + ci] {
                                taken[o + ci] = true;
                                gx[i + ci] = g[o + ci];
                            }
                        } else {
                            gx[i + ci] = g[o + ci] * s;
                        }
                    }
                });
            });
        Ok((CpuStorage::F32(gx), Shape::from(nx)))
    }
}

/// Per-image statistics of group normalisation: `(mean, 1 / sqrt(var + eps))` of each group of
/// one `H·W × C` image (two passes, f64 accumulators).
fn group_stats(x: &[f32], c: usize, groups: usize, eps: f64, mean: &mut [f64], rstd: &mut [f64]) {
    let cg = c / groups;
    let count = (x.len() / c * cg) as f64;
    let mut acc = vec![0f64; c];
    for px in x.chunks_exact(c) {
        for (a, v) in acc.iter_mut().zip(px) {
            *a += f64::from(*v);
        }
    }
    for (g, m) in mean.iter_mut().enumerate() {
        *m = acc[g * cg..(g + 1) * cg].iter().sum::<f64>() / count;
    }
    // per-channel copy of the group means: no division in the element loop
    let mc: Vec<f64> = (0..c).map(|ci| mean[ci / cg]).collect();
    acc.fill(0.0);
    for px in x.chunks_exact(c) {
        for ((a, v), m) in acc.iter_mut().zip(px).zip(&mc) {
            let d = f64::from(*v) - m;
            *a += d * d;
        }
    }
    for (g, r) in rstd.iter_mut().enumerate() {
        let var = acc[g * cg..(g + 1) * cg].iter().sum::<f64>() / count;
        *r = 1.0 / (var + eps).sqrt();
    }
}

/// Fused group normalisation `(x (N, H, W, C), weight (C), bias (C))` → `y`, with its own
/// backward ([`GroupNormBwdOp`]); candle's composition of it took ~10 strided reductions and
/// broadcasts, each with its own backward.
struct GroupNormOp {
    groups: usize,
    eps: f64,
}

impl candle_core::CustomOp3 for GroupNormOp {
    fn name(&self) -> &'static str {
        "group-norm-nhwc"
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
        let x = f32_slice(s1, l1)?;
        let w = f32_slice(s2, l2)?;
        let b = f32_slice(s3, l3)?;
        let dims = l1.dims();
        let c = dims[3];
        let img = dims[1] * dims[2] * c;
        let (groups, eps) = (self.groups, self.eps);
        let cg = c / groups;
        let mut y = vec![0f32; x.len()];
        y.par_chunks_mut(img.max(1))
            .zip(x.par_chunks(img.max(1)))
            .for_each(|(dst, src)| {
                let (mut mean, mut rstd) = (vec![0f64; groups], vec![0f64; groups]);
                group_stats(src, c, groups, eps, &mut mean, &mut rstd);
                // y = x * a[c] + d[c] with a = rstd w, d = b - mean rstd w
                let a: Vec<f32> = (0..c)
                    .map(|ci| (rstd[ci / cg] * f64::from(w[ci])) as f32)
                    .collect();
                let d: Vec<f32> = (0..c)
                    .map(|ci| {
                        (f64::from(b[ci]) - mean[ci / cg] * rstd[ci / cg] * f64::from(w[ci])) as f32
                    })
                    .collect();
                for (yo, xi) in dst.chunks_exact_mut(c).zip(src.chunks_exact(c)) {
                    for ci in 0..c {
                        yo[ci] = xi[ci] * a[ci] + d[ci];
                    }
                }
            });
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        weight: &Tensor,
        _bias: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let c = weight.dim(0)?;
        let n = x.elem_count();
        let packed = x.contiguous()?.apply_op3_no_bwd(
            &weight.contiguous()?,
            &grad.contiguous()?,
            &GroupNormBwdOp {
                groups: self.groups,
                eps: self.eps,
            },
        )?;
        let gx = packed.narrow(0, 0, n)?.reshape(x.shape())?;
        let gw = packed.narrow(0, n, c)?;
        let gb = packed.narrow(0, n + c, c)?;
        Ok((Some(gx), Some(gw), Some(gb)))
    }
}

/// Backward of [`GroupNormOp`]: `(x, weight, dy)` → `[dx (N·H·W·C), dweight (C), dbias (C)]`
/// packed in one vector. With `x̂ = (x − μ) ρ`: `dx = ρ (w dy − mean_g(w dy) − x̂ mean_g(w dy x̂))`,
/// `dweight = Σ dy x̂`, `dbias = Σ dy`.
struct GroupNormBwdOp {
    groups: usize,
    eps: f64,
}

impl candle_core::CustomOp3 for GroupNormBwdOp {
    fn name(&self) -> &'static str {
        "group-norm-nhwc-bwd"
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
        let x = f32_slice(s1, l1)?;
        let w = f32_slice(s2, l2)?;
        let dy = f32_slice(s3, l3)?;
        let dims = l1.dims();
        let c = dims[3];
        let img = (dims[1] * dims[2] * c).max(1);
        let (groups, eps) = (self.groups, self.eps);
        let cg = c / groups;
        let count = (img / c * cg) as f64;
        let mut out = vec![0f32; x.len() + 2 * c];
        let (dx, _) = out.split_at_mut(x.len());
        // Per image: dx, and its per-channel (Σ dy x̂, Σ dy) for the parameter gradients.
        let partial: Vec<(Vec<f64>, Vec<f64>)> = dx
            .par_chunks_mut(img)
            .zip(x.par_chunks(img).zip(dy.par_chunks(img)))
            .map(|(gx, (xi, gi))| {
                let (mut mean, mut rstd) = (vec![0f64; groups], vec![0f64; groups]);
                group_stats(xi, c, groups, eps, &mut mean, &mut rstd);
                let (mut sdyx, mut sdy) = (vec![0f64; c], vec![0f64; c]);
                let mu: Vec<f32> = (0..c).map(|ci| mean[ci / cg] as f32).collect();
                let rs: Vec<f32> = (0..c).map(|ci| rstd[ci / cg] as f32).collect();
                for (px, gp) in xi.chunks_exact(c).zip(gi.chunks_exact(c)) {
                    for ci in 0..c {
                        let xh = (px[ci] - mu[ci]) * rs[ci];
                        sdyx[ci] += f64::from(gp[ci] * xh);
                        sdy[ci] += f64::from(gp[ci]);
                    }
                }
                // group means of w dy and of w dy x̂
                let mut m1 = vec![0f64; groups];
                let mut m2 = vec![0f64; groups];
                for ci in 0..c {
                    m1[ci / cg] += f64::from(w[ci]) * sdy[ci] / count;
                    m2[ci / cg] += f64::from(w[ci]) * sdyx[ci] / count;
                }
                let m1c: Vec<f32> = (0..c).map(|ci| m1[ci / cg] as f32).collect();
                let m2c: Vec<f32> = (0..c).map(|ci| m2[ci / cg] as f32).collect();
                for ((o, px), gp) in gx
                    .chunks_exact_mut(c)
                    .zip(xi.chunks_exact(c))
                    .zip(gi.chunks_exact(c))
                {
                    for ci in 0..c {
                        let xh = (px[ci] - mu[ci]) * rs[ci];
                        o[ci] = rs[ci] * (w[ci] * gp[ci] - m1c[ci] - xh * m2c[ci]);
                    }
                }
                (sdyx, sdy)
            })
            .collect();
        let tail = &mut out[x.len()..];
        for (sdyx, sdy) in &partial {
            for ci in 0..c {
                tail[ci] += sdyx[ci] as f32;
                tail[c + ci] += sdy[ci] as f32;
            }
        }
        let len = out.len();
        Ok((CpuStorage::F32(out), Shape::from(len)))
    }
}

/// Group normalisation over `N, H, W, C` (PyTorch `GroupNorm` semantics, eps 1e-5).
#[derive(Debug, Clone)]
pub(crate) struct GroupNormNhwc {
    weight: Tensor,
    bias: Tensor,
    groups: usize,
    eps: f64,
}

impl GroupNormNhwc {
    pub fn new(groups: usize, channels: usize, vb: VarBuilder) -> candle_core::Result<Self> {
        if groups == 0 || !channels.is_multiple_of(groups) {
            candle_core::bail!("group norm: {groups} groups do not divide {channels} channels");
        }
        Ok(Self {
            weight: vb.get_with_hints(channels, "weight", candle_nn::Init::Const(1.0))?,
            bias: vb.get_with_hints(channels, "bias", candle_nn::Init::Const(0.0))?,
            groups,
            eps: 1e-5,
        })
    }

    /// The same normalisation composed of candle ops (any device; the reference of the tests).
    fn forward_composed(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let (n, h, w, c) = x.dims4()?;
        let cg = c / self.groups;
        let count = (h * w * cg) as f64;
        let xg = x.reshape((n, h * w, self.groups, cg))?;
        let mean = (xg.sum_keepdim(3)?.sum_keepdim(1)? / count)?;
        let xc = xg.broadcast_sub(&mean)?;
        let var = (xc.sqr()?.sum_keepdim(3)?.sum_keepdim(1)? / count)?;
        let xn = xc.broadcast_div(&(var + self.eps)?.sqrt()?)?;
        xn.reshape((n, h, w, c))?
            .broadcast_mul(&self.weight)?
            .broadcast_add(&self.bias)
    }
}

impl Module for GroupNormNhwc {
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        x.dims4()?;
        if x.device().is_cpu() && x.dtype() == DType::F32 {
            x.contiguous()?.apply_op3(
                &self.weight,
                &self.bias,
                GroupNormOp {
                    groups: self.groups,
                    eps: self.eps,
                },
            )
        } else {
            self.forward_composed(x)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::{GradTol, assert_grads_match, assert_matches_reference, max_abs_diff};
    use candle_nn::VarMap;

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

    /// The fused GroupNorm and its gradients (input, weight, bias) equal the candle composition.
    #[test]
    fn fused_group_norm_matches_composition_and_gradients() -> candle_core::Result<()> {
        let dev = Device::Cpu;
        for &(groups, c, hw) in &[(2, 4, 3), (4, 8, 5), (1, 6, 2), (16, 32, 4)] {
            let vm = VarMap::new();
            let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
            let gn = GroupNormNhwc::new(groups, c, vb.pp("gn"))?;
            // non-trivial affine parameters
            let w = candle_core::Var::from_tensor(&Tensor::randn(1f32, 0.5, c, &dev)?)?;
            let b = candle_core::Var::from_tensor(&Tensor::randn(0f32, 0.5, c, &dev)?)?;
            let gn = GroupNormNhwc {
                weight: w.as_tensor().clone(),
                bias: b.as_tensor().clone(),
                ..gn
            };
            let x = candle_core::Var::from_tensor(
                &(Tensor::randn(0f32, 2.0, (3, hw, hw + 1, c), &dev)? + 0.7)?,
            )?;
            let y = gn.forward(&x)?;
            let y_ref = gn.forward_composed(&x)?;
            assert_matches_reference(
                &format!("g{groups} c{c}"),
                &y,
                &y_ref,
                &[
                    ("x", x.as_tensor()),
                    ("w", w.as_tensor()),
                    ("b", b.as_tensor()),
                ],
                1e-4,
                GradTol::Scaled(1e-4),
            )?;
        }
        Ok(())
    }

    /// Outputs and gradients do not depend on the thread count, bit for bit (ARCHITECTURE.md):
    /// every parallel split is over independent outputs, never over a sum.
    #[test]
    fn conv_results_do_not_depend_on_the_thread_count() -> candle_core::Result<()> {
        let dev = Device::Cpu;
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
        let conv = Conv2d::new(
            ConvSpec {
                cin: 16,
                cout: 24,
                kernel: 3,
                stride: 1,
                pad: 1,
                bias: true,
                input_grad: true,
                candle: false,
            },
            vb.pp("c"),
        )?;
        let gn = GroupNormNhwc::new(4, 24, vb.pp("gn"))?;
        let x = candle_core::Var::from_tensor(&Tensor::randn(0f32, 1.0, (6, 33, 31, 16), &dev)?)?;
        let proj = Tensor::randn(0f32, 1.0, (6, 33, 31, 24), &dev)?;
        let run = |threads: usize| -> candle_core::Result<Vec<Vec<f32>>> {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .map_err(candle_core::Error::wrap)?;
            pool.install(|| {
                let y = relu(&gn.forward(&conv.forward(x.as_tensor())?)?)?;
                let g = (&y * &proj)?.sum_all()?.backward()?;
                let mut out = vec![y.flatten_all()?.to_vec1::<f32>()?];
                for v in vm
                    .all_vars()
                    .iter()
                    .map(|v| v.as_tensor())
                    .chain([x.as_tensor()])
                {
                    out.push(g.get(v).unwrap().flatten_all()?.to_vec1::<f32>()?);
                }
                Ok(out)
            })
        };
        let one = run(1)?;
        for threads in [2, 3] {
            assert!(run(threads)? == one, "{threads} threads differ from 1");
        }
        Ok(())
    }

    /// The one-pass image conversion equals candle's permute + to_dtype + cat, bit for bit.
    #[test]
    fn images_nhwc_matches_permute_convert_and_cat() -> candle_core::Result<()> {
        let dev = Device::Cpu;
        let (l, h, w) = (3, 5, 7);
        let rgb: Vec<u8> = (0..l * 3 * h * w).map(|i| (i * 37 % 256) as u8).collect();
        let rgb = Tensor::from_vec(rgb, (l, 3, h, w), &dev)?;
        let depth = Tensor::rand(0f32, 1.0, (l, h, w, 1), &dev)?;
        let depth_chw = Tensor::rand(0f32, 1.0, (l, 2, h, w), &dev)?;
        let want = Tensor::cat(
            &[
                (rgb.permute((0, 2, 3, 1))?.to_dtype(DType::F32)? / 255.0)?,
                depth.clone(),
                depth_chw.permute((0, 2, 3, 1))?,
            ],
            3,
        )?;
        let got = images_nhwc(&[(rgb, true), (depth, false), (depth_chw, true)])?;
        assert_eq!(got.dims(), &[l, h, w, 6]);
        assert_eq!(max_abs_diff(&got, &want)?, 0.0);
        Ok(())
    }

    /// The fused ReLU and bias add give candle's values and PyTorch's gradients (0 at 0).
    #[test]
    fn fused_relu_and_bias_add_match_candle() -> candle_core::Result<()> {
        let dev = Device::Cpu;
        let x = candle_core::Var::from_tensor(&Tensor::new(
            &[[-1.5f32, 0.0, 2.0], [0.5, -0.25, 3.0]],
            &dev,
        )?)?;
        let b = candle_core::Var::from_tensor(&Tensor::new(&[0.5f32, 0.0, -1.0], &dev)?)?;
        let y = relu(&bias_add(&x, &b)?)?;
        let y_ref = x.broadcast_add(&b)?.relu()?;
        let d = max_abs_diff(&y, &y_ref)?;
        assert!(d == 0.0, "forward: {d}");
        let proj = Tensor::new(&[[1f32, 2.0, 3.0], [4.0, 5.0, 6.0]], &dev)?;
        let g = (y * &proj)?.sum_all()?.backward()?;
        // pre-activation [[-1, 0, 1], [1, -0.25, 2]]: gradient passes where it is > 0
        let gx = g.get(&x).unwrap().to_vec2::<f32>()?;
        assert_eq!(gx, vec![vec![0.0, 0.0, 3.0], vec![4.0, 0.0, 6.0]]);
        let gb = g.get(&b).unwrap().to_vec1::<f32>()?;
        assert_eq!(gb, vec![4.0, 0.0, 9.0]);
        // large enough for several parallel chunks (rows of 7 do not divide a chunk evenly)
        let x = candle_core::Var::from_tensor(&Tensor::randn(
            0f32,
            1.0,
            (3 * PAR_CHUNK / 7, 7),
            &dev,
        )?)?;
        let b = candle_core::Var::from_tensor(&Tensor::randn(0f32, 1.0, 7, &dev)?)?;
        let y = relu(&bias_add(&x, &b)?)?;
        let y_ref = x.broadcast_add(&b)?.relu()?;
        assert_eq!(max_abs_diff(&y, &y_ref)?, 0.0);
        let proj = Tensor::randn(0f32, 1.0, y.shape(), &dev)?;
        let g = (y * &proj)?.sum_all()?.backward()?;
        let pre = x.broadcast_add(&b)?;
        let want = (pre.gt(0f64)?.to_dtype(DType::F32)? * &proj)?;
        assert_eq!(max_abs_diff(g.get(&x).unwrap(), &want)?, 0.0);
        Ok(())
    }

    /// The fused pools and their gradients equal candle's compositions (odd sizes: remainders
    /// dropped; random inputs: no ties in the max windows).
    #[test]
    fn fused_pools_match_composition_and_gradients() -> candle_core::Result<()> {
        let dev = Device::Cpu;
        for &(k, h, w) in &[(2, 6, 7), (3, 7, 9)] {
            let x = candle_core::Var::from_tensor(&Tensor::randn(0f32, 1.0, (2, h, w, 3), &dev)?)?;
            for (fused, composed) in [
                (max_pool_nhwc(&x, k)?, max_pool_composed(&x, k)?),
                (avg_pool_nhwc(&x, k)?, avg_pool_composed(&x, k)?),
            ] {
                assert_matches_reference(
                    &format!("k{k}"),
                    &fused,
                    &composed,
                    &[("x", x.as_tensor())],
                    1e-6,
                    GradTol::Abs(1e-6),
                )?;
            }
        }
        Ok(())
    }
}
