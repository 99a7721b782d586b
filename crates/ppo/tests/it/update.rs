use std::sync::atomic::{AtomicUsize, Ordering};

use candle_core::{DType, Device, Tensor, Var};
use ppo::toy::point_mass_spec;
use ppo::{
    ActorCritic, Adam, AdamConfig, Evaluated, MiniBatch, PpoConfig, PpoError as Error,
    RolloutStorage, SingleProcess, Step,
};
use rand::{Rng, SeedableRng};

#[derive(Clone, Copy, PartialEq)]
enum Mode {
    Fine,
    NanLoss,
    InfGrad,
    NanOnSecondCall,
}

/// Three scalar parameters whose gradients are known in closed form at (wv, 0, 0):
/// value = wv, log_prob = old_log_prob + wp·A, entropy = we, aux = 2·we.
struct Probe {
    wv: Var,
    wp: Var,
    we: Var,
    mode: Mode,
    calls: AtomicUsize,
}

impl Probe {
    fn new(mode: Mode) -> Self {
        let dev = Device::Cpu;
        Self {
            wv: Var::from_slice(&[0.3f32], 1, &dev).unwrap(),
            wp: Var::zeros(1, DType::F32, &dev).unwrap(),
            we: Var::zeros(1, DType::F32, &dev).unwrap(),
            mode,
            calls: AtomicUsize::new(0),
        }
    }
}

impl ActorCritic for Probe {
    fn evaluate(&self, b: &MiniBatch) -> ppo::Result<Evaluated> {
        let call = self.calls.fetch_add(1, Ordering::Relaxed) + 1;
        let shape = b.old_values.shape().clone();
        let mut value = self
            .wv
            .as_tensor()
            .reshape((1, 1, 1))?
            .broadcast_as(shape.clone())?;
        if self.mode == Mode::NanLoss || (self.mode == Mode::NanOnSecondCall && call == 2) {
            value = value.affine(f64::NAN, 0.0)?;
        }
        let wp = self.wp.as_tensor().reshape((1, 1, 1))?;
        let log_prob = (&b.old_log_probs + b.advantages.broadcast_mul(&wp)?)?;
        let we = self.we.as_tensor().sum_all()?;
        let entropy = if self.mode == Mode::InfGrad {
            we.sqrt()?
        } else {
            we.clone()
        };
        Ok(Evaluated {
            log_prob,
            entropy,
            value,
            aux_loss: Some(we.affine(2.0, 0.0)?),
            aux_terms: vec![("probe".into(), we)],
            imitation_loss: None,
        })
    }

    fn named_vars(&self) -> Vec<(String, Var)> {
        vec![
            ("wv".into(), self.wv.clone()),
            ("wp".into(), self.wp.clone()),
            ("we".into(), self.we.clone()),
        ]
    }
}

/// A rollout of random numbers, returns computed.
fn random_storage(n: usize, t: usize) -> RolloutStorage {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let mut s = RolloutStorage::new(point_mass_spec(n, t)).unwrap();
    let mut r = |k: usize| -> Vec<f32> { (0..k).map(|_| rng.random_range(-1.0..1.0)).collect() };
    s.set_first(&[&r(2 * n)], &[&r(n)], &[]).unwrap();
    for _ in 0..t {
        let masks: Vec<f32> = r(n)
            .iter()
            .map(|&x| if x > 0.8 { 0.0 } else { 1.0 })
            .collect();
        s.insert(&Step {
            obs: &[&r(2 * n)],
            aux: &[&r(n)],
            hidden: &[],
            actions: &r(2 * n),
            log_probs: &r(n),
            values: &r(n),
            rewards: &r(n),
            masks: &masks,
        })
        .unwrap();
    }
    s.compute_returns(&r(n), &ppo::PpoConfig::default())
        .unwrap();
    s
}

fn one_step_cfg() -> PpoConfig {
    PpoConfig {
        ppo_epoch: 1,
        num_mini_batch: 1,
        use_clipped_value_loss: false,
        ..PpoConfig::default()
    }
}

fn params(p: &Probe) -> Vec<f32> {
    ppo::flat_params(&p.named_vars()).unwrap()
}

#[test]
fn loss_terms_combine_with_their_coefficients() {
    let (n, t) = (4, 16);
    let s = random_storage(n, t);
    let cfg = one_step_cfg();
    let probe = Probe::new(Mode::Fine);
    let mut opt = Adam::new(probe.named_vars(), AdamConfig::from(&cfg)).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let stats = ppo::ppo_update(&probe, &mut opt, &s, &cfg, &mut SingleProcess, &mut rng).unwrap();
    // closed form: d/dwv 0.5·vcoef·mean((wv − R)²) = vcoef·mean(wv − R);
    // d/dwp −mean(A·A·ratio) = −mean(A²) (ratio = 1); d/dwe = −entropy_coef + 2·aux_coef
    let m = n * t;
    let rets = &s.returns()[..m];
    let adv = ppo::normalized_advantages(&s.advantages().unwrap(), &mut SingleProcess).unwrap();
    let gv = 0.5 * rets.iter().map(|r| f64::from(0.3 - r)).sum::<f64>() / m as f64;
    let gp = -adv.iter().map(|a| f64::from(a * a)).sum::<f64>() / m as f64;
    let ge = -0.01 + 2.0;
    let norm = (gv * gv + gp * gp + ge * ge).sqrt();
    assert!(
        (f64::from(stats.grad_norm) - norm).abs() < 1e-4,
        "{} vs {norm}",
        stats.grad_norm
    );
    let vl = 0.5 * rets.iter().map(|r| f64::from(0.3 - r).powi(2)).sum::<f64>() / m as f64;
    assert!((f64::from(stats.value_loss) - vl).abs() < 1e-5);
    assert!(
        stats.action_loss.abs() < 1e-5,
        "mean of normalised advantages is 0"
    );
    assert!((stats.total_loss - (0.5 * stats.value_loss + stats.action_loss)).abs() < 1e-5);
    assert_eq!(
        (stats.minibatch_steps, stats.samples, stats.clip_frac),
        (1, m, 0.0)
    );
    assert_eq!(stats.aux_terms, vec![("probe".to_string(), 0.0)]);
}

#[test]
fn gradients_are_clipped_to_the_global_norm() {
    let s = random_storage(4, 16);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    for max in [0.5f32, 100.0] {
        // ε ≫ |g| turns Adam's first step into SGD with step lr/ε: Δp ≈ g_clipped
        let cfg = PpoConfig {
            lr: 1e4,
            eps: 1e4,
            max_grad_norm: max,
            ..one_step_cfg()
        };
        let probe = Probe::new(Mode::Fine);
        let before = params(&probe);
        let mut opt = Adam::new(probe.named_vars(), AdamConfig::from(&cfg)).unwrap();
        let stats =
            ppo::ppo_update(&probe, &mut opt, &s, &cfg, &mut SingleProcess, &mut rng).unwrap();
        let step: f32 = params(&probe)
            .iter()
            .zip(&before)
            .map(|(a, b)| (a - b) * (a - b))
            .sum::<f32>()
            .sqrt();
        let expect = stats.grad_norm.min(max);
        assert!(
            (step - expect).abs() < 2e-3 * expect.max(1.0),
            "max {max}: step {step}, expected {expect}"
        );
    }
}

#[test]
fn non_finite_loss_or_gradient_leaves_the_parameters_untouched() {
    let s = random_storage(4, 16);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    for (mode, what) in [
        (Mode::NanLoss, "value loss"),
        (Mode::InfGrad, "gradient of we"),
        (Mode::NanOnSecondCall, "value loss"),
    ] {
        let cfg = PpoConfig {
            ppo_epoch: 2,
            ..one_step_cfg()
        };
        let probe = Probe::new(mode);
        let before = params(&probe);
        let mut opt = Adam::new(probe.named_vars(), AdamConfig::from(&cfg)).unwrap();
        let err =
            ppo::ppo_update(&probe, &mut opt, &s, &cfg, &mut SingleProcess, &mut rng).unwrap_err();
        match &err {
            Error::NonFinite { what: w } => assert!(w.contains(what), "{w}"),
            other => panic!("expected NonFinite, got {other}"),
        }
        assert_eq!(params(&probe), before, "{err}");
        assert_eq!(opt.step_count(), 0);
        let st = opt.state();
        assert!(st.exp_avg.iter().all(|(_, t)| {
            t.abs()
                .unwrap()
                .sum_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap()
                == 0.0
        }));
    }
}

/// A model that answers with the wrong number of samples is told so.
#[test]
fn wrong_output_shapes_are_errors() {
    struct Bad(Var);
    impl ActorCritic for Bad {
        fn evaluate(&self, b: &MiniBatch) -> ppo::Result<Evaluated> {
            let x = self.0.as_tensor().broadcast_as(5)?;
            Ok(Evaluated {
                log_prob: b.old_log_probs.clone(),
                entropy: Tensor::zeros((), DType::F32, &Device::Cpu)?,
                value: x,
                aux_loss: None,
                aux_terms: vec![],
                imitation_loss: None,
            })
        }
        fn named_vars(&self) -> Vec<(String, Var)> {
            vec![("w".into(), self.0.clone())]
        }
    }
    let s = random_storage(4, 8);
    let bad = Bad(Var::zeros(1, DType::F32, &Device::Cpu).unwrap());
    let cfg = one_step_cfg();
    let mut opt = Adam::new(bad.named_vars(), AdamConfig::from(&cfg)).unwrap();
    let e = ppo::ppo_update(
        &bad,
        &mut opt,
        &s,
        &cfg,
        &mut SingleProcess,
        &mut rand_chacha::ChaCha8Rng::seed_from_u64(0),
    )
    .unwrap_err();
    assert!(
        e.to_string().contains("value") && e.to_string().contains("32 elements"),
        "{e}"
    );
}

/// Preemption: a fake communicator of 5 ranks where `done` others have finished.
#[test]
fn preemption_threshold_follows_ddppo() {
    struct Fake {
        done: usize,
    }
    impl ppo::Communicator for Fake {
        fn rank(&self) -> usize {
            1
        }
        fn world_size(&self) -> usize {
            5
        }
        fn allreduce_mean_f32(&mut self, _: &mut [f32]) -> ppo::Result<()> {
            Ok(())
        }
        fn allreduce_sum_f64(&mut self, _: &mut [f64]) -> ppo::Result<()> {
            Ok(())
        }
        fn broadcast_f32(&mut self, _: &mut [f32], _: usize) -> ppo::Result<()> {
            Ok(())
        }
        fn finished_rollouts(&mut self) -> ppo::Result<usize> {
            Ok(self.done)
        }
        fn finish_rollout(&mut self) -> ppo::Result<()> {
            Ok(())
        }
    }
    let cfg = PpoConfig::default(); // T 128, sync_frac 0.6, 25% minimum
    let check =
        |done: usize, steps: usize| ppo::should_preempt(&mut Fake { done }, &cfg, steps).unwrap();
    // more than 0.6 × 5 = 3 ranks done, i.e. 4
    assert!(check(4, 32));
    assert!(!check(3, 100));
    assert!(!check(4, 31), "less than a quarter of the rollout");
    assert!(!check(4, 128), "a full rollout is never preempted");
    assert!(!ppo::should_preempt(&mut SingleProcess, &cfg, 64).unwrap());
}
