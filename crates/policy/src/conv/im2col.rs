//! The im2col convolution: `im2col` + one GEMM forward, two GEMMs + `col2im` backward, in one
//! custom op over chunks of the batch; candle's `conv2d` on a non-CPU device.

use candle_core::{CpuStorage, CustomOp2, CustomOp3, DType, Device, Layout, Module, Shape, Tensor};
use candle_nn::VarBuilder;

use super::elementwise::{ColSumOp, ReluBwdOp, bias_add, bias_relu_in_place, relu};
use super::{f32_slice, with_f32};
use crate::gemm::{MatRef, sgemm};

mod kernels;

use kernels::{
    col2im, give_back_columns, im2col, take_columns, weight_from_rows, weight_rows, with_scratch,
};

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
mod tests;
