//! GRU cells with PyTorch's gate order `(r, z, n)`:
//! `r = σ(W_ir x + b_ir + W_hr h + b_hr)`, `z = σ(W_iz x + b_iz + W_hz h + b_hz)`,
//! `n = tanh(W_in x + b_in + r ⊙ (W_hn h + b_hn))`, `h' = (1 − z) ⊙ n + z ⊙ h`.
//!
//! The input projections of a whole sequence are one matrix product; only the recurrent product
//! runs per step. Several beliefs fed the same input share that product (`GruStack`).

use candle_core::{CpuStorage, CustomOp2, CustomOp3, D, DType, Layout, Shape, Tensor};
use candle_nn::VarBuilder;
use candle_nn::ops::sigmoid;

fn init(hidden: usize) -> candle_nn::Init {
    let b = 1.0 / (hidden as f64).sqrt();
    candle_nn::Init::Uniform { lo: -b, up: b }
}

/// One GRU update from precomputed input gates `gi = W_ih x + b_ih` and hidden gates
/// `gh = W_hh h + b_hh` (both `…, 3H`). On the CPU (f32) this is one fused op with its own
/// backward ([`GruCellOp`]) instead of ~12 small candle ops, each with its own backward.
pub(crate) fn gru_cell(gi: &Tensor, gh: &Tensor, h: &Tensor) -> candle_core::Result<Tensor> {
    if h.device().is_cpu() && [gi, gh, h].iter().all(|t| t.dtype() == DType::F32) {
        let hs = h.dim(D::Minus1)?;
        if gi.dims() != gh.dims()
            || gi.dim(D::Minus1)? != 3 * hs
            || gi.dims()[..gi.rank() - 1] != h.dims()[..h.rank() - 1]
        {
            candle_core::bail!(
                "gru cell: gates {:?}/{:?} do not match the state {:?}",
                gi.dims(),
                gh.dims(),
                h.dims()
            );
        }
        gi.contiguous()?
            .apply_op3(&gh.contiguous()?, &h.contiguous()?, GruCellOp)
    } else {
        gru_cell_composed(gi, gh, h)
    }
}

/// [`gru_cell`] composed of candle ops (any device; the reference of the tests).
fn gru_cell_composed(gi: &Tensor, gh: &Tensor, h: &Tensor) -> candle_core::Result<Tensor> {
    let hs = h.dim(D::Minus1)?;
    let r = sigmoid(&(gi.narrow(D::Minus1, 0, hs)? + gh.narrow(D::Minus1, 0, hs)?)?)?;
    let z = sigmoid(&(gi.narrow(D::Minus1, hs, hs)? + gh.narrow(D::Minus1, hs, hs)?)?)?;
    let n =
        (gi.narrow(D::Minus1, 2 * hs, hs)? + (r * gh.narrow(D::Minus1, 2 * hs, hs)?)?)?.tanh()?;
    // h' = n + z (h - n)
    &n + (z * (h - &n)?)?
}

fn sig(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

fn f32s<'a>(s: &'a CpuStorage, l: &Layout) -> candle_core::Result<&'a [f32]> {
    crate::conv::contiguous_f32("gru cell", s, l)
}

/// Gates of one row: `(r, z, n)` from the row's `gi`, `gh` (3H each).
fn gates(gi: &[f32], gh: &[f32], j: usize, hs: usize) -> (f32, f32, f32) {
    let r = sig(gi[j] + gh[j]);
    let z = sig(gi[hs + j] + gh[hs + j]);
    let n = (gi[2 * hs + j] + r * gh[2 * hs + j]).tanh();
    (r, z, n)
}

/// Fused GRU cell `(gi, gh, h)` → `h'` (see [`gru_cell`]).
struct GruCellOp;

impl CustomOp3 for GruCellOp {
    fn name(&self) -> &'static str {
        "gru-cell"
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
        let (gi, gh, h) = (f32s(s1, l1)?, f32s(s2, l2)?, f32s(s3, l3)?);
        let hs = *l3.dims().last().unwrap_or(&1);
        let mut out = vec![0f32; h.len()];
        for (((o, hr), gir), ghr) in out
            .chunks_exact_mut(hs)
            .zip(h.chunks_exact(hs))
            .zip(gi.chunks_exact(3 * hs))
            .zip(gh.chunks_exact(3 * hs))
        {
            for j in 0..hs {
                let (_, z, n) = gates(gir, ghr, j, hs);
                o[j] = n + z * (hr[j] - n);
            }
        }
        Ok((CpuStorage::F32(out), l3.shape().clone()))
    }

    fn bwd(
        &self,
        gi: &Tensor,
        gh: &Tensor,
        h: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let inputs = Tensor::cat(&[gi.flatten_all()?, gh.flatten_all()?, h.flatten_all()?], 0)?;
        let packed =
            inputs.apply_op2_no_bwd(&grad.contiguous()?, &GruCellBwdOp(h.dims().to_vec()))?;
        let (ng, nh) = (gi.elem_count(), h.elem_count());
        Ok((
            Some(packed.narrow(0, 0, ng)?.reshape(gi.shape())?),
            Some(packed.narrow(0, ng, ng)?.reshape(gh.shape())?),
            Some(packed.narrow(0, 2 * ng, nh)?.reshape(h.shape())?),
        ))
    }
}

/// Backward of [`GruCellOp`]: `([gi, gh, h] flattened, dh')` → `[dgi, dgh, dh]` flattened.
struct GruCellBwdOp(Vec<usize>);

impl CustomOp2 for GruCellBwdOp {
    fn name(&self) -> &'static str {
        "gru-cell-bwd"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let all = f32s(s1, l1)?;
        let g = f32s(s2, l2)?;
        let hs = *self.0.last().unwrap_or(&1);
        let nh = g.len();
        let ng = 3 * nh;
        let (gi, rest) = all.split_at(ng);
        let (gh, h) = rest.split_at(ng);
        let mut out = vec![0f32; 2 * ng + nh];
        let (dgi, rest) = out.split_at_mut(ng);
        let (dgh, dh) = rest.split_at_mut(ng);
        let rows = nh / hs.max(1);
        for i in 0..rows {
            let (gir, ghr) = (
                &gi[i * 3 * hs..(i + 1) * 3 * hs],
                &gh[i * 3 * hs..(i + 1) * 3 * hs],
            );
            let (dgir, dghr) = (
                &mut dgi[i * 3 * hs..(i + 1) * 3 * hs],
                &mut dgh[i * 3 * hs..(i + 1) * 3 * hs],
            );
            for j in 0..hs {
                let (r, z, n) = gates(gir, ghr, j, hs);
                let (hv, gv) = (h[i * hs + j], g[i * hs + j]);
                dh[i * hs + j] = gv * z;
                let da_n = gv * (1.0 - z) * (1.0 - n * n);
                let da_z = gv * (hv - n) * z * (1.0 - z);
                let da_r = da_n * ghr[2 * hs + j] * r * (1.0 - r);
                dgir[j] = da_r;
                dghr[j] = da_r;
                dgir[hs + j] = da_z;
                dghr[hs + j] = da_z;
                dgir[2 * hs + j] = da_n;
                dghr[2 * hs + j] = da_n * r;
            }
        }
        let len = out.len();
        Ok((CpuStorage::F32(out), Shape::from(len)))
    }
}

/// A single-layer GRU, PyTorch tensor names (`weight_ih_l0`, …).
#[derive(Debug, Clone)]
pub(crate) struct Gru {
    w_ih: Tensor,
    w_hh: Tensor,
    b_ih: Tensor,
    b_hh: Tensor,
}

impl Gru {
    pub fn new(input: usize, hidden: usize, vb: VarBuilder) -> candle_core::Result<Self> {
        Ok(Self {
            w_ih: vb.get_with_hints((3 * hidden, input), "weight_ih_l0", init(hidden))?,
            w_hh: vb.get_with_hints((3 * hidden, hidden), "weight_hh_l0", init(hidden))?,
            b_ih: vb.get_with_hints(3 * hidden, "bias_ih_l0", init(hidden))?,
            b_hh: vb.get_with_hints(3 * hidden, "bias_hh_l0", init(hidden))?,
        })
    }

    /// Input gates of `x (…, input)` → `(…, 3H)`.
    pub fn input_gates(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        x.broadcast_matmul(&self.w_ih.t()?)?
            .broadcast_add(&self.b_ih)
    }

    /// One step from input gates `gi (M, 3H)` and state `h (M, H)`.
    pub fn step(&self, gi: &Tensor, h: &Tensor) -> candle_core::Result<Tensor> {
        let gh = h.matmul(&self.w_hh.t()?)?.broadcast_add(&self.b_hh)?;
        gru_cell(gi, &gh, h)
    }
}

/// `B` parallel single-layer GRUs fed the same input (the beliefs of the state encoder), stored
/// stacked: `weight_ih (B, 3H, in)`, `weight_hh (B, 3H, H)`, `bias_ih/bias_hh (B, 3H)`.
#[derive(Debug, Clone)]
pub(crate) struct GruStack {
    w_ih: Tensor,
    w_hh: Tensor,
    b_ih: Tensor,
    b_hh: Tensor,
    beliefs: usize,
    hidden: usize,
}

impl GruStack {
    pub fn new(
        beliefs: usize,
        input: usize,
        hidden: usize,
        vb: VarBuilder,
    ) -> candle_core::Result<Self> {
        Ok(Self {
            w_ih: vb.get_with_hints((beliefs, 3 * hidden, input), "weight_ih", init(hidden))?,
            w_hh: vb.get_with_hints((beliefs, 3 * hidden, hidden), "weight_hh", init(hidden))?,
            b_ih: vb.get_with_hints((beliefs, 3 * hidden), "bias_ih", init(hidden))?,
            b_hh: vb.get_with_hints((beliefs, 3 * hidden), "bias_hh", init(hidden))?,
            beliefs,
            hidden,
        })
    }

    /// Input gates of `x (L, in)` for every belief → `(L, B, 3H)`.
    pub fn input_gates(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let l = x.dim(0)?;
        let in_dim = x.dim(1)?;
        let w = self
            .w_ih
            .reshape((self.beliefs * 3 * self.hidden, in_dim))?;
        x.matmul(&w.t()?)?
            .broadcast_add(&self.b_ih.flatten_all()?)?
            .reshape((l, self.beliefs, 3 * self.hidden))
    }

    /// One step: `gi (B, N, 3H)`, `h (B, N, H)` → `(B, N, H)`.
    pub fn step(&self, gi: &Tensor, h: &Tensor) -> candle_core::Result<Tensor> {
        let gh = h
            .matmul(&self.w_hh.transpose(1, 2)?)?
            .broadcast_add(&self.b_hh.unsqueeze(1)?)?;
        gru_cell(gi, &gh, h)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::{GradTol, assert_matches_reference};
    use candle_core::{Device, Var};

    /// The fused cell and its gradients (gi, gh, h) equal the candle composition.
    #[test]
    fn fused_gru_cell_matches_composition_and_gradients() -> candle_core::Result<()> {
        let dev = Device::Cpu;
        for dims in [vec![3usize, 5], vec![2, 4, 7]] {
            let hs = *dims.last().unwrap();
            let mut gdims = dims.clone();
            *gdims.last_mut().unwrap() = 3 * hs;
            let gi = Var::from_tensor(&Tensor::randn(0f32, 1.5, gdims.as_slice(), &dev)?)?;
            let gh = Var::from_tensor(&Tensor::randn(0f32, 1.5, gdims.as_slice(), &dev)?)?;
            let h = Var::from_tensor(&Tensor::randn(0f32, 1.0, dims.as_slice(), &dev)?)?;
            let y = gru_cell(&gi, &gh, &h)?;
            let y_ref = gru_cell_composed(&gi, &gh, &h)?;
            assert_matches_reference(
                &format!("{dims:?}"),
                &y,
                &y_ref,
                &[
                    ("gi", gi.as_tensor()),
                    ("gh", gh.as_tensor()),
                    ("h", h.as_tensor()),
                ],
                1e-5,
                GradTol::Abs(1e-5),
            )?;
        }
        Ok(())
    }
}
