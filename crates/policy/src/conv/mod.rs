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
//!
//! Submodules, one per seam: `im2col` (the convolution and its GEMMs), `elementwise` (bias add,
//! ReLU), `pool` (max and average pooling), `group_norm`, and `images` (observation images to one
//! channels-last tensor). The helpers below are shared by their custom ops.

mod elementwise;
mod group_norm;
mod im2col;
mod images;
mod pool;

use candle_core::{CpuStorage, DType, Layout, Tensor};

pub(crate) use elementwise::relu;
pub(crate) use group_norm::GroupNormNhwc;
pub(crate) use im2col::{Conv2d, ConvSpec};
pub(crate) use images::{images_nhwc, images_nhwc_composed};
pub(crate) use pool::{avg_pool_nhwc, max_pool_nhwc};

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

fn is_cpu_f32(x: &Tensor) -> bool {
    x.device().is_cpu() && x.dtype() == DType::F32
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Module};
    use candle_nn::{VarBuilder, VarMap};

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
}
