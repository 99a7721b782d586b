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
        assert!(p.geodesic_m.unwrap() >= p.euclidean_m - 1e-3);
    }
    assert!((log.steps[5].lin_vel_norm - 0.6).abs() < 1e-6 && log.steps[0].lin_vel_norm == 0.0);
    let mut buf = Vec::new();
    log.write_json_line(&mut buf).unwrap();
    log.write_json_line(&mut buf).unwrap();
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
