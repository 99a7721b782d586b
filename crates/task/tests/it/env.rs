//! Kinematics, sliding, reward terms and termination on crafted situations.

use glam::Vec3;
use task::{Env, PersonSpec, TaskConfig, closest_approach};

use crate::{FACING_PLUS_X, corridor, dist_xz, episode};

const EPS: f32 = 1e-4;

fn open_env(start: Vec3, yaw: f32, goal: Vec3) -> Env {
    Env::new(
        TaskConfig::paper(),
        corridor(),
        episode("e", start, yaw, goal, vec![]),
    )
    .unwrap()
}

/// `-(d_t - d_{t-1}) - 0.002 - 0.02·hit - 0.02·back + 10·success`.
fn expected_reward(d_prev: f32, d: f32, hit: bool, back: bool, success: bool) -> f32 {
    -(d - d_prev) - 0.002 - 0.02 * f32::from(u8::from(hit)) - 0.02 * f32::from(u8::from(back))
        + 10.0 * f32::from(u8::from(success))
}

#[test]
fn forward_step_moves_v_max_and_earns_the_progress() {
    let mut env = open_env(
        Vec3::new(2.0, 0.0, 1.0),
        FACING_PLUS_X,
        Vec3::new(10.0, 0.0, 1.0),
    );
    let d0 = env.distance_to_goal_m();
    let out = env.step([1.0, 0.0]).unwrap();
    assert!(
        (env.pose().position.x - 2.25).abs() < EPS,
        "{}",
        env.pose().position
    );
    assert!(!out.info.hit_navmesh && !out.info.moving_backwards && !out.done);
    let d1 = out.info.distance_to_goal_m;
    assert!((d0 - d1 - 0.25).abs() < 1e-3);
    assert!((out.reward - expected_reward(d0, d1, false, false, false)).abs() < 1e-6);
    assert!((out.reward - (0.25 - 0.002)).abs() < 1e-3);
}

#[test]
fn moving_backwards_is_penalised() {
    let mut env = open_env(
        Vec3::new(5.0, 0.0, 1.0),
        FACING_PLUS_X,
        Vec3::new(10.0, 0.0, 1.0),
    );
    let d0 = env.distance_to_goal_m();
    let out = env.step([-1.0, 0.0]).unwrap();
    assert!(out.info.moving_backwards && !out.info.hit_navmesh);
    assert!((env.pose().position.x - 4.75).abs() < EPS);
    let d1 = out.info.distance_to_goal_m;
    assert!((out.reward - expected_reward(d0, d1, false, true, false)).abs() < 1e-6);
    assert!(
        (out.reward - (-0.25 - 0.022)).abs() < 1e-3,
        "{}",
        out.reward
    );
}

#[test]
fn walking_into_a_wall_is_cut_short_and_penalised() {
    // Facing -x, 0.1 m from the eroded end of the corridor (x = 0.18).
    let start = Vec3::new(0.3, 0.0, 1.0);
    let mut env = open_env(start, -FACING_PLUS_X, Vec3::new(10.0, 0.0, 1.0));
    let d0 = env.distance_to_goal_m();
    let out = env.step([1.0, 0.0]).unwrap();
    assert!(out.info.hit_navmesh);
    let moved = dist_xz(env.pose().position, start);
    assert!(moved < 0.2 && moved > 0.05, "moved {moved}");
    assert!(
        (out.reward - expected_reward(d0, out.info.distance_to_goal_m, true, false, false)).abs()
            < 1e-6
    );
    // Again: nothing left to move, still a hit.
    let out = env.step([1.0, 0.0]).unwrap();
    assert!(out.info.hit_navmesh);
    assert_eq!(env.metrics().hit_navmesh_steps, 2);
}

#[test]
fn a_diagonal_move_into_a_wall_slides_along_it() {
    // Facing 45° between +x and -z (toward the wall z = 0.18), 0.05 m from it.
    let start = Vec3::new(5.0, 0.0, 0.23);
    let yaw = FACING_PLUS_X + std::f32::consts::FRAC_PI_4;
    let mut env = open_env(start, yaw, Vec3::new(10.0, 0.0, 1.0));
    let out = env.step([1.0, 0.0]).unwrap();
    let p = env.pose().position;
    assert!(out.info.hit_navmesh);
    assert!(p.x - start.x > 0.15, "slid along x: {p}");
    assert!(p.z >= 0.17, "stayed on the floor: {p}");
    assert!(env.scene().navmesh.is_navigable(p));
}

#[test]
fn turning_is_clockwise_for_positive_actions() {
    let mut env = open_env(Vec3::new(5.0, 0.0, 1.0), 0.0, Vec3::new(10.0, 0.0, 1.0));
    for _ in 0..9 {
        let out = env.step([0.0, 1.0]).unwrap();
        assert!(!out.info.hit_navmesh);
    }
    // 90° clockwise from facing -z is facing +x.
    assert!(
        (env.pose().yaw_rad - FACING_PLUS_X).abs() < 1e-4,
        "{}",
        env.pose().yaw_rad
    );
    assert!(dist_xz(env.pose().position, Vec3::new(5.0, 0.0, 1.0)) < 1e-6);
    // A pure turn earns only the slack penalty.
    assert!((env.last_outcome().reward + 0.002).abs() < 1e-6);
}

#[test]
fn actions_are_clipped_and_counted() {
    let mut env = open_env(
        Vec3::new(2.0, 0.0, 1.0),
        FACING_PLUS_X,
        Vec3::new(10.0, 0.0, 1.0),
    );
    let out = env.step([3.0, f32::NAN]).unwrap();
    assert!(out.info.action_clipped);
    assert!((env.pose().position.x - 2.25).abs() < EPS);
    assert_eq!(env.observation().prev_action, [1.0, 0.0]);
    env.step([0.5, -0.5]).unwrap();
    env.step([-7.0, 0.0]).unwrap();
    assert_eq!(env.metrics().clipped_actions, 2);
}

#[test]
fn the_success_step_pays_the_bonus_and_ends_the_episode() {
    let start = Vec3::new(5.0, 0.0, 1.0);
    let mut env = open_env(start, FACING_PLUS_X, Vec3::new(5.35, 0.0, 1.0));
    let d0 = env.distance_to_goal_m();
    assert!(!env.is_done());
    let out = env.step([1.0, 0.0]).unwrap();
    assert!(out.done && out.info.success && !out.info.timeout);
    assert!(
        (out.reward - expected_reward(d0, out.info.distance_to_goal_m, false, false, true)).abs()
            < 1e-5
    );
    assert!(out.reward > 10.0);
    let m = env.metrics();
    assert!(m.success && m.steps == 1);
    assert!(
        (m.spl - 1.0).abs() < 1e-3,
        "ℓ = p = 0.35 - goal radius … spl {}",
        m.spl
    );
    assert!(
        env.step([1.0, 0.0]).is_err(),
        "stepping a finished episode is an error"
    );
}

#[test]
fn observation_is_the_goal_in_polar_agent_coordinates() {
    // Facing +x, the goal 3 m straight ahead.
    let env = open_env(
        Vec3::new(2.0, 0.0, 1.0),
        FACING_PLUS_X,
        Vec3::new(5.0, 0.0, 1.0),
    );
    let [rho, phi] = env.observation().goal_polar;
    assert!((rho - 3.0).abs() < 1e-3 && phi.abs() < 1e-3, "{rho} {phi}");
    let env = open_env(Vec3::new(5.0, 0.0, 1.5), 0.0, Vec3::new(4.0, 0.0, 1.5));
    // Facing -z; goal at -x = to the left (counter-clockwise): phi = +90°.
    let o = env.observation();
    assert!(
        (o.goal_polar[1] - std::f32::consts::FRAC_PI_2).abs() < 1e-3,
        "{:?}",
        o.goal_polar
    );
    assert!((o.goal_input[0] - 1.0).abs() < 1e-3);
    assert!(o.goal_input[1].abs() < 1e-3 && (o.goal_input[2] - 1.0).abs() < 1e-3);
    assert_eq!(o.prev_action, [0.0, 0.0]);
    assert_eq!(o.proximity.compass.len(), 8);
    assert_eq!(o.proximity.risk, 0.0);
}

#[test]
fn the_episode_times_out_after_max_steps() {
    let cfg = TaskConfig {
        max_steps: 5,
        ..TaskConfig::paper()
    };
    let ep = episode(
        "t",
        Vec3::new(2.0, 0.0, 1.0),
        0.0,
        Vec3::new(10.0, 0.0, 1.0),
        vec![],
    );
    let mut env = Env::new(cfg, corridor(), ep).unwrap();
    for k in 1..=5 {
        let out = env.step([0.0, 0.0]).unwrap();
        assert_eq!(out.done, k == 5);
        assert_eq!(out.info.timeout, k == 5);
    }
    let m = env.metrics();
    assert!(m.timeout && !m.success && m.spl == 0.0 && m.stl == 0.0);
}

/// Agent walking +x at 0.25 m/s, a person walking -x at 0.5 m/s on the same line, placed so
/// that their centres are 0.375 m apart at the end of step 10 and −0.375 m at the end of step
/// 11: both step ends are clear of 0.3 m, the crossing in between is not.
fn crossing_episode() -> task::EpisodeSpec {
    let person = PersonSpec {
        start: Vec3::new(8.875, 0.0, 1.0),
        end: Vec3::new(0.5, 0.0, 1.0),
        speed_mps: 0.5,
    };
    episode(
        "cross",
        Vec3::new(1.0, 0.0, 1.0),
        FACING_PLUS_X,
        Vec3::new(11.0, 0.0, 1.0),
        vec![person],
    )
}

#[test]
fn a_human_collision_inside_a_step_ends_the_episode() {
    let mut env = Env::new(TaskConfig::paper(), corridor(), crossing_episode()).unwrap();
    for k in 1..=11 {
        let out = env.step([1.0, 0.0]).unwrap();
        if k < 11 {
            assert!(!out.done, "step {k}");
        } else {
            assert!(out.done && out.info.human_collision && !out.info.success);
            assert!(
                out.info.min_person_distance_m < 0.05,
                "{}",
                out.info.min_person_distance_m
            );
            // Neither end of the step is within 0.3 m.
            assert!(dist_xz(env.pose().position, env.people()[0].position) > 0.3);
        }
    }
    let m = env.metrics();
    assert!(m.human_collision && !m.success && m.steps == 11);
    assert!(m.min_person_distance_m.unwrap() < 0.05);
    assert!(m.psc < 1.0);
}

#[test]
fn end_of_step_checking_misses_that_collision() {
    let cfg = TaskConfig {
        continuous_collision: false,
        ..TaskConfig::paper()
    };
    let mut env = Env::new(cfg, corridor(), crossing_episode()).unwrap();
    for _ in 0..15 {
        let out = env.step([1.0, 0.0]).unwrap();
        assert!(!out.info.human_collision);
    }
}

#[test]
fn closest_approach_solves_the_quadratic() {
    let z = Vec3::ZERO;
    // Crossing paths: agent (0,0)→(1,0), person (0.5,-0.5)→(0.5,0.5): meet at t = 0.5.
    let d = closest_approach(
        z,
        Vec3::X,
        Vec3::new(0.5, 0.0, -0.5),
        Vec3::new(0.5, 0.0, 0.5),
    );
    assert!(d < 1e-6);
    // Parallel, 1 m apart: distance 1 throughout.
    let d = closest_approach(z, Vec3::X, Vec3::Z, Vec3::Z + Vec3::X);
    assert!((d - 1.0).abs() < 1e-6);
    // Approaching but not reaching within the step: the end distance.
    let d = closest_approach(z, z, Vec3::new(3.0, 0.0, 0.0), Vec3::new(2.0, 0.0, 0.0));
    assert!((d - 2.0).abs() < 1e-6);
}

#[test]
fn people_move_with_the_episode_and_feed_the_proximity_targets() {
    let mut env = Env::new(TaskConfig::paper(), corridor(), crossing_episode()).unwrap();
    let r0 = env.observation().proximity.risk;
    for _ in 0..12 {
        env.step([0.0, 0.0]).unwrap();
    }
    let o = env.observation();
    let d = dist_xz(env.pose().position, env.people()[0].position);
    assert!((o.proximity.risk - (1.0 - d / 3.0).clamp(0.0, 1.0)).abs() < 1e-5);
    assert!(o.proximity.risk > r0);
    // The person is straight ahead: compass sector 0.
    assert!(o.proximity.compass[0] > 0.0 && o.proximity.compass[1..].iter().all(|v| *v == 0.0));
}

#[test]
fn reset_replays_the_episode_exactly() {
    let mut env = Env::new(TaskConfig::paper(), corridor(), crossing_episode()).unwrap();
    let run = |env: &mut Env| {
        for k in 0..20 {
            if env.is_done() {
                break;
            }
            env.step([0.5, if k % 3 == 0 { 0.3 } else { -0.2 }])
                .unwrap();
        }
        (env.steps(), env.trajectory_hash())
    };
    let a = run(&mut env);
    env.reset();
    assert_eq!(env.steps(), 0);
    let b = run(&mut env);
    assert_eq!(a, b);
}

/// The per-step goal distance (the goal field) is polyanya's geodesic from the new pose, on
/// procedural houses with random actions (turns, walls, backwards).
#[test]
fn step_goal_distance_matches_the_polyanya_geodesic() {
    use rand::{Rng, SeedableRng};
    let set = task::procedural_episodes(
        5,
        6,
        &scene::HouseConfig::default(),
        &task::ProceduralConfig::default(),
    )
    .unwrap();
    let cfg = TaskConfig {
        human_collision_distance_m: 0.0,
        ..TaskConfig::paper()
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let mut checked = 0;
    for e in &set.episodes {
        let scene = set.scenes.iter().find(|s| s.name == e.scene_id).unwrap();
        let mut env = Env::new(cfg.clone(), scene.clone(), e.clone()).unwrap();
        let reference = |env: &Env| {
            scene
                .navmesh
                .geodesic_distance(env.pose().position, env.goal())
        };
        assert!((env.distance_to_goal_m() - reference(&env)).abs() < 1e-3);
        for _ in 0..150 {
            if env.is_done() {
                break;
            }
            let a = [rng.random_range(-0.3..1.0), rng.random_range(-1.0..1.0)];
            let d = env.step(a).unwrap().info.distance_to_goal_m;
            let want = reference(&env);
            assert!(
                (d - want).abs() <= 1e-3 + 1e-3 * want,
                "{}: field {d} vs polyanya {want} at {}",
                e.episode_id,
                env.pose().position
            );
            checked += 1;
        }
    }
    assert!(checked > 300);
}

/// ℓ = 2 m; the agent backs 0.5 m away, then drives 2.5 m forward onto the goal: p = 3 m, so
/// SPL = ℓ / max(p, ℓ) = 2/3 (success, but not by the shortest path).
#[test]
fn spl_of_a_detour_is_ell_over_the_path() {
    let mut env = open_env(
        Vec3::new(2.0, 0.0, 1.0),
        FACING_PLUS_X,
        Vec3::new(4.0, 0.0, 1.0),
    );
    for _ in 0..2 {
        assert!(!env.step([-1.0, 0.0]).unwrap().done);
    }
    let mut steps = 2;
    while !env.step([1.0, 0.0]).unwrap().done {
        steps += 1;
        assert!(steps < 20, "never arrived");
    }
    let m = env.metrics();
    assert!(m.success && m.steps == 12, "{m:?}");
    // the path length is 3D (habitat's): the detail mesh's floor heights vary by millimetres,
    // which adds ~2e-4 m over the 3 m
    assert!((m.path_length_m - 3.0).abs() < 1e-3, "{}", m.path_length_m);
    assert!((m.spl - 2.0 / 3.0).abs() < 2e-4, "spl {}", m.spl);
}
