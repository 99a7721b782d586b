//! The policy as `ppo` sees it: the [`ppo::ActorCritic`] adapter, which re-evaluates
//! minibatches of the rollout storage (buffers named by `runtime`'s encoder fields).

use std::sync::{Mutex, MutexGuard, PoisonError};

use candle_core::{Tensor, Var};
use candle_nn::VarMap;
use policy::{AuxShards, AuxTargets, Policy, PolicyInput};
use ppo::{ActorCritic, Evaluated, MiniBatch, ShardLink};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use runtime::{AuxField, ObsField};

/// The policy behind `ppo`'s [`ActorCritic`]: re-evaluates minibatches (with the config's
/// dropout) and adds the weighted auxiliary losses. The dropout / auxiliary subsample /
/// negatives RNG lives here (its state is
/// checkpointed through [`PolicyAdapter::rng_state`]).
pub struct PolicyAdapter {
    pub policy: Policy,
    pub varmap: VarMap,
    /// A mutex (not a `RefCell`) so the adapter can be shared with the rayon worker the PPO
    /// update runs on; never contended.
    rng: Mutex<ChaCha8Rng>,
    /// Whether minibatches carry the teacher's actions (`imitation.teacher` set): the
    /// imitation term is then computed and logged at every update, added to the loss with
    /// the weight of [`PolicyAdapter::set_imitation_coef`].
    imitate: bool,
    /// The imitation weight of the update in progress (f32 bits; set before each update).
    imitation_coef: std::sync::atomic::AtomicU32,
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
            imitate: false,
            imitation_coef: std::sync::atomic::AtomicU32::new(0),
        }
    }

    /// The adapter of a run that imitates a teacher (its storage has the
    /// [`AuxField::ExpertAction`] buffer).
    pub fn imitating(mut self, imitate: bool) -> Self {
        self.imitate = imitate;
        self
    }

    /// The imitation loss weight of the coming update (`ImitationConfig::coef_at`).
    pub fn set_imitation_coef(&self, coef: f32) {
        self.imitation_coef
            .store(coef.to_bits(), std::sync::atomic::Ordering::Relaxed);
    }

    fn imitation_coef(&self) -> f32 {
        f32::from_bits(
            self.imitation_coef
                .load(std::sync::atomic::Ordering::Relaxed),
        )
    }

    /// `mean_{t,n} ‖μ − a_teacher‖²` over the minibatch's `T × N` steps (the behaviour-cloning
    /// term of `runtime::ImitationConfig`).
    fn imitation_loss(out: &policy::EvalOutput, batch: &MiniBatch) -> ppo::Result<Tensor> {
        let t = batch.num_steps;
        let expert = batch
            .aux(AuxField::ExpertAction.name())?
            .narrow(0, 0, t)?
            .to_dtype(out.mean.dtype())?
            .to_device(out.mean.device())?;
        let expert = expert.reshape(out.mean.shape())?;
        Ok((&out.mean - &expert)?
            .sqr()?
            .sum_keepdim(candle_core::D::Minus1)?
            .mean_all()?)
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
        self.evaluate_with(batch, &mut self.rng(), None)
    }

    /// A data-parallel shard: the same pass, its dropout / subsample / negatives drawn from
    /// the shard's own generator (the adapter's, checkpointed, is left alone), its auxiliary
    /// losses normalised over the whole minibatch and CPC|A's negatives drawn from every
    /// shard's rows ([`Policy::aux_losses_sharded`]).
    fn evaluate_shard(
        &self,
        batch: &MiniBatch,
        rng: &mut ChaCha8Rng,
        link: &ShardLink<'_>,
    ) -> ppo::Result<Evaluated> {
        self.evaluate_with(batch, rng, Some(&Shards(link)))
    }

    fn shard_seeds(&self, n: usize) -> Vec<u64> {
        let mut rng = self.rng();
        (0..n).map(|_| rng.random()).collect()
    }

    fn named_vars(&self) -> Vec<(String, Var)> {
        runtime::named_vars(&self.varmap)
    }
}

impl PolicyAdapter {
    /// [`ActorCritic::evaluate`] with the randomness drawn from `rng` (dropout first, then the
    /// auxiliary losses' subsample and negatives); `shards`: a data-parallel shard's exchange.
    fn evaluate_with(
        &self,
        batch: &MiniBatch,
        rng: &mut ChaCha8Rng,
        shards: Option<&dyn AuxShards>,
    ) -> ppo::Result<Evaluated> {
        let t = batch.num_steps;
        let get = |name: &str| {
            batch
                .obs
                .iter()
                .find(|(n, _)| n == name)
                .map(|(_, x)| x.clone())
        };
        let input = PolicyInput {
            rgb: get(ObsField::Rgb.name()),
            depth: get(ObsField::Depth.name()),
            goal: batch.obs(ObsField::Goal.name())?.clone(),
            prev_action: batch.obs(ObsField::PrevAction.name())?.clone(),
            masks: batch.masks.clone(),
        };
        // the update pass is the network's training mode: the config's input/output dropout
        // (the reference's 0.1; none in the paper preset, which then draws nothing from the RNG)
        let out = self
            .policy
            .evaluate_actions_dropout(&input, &batch.hidden, &batch.actions, rng)
            .map_err(ppo::PpoError::model)?;
        let (aux_loss, mut aux_terms) = if self.policy.config().aux.is_empty() {
            (None, Vec::new())
        } else {
            let targets = AuxTargets {
                risk: Some(batch.aux(AuxField::Risk.name())?.narrow(0, 0, t)?),
                compass: Some(batch.aux(AuxField::Compass.name())?.narrow(0, 0, t)?),
            };
            let losses = self
                .policy
                .aux_losses_sharded(&out, &batch.actions, &batch.masks, &targets, rng, shards)
                .map_err(ppo::PpoError::model)?;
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
        let imitation_loss = if self.imitate {
            let l = Self::imitation_loss(&out, batch)?;
            let coef = self.imitation_coef();
            let weighted = (coef > 0.0)
                .then(|| l.affine(f64::from(coef), 0.0))
                .transpose()?;
            aux_terms.push(("imitation".to_string(), l));
            weighted
        } else {
            None
        };
        Ok(Evaluated {
            log_prob: out.log_prob,
            entropy: out.entropy,
            value: out.value,
            aux_loss,
            aux_terms,
            imitation_loss,
        })
    }
}

/// `ppo`'s shard link as the policy's auxiliary losses see it.
struct Shards<'a, 'b>(&'a ShardLink<'b>);

impl AuxShards for Shards<'_, '_> {
    fn index(&self) -> usize {
        self.0.index()
    }

    fn weight(&self) -> f64 {
        self.0.weight()
    }

    fn all_gather(&self, tensors: Vec<Tensor>) -> policy::Result<Vec<Vec<Tensor>>> {
        self.0
            .all_gather(tensors)
            .map_err(|e| policy::PolicyError::Shards(e.to_string()))
    }
}
