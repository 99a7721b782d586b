//! Rollout storage for recurrent policies, GAE returns and minibatches split by environment.
//!
//! Layout follows habitat-lab's `RolloutStorage` (time-major, row `t` holds all N environments):
//! observations, auxiliary targets, masks, values and returns have T + 1 rows, actions,
//! log-probs and rewards T rows. `masks[t]` is 0 when observation `t` starts a new episode
//! (it multiplies the recurrent state before step `t`); inserting step `t` writes the
//! observation, targets and mask that *follow* it into row `t + 1`.

use std::collections::BTreeMap;

use candle_core::{Device, Tensor};
use rand::Rng;
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};

use crate::{Error, PpoConfig, Result};

mod returns;

pub use returns::{MiniBatch, discounted_returns};

/// A named per-environment f32 buffer: one environment's value has `shape`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct BufferSpec {
    pub name: String,
    pub shape: Vec<usize>,
}

impl BufferSpec {
    pub fn new(name: impl Into<String>, shape: &[usize]) -> Self {
        Self {
            name: name.into(),
            shape: shape.to_vec(),
        }
    }

    /// Number of f32 values per environment.
    pub fn len(&self) -> usize {
        self.shape.iter().product()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Sizes of a [`RolloutStorage`].
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct StorageSpec {
    /// N, the environments stepped together.
    pub num_envs: usize,
    /// T, the rollout length.
    pub num_steps: usize,
    /// Observations, in the order [`Step::obs`] passes them.
    pub obs: Vec<BufferSpec>,
    /// Auxiliary-task targets (e.g. `risk` `[1]`, `compass` `[8]`), in [`Step::aux`] order.
    pub aux: Vec<BufferSpec>,
    /// Action dimension (2 for `(lin_vel, ang_vel)`).
    pub action_dim: usize,
    /// Recurrent beliefs (one GRU each); 0 with `hidden_size` 0 for a feed-forward model.
    pub num_beliefs: usize,
    /// Recurrent hidden size H.
    pub hidden_size: usize,
}

impl StorageSpec {
    /// f32 values of one recurrent state for all environments: beliefs × N × H.
    pub fn hidden_len(&self) -> usize {
        self.num_beliefs * self.num_envs * self.hidden_size
    }
}

/// One environment step for all N environments, borrowed from the caller's buffers.
/// Every slice is environment-major within the step (`[env][value]`).
#[derive(Debug, Clone, Copy)]
pub struct Step<'a> {
    /// Observations after the step, one slice of N × len per [`StorageSpec::obs`] entry.
    pub obs: &'a [&'a [f32]],
    /// Auxiliary targets after the step, one slice of N × len per [`StorageSpec::aux`] entry.
    pub aux: &'a [&'a [f32]],
    /// Recurrent state returned by the policy at this step (beliefs × N × H).
    pub hidden: &'a [f32],
    /// Actions taken (N × action_dim), as sampled (before any clipping by the env).
    pub actions: &'a [f32],
    /// Log-probability of each action under the acting policy (N).
    pub log_probs: &'a [f32],
    /// Value estimate of the observation the action was taken from (N).
    pub values: &'a [f32],
    /// Rewards received (N).
    pub rewards: &'a [f32],
    /// 1 − done after the step (N): 0 where the episode ended and the env was reset.
    pub masks: &'a [f32],
}

/// Pre-allocated storage for one rollout of N environments × T steps.
#[derive(Debug, Clone)]
pub struct RolloutStorage {
    spec: StorageSpec,
    obs: Vec<Vec<f32>>,
    aux: Vec<Vec<f32>>,
    actions: Vec<f32>,
    log_probs: Vec<f32>,
    values: Vec<f32>,
    rewards: Vec<f32>,
    masks: Vec<f32>,
    returns: Vec<f32>,
    hidden0: Vec<f32>,
    hidden_last: Vec<f32>,
    step: usize,
    returns_ready: bool,
}

fn check_len(what: &str, got: usize, expected: usize) -> Result<()> {
    if got == expected {
        Ok(())
    } else {
        Err(Error::shape(
            what,
            format!("{expected} values"),
            format!("{got}"),
        ))
    }
}

impl RolloutStorage {
    /// Allocates every buffer once.
    pub fn new(spec: StorageSpec) -> Result<Self> {
        if spec.num_envs == 0 || spec.num_steps == 0 || spec.action_dim == 0 {
            return Err(Error::invalid(
                "rollout storage spec",
                format!(
                    "num_envs {}, num_steps {} and action_dim {} must all be at least 1",
                    spec.num_envs, spec.num_steps, spec.action_dim
                ),
            ));
        }
        if (spec.num_beliefs == 0) != (spec.hidden_size == 0) {
            return Err(Error::invalid(
                "rollout storage spec",
                "num_beliefs and hidden_size must be both 0 or both positive",
            ));
        }
        let mut names: Vec<&str> = spec
            .obs
            .iter()
            .chain(&spec.aux)
            .map(|b| b.name.as_str())
            .collect();
        names.sort_unstable();
        if let Some(w) = names.windows(2).find(|w| w[0] == w[1]) {
            return Err(Error::invalid(
                "rollout storage spec",
                format!("buffer name {:?} used twice", w[0]),
            ));
        }
        let (n, t) = (spec.num_envs, spec.num_steps);
        let rows = |b: &BufferSpec| vec![0.0; (t + 1) * n * b.len()];
        Ok(Self {
            obs: spec.obs.iter().map(rows).collect(),
            aux: spec.aux.iter().map(rows).collect(),
            actions: vec![0.0; t * n * spec.action_dim],
            log_probs: vec![0.0; t * n],
            values: vec![0.0; (t + 1) * n],
            rewards: vec![0.0; t * n],
            masks: vec![0.0; (t + 1) * n],
            returns: vec![0.0; (t + 1) * n],
            hidden0: vec![0.0; spec.hidden_len()],
            hidden_last: vec![0.0; spec.hidden_len()],
            step: 0,
            returns_ready: false,
            spec,
        })
    }

    pub fn spec(&self) -> &StorageSpec {
        &self.spec
    }

    /// Steps collected in the current rollout (≤ T; fewer when DD-PPO preempted it).
    pub fn step(&self) -> usize {
        self.step
    }

    pub fn is_full(&self) -> bool {
        self.step == self.spec.num_steps
    }

    /// Sets row 0 at the start of training: the first observations and targets after the
    /// environments' reset, the initial recurrent state, and masks 0 (new episodes).
    pub fn set_first(&mut self, obs: &[&[f32]], aux: &[&[f32]], hidden: &[f32]) -> Result<()> {
        if self.step != 0 {
            return Err(Error::Storage(format!(
                "set_first called with {} steps already collected",
                self.step
            )));
        }
        self.write_row(0, obs, aux)?;
        check_len("initial hidden state", hidden.len(), self.spec.hidden_len())?;
        self.hidden0.copy_from_slice(hidden);
        self.hidden_last.copy_from_slice(hidden);
        self.masks[..self.spec.num_envs].fill(0.0);
        self.returns_ready = false;
        Ok(())
    }

    fn write_row(&mut self, row: usize, obs: &[&[f32]], aux: &[&[f32]]) -> Result<()> {
        let n = self.spec.num_envs;
        check_len("observation buffers", obs.len(), self.spec.obs.len())?;
        check_len("auxiliary target buffers", aux.len(), self.spec.aux.len())?;
        for (b, src) in self.spec.obs.iter().zip(obs) {
            check_len(&format!("observation {:?}", b.name), src.len(), n * b.len())?;
        }
        for (b, src) in self.spec.aux.iter().zip(aux) {
            check_len(
                &format!("auxiliary target {:?}", b.name),
                src.len(),
                n * b.len(),
            )?;
        }
        for ((b, dst), src) in self.spec.obs.iter().zip(&mut self.obs).zip(obs) {
            let w = n * b.len();
            dst[row * w..(row + 1) * w].copy_from_slice(src);
        }
        for ((b, dst), src) in self.spec.aux.iter().zip(&mut self.aux).zip(aux) {
            let w = n * b.len();
            dst[row * w..(row + 1) * w].copy_from_slice(src);
        }
        Ok(())
    }

    /// Records one step for all environments; copies only, allocates nothing.
    pub fn insert(&mut self, s: &Step<'_>) -> Result<()> {
        let (n, t) = (self.spec.num_envs, self.step);
        if t >= self.spec.num_steps {
            return Err(Error::Storage(format!(
                "insert into a full rollout of {} steps (call after_update first)",
                self.spec.num_steps
            )));
        }
        check_len("actions", s.actions.len(), n * self.spec.action_dim)?;
        check_len("log_probs", s.log_probs.len(), n)?;
        check_len("values", s.values.len(), n)?;
        check_len("rewards", s.rewards.len(), n)?;
        check_len("masks", s.masks.len(), n)?;
        check_len("hidden state", s.hidden.len(), self.spec.hidden_len())?;
        self.write_row(t + 1, s.obs, s.aux)?;
        let a = self.spec.action_dim;
        self.actions[t * n * a..(t + 1) * n * a].copy_from_slice(s.actions);
        self.log_probs[t * n..(t + 1) * n].copy_from_slice(s.log_probs);
        self.values[t * n..(t + 1) * n].copy_from_slice(s.values);
        self.rewards[t * n..(t + 1) * n].copy_from_slice(s.rewards);
        self.masks[(t + 1) * n..(t + 2) * n].copy_from_slice(s.masks);
        self.hidden_last.copy_from_slice(s.hidden);
        self.step += 1;
        self.returns_ready = false;
        Ok(())
    }

    /// Observation `i` (in spec order) at row `t`, all environments.
    pub fn obs_row(&self, i: usize, t: usize) -> &[f32] {
        let w = self.spec.num_envs * self.spec.obs[i].len();
        &self.obs[i][t * w..(t + 1) * w]
    }

    /// Auxiliary target `i` (in spec order) at row `t`, all environments.
    pub fn aux_row(&self, i: usize, t: usize) -> &[f32] {
        let w = self.spec.num_envs * self.spec.aux[i].len();
        &self.aux[i][t * w..(t + 1) * w]
    }

    /// Masks at row `t` (N).
    pub fn masks_row(&self, t: usize) -> &[f32] {
        let n = self.spec.num_envs;
        &self.masks[t * n..(t + 1) * n]
    }

    /// The inputs for acting at the current step: observation `i` of row [`step`](Self::step).
    pub fn current_obs(&self, i: usize) -> &[f32] {
        self.obs_row(i, self.step)
    }

    /// Masks for acting at the current step.
    pub fn current_masks(&self) -> &[f32] {
        self.masks_row(self.step)
    }

    /// Recurrent state for acting at the current step (the last one inserted).
    pub fn current_hidden(&self) -> &[f32] {
        &self.hidden_last
    }

    /// Recurrent state at row 0 (beliefs × N × H).
    pub fn initial_hidden(&self) -> &[f32] {
        &self.hidden0
    }

    /// Rewards, T × N (rows beyond [`step`](Self::step) are stale).
    pub fn rewards(&self) -> &[f32] {
        &self.rewards
    }

    /// Value estimates, (T + 1) × N; row `step` holds the bootstrap value once returns exist.
    pub fn values(&self) -> &[f32] {
        &self.values
    }

    /// Returns, (T + 1) × N, valid in rows `0..step` after [`compute_returns`](Self::compute_returns).
    pub fn returns(&self) -> &[f32] {
        &self.returns
    }

    pub fn log_probs(&self) -> &[f32] {
        &self.log_probs
    }

    pub fn actions(&self) -> &[f32] {
        &self.actions
    }

    /// Computes returns over the collected steps, bootstrapping with `next_value` (N), the value
    /// of the observation after the last step, with `cfg`'s `use_gae`, `gamma` and `gae_lambda`.
    pub fn compute_returns(&mut self, next_value: &[f32], cfg: &PpoConfig) -> Result<()> {
        let (n, t) = (self.spec.num_envs, self.step);
        if t == 0 {
            return Err(Error::Storage("compute_returns on an empty rollout".into()));
        }
        check_len("bootstrap values", next_value.len(), n)?;
        self.values[t * n..(t + 1) * n].copy_from_slice(next_value);
        discounted_returns(
            &self.rewards[..t * n],
            &self.values[..(t + 1) * n],
            &self.masks[..(t + 1) * n],
            n,
            cfg,
            &mut self.returns[..(t + 1) * n],
        )?;
        self.returns_ready = true;
        Ok(())
    }

    /// Advantages `returns − values` over the collected steps (step × N), time-major.
    pub fn advantages(&self) -> Result<Vec<f32>> {
        if !self.returns_ready {
            return Err(Error::Storage(
                "advantages asked before compute_returns".into(),
            ));
        }
        let m = self.step * self.spec.num_envs;
        Ok(self.returns[..m]
            .iter()
            .zip(&self.values[..m])
            .map(|(r, v)| r - v)
            .collect())
    }

    /// Splits the environments, shuffled, into `num_mini_batch` groups of near-equal size
    /// (sizes differ by at most one), as habitat's `recurrent_generator`.
    pub fn env_groups(&self, num_mini_batch: usize, rng: &mut impl Rng) -> Result<Vec<Vec<usize>>> {
        let n = self.spec.num_envs;
        if num_mini_batch == 0 || num_mini_batch > n {
            return Err(Error::invalid(
                "ppo.num_mini_batch",
                format!("{num_mini_batch} must lie in 1..={n} (the number of environments)"),
            ));
        }
        let mut perm: Vec<usize> = (0..n).collect();
        perm.shuffle(rng);
        let mut groups = Vec::with_capacity(num_mini_batch);
        let mut start = 0;
        for g in 0..num_mini_batch {
            let size = n / num_mini_batch + usize::from(g < n % num_mini_batch);
            groups.push(perm[start..start + size].to_vec());
            start += size;
        }
        Ok(groups)
    }

    /// Builds the tensors of one minibatch: whole sequences of the environments `envs` (in that
    /// order), with their recurrent state at row 0 and `advantages` (step × N, time-major).
    pub fn minibatch(
        &self,
        envs: &[usize],
        advantages: &[f32],
        device: &Device,
    ) -> Result<MiniBatch> {
        let (n, t) = (self.spec.num_envs, self.step);
        if !self.returns_ready {
            return Err(Error::Storage(
                "minibatch asked before compute_returns".into(),
            ));
        }
        check_len("advantages", advantages.len(), t * n)?;
        if envs.is_empty() {
            return Err(Error::invalid("minibatch", "no environments"));
        }
        if let Some(&e) = envs.iter().find(|&&e| e >= n) {
            return Err(Error::invalid(
                "minibatch",
                format!("environment {e} out of 0..{n}"),
            ));
        }
        let k = envs.len();
        // rows × N × w, time-major → rows × k × w for the chosen envs
        let gather = |src: &[f32], rows: usize, w: usize| -> Vec<f32> {
            let mut out = Vec::with_capacity(rows * k * w);
            for r in 0..rows {
                for &e in envs {
                    let o = (r * n + e) * w;
                    out.extend_from_slice(&src[o..o + w]);
                }
            }
            out
        };
        let tensor = |data: Vec<f32>, rows: usize, shape: &[usize]| -> Result<Tensor> {
            let mut dims = vec![rows, k];
            dims.extend_from_slice(shape);
            Ok(Tensor::from_vec(data, dims, device)?)
        };
        let mut obs = Vec::with_capacity(self.spec.obs.len());
        for (b, buf) in self.spec.obs.iter().zip(&self.obs) {
            obs.push((
                b.name.clone(),
                tensor(gather(buf, t, b.len()), t, &b.shape)?,
            ));
        }
        let mut aux = Vec::with_capacity(self.spec.aux.len());
        for (b, buf) in self.spec.aux.iter().zip(&self.aux) {
            aux.push((
                b.name.clone(),
                tensor(gather(buf, t + 1, b.len()), t + 1, &b.shape)?,
            ));
        }
        let (bl, h) = (self.spec.num_beliefs, self.spec.hidden_size);
        let mut hidden = Vec::with_capacity(bl * k * h);
        for b in 0..bl {
            for &e in envs {
                let o = (b * n + e) * h;
                hidden.extend_from_slice(&self.hidden0[o..o + h]);
            }
        }
        Ok(MiniBatch {
            env_indices: envs.to_vec(),
            num_steps: t,
            obs,
            aux,
            actions: tensor(
                gather(&self.actions, t, self.spec.action_dim),
                t,
                &[self.spec.action_dim],
            )?,
            masks: tensor(gather(&self.masks, t, 1), t, &[1])?,
            hidden: Tensor::from_vec(hidden, (bl, k, h), device)?,
            old_log_probs: tensor(gather(&self.log_probs, t, 1), t, &[1])?,
            old_values: tensor(gather(&self.values, t, 1), t, &[1])?,
            returns: tensor(gather(&self.returns, t, 1), t, &[1])?,
            advantages: tensor(gather(advantages, t, 1), t, &[1])?,
        })
    }

    /// Starts the next rollout: the last collected row becomes row 0 (observations, targets,
    /// masks) and the last recurrent state the initial one.
    pub fn after_update(&mut self) {
        let (n, t) = (self.spec.num_envs, self.step);
        for (b, buf) in self.spec.obs.iter().zip(&mut self.obs) {
            let w = n * b.len();
            buf.copy_within(t * w..(t + 1) * w, 0);
        }
        for (b, buf) in self.spec.aux.iter().zip(&mut self.aux) {
            let w = n * b.len();
            buf.copy_within(t * w..(t + 1) * w, 0);
        }
        self.masks.copy_within(t * n..(t + 1) * n, 0);
        self.hidden0.copy_from_slice(&self.hidden_last);
        self.step = 0;
        self.returns_ready = false;
    }

    /// The state that carries over between rollouts (row 0 and the recurrent state), as
    /// tensors for a checkpoint: `rollout.obs.NAME` `[N, shape]`, `rollout.aux.NAME`,
    /// `rollout.masks` `[N]`, `rollout.hidden` `[beliefs, N, H]`. Only between rollouts (step 0).
    pub fn carry_tensors(&self, device: &Device) -> Result<Vec<(String, Tensor)>> {
        if self.step != 0 {
            return Err(Error::Storage(format!(
                "carry_tensors mid-rollout ({} steps collected); call after_update first",
                self.step
            )));
        }
        let n = self.spec.num_envs;
        let mut out = Vec::new();
        for (i, b) in self.spec.obs.iter().enumerate() {
            let mut dims = vec![n];
            dims.extend_from_slice(&b.shape);
            out.push((
                format!("rollout.obs.{}", b.name),
                Tensor::from_slice(self.obs_row(i, 0), dims, device)?,
            ));
        }
        for (i, b) in self.spec.aux.iter().enumerate() {
            let mut dims = vec![n];
            dims.extend_from_slice(&b.shape);
            out.push((
                format!("rollout.aux.{}", b.name),
                Tensor::from_slice(self.aux_row(i, 0), dims, device)?,
            ));
        }
        out.push((
            "rollout.masks".into(),
            Tensor::from_slice(self.masks_row(0), n, device)?,
        ));
        let (bl, h) = (self.spec.num_beliefs, self.spec.hidden_size);
        out.push((
            "rollout.hidden".into(),
            Tensor::from_slice(&self.hidden0, (bl, n, h), device)?,
        ));
        Ok(out)
    }

    /// Restores what [`carry_tensors`](Self::carry_tensors) saved; the storage is reset to step 0.
    pub fn load_carry(&mut self, tensors: &BTreeMap<String, Tensor>) -> Result<()> {
        let get = |name: &str, len: usize| -> Result<Vec<f32>> {
            let t = tensors
                .get(name)
                .ok_or_else(|| Error::Storage(format!("carried state lacks tensor {name:?}")))?;
            let v = t
                .flatten_all()?
                .to_dtype(candle_core::DType::F32)?
                .to_vec1::<f32>()?;
            check_len(name, v.len(), len)?;
            Ok(v)
        };
        let n = self.spec.num_envs;
        let obs = self
            .spec
            .obs
            .iter()
            .map(|b| get(&format!("rollout.obs.{}", b.name), n * b.len()))
            .collect::<Result<Vec<_>>>()?;
        let aux = self
            .spec
            .aux
            .iter()
            .map(|b| get(&format!("rollout.aux.{}", b.name), n * b.len()))
            .collect::<Result<Vec<_>>>()?;
        let masks = get("rollout.masks", n)?;
        let hidden = get("rollout.hidden", self.spec.hidden_len())?;
        self.step = 0;
        let obs_refs: Vec<&[f32]> = obs.iter().map(Vec::as_slice).collect();
        let aux_refs: Vec<&[f32]> = aux.iter().map(Vec::as_slice).collect();
        self.write_row(0, &obs_refs, &aux_refs)?;
        self.masks[..n].copy_from_slice(&masks);
        self.hidden0.copy_from_slice(&hidden);
        self.hidden_last.copy_from_slice(&hidden);
        self.returns_ready = false;
        Ok(())
    }
}
