//! A point mass reaching a 2D goal and a small MLP Gaussian actor-critic: the reference
//! fixture the tests, benches and the DD-PPO example train, and a worked example of driving
//! [`RolloutStorage`], [`ppo_update`](crate::ppo_update) and [`should_preempt`] — what the
//! trainer does with the real task and policy.
//!
//! Environment: position and goal in `[-1, 1]²` (at least 0.5 apart), action `a ∈ `[-1, 1]`²`
//! (clipped) moves the mass by `step_size · a`; reward `d_{t−1} − d_t − slack`, plus
//! `success_reward` when within `goal_radius` (episode ends); timeout after `max_steps`.
//! Observation: the goal relative to the mass (2). Auxiliary target: the distance to the goal.

use candle_core::{Device, Tensor, Var};
use candle_nn::{Linear, Module};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::{
    ActorCritic, BufferSpec, Communicator, Evaluated, MiniBatch, PpoConfig, Result, RolloutStorage,
    Step, StorageSpec, should_preempt,
};

/// Point-mass environment parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct PointMassConfig {
    pub num_envs: usize,
    pub max_steps: u32,
    pub step_size: f32,
    pub goal_radius: f32,
    pub success_reward: f32,
    pub slack: f32,
}

impl Default for PointMassConfig {
    fn default() -> Self {
        Self {
            num_envs: 8,
            max_steps: 50,
            step_size: 0.1,
            goal_radius: 0.1,
            success_reward: 1.0,
            slack: 0.01,
        }
    }
}

/// One finished episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeEnd {
    pub ret: f32,
    pub success: bool,
    pub steps: u32,
}

/// N point masses stepped together; the fields are the whole state (for checkpoints).
#[derive(Debug, Clone)]
pub struct PointMass {
    pub cfg: PointMassConfig,
    /// N × 2
    pub pos: Vec<f32>,
    /// N × 2
    pub goal: Vec<f32>,
    pub t: Vec<u32>,
    pub ret: Vec<f32>,
    pub rng: ChaCha8Rng,
    /// Episodes finished since the caller last cleared it.
    pub finished: Vec<EpisodeEnd>,
}

impl PointMass {
    pub fn new(cfg: PointMassConfig, seed: u64) -> Self {
        let n = cfg.num_envs;
        let mut env = Self {
            pos: vec![0.0; 2 * n],
            goal: vec![0.0; 2 * n],
            t: vec![0; n],
            ret: vec![0.0; n],
            rng: ChaCha8Rng::seed_from_u64(seed),
            finished: Vec::with_capacity(4 * n),
            cfg,
        };
        for e in 0..n {
            env.reset(e);
        }
        env
    }

    fn reset(&mut self, e: usize) {
        loop {
            let p: [f32; 4] = std::array::from_fn(|_| self.rng.random_range(-1.0..1.0));
            if (p[0] - p[2]).hypot(p[1] - p[3]) >= 0.5 {
                self.pos[2 * e..2 * e + 2].copy_from_slice(&p[..2]);
                self.goal[2 * e..2 * e + 2].copy_from_slice(&p[2..]);
                break;
            }
        }
        self.t[e] = 0;
        self.ret[e] = 0.0;
    }

    fn dist(&self, e: usize) -> f32 {
        (self.goal[2 * e] - self.pos[2 * e]).hypot(self.goal[2 * e + 1] - self.pos[2 * e + 1])
    }

    /// Goal relative to the mass, N × 2.
    pub fn observe(&self, out: &mut [f32]) {
        for (o, (g, p)) in out.iter_mut().zip(self.goal.iter().zip(&self.pos)) {
            *o = g - p;
        }
    }

    /// Distance to the goal, N.
    pub fn aux_target(&self, out: &mut [f32]) {
        for (e, o) in out.iter_mut().enumerate() {
            *o = self.dist(e);
        }
    }

    /// Steps every env (resetting finished ones), writing rewards and masks (1 − done).
    pub fn step(&mut self, actions: &[f32], rewards: &mut [f32], masks: &mut [f32]) {
        for e in 0..self.cfg.num_envs {
            let before = self.dist(e);
            for k in 0..2 {
                self.pos[2 * e + k] += self.cfg.step_size * actions[2 * e + k].clamp(-1.0, 1.0);
            }
            self.t[e] += 1;
            let after = self.dist(e);
            let success = after < self.cfg.goal_radius;
            let r = before - after - self.cfg.slack
                + if success {
                    self.cfg.success_reward
                } else {
                    0.0
                };
            self.ret[e] += r;
            rewards[e] = r;
            let done = success || self.t[e] >= self.cfg.max_steps;
            masks[e] = if done { 0.0 } else { 1.0 };
            if done {
                self.finished.push(EpisodeEnd {
                    ret: self.ret[e],
                    success,
                    steps: self.t[e],
                });
                self.reset(e);
            }
        }
    }
}

/// Seeded layers on one device, collecting their variables by name.
struct SeededInit<'a> {
    rng: ChaCha8Rng,
    dev: &'a Device,
    vars: Vec<(String, Var)>,
}

impl SeededInit<'_> {
    /// `name.weight` and `name.bias` of an `inp → out` layer: PyTorch's default Linear init,
    /// U(±1/√in), optionally scaled down (output heads).
    fn linear(&mut self, name: &str, inp: usize, out: usize, scale: f32) -> Result<Linear> {
        let rng = &mut self.rng;
        let bound = scale / (inp as f32).sqrt();
        let w: Vec<f32> = (0..inp * out)
            .map(|_| rng.random_range(-bound..bound))
            .collect();
        let b: Vec<f32> = (0..out).map(|_| rng.random_range(-bound..bound)).collect();
        let w = Var::from_vec(w, (out, inp), self.dev)?;
        let b = Var::from_vec(b, out, self.dev)?;
        let lin = Linear::new(w.as_tensor().clone(), Some(b.as_tensor().clone()));
        self.vars.push((format!("{name}.weight"), w));
        self.vars.push((format!("{name}.bias"), b));
        Ok(lin)
    }
}

/// The shape of an [`MlpActorCritic`].
#[derive(Debug, Clone, Copy)]
pub struct MlpConfig<'a> {
    /// The observation buffer it reads.
    pub obs_name: &'a str,
    /// Observation width.
    pub obs_dim: usize,
    /// Action width.
    pub act_dim: usize,
    /// Width of the hidden layers.
    pub hidden: usize,
    /// The auxiliary head's target buffer and loss coefficient, if any.
    pub aux: Option<(&'a str, f32)>,
}

impl MlpConfig<'static> {
    /// The [`PointMass`] task's network: 2-d goal in, 2-d action out, and the `dist`
    /// auxiliary target at 0.1.
    pub fn point_mass(hidden: usize) -> Self {
        Self {
            obs_name: "goal",
            obs_dim: 2,
            act_dim: 2,
            hidden,
            aux: Some(("dist", 0.1)),
        }
    }
}

/// Feed-forward Gaussian actor-critic: actor `obs → 64 → 64 → tanh μ`, state-independent
/// `log σ`, critic `obs → 64 → 64 → 1`, and an optional auxiliary head predicting the next
/// step's target (`aux` of the batch, row t + 1) from the actor's first layer, MSE × coef.
#[derive(Debug)]
pub struct MlpActorCritic {
    obs_name: String,
    actor: [Linear; 3],
    critic: [Linear; 3],
    log_std: Var,
    aux: Option<(String, f32, Linear)>,
    vars: Vec<(String, Var)>,
    device: Device,
}

impl MlpActorCritic {
    /// Seeded initialisation (candle's CPU RNG cannot be seeded).
    pub fn new(cfg: &MlpConfig<'_>, seed: u64, device: &Device) -> Result<Self> {
        let MlpConfig {
            obs_name,
            obs_dim,
            act_dim,
            hidden,
            aux,
        } = *cfg;
        let mut init = SeededInit {
            rng: ChaCha8Rng::seed_from_u64(seed),
            dev: device,
            vars: Vec::new(),
        };
        let actor = [
            init.linear("actor.0", obs_dim, hidden, 1.0)?,
            init.linear("actor.1", hidden, hidden, 1.0)?,
            init.linear("actor.mu", hidden, act_dim, 0.01)?,
        ];
        let critic = [
            init.linear("critic.0", obs_dim, hidden, 1.0)?,
            init.linear("critic.1", hidden, hidden, 1.0)?,
            init.linear("critic.v", hidden, 1, 1.0)?,
        ];
        let log_std = Var::from_vec(vec![-0.5f32; act_dim], act_dim, device)?;
        init.vars.push(("log_std".into(), log_std.clone()));
        let aux = match aux {
            Some((name, coef)) => {
                Some((name.to_string(), coef, init.linear("aux", hidden, 1, 1.0)?))
            }
            None => None,
        };
        Ok(Self {
            obs_name: obs_name.to_string(),
            actor,
            critic,
            log_std,
            aux,
            vars: init.vars,
            device: device.clone(),
        })
    }

    /// (μ, first actor layer features, value) for observations `[.., obs_dim]`.
    fn forward(&self, obs: &Tensor) -> Result<(Tensor, Tensor, Tensor)> {
        let h1 = self.actor[0].forward(obs)?.tanh()?;
        let h2 = self.actor[1].forward(&h1)?.tanh()?;
        let mu = self.actor[2].forward(&h2)?.tanh()?;
        let c = self.critic[1]
            .forward(&self.critic[0].forward(obs)?.tanh()?)?
            .tanh()?;
        let v = self.critic[2].forward(&c)?;
        Ok((mu, h1, v))
    }

    /// Samples actions for N observations (N × obs_dim), writing actions, log-probs, values.
    pub fn act(
        &self,
        obs: &[f32],
        rng: &mut impl Rng,
        actions: &mut [f32],
        log_probs: &mut [f32],
        values: &mut [f32],
    ) -> Result<()> {
        let n = values.len();
        let x = Tensor::from_slice(obs, (n, obs.len() / n), &self.device)?;
        let (mu, _, v) = self.forward(&x)?;
        let mu = mu.to_vec2::<f32>()?;
        let log_std = self.log_std.as_tensor().to_vec1::<f32>()?;
        let d = log_std.len();
        let v = v.flatten_all()?.to_vec1::<f32>()?;
        let half_log_2pi = 0.5 * (2.0 * std::f32::consts::PI).ln();
        for e in 0..n {
            let mut lp = 0.0;
            for k in 0..d {
                let z: f32 = rng.sample(StandardNormal);
                actions[e * d + k] = mu[e][k] + log_std[k].exp() * z;
                lp += -0.5 * z * z - log_std[k] - half_log_2pi;
            }
            log_probs[e] = lp;
            values[e] = v[e];
        }
        Ok(())
    }

    /// Values of N observations.
    pub fn value(&self, obs: &[f32], values: &mut [f32]) -> Result<()> {
        let n = values.len();
        let x = Tensor::from_slice(obs, (n, obs.len() / n), &self.device)?;
        let (_, _, v) = self.forward(&x)?;
        values.copy_from_slice(&v.flatten_all()?.to_vec1::<f32>()?);
        Ok(())
    }
}

impl ActorCritic for MlpActorCritic {
    fn evaluate(&self, batch: &MiniBatch) -> Result<Evaluated> {
        let obs = batch.obs(&self.obs_name)?;
        let (mu, h1, value) = self.forward(obs)?;
        let log_std = self.log_std.as_tensor();
        let half_log_2pi = 0.5 * (2.0 * std::f64::consts::PI).ln();
        let z = batch
            .actions
            .broadcast_sub(&mu)?
            .broadcast_div(&log_std.exp()?)?;
        let log_prob =
            ((z.sqr()?.affine(-0.5, -half_log_2pi)?).broadcast_sub(log_std)?).sum_keepdim(2)?;
        let entropy = log_std.affine(1.0, 0.5 + half_log_2pi)?.sum_all()?;
        let (aux_loss, aux_terms) = match &self.aux {
            Some((name, coef, head)) if batch.num_steps > 1 => {
                let t = batch.num_steps;
                // predict row t + 1 from observation t, where both belong to one episode
                let pred = head.forward(&h1.narrow(0, 0, t - 1)?)?;
                let target = batch.aux(name)?.narrow(0, 1, t - 1)?;
                let valid = batch.masks.narrow(0, 1, t - 1)?;
                let se = ((pred - target)?.sqr()? * &valid)?.sum_all()?;
                let count = valid.sum_all()?.affine(1.0, 1e-6)?;
                let mse = se.div(&count)?;
                (
                    Some(mse.affine(f64::from(*coef), 0.0)?),
                    vec![(name.clone(), mse)],
                )
            }
            _ => (None, Vec::new()),
        };
        Ok(Evaluated {
            log_prob,
            entropy,
            value,
            aux_loss,
            aux_terms,
            imitation_loss: None,
        })
    }

    fn named_vars(&self) -> Vec<(String, Var)> {
        self.vars.clone()
    }
}

/// Storage layout for the point mass: observation `goal` `[2]`, target `dist` `[1]`, no recurrence.
pub fn point_mass_spec(num_envs: usize, num_steps: usize) -> StorageSpec {
    StorageSpec {
        num_envs,
        num_steps,
        obs: vec![BufferSpec::new("goal", &[2])],
        aux: vec![BufferSpec::new("dist", &[1])],
        action_dim: 2,
        num_beliefs: 0,
        hidden_size: 0,
    }
}

/// Writes the environments' current observation and target into row 0 of `storage`.
pub fn start(env: &PointMass, storage: &mut RolloutStorage) -> Result<()> {
    let n = env.cfg.num_envs;
    let (mut obs, mut aux) = (vec![0.0; 2 * n], vec![0.0; n]);
    env.observe(&mut obs);
    env.aux_target(&mut aux);
    storage.set_first(&[&obs], &[&aux], &[])
}

/// Collects one rollout (until full, or preempted by DD-PPO), then computes its returns.
/// Returns the number of steps collected.
pub fn collect(
    model: &MlpActorCritic,
    env: &mut PointMass,
    storage: &mut RolloutStorage,
    cfg: &PpoConfig,
    comm: &mut impl Communicator,
    rng: &mut impl Rng,
) -> Result<usize> {
    let n = env.cfg.num_envs;
    let (mut actions, mut lp, mut values) = (vec![0.0; 2 * n], vec![0.0; n], vec![0.0; n]);
    let (mut rewards, mut masks) = (vec![0.0; n], vec![0.0; n]);
    let (mut obs, mut aux) = (vec![0.0; 2 * n], vec![0.0; n]);
    while !storage.is_full() {
        model.act(
            storage.current_obs(0),
            rng,
            &mut actions,
            &mut lp,
            &mut values,
        )?;
        env.step(&actions, &mut rewards, &mut masks);
        env.observe(&mut obs);
        env.aux_target(&mut aux);
        storage.insert(&Step {
            obs: &[&obs],
            aux: &[&aux],
            hidden: &[],
            actions: &actions,
            log_probs: &lp,
            values: &values,
            rewards: &rewards,
            masks: &masks,
        })?;
        if should_preempt(comm, cfg, storage.step())? {
            break;
        }
    }
    comm.finish_rollout()?;
    model.value(storage.current_obs(0), &mut values)?;
    storage.compute_returns(&values, cfg)?;
    Ok(storage.step())
}
