//! The policy as `ppo` sees it: seeded initialisation, the [`ppo::ActorCritic`] adapter, and
//! the conversion of rollout buffers into [`policy::PolicyInput`].

use std::cell::RefCell;

use candle_core::{DType, Device, Shape, Tensor, Var};
use candle_nn::var_builder::SimpleBackend;
use candle_nn::{Init, VarBuilder, VarMap};
use policy::{AuxTargets, Policy, PolicyConfig, PolicyInput};
use ppo::{ActorCritic, BufferSpec, Evaluated, MiniBatch};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// Observation buffer names in the rollout storage, in this order.
pub const OBS_RGB: &str = "rgb";
pub const OBS_DEPTH: &str = "depth";
pub const OBS_GOAL: &str = "goal";
pub const OBS_PREV_ACTION: &str = "prev_action";
/// Auxiliary target buffer names.
pub const AUX_RISK: &str = "risk";
pub const AUX_COMPASS: &str = "compass";

/// FNV-1a: a hash that is the same in every process and build (unlike `DefaultHasher`).
fn fnv1a(s: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in s.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// A `VarMap` whose new variables are drawn from a `ChaCha8Rng` seeded by `(seed, name)`,
/// honouring candle's init hints: candle's own CPU RNG cannot be seeded, so two runs with the
/// same seed would otherwise start from different weights.
struct SeededVarMap {
    map: VarMap,
    seed: u64,
}

fn draw(init: Init, shape: &Shape, rng: &mut ChaCha8Rng) -> Vec<f32> {
    let n = shape.elem_count();
    let uniform = |lo: f64, up: f64, rng: &mut ChaCha8Rng| -> Vec<f32> {
        (0..n).map(|_| rng.random_range(lo..up) as f32).collect()
    };
    let normal = |mean: f64, std: f64, rng: &mut ChaCha8Rng| -> Vec<f32> {
        (0..n)
            .map(|_| {
                let z: f64 = StandardNormal.sample(rng);
                (mean + std * z) as f32
            })
            .collect()
    };
    match init {
        Init::Const(c) => vec![c as f32; n],
        Init::Uniform { lo, up } if lo < up => uniform(lo, up, rng),
        Init::Uniform { lo, .. } => vec![lo as f32; n],
        Init::Randn { mean, stdev } => normal(mean, stdev, rng),
        Init::Kaiming {
            dist,
            fan,
            non_linearity,
        } => {
            let std = non_linearity.gain() / (fan.for_shape(shape) as f64).sqrt();
            match dist {
                candle_nn::init::NormalOrUniform::Uniform => {
                    let b = 3f64.sqrt() * std;
                    uniform(-b, b, rng)
                }
                candle_nn::init::NormalOrUniform::Normal => normal(0.0, std, rng),
            }
        }
    }
}

impl SimpleBackend for SeededVarMap {
    fn get(
        &self,
        s: Shape,
        name: &str,
        h: Init,
        dtype: DType,
        dev: &Device,
    ) -> candle_core::Result<Tensor> {
        let mut data = self
            .map
            .data()
            .lock()
            .map_err(|_| candle_core::Error::Msg("variable map lock poisoned".into()))?;
        if let Some(v) = data.get(name) {
            let t = v.as_tensor();
            if t.shape() != &s {
                candle_core::bail!("variable {name}: shape {:?} asked, {:?} held", s, t.shape());
            }
            return Ok(t.clone());
        }
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed ^ fnv1a(name));
        let values = draw(h, &s, &mut rng);
        let var = Var::from_tensor(&Tensor::from_vec(values, s, dev)?.to_dtype(dtype)?)?;
        let t = var.as_tensor().clone();
        data.insert(name.to_string(), var);
        Ok(t)
    }

    fn get_unchecked(
        &self,
        name: &str,
        _dtype: DType,
        _dev: &Device,
    ) -> candle_core::Result<Tensor> {
        let data = self
            .map
            .data()
            .lock()
            .map_err(|_| candle_core::Error::Msg("variable map lock poisoned".into()))?;
        data.get(name)
            .map(|v| v.as_tensor().clone())
            .ok_or_else(|| candle_core::Error::Msg(format!("variable {name} not found")))
    }

    fn contains_tensor(&self, name: &str) -> bool {
        self.map
            .data()
            .lock()
            .map(|d| d.contains_key(name))
            .unwrap_or(false)
    }
}

/// Builds the policy with weights drawn from `seed` (same seed → same weights, any machine).
pub fn build_policy(
    cfg: &PolicyConfig,
    seed: u64,
    device: &Device,
) -> policy::Result<(VarMap, Policy)> {
    let map = VarMap::new();
    let backend = SeededVarMap {
        map: map.clone(),
        seed,
    };
    let vb = VarBuilder::from_backend(Box::new(backend), DType::F32, device.clone());
    let policy = Policy::new(cfg, vb)?;
    Ok((map, policy))
}

/// Every variable of `map`, by name, sorted.
pub fn named_vars(map: &VarMap) -> Vec<(String, Var)> {
    let data = map.data().lock().unwrap_or_else(|p| p.into_inner());
    let mut v: Vec<(String, Var)> = data.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

/// Storage buffers for a policy config: images channels-last `[H, W, C]` in [0, 1].
pub fn obs_specs(cfg: &PolicyConfig) -> Vec<BufferSpec> {
    let (h, w) = cfg.image_size;
    let mut v = Vec::new();
    if cfg.rgb {
        v.push(BufferSpec::new(OBS_RGB, &[h, w, 3]));
    }
    if cfg.depth {
        v.push(BufferSpec::new(OBS_DEPTH, &[h, w, 1]));
    }
    v.push(BufferSpec::new(OBS_GOAL, &[policy::GOAL_DIM]));
    v.push(BufferSpec::new(OBS_PREV_ACTION, &[policy::ACTION_DIM]));
    v
}

/// Auxiliary target buffers (always both; a model without those tasks ignores them).
pub fn aux_specs(compass_sectors: usize) -> Vec<BufferSpec> {
    vec![
        BufferSpec::new(AUX_RISK, &[1]),
        BufferSpec::new(AUX_COMPASS, &[compass_sectors]),
    ]
}

/// `PolicyInput` for one acting step from the storage's current rows (N envs).
pub fn step_input(
    specs: &[BufferSpec],
    rows: &[&[f32]],
    masks: &[f32],
    device: &Device,
) -> candle_core::Result<PolicyInput> {
    let n = masks.len();
    let mut input = PolicyInput {
        rgb: None,
        depth: None,
        goal: Tensor::zeros((n, policy::GOAL_DIM), DType::F32, device)?,
        prev_action: Tensor::zeros((n, policy::ACTION_DIM), DType::F32, device)?,
        masks: Tensor::from_slice(masks, (n, 1), device)?,
    };
    for (spec, row) in specs.iter().zip(rows) {
        let mut dims = vec![n];
        dims.extend_from_slice(&spec.shape);
        let t = Tensor::from_slice(row, dims, device)?;
        match spec.name.as_str() {
            OBS_RGB => input.rgb = Some(t),
            OBS_DEPTH => input.depth = Some(t),
            OBS_GOAL => input.goal = t,
            OBS_PREV_ACTION => input.prev_action = t,
            _ => {}
        }
    }
    Ok(input)
}

/// The policy behind `ppo`'s [`ActorCritic`]: re-evaluates minibatches and adds the weighted
/// auxiliary losses. The auxiliary subsample / negatives RNG lives here (its state is
/// checkpointed through [`PolicyAdapter::rng_state`]).
pub struct PolicyAdapter {
    pub policy: Policy,
    pub varmap: VarMap,
    rng: RefCell<ChaCha8Rng>,
}

impl std::fmt::Debug for PolicyAdapter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PolicyAdapter").finish_non_exhaustive()
    }
}

impl PolicyAdapter {
    pub fn new(policy: Policy, varmap: VarMap, rng: ChaCha8Rng) -> Self {
        Self {
            policy,
            varmap,
            rng: RefCell::new(rng),
        }
    }

    pub fn rng_state(&self) -> ppo::RngState {
        ppo::RngState::capture(&self.rng.borrow())
    }

    pub fn set_rng(&self, rng: ChaCha8Rng) {
        *self.rng.borrow_mut() = rng;
    }
}

impl ActorCritic for PolicyAdapter {
    fn evaluate(&self, batch: &MiniBatch) -> ppo::Result<Evaluated> {
        let t = batch.num_steps;
        let get = |name: &str| {
            batch
                .obs
                .iter()
                .find(|(n, _)| n == name)
                .map(|(_, x)| x.clone())
        };
        let input = PolicyInput {
            rgb: get(OBS_RGB),
            depth: get(OBS_DEPTH),
            goal: batch.obs(OBS_GOAL)?.clone(),
            prev_action: batch.obs(OBS_PREV_ACTION)?.clone(),
            masks: batch.masks.clone(),
        };
        let out = self
            .policy
            .evaluate_actions(&input, &batch.hidden, &batch.actions)
            .map_err(ppo::Error::model)?;
        let (aux_loss, aux_terms) = if self.policy.config().aux.is_empty() {
            (None, Vec::new())
        } else {
            let targets = AuxTargets {
                risk: Some(batch.aux(AUX_RISK)?.narrow(0, 0, t)?),
                compass: Some(batch.aux(AUX_COMPASS)?.narrow(0, 0, t)?),
            };
            let losses = self
                .policy
                .aux_losses(
                    &out,
                    &batch.actions,
                    &batch.masks,
                    &targets,
                    &mut self.rng.borrow_mut(),
                )
                .map_err(ppo::Error::model)?;
            let mut total: Option<Tensor> = None;
            let mut terms = Vec::with_capacity(losses.len());
            for (task, loss, coef) in losses {
                let w = loss.affine(coef, 0.0)?;
                total = Some(match total {
                    Some(acc) => (acc + w)?,
                    None => w,
                });
                terms.push((task.name().to_string(), loss));
            }
            (total, terms)
        };
        Ok(Evaluated {
            log_prob: out.log_prob,
            entropy: out.entropy,
            value: out.value,
            aux_loss,
            aux_terms,
        })
    }

    fn named_vars(&self) -> Vec<(String, Var)> {
        named_vars(&self.varmap)
    }
}

/// A hash of the parameters' bits (sorted by name): equal hashes ⇔ (almost surely) equal
/// parameters. Used by the DD-PPO sync check.
pub fn params_hash(vars: &[(String, Var)]) -> candle_core::Result<u64> {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |b: u8| {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    };
    let mut sorted: Vec<&(String, Var)> = vars.iter().collect();
    sorted.sort_by(|a, b| a.0.cmp(&b.0));
    for (name, v) in sorted {
        name.bytes().for_each(&mut eat);
        for x in v.as_tensor().flatten_all()?.to_vec1::<f32>()? {
            x.to_bits().to_le_bytes().into_iter().for_each(&mut eat);
        }
    }
    Ok(h)
}
