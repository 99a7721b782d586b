//! GAE over 128 × 8 and one PPO update of the toy MLP, each against a baseline measured in
//! the same run: GAE as per-step tensor ops (habitat's torch loop, here in candle); the update
//! against the bare model work it contains (8 × evaluate + backward).

use candle_core::{Device, Tensor};
use criterion::{Criterion, criterion_group, criterion_main};
use ppo::toy::{MlpActorCritic, MlpConfig, PointMass, PointMassConfig, point_mass_spec};
use ppo::{ActorCritic, Adam, AdamConfig, PpoConfig, RolloutStorage, SingleProcess};
use rand::{Rng, SeedableRng};
use std::hint::black_box;

const T: usize = 128;
const N: usize = 8;

fn gae(c: &mut Criterion) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let rewards: Vec<f32> = (0..T * N).map(|_| rng.random_range(-1.0..1.0)).collect();
    let values: Vec<f32> = (0..(T + 1) * N)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let masks: Vec<f32> = (0..(T + 1) * N)
        .map(|_| if rng.random_bool(0.02) { 0.0 } else { 1.0 })
        .collect();
    let mut out = vec![0.0f32; (T + 1) * N];
    let mut g = c.benchmark_group("gae_128x8");
    g.bench_function("discounted_returns", |b| {
        b.iter(|| {
            ppo::discounted_returns(
                black_box(&rewards),
                &values,
                &masks,
                N,
                &ppo::PpoConfig {
                    use_gae: true,
                    gamma: 0.99,
                    gae_lambda: 0.95,
                    ..ppo::PpoConfig::default()
                },
                &mut out,
            )
            .unwrap()
        })
    });
    let dev = Device::Cpu;
    let r = Tensor::from_slice(&rewards, (T, N), &dev).unwrap();
    let v = Tensor::from_slice(&values, (T + 1, N), &dev).unwrap();
    let m = Tensor::from_slice(&masks, (T + 1, N), &dev).unwrap();
    g.bench_function("baseline_tensor_ops_per_step", |b| {
        b.iter(|| {
            let mut gae = Tensor::zeros(N, candle_core::DType::F32, &dev).unwrap();
            let mut rets = Vec::with_capacity(T);
            for t in (0..T).rev() {
                let (mt1, vt1, vt) = (
                    m.get(t + 1).unwrap(),
                    v.get(t + 1).unwrap(),
                    v.get(t).unwrap(),
                );
                let delta = ((r.get(t).unwrap()
                    + (vt1 * &mt1).unwrap().affine(0.99, 0.0).unwrap())
                .unwrap()
                    - &vt)
                    .unwrap();
                gae = (delta + (mt1 * &gae).unwrap().affine(0.99 * 0.95, 0.0).unwrap()).unwrap();
                rets.push((&gae + &vt).unwrap());
            }
            black_box(Tensor::stack(&rets, 0).unwrap())
        })
    });
    g.finish();
}

fn update(c: &mut Criterion) {
    let dev = Device::Cpu;
    let cfg = PpoConfig::default();
    let model = MlpActorCritic::new(&MlpConfig::point_mass(64), 1, &dev).unwrap();
    let mut opt = Adam::new(model.named_vars(), AdamConfig::from(&cfg)).unwrap();
    let mut env = PointMass::new(
        PointMassConfig {
            num_envs: N,
            ..PointMassConfig::default()
        },
        2,
    );
    let mut storage = RolloutStorage::new(point_mass_spec(N, T)).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    ppo::toy::start(&env, &mut storage).unwrap();
    let mut g = c.benchmark_group("ppo_update_toy_mlp_128x8");
    g.sample_size(20);
    g.bench_function("collect_rollout", |b| {
        b.iter(|| {
            storage.after_update();
            ppo::toy::collect(
                &model,
                &mut env,
                &mut storage,
                &cfg,
                &mut SingleProcess,
                &mut rng,
            )
            .unwrap()
        })
    });
    g.bench_function("ppo_update", |b| {
        b.iter(|| {
            ppo::ppo_update(
                &model,
                &mut opt,
                &storage,
                &cfg,
                &mut SingleProcess,
                &mut rng,
            )
            .unwrap()
        })
    });
    let adv = storage.advantages().unwrap();
    let batches: Vec<_> = (0..cfg.ppo_epoch)
        .flat_map(|_| storage.env_groups(cfg.num_mini_batch, &mut rng).unwrap())
        .map(|grp| storage.minibatch(&grp, &adv, &dev).unwrap())
        .collect();
    g.bench_function("baseline_evaluate_backward_x8", |b| {
        b.iter(|| {
            for mb in &batches {
                let e = model.evaluate(mb).unwrap();
                let loss = (e.log_prob.mean_all().unwrap()
                    + e.value.sqr().unwrap().mean_all().unwrap())
                .unwrap();
                black_box(loss.backward().unwrap());
            }
        })
    });
    g.finish();
}

criterion_group!(benches, gae, update);
criterion_main!(benches);
