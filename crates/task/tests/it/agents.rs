//! Scripted agents on procedural episodes (the must-show numbers).

use std::sync::Arc;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use scene::HouseConfig;
use task::{
    Env, EpisodeMetrics, MetricsSummary, Oracle, OracleConfig, ProceduralConfig, RandomAgent,
    TaskConfig, procedural_episodes, run_episode,
};

fn run_all(
    set: &task::ProceduralEpisodes,
    cfg: &TaskConfig,
    agent: &mut dyn task::Agent,
) -> Vec<EpisodeMetrics> {
    let scene_of = |id: &str| set.scenes.iter().find(|s| s.name == id).unwrap().clone();
    set.episodes
        .iter()
        .enumerate()
        .map(|(i, e)| {
            let mut env =
                Env::new(cfg.clone(), Arc::clone(&scene_of(&e.scene_id)), e.clone()).unwrap();
            let mut rng = ChaCha8Rng::seed_from_u64(i as u64);
            run_episode(&mut env, agent, &mut rng).unwrap()
        })
        .collect()
}

#[test]
fn oracle_without_people_succeeds_with_high_spl() {
    let pcfg = ProceduralConfig {
        spawn: pedsim::SpawnConfig {
            num_people: 0,
            ..Default::default()
        },
        ..Default::default()
    };
    let set = procedural_episodes(2023, 200, &HouseConfig::default(), &pcfg).unwrap();
    assert_eq!(set.episodes.len(), 200);
    let m = run_all(
        &set,
        &TaskConfig::paper(),
        &mut Oracle::new(OracleConfig::default()),
    );
    let s = MetricsSummary::of(&m);
    println!("oracle, no people, 200 episodes: {s:?}");
    for e in m.iter().filter(|e| !e.success) {
        println!("  failed: {e:?}");
    }
    assert!(s.success >= 0.99, "success {}", s.success);
    assert!(s.spl >= 0.9, "spl {}", s.spl);
    assert!(s.stl > 0.5 && s.stl <= 1.0, "stl {}", s.stl);
    assert_eq!(s.human_collision, 0.0);
    assert!(
        m.iter()
            .all(|e| e.psc == 1.0 && e.min_person_distance_m.is_none())
    );
}

#[test]
fn with_people_the_oracle_collides_and_yielding_collides_less() {
    let set = procedural_episodes(
        2024,
        200,
        &HouseConfig::default(),
        &ProceduralConfig::default(),
    )
    .unwrap();
    assert!(set.episodes.iter().all(|e| e.people.len() == 3));
    let cfg = TaskConfig::paper();
    let blind = MetricsSummary::of(&run_all(
        &set,
        &cfg,
        &mut Oracle::new(OracleConfig::default()),
    ));
    let yielding = MetricsSummary::of(&run_all(
        &set,
        &cfg,
        &mut Oracle::yielding(OracleConfig::default()),
    ));
    let random = MetricsSummary::of(&run_all(&set, &cfg, &mut RandomAgent));
    println!("oracle, 3 people:       {blind:?}");
    println!("oracle_yield, 3 people: {yielding:?}");
    println!("random, 3 people:       {random:?}");
    assert!(
        blind.human_collision > 0.0,
        "the blind oracle should hit someone"
    );
    assert!(yielding.human_collision < blind.human_collision);
    assert!(random.success < 0.2);
}
