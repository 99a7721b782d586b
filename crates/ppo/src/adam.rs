//! Adam over candle `Var`s with state that can be saved and restored.
//!
//! candle's `AdamW` keeps its moments private, so a checkpoint could not resume it exactly;
//! this one follows PyTorch's `torch.optim.Adam` update (no weight decay):
//! `m ← β₁m + (1−β₁)g`, `v ← β₂v + (1−β₂)g²`,
//! `p ← p − (lr / (1−β₁ᵗ)) · m / (√v / √(1−β₂ᵗ) + ε)`.
//!
//! Where the moments live follows the variables ([`Moments`]). For CPU variables they are host
//! `f32` buffers and one step is one fused loop per variable over host slices (gradient scaled
//! by the clipping coefficient, both moments, the parameter), instead of about ten candle ops
//! (each allocating a tensor) per variable: the policies have many small tensors (the
//! quickstart's 70 tensors hold 365 k values), so per-op overhead, not arithmetic, was the
//! cost. For variables on another device (CUDA) the moments are tensors on that device and the
//! step is the same arithmetic as candle ops there: nothing crosses to the host. Both give the
//! same values (on the CPU bit for bit, checked by a test).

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
    moments: Moments,
    step: u64,
    cfg: AdamConfig,
}

/// Both moments of every variable (`m`, `v`), in the variables' order.
#[derive(Debug, Clone)]
enum Moments {
    /// Host buffers: every variable is on the CPU (one fused loop per variable).
    Host { m: Vec<Vec<f32>>, v: Vec<Vec<f32>> },
    /// Tensors on each variable's device (a GPU): the step never leaves the device.
    Device { m: Vec<Tensor>, v: Vec<Tensor> },
}

/// The step's scalars, from the step number and the config.
#[derive(Debug, Clone, Copy)]
struct StepCoefs {
    step_size: f32,
    inv_sqrt_bc2: f32,
    b1: f32,
    b2: f32,
    c1: f32,
    c2: f32,
    eps: f32,
}

impl StepCoefs {
    fn new(cfg: &AdamConfig, t: u64) -> Self {
        let bc1 = 1.0 - cfg.beta1.powf(t as f64);
        let bc2 = 1.0 - cfg.beta2.powf(t as f64);
        Self {
            step_size: (cfg.lr / bc1) as f32,
            inv_sqrt_bc2: (1.0 / bc2.sqrt()) as f32,
            b1: cfg.beta1 as f32,
            b2: cfg.beta2 as f32,
            c1: (1.0 - cfg.beta1) as f32,
            c2: (1.0 - cfg.beta2) as f32,
            eps: cfg.eps as f32,
        }
    }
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
        let on_host = vars.iter().all(|(_, v)| v.device().is_cpu());
        let moments = Self::zero_moments(&vars, on_host)?;
        Ok(Self {
            moments,
            vars,
            step: 0,
            cfg,
        })
    }

    /// Zero moments, as host buffers or as tensors on each variable's device.
    fn zero_moments(vars: &[(String, Var)], on_host: bool) -> Result<Moments> {
        Ok(if on_host {
            let zeros: Vec<Vec<f32>> = vars
                .iter()
                .map(|(_, v)| vec![0.0; v.elem_count()])
                .collect();
            Moments::Host {
                m: zeros.clone(),
                v: zeros,
            }
        } else {
            let zeros = vars
                .iter()
                .map(|(_, v)| v.as_tensor().zeros_like())
                .collect::<candle_core::Result<Vec<_>>>()?;
            Moments::Device {
                m: zeros.clone(),
                v: zeros,
            }
        })
    }

    /// [`Adam::new`] with the moments as tensors on the variables' device even where that is
    /// the CPU: the path a GPU takes, for tests on a machine without one.
    #[cfg(test)]
    pub(crate) fn new_device_resident(vars: Vec<(String, Var)>, cfg: AdamConfig) -> Result<Self> {
        let mut opt = Self::new(vars, cfg)?;
        opt.moments = Self::zero_moments(&opt.vars, false)?;
        Ok(opt)
    }

    /// True when the moments are tensors on the variables' device (any non-CPU device): then
    /// [`step_tensors`](Self::step_tensors) runs without a host copy, and callers should keep
    /// their gradients on the device too.
    pub fn is_device_resident(&self) -> bool {
        matches!(self.moments, Moments::Device { .. })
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
        self.step_tensors(grads, 1.0)
    }

    /// One Adam step from gradient tensors scaled by `scale` (the grad-norm clipping
    /// coefficient, 1 for none); `grads[i]` is the gradient of `vars()[i]`, same shape. With
    /// device-resident moments the gradients stay where they are; with host moments they are
    /// copied to the host once.
    pub fn step_tensors(&mut self, grads: &[Tensor], scale: f32) -> Result<()> {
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
        if self.is_device_resident() {
            return self.step_device(grads, scale);
        }
        let host = grads
            .iter()
            .map(|g| g.flatten_all()?.to_dtype(DType::F32)?.to_vec1::<f32>())
            .collect::<candle_core::Result<Vec<_>>>()?;
        let slices: Vec<&[f32]> = host.iter().map(Vec::as_slice).collect();
        self.step_host(&slices, scale)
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
        let Moments::Host {
            m: exp_avg,
            v: exp_avg_sq,
        } = &self.moments
        else {
            // device-resident moments: one upload per gradient, then the device step
            let grads = self
                .vars
                .iter()
                .zip(grads)
                .map(|((_, var), g)| Tensor::from_slice(g, var.dims(), var.device()))
                .collect::<candle_core::Result<Vec<_>>>()?;
            return self.step_device(&grads, scale);
        };
        let t = self.step + 1;
        let StepCoefs {
            step_size,
            inv_sqrt_bc2,
            b1,
            b2,
            c1,
            c2,
            eps,
        } = StepCoefs::new(&self.cfg, t);
        let mut new_m = Vec::with_capacity(grads.len());
        let mut new_v = Vec::with_capacity(grads.len());
        let mut new_p = Vec::with_capacity(grads.len());
        for (i, ((_, var), g)) in self.vars.iter().zip(grads).enumerate() {
            let mut p = var.as_tensor().flatten_all()?.to_vec1::<f32>()?;
            let mut m = exp_avg[i].clone();
            let mut v = exp_avg_sq[i].clone();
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
        self.moments = Moments::Host { m: new_m, v: new_v };
        self.step = t;
        Ok(())
    }

    /// The step as candle ops on each variable's device, in the host loop's order of
    /// operations (so the CPU gives the same bits): `g·s`, `β₁m + (1−β₁)g`, `β₂v + (1−β₂)g²`,
    /// `p − a·(m / (√v·b + ε))`. Shapes are checked by the callers.
    fn step_device(&mut self, grads: &[Tensor], scale: f32) -> Result<()> {
        let Moments::Device {
            m: exp_avg,
            v: exp_avg_sq,
        } = &self.moments
        else {
            return Err(Error::invalid(
                "optimizer state",
                "host moments given to the device step",
            ));
        };
        let t = self.step + 1;
        let k = StepCoefs::new(&self.cfg, t);
        let f = f64::from;
        let mut new_m = Vec::with_capacity(grads.len());
        let mut new_v = Vec::with_capacity(grads.len());
        let mut new_p = Vec::with_capacity(grads.len());
        for (((_, var), g), (m, v)) in self
            .vars
            .iter()
            .zip(grads)
            .zip(exp_avg.iter().zip(exp_avg_sq))
        {
            let g = g.to_dtype(DType::F32)?;
            let g = if scale == 1.0 {
                g
            } else {
                g.affine(f(scale), 0.0)?
            };
            let m = (m.affine(f(k.b1), 0.0)? + g.affine(f(k.c1), 0.0)?)?;
            let v = (v.affine(f(k.b2), 0.0)? + g.sqr()?.affine(f(k.c2), 0.0)?)?;
            let denom = v.sqrt()?.affine(f(k.inv_sqrt_bc2), f(k.eps))?;
            let p = (var.as_tensor() - (&m / denom)?.affine(f(k.step_size), 0.0)?)?;
            new_p.push(p);
            new_m.push(m);
            new_v.push(v);
        }
        // every tensor computed before anything is written: a failure leaves the state as it was
        for ((_, var), p) in self.vars.iter().zip(&new_p) {
            var.set(p)?;
        }
        self.moments = Moments::Device { m: new_m, v: new_v };
        self.step = t;
        Ok(())
    }

    /// A copy of the state (step count and moments): CPU tensors for host moments, the
    /// device's own (immutable) tensors for device-resident ones, so no copy crosses the bus.
    pub fn state(&self) -> AdamState {
        let host = |ts: &[Vec<f32>]| -> Vec<(String, Tensor)> {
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
        let device = |ts: &[Tensor]| -> Vec<(String, Tensor)> {
            self.vars
                .iter()
                .zip(ts)
                .map(|((n, _), t)| (n.clone(), t.clone()))
                .collect()
        };
        let (exp_avg, exp_avg_sq) = match &self.moments {
            Moments::Host { m, v } => (host(m), host(v)),
            Moments::Device { m, v } => (device(m), device(v)),
        };
        AdamState {
            step: self.step,
            exp_avg,
            exp_avg_sq,
        }
    }

    /// Restores a saved state; every variable must have its moments, with matching shapes.
    pub fn load_state(&mut self, state: &AdamState) -> Result<()> {
        let pick = |which: &str, saved: &[(String, Tensor)]| -> Result<Vec<Tensor>> {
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
                    Ok(t.to_dtype(DType::F32)?)
                })
                .collect()
        };
        let m = pick("exp_avg", &state.exp_avg)?;
        let v = pick("exp_avg_sq", &state.exp_avg_sq)?;
        self.moments = match self.moments {
            Moments::Host { .. } => {
                let host = |ts: Vec<Tensor>| {
                    ts.iter()
                        .map(|t| t.flatten_all()?.to_vec1::<f32>())
                        .collect::<candle_core::Result<Vec<_>>>()
                };
                Moments::Host {
                    m: host(m)?,
                    v: host(v)?,
                }
            }
            Moments::Device { .. } => {
                let on_device = |ts: Vec<Tensor>| {
                    self.vars
                        .iter()
                        .zip(ts)
                        .map(|((_, var), t)| t.to_device(var.device()))
                        .collect::<candle_core::Result<Vec<_>>>()
                };
                Moments::Device {
                    m: on_device(m)?,
                    v: on_device(v)?,
                }
            }
        };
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

    /// The device-resident step (the path a GPU takes, here on the CPU) gives the host loop's
    /// parameters and moments bit for bit, with and without clipping, and the two kinds of
    /// state load into each other.
    #[test]
    fn device_resident_step_equals_the_host_step_bit_for_bit() -> Result<()> {
        use rand::{Rng, SeedableRng};
        let dev = Device::Cpu;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let shapes: [&[usize]; 3] = [&[3, 4], &[5], &[2, 1, 3]];
        let mut init = |s: &[usize]| -> Vec<f32> {
            (0..s.iter().product::<usize>())
                .map(|_| rng.random_range(-1.0..1.0))
                .collect()
        };
        let values: Vec<Vec<f32>> = shapes.iter().map(|s| init(s)).collect();
        let vars = |values: &[Vec<f32>]| -> Result<Vec<(String, Var)>> {
            Ok(values
                .iter()
                .zip(shapes)
                .enumerate()
                .map(|(i, (v, s))| Ok((format!("v{i}"), Var::from_slice(v, s, &dev)?)))
                .collect::<candle_core::Result<Vec<_>>>()?)
        };
        let cfg = AdamConfig {
            lr: 0.01,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        };
        let mut host = Adam::new(vars(&values)?, cfg)?;
        let mut device = Adam::new_device_resident(vars(&values)?, cfg)?;
        assert!(!host.is_device_resident() && device.is_device_resident());
        let params = |o: &Adam| -> Result<Vec<Vec<f32>>> {
            Ok(o.vars()
                .iter()
                .map(|(_, v)| v.as_tensor().flatten_all()?.to_vec1::<f32>())
                .collect::<candle_core::Result<Vec<_>>>()?)
        };
        let moments = |st: &AdamState| -> Result<Vec<Vec<f32>>> {
            Ok(st
                .exp_avg
                .iter()
                .chain(&st.exp_avg_sq)
                .map(|(_, t)| t.flatten_all()?.to_vec1::<f32>())
                .collect::<candle_core::Result<Vec<_>>>()?)
        };
        for (step, scale) in [1.0f32, 0.37, 1.0, 0.05].into_iter().enumerate() {
            let grads = shapes
                .iter()
                .map(|s| {
                    let g: Vec<f32> = (0..s.iter().product::<usize>())
                        .map(|_| rng.random_range(-2.0..2.0))
                        .collect();
                    Tensor::from_vec(g, *s, &dev)
                })
                .collect::<candle_core::Result<Vec<_>>>()?;
            host.step_tensors(&grads, scale)?;
            // host slices into the device-resident optimizer: uploaded, then the device step
            if step % 2 == 0 {
                device.step_tensors(&grads, scale)?;
            } else {
                let flat = grads
                    .iter()
                    .map(|g| g.flatten_all()?.to_vec1::<f32>())
                    .collect::<candle_core::Result<Vec<_>>>()?;
                let slices: Vec<&[f32]> = flat.iter().map(Vec::as_slice).collect();
                device.step_host(&slices, scale)?;
            }
            assert!(
                params(&host)? == params(&device)?,
                "parameters after step {step}"
            );
            assert!(
                moments(&host.state())? == moments(&device.state())?,
                "moments after step {step}"
            );
        }
        // states cross over: host state into a device-resident optimizer and back
        let mut device2 = Adam::new_device_resident(vars(&values)?, cfg)?;
        device2.load_state(&host.state())?;
        assert!(device2.is_device_resident());
        assert_eq!(moments(&device2.state())?, moments(&host.state())?);
        let mut host2 = Adam::new(vars(&values)?, cfg)?;
        host2.load_state(&device.state())?;
        assert_eq!(moments(&host2.state())?, moments(&device.state())?);
        assert_eq!(host2.step_count(), 4);
        Ok(())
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
