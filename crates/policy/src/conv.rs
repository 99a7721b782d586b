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

/// Largest column buffer (f32 elements) built at once: 16 Mi floats = 64 MiB.
const MAX_COLS_ELEMS: usize = 16 << 20;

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
                        for kx in 0..g.kw {
                            let ix = (ox * g.stride + kx) as isize - g.pad as isize;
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
                        for kx in 0..g.kw {
                            let ix = (ox * g.stride + kx) as isize - g.pad as isize;
                            if ix < 0 || ix >= g.w as isize {
                                continue;
                            }
                            let s = (iy * g.w + ix as usize) * g.c;
                            let r = &row[(ky * g.kw + kx) * g.c..(ky * g.kw + kx + 1) * g.c];
                            for (d, v) in dst[s..s + g.c].iter_mut().zip(r) {
                                *d += *v;
                            }
                        }
                    }
                }
            }
        });
}

fn f32_slice<'a>(s: &'a CpuStorage, l: &Layout) -> candle_core::Result<&'a [f32]> {
    let data = s.as_slice::<f32>()?;
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&data[a..b]),
        None => candle_core::bail!("im2col conv: expected a contiguous f32 tensor"),
    }
}

/// `x (N,H,W,C)` → columns `(N*OH*OW, KH*KW*C)`, no autograd (used inside backward passes).
struct Im2ColOp(ConvGeom);

impl candle_core::CustomOp1 for Im2ColOp {
    fn name(&self) -> &'static str {
        "im2col-nhwc"
    }
    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let x = f32_slice(s, l)?;
        let n = l.dims()[0];
        let rows = n * self.0.rows_per_image();
        let mut cols = vec![0f32; rows * self.0.k()];
        im2col(&self.0, x, &mut cols);
        Ok((CpuStorage::F32(cols), Shape::from((rows, self.0.k()))))
    }
}

/// Columns `(N*OH*OW, KH*KW*C)` → `x (N,H,W,C)` by summation, no autograd.
struct Col2ImOp(ConvGeom);

impl candle_core::CustomOp1 for Col2ImOp {
    fn name(&self) -> &'static str {
        "col2im-nhwc"
    }
    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let cols = f32_slice(s, l)?;
        let g = self.0;
        let n = l.dims()[0] / g.rows_per_image();
        let mut x = vec![0f32; n * g.h * g.w * g.c];
        col2im(&g, cols, &mut x);
        Ok((CpuStorage::F32(x), Shape::from((n, g.h, g.w, g.c))))
    }
}

/// The convolution itself: `(x NHWC, wmat (K, Cout))` → `y (N, OH, OW, Cout)`.
struct ConvOp {
    geom: ConvGeom,
    /// False for a network's first layer: its input is data, so `col2im` is skipped.
    input_grad: bool,
}

impl ConvOp {
    fn cols(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let g = self.geom;
        if g.is_pointwise() {
            let n = x.dim(0)?;
            x.reshape((n * g.h * g.w, g.c))
        } else {
            x.apply_op1_no_bwd(&Im2ColOp(g))
        }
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
        let g = self.geom;
        let x = f32_slice(s1, l1)?;
        let w = f32_slice(s2, l2)?;
        let n = l1.dims()[0];
        let cout = l2.dims()[1];
        let (oh, ow) = g.out_hw();
        let rpi = g.rows_per_image();
        let wt = Tensor::from_slice(w, (g.k(), cout), &Device::Cpu)?;
        let mut out = Vec::with_capacity(n * rpi * cout);
        let chunk = g.chunk(n);
        let img_in = g.h * g.w * g.c;
        let mut cols = Vec::new();
        for start in (0..n).step_by(chunk) {
            let len = chunk.min(n - start);
            let xs = &x[start * img_in..(start + len) * img_in];
            let lhs = if g.is_pointwise() {
                Tensor::from_slice(xs, (len * rpi, g.k()), &Device::Cpu)?
            } else {
                cols.resize(len * rpi * g.k(), 0.0);
                im2col(&g, xs, &mut cols);
                Tensor::from_slice(&cols, (len * rpi, g.k()), &Device::Cpu)?
            };
            let y = lhs.matmul(&wt)?;
            out.extend_from_slice(&y.flatten_all()?.to_vec1::<f32>()?);
        }
        Ok((CpuStorage::F32(out), Shape::from((n, oh, ow, cout))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        wmat: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let g = self.geom;
        let n = x.dim(0)?;
        let cout = wmat.dim(1)?;
        let rpi = g.rows_per_image();
        let grad = grad.contiguous()?;
        let x = x.contiguous()?;
        let chunk = g.chunk(n);
        let mut gw: Option<Tensor> = None;
        let mut gx = Vec::new();
        let wt = wmat.t()?;
        for start in (0..n).step_by(chunk) {
            let len = chunk.min(n - start);
            let gy = grad.narrow(0, start, len)?.reshape((len * rpi, cout))?;
            let cols = self.cols(&x.narrow(0, start, len)?)?;
            let gwc = cols.t()?.matmul(&gy)?;
            gw = Some(match gw {
                None => gwc,
                Some(acc) => (acc + gwc)?,
            });
            if self.input_grad {
                let gcols = gy.matmul(&wt)?;
                let gxc = if g.is_pointwise() {
                    gcols.reshape((len, g.h, g.w, g.c))?
                } else {
                    gcols.apply_op1_no_bwd(&Col2ImOp(g))?
                };
                gx.push(gxc);
            }
        }
        let gx = if self.input_grad {
            Some(Tensor::cat(&gx, 0)?)
        } else {
            None
        };
        Ok((gx, gw))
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
            // (Cout, Cin, KH, KW) -> (KH, KW, Cin, Cout) -> (K, Cout), matching im2col's order.
            let wmat = self
                .weight
                .permute((2, 3, 1, 0))?
                .contiguous()?
                .reshape((geom.k(), self.weight.dim(0)?))?;
            x.contiguous()?.apply_op2(
                &wmat,
                ConvOp {
                    geom,
                    input_grad: self.input_grad,
                },
            )?
        } else {
            x.permute((0, 3, 1, 2))?
                .conv2d(&self.weight, self.pad, self.stride, 1, 1)?
                .permute((0, 2, 3, 1))?
        };
        match &self.bias {
            Some(b) => y.broadcast_add(b),
            None => Ok(y),
        }
    }
}

/// Non-overlapping `k × k` max pooling on `N, H, W, C` (kernel == stride, odd remainders dropped).
pub(crate) fn max_pool_nhwc(x: &Tensor, k: usize) -> candle_core::Result<Tensor> {
    let (n, h, w, c) = x.dims4()?;
    let (oh, ow) = (h / k, w / k);
    x.narrow(1, 0, oh * k)?
        .narrow(2, 0, ow * k)?
        .reshape((n * oh, k, ow, k, c))?
        .max_keepdim(3)?
        .max_keepdim(1)?
        .reshape((n, oh, ow, c))
}

/// Non-overlapping `k × k` average pooling on `N, H, W, C` (as `F.avg_pool2d(x, k)`).
pub(crate) fn avg_pool_nhwc(x: &Tensor, k: usize) -> candle_core::Result<Tensor> {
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
}

impl Module for GroupNormNhwc {
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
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

#[cfg(test)]
mod tests {
    use super::*;
    use candle_nn::VarMap;

    /// The im2col convolution and its gradients equal candle's own `conv2d` (NCHW).
    #[test]
    fn im2col_conv_matches_candle_conv2d_and_gradients() -> candle_core::Result<()> {
        let dev = Device::Cpu;
        for &(k, s, p, cin, cout) in &[
            (3, 1, 1, 3, 4),
            (3, 2, 1, 2, 5),
            (1, 2, 0, 3, 2),
            (4, 2, 0, 2, 3),
            (1, 1, 0, 3, 2),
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
                candle_core::Var::from_tensor(&Tensor::randn(0f32, 1.0, (2, cin, 7, 7), &dev)?)?;
            let x_nhwc = xn.permute((0, 2, 3, 1))?;
            let y = conv.forward(&x_nhwc)?;
            let y_ref = xn
                .conv2d(&conv.weight, p, s, 1, 1)?
                .broadcast_add(&conv.bias.clone().unwrap().reshape((1, cout, 1, 1))?)?
                .permute((0, 2, 3, 1))?;
            let diff = (&y - &y_ref)?.abs()?.max_all()?.to_scalar::<f32>()?;
            assert!(diff < 1e-4, "forward k{k} s{s} p{p}: {diff}");
            let wproj = Tensor::randn(0f32, 1.0, y.shape(), &dev)?;
            let g1 = (y * &wproj)?.sum_all()?.backward()?;
            let g2 = (y_ref * &wproj)?.sum_all()?.backward()?;
            for t in [xn.as_tensor(), &conv.weight] {
                let a = g1.get(t).unwrap();
                let b = g2.get(t).unwrap();
                let d = (a - b)?.abs()?.max_all()?.to_scalar::<f32>()?;
                assert!(d < 1e-3, "gradient k{k} s{s} p{p}: {d}");
            }
        }
        Ok(())
    }
}
