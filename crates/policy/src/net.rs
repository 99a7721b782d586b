//! The policy network: encoders, belief GRUs, state attention, action and value heads.

use candle_core::{D, DType, Device, Module, Tensor};
use candle_nn::{Linear, VarBuilder};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::aux::AuxHead;
use crate::backbone::VisualEncoder;
use crate::config::{ACTION_DIM, GOAL_DIM, PolicyConfig, StdParam};
use crate::gru::GruStack;
use crate::{PolicyError, Result};

/// Observations of one step (leading dims `[N]`) or of a rollout (leading dims `[T, N]`,
/// time-major). Images may be channels-first (`…, C, H, W`) or channels-last (`…, H, W, C`).
#[derive(Debug, Clone)]
pub struct PolicyInput {
    /// RGB, `u8` in 0..=255 or `f32` in [0, 1]; required when the config uses RGB.
    pub rgb: Option<Tensor>,
    /// Depth, `f32` normalised to [0, 1]; required when the config uses depth.
    pub depth: Option<Tensor>,
    /// Goal in the agent frame, `(rho, cos phi, sin phi)`, shape `…, 3`.
    pub goal: Tensor,
    /// Previous action, `…, 2`.
    pub prev_action: Tensor,
    /// `…, 1`: 0 where the step starts a new episode (the hidden state and the previous action
    /// are reset), 1 elsewhere.
    pub masks: Tensor,
}

/// Result of [`Policy::act`]; every tensor is detached.
#[derive(Debug, Clone)]
pub struct ActOutput {
    /// Sampled (or mean, when deterministic) action, `N, 2`, not clipped.
    pub action: Tensor,
    /// Log-density of `action`, `N, 1`.
    pub log_prob: Tensor,
    /// Value estimate, `N, 1`.
    pub value: Tensor,
    /// New beliefs, `B, N, H`.
    pub hidden: Tensor,
    /// Gaussian mean and standard deviation, `N, 2`.
    pub mean: Tensor,
    pub std: Tensor,
}

/// Result of [`Policy::evaluate_actions`]; tensors carry the autograd graph.
#[derive(Debug, Clone)]
pub struct EvalOutput {
    /// `T, N, 1` each.
    pub log_prob: Tensor,
    pub entropy: Tensor,
    pub value: Tensor,
    /// Beliefs after each step, `T, N, B, H`.
    pub beliefs: Tensor,
    /// Visual embeddings φ^v, `T, N, visual_features` (CPC|A and GID targets).
    pub visual: Tensor,
    /// Final beliefs `B, N, H` (to carry into the next segment).
    pub hidden: Tensor,
    /// The Gaussian mean of each step, `T, N, 2` (the imitation loss's target is compared
    /// with it).
    pub mean: Tensor,
}

/// State attention without its output layer: with beliefs `h (M, B, H)` and a key
/// `k (M, H)` (= FC_k(φ_f)), `w = softmax_b(⟨h_b, k⟩ / √H)` and the result is `Σ_b w_b h_b`,
/// shape `M, H`. (SPEC §6 writes `Attention(Q = h, K = FC_k(φ_f), V = h)`; with one key per
/// sample the softmax can only run over the beliefs, as in Ye et al.'s fusion.)
pub fn state_attention(beliefs: &Tensor, key: &Tensor) -> Result<Tensor> {
    let h = beliefs.dim(2)?;
    let scores = (beliefs.broadcast_mul(&key.unsqueeze(1)?)?.sum(2)? / (h as f64).sqrt())?;
    let w = candle_nn::ops::softmax(&scores, D::Minus1)?; // softmax_last_dim has no backward
    Ok(beliefs.broadcast_mul(&w.unsqueeze(2)?)?.sum(1)?)
}

/// The policy network.
#[derive(Debug, Clone)]
pub struct Policy {
    cfg: PolicyConfig,
    visual: VisualEncoder,
    goal_encoder: Linear,
    prev_action_embedding: Linear,
    state_encoder: GruStack,
    fc_k: Linear,
    fc_a: Linear,
    mu: Linear,
    std: StdHead,
    critic: Linear,
    pub(crate) aux: Vec<AuxHead>,
    device: Device,
}

/// The σ part of the Gaussian head ([`StdParam`]).
#[derive(Debug, Clone)]
enum StdHead {
    /// `Linear(h)` (tensor names `action.std.{weight,bias}`).
    Linear(Linear),
    /// A learned `log σ` per action dimension, shape `[ACTION_DIM]` (`action.log_std`).
    LogStd(Tensor),
}

fn small_linear(i: usize, o: usize, bias: f64, vb: VarBuilder) -> candle_core::Result<Linear> {
    // Habitat initialises the action and value layers orthogonally with a small gain; a small
    // uniform init has the same effect (near-constant initial outputs).
    let b = 0.01 / (i as f64).sqrt();
    let w = vb.get_with_hints((o, i), "weight", candle_nn::Init::Uniform { lo: -b, up: b })?;
    let bb = vb.get_with_hints(o, "bias", candle_nn::Init::Const(bias))?;
    Ok(Linear::new(w, Some(bb)))
}

impl Policy {
    /// Builds the network; creates its variables in `vb` (a `VarMap` builder) or reads them.
    pub fn new(cfg: &PolicyConfig, vb: VarBuilder) -> Result<Policy> {
        cfg.validate()?;
        let feat = cfg.visual_features + cfg.goal_embed;
        let gru_in = feat + cfg.prev_action_embed;
        let b = cfg.num_beliefs();
        let aux = cfg
            .aux
            .iter()
            .enumerate()
            .map(|(i, t)| AuxHead::new(*t, cfg, vb.pp(format!("aux.{i}_{}", t.name()))))
            .collect::<candle_core::Result<Vec<_>>>()?;
        Ok(Policy {
            visual: VisualEncoder::new(cfg, vb.pp("visual"))?,
            goal_encoder: candle_nn::linear(GOAL_DIM, cfg.goal_embed, vb.pp("goal_encoder"))?,
            prev_action_embedding: candle_nn::linear(
                ACTION_DIM,
                cfg.prev_action_embed,
                vb.pp("prev_action_embedding"),
            )?,
            state_encoder: GruStack::new(b, gru_in, cfg.hidden, vb.pp("state_encoder"))?,
            fc_k: candle_nn::linear(feat, cfg.hidden, vb.pp("state_attention.fc_k"))?,
            fc_a: candle_nn::linear(cfg.hidden, cfg.hidden, vb.pp("state_attention.fc_a"))?,
            mu: small_linear(cfg.hidden, ACTION_DIM, 0.0, vb.pp("action.mu"))?,
            std: match cfg.std_param {
                StdParam::Linear => StdHead::Linear(small_linear(
                    cfg.hidden,
                    ACTION_DIM,
                    cfg.init_std,
                    vb.pp("action.std"),
                )?),
                StdParam::LogStd => StdHead::LogStd(vb.pp("action").get_with_hints(
                    ACTION_DIM,
                    "log_std",
                    candle_nn::Init::Const(cfg.init_std.ln()),
                )?),
            },
            critic: candle_nn::linear(cfg.hidden, 1, vb.pp("critic"))?,
            aux,
            device: vb.device().clone(),
            cfg: cfg.clone(),
        })
    }

    pub fn config(&self) -> &PolicyConfig {
        &self.cfg
    }

    /// Number of beliefs `B` (first dim of the hidden state).
    pub fn num_beliefs(&self) -> usize {
        self.cfg.num_beliefs()
    }

    /// A zero hidden state `B, N, H` for `n` environments.
    pub fn initial_hidden(&self, n: usize) -> Result<Tensor> {
        Ok(Tensor::zeros(
            (self.num_beliefs(), n, self.cfg.hidden),
            DType::F32,
            &self.device,
        )?)
    }

    /// Checks an image `lead…, C, H, W` or `lead…, H, W, C` → `(L, ·, ·, ·)` view, channels-first?
    fn image(
        &self,
        x: &Tensor,
        name: &'static str,
        c: usize,
        lead: &[usize],
    ) -> Result<(Tensor, bool)> {
        let (h, w) = self.cfg.image_size;
        let dims = x.dims();
        let nl = lead.len();
        let bad = || PolicyError::BadInput {
            input: name,
            expected: format!("{lead:?} + [{c}, {h}, {w}] or [{h}, {w}, {c}]"),
            got: dims.to_vec(),
        };
        if dims.len() != nl + 3 || &dims[..nl] != lead {
            return Err(bad());
        }
        let chw = if dims[nl..] == [c, h, w] {
            true
        } else if dims[nl..] == [h, w, c] {
            false
        } else {
            return Err(bad());
        };
        let l: usize = lead.iter().product();
        Ok((x.reshape((l, dims[nl], dims[nl + 1], dims[nl + 2]))?, chw))
    }

    /// The sensors' images → one `L, H, W, C` f32 tensor in [0, 1] on the policy's device (RGB
    /// then depth channels; `u8` is scaled by 1/255). On the CPU one parallel pass writes the
    /// channels-last result (candle's strided `permute` + `to_dtype` + `cat` were 7 % of a
    /// ResNet acting step); on another device the images move there as they are (`u8` RGB is a
    /// quarter of its f32 size) and candle's ops convert them there.
    fn images(&self, parts: Vec<(Tensor, bool)>) -> Result<Tensor> {
        if self.device.is_cpu() && parts.iter().all(|(t, _)| t.device().is_cpu()) {
            return Ok(crate::conv::images_nhwc(&parts)?);
        }
        Ok(crate::conv::images_nhwc_composed(&parts, &self.device)?)
    }

    fn check(&self, t: &Tensor, name: &'static str, lead: &[usize], last: usize) -> Result<Tensor> {
        let mut want = lead.to_vec();
        want.push(last);
        if t.dims() != want.as_slice() {
            return Err(PolicyError::BadInput {
                input: name,
                expected: format!("{want:?}"),
                got: t.dims().to_vec(),
            });
        }
        let l: usize = lead.iter().product();
        // moved to the policy's device once (a no-op when it is there already)
        Ok(t.to_device(&self.device)?
            .to_dtype(DType::F32)?
            .reshape((l, last))?)
    }

    /// Encodes observations with leading dims `lead` → `(φ^v (L, V), φ^f (L, F), gru input (L, in))`.
    /// `train = false` (acting): no autograd bookkeeping in the convolutions.
    fn encode(
        &self,
        obs: &PolicyInput,
        lead: &[usize],
        train: bool,
    ) -> Result<(Tensor, Tensor, Tensor)> {
        let mut chans = Vec::new();
        for (want, t, name, c) in [
            (self.cfg.rgb, &obs.rgb, "rgb", 3),
            (self.cfg.depth, &obs.depth, "depth", 1),
        ] {
            match (want, t) {
                (true, Some(t)) => chans.push(self.image(t, name, c, lead)?),
                (true, None) => {
                    return Err(PolicyError::BadInput {
                        input: name,
                        expected: "a tensor (the config uses this sensor)".into(),
                        got: vec![],
                    });
                }
                _ => {}
            }
        }
        let img = self.images(chans)?;
        let visual = self.visual.forward(&img, train)?;
        let goal = self.check(&obs.goal, "goal", lead, GOAL_DIM)?;
        let masks = self.check(&obs.masks, "masks", lead, 1)?;
        let prev = self.check(&obs.prev_action, "prev_action", lead, ACTION_DIM)?;
        let goal = self.goal_encoder.forward(&goal)?;
        let feat = Tensor::cat(&[&visual, &goal], 1)?;
        let pa = self
            .prev_action_embedding
            .forward(&prev.broadcast_mul(&masks)?)?;
        let gru_in = Tensor::cat(&[&feat, &pa], 1)?;
        Ok((visual, feat, gru_in))
    }

    /// Heads on beliefs `(L, B, H)` and features `(L, F)` → `(mean, std, value)`; `drop`
    /// applies the output dropout to the attended belief.
    fn heads(
        &self,
        beliefs: &Tensor,
        feat: &Tensor,
        drop: Option<&mut ChaCha8Rng>,
    ) -> Result<(Tensor, Tensor, Tensor)> {
        let key = self.fc_k.forward(feat)?;
        let mut fused = self.fc_a.forward(&state_attention(beliefs, &key)?)?;
        if let Some(rng) = drop {
            fused = dropout(&fused, self.cfg.output_dropout, rng)?;
        }
        let mean = self.mu.forward(&fused)?;
        let mean = if self.cfg.tanh_mean {
            mean.tanh()?
        } else {
            mean
        };
        let raw_std = match &self.std {
            StdHead::Linear(l) => l.forward(&fused)?,
            StdHead::LogStd(log_std) => log_std
                .exp()?
                .unsqueeze(0)?
                .broadcast_as(mean.shape())?
                .contiguous()?,
        };
        let std = raw_std.clamp(self.cfg.min_std, self.cfg.max_std)?;
        let value = self.critic.forward(&fused)?;
        Ok((mean, std, value))
    }

    fn check_hidden(&self, h: &Tensor, n: usize) -> Result<()> {
        let want = [self.num_beliefs(), n, self.cfg.hidden];
        if h.dims() != want {
            return Err(PolicyError::BadInput {
                input: "hidden",
                expected: format!("{want:?} (beliefs, envs, hidden)"),
                got: h.dims().to_vec(),
            });
        }
        Ok(())
    }

    /// One acting step for `N` environments. Gaussian noise comes from `rng` only, so the same
    /// seed gives the same actions on any thread count.
    pub fn act(
        &self,
        obs: &PolicyInput,
        hidden: &Tensor,
        deterministic: bool,
        rng: &mut ChaCha8Rng,
    ) -> Result<ActOutput> {
        let n = obs.goal.dim(0)?;
        self.check_hidden(hidden, n)?;
        let hidden = hidden.to_device(&self.device)?;
        // acting never differentiates: the convolutions skip their autograd bookkeeping
        let (_, feat, gru_in) = self.encode(obs, &[n], false)?;
        let masks = self.check(&obs.masks, "masks", &[n], 1)?;
        let gi = self.state_encoder.input_gates(&gru_in)?.transpose(0, 1)?; // B, N, 3H
        let h = hidden.broadcast_mul(&masks.unsqueeze(0)?)?;
        let h = self.state_encoder.step(&gi, &h)?; // B, N, H
        let (mean, std, value) = self.heads(&h.transpose(0, 1)?, &feat, None)?;
        let action = if deterministic {
            mean.clone()
        } else {
            let eps: Vec<f32> = (0..n * ACTION_DIM)
                .map(|_| rng.sample::<f32, _>(rand_distr::StandardNormal))
                .collect();
            let eps = Tensor::from_vec(eps, (n, ACTION_DIM), &self.device)?;
            (&mean + (&std * eps)?)?
        };
        let log_prob = gaussian_log_prob(&action, &mean, &std)?;
        Ok(ActOutput {
            action: action.detach(),
            log_prob: log_prob.detach(),
            value: value.detach(),
            hidden: h.detach(),
            mean: mean.detach(),
            std: std.detach(),
        })
    }

    /// Re-runs a rollout segment of `T` steps × `N` environments from beliefs `hidden0`
    /// (`B, N, H`), resetting beliefs where `masks` is 0, and scores `actions (T, N, 2)`.
    /// No dropout: see [`Policy::evaluate_actions_dropout`].
    pub fn evaluate_actions(
        &self,
        obs: &PolicyInput,
        hidden0: &Tensor,
        actions: &Tensor,
    ) -> Result<EvalOutput> {
        self.evaluate(obs, hidden0, actions, None)
    }

    /// [`Policy::evaluate_actions`] with the config's `input_dropout` / `output_dropout`
    /// (the PPO update's training mode), masks drawn from `rng` only.
    pub fn evaluate_actions_dropout(
        &self,
        obs: &PolicyInput,
        hidden0: &Tensor,
        actions: &Tensor,
        rng: &mut ChaCha8Rng,
    ) -> Result<EvalOutput> {
        self.evaluate(obs, hidden0, actions, Some(rng))
    }

    fn evaluate(
        &self,
        obs: &PolicyInput,
        hidden0: &Tensor,
        actions: &Tensor,
        mut drop: Option<&mut ChaCha8Rng>,
    ) -> Result<EvalOutput> {
        let (t, n) = obs.goal.dims3().map(|(t, n, _)| (t, n))?;
        self.check_hidden(hidden0, n)?;
        let hidden0 = &hidden0.to_device(&self.device)?;
        let actions = self.check(actions, "actions", &[t, n], ACTION_DIM)?;
        let (visual, feat, mut gru_in) = self.encode(obs, &[t, n], true)?;
        if let Some(rng) = drop.as_deref_mut() {
            gru_in = dropout(&gru_in, self.cfg.input_dropout, rng)?;
        }
        let masks = self
            .check(&obs.masks, "masks", &[t, n], 1)?
            .reshape((t, 1, n, 1))?;
        let b = self.num_beliefs();
        let hs = self.cfg.hidden;
        let gi = self
            .state_encoder
            .input_gates(&gru_in)? // T*N, B, 3H
            .reshape((t, n, b, 3 * hs))?
            .transpose(1, 2)?
            .contiguous()?; // T, B, N, 3H
        let mut h = hidden0.clone();
        let mut outs = Vec::with_capacity(t);
        for step in 0..t {
            h = h.broadcast_mul(&masks.get(step)?)?;
            h = self.state_encoder.step(&gi.get(step)?, &h)?;
            outs.push(h.clone());
        }
        let beliefs = Tensor::stack(&outs, 0)?.transpose(1, 2)?.contiguous()?; // T, N, B, H
        let (mean, std, value) = self.heads(&beliefs.reshape((t * n, b, hs))?, &feat, drop)?;
        let log_prob = gaussian_log_prob(&actions, &mean, &std)?.reshape((t, n, 1))?;
        let entropy = gaussian_entropy(&std)?.reshape((t, n, 1))?;
        Ok(EvalOutput {
            log_prob,
            entropy,
            value: value.reshape((t, n, 1))?,
            beliefs,
            visual: visual.reshape((t, n, self.cfg.visual_features))?,
            hidden: h,
            mean: mean.reshape((t, n, ACTION_DIM))?,
        })
    }
}

/// Inverted dropout (as torch's `nn.Dropout` in training mode): each entry is zeroed with
/// probability `p`, the rest scaled by `1 / (1 − p)`; the mask comes from `rng` only, so a seed
/// gives the same mask on any thread count. `p = 0` returns `x` unchanged.
pub fn dropout(x: &Tensor, p: f64, rng: &mut ChaCha8Rng) -> Result<Tensor> {
    if p <= 0.0 {
        return Ok(x.clone());
    }
    let keep = (1.0 / (1.0 - p)) as f32;
    let mask: Vec<f32> = (0..x.elem_count())
        .map(|_| if rng.random::<f64>() < p { 0.0 } else { keep })
        .collect();
    let mask = Tensor::from_vec(mask, x.shape(), x.device())?.to_dtype(x.dtype())?;
    Ok(x.mul(&mask)?)
}

const LN_2PI: f64 = 1.837_877_066_409_345_3;

/// Sum over action dims of the diagonal-Gaussian log-density → `L, 1`.
fn gaussian_log_prob(a: &Tensor, mean: &Tensor, std: &Tensor) -> candle_core::Result<Tensor> {
    let z = ((a - mean)? / std)?;
    let lp = ((z.sqr()? * -0.5)? - std.log()?)?.affine(1.0, -0.5 * LN_2PI)?;
    lp.sum_keepdim(D::Minus1)
}

/// Sum over action dims of the diagonal-Gaussian entropy → `L, 1`.
fn gaussian_entropy(std: &Tensor) -> candle_core::Result<Tensor> {
    std.log()?
        .affine(1.0, 0.5 + 0.5 * LN_2PI)?
        .sum_keepdim(D::Minus1)
}
