use candle_core::{Device, Tensor};
use ppo::{ActorCritic, PpoConfig, RngState};
use serde::{Deserialize, Serialize};

use crate::{Run, toy_run};

/// PPO with the paper's hyper-parameters learns the point mass: the untrained policy reaches
/// few goals; within 40 updates (8 envs × 128 steps each) the success rate passes 90%.
#[test]
fn ppo_learns_to_reach_the_goal() {
    let mut run = toy_run(PpoConfig::default(), 8, 11);
    let mut first = None;
    let mut history = Vec::new();
    for u in 0..40 {
        run.env.finished.clear();
        let stats = run.update();
        let eps = &run.env.finished;
        let success = eps.iter().filter(|e| e.success).count() as f32 / eps.len().max(1) as f32;
        let ret = eps.iter().map(|e| e.ret).sum::<f32>() / eps.len().max(1) as f32;
        first.get_or_insert((success, ret));
        history.push((
            u,
            success,
            ret,
            stats.value_loss,
            stats.entropy,
            stats.grad_norm,
            stats.clip_frac,
        ));
        assert!(stats.grad_norm.is_finite() && stats.minibatch_steps == 8);
        if u >= 5 && success >= 0.9 {
            let (s0, r0) = first.unwrap();
            assert!(
                s0 < 0.5,
                "untrained success {s0} is already high: the test would not show learning"
            );
            assert!(ret > r0 + 0.5, "return {ret} vs untrained {r0}");
            assert_eq!(stats.aux_terms.len(), 1);
            eprintln!("update {u}: success {s0:.2} -> {success:.2}, return {r0:.2} -> {ret:.2}");
            return;
        }
    }
    panic!("no 90% success within 40 updates: {history:#?}");
}

#[derive(Serialize, Deserialize)]
struct Meta {
    update: u64,
    train_rng: RngState,
    env_rng: RngState,
    env_t: Vec<u32>,
}

fn save(run: &Run, path: &std::path::Path, update: u64) {
    let dev = Device::Cpu;
    let mut tensors = ppo::var_tensors(&run.model.named_vars());
    tensors.extend(run.storage.carry_tensors(&dev).unwrap());
    let n = run.env.cfg.num_envs;
    tensors.push((
        "env.pos".into(),
        Tensor::from_slice(&run.env.pos, (n, 2), &dev).unwrap(),
    ));
    tensors.push((
        "env.goal".into(),
        Tensor::from_slice(&run.env.goal, (n, 2), &dev).unwrap(),
    ));
    tensors.push((
        "env.ret".into(),
        Tensor::from_slice(&run.env.ret, n, &dev).unwrap(),
    ));
    let meta = Meta {
        update,
        train_rng: RngState::capture(&run.rng),
        env_rng: RngState::capture(&run.env.rng),
        env_t: run.env.t.clone(),
    };
    ppo::save_checkpoint(path, &tensors, Some(&run.opt), &meta).unwrap();
}

fn load(run: &mut Run, path: &std::path::Path) -> u64 {
    let ck = ppo::load_checkpoint::<Meta>(path, &Device::Cpu).unwrap();
    ppo::assign_vars(&run.model.named_vars(), &ck.tensors).unwrap();
    run.opt.load_state(ck.optimizer.as_ref().unwrap()).unwrap();
    run.storage.load_carry(&ck.tensors).unwrap();
    let vec = |name: &str| {
        ck.tensors[name]
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap()
    };
    run.env.pos = vec("env.pos");
    run.env.goal = vec("env.goal");
    run.env.ret = vec("env.ret");
    run.env.t = ck.meta.env_t;
    run.env.rng = ck.meta.env_rng.restore().unwrap();
    run.rng = ck.meta.train_rng.restore().unwrap();
    ck.meta.update
}

/// 2 updates + save + load into a differently initialised run + 1 update gives bit-identical
/// parameters to 3 straight updates.
#[test]
fn resume_is_bit_identical() {
    let cfg = PpoConfig {
        num_steps: 32,
        ..PpoConfig::default()
    };
    let mut straight = toy_run(cfg.clone(), 4, 5);
    for _ in 0..3 {
        straight.update();
    }
    let dir = std::env::temp_dir().join(format!("ppo-resume-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("ckpt.safetensors");
    let mut first = toy_run(cfg.clone(), 4, 5);
    first.update();
    first.update();
    save(&first, &path, 2);
    drop(first);
    // a different seed everywhere: only the checkpoint can make it match
    let mut resumed = toy_run(cfg, 4, 99);
    assert_eq!(load(&mut resumed, &path), 2);
    assert_eq!(resumed.opt.step_count(), 16);
    resumed.update();
    let a = ppo::flat_params(&straight.model.named_vars()).unwrap();
    let b = ppo::flat_params(&resumed.model.named_vars()).unwrap();
    assert_eq!(a.len(), b.len());
    let same = a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits());
    assert!(same, "parameters differ after resuming");
    let st_a = straight.opt.state();
    let st_b = resumed.opt.state();
    for ((_, x), (_, y)) in st_a.exp_avg_sq.iter().zip(&st_b.exp_avg_sq) {
        let d = (x - y)
            .unwrap()
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert_eq!(d, 0.0);
    }
    // and a run that was not resumed from the checkpoint does differ (the test can fail)
    let mut other = toy_run(
        PpoConfig {
            num_steps: 32,
            ..PpoConfig::default()
        },
        4,
        99,
    );
    other.update();
    let c = ppo::flat_params(&other.model.named_vars()).unwrap();
    assert!(a.iter().zip(&c).any(|(x, y)| x != y));
    std::fs::remove_dir_all(&dir).unwrap();
}
