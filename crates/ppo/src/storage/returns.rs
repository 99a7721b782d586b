//! Returns and advantages of a rollout (GAE or plain discounted), and the minibatches the
//! update samples.

use super::*;

/// Discounted returns over `rows = rewards.len() / num_envs` steps, time-major, with `cfg`'s
/// `use_gae`, `gamma` (γ) and `gae_lambda` (λ).
///
/// `values` and `masks` have `rows + 1` rows: `values[rows]` is the bootstrap value and
/// `masks[t + 1]` is 1 − done after step `t`. With GAE:
/// `δ_t = r_t + γ V_{t+1} m_{t+1} − V_t`, `A_t = δ_t + γ λ m_{t+1} A_{t+1}`, `R_t = A_t + V_t`;
/// without: `R_t = r_t + γ m_{t+1} R_{t+1}`, `R_rows = V_rows`. Writes `out` (`rows + 1` rows).
/// Accumulates in f32 in the same order as habitat (backwards in time).
pub fn discounted_returns(
    rewards: &[f32],
    values: &[f32],
    masks: &[f32],
    num_envs: usize,
    cfg: &PpoConfig,
    out: &mut [f32],
) -> Result<()> {
    let (use_gae, gamma, gae_lambda) = (cfg.use_gae, cfg.gamma, cfg.gae_lambda);
    let n = num_envs;
    if n == 0 || !rewards.len().is_multiple_of(n) {
        return Err(Error::shape(
            "rewards",
            format!("a multiple of {n} values"),
            rewards.len(),
        ));
    }
    let rows = rewards.len() / n;
    check_len(
        "values (with the bootstrap row)",
        values.len(),
        (rows + 1) * n,
    )?;
    check_len("masks", masks.len(), (rows + 1) * n)?;
    check_len("returns", out.len(), (rows + 1) * n)?;
    if use_gae {
        for e in 0..n {
            let mut gae = 0.0f32;
            for t in (0..rows).rev() {
                let m = masks[(t + 1) * n + e];
                let delta =
                    rewards[t * n + e] + gamma * values[(t + 1) * n + e] * m - values[t * n + e];
                gae = delta + gamma * gae_lambda * m * gae;
                out[t * n + e] = gae + values[t * n + e];
            }
            out[rows * n + e] = values[rows * n + e];
        }
    } else {
        out[rows * n..].copy_from_slice(&values[rows * n..]);
        for t in (0..rows).rev() {
            for e in 0..n {
                out[t * n + e] =
                    rewards[t * n + e] + gamma * masks[(t + 1) * n + e] * out[(t + 1) * n + e];
            }
        }
    }
    Ok(())
}

/// Whole sequences of a group of environments, the unit of a PPO update.
///
/// Shapes (T = steps collected, k = environments in the batch, time-major):
/// `obs` `[T, k, shape…]`; `aux` `[T + 1, k, shape…]` (row t is the target of observation t, row T
/// the one after the last step, so a head predicting t+1…t+k has its targets);
/// `actions` `[T, k, A]`; `masks` `[T, k, 1]` (0 = observation t starts an episode: reset the
/// recurrent state before it); `hidden` `[beliefs, k, H]` at t = 0; `old_log_probs`,
/// `old_values`, `returns`, `advantages` `[T, k, 1]`.
#[derive(Debug, Clone)]
pub struct MiniBatch {
    /// Which environments of the rollout, in batch order.
    pub env_indices: Vec<usize>,
    pub num_steps: usize,
    pub obs: Vec<(String, Tensor)>,
    pub aux: Vec<(String, Tensor)>,
    pub actions: Tensor,
    pub masks: Tensor,
    pub hidden: Tensor,
    pub old_log_probs: Tensor,
    pub old_values: Tensor,
    pub returns: Tensor,
    pub advantages: Tensor,
}

impl MiniBatch {
    pub fn num_envs(&self) -> usize {
        self.env_indices.len()
    }

    /// Samples in the batch: T × k.
    pub fn num_samples(&self) -> usize {
        self.num_steps * self.env_indices.len()
    }

    /// Observation by name.
    pub fn obs(&self, name: &str) -> Result<&Tensor> {
        self.obs
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, t)| t)
            .ok_or_else(|| {
                Error::invalid(
                    "minibatch observation",
                    format!("no observation named {name:?}"),
                )
            })
    }

    /// Auxiliary target by name.
    pub fn aux(&self, name: &str) -> Result<&Tensor> {
        self.aux
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, t)| t)
            .ok_or_else(|| {
                Error::invalid(
                    "minibatch auxiliary target",
                    format!("no target named {name:?}"),
                )
            })
    }
}
