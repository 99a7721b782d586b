//! Bad input episodes are rejected with errors naming the episode.

use glam::Vec3;
use task::{Env, EpisodeList, PersonSpec, TaskConfig, TaskError};

use scene::SceneConfig;

use crate::{FACING_PLUS_X, corridor, episode, floor_scene, floor_scene_with};

#[test]
fn a_start_off_the_navmesh_is_rejected_naming_the_episode() {
    let ep = episode(
        "ep-off",
        Vec3::new(30.0, 0.0, 30.0),
        0.0,
        Vec3::new(5.0, 0.0, 1.0),
        vec![],
    );
    let err = Env::new(TaskConfig::paper(), corridor(), ep).unwrap_err();
    assert!(matches!(err, TaskError::StartOffNavmesh { .. }), "{err}");
    let msg = err.to_string();
    assert!(
        msg.contains("ep-off") && msg.contains("off the navmesh"),
        "{msg}"
    );
}

#[test]
fn a_start_a_hair_off_the_navmesh_is_snapped() {
    // 5 cm outside the eroded corridor edge (z = 0.18).
    let ep = episode(
        "near",
        Vec3::new(5.0, 0.0, 0.13),
        0.0,
        Vec3::new(8.0, 0.0, 1.0),
        vec![],
    );
    let env = Env::new(TaskConfig::paper(), corridor(), ep).unwrap();
    assert!(env.scene().navmesh.is_navigable(env.pose().position));
}

#[test]
fn an_unreachable_goal_is_rejected_naming_the_episode() {
    // Two rooms 2 m apart, both kept: two islands.
    let mut cfg = SceneConfig::default();
    cfg.navmesh.keep_all_floor_islands = true;
    let scene = floor_scene_with(&[(0.0, 0.0, 4.0, 4.0), (6.0, 0.0, 10.0, 4.0)], &cfg);
    assert!(scene.navmesh.island_count() >= 2);
    let ep = episode(
        "ep-far",
        Vec3::new(2.0, 0.0, 2.0),
        0.0,
        Vec3::new(8.0, 0.0, 2.0),
        vec![],
    );
    let err = Env::new(TaskConfig::paper(), scene, ep).unwrap_err();
    assert!(matches!(err, TaskError::GoalUnreachable { .. }), "{err}");
    assert!(err.to_string().contains("ep-far") && err.to_string().contains("unreachable"));
    // With only the floor island kept, the goal lies off the navmesh: unreachable as well
    // (snapping it 1.8 m onto the floor would make "success" 1.8 m from the goal).
    let scene = floor_scene(&[(0.0, 0.0, 4.0, 4.0), (6.0, 0.0, 10.0, 4.0)]);
    let ep = episode(
        "ep-off-goal",
        Vec3::new(2.0, 0.0, 2.0),
        0.0,
        Vec3::new(8.0, 0.0, 2.0),
        vec![],
    );
    let err = Env::new(TaskConfig::paper(), scene, ep).unwrap_err();
    assert!(matches!(err, TaskError::GoalUnreachable { .. }), "{err}");
}

#[test]
fn malformed_numbers_and_people_are_rejected() {
    let ok = || {
        episode(
            "x",
            Vec3::new(2.0, 0.0, 1.0),
            FACING_PLUS_X,
            Vec3::new(8.0, 0.0, 1.0),
            vec![],
        )
    };
    let mut e = ok();
    e.goal.x = f32::NAN;
    assert!(matches!(
        Env::new(TaskConfig::paper(), corridor(), e),
        Err(TaskError::BadEpisode { .. })
    ));
    let mut e = ok();
    e.geodesic_distance_m = -1.0;
    assert!(Env::new(TaskConfig::paper(), corridor(), e).is_err());
    let mut e = ok();
    e.people.push(PersonSpec {
        start: Vec3::new(3.0, 0.0, 1.0),
        end: Vec3::new(6.0, 0.0, 1.0),
        speed_mps: 0.0,
    });
    let err = Env::new(TaskConfig::paper(), corridor(), e).unwrap_err();
    assert!(
        err.to_string().contains("episode x") && err.to_string().contains("speed"),
        "{err}"
    );
}

#[test]
fn an_episode_list_rejects_its_first_bad_episode_and_unknown_scenes() {
    let scene = corridor();
    let good = episode(
        "good",
        Vec3::new(2.0, 0.0, 1.0),
        0.0,
        Vec3::new(8.0, 0.0, 1.0),
        vec![],
    );
    let bad = episode(
        "bad",
        Vec3::new(-40.0, 0.0, 1.0),
        0.0,
        Vec3::new(8.0, 0.0, 1.0),
        vec![],
    );
    let scenes = || [("test".to_string(), scene.clone())];
    let err =
        EpisodeList::new(scenes(), vec![good.clone(), bad], &TaskConfig::paper()).unwrap_err();
    assert!(err.to_string().contains("bad"), "{err}");
    let mut other = good.clone();
    other.scene_id = "nowhere".into();
    let err = EpisodeList::new(scenes(), vec![other], &TaskConfig::paper()).unwrap_err();
    assert!(err.to_string().contains("nowhere"), "{err}");
    assert!(EpisodeList::new(scenes(), vec![good], &TaskConfig::paper()).is_ok());
}

#[test]
fn bad_configs_are_rejected() {
    let ep = episode(
        "c",
        Vec3::new(2.0, 0.0, 1.0),
        0.0,
        Vec3::new(8.0, 0.0, 1.0),
        vec![],
    );
    let cfg = TaskConfig {
        dt_s: 0.0,
        ..TaskConfig::paper()
    };
    assert!(matches!(
        Env::new(cfg, corridor(), ep.clone()),
        Err(TaskError::Config(_))
    ));
    assert!(TaskConfig::preset("paper").is_ok() && TaskConfig::preset("reference").is_ok());
    assert!(
        TaskConfig::preset("nope")
            .unwrap_err()
            .to_string()
            .contains("nope")
    );
    let r = TaskConfig::reference();
    assert!(r.spawn.speed_max_mps <= 0.25 && TaskConfig::default() == TaskConfig::paper());
}
