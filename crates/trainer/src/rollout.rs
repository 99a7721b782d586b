//! Rollout collection with environment stepping and rendering overlapped with inference.
//!
//! The rank's `N` environments are split into two groups A (the first ⌈N/2⌉) and B, each a
//! `runtime::Batch` (a `task::VecEnv` with its own sensor, and its encoded observations). One step of the rollout is two phases:
//!
//! 1. a worker thread steps and renders A with the actions A was given, while the main thread
//!    runs the policy on B;
//! 2. the worker steps and renders B, while the main thread runs the policy on A's new
//!    observations (the next step's actions, or at the rollout's end A's bootstrap value).
//!
//! So only the very first act of a rollout (A at step 0) and B's bootstrap value run without an
//! environment beside them. The result is the sequential loop's up to f32 rounding (candle's
//! kernels round a half batch differently from the whole one): the action noise is
//! drawn in the same order (A's rows, then B's, step after step — what one `act` over all `N`
//! rows draws), the environments are the same (global indices, episode streams), and the storage
//! receives whole steps of all `N` environments in environment order. With one environment, or
//! `overlap_rollout = false` (the presets' default), it is the sequential loop: act on all, then
//! step all.

use std::time::Instant;

use candle_core::Device;
use policy::Policy;
use ppo::{BufferSpec, Communicator, PpoConfig, RolloutStorage, Step};
use rand_chacha::ChaCha8Rng;
use runtime::{Acted, Batch};
use task::EnvState;

use crate::metrics::Window;
use crate::{Result, TrainError};

/// Seconds spent per part of one rollout. With the overlap, `render + env + inference` exceeds
/// `wall`: the environment parts run on the worker thread beside the inference.
#[derive(Debug, Clone, Copy, Default)]
pub struct RolloutTiming {
    /// The sensors' batched renders (worker thread).
    pub render: f64,
    /// Environment steps, auto-reset, packing observations (worker thread).
    pub env: f64,
    /// Building inputs, `Policy::act`, bootstrap values (main thread).
    pub inference: f64,
    /// Wall time of the whole collection (including the bootstrap values).
    pub wall: f64,
}

/// One group of environments: a batch and where it sits in the rank's environments.
struct Group {
    batch: Batch,
    /// First environment of the group within the rank.
    offset: usize,
    n: usize,
}

/// The rank's environments as one or two groups, and the full-width step buffers the storage is
/// fed from.
pub struct Collector {
    groups: Vec<Group>,
    num_envs: usize,
    num_beliefs: usize,
    hidden_size: usize,
    specs: Vec<BufferSpec>,
    aspecs: Vec<BufferSpec>,
    // full-width buffers of one step, environment order
    obs: Vec<Vec<f32>>,
    aux: Vec<Vec<f32>>,
    hidden: Vec<f32>,
    actions: Vec<f32>,
    log_probs: Vec<f32>,
    values: Vec<f32>,
    rewards: Vec<f32>,
    masks: Vec<f32>,
    /// Step with the batches' teacher actions (imitation's warm-up), with this much
    /// Gaussian noise added (`None`: the policy's own actions).
    teacher_drives: Option<f32>,
    /// `Some(γ)`: partial-episode bootstrapping at timeouts (`ppo.bootstrap_timeouts`).
    timeout_bootstrap: Option<f32>,
}

impl std::fmt::Debug for Collector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Collector")
            .field("num_envs", &self.num_envs)
            .field("groups", &self.groups.len())
            .finish_non_exhaustive()
    }
}

/// How the rollout collector splits `num_envs` environments: `(offset, len)` per group.
pub fn group_ranges(num_envs: usize, overlap: bool) -> Vec<(usize, usize)> {
    if overlap && num_envs >= 2 {
        let a = num_envs.div_ceil(2);
        vec![(0, a), (a, num_envs - a)]
    } else {
        vec![(0, num_envs)]
    }
}

impl Collector {
    /// `pools` are the groups of [`group_ranges`]`(num_envs, overlap)`, in order.
    pub fn new(
        pools: Vec<Batch>,
        overlap: bool,
        num_beliefs: usize,
        hidden_size: usize,
    ) -> Result<Self> {
        let num_envs: usize = pools.iter().map(Batch::num_envs).sum();
        let ranges = group_ranges(num_envs, overlap);
        if ranges.len() != pools.len()
            || ranges
                .iter()
                .zip(&pools)
                .any(|((_, len), p)| *len != p.num_envs())
        {
            return Err(TrainError::Config(format!(
                "rollout groups: {} pools of sizes {:?} for {num_envs} environments, expected {:?}",
                pools.len(),
                pools.iter().map(Batch::num_envs).collect::<Vec<_>>(),
                ranges
            )));
        }
        let specs = pools
            .first()
            .map(|b| b.encoder().obs_specs())
            .unwrap_or_default();
        let aspecs = pools.first().map(Batch::aux_specs).unwrap_or_default();
        let groups = pools
            .into_iter()
            .zip(&ranges)
            .map(|(batch, &(offset, n))| Group { batch, offset, n })
            .collect();
        let full = |s: &BufferSpec| vec![0.0; num_envs * s.len()];
        Ok(Self {
            groups,
            num_envs,
            num_beliefs,
            hidden_size,
            obs: specs.iter().map(full).collect(),
            aux: aspecs.iter().map(full).collect(),
            specs,
            aspecs,
            hidden: vec![0.0; num_beliefs * num_envs * hidden_size],
            actions: vec![0.0; num_envs * policy::ACTION_DIM],
            log_probs: vec![0.0; num_envs],
            values: vec![0.0; num_envs],
            rewards: vec![0.0; num_envs],
            masks: vec![0.0; num_envs],
            teacher_drives: None,
            timeout_bootstrap: None,
        })
    }

    /// Whether the coming rollouts step with the teacher's actions (every batch must have a
    /// teacher, `runtime::Batch::with_teacher`) instead of the policy's: `Some(σ)` adds
    /// `N(0, σ²)` noise to each (drawn from the rollout's RNG, so the states the clone
    /// learns from include the teacher's recoveries from small errors, as DART does, and the
    /// previous-action input is not the teacher's own command to copy), `None` lets the
    /// policy drive.
    pub fn set_teacher_drives(&mut self, noise_std: Option<f32>) {
        self.teacher_drives = noise_std;
    }

    /// `Some(γ)`: a step that ends its episode by the time limit is stored with `γ · V` added
    /// to its reward, `V` the value of that step's observation ([`bootstrap_timeouts`];
    /// `ppo.bootstrap_timeouts`); `None` (the default) stores the environment's reward.
    pub fn set_timeout_bootstrap(&mut self, gamma: Option<f32>) {
        self.timeout_bootstrap = gamma;
    }

    /// Every environment's state in environment order (what `task::VecEnv::restore` takes).
    pub fn states(&self) -> Vec<EnvState> {
        self.groups
            .iter()
            .flat_map(|g| g.batch.venv().states())
            .collect()
    }

    /// The current observations and targets of all environments, environment order (row 0 of
    /// a fresh storage).
    pub fn first_rows(&mut self) -> (Vec<&[f32]>, Vec<&[f32]>) {
        for (i, s) in self.specs.iter().enumerate() {
            let w = s.len();
            for g in &self.groups {
                self.obs[i][g.offset * w..(g.offset + g.n) * w].copy_from_slice(&g.batch.obs()[i]);
            }
        }
        for (i, s) in self.aspecs.iter().enumerate() {
            let w = s.len();
            for g in &self.groups {
                self.aux[i][g.offset * w..(g.offset + g.n) * w].copy_from_slice(&g.batch.aux()[i]);
            }
        }
        (
            self.obs.iter().map(Vec::as_slice).collect(),
            self.aux.iter().map(Vec::as_slice).collect(),
        )
    }

    /// Fills the storage up to its length (or until DD-PPO preempts the rollout), pushing every
    /// finished episode into `window`, and returns the bootstrap values (N) of the observation
    /// after the last collected step.
    pub fn collect(
        &mut self,
        acting: Acting<'_>,
        storage: &mut RolloutStorage,
        rng: &mut ChaCha8Rng,
        preempt: Preemption<'_, impl Communicator>,
        window: &mut Window,
    ) -> Result<(Vec<f32>, RolloutTiming)> {
        let t_wall = Instant::now();
        self.load_from(storage);
        let k = self.groups.len();
        let ctx = ActCtx {
            policy: acting.policy,
            dev: acting.dev,
            teacher_drives: self.teacher_drives,
        };
        let mut st = InFlight {
            acted: (0..k).map(|_| Acted::default()).collect(),
            boot: vec![None; k],
            tm: RolloutTiming::default(),
        };
        let t0 = Instant::now();
        st.acted[0] = ctx.act(&mut self.groups[0], rng)?;
        st.tm.inference += t0.elapsed().as_secs_f64();
        while !storage.is_full() {
            let last = storage.step() + 1 == storage.spec().num_steps;
            let this_step = self.step_groups(&ctx, &mut st, last, rng)?;
            self.insert(storage, &this_step)?;
            for g in &self.groups {
                for (_, f) in g.batch.venv().finished_episodes() {
                    window.push(f.clone());
                }
            }
            if ppo::should_preempt(preempt.comm, preempt.cfg, storage.step())? {
                break;
            }
        }
        let next_value = self.bootstrap_values(&ctx, &mut st)?;
        st.tm.wall = t_wall.elapsed().as_secs_f64();
        Ok((next_value, st.tm))
    }

    /// Steps every group once with the actions in `st.acted`, acting for the next step as it
    /// goes (with two groups, one steps on a worker thread while the policy acts on the other);
    /// returns the acts of this step, for the insert.
    fn step_groups(
        &mut self,
        ctx: &ActCtx<'_>,
        st: &mut InFlight,
        last: bool,
        rng: &mut ChaCha8Rng,
    ) -> Result<Vec<Acted>> {
        let k = self.groups.len();
        let tm = &mut st.tm;
        // the acts of this step, kept for the insert (acted[0] is replaced in phase k−1 by
        // group 0's next act when k = 2)
        let mut this_step: Vec<Acted> = Vec::with_capacity(k);
        for gi in 0..k {
            let next = (gi + 1) % k;
            if k == 1 {
                let out = self.groups[0].batch.step(&st.acted[0].actions)?;
                tm.render += out.render_s;
                tm.env += out.env_s;
                this_step.push(std::mem::take(&mut st.acted[0]));
                if !last {
                    let t0 = Instant::now();
                    st.acted[0] = ctx.act(&mut self.groups[0], rng)?;
                    tm.inference += t0.elapsed().as_secs_f64();
                }
                continue;
            }
            // step group gi on a worker thread while acting on group `next`
            let actions = std::mem::take(&mut st.acted[gi]);
            let (stepping, acting) = pair_mut(&mut self.groups, gi, next);
            // group `next` acts for this step when it comes after gi, else for the next step
            // (or, after the last step, its bootstrap value: no action drawn)
            let bootstrap = next < gi && last;
            let (stepped, out) = std::thread::scope(|s| {
                let worker = s.spawn(|| stepping.batch.step(&actions.actions));
                let t0 = Instant::now();
                let out = if bootstrap {
                    ctx.value(acting).map(|values| Acted {
                        values,
                        ..Acted::default()
                    })
                } else {
                    ctx.act(acting, rng)
                };
                let dt = t0.elapsed().as_secs_f64();
                let stepped = match worker.join() {
                    Ok(r) => r.map_err(TrainError::from),
                    Err(_) => Err(TrainError::WorkerPanicked),
                };
                (stepped, out.map(|o| (o, dt)))
            });
            let stepped = stepped?;
            let (out, dt) = out?;
            tm.inference += dt;
            tm.render += stepped.render_s;
            tm.env += stepped.env_s;
            this_step.push(actions);
            if bootstrap {
                st.boot[next] = Some(out.values);
            } else {
                st.acted[next] = out;
            }
        }
        Ok(this_step)
    }

    /// The bootstrap values of the observation after the last step. Group 0's came from an act
    /// on it already when the overlap computed it, or when DD-PPO preempted the rollout after
    /// group 0's next act (a sampled act's value is the same; that act also advanced the
    /// group's recurrent state, so a fresh `value` would start from the wrong one).
    fn bootstrap_values(&self, ctx: &ActCtx<'_>, st: &mut InFlight) -> Result<Vec<f32>> {
        let t0 = Instant::now();
        let mut next_value = Vec::with_capacity(self.num_envs);
        for (gi, (b, g)) in st.boot.iter_mut().zip(&self.groups).enumerate() {
            let v = match b.take() {
                Some(v) => v,
                None if gi == 0 && !st.acted[0].values.is_empty() => {
                    std::mem::take(&mut st.acted[0].values)
                }
                None => ctx.value(g)?,
            };
            next_value.extend(v);
        }
        st.tm.inference += t0.elapsed().as_secs_f64();
        Ok(next_value)
    }

    /// Sets every group's acting buffers from the storage's current row.
    fn load_from(&mut self, storage: &RolloutStorage) {
        let (n, nb, hs) = (self.num_envs, self.num_beliefs, self.hidden_size);
        for g in &mut self.groups {
            let obs: Vec<&[f32]> = self
                .specs
                .iter()
                .enumerate()
                .map(|(i, s)| {
                    let w = s.len();
                    &storage.current_obs(i)[g.offset * w..(g.offset + g.n) * w]
                })
                .collect();
            let masks = &storage.current_masks()[g.offset..g.offset + g.n];
            let h = storage.current_hidden();
            let mut hidden = vec![0.0; nb * g.n * hs];
            for b in 0..nb {
                let src = (b * n + g.offset) * hs;
                hidden[b * g.n * hs..(b + 1) * g.n * hs].copy_from_slice(&h[src..src + g.n * hs]);
            }
            g.batch.load(&obs, masks, &hidden);
        }
    }

    /// Writes one whole step (all groups, environment order) into the storage.
    fn insert(&mut self, storage: &mut RolloutStorage, acts: &[Acted]) -> Result<()> {
        let (n, nb, hs) = (self.num_envs, self.num_beliefs, self.hidden_size);
        let ad = policy::ACTION_DIM;
        for (g, a) in self.groups.iter().zip(acts) {
            let (o, m) = (g.offset, g.n);
            for (i, s) in self.specs.iter().enumerate() {
                let w = s.len();
                self.obs[i][o * w..(o + m) * w].copy_from_slice(&g.batch.obs()[i]);
            }
            for (i, s) in self.aspecs.iter().enumerate() {
                let w = s.len();
                self.aux[i][o * w..(o + m) * w].copy_from_slice(&g.batch.aux()[i]);
            }
            for b in 0..nb {
                let dst = (b * n + o) * hs;
                self.hidden[dst..dst + m * hs]
                    .copy_from_slice(&a.hidden[b * m * hs..(b + 1) * m * hs]);
            }
            self.actions[o * ad..(o + m) * ad].copy_from_slice(&a.actions);
            self.log_probs[o..o + m].copy_from_slice(&a.log_probs);
            self.values[o..o + m].copy_from_slice(&a.values);
            self.rewards[o..o + m].copy_from_slice(g.batch.rewards());
            self.masks[o..o + m].copy_from_slice(g.batch.masks());
            if let Some(gamma) = self.timeout_bootstrap {
                let timed_out = g
                    .batch
                    .venv()
                    .finished_episodes()
                    .filter(|(_, f)| f.metrics.timeout)
                    .map(|(i, _)| i);
                bootstrap_timeouts(&mut self.rewards[o..o + m], &a.values, timed_out, gamma);
            }
        }
        let o: Vec<&[f32]> = self.obs.iter().map(Vec::as_slice).collect();
        let x: Vec<&[f32]> = self.aux.iter().map(Vec::as_slice).collect();
        storage.insert(&Step {
            obs: &o,
            aux: &x,
            hidden: &self.hidden,
            actions: &self.actions,
            log_probs: &self.log_probs,
            values: &self.values,
            rewards: &self.rewards,
            masks: &self.masks,
        })?;
        Ok(())
    }
}

/// Partial-episode bootstrapping: `rewards[i] += γ · values[i]` for every environment `i` whose
/// episode the last step ended by the time limit (`values`: the policy's values of the step's
/// observations), so the return of a timed-out step estimates what the cut-off episode would
/// have earned instead of treating the timeout as a terminal state.
pub fn bootstrap_timeouts(
    rewards: &mut [f32],
    values: &[f32],
    timed_out: impl IntoIterator<Item = usize>,
    gamma: f32,
) {
    for i in timed_out {
        rewards[i] += gamma * values[i];
    }
}

/// What a rollout acts with: the policy and its device.
#[derive(Clone, Copy)]
pub struct Acting<'a> {
    /// The policy.
    pub policy: &'a Policy,
    /// Its device.
    pub dev: &'a Device,
}

/// When DD-PPO preempts a rollout: the communicator and the PPO settings (`sync_frac`).
pub struct Preemption<'a, C> {
    /// The ranks' communicator.
    pub comm: &'a mut C,
    /// The PPO settings.
    pub cfg: &'a PpoConfig,
}

/// A rollout in progress: each group's pending act, the bootstrap values computed early, and
/// the time spent so far.
struct InFlight {
    /// acted[g]: the output of group g's last act (its actions for the step it is at).
    acted: Vec<Acted>,
    /// Bootstrap values a group computed during the last step (overlapped rollout).
    boot: Vec<Option<Vec<f32>>>,
    tm: RolloutTiming,
}

/// What acting needs besides the group: the policy and its device.
struct ActCtx<'a> {
    policy: &'a Policy,
    dev: &'a Device,
    /// Step with the teacher's actions plus this much noise instead of the policy's
    /// (imitation's warm-up).
    teacher_drives: Option<f32>,
}

impl ActCtx<'_> {
    /// Acts on the group's current step, sampling the actions from `rng` (the policy still
    /// acts when the teacher drives: its recurrent state, values and log-probabilities are
    /// stored; only the actions stepped and stored are the teacher's).
    fn act(&self, g: &mut Group, rng: &mut ChaCha8Rng) -> Result<Acted> {
        let mut out = g.batch.act(self.policy, false, rng, self.dev)?;
        if let Some(std) = self.teacher_drives {
            let labels = g.batch.teacher_actions().ok_or_else(|| {
                TrainError::Config("the teacher drives but the batch has no teacher".into())
            })?;
            let noise = rand_distr::Normal::new(0.0f32, std.max(0.0)).map_err(|_| {
                TrainError::Config(format!(
                    "imitation.warmup_noise_std: {std} is not a finite standard deviation"
                ))
            })?;
            for (a, &l) in out.actions.iter_mut().zip(labels) {
                *a = l + rand::Rng::sample(rng, noise);
            }
        }
        Ok(out)
    }

    /// The bootstrap value of the group's current observation.
    fn value(&self, g: &Group) -> Result<Vec<f32>> {
        Ok(g.batch.value(self.policy, self.dev)?)
    }
}

/// Mutable borrows of two different groups.
fn pair_mut(groups: &mut [Group], a: usize, b: usize) -> (&mut Group, &mut Group) {
    debug_assert_ne!(a, b);
    if a < b {
        let (lo, hi) = groups.split_at_mut(b);
        (&mut lo[a], &mut hi[0])
    } else {
        let (lo, hi) = groups.split_at_mut(a);
        (&mut hi[0], &mut lo[b])
    }
}

#[cfg(test)]
mod tests;
