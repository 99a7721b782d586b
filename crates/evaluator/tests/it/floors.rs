//! `--all-floors`: the evaluator builds its navmeshes on every floor when asked, as the
//! trainer's `dataset.all_floors` does (docs/REAL_SCENES.md).

use crate::dataset;

#[test]
fn all_floors_reaches_the_scenes_navmeshes() {
    let task = task::TaskConfig::paper();
    let one = evaluator::load_episodes(&dataset(), None, false, "test", &task).unwrap();
    let all = evaluator::load_episodes(&dataset(), None, true, "test", &task).unwrap();
    assert_eq!(one.episodes.len(), all.episodes.len());
    let mut more_islands = 0;
    for (id, scene) in &all.scenes {
        assert!(scene.navmesh.config().all_floors, "scene {id}");
        assert!(!one.scenes[id].navmesh.config().all_floors, "scene {id}");
        // the procedural houses' furniture tops are islands of their own with every floor kept
        if scene.navmesh.island_count() > one.scenes[id].navmesh.island_count() {
            more_islands += 1;
        }
    }
    assert!(
        more_islands > 0,
        "no scene gained an island with every floor"
    );
}
