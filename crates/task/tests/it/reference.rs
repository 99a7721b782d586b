//! The `reference` preset plays the authors' rules (issue 18): the human collision tested at the
//! end of the step, success winning a same-step collision, people resampled at every reset.
//! Each test runs the same situation under both presets and checks the outcome each rule gives.

use glam::Vec3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use task::{Env, PersonSpec, TaskConfig};

use crate::{FACING_PLUS_X, corridor, episode};

/// Agent walking +x at 0.25 m/s, a person walking −x at 0.5 m/s on the same line: their centres
/// are 0.375 m apart at the end of step 10 and −0.375 m at the end of step 11, so only a check
/// inside step 11 sees them closer than 0.3 m.
fn crossing() -> task::EpisodeSpec {
    episode(
        "cross",
        Vec3::new(1.0, 0.0, 1.0),
        FACING_PLUS_X,
        Vec3::new(11.0, 0.0, 1.0),
        vec![PersonSpec {
            start: Vec3::new(8.875, 0.0, 1.0),
            end: Vec3::new(0.5, 0.0, 1.0),
            speed_mps: 0.5,
        }],
    )
}

/// One forward step reaches the goal (5.0 → 5.25, 0.10 m from a goal at 5.35) and ends 0.20 m
/// from a person who barely moves (0.01 m/s): success and collision on the same step.
fn success_into_a_person() -> task::EpisodeSpec {
    episode(
        "both",
        Vec3::new(5.0, 0.0, 1.0),
        FACING_PLUS_X,
        Vec3::new(5.35, 0.0, 1.0),
        vec![PersonSpec {
            start: Vec3::new(5.45, 0.0, 1.0),
            end: Vec3::new(10.0, 0.0, 1.0),
            speed_mps: 0.01,
        }],
    )
}

/// Steps forward until the episode ends; returns `(steps, success, human_collision)`.
fn play(cfg: TaskConfig, spec: task::EpisodeSpec, max: u32) -> (u32, bool, bool) {
    let mut env = Env::new(cfg, corridor(), spec).unwrap();
    for _ in 0..max {
        if env.step([1.0, 0.0]).unwrap().done {
            break;
        }
    }
    let m = env.metrics();
    (m.steps, m.success, m.human_collision)
}

#[test]
fn reference_tests_the_human_collision_at_the_end_of_the_step() {
    // paper: the crossing inside step 11 ends the episode
    assert_eq!(play(TaskConfig::paper(), crossing(), 15), (11, false, true));
    // reference: both ends of step 11 are 0.375 m apart, so the walk goes on past the person
    assert_eq!(
        play(TaskConfig::reference(), crossing(), 15),
        (15, false, false)
    );
}

#[test]
fn reference_lets_success_win_a_same_step_collision() {
    assert_eq!(
        play(TaskConfig::paper(), success_into_a_person(), 3),
        (1, false, true)
    );
    assert_eq!(
        play(TaskConfig::reference(), success_into_a_person(), 3),
        (1, true, false)
    );
    // the rule alone (continuous check kept): still a success
    let cfg = TaskConfig {
        success_beats_collision: true,
        ..TaskConfig::paper()
    };
    let mut env = Env::new(cfg, corridor(), success_into_a_person()).unwrap();
    let out = env.step([1.0, 0.0]).unwrap();
    assert!(out.done && out.info.success && !out.info.human_collision);
    assert!((out.info.min_person_distance_m - 0.2).abs() < 0.02);
    assert!(env.metrics().spl > 0.99);
}

#[test]
fn reference_resamples_people_at_every_reset_and_paper_keeps_the_stored_ones() {
    let scene = corridor();
    let spec = crossing();
    let paper = TaskConfig::paper();
    let reference = TaskConfig::reference();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    assert_eq!(
        paper
            .people_for_episode(&scene.navmesh, &spec, &mut rng)
            .unwrap(),
        spec.people
    );
    let draw = |seed: u64| {
        reference
            .people_for_episode(&scene.navmesh, &spec, &mut ChaCha8Rng::seed_from_u64(seed))
            .unwrap()
    };
    let (a, a_again, b) = (draw(1), draw(1), draw(2));
    assert_eq!(a, a_again, "same stream, same crowd");
    assert_ne!(a, b, "a new reset draws a new crowd");
    assert_ne!(a, spec.people);
    assert_eq!(a.len(), reference.spawn.num_people);
    for p in a.iter().chain(&b) {
        // the reference's speeds, and the spawn rule's 0.5 m from the agent start
        assert!((0.15..0.25).contains(&p.speed_mps), "{p:?}");
        assert!(p.start.distance(spec.start.position) > 0.5, "{p:?}");
    }
    // an episode with resampled people plays
    let mut env = Env::new(reference, scene, task::EpisodeSpec { people: a, ..spec }).unwrap();
    assert!(!env.step([1.0, 0.0]).unwrap().done);
}

#[test]
fn reference_drives_forward_only_at_habitats_velocity_range() {
    let r = TaskConfig::reference();
    assert_eq!(r.linear_velocity(-1.0), 0.0);
    assert_eq!(r.linear_velocity(0.0), 0.125);
    assert_eq!(r.linear_velocity(1.0), 0.25);
    assert_eq!(TaskConfig::paper().linear_velocity(-1.0), -0.25);
}
