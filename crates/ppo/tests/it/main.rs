//! Integration tests of `ppo`: GAE, storage layout, the PPO update on a toy point mass,
//! checkpoints and resumption.

mod checkpoint;
mod data_parallel;
#[cfg(feature = "distributed")]
mod ddppo;
mod gae;
mod learn;
mod storage;
mod update;

use candle_core::Device;
use ppo::toy::{MlpActorCritic, MlpConfig, PointMass, PointMassConfig, point_mass_spec};
use ppo::{Adam, AdamConfig, PpoConfig, RolloutStorage};

/// Everything one toy training run holds.
pub struct Run {
    pub cfg: PpoConfig,
    pub model: MlpActorCritic,
    pub opt: Adam,
    pub env: PointMass,
    pub storage: RolloutStorage,
    pub rng: rand_chacha::ChaCha8Rng,
}

pub fn toy_run(cfg: PpoConfig, num_envs: usize, seed: u64) -> Run {
    use rand::SeedableRng;
    let dev = Device::Cpu;
    let model = MlpActorCritic::new(&MlpConfig::point_mass(64), seed, &dev).unwrap();
    let opt = Adam::new(ppo::ActorCritic::named_vars(&model), AdamConfig::from(&cfg)).unwrap();
    let env = PointMass::new(
        PointMassConfig {
            num_envs,
            ..PointMassConfig::default()
        },
        seed + 1,
    );
    let mut storage = RolloutStorage::new(point_mass_spec(num_envs, cfg.num_steps)).unwrap();
    ppo::toy::start(&env, &mut storage).unwrap();
    Run {
        cfg,
        model,
        opt,
        env,
        storage,
        rng: rand_chacha::ChaCha8Rng::seed_from_u64(seed + 2),
    }
}

impl Run {
    /// Collect, update, start the next rollout.
    pub fn update(&mut self) -> ppo::UpdateStats {
        let mut comm = ppo::SingleProcess;
        ppo::toy::collect(
            &self.model,
            &mut self.env,
            &mut self.storage,
            &self.cfg,
            &mut comm,
            &mut self.rng,
        )
        .unwrap();
        let stats = ppo::ppo_update(
            &self.model,
            &mut self.opt,
            &self.storage,
            &self.cfg,
            &mut comm,
            &mut self.rng,
        )
        .unwrap();
        self.storage.after_update();
        stats
    }
}
