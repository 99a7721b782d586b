//! The PPO update: clipped surrogate, (clipped) value loss, entropy bonus and the model's
//! weighted auxiliary losses; global gradient-norm clipping; Adam; gradient averaging over
//! DD-PPO ranks.

use std::sync::{Arc, Mutex, PoisonError};

use candle_core::{DType, Device, Tensor, Var};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::{Adam, Communicator, Error, MiniBatch, PpoConfig, Result, RolloutStorage};

/// What a model returns for one minibatch (all with gradients attached).
#[derive(Debug, Clone)]
pub struct Evaluated {
    /// Log-probability of `batch.actions` under the current policy: T × k elements, any shape
    /// (`[T, k, 1]`, `[T, k]` or `[T·k]`), time-major like the batch.
    pub log_prob: Tensor,
    /// Entropy of the action distribution: T × k elements, or one scalar (already a mean).
    pub entropy: Tensor,
    /// Value estimates: T × k elements, time-major.
    pub value: Tensor,
    /// The auxiliary loss, a scalar already weighted per task (SPEC §6 coefficients); `None`
    /// for a model without auxiliary tasks. Multiplied by `PpoConfig::aux_loss_coef`.
    pub aux_loss: Option<Tensor>,
    /// Per-task auxiliary losses for logging (scalars; not added to the loss).
    pub aux_terms: Vec<(String, Tensor)>,
    /// An imitation (behaviour-cloning) loss, a scalar already weighted by the model's own
    /// schedule, added to the total as it is (not scaled by `aux_loss_coef`); `None` for a
    /// model trained by RL alone. Models log it among `aux_terms` if they want it seen.
    pub imitation_loss: Option<Tensor>,
}

/// A recurrent (or feed-forward) actor-critic the update can train. `Sync`, since a
/// data-parallel update (`PpoConfig::data_parallel`) evaluates shards on several threads at once.
pub trait ActorCritic: Sync {
    /// Re-evaluates a minibatch of whole sequences (starting from `batch.hidden`, resetting the
    /// state where `batch.masks` is 0) with gradients attached.
    fn evaluate(&self, batch: &MiniBatch) -> Result<Evaluated>;

    /// [`ActorCritic::evaluate`] for one shard of a data-parallel minibatch, with any
    /// randomness (dropout, subsampling) drawn from `rng` (seeded from
    /// [`ActorCritic::shard_seeds`]) instead of the model's own generator, so that shards run
    /// at once and the update stays deterministic. `link` exchanges detached tensors with the
    /// minibatch's other shards, for terms that span the whole minibatch (a normaliser,
    /// negatives drawn from every shard's rows); the update multiplies the returned losses by
    /// [`ShardLink::weight`]. The default ignores `rng` and `link` and calls `evaluate` (a
    /// model without randomness whose losses are means over samples).
    fn evaluate_shard(
        &self,
        batch: &MiniBatch,
        rng: &mut ChaCha8Rng,
        link: &ShardLink<'_>,
    ) -> Result<Evaluated> {
        let _ = (rng, link);
        self.evaluate(batch)
    }

    /// Seeds of the generators of one minibatch's `n` data-parallel shards, drawn from the
    /// model's own generator (checkpointed with it), so that the update's own RNG, which
    /// shuffles the minibatches, runs the same with and without shards. The default: zeros
    /// (a model without randomness).
    fn shard_seeds(&self, n: usize) -> Vec<u64> {
        vec![0; n]
    }

    /// Every trainable variable with a unique name (e.g. candle `VarMap` keys); the optimizer
    /// sorts them by name.
    fn named_vars(&self) -> Vec<(String, Var)>;
}

/// Means over the update's minibatch steps.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct UpdateStats {
    pub value_loss: f32,
    pub action_loss: f32,
    pub entropy: f32,
    /// The auxiliary loss as added to the total (after `aux_loss_coef`).
    pub aux_loss: f32,
    /// The model's per-task auxiliary terms, in its order.
    pub aux_terms: Vec<(String, f32)>,
    pub total_loss: f32,
    /// Global gradient norm before clipping (after averaging over ranks).
    pub grad_norm: f32,
    /// Share of samples whose ratio left `[1 − ε, 1 + ε]`.
    pub clip_frac: f32,
    /// Mean of old − new log-probability (a KL estimate).
    pub approx_kl: f32,
    /// Optimizer steps taken (epochs × minibatches).
    pub minibatch_steps: usize,
    /// Samples in the rollout (steps × environments), on this rank.
    pub samples: usize,
}

/// Normalised advantages over the whole rollout (over all ranks): pooled mean and population
/// standard deviation from allreduced sums, `(a − mean) / (std + 1e-5)`.
pub fn normalized_advantages(adv: &[f32], comm: &mut impl Communicator) -> Result<Vec<f32>> {
    let mut sums = [0.0f64; 3];
    for &a in adv {
        sums[0] += f64::from(a);
        sums[1] += f64::from(a) * f64::from(a);
    }
    sums[2] = adv.len() as f64;
    comm.allreduce_sum_f64(&mut sums)?;
    let mean = sums[0] / sums[2];
    let var = (sums[1] / sums[2] - mean * mean).max(0.0);
    let denom = var.sqrt() + 1e-5;
    Ok(adv
        .iter()
        .map(|&a| ((f64::from(a) - mean) / denom) as f32)
        .collect())
}

/// One PPO update over a rollout whose returns are computed
/// ([`RolloutStorage::compute_returns`]): `ppo_epoch` passes, each over `num_mini_batch`
/// groups of whole environment sequences, one Adam step per group, gradients averaged over
/// `comm`'s ranks before clipping.
///
/// The update is all or nothing: on any error, including [`Error::NonFinite`] for a NaN/inf
/// loss or gradient on any rank, the parameters and optimizer state are restored to what
/// they were before the call. Learning rate and clip come from `opt` and `cfg.clip_param`
/// (apply [`PpoConfig::schedule`] before the call for linear decay).
pub fn ppo_update<M: ActorCritic + ?Sized>(
    model: &M,
    opt: &mut Adam,
    storage: &RolloutStorage,
    cfg: &PpoConfig,
    comm: &mut impl Communicator,
    rng: &mut impl Rng,
) -> Result<UpdateStats> {
    update_with(model, opt, storage, cfg, comm, rng, Objective::Ppo)
}

/// Which loss an update minimises.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Objective {
    /// PPO's clipped surrogate, value and entropy terms (plus any imitation term the model
    /// returns): [`ppo_update`].
    Ppo,
    /// Behaviour cloning on a rollout collected with a teacher driving (a warm start before
    /// PPO): `value_loss_coef · L_V + imitation + aux_loss_coef · aux`, no clipped surrogate
    /// and no entropy bonus, since the actions were the teacher's, not the policy's. The
    /// model must return an `imitation_loss` (else a shape error naming it).
    Imitation,
}

/// The update of `objective`: the passes of [`ppo_update`] (`ppo_epoch` × `num_mini_batch`,
/// clipping, Adam, ranks, all or nothing: parameters and optimizer restored on any error).
pub fn update_with<M: ActorCritic + ?Sized>(
    model: &M,
    opt: &mut Adam,
    storage: &RolloutStorage,
    cfg: &PpoConfig,
    comm: &mut impl Communicator,
    rng: &mut impl Rng,
    objective: Objective,
) -> Result<UpdateStats> {
    cfg.validate()?;
    let snapshot = opt
        .vars()
        .iter()
        .map(|(_, v)| v.as_tensor().copy())
        .collect::<candle_core::Result<Vec<_>>>()?;
    let state = opt.state();
    let out = Update {
        model,
        opt: &mut *opt,
        cfg,
        comm,
        objective,
    }
    .run(storage, rng);
    if out.is_err() {
        for ((_, var), saved) in opt.vars().iter().zip(&snapshot) {
            var.set(saved)?;
        }
        opt.load_state(&state)?;
    }
    out
}

/// One update's fixed parts: what [`update_with`] was called with, less the rollout.
struct Update<'a, M: ?Sized, C> {
    model: &'a M,
    opt: &'a mut Adam,
    cfg: &'a PpoConfig,
    comm: &'a mut C,
    objective: Objective,
}

impl<M: ActorCritic + ?Sized, C: Communicator> Update<'_, M, C> {
    /// `ppo_epoch` passes over `num_mini_batch` groups; the means of the steps' statistics.
    fn run(&mut self, storage: &RolloutStorage, rng: &mut impl Rng) -> Result<UpdateStats> {
        let device = self.opt.vars()[0].1.device().clone();
        let raw = storage.advantages()?;
        let adv = if self.cfg.use_normalized_advantage {
            normalized_advantages(&raw, &mut *self.comm)?
        } else {
            raw
        };
        let mut means = StatsMean::default();
        for _ in 0..self.cfg.ppo_epoch {
            for group in storage.env_groups(self.cfg.num_mini_batch, rng)? {
                let shards = self.cfg.data_parallel.clamp(1, group.len());
                let pass = if shards == 1 {
                    let mb = storage.minibatch(&group, &adv, &device)?;
                    let ctx = self.pass_context(&device);
                    ctx.pass(&mb, 1.0, None)?
                } else {
                    self.sharded_pass(storage, &group, &adv, shards, &device)?
                };
                means.add(&self.step(pass)?);
            }
        }
        Ok(means.finish(storage.step() * storage.spec().num_envs))
    }

    fn pass_context<'c>(&'c self, device: &'c Device) -> PassContext<'c, M> {
        PassContext {
            model: self.model,
            cfg: self.cfg,
            objective: self.objective,
            vars: self.opt.vars(),
            device,
        }
    }

    /// One minibatch as `shards` shards of its environments (contiguous, as even as the count
    /// allows), each evaluated and differentiated on its own one-thread pool at once, with its
    /// loss weighted by its share of the samples; the statistics are the weighted sums and the
    /// gradients the sum, in shard order (so the result does not depend on timing).
    fn sharded_pass(
        &self,
        storage: &RolloutStorage,
        group: &[usize],
        adv: &[f32],
        shards: usize,
        device: &Device,
    ) -> Result<Pass> {
        let (base, extra) = (group.len() / shards, group.len() % shards);
        let mut parts = Vec::with_capacity(shards);
        let mut start = 0;
        for i in 0..shards {
            let len = base + usize::from(i < extra);
            parts.push(storage.minibatch(&group[start..start + len], adv, device)?);
            start += len;
        }
        let seeds = self.model.shard_seeds(shards);
        if seeds.len() != shards {
            return Err(Error::shape(
                "model shard_seeds",
                format!("{shards} seeds"),
                seeds.len(),
            ));
        }
        let samples: usize = parts.iter().map(MiniBatch::num_samples).sum();
        let weights: Vec<f64> = parts
            .iter()
            .map(|p| p.num_samples() as f64 / samples as f64)
            .collect();
        let pools = shard_pools(shards)?;
        let ctx = self.pass_context(device);
        let gather = Gather::new(shards);
        let outs: Vec<Result<Pass>> = std::thread::scope(|s| {
            let jobs: Vec<_> = parts
                .iter()
                .zip(&seeds)
                .zip(&weights)
                .zip(&pools)
                .enumerate()
                .map(|(i, (((mb, &seed), &w), pool))| {
                    let (ctx, gather) = (&ctx, &gather);
                    s.spawn(move || {
                        let _leave = LeaveOnDrop { gather, index: i };
                        pool.install(|| {
                            let mut rng = ChaCha8Rng::seed_from_u64(seed);
                            ctx.pass(mb, w, Some((&mut rng, &gather.link(i, w))))
                        })
                    })
                })
                .collect();
            jobs.into_iter()
                .map(|j| j.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
                .collect()
        });
        // the error of the shard that stopped first: the others' may only say that it did
        if let Some(first) = gather.first_to_leave()
            && let Some(Err(_)) = outs.get(first)
        {
            return Err(outs
                .into_iter()
                .nth(first)
                .and_then(Result::err)
                .unwrap_or(Error::ShardStopped { shard: first }));
        }
        let mut acc: Option<Pass> = None;
        for (out, &w) in outs.into_iter().zip(&weights) {
            let p = out?;
            acc = Some(match acc {
                None => p.scaled(w),
                Some(a) => a.plus(p, w)?,
            });
        }
        acc.ok_or_else(|| Error::invalid("ppo.data_parallel", "no shard"))
    }

    /// Gradient norm, clipping and Adam for one pass: on the optimizer's device for one
    /// process with device-resident moments, else through host buffers (averaged over DD-PPO
    /// ranks). A pass with non-finite terms applies nothing on any rank.
    fn step(&mut self, pass: Pass) -> Result<StepStats> {
        let Pass {
            mut stats,
            bad,
            grads,
        } = pass;
        stats.values[7] = if self.comm.world_size() == 1 && self.opt.is_device_resident() {
            match grads {
                Some(g) if bad.is_empty() => device_step(self.opt, g, self.cfg)?,
                _ => {
                    return Err(Error::NonFinite {
                        what: bad.join(", "),
                    });
                }
            }
        } else {
            host_step(self.opt, grads, bad, self.cfg, &mut *self.comm)?
        } as f32;
        Ok(stats)
    }
}

/// What a pass over one minibatch (or one shard of it) needs: the model, the loss's settings
/// and the variables differentiated.
struct PassContext<'a, M: ?Sized> {
    model: &'a M,
    cfg: &'a PpoConfig,
    objective: Objective,
    vars: &'a [(String, Var)],
    device: &'a Device,
}

impl<M: ActorCritic + ?Sized> PassContext<'_, M> {
    /// The model's outputs, the loss, its statistics (checked for NaN/inf) and, when every
    /// term is finite, the gradients of `weight ×` the loss. `rng`: a shard's generator
    /// ([`ActorCritic::evaluate_shard`]) and its link to the other shards; `None` evaluates
    /// with the model's own.
    fn pass(
        &self,
        mb: &MiniBatch,
        weight: f64,
        shard: Option<(&mut ChaCha8Rng, &ShardLink<'_>)>,
    ) -> Result<Pass> {
        let cfg = self.cfg;
        let eval = match shard {
            Some((r, link)) => self.model.evaluate_shard(mb, r, link)?,
            None => self.model.evaluate(mb)?,
        };
        let s = Samples::new(&eval, mb)?;
        let loss = ppo_loss(&s, cfg)?;
        let aux = match model_scalar(&eval.aux_loss, "model output aux_loss")? {
            Some(a) => a.affine(f64::from(cfg.aux_loss_coef), 0.0)?,
            None => Tensor::zeros((), DType::F32, self.device)?,
        };
        let imitation = model_scalar(&eval.imitation_loss, "model output imitation_loss")?;
        let total = total_loss(&loss, imitation, &aux, cfg, self.objective)?;
        let stats = step_stats(&s, &loss, &total, aux, &eval.aux_terms, cfg)?;
        let bad = non_finite_terms(&stats);
        let grads = if bad.is_empty() {
            let total = if weight == 1.0 {
                total
            } else {
                total.affine(weight, 0.0)?
            };
            Some(gradients(self.vars, &total)?)
        } else {
            None
        };
        Ok(Pass { stats, bad, grads })
    }
}

/// One pass's statistics, non-finite terms and gradients (in the optimizer's order; `None`
/// when a term is not finite, then no backward ran).
struct Pass {
    stats: StepStats,
    bad: Vec<String>,
    grads: Option<Vec<Tensor>>,
}

impl Pass {
    /// The first shard's pass with its statistics weighted by `w` (its gradients already are).
    fn scaled(mut self, w: f64) -> Self {
        for v in &mut self.stats.values[..7] {
            *v = (f64::from(*v) * w) as f32;
        }
        for (_, v) in &mut self.stats.aux_terms {
            *v = (f64::from(*v) * w) as f32;
        }
        self
    }

    /// This pass plus the next shard's, its statistics weighted by `w`, its gradients added.
    fn plus(mut self, next: Pass, w: f64) -> Result<Self> {
        let next = next.scaled(w);
        for (a, b) in self.stats.values[..7].iter_mut().zip(&next.stats.values) {
            *a += b;
        }
        for ((_, a), (_, b)) in self.stats.aux_terms.iter_mut().zip(&next.stats.aux_terms) {
            *a += b;
        }
        for b in next.bad {
            if !self.bad.contains(&b) {
                self.bad.push(b);
            }
        }
        self.grads = match (self.grads, next.grads) {
            (Some(a), Some(b)) => Some(
                a.iter()
                    .zip(&b)
                    .map(|(x, y)| x + y)
                    .collect::<candle_core::Result<Vec<_>>>()?,
            ),
            _ => None,
        };
        Ok(self)
    }
}

/// One-thread pools for the shards of a data-parallel update, made once and kept for the
/// process (a shard's GEMMs then run unsplit: `rayon::current_num_threads()` is 1 inside).
fn shard_pools(n: usize) -> Result<Vec<Arc<rayon::ThreadPool>>> {
    static POOLS: Mutex<Vec<Arc<rayon::ThreadPool>>> = Mutex::new(Vec::new());
    let mut pools = POOLS.lock().unwrap_or_else(PoisonError::into_inner);
    while pools.len() < n {
        let i = pools.len();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .thread_name(move |_| format!("ppo-shard-{i}"))
            .build()
            .map_err(|e| Error::invalid("ppo.data_parallel", format!("shard pool: {e}")))?;
        pools.push(Arc::new(pool));
    }
    Ok(pools[..n].to_vec())
}

/// Running sums of the minibatch steps' statistics (f64, in step order).
#[derive(Default)]
struct StatsMean {
    sums: [f64; 8],
    aux_sums: Vec<(String, f64)>,
    steps: usize,
}

impl StatsMean {
    fn add(&mut self, s: &StepStats) {
        for (acc, v) in self.sums.iter_mut().zip(s.values) {
            *acc += f64::from(v);
        }
        if self.aux_sums.is_empty() {
            self.aux_sums = s.aux_terms.iter().map(|(n, _)| (n.clone(), 0.0)).collect();
        }
        for ((_, acc), (_, v)) in self.aux_sums.iter_mut().zip(&s.aux_terms) {
            *acc += f64::from(*v);
        }
        self.steps += 1;
    }

    fn finish(self, samples: usize) -> UpdateStats {
        let k = self.steps.max(1) as f64;
        let mean = |i: usize| (self.sums[i] / k) as f32;
        UpdateStats {
            total_loss: mean(0),
            action_loss: mean(1),
            value_loss: mean(2),
            entropy: mean(3),
            aux_loss: mean(4),
            clip_frac: mean(5),
            approx_kl: mean(6),
            grad_norm: mean(7),
            aux_terms: self
                .aux_sums
                .into_iter()
                .map(|(n, v)| (n, (v / k) as f32))
                .collect(),
            minibatch_steps: self.steps,
            samples,
        }
    }
}

struct StepStats {
    /// total, action, value, entropy, aux, clip_frac, approx_kl, grad_norm
    values: [f32; 8],
    aux_terms: Vec<(String, f32)>,
}

fn flat_samples(t: &Tensor, m: usize, what: &str) -> Result<Tensor> {
    if t.elem_count() != m {
        return Err(Error::shape(
            format!("model output {what}"),
            format!("{m} elements (steps × envs)"),
            format!("{:?}", t.dims()),
        ));
    }
    Ok(t.flatten_all()?.to_dtype(DType::F32)?)
}

/// A minibatch's per-sample tensors, flattened (steps × envs), and the mean entropy.
struct Samples {
    new_lp: Tensor,
    old_lp: Tensor,
    adv: Tensor,
    ret: Tensor,
    value: Tensor,
    old_v: Tensor,
    entropy: Tensor,
}

impl Samples {
    fn new(eval: &Evaluated, mb: &MiniBatch) -> Result<Self> {
        let m = mb.num_samples();
        let new_lp = flat_samples(&eval.log_prob, m, "log_prob")?;
        let value = flat_samples(&eval.value, m, "value")?;
        let entropy = match eval.entropy.elem_count() {
            1 => eval.entropy.flatten_all()?.mean_all()?,
            n if n == m => eval.entropy.flatten_all()?.mean_all()?,
            _ => {
                return Err(Error::shape(
                    "model output entropy",
                    format!("{m} elements or a scalar"),
                    format!("{:?}", eval.entropy.dims()),
                ));
            }
        };
        Ok(Self {
            new_lp,
            old_lp: mb.old_log_probs.flatten_all()?,
            adv: mb.advantages.flatten_all()?,
            ret: mb.returns.flatten_all()?,
            value,
            old_v: mb.old_values.flatten_all()?,
            entropy,
        })
    }
}

/// PPO's loss terms (each a scalar) and the probability ratio they came from.
struct PpoLoss {
    ratio: Tensor,
    action: Tensor,
    value: Tensor,
    entropy: Tensor,
}

/// PPO's clipped surrogate and (clipped) value loss, as CleanRL's `ppo.py` writes them, beside
/// the entropy.
fn ppo_loss(s: &Samples, cfg: &PpoConfig) -> Result<PpoLoss> {
    let c = f64::from(cfg.clip_param);
    // policy: -E[min(ρ A, clip(ρ, 1 − ε, 1 + ε) A)], ρ = exp(log π − log π_old)
    let ratio = (&s.new_lp - &s.old_lp)?.exp()?;
    let surr1 = (&ratio * &s.adv)?;
    let surr2 = (ratio.clamp(1.0 - c, 1.0 + c)? * &s.adv)?;
    let action = surr1.minimum(&surr2)?.mean_all()?.neg()?;
    // value: ½ E[max((V − R)², (V_old + clip(V − V_old, −ε, ε) − R)²)], or ½ E[(R − V)²]
    let value = if cfg.use_clipped_value_loss {
        let clipped = (&s.old_v + (&s.value - &s.old_v)?.clamp(-c, c)?)?;
        let l1 = (&s.value - &s.ret)?.sqr()?;
        let l2 = (&clipped - &s.ret)?.sqr()?;
        l1.maximum(&l2)?.mean_all()?.affine(0.5, 0.0)?
    } else {
        (&s.ret - &s.value)?.sqr()?.mean_all()?.affine(0.5, 0.0)?
    };
    Ok(PpoLoss {
        ratio,
        action,
        value,
        entropy: s.entropy.clone(),
    })
}

/// The loss minimised: `c_V L_V + L_π − c_H H` (PPO) or `c_V L_V` (imitation), then the
/// model's imitation term (required by [`Objective::Imitation`]), then `aux` (already scaled).
fn total_loss(
    loss: &PpoLoss,
    imitation: Option<Tensor>,
    aux: &Tensor,
    cfg: &PpoConfig,
    objective: Objective,
) -> Result<Tensor> {
    let entropy = &loss.entropy;
    let value_term = loss.value.affine(f64::from(cfg.value_loss_coef), 0.0)?;
    let total = match objective {
        Objective::Ppo => {
            ((&value_term + &loss.action)? - entropy.affine(f64::from(cfg.entropy_coef), 0.0)?)?
        }
        Objective::Imitation => value_term,
    };
    let total = match (objective, imitation) {
        (_, Some(l)) => (total + l)?,
        (Objective::Ppo, None) => total,
        (Objective::Imitation, None) => {
            return Err(Error::shape(
                "model output imitation_loss",
                "a scalar (an imitation update needs one)",
                "none",
            ));
        }
    };
    Ok((total + aux)?)
}

/// The step's scalars — total, action, value, entropy, aux, clip fraction, approx KL — and the
/// model's auxiliary terms, in one copy to the host (the gradient norm, `values[7]`, is 0 until
/// the step is taken).
fn step_stats(
    s: &Samples,
    loss: &PpoLoss,
    total: &Tensor,
    aux: Tensor,
    terms: &[(String, Tensor)],
    cfg: &PpoConfig,
) -> Result<StepStats> {
    let c = f64::from(cfg.clip_param);
    let clip_frac = loss
        .ratio
        .affine(1.0, -1.0)?
        .abs()?
        .gt(c)?
        .to_dtype(DType::F32)?
        .mean_all()?;
    let approx_kl = (&s.old_lp - &s.new_lp)?.mean_all()?;
    let mut stats = vec![
        total.clone(),
        loss.action.clone(),
        loss.value.clone(),
        loss.entropy.clone(),
        aux,
        clip_frac,
        approx_kl,
    ];
    for (_, t) in terms {
        stats.push(t.flatten_all()?.mean_all()?.to_dtype(DType::F32)?);
    }
    let host = Tensor::stack(&stats, 0)?
        .to_dtype(DType::F32)?
        .to_vec1::<f32>()?;
    let (head, values) = host.split_at(7);
    let mut scalars = [0.0f32; 8];
    scalars[..7].copy_from_slice(head);
    let aux_terms = terms
        .iter()
        .zip(values)
        .map(|((name, _), &v)| (name.clone(), v))
        .collect();
    Ok(StepStats {
        values: scalars,
        aux_terms,
    })
}

/// The names of the non-finite loss terms among the step's first five scalars and the model's
/// auxiliary terms (empty when every one is finite).
fn non_finite_terms(stats: &StepStats) -> Vec<String> {
    const NAMES: [&str; 5] = [
        "total loss",
        "action loss",
        "value loss",
        "entropy",
        "auxiliary loss",
    ];
    let mut bad: Vec<String> = NAMES
        .iter()
        .zip(&stats.values)
        .filter(|(_, v)| !v.is_finite())
        .map(|(n, _)| n.to_string())
        .collect();
    bad.extend(
        stats
            .aux_terms
            .iter()
            .filter(|(_, v)| !v.is_finite())
            .map(|(name, _)| format!("auxiliary term {name}")),
    );
    bad
}

/// A model's optional scalar loss as an f32 scalar, or a shape error naming `what`.
fn model_scalar(t: &Option<Tensor>, what: &str) -> Result<Option<Tensor>> {
    match t {
        Some(t) if t.elem_count() == 1 => {
            Ok(Some(t.flatten_all()?.mean_all()?.to_dtype(DType::F32)?))
        }
        Some(t) => Err(Error::shape(what, "a scalar", format!("{:?}", t.dims()))),
        None => Ok(None),
    }
}

mod clip;
mod shards;

use clip::{device_step, gradients, host_step};
pub use shards::ShardLink;
use shards::{Gather, LeaveOnDrop};

#[cfg(test)]
mod tests;
