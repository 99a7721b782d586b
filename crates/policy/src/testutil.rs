//! Test helpers shared by the fused-op tests: a fused op's output and gradients are compared
//! with those of its composed candle reference.

use candle_core::backprop::GradStore;
use candle_core::{Result, Tensor};

/// How a gradient difference is measured against its tolerance.
#[derive(Clone, Copy, Debug)]
pub(crate) enum GradTol {
    /// `max |a - r| < tol`.
    Abs(f32),
    /// `max |a - r| / max(max |r|, 1) < tol`.
    Scaled(f32),
}

/// `max |a - b|` over all elements.
pub(crate) fn max_abs_diff(a: &Tensor, b: &Tensor) -> Result<f32> {
    (a - b)?.abs()?.max_all()?.to_scalar::<f32>()
}

/// Each named variable's gradient in `g` equals its gradient in `g_ref` within `tol`.
pub(crate) fn assert_grads_match(
    ctx: &str,
    g: &GradStore,
    g_ref: &GradStore,
    vars: &[(&str, &Tensor)],
    tol: GradTol,
) -> Result<()> {
    for &(name, t) in vars {
        let a = g
            .get(t)
            .unwrap_or_else(|| panic!("no gradient for {name} {ctx}"));
        let r = g_ref
            .get(t)
            .unwrap_or_else(|| panic!("no reference gradient for {name} {ctx}"));
        let (d, tol) = match tol {
            GradTol::Abs(tol) => (max_abs_diff(a, r)?, tol),
            GradTol::Scaled(tol) => {
                let scale = r.abs()?.max_all()?.to_scalar::<f32>()?.max(1.0);
                (max_abs_diff(a, r)? / scale, tol)
            }
        };
        assert!(d < tol, "gradient {name} {ctx}: {d}");
    }
    Ok(())
}

/// `y` equals `y_ref` within `fwd_tol` (max abs); after projecting both onto one random tensor
/// of their shape and running backward on each, every variable of `vars` has matching
/// gradients within `grad_tol`.
pub(crate) fn assert_matches_reference(
    ctx: &str,
    y: &Tensor,
    y_ref: &Tensor,
    vars: &[(&str, &Tensor)],
    fwd_tol: f32,
    grad_tol: GradTol,
) -> Result<()> {
    let d = max_abs_diff(y, y_ref)?;
    assert!(d < fwd_tol, "forward {ctx}: {d}");
    let proj = Tensor::randn(0f32, 1.0, y.shape(), y.device())?;
    let g = (y * &proj)?.sum_all()?.backward()?;
    let g_ref = (y_ref * &proj)?.sum_all()?.backward()?;
    assert_grads_match(ctx, &g, &g_ref, vars, grad_tol)
}
