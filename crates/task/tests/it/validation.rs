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
    assert!(
        TaskConfig::preset("nope")
            .unwrap_err()
            .to_string()
            .contains("nope")
    );
}

/// Each preset name gives its own rules, written out here from the sources (paper text; the
/// authors' `hm3d.yaml`, `social_nav.py` and habitat-lab 0.1.7's `VelocityAction` default), not
/// read back from the constructors: a name mapped to the wrong preset, or a reference field
/// left at the paper's value, fails.
#[test]
fn presets_by_name_carry_the_rules_of_their_source() {
    // (continuous collision, success beats collision, resample at reset, min lin vel,
    //  people speed range, geodesic risk)
    let rules = |c: &TaskConfig| {
        (
            c.continuous_collision,
            c.success_beats_collision,
            c.resample_people_at_reset,
            c.min_lin_vel_mps,
            (c.spawn.speed_min_mps, c.spawn.speed_max_mps),
            c.proximity.needs_geodesic(),
        )
    };
    let paper = TaskConfig::preset("paper").unwrap();
    let reference = TaskConfig::preset("reference").unwrap();
    assert_eq!(
        rules(&paper),
        (true, false, false, -0.25, (0.45, 0.5), false)
    );
    assert_eq!(
        rules(&reference),
        (false, true, true, 0.0, (0.15, 0.25), true)
    );
    // what both share (SPEC §1): v_max, w_max, dt, success radius, collision radius, timeout
    for c in [&paper, &reference] {
        assert_eq!(
            (
                c.max_lin_vel_mps,
                c.max_ang_vel_deg_s,
                c.dt_s,
                c.success_distance_m,
                c.human_collision_distance_m,
                c.max_steps
            ),
            (0.25, 10.0, 1.0, 0.2, 0.3, 500)
        );
    }
    assert_eq!(TaskConfig::default(), paper);
}

/// Issue 16 part 6: every field of the task config is checked for range and finiteness, and
/// the message starts with the field's path (`--set task.reward.success_reward=nan` names it).
#[test]
fn every_task_config_field_is_checked_for_range_and_finiteness() {
    type Change = fn(&mut TaskConfig, f32);
    let fields: [(&str, Change); 31] = [
        ("agent_radius_m", |c, v| c.agent_radius_m = v),
        ("agent_height_m", |c, v| c.agent_height_m = v),
        ("max_lin_vel_mps", |c, v| c.max_lin_vel_mps = v),
        ("min_lin_vel_mps", |c, v| c.min_lin_vel_mps = v),
        ("max_ang_vel_deg_s", |c, v| c.max_ang_vel_deg_s = v),
        ("dt_s", |c, v| c.dt_s = v),
        ("success_distance_m", |c, v| c.success_distance_m = v),
        ("human_collision_distance_m", |c, v| {
            c.human_collision_distance_m = v;
        }),
        ("hit_eps_m", |c, v| c.hit_eps_m = v),
        ("start_snap_tolerance_m", |c, v| {
            c.start_snap_tolerance_m = v
        }),
        ("psc_distance_m", |c, v| c.psc_distance_m = v),
        ("reward.slack_penalty", |c, v| c.reward.slack_penalty = v),
        ("reward.hit_navmesh_penalty", |c, v| {
            c.reward.hit_navmesh_penalty = v;
        }),
        ("reward.backwards_penalty", |c, v| {
            c.reward.backwards_penalty = v
        }),
        ("reward.success_reward", |c, v| c.reward.success_reward = v),
        ("reward.human_collision_penalty", |c, v| {
            c.reward.human_collision_penalty = v;
        }),
        ("reward.risk_penalty", |c, v| c.reward.risk_penalty = v),
        ("people.turn_speed_deg_s", |c, v| {
            c.people.turn_speed_deg_s = v
        }),
        ("people.person_radius_m", |c, v| {
            c.people.person_radius_m = v
        }),
        ("people.orca.time_horizon_s", |c, v| {
            c.people.orca.time_horizon_s = v;
        }),
        ("people.orca.arrive_radius_m", |c, v| {
            c.people.orca.arrive_radius_m = v;
        }),
        ("people.orca.pass_right_bias_deg", |c, v| {
            c.people.orca.pass_right_bias_deg = v;
        }),
        ("spawn.speed_min_mps", |c, v| c.spawn.speed_min_mps = v),
        ("spawn.speed_max_mps", |c, v| c.spawn.speed_max_mps = v),
        ("spawn.shrink", |c, v| c.spawn.shrink = v),
        ("spawn.max_dy_m", |c, v| c.spawn.max_dy_m = v),
        ("proximity.risk_radius_m", |c, v| {
            c.proximity.risk_radius_m = v
        }),
        ("proximity.compass_radius_m", |c, v| {
            c.proximity.compass_radius_m = v;
        }),
        ("visibility.hfov_deg", |c, v| c.visibility.hfov_deg = v),
        ("visibility.height_m", |c, v| c.visibility.height_m = v),
        ("visibility.max_range_m", |c, v| {
            c.visibility.max_range_m = v
        }),
    ];
    assert!(TaskConfig::paper().validate().is_ok());
    assert!(TaskConfig::reference().validate().is_ok());
    for (name, set) in fields {
        for v in [f32::NAN, f32::INFINITY] {
            let mut c = TaskConfig::paper();
            set(&mut c, v);
            let err = c.validate().expect_err(name).to_string();
            assert!(
                err.contains(&format!("{name} =")) || err.starts_with("invalid task config: "),
                "{name} = {v}: {err}"
            );
            assert!(err.contains(name), "{name} = {v}: {err}");
        }
    }
    // ranges, not only finiteness
    let mut c = TaskConfig::paper();
    c.reward.success_reward = -1.0;
    assert!(
        c.validate()
            .unwrap_err()
            .to_string()
            .contains("reward.success_reward")
    );
    let mut c = TaskConfig::paper();
    c.spawn.speed_min_mps = -0.1;
    assert!(
        c.validate()
            .unwrap_err()
            .to_string()
            .contains("spawn.speed_min_mps")
    );
    let mut c = TaskConfig::paper();
    c.spawn.shrink = 1.5;
    assert!(
        c.validate()
            .unwrap_err()
            .to_string()
            .contains("spawn.shrink")
    );
}

/// Issue 16 part 6: a person starting (or ending) off the navmesh was accepted.
#[test]
fn people_off_the_navmesh_are_rejected_naming_the_episode_and_person() {
    let with = |start: Vec3, end: Vec3| {
        episode(
            "walker",
            Vec3::new(2.0, 0.0, 1.0),
            FACING_PLUS_X,
            Vec3::new(8.0, 0.0, 1.0),
            vec![PersonSpec {
                start,
                end,
                speed_mps: 0.45,
            }],
        )
    };
    let on = Vec3::new(6.0, 0.0, 1.0);
    let off = Vec3::new(30.0, 0.0, 30.0);
    let scene = corridor();
    let nav = &scene.navmesh;
    let cfg = TaskConfig::paper();
    assert!(task::validate_episode(nav, &with(on, Vec3::new(4.0, 0.0, 1.0)), &cfg).is_ok());
    for (e, what) in [
        (with(off, on), "person 0 start"),
        (with(on, off), "person 0 end"),
    ] {
        let err = task::validate_episode(nav, &e, &cfg)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("episode walker") && err.contains(what) && err.contains("off the navmesh"),
            "{err}"
        );
    }
}
