//! DD-PPO check on the toy point mass: every rank collects with its own environments and seed
//! (preemption on), gradients are averaged over MPI, and after 3 updates every rank must hold
//! bit-identical parameters. Run with
//! `mpirun --allow-run-as-root --oversubscribe -np 2 target/release/examples/ddppo_toy`;
//! exits non-zero when the ranks disagree.

use candle_core::Device;
use ppo::toy::{MlpActorCritic, MlpConfig, PointMass, PointMassConfig, point_mass_spec};
use ppo::{
    ActorCritic, Adam, AdamConfig, Communicator, MpiCommunicator, PpoConfig, RolloutStorage,
};
use rand::SeedableRng;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut comm = MpiCommunicator::init()?;
    let rank = comm.rank() as u64;
    let updates: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(3);
    let cfg = PpoConfig {
        num_steps: 64,
        ..PpoConfig::default()
    };
    let dev = Device::Cpu;
    // a different init per rank on purpose: broadcast_vars must make them equal
    let model = MlpActorCritic::new(&MlpConfig::point_mass(64), 100 + rank, &dev)?;
    ppo::broadcast_vars(&mut comm, &model.named_vars())?;
    let mut opt = Adam::new(model.named_vars(), AdamConfig::from(&cfg))?;
    let n = 4;
    let mut env = PointMass::new(
        PointMassConfig {
            num_envs: n,
            ..PointMassConfig::default()
        },
        7 + 31 * rank,
    );
    let mut storage = RolloutStorage::new(point_mass_spec(n, cfg.num_steps))?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1000 + rank);
    ppo::toy::start(&env, &mut storage)?;
    for u in 0..updates {
        if rank == 1 {
            // a slow rank, so that preemption has something to do with more ranks
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        let steps = ppo::toy::collect(&model, &mut env, &mut storage, &cfg, &mut comm, &mut rng)?;
        let stats = ppo::ppo_update(&model, &mut opt, &storage, &cfg, &mut comm, &mut rng)?;
        storage.after_update();
        println!(
            "rank {rank} update {u}: {steps} steps, value loss {:.4}, grad norm {:.4}",
            stats.value_loss, stats.grad_norm
        );
    }
    let mine = ppo::flat_params(&model.named_vars())?;
    let mut root = mine.clone();
    comm.broadcast_f32(&mut root, 0)?;
    let same = mine
        .iter()
        .zip(&root)
        .all(|(a, b)| a.to_bits() == b.to_bits());
    let mut flag = [if same { 0.0 } else { 1.0 }];
    comm.allreduce_sum_f64(&mut flag)?;
    if comm.is_root() {
        println!(
            "{} ranks, {} parameters, {}",
            comm.world_size(),
            mine.len(),
            if flag[0] == 0.0 {
                "bit-identical"
            } else {
                "DIFFERENT"
            }
        );
    }
    if flag[0] != 0.0 {
        return Err(format!(
            "rank {rank}: parameters differ from rank 0's after {updates} updates"
        )
        .into());
    }
    Ok(())
}
