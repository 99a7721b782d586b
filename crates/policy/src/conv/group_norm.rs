//! Group normalisation on `N, H, W, C`: a fused op with its own backward on the CPU, the candle
//! composition on a non-CPU device.

use candle_core::{CpuStorage, DType, Layout, Module, Shape, Tensor};
use candle_nn::VarBuilder;
use rayon::prelude::*;

use super::f32_slice;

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
    use crate::testutil::{GradTol, assert_matches_reference};
    use candle_core::Device;
    use candle_nn::VarMap;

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
}
