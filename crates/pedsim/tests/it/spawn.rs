//! Spawning rules (SPEC §3) on a procedural house.

use glam::Vec3;
use pedsim::{SpawnConfig, spawn_people};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use scene::{HouseConfig, Scene, SceneConfig};

use crate::dist_xz;

fn house() -> Scene {
    Scene::procedural(7, &HouseConfig::default(), &SceneConfig::default()).expect("house")
}

#[test]
fn spawned_people_follow_the_rules_and_replay_from_the_seed() {
    let scene = house();
    let nav = &scene.navmesh;
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let agent = nav.sample_navigable(&mut rng, true);
    for (cfg, lo, hi) in [
        (SpawnConfig::paper(), 0.45, 0.50),
        (SpawnConfig::reference(), 0.15, 0.25),
    ] {
        for seed in 0..20 {
            let mut r = ChaCha8Rng::seed_from_u64(seed);
            let people = spawn_people(nav, agent, &cfg, &mut r).unwrap();
            assert_eq!(people.len(), 3);
            for p in &people {
                assert!(p.speed_mps >= lo && p.speed_mps <= hi, "{}", p.speed_mps);
                assert!(dist_xz(p.start, agent) > 0.5);
                assert!((p.start.y - agent.y).abs() < 0.6 && (p.end.y - p.start.y).abs() < 0.6);
                assert_eq!(nav.island_of(p.start), nav.island_of(agent));
                assert!(nav.geodesic_distance(p.start, p.end).is_finite());
            }
            let mut r2 = ChaCha8Rng::seed_from_u64(seed);
            assert_eq!(people, spawn_people(nav, agent, &cfg, &mut r2).unwrap());
        }
    }
}

#[test]
fn most_routes_are_longer_than_three_metres() {
    // The threshold only shrinks after failed tries, so in a house most routes exceed 3 m.
    let scene = house();
    let nav = &scene.navmesh;
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let agent = nav.sample_navigable(&mut rng, true);
    let mut long = 0;
    let mut total = 0;
    for _ in 0..30 {
        for p in spawn_people(nav, agent, &SpawnConfig::paper(), &mut rng).unwrap() {
            total += 1;
            long += usize::from(nav.geodesic_distance(p.start, p.end) > 3.0);
        }
    }
    assert!(long * 10 >= total * 9, "{long} of {total} routes > 3 m");
}

#[test]
fn zero_people_and_bad_configs() {
    let scene = house();
    let nav = &scene.navmesh;
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let agent = Vec3::ZERO;
    let none = SpawnConfig {
        num_people: 0,
        ..SpawnConfig::paper()
    };
    assert!(
        spawn_people(nav, agent, &none, &mut rng)
            .unwrap()
            .is_empty()
    );
    let bad = SpawnConfig {
        shrink: 1.5,
        ..SpawnConfig::paper()
    };
    assert!(spawn_people(nav, agent, &bad, &mut rng).is_err());
}
