//! Fused element-wise ops on the CPU (bias add, ReLU) with one-pass backwards; candle's own ops
//! on a non-CPU device.

use candle_core::{CpuStorage, CustomOp2, Layout, Shape, Tensor};
use rayon::prelude::*;

use super::{f32_slice, is_cpu_f32};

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

/// `y[i] = max(y[i] + b[i mod C], 0)` in place: [`bias_add`] then [`relu`] in one pass, the
/// same two f32 operations per element (the fused convolution's epilogue).
pub(super) fn bias_relu_in_place(y: &mut [f32], b: &[f32]) {
    let c = b.len().max(1);
    // whole rows per chunk, so the bias lines up with each chunk's start
    let rows = (PAR_CHUNK / c).max(1) * c;
    y.par_chunks_mut(rows).for_each(|y| {
        for yr in y.chunks_exact_mut(c) {
            for (v, bb) in yr.iter_mut().zip(b) {
                *v = (*v + *bb).max(0.0);
            }
        }
    });
}

/// Sums of the `C` columns of a contiguous `(…, C)` tensor → `(C)`.
pub(super) struct ColSumOp(pub(super) usize);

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
pub(super) struct ReluBwdOp;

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::max_abs_diff;
    use candle_core::{DType, Device};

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
}
