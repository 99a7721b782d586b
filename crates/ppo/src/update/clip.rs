//! Global gradient-norm clipping and the optimizer step: on the device (one fused norm) or on
//! the host (DD-PPO's averaged gradients), with the variables named when a norm is not finite.

use candle_core::{DType, Tensor, Var};

use crate::{Adam, Communicator, Error, PpoConfig, Result};

/// The error for a non-finite gradient norm, naming the variables whose squared norms are not
/// finite (`sq[i]` of `vars[i]`).
pub(super) fn non_finite_gradient(vars: &[(String, Var)], sq: impl Iterator<Item = f64>) -> Error {
    let which: Vec<String> = vars
        .iter()
        .zip(sq)
        .filter(|(_, s)| !s.is_finite())
        .map(|((name, _), _)| name.clone())
        .collect();
    Error::NonFinite {
        what: format!(
            "gradient of {}",
            if which.is_empty() {
                "the model (norm overflow)".to_string()
            } else {
                which.join(", ")
            }
        ),
    }
}

/// `torch.nn.utils.clip_grad_norm_`'s coefficient: `max_norm / (norm + 1e-6)` when that is < 1.
pub(super) fn clip_scale(norm: f64, cfg: &PpoConfig) -> f32 {
    let coef = f64::from(cfg.max_grad_norm) / (norm + 1e-6);
    if coef < 1.0 { coef as f32 } else { 1.0 }
}

/// Backward: the gradients of `total` in the optimizer's (sorted) variable order, as f32, a
/// variable without one getting zeros.
pub(super) fn gradients(vars: &[(String, Var)], total: &Tensor) -> Result<Vec<Tensor>> {
    let store = total.backward()?;
    Ok(vars
        .iter()
        .map(|(_, v)| match store.get(v.as_tensor()) {
            Some(g) => g.to_dtype(DType::F32),
            None => v.as_tensor().zeros_like(),
        })
        .collect::<candle_core::Result<Vec<_>>>()?)
}

/// Norm, clipping and the Adam step with every tensor on the optimizer's device (one process,
/// device-resident moments): the only copy to the host is the vector of per-variable squared
/// norms. Returns the gradient norm before clipping.
pub(super) fn device_step(opt: &mut Adam, grads: Vec<Tensor>, cfg: &PpoConfig) -> Result<f64> {
    let sq = grads
        .iter()
        .map(|g| g.sqr()?.sum_all())
        .collect::<candle_core::Result<Vec<_>>>()?;
    let sq: Vec<f64> = Tensor::stack(&sq, 0)?
        .to_vec1::<f32>()?
        .into_iter()
        .map(f64::from)
        .collect();
    let norm = sq.iter().sum::<f64>().sqrt();
    if !norm.is_finite() {
        return Err(non_finite_gradient(opt.vars(), sq.into_iter()));
    }
    opt.step_tensors(&grads, clip_scale(norm, cfg))?;
    Ok(norm)
}

/// The gradients (`None` when this rank's loss had the non-finite terms `bad`) as host
/// buffers in the optimizer's (sorted) order: the averaging over ranks, the norm, the
/// clipping and the fused host Adam step (adam.rs) all run over them, with no per-variable
/// candle ops. Returns the gradient norm before clipping.
pub(super) fn host_step(
    opt: &mut Adam,
    grads: Option<Vec<Tensor>>,
    bad: Vec<String>,
    cfg: &PpoConfig,
    comm: &mut impl Communicator,
) -> Result<f64> {
    let vars = opt.vars();
    let grads = match grads {
        Some(g) if bad.is_empty() => Some(
            g.iter()
                .map(|g| g.flatten_all()?.to_vec1::<f32>())
                .collect::<candle_core::Result<Vec<_>>>()?,
        ),
        _ => None,
    };
    let local_bad = grads.is_none();
    let grads = grads.unwrap_or_default();
    let sq = |g: &[f32]| g.iter().map(|&x| f64::from(x) * f64::from(x)).sum::<f64>();

    let (grads, norm_sq): (Vec<Vec<f32>>, f64) = if comm.world_size() > 1 {
        // flat buffer: every gradient in the optimizer's (sorted) order, then a flag that is
        // non-zero when some rank had a non-finite loss, so that every rank fails together
        let total_len: usize = vars.iter().map(|(_, v)| v.elem_count()).sum();
        let mut buf = Vec::with_capacity(total_len + 1);
        if local_bad {
            buf.resize(total_len, 0.0);
        } else {
            for g in &grads {
                buf.extend_from_slice(g);
            }
        }
        buf.push(if local_bad { 1.0 } else { 0.0 });
        comm.allreduce_mean_f32(&mut buf)?;
        if buf[total_len] != 0.0 {
            return Err(Error::NonFinite {
                what: if local_bad {
                    bad.join(", ")
                } else {
                    "loss on another rank".into()
                },
            });
        }
        let mut out = Vec::with_capacity(vars.len());
        let mut off = 0;
        let mut norm_sq = 0.0f64;
        for (_, v) in vars {
            let n = v.elem_count();
            let sl = &buf[off..off + n];
            norm_sq += sq(sl);
            out.push(sl.to_vec());
            off += n;
        }
        (out, norm_sq)
    } else {
        if local_bad {
            return Err(Error::NonFinite {
                what: bad.join(", "),
            });
        }
        let norm_sq = grads.iter().map(|g| sq(g)).sum();
        (grads, norm_sq)
    };
    let norm = norm_sq.sqrt();
    if !norm.is_finite() {
        return Err(non_finite_gradient(vars, grads.iter().map(|g| sq(g))));
    }
    let slices: Vec<&[f32]> = grads.iter().map(Vec::as_slice).collect();
    opt.step_host(&slices, clip_scale(norm, cfg))?;
    Ok(norm)
}
