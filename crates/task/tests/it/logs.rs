//! Trajectory logs: recording, visibility, JSON lines round trip; off means nothing recorded.

use glam::Vec3;
use task::{Env, EpisodeLog, PersonSpec, TaskConfig};

use crate::{FACING_PLUS_X, corridor, episode};

fn logged_env() -> Env {
    let ahead = PersonSpec {
        start: Vec3::new(6.0, 0.0, 1.0),
        end: Vec3::new(9.0, 0.0, 1.0),
        speed_mps: 0.45,
    };
    let behind = PersonSpec {
        start: Vec3::new(0.5, 0.0, 1.5),
        end: Vec3::new(0.5, 0.0, 0.5),
        speed_mps: 0.45,
    };
    let cfg = TaskConfig {
        record_log: true,
        max_steps: 12,
        ..TaskConfig::paper()
    };
    Env::new(
        cfg,
        corridor(),
        episode(
            "log",
            Vec3::new(2.0, 0.0, 1.0),
            FACING_PLUS_X,
            Vec3::new(11.0, 0.0, 1.0),
            vec![ahead, behind],
        ),
    )
    .unwrap()
}

#[test]
fn a_log_records_every_step_and_round_trips_through_json_lines() {
    let mut env = logged_env();
    while !env.is_done() {
        env.step([0.6, 0.0]).unwrap();
    }
    let log = env.log().unwrap().clone();
    assert_eq!(log.steps.len(), 13, "reset state + 12 steps");
    assert_eq!(log.episode_id, "log");
    for (t, s) in log.steps.iter().enumerate() {
        assert_eq!(s.t as usize, t);
        assert_eq!(s.people.len(), 2);
        assert!(s.people[0].visible, "person ahead is in view at step {t}");
        assert!(!s.people[1].visible, "person behind is not");
        let p = s.people[0];
        assert!(p.geodesic_m.is_finite() && p.geodesic_m >= p.euclidean_m - 1e-3);
    }
    assert!((log.steps[5].lin_vel_norm - 0.6).abs() < 1e-6 && log.steps[0].lin_vel_norm == 0.0);
    let mut buf = Vec::new();
    task::log::write_json_line(&log, &mut buf).unwrap();
    task::log::write_json_line(&log, &mut buf).unwrap();
    let text = String::from_utf8(buf).unwrap();
    let lines: Vec<_> = text.lines().collect();
    assert_eq!(lines.len(), 2);
    let back: EpisodeLog = serde_json::from_str(lines[1]).unwrap();
    assert_eq!(back, log);
}

#[test]
fn without_record_log_nothing_is_recorded() {
    let ep = episode(
        "n",
        Vec3::new(2.0, 0.0, 1.0),
        0.0,
        Vec3::new(8.0, 0.0, 1.0),
        vec![],
    );
    let mut env = Env::new(TaskConfig::paper(), corridor(), ep).unwrap();
    env.step([1.0, 0.0]).unwrap();
    assert!(env.log().is_none());
}

#[test]
fn mask_visibility_overrides_the_analytic_test() {
    let mut env = logged_env();
    env.step([0.0, 0.0]).unwrap();
    // A mask showing only person 1 (id 2).
    env.set_visibility_from_mask(&[0, 0, 2, 0]);
    let s = env.log().unwrap().steps.last().unwrap();
    assert!(!s.people[0].visible && s.people[1].visible);
}

/// The log is the one record of an episode: `trajectory::episode_metrics` of what `task` wrote
/// is the simulator's own [`task::EpisodeMetrics`], every field bit for bit (the evaluator and
/// the trainer's evaluations score episodes from their logs), also after a JSON-lines round
/// trip; oracle and random episodes with 3 people, both outcomes covered.
#[test]
fn the_metrics_of_a_log_are_the_simulators_bit_for_bit() {
    use rand::SeedableRng;
    use task::{Agent, Oracle, OracleConfig, ProceduralConfig, RandomAgent, run_episode};
    let cfg = TaskConfig {
        record_log: true,
        max_steps: 300,
        ..TaskConfig::paper()
    };
    let pcfg = ProceduralConfig {
        num_scenes: 1,
        max_geodesic_m: 8.0,
        spawn: pedsim::SpawnConfig {
            num_people: 3,
            ..pedsim::SpawnConfig::paper()
        },
        ..ProceduralConfig::default()
    };
    let eps = task::procedural_episodes(11, 3, &scene::HouseConfig::default(), &pcfg).unwrap();
    let (mut successes, mut failures) = (0, 0);
    for (k, spec) in eps.episodes.iter().enumerate() {
        let agents: [Box<dyn Agent>; 2] = [
            Box::new(Oracle::new(OracleConfig::default())),
            Box::new(RandomAgent),
        ];
        for mut agent in agents {
            let mut env = Env::new(cfg.clone(), eps.scenes[0].clone(), spec.clone()).unwrap();
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11 + k as u64);
            let m = run_episode(&mut env, agent.as_mut(), &mut rng).unwrap();
            let log = env.take_log().expect("record_log is on");
            assert!(
                log.simulator.is_some(),
                "a finished log carries the simulator's facts"
            );
            let mut line = Vec::new();
            task::log::write_json_line(&log, &mut line).unwrap();
            let back: EpisodeLog = serde_json::from_slice(&line).unwrap();
            assert_eq!(back, log, "{}: JSON round trip", log.episode_id);
            for l in [&log, &back] {
                let from_log = trajectory::episode_metrics(l, cfg.psc_distance_m);
                assert_eq!(
                    format!("{from_log:?}"),
                    format!("{m:?}"),
                    "{}",
                    log.episode_id
                );
            }
            if m.success {
                successes += 1;
            } else {
                failures += 1;
            }
        }
    }
    assert!(
        successes > 0 && failures > 0,
        "{successes} successes, {failures} failures"
    );
}
