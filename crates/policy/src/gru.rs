//! GRU cells with PyTorch's gate order `(r, z, n)`:
//! `r = σ(W_ir x + b_ir + W_hr h + b_hr)`, `z = σ(W_iz x + b_iz + W_hz h + b_hz)`,
//! `n = tanh(W_in x + b_in + r ⊙ (W_hn h + b_hn))`, `h' = (1 − z) ⊙ n + z ⊙ h`.
//!
//! The input projections of a whole sequence are one matrix product; only the recurrent product
//! runs per step. Several beliefs fed the same input share that product (`GruStack`).

use candle_core::{D, Tensor};
use candle_nn::VarBuilder;
use candle_nn::ops::sigmoid;

fn init(hidden: usize) -> candle_nn::Init {
    let b = 1.0 / (hidden as f64).sqrt();
    candle_nn::Init::Uniform { lo: -b, up: b }
}

/// One GRU update from precomputed input gates `gi = W_ih x + b_ih` and hidden gates
/// `gh = W_hh h + b_hh` (both `…, 3H`).
pub(crate) fn gru_cell(gi: &Tensor, gh: &Tensor, h: &Tensor) -> candle_core::Result<Tensor> {
    let hs = h.dim(D::Minus1)?;
    let r = sigmoid(&(gi.narrow(D::Minus1, 0, hs)? + gh.narrow(D::Minus1, 0, hs)?)?)?;
    let z = sigmoid(&(gi.narrow(D::Minus1, hs, hs)? + gh.narrow(D::Minus1, hs, hs)?)?)?;
    let n =
        (gi.narrow(D::Minus1, 2 * hs, hs)? + (r * gh.narrow(D::Minus1, 2 * hs, hs)?)?)?.tanh()?;
    // h' = n + z (h - n)
    &n + (z * (h - &n)?)?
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
