//! The sampling rules, re-checked episode by episode against the navmesh.

use episodes::{
    EpisodeRules, EpisodesError as Error, GeneratorConfig, check_episode, generate_scene_episodes,
    ratio_sample_rate, scene_seed,
};

use crate::{house, scratch, write_floor_obj};

#[test]
fn every_generated_episode_satisfies_the_rules() {
    let cfg = GeneratorConfig::default();
    for seed in [1u64, 2] {
        let scene = house(seed);
        let id = format!("procedural/house_{seed:04}.glb");
        let eps =
            generate_scene_episodes(&scene.navmesh, &id, 300, &cfg, scene_seed(0, &id)).unwrap();
        assert_eq!(eps.len(), 300);
        for (i, e) in eps.iter().enumerate() {
            assert_eq!(e.episode_id, i.to_string());
            assert_eq!(e.scene_id, id);
            assert_eq!(e.info.people.len(), 3);
            if let Err(v) = check_episode(&scene.navmesh, e, &cfg) {
                panic!("house {seed}: {v}");
            }
        }
        // habitat's thinning keeps few straight-line episodes: with acceptance 0.008-0.29 the
        // share under ratio 1.1 stays well below the unthinned share
        let low = eps
            .iter()
            .filter(|e| {
                let s = glam::Vec3::from_array(e.start_position);
                let g = e.goal_position().unwrap();
                e.info.geodesic_distance / s.distance(g) < 1.1
            })
            .count();
        assert!(
            low < eps.len() / 2,
            "house {seed}: {low} of {} under ratio 1.1",
            eps.len()
        );
        // random yaw, uniform in [0, 2π) as habitat: covers the circle
        let yaws: Vec<f32> = eps.iter().map(|e| e.start_pose().yaw_rad).collect();
        assert!(
            yaws.iter()
                .all(|&y| (0.0..std::f32::consts::TAU + 1e-5).contains(&y))
        );
        let quarters = |k: f32| {
            yaws.iter()
                .filter(|&&y| (y / std::f32::consts::FRAC_PI_2).floor() == k)
                .count()
        };
        for k in 0..4 {
            assert!(
                quarters(k as f32) > eps.len() / 8,
                "yaw quarter {k}: {}",
                quarters(k as f32)
            );
        }
    }
}

#[test]
fn check_episode_catches_broken_episodes() {
    let cfg = GeneratorConfig::default();
    let scene = house(3);
    let id = "procedural/house_0003.glb";
    let eps = generate_scene_episodes(&scene.navmesh, id, 5, &cfg, 7).unwrap();
    let mut bad = eps[0].clone();
    bad.info.geodesic_distance += 0.5;
    assert!(
        check_episode(&scene.navmesh, &bad, &cfg)
            .unwrap_err()
            .0
            .contains("geodesic")
    );
    let mut bad = eps[0].clone();
    bad.start_position[1] += 3.0;
    assert!(check_episode(&scene.navmesh, &bad, &cfg).is_err());
    let mut bad = eps[0].clone();
    bad.info.people[1].speed = 2.0;
    assert!(
        check_episode(&scene.navmesh, &bad, &cfg)
            .unwrap_err()
            .0
            .contains("speed")
    );
    let mut bad = eps[0].clone();
    bad.info.people[0].start = bad.start_position;
    assert!(check_episode(&scene.navmesh, &bad, &cfg).is_err());
    let mut bad = eps[0].clone();
    bad.goals[0].position = bad.start_position;
    assert!(check_episode(&scene.navmesh, &bad, &cfg).is_err());
}

#[test]
fn same_seed_same_episodes_other_seed_other_episodes() {
    let cfg = GeneratorConfig::default();
    let scene = house(4);
    let a = generate_scene_episodes(&scene.navmesh, "s", 40, &cfg, 11).unwrap();
    let b = generate_scene_episodes(&scene.navmesh, "s", 40, &cfg, 11).unwrap();
    let c = generate_scene_episodes(&scene.navmesh, "s", 40, &cfg, 12).unwrap();
    assert_eq!(a, b);
    assert_ne!(a, c);
    // a shorter run is a prefix of a longer one (one stream per scene)
    let d = generate_scene_episodes(&scene.navmesh, "s", 10, &cfg, 11).unwrap();
    assert_eq!(d[..], a[..10]);
}

#[test]
fn habitat_ratio_rule_and_seeds() {
    assert!((ratio_sample_rate(1.0) - 0.008).abs() < 1e-6);
    assert!((ratio_sample_rate(1.1) - 0.288).abs() < 1e-5);
    assert_ne!(scene_seed(0, "a"), scene_seed(0, "b"));
    assert_ne!(scene_seed(0, "a"), scene_seed(1, "a"));
    // stable across Rust versions and platforms (FNV-1a + splitmix64): a golden value
    assert_eq!(episodes::generate::fnv1a64("a"), 0xaf63_dc4c_8601_ec8c);
}

#[test]
fn a_scene_too_small_is_reported_by_name() {
    let dir = scratch("too-small");
    let path = dir.join("closet.obj");
    write_floor_obj(&path, 1.2, 1.2);
    let scene = scene::Scene::load(&path, &scene::SceneConfig::default()).unwrap();
    let err = generate_scene_episodes(
        &scene.navmesh,
        "tiny/closet.obj",
        5,
        &GeneratorConfig::default(),
        1,
    )
    .unwrap_err();
    assert!(matches!(err, Error::SceneTooSmall { .. }), "{err}");
    assert!(err.to_string().contains("tiny/closet.obj"), "{err}");
    // a floor wide enough for the island radius but too short for 1 m geodesics with ratio
    // rules still terminates (bounded goal tries) instead of spinning
    let cfg = GeneratorConfig {
        rules: EpisodeRules {
            min_geodesic_m: 25.0,
            max_failed_targets: 50,
            ..EpisodeRules::default()
        },
        ..GeneratorConfig::default()
    };
    let big = crate::house(5);
    let err = generate_scene_episodes(&big.navmesh, "procedural/house_0005.glb", 5, &cfg, 1);
    if let Err(e) = err {
        assert!(e.to_string().contains("house_0005"), "{e}");
    }
}

#[test]
fn invalid_rules_are_refused() {
    let scene = house(6);
    let cfg = GeneratorConfig {
        rules: EpisodeRules {
            min_geodesic_m: 5.0,
            max_geodesic_m: 2.0,
            ..EpisodeRules::default()
        },
        ..GeneratorConfig::default()
    };
    let err = generate_scene_episodes(&scene.navmesh, "s", 1, &cfg, 0).unwrap_err();
    assert!(matches!(err, Error::InvalidConfig(_)), "{err}");
}
