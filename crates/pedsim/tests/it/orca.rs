//! Reactive mode (ORCA).

use glam::Vec3;
use pedsim::{AgentDisc, Crowd, PedsimConfig, PersonSpec};

use crate::{corridor, dist_xz};

fn reactive() -> PedsimConfig {
    PedsimConfig {
        reactive: true,
        ..PedsimConfig::default()
    }
}

/// Two people walking head-on along the centre line of a 2 m corridor.
fn head_on() -> [PersonSpec; 2] {
    [
        PersonSpec {
            start: Vec3::new(1.0, 0.0, 1.0),
            end: Vec3::new(11.0, 0.0, 1.0),
            speed_mps: 0.5,
        },
        PersonSpec {
            start: Vec3::new(11.0, 0.0, 1.0),
            end: Vec3::new(1.0, 0.0, 1.0),
            speed_mps: 0.5,
        },
    ]
}

/// Closest distance of two linearly moving points over a step.
fn closest(p0: Vec3, p1: Vec3, q0: Vec3, q1: Vec3) -> f32 {
    let d0 = glam::Vec2::new(q0.x - p0.x, q0.z - p0.z);
    let dv = glam::Vec2::new(q1.x - q0.x - (p1.x - p0.x), q1.z - q0.z - (p1.z - p0.z));
    let t = if dv.length_squared() > 0.0 {
        (-d0.dot(dv) / dv.length_squared()).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (d0 + dv * t).length()
}

#[test]
fn head_on_pair_passes_without_overlapping() {
    let nav = corridor(12.0, 2.0);
    let cfg = reactive();
    let mut crowd = Crowd::new(&head_on(), &nav, &cfg).unwrap();
    let min_sep = 2.0 * cfg.person_radius_m;
    let mut passed = false;
    let mut min_seen = f32::INFINITY;
    for _ in 0..40 {
        let before = [crowd.poses()[0].position, crowd.poses()[1].position];
        crowd.step(&nav, None);
        let a = crowd.poses()[0].position;
        let b = crowd.poses()[1].position;
        let d = closest(before[0], a, before[1], b);
        min_seen = min_seen.min(d);
        assert!(
            d >= min_sep - 1e-3,
            "overlap: centres {d} m apart ({a}, {b})"
        );
        assert!(nav.is_navigable(a) && nav.is_navigable(b));
        if a.x > b.x + 0.5 {
            passed = true;
        }
    }
    assert!(passed, "the two people never got past each other");
    assert!(
        min_seen < 1.0,
        "they should pass close, not stop far apart: {min_seen}"
    );
    // And both carry on to their ends.
    for _ in 0..20 {
        crowd.step(&nav, None);
    }
    assert!(crowd.poses()[0].position.x > 9.0 || crowd.poses()[0].position.x < 3.0);
}

#[test]
fn without_reactive_mode_the_same_pair_walks_through_each_other() {
    let nav = corridor(12.0, 2.0);
    let cfg = PedsimConfig::default();
    let mut crowd = Crowd::new(&head_on(), &nav, &cfg).unwrap();
    let mut min_seen = f32::INFINITY;
    for _ in 0..20 {
        let before = [crowd.poses()[0].position, crowd.poses()[1].position];
        crowd.step(&nav, None);
        min_seen = min_seen.min(closest(
            before[0],
            crowd.poses()[0].position,
            before[1],
            crowd.poses()[1].position,
        ));
    }
    assert!(
        min_seen < 0.05,
        "scripted people ignore each other: {min_seen}"
    );
}

#[test]
fn reactive_person_steps_around_a_standing_agent() {
    let nav = corridor(12.0, 2.0);
    let cfg = reactive();
    let spec = PersonSpec {
        start: Vec3::new(1.0, 0.0, 1.0),
        end: Vec3::new(11.0, 0.0, 1.0),
        speed_mps: 0.5,
    };
    let mut crowd = Crowd::new(&[spec], &nav, &cfg).unwrap();
    let agent = AgentDisc {
        position: Vec3::new(6.0, 0.0, 1.0),
        velocity: Vec3::ZERO,
        radius_m: 0.18,
    };
    let mut min_d = f32::INFINITY;
    for _ in 0..40 {
        crowd.step(&nav, Some(&agent));
        min_d = min_d.min(dist_xz(crowd.poses()[0].position, agent.position));
    }
    assert!(
        min_d >= cfg.person_radius_m + agent.radius_m - 1e-3,
        "{min_d}"
    );
    assert!(
        crowd.poses()[0].position.x > 7.0 || crowd.poses()[0].position.x < 5.0,
        "stuck behind the agent"
    );
}

#[test]
fn reactive_mode_is_deterministic() {
    let nav = corridor(12.0, 2.0);
    let cfg = reactive();
    let run = || {
        let mut c = Crowd::new(&head_on(), &nav, &cfg).unwrap();
        let mut out = Vec::new();
        for _ in 0..50 {
            c.step(&nav, None);
            out.extend_from_slice(c.poses());
        }
        out
    };
    assert_eq!(run(), run());
}
