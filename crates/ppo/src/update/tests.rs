use super::*;
use crate::toy::{MlpActorCritic, MlpConfig, PointMass, PointMassConfig, point_mass_spec};
use crate::{AdamConfig, SingleProcess};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The update with device-resident optimizer state (the GPU's path: gradients, norm,
/// clipping and Adam as tensors, one copy of the squared norms to the host) matches the host
/// path on the CPU. The two differ only in how the gradient norm is summed (f32 per variable
/// vs f64 per element), which moves the clipping coefficient in its 7th digit.
#[test]
fn device_resident_update_matches_the_host_update() -> Result<()> {
    let dev = Device::Cpu;
    let cfg = PpoConfig {
        num_steps: 16,
        num_mini_batch: 2,
        ppo_epoch: 2,
        // low enough that clipping is active
        max_grad_norm: 0.05,
        ..PpoConfig::default()
    };
    let n = 4;
    let model = |seed| MlpActorCritic::new(&MlpConfig::point_mass(16), seed, &dev);
    let (host_model, device_model) = (model(3)?, model(3)?);
    let mut host = Adam::new(host_model.named_vars(), AdamConfig::from(&cfg))?;
    let mut device = Adam::new_device_resident(device_model.named_vars(), AdamConfig::from(&cfg))?;
    let mut env = PointMass::new(
        PointMassConfig {
            num_envs: n,
            ..PointMassConfig::default()
        },
        4,
    );
    let mut storage = RolloutStorage::new(point_mass_spec(n, cfg.num_steps))?;
    crate::toy::start(&env, &mut storage)?;
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    crate::toy::collect(
        &host_model,
        &mut env,
        &mut storage,
        &cfg,
        &mut SingleProcess,
        &mut rng,
    )?;
    let run = |m: &MlpActorCritic, opt: &mut Adam| {
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        ppo_update(m, opt, &storage, &cfg, &mut SingleProcess, &mut rng)
    };
    let a = run(&host_model, &mut host)?;
    let b = run(&device_model, &mut device)?;
    assert!(a.grad_norm > cfg.max_grad_norm, "clipping is exercised");
    assert_eq!(a.minibatch_steps, b.minibatch_steps);
    let close = |x: f32, y: f32| (x - y).abs() <= 1e-5 * x.abs().max(1.0);
    for (name, x, y) in [
        ("total loss", a.total_loss, b.total_loss),
        ("grad norm", a.grad_norm, b.grad_norm),
        ("approx kl", a.approx_kl, b.approx_kl),
    ] {
        assert!(close(x, y), "{name}: host {x}, device-resident {y}");
    }
    let pa = crate::checkpoint::flat_params(host.vars())?;
    let pb = crate::checkpoint::flat_params(device.vars())?;
    let worst = pa
        .iter()
        .zip(&pb)
        .map(|(x, y)| (x - y).abs())
        .fold(0f32, f32::max);
    assert!(worst <= 1e-5, "parameters differ by up to {worst}");
    assert!(
        pa != crate::checkpoint::flat_params(&model(3)?.named_vars())?,
        "the update moved the parameters"
    );
    Ok(())
}
