//! Adam over candle `Var`s with state that can be saved and restored.
//!
//! candle's `AdamW` keeps its moments private, so a checkpoint could not resume it exactly;
//! this one follows PyTorch's `torch.optim.Adam` update (no weight decay):
//! `m ← β₁m + (1−β₁)g`, `v ← β₂v + (1−β₂)g²`,
//! `p ← p − (lr / (1−β₁ᵗ)) · m / (√v / √(1−β₂ᵗ) + ε)`.
//!
//! The moments live in host `f32` buffers and one step is one fused loop per variable over
//! host slices (gradient scaled by the clipping coefficient, both moments, the parameter),
//! instead of about ten candle ops (each allocating a tensor) per variable: the policies have
//! many small tensors (the quickstart's 70 tensors hold 365 k values), so per-op overhead, not
//! arithmetic, was the cost.

use candle_core::{DType, Tensor, Var};
use serde::{Deserialize, Serialize};

use crate::{Error, PpoConfig, Result};

/// Adam hyper-parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AdamConfig {
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
}

impl From<&PpoConfig> for AdamConfig {
    fn from(c: &PpoConfig) -> Self {
        Self {
            lr: c.lr,
            beta1: c.beta1,
            beta2: c.beta2,
            eps: c.eps,
        }
    }
}

/// The optimizer's state: step count and both moments per parameter (by name).
#[derive(Debug, Clone)]
pub struct AdamState {
    pub step: u64,
    pub exp_avg: Vec<(String, Tensor)>,
    pub exp_avg_sq: Vec<(String, Tensor)>,
}

/// Adam over named f32 variables, kept sorted by name so that every process (and every run)
/// sees the same parameter order.
#[derive(Debug)]
pub struct Adam {
    vars: Vec<(String, Var)>,
    exp_avg: Vec<Vec<f32>>,
    exp_avg_sq: Vec<Vec<f32>>,
    step: u64,
    cfg: AdamConfig,
}

impl Adam {
    /// Zero moments for every variable. Names must be unique; variables must be f32.
    pub fn new(mut vars: Vec<(String, Var)>, cfg: AdamConfig) -> Result<Self> {
        vars.sort_by(|a, b| a.0.cmp(&b.0));
        if let Some(w) = vars.windows(2).find(|w| w[0].0 == w[1].0) {
            return Err(Error::invalid(
                "optimizer variables",
                format!("name {:?} used twice", w[0].0),
            ));
        }
        if vars.is_empty() {
            return Err(Error::invalid(
                "optimizer variables",
                "no variables to optimise",
            ));
        }
        for (name, v) in &vars {
            if v.dtype() != DType::F32 {
                return Err(Error::invalid(
                    format!("variable {name:?}"),
                    format!("dtype {:?}, only f32 is supported", v.dtype()),
                ));
            }
        }
        let zeros: Vec<Vec<f32>> = vars
            .iter()
            .map(|(_, v)| vec![0.0; v.elem_count()])
            .collect();
        Ok(Self {
            exp_avg: zeros.clone(),
            exp_avg_sq: zeros,
            vars,
            step: 0,
            cfg,
        })
    }

    /// The variables, sorted by name: the order [`step`](Self::step) expects gradients in.
    pub fn vars(&self) -> &[(String, Var)] {
        &self.vars
    }

    pub fn config(&self) -> &AdamConfig {
        &self.cfg
    }

    /// Sets the learning rate (linear decay).
    pub fn set_lr(&mut self, lr: f64) {
        self.cfg.lr = lr;
    }

    /// Optimizer steps taken.
    pub fn step_count(&self) -> u64 {
        self.step
    }

    /// One Adam step; `grads[i]` is the gradient of `vars()[i]` (same shape).
    pub fn step(&mut self, grads: &[Tensor]) -> Result<()> {
        if grads.len() != self.vars.len() {
            return Err(Error::shape(
                "gradients",
                format!("{} tensors", self.vars.len()),
                grads.len(),
            ));
        }
        for ((name, var), g) in self.vars.iter().zip(grads) {
            if g.dims() != var.dims() {
                return Err(Error::shape(
                    format!("gradient of {name:?}"),
                    format!("{:?}", var.dims()),
                    format!("{:?}", g.dims()),
                ));
            }
        }
        let host = grads
            .iter()
            .map(|g| g.flatten_all()?.to_dtype(DType::F32)?.to_vec1::<f32>())
            .collect::<candle_core::Result<Vec<_>>>()?;
        let slices: Vec<&[f32]> = host.iter().map(Vec::as_slice).collect();
        self.step_host(&slices, 1.0)
    }

    /// One Adam step from host gradients: `grads[i]` holds the gradient of `vars()[i]`
    /// flattened (row-major), multiplied by `scale` before use (the grad-norm clipping
    /// coefficient, 1 for none).
    pub fn step_host(&mut self, grads: &[&[f32]], scale: f32) -> Result<()> {
        if grads.len() != self.vars.len() {
            return Err(Error::shape(
                "gradients",
                format!("{} tensors", self.vars.len()),
                grads.len(),
            ));
        }
        for ((name, var), g) in self.vars.iter().zip(grads) {
            if g.len() != var.elem_count() {
                return Err(Error::shape(
                    format!("gradient of {name:?}"),
                    format!("{} values ({:?})", var.elem_count(), var.dims()),
                    g.len(),
                ));
            }
        }
        let t = self.step + 1;
        let AdamConfig {
            lr,
            beta1,
            beta2,
            eps,
        } = self.cfg;
        let bc1 = 1.0 - beta1.powf(t as f64);
        let bc2 = 1.0 - beta2.powf(t as f64);
        let step_size = (lr / bc1) as f32;
        let inv_sqrt_bc2 = (1.0 / bc2.sqrt()) as f32;
        let (b1, b2) = (beta1 as f32, beta2 as f32);
        let (c1, c2) = ((1.0 - beta1) as f32, (1.0 - beta2) as f32);
        let eps = eps as f32;
        let mut new_m = Vec::with_capacity(grads.len());
        let mut new_v = Vec::with_capacity(grads.len());
        let mut new_p = Vec::with_capacity(grads.len());
        for (i, ((_, var), g)) in self.vars.iter().zip(grads).enumerate() {
            let mut p = var.as_tensor().flatten_all()?.to_vec1::<f32>()?;
            let mut m = self.exp_avg[i].clone();
            let mut v = self.exp_avg_sq[i].clone();
            for (((p, m), v), &g) in p.iter_mut().zip(&mut m).zip(&mut v).zip(g.iter()) {
                let g = g * scale;
                *m = b1 * *m + c1 * g;
                *v = b2 * *v + c2 * (g * g);
                let denom = v.sqrt() * inv_sqrt_bc2 + eps;
                *p -= step_size * (*m / denom);
            }
            new_p.push(Tensor::from_vec(p, var.dims(), var.device())?);
            new_m.push(m);
            new_v.push(v);
        }
        // every tensor computed before anything is written: a failure leaves the state as it was
        for ((_, var), p) in self.vars.iter().zip(&new_p) {
            var.set(p)?;
        }
        self.exp_avg = new_m;
        self.exp_avg_sq = new_v;
        self.step = t;
        Ok(())
    }

    /// A copy of the state (step count and moments).
    pub fn state(&self) -> AdamState {
        let named = |ts: &[Vec<f32>]| -> Vec<(String, Tensor)> {
            self.vars
                .iter()
                .zip(ts)
                .map(|((n, var), t)| {
                    // same element count and f32 by construction: from_slice cannot fail
                    let t = Tensor::from_slice(t, var.dims(), &candle_core::Device::Cpu)
                        .expect("moment buffer matches its variable");
                    (n.clone(), t)
                })
                .collect()
        };
        AdamState {
            step: self.step,
            exp_avg: named(&self.exp_avg),
            exp_avg_sq: named(&self.exp_avg_sq),
        }
    }

    /// Restores a saved state; every variable must have its moments, with matching shapes.
    pub fn load_state(&mut self, state: &AdamState) -> Result<()> {
        let pick = |which: &str, saved: &[(String, Tensor)]| -> Result<Vec<Vec<f32>>> {
            if saved.len() != self.vars.len() {
                return Err(Error::shape(
                    format!("optimizer {which}"),
                    format!("{} tensors", self.vars.len()),
                    saved.len(),
                ));
            }
            self.vars
                .iter()
                .map(|(name, var)| {
                    let t = saved
                        .iter()
                        .find(|(n, _)| n == name)
                        .map(|(_, t)| t)
                        .ok_or_else(|| {
                            Error::invalid(
                                format!("optimizer {which}"),
                                format!("no entry for variable {name:?}"),
                            )
                        })?;
                    if t.dims() != var.dims() {
                        return Err(Error::shape(
                            format!("optimizer {which} of {name:?}"),
                            format!("{:?}", var.dims()),
                            format!("{:?}", t.dims()),
                        ));
                    }
                    Ok(t.flatten_all()?.to_dtype(DType::F32)?.to_vec1::<f32>()?)
                })
                .collect()
        };
        let m = pick("exp_avg", &state.exp_avg)?;
        let v = pick("exp_avg_sq", &state.exp_avg_sq)?;
        self.exp_avg = m;
        self.exp_avg_sq = v;
        self.step = state.step;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    /// Two steps by hand, PyTorch's formula, scalar parameter.
    #[test]
    fn matches_a_hand_computed_adam_step() {
        let dev = Device::Cpu;
        let p = Var::from_slice(&[1.0f32, -2.0], 2, &dev).unwrap();
        let cfg = AdamConfig {
            lr: 0.1,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        };
        let mut opt = Adam::new(vec![("p".into(), p.clone())], cfg).unwrap();
        let gs = [[0.5f64, -1.0], [0.25, 2.0]];
        let mut expect = [1.0f64, -2.0];
        let (mut m, mut v) = ([0.0f64; 2], [0.0f64; 2]);
        for (t, g) in gs.iter().enumerate() {
            let t = t as i32 + 1;
            for i in 0..2 {
                m[i] = 0.9 * m[i] + 0.1 * g[i];
                v[i] = 0.999 * v[i] + 0.001 * g[i] * g[i];
                let denom = v[i].sqrt() / (1.0 - 0.999f64.powi(t)).sqrt() + 1e-8;
                expect[i] -= 0.1 / (1.0 - 0.9f64.powi(t)) * m[i] / denom;
            }
            let gt = Tensor::from_slice(&[g[0] as f32, g[1] as f32], 2, &dev).unwrap();
            opt.step(&[gt]).unwrap();
        }
        let got = p.as_tensor().to_vec1::<f32>().unwrap();
        for i in 0..2 {
            assert!(
                (got[i] as f64 - expect[i]).abs() < 1e-6,
                "{got:?} vs {expect:?}"
            );
        }
        assert_eq!(opt.step_count(), 2);
    }

    #[test]
    fn rejects_duplicate_names_and_wrong_gradient_shapes() {
        let dev = Device::Cpu;
        let a = Var::zeros(3, DType::F32, &dev).unwrap();
        let cfg = AdamConfig {
            lr: 0.1,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        };
        assert!(Adam::new(vec![("a".into(), a.clone()), ("a".into(), a.clone())], cfg).is_err());
        let mut opt = Adam::new(vec![("a".into(), a)], cfg).unwrap();
        let g = Tensor::zeros(4, DType::F32, &dev).unwrap();
        assert!(matches!(opt.step(&[g]), Err(Error::Shape { .. })));
        assert_eq!(opt.step_count(), 0);
    }
}
