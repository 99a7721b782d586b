//! Golden determinism: a seeded 500-step episode hashes to a fixed constant, and a vector of
//! environments gives identical results on one and on two threads.

use std::sync::Arc;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use scene::HouseConfig;
use task::{
    Agent, Env, EpisodeList, ProceduralConfig, RandomAgent, TaskConfig, TrajectoryHash, VecEnv,
    procedural_episodes,
};

/// The golden values; they change only when the simulation (scene generator, navmesh,
/// kinematics, people, reward) changes on purpose. Last change: navmesh heights come from
/// Recast's detail mesh instead of the polygons' corners (issue 17; on these flat houses only
/// the hashed y bits moved: `GOLDEN_VEC`, which hashes x and z, is unchanged).
const GOLDEN_EPISODE: (u32, u64) = (500, 10_126_302_551_298_540_707);
const GOLDEN_VEC: u64 = 0x4f53_5d87_1cd5_bc20;

fn episodes() -> task::ProceduralEpisodes {
    procedural_episodes(99, 8, &HouseConfig::default(), &ProceduralConfig::default()).unwrap()
}

/// A config under which a random walk lasts the whole 500 steps: people still walk and are
/// hashed, collisions are still measured, but do not end the episode.
fn long_cfg() -> TaskConfig {
    TaskConfig {
        human_collision_distance_m: 0.0,
        ..TaskConfig::paper()
    }
}

fn golden_episode() -> (u32, u64) {
    let set = episodes();
    let e = set.episodes[0].clone();
    let scene = set
        .scenes
        .iter()
        .find(|s| s.name == e.scene_id)
        .unwrap()
        .clone();
    let mut env = Env::new(long_cfg(), scene, e).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut agent = RandomAgent;
    while !env.is_done() {
        let a = agent.act(&env, &mut rng);
        env.step(a).unwrap();
    }
    (env.steps(), env.trajectory_hash())
}

fn vec_run(set: &task::ProceduralEpisodes) -> u64 {
    let cfg = TaskConfig {
        max_steps: 60,
        ..TaskConfig::paper()
    };
    let list = EpisodeList::new(set.scene_map(), set.episodes.clone(), &cfg).unwrap();
    let mut v = VecEnv::new(&cfg, 4, Arc::new(list), 5, None).unwrap();
    let mut h = TrajectoryHash::new();
    let mut agent = RandomAgent;
    for _ in 0..150 {
        let actions: Vec<[f32; 2]> = (0..v.num_envs())
            .map(|i| {
                let env = v.env(i).clone();
                agent.act(&env, v.rng_mut(i))
            })
            .collect();
        v.step(&actions).unwrap();
        for i in 0..v.num_envs() {
            let p = v.observation(i).pose;
            h.f32(p.position.x);
            h.f32(p.position.z);
            h.f32(p.yaw_rad);
            h.f32(v.outcome(i).reward);
            h.word(u32::from(v.outcome(i).done));
            for q in v.env(i).people() {
                h.f32(q.position.x);
                h.f32(q.position.z);
            }
        }
    }
    h.value()
}

#[test]
fn a_seeded_500_step_episode_has_a_fixed_hash() {
    let got = golden_episode();
    println!("golden episode: {got:?}");
    assert_eq!(got, GOLDEN_EPISODE);
}

#[test]
fn vec_env_is_the_same_on_one_and_two_threads() {
    let set = episodes();
    let pool = |n| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .unwrap()
    };
    let one = pool(1).install(|| vec_run(&set));
    let two = pool(2).install(|| vec_run(&set));
    let one_episode = pool(1).install(golden_episode);
    let two_episode = pool(2).install(golden_episode);
    println!("vec hash: {one:#x} / {two:#x}");
    assert_eq!(one, two);
    assert_eq!(one_episode, two_episode);
    assert_eq!(one, GOLDEN_VEC);
}
