//! PPO / DD-PPO hyper-parameters (SPEC §7).

use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// PPO hyper-parameters. `Default` carries the paper's values (SPEC §7); where the paper is
/// silent the values follow habitat-lab's PPO/DD-PPO (`use_clipped_value_loss`,
/// `use_normalized_advantage`, `sync_frac`, the 0.25 short-rollout threshold).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PpoConfig {
    /// PPO ratio clip ε (also the value-clip range when `use_clipped_value_loss`).
    pub clip_param: f32,
    /// Passes over each rollout.
    pub ppo_epoch: usize,
    /// Minibatches per epoch; the environments are split into this many groups.
    pub num_mini_batch: usize,
    /// Rollout length T (steps per environment per update).
    pub num_steps: usize,
    /// Discount γ.
    pub gamma: f32,
    /// GAE λ (habitat's `tau`).
    pub gae_lambda: f32,
    /// Generalised advantage estimation; `false` gives discounted Monte-Carlo returns.
    pub use_gae: bool,
    /// Adam learning rate.
    pub lr: f64,
    /// Adam ε.
    pub eps: f64,
    /// Adam β₁.
    pub beta1: f64,
    /// Adam β₂.
    pub beta2: f64,
    /// Global gradient-norm clip.
    pub max_grad_norm: f32,
    /// Weight of the value loss.
    pub value_loss_coef: f32,
    /// Weight of the entropy bonus.
    pub entropy_coef: f32,
    /// Multiplier on the model's auxiliary loss (which arrives already weighted per task, e.g.
    /// 0.05 for Risk/Compass/CPC|A and 0.1 for GID, SPEC §6); 1.0 keeps those weights.
    pub aux_loss_coef: f32,
    /// Clip the value prediction around the rollout's value, as habitat (`true`).
    pub use_clipped_value_loss: bool,
    /// Normalise advantages to zero mean / unit std over the whole rollout (over all ranks in
    /// DD-PPO), as habitat's PPO default.
    pub use_normalized_advantage: bool,
    /// Decay the learning rate linearly to 0 over training (see [`PpoConfig::schedule`]).
    pub use_linear_lr_decay: bool,
    /// Decay the clip parameter linearly to 0 over training (see [`PpoConfig::schedule`]).
    pub use_linear_clip_decay: bool,
    /// DD-PPO preemption: stragglers stop collecting when more than `sync_frac` × world size
    /// ranks have finished their rollout (habitat's `num_done > sync_frac * world_size`).
    pub sync_frac: f32,
    /// DD-PPO preemption only applies once this fraction of the rollout is collected.
    pub short_rollout_frac: f32,
    /// **+** Partial-episode bootstrapping: a step that ends its episode by the time limit
    /// (neither success nor a collision) gets `γ · V` added to its reward, `V` the value the
    /// policy gave that step's observation, so a timeout is not scored as a terminal state
    /// (Pardo et al., "Time limits in reinforcement learning", 2018). The value of the last
    /// observation stands for the one the timeout cut off a step later. Off (`false`) in every
    /// preset: neither the paper nor habitat does it.
    pub bootstrap_timeouts: bool,
    /// **+** Data-parallel minibatches: each minibatch's environment sequences are split into
    /// this many shards, each evaluated and differentiated at once on its own one-thread pool
    /// (its GEMMs unsplit), and the shards' gradients summed before clipping and Adam. Each
    /// shard's loss is weighted by its share of the minibatch's samples, so the per-sample
    /// means (surrogate, value, entropy, imitation) are the unsharded ones; a model's own
    /// normalisers (the auxiliary losses' masked means) are then per shard. The model draws
    /// each shard's randomness from a generator seeded by the update's RNG
    /// ([`crate::ActorCritic::evaluate_shard`]). 1 = off (every preset); the shard count is
    /// capped by the minibatch's environments. Same result on any machine load, not the
    /// same bits as 1 (another summation order and other random draws).
    pub data_parallel: usize,
}

impl Default for PpoConfig {
    fn default() -> Self {
        Self {
            clip_param: 0.1,
            ppo_epoch: 4,
            num_mini_batch: 2,
            num_steps: 128,
            gamma: 0.99,
            gae_lambda: 0.95,
            use_gae: true,
            lr: 2.5e-4,
            eps: 1e-5,
            beta1: 0.9,
            beta2: 0.999,
            max_grad_norm: 0.5,
            value_loss_coef: 0.5,
            entropy_coef: 0.01,
            aux_loss_coef: 1.0,
            use_clipped_value_loss: true,
            use_normalized_advantage: true,
            use_linear_lr_decay: false,
            use_linear_clip_decay: false,
            sync_frac: 0.6,
            short_rollout_frac: 0.25,
            bootstrap_timeouts: false,
            data_parallel: 1,
        }
    }
}

impl PpoConfig {
    /// The authors' reference (`RL.PPO` of `full.yaml` / `baseline.yaml` in
    /// EnricoCancelli/ProximitySocialNav): the paper's values, with the auxiliary losses
    /// weighted `aux_loss_coef = 2.0` on top of their per-task factors, and advantages not
    /// normalised (`use_normalized_advantage: False`). docs/PRESETS.md lists every field.
    pub fn reference() -> Self {
        Self {
            aux_loss_coef: 2.0,
            use_normalized_advantage: false,
            ..Self::default()
        }
    }

    /// Checks every field; call once after loading a config.
    pub fn validate(&self) -> Result<()> {
        let pos = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(Error::invalid(
                    format!("ppo.{name}"),
                    format!("{v} must be finite and > 0"),
                ))
            }
        };
        let unit = |name: &str, v: f64, closed_low: bool| {
            let ok = v.is_finite() && v <= 1.0 && if closed_low { v >= 0.0 } else { v > 0.0 };
            if ok {
                Ok(())
            } else {
                Err(Error::invalid(
                    format!("ppo.{name}"),
                    format!("{v} must lie in [0, 1]"),
                ))
            }
        };
        let nonneg = |name: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(Error::invalid(
                    format!("ppo.{name}"),
                    format!("{v} must be finite and >= 0"),
                ))
            }
        };
        pos("clip_param", self.clip_param.into())?;
        for (name, v) in [
            ("ppo_epoch", self.ppo_epoch),
            ("num_mini_batch", self.num_mini_batch),
            ("num_steps", self.num_steps),
            ("data_parallel", self.data_parallel),
        ] {
            if v == 0 {
                return Err(Error::invalid(format!("ppo.{name}"), "must be at least 1"));
            }
        }
        unit("gamma", self.gamma.into(), true)?;
        unit("gae_lambda", self.gae_lambda.into(), true)?;
        pos("lr", self.lr)?;
        pos("eps", self.eps)?;
        unit("beta1", self.beta1, true)?;
        unit("beta2", self.beta2, true)?;
        if self.beta1 >= 1.0 || self.beta2 >= 1.0 {
            return Err(Error::invalid("ppo.beta1/beta2", "must be < 1"));
        }
        pos("max_grad_norm", self.max_grad_norm.into())?;
        nonneg("value_loss_coef", self.value_loss_coef.into())?;
        nonneg("entropy_coef", self.entropy_coef.into())?;
        nonneg("aux_loss_coef", self.aux_loss_coef.into())?;
        unit("sync_frac", self.sync_frac.into(), true)?;
        unit("short_rollout_frac", self.short_rollout_frac.into(), true)?;
        Ok(())
    }

    /// Learning rate and clip parameter after `progress ∈ [0, 1]` of training, honouring
    /// `use_linear_lr_decay` / `use_linear_clip_decay` (habitat's `1 - progress` schedule).
    pub fn schedule(&self, progress: f64) -> (f64, f32) {
        let keep = (1.0 - progress).clamp(0.0, 1.0);
        let lr = if self.use_linear_lr_decay {
            self.lr * keep
        } else {
            self.lr
        };
        let clip = if self.use_linear_clip_decay {
            self.clip_param * keep as f32
        } else {
            self.clip_param
        };
        (lr, clip)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_paper_values() {
        let c = PpoConfig::default();
        assert_eq!(
            (c.clip_param, c.ppo_epoch, c.num_mini_batch, c.num_steps),
            (0.1, 4, 2, 128)
        );
        assert_eq!(
            (c.gamma, c.gae_lambda, c.lr, c.eps),
            (0.99, 0.95, 2.5e-4, 1e-5)
        );
        assert_eq!(
            (
                c.max_grad_norm,
                c.value_loss_coef,
                c.entropy_coef,
                c.sync_frac
            ),
            (0.5, 0.5, 0.01, 0.6)
        );
        assert!(c.use_gae && c.use_clipped_value_loss);
        c.validate().unwrap();
    }

    /// Each field against the authors' `RL.PPO` block (full.yaml), written out here.
    #[test]
    fn reference_is_the_authors_ppo_block() {
        let r = PpoConfig::reference();
        assert_eq!(
            (r.clip_param, r.ppo_epoch, r.num_mini_batch, r.num_steps),
            (0.1, 4, 2, 128)
        );
        assert_eq!(
            (r.gamma, r.gae_lambda, r.lr, r.eps),
            (0.99, 0.95, 2.5e-4, 1e-5)
        );
        assert_eq!(
            (
                r.max_grad_norm,
                r.value_loss_coef,
                r.entropy_coef,
                r.sync_frac
            ),
            (0.5, 0.5, 0.01, 0.6)
        );
        assert_eq!(r.aux_loss_coef, 2.0);
        assert!(r.use_gae && r.use_clipped_value_loss && !r.use_normalized_advantage);
        assert!(!r.use_linear_lr_decay && !r.use_linear_clip_decay);
        r.validate().unwrap();
        // the paper preset keeps the per-task weights as they are
        assert_eq!(PpoConfig::default().aux_loss_coef, 1.0);
    }

    #[test]
    fn partial_json_keeps_defaults_and_rejects_unknown_keys() {
        let c: PpoConfig = serde_json::from_str(r#"{"num_steps": 64}"#).unwrap();
        assert_eq!(c.num_steps, 64);
        assert_eq!(c.clip_param, 0.1);
        assert!(serde_json::from_str::<PpoConfig>(r#"{"num_step": 64}"#).is_err());
        let bad = PpoConfig {
            gamma: 1.5,
            ..PpoConfig::default()
        };
        assert!(
            bad.validate()
                .unwrap_err()
                .to_string()
                .contains("ppo.gamma")
        );
    }

    #[test]
    fn schedule_decays_only_when_asked() {
        let mut c = PpoConfig::default();
        assert_eq!(c.schedule(0.5), (2.5e-4, 0.1));
        c.use_linear_lr_decay = true;
        c.use_linear_clip_decay = true;
        let (lr, clip) = c.schedule(0.75);
        assert!((lr - 6.25e-5).abs() < 1e-12 && (clip - 0.025).abs() < 1e-7);
    }
}
