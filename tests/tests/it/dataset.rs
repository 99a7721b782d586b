//! The shipped dataset through the task: `episodes` loads the habitat `json.gz` test split,
//! every episode maps onto a valid `task::EpisodeSpec` of the navmesh built from its GLB, and
//! the oracle reaches the goal.
//!
//! The mapping uses `episodes::Episode`'s accessors, as `episodes` documents (it must not know
//! `task`); `trainer::load_dataset` does the same inline but drops invalid episodes silently,
//! so it is not what this test wants to check.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use scene::{Scene, SceneConfig};
use task::{Env, EpisodeSpec, Oracle, OracleConfig, TaskConfig, run_episode, validate_episode};

fn to_spec(e: &episodes::Episode) -> EpisodeSpec {
    EpisodeSpec {
        episode_id: e.episode_id.clone(),
        scene_id: e.scene_id.clone(),
        start: e.start_pose(),
        goal: e
            .goal_position()
            .unwrap_or_else(|| panic!("episode {} has no goal", e.episode_id)),
        geodesic_distance_m: e.geodesic_distance_m(),
        people: e.people_specs(),
    }
}

#[test]
fn the_shipped_test_split_is_valid_for_the_task_and_the_oracle_solves_it() {
    let root = Path::new(crate::DATASET_ROOT);
    let raw = episodes::load_split(root, "test").unwrap();
    assert_eq!(
        raw.len(),
        300,
        "data/README.md: 20 test houses x 15 episodes"
    );
    let specs: Vec<EpisodeSpec> = raw.iter().map(to_spec).collect();
    let mut scenes: BTreeMap<String, Arc<Scene>> = BTreeMap::new();
    for s in &specs {
        if !scenes.contains_key(&s.scene_id) {
            let path = episodes::resolve_scene_path(root, &s.scene_id);
            let scene = Scene::load(&path, &SceneConfig::default())
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            scenes.insert(s.scene_id.clone(), Arc::new(scene));
        }
    }
    assert_eq!(scenes.len(), 20);

    let cfg = TaskConfig::paper();
    for s in &specs {
        assert_eq!(s.people.len(), 3, "episode {}: 3 people", s.episode_id);
        let nav = &scenes[&s.scene_id].navmesh;
        let c = validate_episode(nav, s, &cfg)
            .unwrap_or_else(|e| panic!("{} / {}: {e}", s.scene_id, s.episode_id));
        // The stored ℓ is this navmesh's geodesic (the dataset was built from these GLBs).
        assert!(
            (c.geodesic_m - s.geodesic_distance_m).abs() <= 0.02 * s.geodesic_distance_m + 0.05,
            "{}: geodesic {} vs stored {}",
            s.episode_id,
            c.geodesic_m,
            s.geodesic_distance_m
        );
        for p in &s.people {
            assert!(nav.is_navigable(p.start) || nav.snap(p.start).is_some());
            assert!((0.45..=0.50).contains(&p.speed_mps), "paper speeds");
        }
    }

    // The oracle without people: the first episode of each scene.
    let mut firsts: Vec<&EpisodeSpec> = Vec::new();
    for s in &specs {
        if firsts.iter().all(|f| f.scene_id != s.scene_id) {
            firsts.push(s);
        }
    }
    assert_eq!(firsts.len(), 20);
    for s in firsts {
        let spec = EpisodeSpec {
            people: Vec::new(),
            ..s.clone()
        };
        let mut env = Env::new(cfg.clone(), scenes[&s.scene_id].clone(), spec).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let m = run_episode(
            &mut env,
            &mut Oracle::new(OracleConfig::default()),
            &mut rng,
        )
        .unwrap();
        assert!(
            m.success,
            "{} / {}: oracle failed: {m:?}",
            s.scene_id, s.episode_id
        );
        assert!(!m.human_collision && !m.timeout);
        assert!(m.distance_to_goal_m < cfg.success_distance_m);
        assert!(m.spl > 0.9, "{}: oracle spl {}", s.episode_id, m.spl);
        assert_eq!(m.psc, 1.0, "no people: every step complies");
        assert_eq!(m.min_person_distance_m, None);
    }
}

/// Issue 24: held-out splits large enough to tell settings apart. The shipped dataset has
/// 48 train houses × 30 episodes and 20 val / 20 test houses × 15 episodes (data/README.md),
/// no house in two splits, and goal distances spread over every bin the reports use
/// (geodesic ≤ 4, 4–8, 8–12, > 12 m), with the counts data/README.md documents.
#[test]
fn the_shipped_splits_are_large_disjoint_and_cover_every_distance_bin() {
    let root = Path::new(crate::DATASET_ROOT);
    let mut houses_of: BTreeMap<&str, std::collections::BTreeSet<String>> = BTreeMap::new();
    let expected = [
        ("train", 1440, 48, [125, 556, 511, 248]),
        ("val", 300, 20, [21, 102, 100, 77]),
        ("test", 300, 20, [22, 106, 109, 63]),
    ];
    for (split, episodes, houses, bins) in expected {
        let raw = episodes::load_split(root, split).unwrap();
        assert_eq!(raw.len(), episodes, "{split}: episodes");
        let scenes: std::collections::BTreeSet<String> =
            raw.iter().map(|e| e.scene_id.clone()).collect();
        assert_eq!(scenes.len(), houses, "{split}: houses");
        let mut got = [0usize; 4];
        for e in &raw {
            let d = e.geodesic_distance_m();
            assert!(d > 1.0 && d < 25.0, "{split} {}: {d} m", e.episode_id);
            let bin = match d {
                d if d <= 4.0 => 0,
                d if d <= 8.0 => 1,
                d if d <= 12.0 => 2,
                _ => 3,
            };
            got[bin] += 1;
        }
        assert_eq!(got, bins, "{split}: episodes per distance bin");
        houses_of.insert(split, scenes);
    }
    for (a, b) in [("train", "val"), ("train", "test"), ("val", "test")] {
        let shared: Vec<_> = houses_of[a].intersection(&houses_of[b]).collect();
        assert!(shared.is_empty(), "{a} and {b} share houses {shared:?}");
    }
}
