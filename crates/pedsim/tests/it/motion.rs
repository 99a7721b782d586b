//! Scripted walking: loops, in-place turns, determinism.

use glam::Vec3;
use pedsim::{Crowd, PedsimConfig, PedsimError, PersonSpec};
use scene::wrap_angle;

use crate::{dist_xz, l_floor};

fn person(speed: f32) -> PersonSpec {
    PersonSpec {
        start: Vec3::new(1.0, 0.0, 1.0),
        end: Vec3::new(5.0, 0.0, 7.0),
        speed_mps: speed,
    }
}

#[test]
fn person_is_back_at_start_after_two_path_lengths_plus_turning() {
    let nav = l_floor();
    let cfg = PedsimConfig::default();
    for speed in [0.45, 0.5, 0.2] {
        let mut crowd = Crowd::new(&[person(speed)], &nav, &cfg).unwrap();
        // One-way path: (1,1) → (4,2) → (5,7).
        let a = Vec3::new(1.0, 0.0, 1.0);
        let c = Vec3::new(4.0, 0.0, 2.0);
        let b = Vec3::new(5.0, 0.0, 7.0);
        let one_way = dist_xz(a, c) + dist_xz(c, b);
        assert!((crowd.loop_length_m(0) - 2.0 * one_way).abs() < 1e-3);
        // Turns before arriving back: at the corner going out, 180° at the end, the corner
        // coming back (then 180° at the start, during which it stands at the start).
        let yaw = |d: Vec3| scene::yaw_from_direction(d);
        let corner = wrap_angle(yaw(b - c) - yaw(c - a)).abs();
        let rate = 10f32.to_radians();
        let arrive = 2.0 * one_way / speed + (2.0 * corner + std::f32::consts::PI) / rate;
        let k = arrive.ceil() as usize;
        for step in 1..=k + 10 {
            crowd.step(&nav, None);
            let p = crowd.poses()[0].position;
            let t = step as f32;
            if t >= arrive && t <= arrive + 17.0 {
                assert!(
                    dist_xz(p, a) < 1e-3,
                    "speed {speed} t {t}: {p} not at start"
                );
            }
            if t < arrive - 1.0 {
                assert!(
                    dist_xz(p, a) > 0.1,
                    "speed {speed} t {t}: back too early at {p}"
                );
            }
        }
        let full = crowd.loop_time_s(0);
        assert!(
            (full - (arrive + std::f32::consts::PI / rate)).abs() < 1e-2,
            "{full} {arrive}"
        );
    }
}

#[test]
fn turns_happen_in_place_at_the_configured_rate() {
    let nav = l_floor();
    let cfg = PedsimConfig::default();
    let mut crowd = Crowd::new(&[person(0.5)], &nav, &cfg).unwrap();
    let mut prev = crowd.poses()[0];
    let mut turning_steps = 0;
    for _ in 0..200 {
        crowd.step(&nav, None);
        let now = crowd.poses()[0];
        let dyaw = wrap_angle(now.yaw_rad - prev.yaw_rad).abs();
        assert!(
            dyaw <= 10f32.to_radians() * cfg.dt_s + 1e-4,
            "turned {dyaw} rad in a step"
        );
        if dyaw > 1e-4 && dist_xz(now.position, prev.position) < 1e-6 {
            turning_steps += 1;
        }
        // Always on the floor.
        assert!(nav.is_navigable(now.position), "{now:?}");
        prev = now;
    }
    assert!(
        turning_steps >= 30,
        "180° turns take 18 steps each: saw {turning_steps}"
    );
}

#[test]
fn walking_heading_follows_the_segment() {
    let nav = l_floor();
    let mut crowd = Crowd::new(&[person(0.5)], &nav, &PedsimConfig::default()).unwrap();
    let mut prev = crowd.poses()[0].position;
    for _ in 0..40 {
        crowd.step(&nav, None);
        let now = crowd.poses()[0];
        let d = now.position - prev;
        if d.length() > 0.4 {
            // A full-speed step along one segment: heading along the motion.
            let f = now.forward();
            assert!(f.dot(d.normalize()) > 0.99, "{f} vs {d}");
        }
        prev = now.position;
    }
}

#[test]
fn same_specs_replay_identically_and_reset_restarts() {
    let nav = l_floor();
    let specs = [
        person(0.47),
        PersonSpec {
            start: Vec3::new(5.0, 0.0, 6.0),
            end: Vec3::new(0.5, 0.0, 0.5),
            speed_mps: 0.45,
        },
    ];
    let cfg = PedsimConfig::default();
    let mut a = Crowd::new(&specs, &nav, &cfg).unwrap();
    let mut b = Crowd::new(&specs, &nav, &cfg).unwrap();
    let first: Vec<_> = a.poses().to_vec();
    for _ in 0..100 {
        a.step(&nav, None);
        b.step(&nav, None);
        assert_eq!(a.poses(), b.poses());
    }
    a.reset();
    assert_eq!(a.poses(), first.as_slice());
    assert_eq!(a.time_s(), 0.0);
}

#[test]
fn bad_people_are_rejected() {
    let nav = l_floor();
    let cfg = PedsimConfig::default();
    let err = Crowd::new(&[person(0.0)], &nav, &cfg).unwrap_err();
    assert!(
        matches!(err, PedsimError::InvalidSpeed { index: 0, .. }),
        "{err}"
    );
    let off = PersonSpec {
        end: Vec3::new(f32::NAN, 0.0, 0.0),
        ..person(0.5)
    };
    assert!(matches!(
        Crowd::new(&[off], &nav, &cfg).unwrap_err(),
        PedsimError::NonFinite { .. }
    ));
    let bad_cfg = PedsimConfig {
        turn_speed_deg_s: 0.0,
        ..cfg
    };
    assert!(matches!(
        Crowd::new(&[person(0.5)], &nav, &bad_cfg).unwrap_err(),
        PedsimError::Config(_)
    ));
}

#[test]
fn a_person_whose_start_equals_its_end_stands_still() {
    let nav = l_floor();
    let p = PersonSpec {
        start: Vec3::new(1.0, 0.0, 1.0),
        end: Vec3::new(1.0, 0.0, 1.0),
        speed_mps: 0.5,
    };
    let mut crowd = Crowd::new(&[p], &nav, &PedsimConfig::default()).unwrap();
    for _ in 0..5 {
        crowd.step(&nav, None);
    }
    assert!(dist_xz(crowd.poses()[0].position, p.start) < 1e-5);
}
