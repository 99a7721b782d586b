//! The one batched step loop: a [`Batch`] of environments acts through the policy and steps.
//!
//! [`Batch::act`] encodes nothing itself: it builds the [`PolicyInput`](policy::PolicyInput)
//! from the batch's observation rows (written by the [`ObsEncoder`] after every step) and runs
//! `Policy::act`; [`Batch::step`] steps the [`VecEnv`] and re-encodes. The trainer's rollout
//! drives batches step by step (storing every step), and [`play_episodes`] drives one until
//! every environment has played its share: the trainer's evaluation and the evaluator's.

use candle_core::{Device, Tensor};
use policy::{Policy, PolicyConfig};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use task::{Agent, FinishedEpisode, Observation, OracleConfig, StepTiming, VecEnv};

use crate::Result;
use crate::encoder::ObsEncoder;

/// What one act on a batch returned, as host buffers (environment order).
#[derive(Debug, Clone, Default)]
pub struct Acted {
    /// `n × 2` actions.
    pub actions: Vec<f32>,
    /// `n` log-probabilities.
    pub log_probs: Vec<f32>,
    /// `n` values.
    pub values: Vec<f32>,
    /// The new recurrent state, `beliefs × n × H`.
    pub hidden: Vec<f32>,
}

/// A scripted agent per environment that labels every step with the action it would take
/// (imitation learning, `imitation.teacher`): after each step it is reset where an episode
/// begins and asked for the action of the new state, which the batch keeps as the
/// [`AuxField::ExpertAction`](crate::AuxField::ExpertAction) rows. The environments still step
/// with the policy's own actions, so the rollout stays on-policy for PPO.
struct Teacher {
    agents: Vec<Box<dyn Agent>>,
    /// Scripted agents may draw (none of the shipped teachers does): a fixed stream, so
    /// labels depend on nothing but the states.
    rng: ChaCha8Rng,
}

impl std::fmt::Debug for Teacher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Teacher")
            .field("agents", &self.agents.len())
            .finish_non_exhaustive()
    }
}

/// Environments with their current observation rows, auxiliary targets, rewards, masks and
/// recurrent state.
#[derive(Debug)]
pub struct Batch {
    venv: VecEnv,
    encoder: ObsEncoder,
    /// Current observations, one `n × len` buffer per observation field.
    obs: Vec<Vec<f32>>,
    /// Current auxiliary targets, per aux field.
    aux: Vec<Vec<f32>>,
    /// Masks to act with (1 − done after the last step).
    masks: Vec<f32>,
    rewards: Vec<f32>,
    /// Recurrent state to act from, `beliefs × n × H`.
    hidden: Vec<f32>,
    num_beliefs: usize,
    hidden_size: usize,
    /// The imitation teacher; its labels are the last `aux` buffer.
    teacher: Option<Teacher>,
}

impl Batch {
    /// `venv`'s environments for a policy of config `policy`, their current observations encoded (by the [`ObsEncoder`] of `policy` and
    /// `venv`'s sensor camera), masks 0 (every environment starts an episode), the recurrent
    /// state zero.
    pub fn new(venv: VecEnv, policy: &PolicyConfig, compass_sectors: usize) -> Result<Self> {
        let encoder = ObsEncoder::new(policy, compass_sectors, venv.camera())?;
        let (num_beliefs, hidden_size) = (policy.num_beliefs(), policy.hidden);
        let n = venv.num_envs();
        let mut b = Self {
            obs: encoder.obs_rows(n),
            aux: encoder.aux_rows(n),
            encoder,
            venv,
            masks: vec![0.0; n],
            rewards: vec![0.0; n],
            hidden: vec![0.0; num_beliefs * n * hidden_size],
            num_beliefs,
            hidden_size,
            teacher: None,
        };
        b.encode();
        Ok(b)
    }

    /// The batch with scripted teacher `name` (`oracle`, `oracle_yield`, … as
    /// [`task::scripted_agent`]) labelling every step from now on: its actions, clipped to
    /// `[-1, 1]²`, become one more auxiliary buffer, after the encoder's
    /// ([`crate::expert_action_spec`]; [`Batch::aux_specs`] lists it). The current state is
    /// labelled at once.
    pub fn with_teacher(mut self, name: &str, cfg: OracleConfig) -> Result<Self> {
        let n = self.num_envs();
        let agents = (0..n)
            .map(|_| task::scripted_agent(name, cfg))
            .collect::<task::Result<Vec<_>>>()?;
        self.teacher = Some(Teacher {
            agents,
            rng: ChaCha8Rng::seed_from_u64(0),
        });
        self.aux.push(vec![0.0; n * policy::ACTION_DIM]);
        // every environment starts an episode: the teacher is reset for each
        self.label(true);
        Ok(self)
    }

    /// The auxiliary buffers' specs in the order of [`Batch::aux`]: the encoder's, then the
    /// teacher's actions when there is a teacher.
    pub fn aux_specs(&self) -> Vec<ppo::BufferSpec> {
        let mut v = self.encoder.aux_specs();
        if self.teacher.is_some() {
            v.push(crate::expert_action_spec());
        }
        v
    }

    /// The teacher's actions for the current states (`n × 2`), when the batch has a teacher.
    pub fn teacher_actions(&self) -> Option<&[f32]> {
        self.teacher.as_ref()?;
        self.aux.last().map(Vec::as_slice)
    }

    /// The teacher's action for every environment's current state (its last `aux` buffer);
    /// `all_new`: every environment starts an episode, else those whose mask is 0.
    fn label(&mut self, all_new: bool) {
        let Some(t) = self.teacher.as_mut() else {
            return;
        };
        let Some(buf) = self.aux.last_mut() else {
            return;
        };
        for (i, agent) in t.agents.iter_mut().enumerate() {
            let env = self.venv.env(i);
            if all_new || self.masks[i] == 0.0 {
                agent.reset(env);
            }
            let a = if env.is_done() {
                [0.0, 0.0]
            } else {
                agent.act(env, &mut t.rng)
            };
            let row = &mut buf[i * policy::ACTION_DIM..(i + 1) * policy::ACTION_DIM];
            row[0] = a[0].clamp(-1.0, 1.0);
            row[1] = a[1].clamp(-1.0, 1.0);
        }
    }

    /// Number of environments.
    pub fn num_envs(&self) -> usize {
        self.masks.len()
    }

    /// The environments.
    pub fn venv(&self) -> &VecEnv {
        &self.venv
    }

    /// The environments, mutably (deactivation, trajectory logs).
    pub fn venv_mut(&mut self) -> &mut VecEnv {
        &mut self.venv
    }

    /// The encoder.
    pub fn encoder(&self) -> &ObsEncoder {
        &self.encoder
    }

    /// Current observation rows (storage order).
    pub fn obs(&self) -> &[Vec<f32>] {
        &self.obs
    }

    /// Current auxiliary target rows.
    pub fn aux(&self) -> &[Vec<f32>] {
        &self.aux
    }

    /// Rewards of the last step.
    pub fn rewards(&self) -> &[f32] {
        &self.rewards
    }

    /// Masks to act with.
    pub fn masks(&self) -> &[f32] {
        &self.masks
    }

    /// Sets the acting state (a rollout continuing from its storage's current row): every
    /// observation row, the masks and the recurrent state.
    pub fn load(&mut self, obs: &[&[f32]], masks: &[f32], hidden: &[f32]) {
        for (dst, src) in self.obs.iter_mut().zip(obs) {
            dst.copy_from_slice(src);
        }
        self.masks.copy_from_slice(masks);
        self.hidden.copy_from_slice(hidden);
    }

    fn encode(&mut self) {
        let obs: Vec<&Observation> = (0..self.venv.num_envs())
            .map(|i| self.venv.observation(i))
            .collect();
        let frames = self.venv.frames().unwrap_or(&[]);
        self.encoder.write_obs(&obs, frames, &mut self.obs);
        self.encoder.write_aux(&obs, &mut self.aux);
    }

    /// Acts on the current observations, sampling the actions from `rng` unless
    /// `deterministic` (the Gaussian mean); the batch then carries the returned recurrent
    /// state to its next act.
    pub fn act(
        &mut self,
        policy: &Policy,
        deterministic: bool,
        rng: &mut ChaCha8Rng,
        device: &Device,
    ) -> Result<Acted> {
        let out = self.run(policy, deterministic, rng, device)?;
        self.hidden.copy_from_slice(&out.hidden);
        Ok(out)
    }

    /// The value of the current observations (a bootstrap value): the Gaussian mean act, no
    /// noise drawn, the batch's state untouched.
    pub fn value(&self, policy: &Policy, device: &Device) -> Result<Vec<f32>> {
        Ok(self
            .run(policy, true, &mut ChaCha8Rng::seed_from_u64(0), device)?
            .values)
    }

    /// The policy input of the current observations and masks (what [`Batch::act`] acts on).
    pub fn input(&self, device: &Device) -> Result<policy::PolicyInput> {
        let rows: Vec<&[f32]> = self.obs.iter().map(Vec::as_slice).collect();
        self.encoder.input(&rows, &self.masks, device)
    }

    fn run(
        &self,
        policy: &Policy,
        deterministic: bool,
        rng: &mut ChaCha8Rng,
        device: &Device,
    ) -> Result<Acted> {
        let input = self.input(device)?;
        let n = self.num_envs();
        let hidden = Tensor::from_slice(
            &self.hidden,
            (self.num_beliefs, n, self.hidden_size),
            device,
        )?;
        // on a rayon worker, as the PPO update: the policy's parallel loops start there
        // instead of waking the pool from outside; `act` waits on nothing, so this cannot
        // deadlock even with one thread and the overlapped rollout's stepping thread
        let out = rayon::scope(|_| policy.act(&input, &hidden, deterministic, rng))?;
        Ok(Acted {
            actions: out.action.flatten_all()?.to_vec1::<f32>()?,
            log_probs: out.log_prob.flatten_all()?.to_vec1::<f32>()?,
            values: out.value.flatten_all()?.to_vec1::<f32>()?,
            hidden: out.hidden.flatten_all()?.to_vec1::<f32>()?,
        })
    }

    /// Steps the environments with `actions` (`n × 2`), renders them and encodes their new
    /// observations, targets, rewards and masks. The time spent encoding counts as `env_s`.
    pub fn step(&mut self, actions: &[f32]) -> Result<StepTiming> {
        let acts: Vec<[f32; 2]> = actions.chunks_exact(2).map(|f| [f[0], f[1]]).collect();
        let mut st = self.venv.step(&acts)?;
        self.venv
            .rewards_and_masks(&mut self.rewards, &mut self.masks);
        let t = std::time::Instant::now();
        self.encode();
        self.label(false);
        st.env_s += t.elapsed().as_secs_f64();
        Ok(st)
    }
}

/// The [`play_episodes`] quotas of `n` environments (`1 ≤ n ≤ total`) sharing `total`
/// episodes in split order, environment `i` playing episodes `i, i + n, …`: the first
/// `total % n` environments play one more.
pub fn split_quotas(total: usize, n: usize) -> Vec<usize> {
    (0..n).map(|i| (total - i).div_ceil(n)).collect()
}

/// Runs `policy` on `batch` until environment `i` has finished `quotas[i]` episodes (then it
/// is deactivated), acting with the Gaussian mean when `deterministic`, else sampling from
/// `rng`. Every finished episode of an active environment is handed to `on_finished` with the
/// environments (for its trajectory log) in environment order, step after step; its error
/// (the caller's type, which takes this crate's) stops the loop.
pub fn play_episodes<F, E>(
    batch: &mut Batch,
    policy: &Policy,
    quotas: &[usize],
    deterministic: bool,
    rng: &mut ChaCha8Rng,
    device: &Device,
    mut on_finished: F,
) -> std::result::Result<(), E>
where
    F: FnMut(&mut VecEnv, usize, FinishedEpisode) -> std::result::Result<(), E>,
    E: From<crate::RuntimeError>,
{
    let mut done = vec![0usize; batch.num_envs()];
    for (i, q) in quotas.iter().enumerate() {
        if *q == 0 {
            batch.venv.deactivate(i);
        }
    }
    while batch.venv.any_active() {
        let acted = batch.act(policy, deterministic, rng, device)?;
        batch.step(&acted.actions)?;
        let finished: Vec<(usize, FinishedEpisode)> = batch
            .venv
            .finished_episodes()
            .map(|(i, f)| (i, f.clone()))
            .collect();
        for (i, f) in finished {
            on_finished(&mut batch.venv, i, f)?;
            done[i] += 1;
            if done[i] >= quotas[i] {
                batch.venv.deactivate(i);
            }
        }
    }
    Ok(())
}
