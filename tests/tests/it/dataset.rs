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
    assert_eq!(raw.len(), 30, "data/README.md: 3 test houses x 10 episodes");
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
    assert_eq!(scenes.len(), 3);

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
    assert_eq!(firsts.len(), 3);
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
