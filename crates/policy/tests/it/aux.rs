use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use policy::{AuxTargets, AuxTask, EvalOutput, PolicyConfig, PolicyInput, future_validity};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::common::{TestResult, build, tiny};

/// Synthetic rollout: each of `n` environments has its own fixed image and goal; the risk,
/// compass and action of every step are fixed functions of the goal, so each can be predicted
/// from the belief.
struct Synthetic {
    obs: PolicyInput,
    actions: Tensor,
    targets: AuxTargets,
}

fn synthetic(cfg: &PolicyConfig, t: usize, n: usize, seed: u64) -> Synthetic {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let dev = Device::Cpu;
    let (h, w) = cfg.image_size;
    let s = cfg.aux_params.compass_sectors;
    let imgs: Vec<Vec<f32>> = (0..n)
        .map(|_| (0..h * w).map(|_| rng.random()).collect())
        .collect();
    let goals: Vec<[f32; 3]> = (0..n)
        .map(|_| {
            let phi: f32 = rng.random_range(-3.1..3.1);
            [rng.random_range(0.0..3.0), phi.cos(), phi.sin()]
        })
        .collect();
    let (mut depth, mut goal, mut prev, mut act, mut risk, mut comp) =
        (vec![], vec![], vec![], vec![], vec![], vec![]);
    for _ in 0..t {
        for e in 0..n {
            let g = goals[e];
            depth.extend_from_slice(&imgs[e]);
            goal.extend_from_slice(&g);
            let a = [0.8 * g[1], 0.8 * g[2]];
            prev.extend_from_slice(&a);
            act.extend_from_slice(&a);
            risk.push(g[0] / 3.0);
            for j in 0..s {
                let c = (j as f32 * std::f32::consts::TAU / s as f32).cos();
                comp.push(0.5 + 0.4 * c * g[1]);
            }
        }
    }
    Synthetic {
        obs: PolicyInput {
            rgb: None,
            depth: Some(Tensor::from_vec(depth, (t, n, 1, h, w), &dev).unwrap()),
            goal: Tensor::from_vec(goal, (t, n, 3), &dev).unwrap(),
            prev_action: Tensor::from_vec(prev, (t, n, 2), &dev).unwrap(),
            masks: Tensor::ones((t, n, 1), DType::F32, &dev).unwrap(),
        },
        actions: Tensor::from_vec(act, (t, n, 2), &dev).unwrap(),
        targets: AuxTargets {
            risk: Some(Tensor::from_vec(risk, (t, n, 1), &dev).unwrap()),
            compass: Some(Tensor::from_vec(comp, (t, n, s), &dev).unwrap()),
        },
    }
}

/// Environments of the synthetic batch (CPC|A negatives hit the same environment with
/// probability 1 / N, which bounds how low its loss can go).
const N: usize = 32;

/// Each auxiliary loss alone, minimised with AdamW, falls by ≥ 80% within 300 steps.
#[test]
fn each_aux_loss_alone_falls_by_80_percent() -> TestResult {
    for task in [
        AuxTask::Risk,
        AuxTask::Compass,
        AuxTask::CpcA4,
        AuxTask::CpcA2,
        AuxTask::Gid4,
    ] {
        let mut cfg = tiny("baseline");
        cfg.aux = vec![task];
        cfg.aux_params.subsample = 1.0;
        let (vm, p) = build(&cfg);
        let data = synthetic(&cfg, 6, N, 11);
        let mut opt = AdamW::new(
            vm.all_vars(),
            ParamsAdamW {
                lr: 5e-3,
                weight_decay: 0.0,
                ..Default::default()
            },
        )?;
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let h0 = p.initial_hidden(N)?;
        let mut first = None;
        let mut best = f32::INFINITY;
        for step in 0..300 {
            let ev = p.evaluate_actions(&data.obs, &h0, &data.actions)?;
            let losses =
                p.aux_losses(&ev, &data.actions, &data.obs.masks, &data.targets, &mut rng)?;
            let loss = &losses[0].1;
            let v = loss.to_scalar::<f32>()?;
            first.get_or_insert(v);
            best = best.min(v);
            if best <= 0.2 * first.unwrap_or(v) {
                eprintln!("{task:?}: {} -> {best} in {step} steps", first.unwrap_or(v));
                break;
            }
            opt.backward_step(loss)?;
        }
        let first = first.unwrap_or(0.0);
        assert!(
            first > 0.0 && best <= 0.2 * first,
            "{task:?}: loss {first} -> {best} (< 80% drop)"
        );
    }
    Ok(())
}

/// Hand-built masks: environment 0 starts a new episode at t = 3.
fn masks() -> Tensor {
    let m = [[1f32, 1.], [1., 1.], [1., 1.], [0., 1.], [1., 1.], [1., 1.]];
    Tensor::new(&m, &Device::Cpu).unwrap().unsqueeze(2).unwrap()
}

#[test]
fn future_validity_stops_at_an_episode_start() -> TestResult {
    let v = future_validity(&masks(), 2)?;
    let at = |t: usize, e: usize| [v[(t * 2 + e) * 2], v[(t * 2 + e) * 2 + 1]];
    // env 0: t=1 may look 1 ahead (t=2) but not 2 (t=3 is a new episode); t=2 sees nothing.
    let want0 = [
        [true, true],
        [true, false],
        [false, false],
        [true, true],
        [true, false],
        [false, false],
    ];
    // env 1: only the end of the segment limits it.
    let want1 = [
        [true, true],
        [true, true],
        [true, true],
        [true, true],
        [true, false],
        [false, false],
    ];
    for t in 0..6 {
        assert_eq!(at(t, 0), want0[t], "env 0, t {t}");
        assert_eq!(at(t, 1), want1[t], "env 1, t {t}");
    }
    Ok(())
}

/// With the done at t = 3 in env 0, the Risk loss never reads env 0's target at t = 3 (no
/// prediction from before the episode start may reach it, and predictions start from t + 1),
/// and env 0's belief at t = 2 (whose whole window lies past the end) gets no gradient.
#[test]
fn a_done_inside_the_window_excludes_later_steps() -> TestResult {
    let mut cfg = tiny("risk");
    cfg.aux_params.subsample = 1.0;
    let (_vm, p) = build(&cfg);
    let (t, n, h) = (6, 2, cfg.hidden);
    let dev = Device::Cpu;
    let beliefs = Var::from_tensor(&Tensor::randn(0f32, 1.0, (t, n, 1, h), &dev)?)?;
    let ev = EvalOutput {
        log_prob: Tensor::zeros((t, n, 1), DType::F32, &dev)?,
        entropy: Tensor::zeros((t, n, 1), DType::F32, &dev)?,
        value: Tensor::zeros((t, n, 1), DType::F32, &dev)?,
        beliefs: beliefs.as_tensor().clone(),
        visual: Tensor::zeros((t, n, cfg.visual_features), DType::F32, &dev)?,
        hidden: Tensor::zeros((1, n, h), DType::F32, &dev)?,
        mean: Tensor::zeros((t, n, 2), DType::F32, &dev)?,
    };
    let actions = Tensor::randn(0f32, 0.5, (t, n, 2), &dev)?;
    let risk_with = |env0_t: usize, value: f32| -> Tensor {
        let mut r = vec![0.25f32; t * n];
        r[env0_t * n] = value;
        Tensor::from_vec(r, (t, n, 1), &dev).unwrap()
    };
    let loss = |risk: Tensor| -> f32 {
        let targets = AuxTargets {
            risk: Some(risk),
            compass: None,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let l = p
            .aux_losses(&ev, &actions, &masks(), &targets, &mut rng)
            .unwrap();
        l[0].1.to_scalar::<f32>().unwrap()
    };
    let base = loss(risk_with(3, 0.25));
    assert_eq!(
        base,
        loss(risk_with(3, 0.99)),
        "target of the new episode's first step was used"
    );
    assert_ne!(
        base,
        loss(risk_with(2, 0.99)),
        "control: target at t = 2 is used from t = 0, 1"
    );

    let targets = AuxTargets {
        risk: Some(risk_with(3, 0.25)),
        compass: None,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let l = p.aux_losses(&ev, &actions, &masks(), &targets, &mut rng)?;
    let grads = l[0].1.backward()?;
    let g = grads
        .get(beliefs.as_tensor())
        .expect("beliefs get a gradient");
    let norm = |t_: usize, e: usize| -> f32 {
        g.get(t_)
            .unwrap()
            .get(e)
            .unwrap()
            .abs()
            .unwrap()
            .sum_all()
            .unwrap()
            .to_scalar()
            .unwrap()
    };
    assert_eq!(
        norm(2, 0),
        0.0,
        "belief at t = 2 of env 0 predicts only past the episode end"
    );
    assert_eq!(
        norm(5, 1),
        0.0,
        "the last step has no future inside the segment"
    );
    assert!(norm(1, 0) > 0.0 && norm(2, 1) > 0.0 && norm(3, 0) > 0.0);
    Ok(())
}

/// The Risk regressor pairs the prediction made at `t` after `j` actions with the target at
/// `t + j + offset`, and only inside the episode. The head is set to predict a constant
/// (`sigmoid(0) = 0.5`), the targets change at every step and differ between environments, so
/// the loss is a number worked out here from the pairing alone: an off-by-one in the offset or
/// in the validity window changes it. Offsets 0 (the reference) and 1 (the default).
#[test]
fn the_regressor_loss_pairs_predictions_with_the_targets_offset_steps_ahead() -> TestResult {
    let (t_len, n) = (6, 2);
    let dev = Device::Cpu;
    // risk target of (t, e): a different value at every step and in each environment
    let target = |t: usize, e: usize| 0.05 + 0.13 * t as f32 + 0.07 * e as f32;
    let risk: Vec<f32> = (0..t_len)
        .flat_map(|t| (0..n).map(move |e| target(t, e)))
        .collect();
    // env 0 starts a new episode at t = 3 (masks()); env 1 runs through
    let new_episode = |t: usize, e: usize| e == 0 && t == 3;
    for offset in [0usize, 1] {
        let mut cfg = tiny("risk");
        cfg.aux_params.subsample = 1.0;
        cfg.aux_params.regressor_target_offset = offset;
        let k = cfg.aux_params.regressor_k;
        let (vm, p) = build(&cfg);
        let mut zeroed = 0;
        for (name, var) in vm.data().lock().unwrap().iter() {
            if name.contains("risk") && name.contains("head.") {
                var.set(&var.zeros_like()?)?;
                zeroed += 1;
            }
        }
        assert_eq!(zeroed, 2, "the risk head's weight and bias");
        let h = cfg.hidden;
        let ev = EvalOutput {
            log_prob: Tensor::zeros((t_len, n, 1), DType::F32, &dev)?,
            entropy: Tensor::zeros((t_len, n, 1), DType::F32, &dev)?,
            value: Tensor::zeros((t_len, n, 1), DType::F32, &dev)?,
            beliefs: Tensor::randn(0f32, 1.0, (t_len, n, 1, h), &dev)?,
            visual: Tensor::zeros((t_len, n, cfg.visual_features), DType::F32, &dev)?,
            hidden: Tensor::zeros((1, n, h), DType::F32, &dev)?,
            mean: Tensor::zeros((t_len, n, 2), DType::F32, &dev)?,
        };
        let actions = Tensor::randn(0f32, 0.5, (t_len, n, 2), &dev)?;
        let targets = AuxTargets {
            risk: Some(Tensor::from_vec(risk.clone(), (t_len, n, 1), &dev)?),
            compass: None,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let got = p.aux_losses(&ev, &actions, &masks(), &targets, &mut rng)?[0]
            .1
            .to_scalar::<f32>()?;

        // by hand: prediction (t, j) is scored against step s = t + j + offset when s is in
        // the segment and no episode starts in t+1 ..= s
        let (mut sum, mut count) = (0.0f64, 0usize);
        for t in 0..t_len {
            for e in 0..n {
                for j in 0..k {
                    let s = t + j + offset;
                    if s >= t_len || (t + 1..=s).any(|u| new_episode(u, e)) {
                        continue;
                    }
                    sum += f64::from((0.5 - target(s, e)).powi(2));
                    count += 1;
                }
            }
        }
        let want = (sum / count as f64) as f32;
        assert!(
            (got - want).abs() < 1e-5,
            "offset {offset}: loss {got}, by hand {want} over {count} pairs"
        );
    }
    Ok(())
}

/// A two-thread stand-in for `ppo`'s shard exchange: a barrier around a shared slot per shard.
struct TestShards<'a> {
    index: usize,
    weight: f64,
    slots: &'a std::sync::Mutex<Vec<Vec<Tensor>>>,
    barrier: &'a std::sync::Barrier,
    calls: std::cell::Cell<usize>,
    /// Rows of the first tensor of every shard at the first exchange.
    first_rows: std::cell::Cell<usize>,
}

impl policy::AuxShards for TestShards<'_> {
    fn index(&self) -> usize {
        self.index
    }
    fn weight(&self) -> f64 {
        self.weight
    }
    fn all_gather(&self, tensors: Vec<Tensor>) -> policy::Result<Vec<Vec<Tensor>>> {
        self.calls.set(self.calls.get() + 1);
        self.slots.lock().unwrap()[self.index] = tensors;
        self.barrier.wait();
        let out = self.slots.lock().unwrap().clone();
        self.barrier.wait();
        if self.calls.get() == 1 {
            let rows = out
                .iter()
                .filter_map(|p| p.first())
                .map(|t| t.dim(0).unwrap());
            self.first_rows.set(rows.sum());
        }
        Ok(out)
    }
}

/// `data`'s environments `lo..hi` (every tensor narrowed on its environment dimension).
fn envs(data: &Synthetic, lo: usize, hi: usize) -> Synthetic {
    let cut = |t: &Tensor| t.narrow(1, lo, hi - lo).unwrap();
    Synthetic {
        obs: PolicyInput {
            rgb: data.obs.rgb.as_ref().map(cut),
            depth: data.obs.depth.as_ref().map(cut),
            goal: cut(&data.obs.goal),
            prev_action: cut(&data.obs.prev_action),
            masks: cut(&data.obs.masks),
        },
        actions: cut(&data.actions),
        targets: AuxTargets {
            risk: data.targets.risk.as_ref().map(cut),
            compass: data.targets.compass.as_ref().map(cut),
        },
    }
}

/// What one shard of [`sharded`] computed.
struct ShardOut {
    /// `weight ×` each task's loss.
    losses: Vec<f32>,
    grads: Vec<Tensor>,
    exchanges: usize,
    first_rows: usize,
}

/// Each shard's per-task losses (`weight ×` its loss) and its gradients of
/// `Σ_task coef · weight · loss`, the shards run at once over environments `[0, 2)` and
/// `[2, 4)` of `data`, plus the number of exchanges each made and the rows its first one
/// gathered.
fn sharded(p: &policy::Policy, vm: &candle_nn::VarMap, data: &Synthetic) -> Vec<ShardOut> {
    let slots = std::sync::Mutex::new(vec![Vec::new(); 2]);
    let barrier = std::sync::Barrier::new(2);
    let vars = vm.all_vars();
    std::thread::scope(|s| {
        let jobs: Vec<_> = [(0, 2), (2, 4)]
            .into_iter()
            .enumerate()
            .map(|(i, (lo, hi))| {
                let (slots, barrier, vars) = (&slots, &barrier, &vars);
                s.spawn(move || {
                    let part = envs(data, lo, hi);
                    let x = TestShards {
                        index: i,
                        weight: 0.5,
                        slots,
                        barrier,
                        calls: std::cell::Cell::new(0),
                        first_rows: std::cell::Cell::new(0),
                    };
                    let h0 = p.initial_hidden(hi - lo).unwrap();
                    let ev = p.evaluate_actions(&part.obs, &h0, &part.actions).unwrap();
                    let mut rng = ChaCha8Rng::seed_from_u64(5 + i as u64);
                    let losses = p
                        .aux_losses_sharded(
                            &ev,
                            &part.actions,
                            &part.obs.masks,
                            &part.targets,
                            &mut rng,
                            Some(&x),
                        )
                        .unwrap();
                    let mut total = Tensor::zeros((), DType::F32, &Device::Cpu).unwrap();
                    let mut values = Vec::new();
                    for (_, l, coef) in &losses {
                        let wl = l.affine(0.5, 0.0).unwrap();
                        values.push(wl.to_scalar::<f32>().unwrap());
                        total = (total + wl.affine(*coef, 0.0).unwrap()).unwrap();
                    }
                    let grads = total.backward().unwrap();
                    let g = vars
                        .iter()
                        .map(|v| match grads.get(v.as_tensor()) {
                            Some(g) => g.clone(),
                            None => v.as_tensor().zeros_like().unwrap(),
                        })
                        .collect();
                    ShardOut {
                        losses: values,
                        grads: g,
                        exchanges: x.calls.get(),
                        first_rows: x.first_rows.get(),
                    }
                })
            })
            .collect();
        jobs.into_iter().map(|j| j.join().unwrap()).collect()
    })
}

fn rel(a: f32, b: f32) -> f32 {
    (a - b).abs() / a.abs().max(b.abs()).max(1e-6)
}

/// Data-parallel shards normalise each loss over the whole minibatch: with every start used
/// (`subsample` 1) the shards' weighted losses add up to the minibatch's, and so do their
/// gradients (no CPC|A head, so no gradient crosses shards). Normalised per shard instead,
/// the Risk loss would weight shard 1's valid predictions (fewer: environment 2 starts an
/// episode mid-segment) above shard 0's.
#[test]
fn sharded_aux_losses_add_up_to_the_whole_minibatch() -> TestResult {
    let mut cfg = tiny("proximity_aux");
    cfg.rgb = false;
    cfg.aux = vec![AuxTask::Risk, AuxTask::Compass, AuxTask::Gid4];
    cfg.aux_params.subsample = 1.0;
    let (vm, p) = build(&cfg);
    let mut data = synthetic(&cfg, 8, 4, 21);
    // environment 2 starts a new episode at t = 3: its shard has fewer valid predictions
    let mut m = vec![1f32; 8 * 4];
    m[3 * 4 + 2] = 0.0;
    data.obs.masks = Tensor::from_vec(m, (8, 4, 1), &Device::Cpu)?;
    let h0 = p.initial_hidden(4)?;
    let ev = p.evaluate_actions(&data.obs, &h0, &data.actions)?;
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let whole = p.aux_losses(&ev, &data.actions, &data.obs.masks, &data.targets, &mut rng)?;
    let mut total = Tensor::zeros((), DType::F32, &Device::Cpu)?;
    for (_, l, coef) in &whole {
        total = (total + l.affine(*coef, 0.0)?)?;
    }
    let grads = total.backward()?;
    let shards = sharded(&p, &vm, &data);
    for (h, (task, l, _)) in whole.iter().enumerate() {
        let want = l.to_scalar::<f32>()?;
        let got: f32 = shards.iter().map(|s| s.losses[h]).sum();
        assert!(rel(want, got) < 1e-5, "{task:?}: shards {got} vs {want}");
    }
    for (i, v) in vm.all_vars().iter().enumerate() {
        let want = match grads.get(v.as_tensor()) {
            Some(g) => g.flatten_all()?.to_vec1::<f32>()?,
            None => continue,
        };
        let got = (&shards[0].grads[i] + &shards[1].grads[i])?
            .flatten_all()?
            .to_vec1::<f32>()?;
        let scale = want.iter().fold(0f32, |a, x| a.max(x.abs())).max(1e-6);
        let worst = want
            .iter()
            .zip(&got)
            .fold(0f32, |a, (x, y)| a.max((x - y).abs() / scale));
        assert!(
            worst < 1e-4,
            "gradient {i} differs by {worst} (of its largest)"
        );
    }
    // one exchange (the normalisers) per shard: no CPC|A head, so no negatives exchanged
    assert!(shards.iter().all(|s| s.exchanges == 1));
    Ok(())
}

/// CPC|A's negatives come from every shard's rows: each shard's first exchange gathers the
/// visual embeddings of all 8 × 4 steps (then the normalisers). With every frame the same
/// image a negative's embedding is the positive's wherever it is drawn, so the loss does not
/// depend on the draw and the shards' weighted losses add up to the whole minibatch's.
#[test]
fn sharded_cpca_draws_from_every_shard_and_adds_up() -> TestResult {
    let mut cfg = tiny("proximity_aux");
    cfg.rgb = false;
    cfg.aux = vec![AuxTask::CpcA4, AuxTask::Risk];
    cfg.aux_params.subsample = 1.0;
    let (vm, p) = build(&cfg);
    let mut data = synthetic(&cfg, 8, 4, 22);
    let (h, w) = cfg.image_size;
    data.obs.depth = Some(Tensor::full(0.5f32, (8, 4, 1, h, w), &Device::Cpu)?);
    let h0 = p.initial_hidden(4)?;
    let ev = p.evaluate_actions(&data.obs, &h0, &data.actions)?;
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let whole = p.aux_losses(&ev, &data.actions, &data.obs.masks, &data.targets, &mut rng)?;
    let shards = sharded(&p, &vm, &data);
    for (h, (task, l, _)) in whole.iter().enumerate() {
        let want = l.to_scalar::<f32>()?;
        let got: f32 = shards.iter().map(|s| s.losses[h]).sum();
        assert!(rel(want, got) < 1e-5, "{task:?}: shards {got} vs {want}");
    }
    for s in &shards {
        assert_eq!((s.exchanges, s.first_rows), (2, 8 * 4));
    }
    Ok(())
}
