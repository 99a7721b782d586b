//! Auxiliary heads and their losses over rollout tensors.
//!
//! Conventions: a rollout segment has `T` steps × `N` environments, time-major. `masks[t] = 0`
//! means observation `t` starts a new episode. A prediction made at step `t` about step `t + d`
//! is *valid* when `t + d < T` and no episode starts in `t+1 ..= t+d`: a future step beyond an
//! episode end is never used ([`future_validity`]).
//!
//! - **Risk / Compass** (paper Fig. 3): a GRU initialised with belief `h_t`, fed the embedded
//!   actions `a_t … a_{t+k−1}`; after consuming `a_{t+j}` a `Linear + Sigmoid` predicts the
//!   feature at `t + j + offset` (`offset` 1 by default, 0 = reference). Loss: MSE over the
//!   valid predictions.
//! - **CPC|A-k** (Ye et al. 2020): a query GRU from `h_t` over embedded actions; after
//!   `a_{t+j}` an MLP `(hidden + visual) → 32 → 1` scores the true visual embedding φ^v at
//!   `t + j + 1` (positive) against φ^v of a random step of the batch (one negative per
//!   positive, drawn from the caller's RNG). Loss: ½ (BCE(pos, 1) + BCE(neg, 0)).
//! - **GID-k**: a trajectory GRU (hidden 32) reads φ^v at `t+1 … t+j+1`; an MLP on
//!   `h_t ⊕ trajectory` (`→ 32 → 2`, tanh) predicts the action `a_{t+j}` (clipped to [−1, 1])
//!   that led there. Loss: MSE.
//!
//! Every loss uses a random `subsample` share of the start steps `(t, n)` that have at least
//! one valid prediction (at least one when any exists); with none, the loss is a zero scalar.
//!
//! A data-parallel shard ([`Policy::aux_losses_sharded`], [`AuxShards`]) computes the same
//! losses over its own environments, with the minibatch's normalisers (each mean divides by
//! the valid predictions of every shard) and CPC|A's negatives drawn from every shard's rows
//! (the other shards' visual embeddings detached), so the shards' weighted sum is the whole
//! minibatch's loss in distribution; only the gradient through a negative of another shard's
//! row is missing.

use candle_core::{DType, Device, Module, Tensor};
use candle_nn::{Linear, VarBuilder};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::config::{ACTION_DIM, AuxParams, AuxTask, PolicyConfig};
use crate::gru::Gru;
use crate::net::{EvalOutput, Policy};
use crate::{PolicyError, Result};

/// Privileged per-step targets of the Proximity-Aware tasks (training only).
#[derive(Debug, Clone, Default)]
pub struct AuxTargets {
    /// Risk at each observation, `T, N, 1` in [0, 1]; required by [`AuxTask::Risk`].
    pub risk: Option<Tensor>,
    /// Proximity compass at each observation, `T, N, sectors`; required by [`AuxTask::Compass`].
    pub compass: Option<Tensor>,
}

/// Validity of predictions `t → t + d` for `d = 1 ..= k`, from masks `T, N, 1`:
/// returns `T × N × k` flags (index `(t * N + n) * k + d − 1`).
pub fn future_validity(masks: &Tensor, k: usize) -> Result<Vec<bool>> {
    let (t_len, n, _) = masks.dims3()?;
    let m = masks
        .to_dtype(DType::F32)?
        .flatten_all()?
        .to_vec1::<f32>()?;
    let mut out = vec![false; t_len * n * k];
    for t in 0..t_len {
        for e in 0..n {
            for d in 1..=k {
                let s = t + d;
                if s >= t_len || m[s * n + e] == 0.0 {
                    break;
                }
                out[(t * n + e) * k + d - 1] = true;
            }
        }
    }
    Ok(out)
}

#[derive(Debug, Clone)]
struct Regressor {
    action_embed: Linear,
    gru: Gru,
    head: Linear,
}

#[derive(Debug, Clone)]
struct Cpca {
    action_embed: Linear,
    gru: Gru,
    fc1: Linear,
    fc2: Linear,
}

#[derive(Debug, Clone)]
struct Gid {
    traj: Gru,
    fc1: Linear,
    fc2: Linear,
}

#[derive(Debug, Clone)]
enum Head {
    Regressor(Regressor),
    Cpca(Cpca),
    Gid(Gid),
}

/// One auxiliary head, bound to belief `index`.
#[derive(Debug, Clone)]
pub(crate) struct AuxHead {
    task: AuxTask,
    head: Head,
}

impl AuxHead {
    pub fn new(task: AuxTask, cfg: &PolicyConfig, vb: VarBuilder) -> candle_core::Result<Self> {
        let p = &cfg.aux_params;
        let h = cfg.hidden;
        let head = match task {
            AuxTask::Risk | AuxTask::Compass => {
                let out = if task == AuxTask::Risk {
                    1
                } else {
                    p.compass_sectors
                };
                Head::Regressor(Regressor {
                    action_embed: candle_nn::linear(
                        ACTION_DIM,
                        p.action_embed,
                        vb.pp("action_embed"),
                    )?,
                    gru: Gru::new(p.action_embed, h, vb.pp("gru"))?,
                    head: candle_nn::linear(h, out, vb.pp("head"))?,
                })
            }
            AuxTask::CpcA4 | AuxTask::CpcA2 => Head::Cpca(Cpca {
                action_embed: candle_nn::linear(ACTION_DIM, p.action_embed, vb.pp("action_embed"))?,
                gru: Gru::new(p.action_embed, h, vb.pp("gru"))?,
                fc1: candle_nn::linear(
                    h + cfg.visual_features,
                    p.cpca_hidden,
                    vb.pp("classifier.0"),
                )?,
                fc2: candle_nn::linear(p.cpca_hidden, 1, vb.pp("classifier.2"))?,
            }),
            AuxTask::Gid4 => Head::Gid(Gid {
                traj: Gru::new(cfg.visual_features, p.gid_hidden, vb.pp("traj_gru"))?,
                fc1: candle_nn::linear(h + p.gid_hidden, p.gid_hidden, vb.pp("predictor.0"))?,
                fc2: candle_nn::linear(p.gid_hidden, ACTION_DIM, vb.pp("predictor.2"))?,
            }),
        };
        Ok(Self { task, head })
    }
}

fn task_k(task: AuxTask, cfg: &PolicyConfig) -> usize {
    match task {
        AuxTask::Risk | AuxTask::Compass => cfg.aux_params.regressor_k,
        AuxTask::CpcA4 | AuxTask::Gid4 => 4,
        AuxTask::CpcA2 => 2,
    }
}

fn task_coef(task: AuxTask, p: &AuxParams) -> f64 {
    match task {
        AuxTask::Risk => p.risk_coef,
        AuxTask::Compass => p.compass_coef,
        AuxTask::CpcA4 | AuxTask::CpcA2 => p.cpca_coef,
        AuxTask::Gid4 => p.gid_coef,
    }
}

/// `log(1 + exp(x))`, stable.
fn softplus(x: &Tensor) -> candle_core::Result<Tensor> {
    x.relu()? + (x.abs()?.neg()?.exp()? + 1.0)?.log()?
}

/// Rows of `x (R, …)` at `idx`.
fn rows(x: &Tensor, idx: &[u32]) -> candle_core::Result<Tensor> {
    let ids = Tensor::from_slice(idx, idx.len(), x.device())?;
    x.index_select(&ids, 0)
}

/// The masked sum `Σ mask · err` of `err (k, M, D)` with a 0/1 mask `(k, M)`, and its
/// normaliser `D · Σ mask`.
fn masked_sum(err: &Tensor, mask: &[f32], k: usize, m: usize) -> candle_core::Result<Masked> {
    let d = err.dim(2)?;
    let count: f32 = mask.iter().sum();
    let mask = Tensor::from_slice(mask, (k, m, 1), err.device())?;
    Ok(Masked {
        sum: err.broadcast_mul(&mask)?.sum_all()?,
        denom: f64::from(count) * d as f64,
        factor: 1.0,
    })
}

/// One head's loss before its normaliser: `factor · sum / max(denom, 1)`, the masked mean
/// over the valid predictions once `denom` is the whole minibatch's. `denom` 0 (this
/// segment's own) means no valid start: `sum` is the zero loss as it is.
struct Masked {
    sum: Tensor,
    denom: f64,
    factor: f64,
}

impl Masked {
    /// The loss with normaliser `denom` (this segment's own, or the minibatch's over all
    /// shards), times `scale` (1, or `1 / weight` for a shard whose loss the update weights).
    fn finish(self, denom: f64, scale: f64) -> candle_core::Result<Tensor> {
        if self.denom == 0.0 {
            return Ok(self.sum);
        }
        let mean = (self.sum / denom.max(1.0))?;
        let mean = if self.factor == 1.0 {
            mean
        } else {
            (mean * self.factor)?
        };
        if scale == 1.0 {
            Ok(mean)
        } else {
            mean.affine(scale, 0.0)
        }
    }
}

/// The other shards of a data-parallel minibatch, as [`Policy::aux_losses_sharded`] sees them
/// (the trainer links it to `ppo`'s shard exchange).
pub trait AuxShards {
    /// This shard's place among the shards (`0..count`).
    fn index(&self) -> usize;
    /// This shard's share of the minibatch's samples: its losses are multiplied by it
    /// afterwards, so losses normalised over the whole minibatch are divided by it here.
    fn weight(&self) -> f64;
    /// Every shard's `tensors` (detached), in shard order, once every shard has called it;
    /// every shard calls it the same number of times.
    fn all_gather(&self, tensors: Vec<Tensor>) -> Result<Vec<Vec<Tensor>>>;
}

/// CPC|A's negatives of a shard: every shard's visual rows in shard order, this shard's own
/// `visual` (with its gradient) in its place, the others' detached.
fn negative_pool(visual: &Tensor, shards: &dyn AuxShards) -> Result<Tensor> {
    let parts = shards.all_gather(vec![visual.detach()])?;
    let mut rows = Vec::with_capacity(parts.len());
    for (i, mut part) in parts.into_iter().enumerate() {
        if i == shards.index() {
            rows.push(visual.clone());
        } else {
            rows.push(part.pop().ok_or_else(|| {
                PolicyError::Shards(format!("shard {i} sent no visual embeddings"))
            })?);
        }
    }
    Ok(Tensor::cat(&rows, 0)?)
}

/// The heads' normalisers summed over every shard (in shard order).
fn global_denominators(local: &[f64], shards: &dyn AuxShards, dev: &Device) -> Result<Vec<f64>> {
    let mine = Tensor::from_slice(local, local.len(), dev)?;
    let mut total = vec![0.0f64; local.len()];
    for (i, mut part) in shards.all_gather(vec![mine])?.into_iter().enumerate() {
        let got = part
            .pop()
            .ok_or_else(|| PolicyError::Shards(format!("shard {i} sent no normalisers")))?
            .to_vec1::<f64>()?;
        if got.len() != total.len() {
            return Err(PolicyError::Shards(format!(
                "shard {i} sent {} normalisers, expected {}",
                got.len(),
                total.len()
            )));
        }
        for (t, g) in total.iter_mut().zip(got) {
            *t += g;
        }
    }
    Ok(total)
}

/// What every head reads of a rollout segment: its size, and the actions and visual
/// embeddings as rows `t · N + n`, on the beliefs' device.
struct Segment<'a> {
    t_len: usize,
    n: usize,
    dev: &'a Device,
    /// `T·N, 2`.
    actions: Tensor,
    /// `T·N, visual_features`.
    visual: Tensor,
}

/// The sampled start steps `(t, n)` of one head's `k` predictions and which of them are valid.
struct Starts {
    points: Vec<(usize, usize)>,
    k: usize,
    t_len: usize,
    n: usize,
    /// `k × M` 0/1 flags, prediction-major: prediction `j` of start `i` at `j · M + i`.
    mask: Vec<f32>,
}

impl Starts {
    /// A random `subsample` share of the steps whose first prediction (target `t + offset`)
    /// is valid, at least one when any is; `None` when none is.
    fn sample(
        masks: &Tensor,
        k: usize,
        offset: usize,
        subsample: f64,
        rng: &mut ChaCha8Rng,
    ) -> Result<Option<Self>> {
        let (t_len, n, _) = masks.dims3()?;
        // validity of the j-th prediction (j = 0..k): target t + j + offset
        let reach = future_validity(masks, k + 1)?;
        let valid = |t: usize, e: usize, j: usize| -> bool {
            let d = j + offset;
            d == 0 || reach[(t * n + e) * (k + 1) + d - 1]
        };
        let mut points = Vec::new();
        let mut candidates = Vec::new();
        for t in 0..t_len {
            for e in 0..n {
                if valid(t, e, 0) {
                    candidates.push((t, e));
                    if rng.random::<f64>() < subsample {
                        points.push((t, e));
                    }
                }
            }
        }
        if points.is_empty() && !candidates.is_empty() {
            points.push(candidates[rng.random_range(0..candidates.len())]);
        }
        if points.is_empty() {
            return Ok(None);
        }
        let mut mask = Vec::with_capacity(k * points.len());
        for j in 0..k {
            for &(t, e) in &points {
                mask.push(if valid(t, e, j) { 1f32 } else { 0.0 });
            }
        }
        Ok(Some(Self {
            points,
            k,
            t_len,
            n,
            mask,
        }))
    }

    /// `M`, the number of starts.
    fn m(&self) -> usize {
        self.points.len()
    }

    /// Row of step `t + d` of each start (clamped into range; invalid ones are masked out).
    fn at(&self, d: usize) -> Vec<u32> {
        self.points
            .iter()
            .map(|&(t, e)| ((t + d).min(self.t_len - 1) * self.n + e) as u32)
            .collect()
    }

    /// Rows of steps `t + d0 + j` for `j = 0..k`, prediction-major (`k · M`).
    fn seq_idx(&self, d0: usize) -> Vec<u32> {
        (0..self.k).flat_map(|j| self.at(j + d0)).collect()
    }

    /// The masked sum of `err (k, M, D)` over the valid predictions and its normaliser.
    fn masked_sum(&self, err: &Tensor) -> candle_core::Result<Masked> {
        masked_sum(err, &self.mask, self.k, self.m())
    }
}

/// The Risk or Compass targets `(T·N, D)` of a regressor head, checked against the segment.
fn regression_target(
    task: AuxTask,
    targets: &AuxTargets,
    seg: &Segment,
    p: &AuxParams,
) -> Result<Tensor> {
    let (tgt, name, dim) = match task {
        AuxTask::Risk => (targets.risk.as_ref(), "risk", 1),
        _ => (targets.compass.as_ref(), "compass", p.compass_sectors),
    };
    let Some(tgt) = tgt else {
        return Err(PolicyError::BadInput {
            input: if task == AuxTask::Risk {
                "targets.risk"
            } else {
                "targets.compass"
            },
            expected: "a target tensor for this auxiliary task".into(),
            got: vec![],
        });
    };
    if tgt.dims() != [seg.t_len, seg.n, dim] {
        return Err(PolicyError::BadInput {
            input: name,
            expected: format!("{:?}", [seg.t_len, seg.n, dim]),
            got: tgt.dims().to_vec(),
        });
    }
    Ok(tgt
        .to_device(seg.dev)?
        .to_dtype(DType::F32)?
        .reshape((seg.t_len * seg.n, dim))?)
}

impl Regressor {
    /// Risk / Compass: from `h0 (M, H)` the GRU reads `a_t … a_{t+k−1}`; after each a sigmoid
    /// head predicts `target (T·N, D)` at `t + j + offset`; MSE over the valid predictions.
    fn loss(
        &self,
        seg: &Segment,
        s: &Starts,
        h0: Tensor,
        target: &Tensor,
        offset: usize,
    ) -> Result<Masked> {
        let (k, m) = (s.k, s.m());
        let acts = rows(&seg.actions, &s.seq_idx(0))?; // k*M, 2
        let gi = self
            .gru
            .input_gates(&self.action_embed.forward(&acts)?)?
            .reshape((k, m, ()))?;
        let mut h = h0;
        let mut preds = Vec::with_capacity(k);
        for j in 0..k {
            h = self.gru.step(&gi.get(j)?, &h)?;
            preds.push(candle_nn::ops::sigmoid(&self.head.forward(&h)?)?);
        }
        let pred = Tensor::stack(&preds, 0)?; // k, M, D
        let tgt = rows(target, &s.seq_idx(offset))?.reshape((k, m, target.dim(1)?))?;
        Ok(s.masked_sum(&(pred - tgt)?.sqr()?)?)
    }
}

impl Cpca {
    /// CPC|A-k: the query GRU from `h0` over `a_t …`; after `a_{t+j}` the classifier scores
    /// φ^v at `t + j + 1` (positive) against a random row of `negatives` (φ^v of the segment,
    /// or of every shard's; drawn from `rng`); ½ (BCE(pos, 1) + BCE(neg, 0)) over the valid
    /// predictions.
    fn loss(
        &self,
        seg: &Segment,
        negatives: &Tensor,
        s: &Starts,
        h0: Tensor,
        rng: &mut ChaCha8Rng,
    ) -> Result<Masked> {
        let (k, m) = (s.k, s.m());
        let acts = rows(&seg.actions, &s.seq_idx(0))?;
        let gi = self
            .gru
            .input_gates(&self.action_embed.forward(&acts)?)?
            .reshape((k, m, ()))?;
        let mut h = h0;
        let mut queries = Vec::with_capacity(k);
        for j in 0..k {
            h = self.gru.step(&gi.get(j)?, &h)?;
            queries.push(h.clone());
        }
        let q = Tensor::cat(&queries, 0)?; // k*M, H
        let pos = rows(&seg.visual, &s.seq_idx(1))?;
        let pool = negatives.dim(0)?;
        let neg_idx: Vec<u32> = (0..k * m)
            .map(|_| rng.random_range(0..pool) as u32)
            .collect();
        let neg = rows(negatives, &neg_idx)?;
        let score = |v: &Tensor| -> candle_core::Result<Tensor> {
            let x = Tensor::cat(&[&q, v], 1)?;
            self.fc2
                .forward(&self.fc1.forward(&x)?.relu()?)?
                .reshape((k, m, 1))
        };
        let lp = softplus(&score(&pos)?.neg()?)?;
        let ln = softplus(&score(&neg)?)?;
        Ok(Masked {
            factor: 0.5,
            ..s.masked_sum(&(lp + ln)?)?
        })
    }
}

impl Gid {
    /// GID-k: the trajectory GRU (width `hidden`) reads φ^v at `t+1 … t+j+1`; the predictor on
    /// `h0 ⊕ trajectory` gives the action `a_{t+j}` (clipped to [−1, 1]); MSE over the valid
    /// predictions.
    fn loss(&self, seg: &Segment, s: &Starts, h0: Tensor, hidden: usize) -> Result<Masked> {
        let (k, m) = (s.k, s.m());
        let vis = rows(&seg.visual, &s.seq_idx(1))?; // k*M, V
        let gi = self.traj.input_gates(&vis)?.reshape((k, m, ()))?;
        let mut tr = Tensor::zeros((m, hidden), DType::F32, vis.device())?;
        let mut trajs = Vec::with_capacity(k);
        for j in 0..k {
            tr = self.traj.step(&gi.get(j)?, &tr)?;
            trajs.push(tr.clone());
        }
        let tr = Tensor::cat(&trajs, 0)?; // k*M, G
        let hrep = Tensor::cat(&vec![h0; k], 0)?; // k*M, H
        let x = Tensor::cat(&[&hrep, &tr], 1)?;
        let pred = self.fc2.forward(&self.fc1.forward(&x)?.relu()?)?.tanh()?;
        let tgt = rows(&seg.actions, &s.seq_idx(0))?.clamp(-1f32, 1f32)?;
        let err = (pred - tgt)?.sqr()?.reshape((k, m, ACTION_DIM))?;
        Ok(s.masked_sum(&err)?)
    }
}

/// `actions (T, N, 2)` and `masks (T, N, 1)` have the beliefs' `T, N`.
fn check_segment_inputs(actions: &Tensor, masks: &Tensor, t_len: usize, n: usize) -> Result<()> {
    let want = [t_len, n, ACTION_DIM];
    if actions.dims() != want {
        return Err(PolicyError::BadInput {
            input: "actions",
            expected: format!("{want:?}"),
            got: actions.dims().to_vec(),
        });
    }
    if masks.dims() != [t_len, n, 1] {
        return Err(PolicyError::BadInput {
            input: "masks",
            expected: format!("{:?}", [t_len, n, 1]),
            got: masks.dims().to_vec(),
        });
    }
    Ok(())
}

impl Policy {
    /// The auxiliary losses of a rollout segment, one per configured task, in config order:
    /// `(task, scalar loss, coefficient)`. `out` comes from [`Policy::evaluate_actions`] on the
    /// same segment; `actions (T, N, 2)` are the actions taken; `masks (T, N, 1)` the segment's
    /// masks; `rng` draws the subsample and CPC|A's negatives.
    pub fn aux_losses(
        &self,
        out: &EvalOutput,
        actions: &Tensor,
        masks: &Tensor,
        targets: &AuxTargets,
        rng: &mut ChaCha8Rng,
    ) -> Result<Vec<(AuxTask, Tensor, f64)>> {
        self.aux_losses_sharded(out, actions, masks, targets, rng, None)
    }

    /// [`Policy::aux_losses`] of one shard of a data-parallel minibatch (`shards`; `None` is
    /// the whole minibatch, as `aux_losses`): the segment is the shard's environments, each
    /// mean is normalised by the valid predictions of every shard and divided by the shard's
    /// [`AuxShards::weight`], and CPC|A draws its negatives from every shard's rows. The
    /// shards call their exchange in the same order (one call for the negatives when a CPC|A
    /// head exists, one for the normalisers).
    pub fn aux_losses_sharded(
        &self,
        out: &EvalOutput,
        actions: &Tensor,
        masks: &Tensor,
        targets: &AuxTargets,
        rng: &mut ChaCha8Rng,
        shards: Option<&dyn AuxShards>,
    ) -> Result<Vec<(AuxTask, Tensor, f64)>> {
        let cfg = self.config();
        let (t_len, n, b, hs) = out.beliefs.dims4()?;
        let tn = t_len * n;
        check_segment_inputs(actions, masks, t_len, n)?;
        // inputs move to the beliefs' device once (no-ops when they are there already)
        let dev = out.beliefs.device();
        let seg = Segment {
            t_len,
            n,
            dev,
            actions: actions
                .to_device(dev)?
                .to_dtype(DType::F32)?
                .reshape((tn, ACTION_DIM))?,
            visual: out.visual.reshape((tn, cfg.visual_features))?,
        };
        let p = &cfg.aux_params;
        let cpca = self.aux.iter().any(|h| matches!(h.head, Head::Cpca(_)));
        let pool = match shards {
            Some(x) if cpca => Some(negative_pool(&seg.visual, x)?),
            _ => None,
        };
        let negatives = pool.as_ref().unwrap_or(&seg.visual);
        let mut losses = Vec::with_capacity(self.aux.len());
        for (bi, head) in self.aux.iter().enumerate() {
            debug_assert!(bi < b);
            let k = task_k(head.task, cfg);
            let offset = match head.head {
                Head::Regressor(_) => p.regressor_target_offset,
                _ => 1,
            };
            let coef = task_coef(head.task, p);
            let Some(starts) = Starts::sample(masks, k, offset, p.subsample, rng)? else {
                let zero = Masked {
                    sum: (out.beliefs.sum_all()? * 0.0)?,
                    denom: 0.0,
                    factor: 1.0,
                };
                losses.push((head.task, zero, coef));
                continue;
            };
            let belief_rows = out.beliefs.narrow(2, bi, 1)?.reshape((tn, hs))?;
            let h0 = rows(&belief_rows, &starts.at(0))?; // M, H
            let loss = match &head.head {
                Head::Regressor(r) => {
                    let target = regression_target(head.task, targets, &seg, p)?;
                    r.loss(&seg, &starts, h0, &target, offset)?
                }
                Head::Cpca(c) => c.loss(&seg, negatives, &starts, h0, rng)?,
                Head::Gid(g) => g.loss(&seg, &starts, h0, p.gid_hidden)?,
            };
            losses.push((head.task, loss, coef));
        }
        let local: Vec<f64> = losses.iter().map(|(_, m, _)| m.denom).collect();
        let (denoms, scale) = match shards {
            None => (local, 1.0),
            Some(x) => (global_denominators(&local, x, dev)?, 1.0 / x.weight()),
        };
        losses
            .into_iter()
            .zip(denoms)
            .map(|((task, m, coef), d)| Ok((task, m.finish(d, scale)?.reshape(())?, coef)))
            .collect()
    }
}
