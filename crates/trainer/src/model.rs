//! The policy as `ppo` sees it: seeded initialisation (`policy::build_seeded`), the
//! [`ppo::ActorCritic`] adapter, and the conversion of rollout buffers into
//! [`policy::PolicyInput`].

use std::sync::{Mutex, MutexGuard, PoisonError};

use candle_core::{DType, Device, Tensor, Var};
use candle_nn::VarMap;
use policy::{AuxTargets, Policy, PolicyConfig, PolicyInput};
use ppo::{ActorCritic, BufferSpec, Evaluated, MiniBatch};
use rand_chacha::ChaCha8Rng;

/// Observation buffer names in the rollout storage, in this order.
pub const OBS_RGB: &str = "rgb";
pub const OBS_DEPTH: &str = "depth";
pub const OBS_GOAL: &str = "goal";
pub const OBS_PREV_ACTION: &str = "prev_action";
/// Auxiliary target buffer names.
pub const AUX_RISK: &str = "risk";
pub const AUX_COMPASS: &str = "compass";

/// Builds the policy with weights drawn from `seed` (same seed → same weights, any machine):
/// [`policy::build_seeded`].
pub fn build_policy(
    cfg: &PolicyConfig,
    seed: u64,
    device: &Device,
) -> policy::Result<(VarMap, Policy)> {
    policy::build_seeded(cfg, seed, device)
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
    /// A mutex (not a `RefCell`) so the adapter can be shared with the rayon worker the PPO
    /// update runs on; never contended.
    rng: Mutex<ChaCha8Rng>,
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
            rng: Mutex::new(rng),
        }
    }

    /// The RNG; a panic elsewhere cannot leave it half-updated, so a poisoned lock is taken.
    fn rng(&self) -> MutexGuard<'_, ChaCha8Rng> {
        self.rng.lock().unwrap_or_else(PoisonError::into_inner)
    }

    pub fn rng_state(&self) -> ppo::RngState {
        ppo::RngState::capture(&self.rng())
    }

    pub fn set_rng(&self, rng: ChaCha8Rng) {
        *self.rng() = rng;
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
                    &mut self.rng(),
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
/// parameters. Used by the DD-PPO sync check, and written into every checkpoint's metadata
/// (`params_hash`), where [`verify_weights`] checks it on load.
pub fn params_hash(vars: &[(String, Var)]) -> candle_core::Result<u64> {
    let mut sorted: Vec<(&str, &Tensor)> = vars
        .iter()
        .map(|(n, v)| (n.as_str(), v.as_tensor()))
        .collect();
    sorted.sort_by(|a, b| a.0.cmp(b.0));
    let mut h = Fnv::default();
    for (name, t) in sorted {
        h.named(name, &t.flatten_all()?.to_vec1::<f32>()?);
    }
    Ok(h.0)
}

/// FNV-1a over names and f32 bits.
struct Fnv(u64);

impl Default for Fnv {
    fn default() -> Self {
        Self(0xcbf2_9ce4_8422_2325)
    }
}

impl Fnv {
    fn named(&mut self, name: &str, values: &[f32]) {
        let mut eat = |b: u8| {
            self.0 ^= u64::from(b);
            self.0 = self.0.wrapping_mul(0x0100_0000_01b3);
        };
        name.bytes().for_each(&mut eat);
        for x in values {
            x.to_bits().to_le_bytes().into_iter().for_each(&mut eat);
        }
    }
}

/// Checks a trainer checkpoint's weights as loaded (`tensors`, by name, and the optimizer's
/// moments when given): every value finite, and the weights' [`params_hash`] equal to
/// `expected` (the metadata's `params_hash`). The reason on failure, e.g. flipped data bytes
/// or NaN weights; the caller names the file.
pub fn verify_weights(
    tensors: &std::collections::BTreeMap<String, Tensor>,
    optimizer: Option<&ppo::AdamState>,
    expected: u64,
) -> Result<(), String> {
    let mut h = Fnv::default();
    for (name, t) in tensors {
        let v = finite_values(name, t)?;
        h.named(name, &v);
    }
    if let Some(st) = optimizer {
        for (kind, moments) in [("exp_avg", &st.exp_avg), ("exp_avg_sq", &st.exp_avg_sq)] {
            for (name, t) in moments {
                finite_values(&format!("optimizer.{kind}.{name}"), t)?;
            }
        }
    }
    if h.0 != expected {
        return Err(format!(
            "weights do not match their params_hash (computed {:016x}, stored {expected:016x}): \
             the file is corrupt",
            h.0
        ));
    }
    Ok(())
}

/// Every value of every tensor is finite (the reason, naming the tensor, otherwise).
pub(crate) fn check_finite(
    tensors: &std::collections::BTreeMap<String, Tensor>,
) -> Result<(), String> {
    for (name, t) in tensors {
        finite_values(name, t)?;
    }
    Ok(())
}

/// `t`'s values as f32, when all are finite.
fn finite_values(name: &str, t: &Tensor) -> Result<Vec<f32>, String> {
    let v = t
        .flatten_all()
        .and_then(|t| t.to_dtype(DType::F32))
        .and_then(|t| t.to_vec1::<f32>())
        .map_err(|e| format!("tensor {name:?}: {e}"))?;
    match v.iter().filter(|x| !x.is_finite()).count() {
        0 => Ok(v),
        bad => Err(format!(
            "tensor {name:?} holds {bad} non-finite value(s) of {}",
            v.len()
        )),
    }
}
