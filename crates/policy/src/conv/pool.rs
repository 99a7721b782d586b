//! Non-overlapping max and average pooling on `N, H, W, C`: one fused op each on the CPU, candle
//! compositions on a non-CPU device.

use candle_core::{CpuStorage, CustomOp2, Layout, Shape, Tensor};
use rayon::prelude::*;

use super::{f32_slice, is_cpu_f32};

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::{GradTol, assert_matches_reference};
    use candle_core::Device;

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
