//! The privileged planner on hand-made situations the blind oracle fails, and beside the oracle
//! on procedural episodes (issue 24: "know the ceiling").

use std::sync::Arc;

use glam::Vec3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use scene::{HouseConfig, Scene};
use task::{
    Agent, Env, EpisodeMetrics, EpisodeSpec, MetricsSummary, Oracle, OracleConfig, PersonSpec,
    Planner, PlannerConfig, ProceduralConfig, TaskConfig, procedural_episodes, run_episode,
    scripted_agent,
};

use crate::{FACING_PLUS_X, corridor, episode, floor_scene};

fn play(scene: &Arc<Scene>, spec: &EpisodeSpec, agent: &mut dyn Agent) -> EpisodeMetrics {
    let mut env = Env::new(TaskConfig::paper(), Arc::clone(scene), spec.clone()).unwrap();
    run_episode(&mut env, agent, &mut ChaCha8Rng::seed_from_u64(0)).unwrap()
}

/// Oracle and planner on one episode; the oracle must hit the person (else the case tests
/// nothing), the planner must reach the goal without touching anyone.
fn check_planner_avoids_what_the_oracle_hits(
    scene: &Arc<Scene>,
    spec: &EpisodeSpec,
) -> EpisodeMetrics {
    let oracle = play(scene, spec, &mut Oracle::new(OracleConfig::default()));
    println!("oracle:  {oracle:?}");
    assert!(oracle.human_collision, "the oracle should hit the person");
    let mut planner = Planner::new(PlannerConfig::default());
    let m = play(scene, spec, &mut planner);
    println!(
        "planner: {m:?}, (acts, searches) {:?}",
        planner.search_counts()
    );
    assert!(m.success && !m.human_collision, "{m:?}");
    let min_d = m.min_person_distance_m.unwrap();
    assert!(min_d >= 0.3, "closest approach {min_d}");
    assert!(planner.search_counts().1 > 0, "the planner never planned");
    m
}

/// Open 12 m × 12 m floor; the agent walks +x along z = 4 from x = 3.5, a person walks +z
/// along x = 6 from z = −1: both reach (6, 4) after 10 s.
#[test]
fn the_planner_avoids_a_person_crossing_its_path_that_the_oracle_hits() {
    let scene = floor_scene(&[(0.0, -2.0, 12.0, 10.0)]);
    let person = PersonSpec {
        start: Vec3::new(6.0, 0.0, -1.0),
        end: Vec3::new(6.0, 0.0, 9.0),
        speed_mps: 0.5,
    };
    let spec = episode(
        "crossing",
        Vec3::new(3.5, 0.0, 4.0),
        FACING_PLUS_X,
        Vec3::new(10.0, 0.0, 4.0),
        vec![person],
    );
    let _ = check_planner_avoids_what_the_oracle_hits(&scene, &spec);
}

/// The 2 m corridor with a person walking toward the agent along its centre line: the agent
/// must get out of the person's line (or back off) and still reach the far end.
#[test]
fn the_planner_gives_way_to_a_person_walking_down_the_corridor() {
    let person = PersonSpec {
        start: Vec3::new(11.0, 0.0, 1.0),
        end: Vec3::new(1.0, 0.0, 1.0),
        speed_mps: 0.5,
    };
    let spec = episode(
        "head-on",
        Vec3::new(1.5, 0.0, 1.0),
        FACING_PLUS_X,
        Vec3::new(10.5, 0.0, 1.0),
        vec![person],
    );
    let _ = check_planner_avoids_what_the_oracle_hits(&corridor(), &spec);
}

/// Two 4 m rooms joined by a 0.6 m passage (0.24 m walkable after erosion, less than the
/// 0.3 m collision distance: one at a time). A person comes through the passage toward the
/// agent's room; the agent must wait outside it, out of the person's way, then go through.
#[test]
fn the_planner_waits_while_a_person_blocks_a_narrow_passage() {
    let scene = floor_scene(&[
        (0.0, 0.0, 4.0, 4.0),
        (4.0, 1.7, 8.0, 2.3),
        (8.0, 0.0, 12.0, 4.0),
    ]);
    let person = PersonSpec {
        start: Vec3::new(11.0, 0.0, 3.0),
        end: Vec3::new(1.0, 0.0, 3.5),
        speed_mps: 0.5,
    };
    let spec = episode(
        "passage",
        Vec3::new(2.0, 0.0, 2.0),
        FACING_PLUS_X,
        Vec3::new(10.0, 0.0, 2.0),
        vec![person],
    );
    let m = check_planner_avoids_what_the_oracle_hits(&scene, &spec);
    // 8 m at 0.25 m/s is 32 steps; the person needs the passage for about 8 s of them
    assert!(m.steps >= 38, "did not wait: {} steps", m.steps);
}

#[test]
fn the_planner_is_registered_and_deterministic() {
    let scene = corridor();
    let person = PersonSpec {
        start: Vec3::new(11.0, 0.0, 1.0),
        end: Vec3::new(1.0, 0.0, 1.0),
        speed_mps: 0.5,
    };
    let spec = episode(
        "head-on",
        Vec3::new(1.5, 0.0, 1.0),
        FACING_PLUS_X,
        Vec3::new(10.5, 0.0, 1.0),
        vec![person],
    );
    let hash = || {
        let mut agent = scripted_agent("planner", OracleConfig::default()).unwrap();
        let mut env = Env::new(TaskConfig::paper(), Arc::clone(&scene), spec.clone()).unwrap();
        run_episode(&mut env, agent.as_mut(), &mut ChaCha8Rng::seed_from_u64(7)).unwrap();
        env.trajectory_hash()
    };
    assert_eq!(hash(), hash());
    fn is_send<T: Send>(_: &T) {}
    is_send(&Planner::default());
}

fn run_all(
    set: &task::ProceduralEpisodes,
    cfg: &TaskConfig,
    agent: &mut dyn Agent,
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

/// The must-show number on procedural episodes (3 people each), under both task presets (the
/// reference cannot back up): the planner collides far less often than the blind oracle and
/// succeeds at least as often.
#[test]
fn on_procedural_episodes_the_planner_collides_less_than_the_oracle() {
    let set = procedural_episodes(
        2024,
        100,
        &HouseConfig::default(),
        &ProceduralConfig::default(),
    )
    .unwrap();
    for cfg in [TaskConfig::paper(), TaskConfig::reference()] {
        let oracle = MetricsSummary::of(&run_all(
            &set,
            &cfg,
            &mut Oracle::new(OracleConfig::default()),
        ));
        let mut planner = Planner::new(PlannerConfig::default());
        let t0 = std::time::Instant::now();
        let m = run_all(&set, &cfg, &mut planner);
        let (acts, searches) = planner.search_counts();
        let per_act_us = t0.elapsed().as_secs_f64() * 1e6 / acts as f64;
        let planned = MetricsSummary::of(&m);
        println!("oracle:  {oracle:?}");
        println!("planner: {planned:?}");
        println!(
            "planner: {acts} acts, {searches} searched, {per_act_us:.0} µs per act (with the env)"
        );
        for e in m.iter().filter(|e| !e.success) {
            println!("  planner failed: {e:?}");
        }
        assert!(oracle.human_collision > 0.1, "{}", oracle.human_collision);
        assert!(
            planned.human_collision <= 0.25 * oracle.human_collision,
            "planner {} vs oracle {}",
            planned.human_collision,
            oracle.human_collision
        );
        assert!(planned.success >= oracle.success, "{}", planned.success);
    }
}
