use crate::{approx, at};
use glam::Vec3;
use proximity::{ProximityConfig, compass, compass_sector};
use std::f32::consts::{FRAC_PI_2, PI};

/// `(k, yaw_deg, clockwise angle of the person in degrees, expected sector)`.
fn check_sector(k: usize, yaw_deg: f32, cw_deg: f64, expected: usize) {
    for agent in [
        Vec3::ZERO,
        Vec3::new(3.25, 0.1, -7.5),
        Vec3::new(-12.0, 1.0, 40.0),
    ] {
        let yaw = yaw_deg.to_radians();
        for dist in [0.4, 2.0, 8.5] {
            let p = at(agent, yaw, cw_deg, dist);
            let got = compass_sector(agent, yaw, p, k);
            assert_eq!(
                got, expected,
                "k={k} yaw={yaw_deg}° person {cw_deg}° clockwise at {dist} m from {agent}"
            );
        }
    }
}

#[test]
fn sector_boundaries_k8() {
    for yaw in [0.0, 30.0, 90.0, -135.0, 180.0, 359.0] {
        check_sector(8, yaw, 0.0, 0); // dead ahead
        check_sector(8, yaw, 1.0, 0);
        check_sector(8, yaw, 44.9, 0);
        check_sector(8, yaw, 45.0, 1); // boundary belongs to the next sector
        check_sector(8, yaw, 89.9, 1);
        check_sector(8, yaw, 90.0, 2); // right
        check_sector(8, yaw, 180.0, 4); // behind
        check_sector(8, yaw, 270.0, 6); // left
        check_sector(8, yaw, -1.0, 7); // just counter-clockwise of the heading
        check_sector(8, yaw, 315.0, 7);
        check_sector(8, yaw, -0.01, 7);
    }
}

#[test]
fn sector_boundaries_other_k() {
    check_sector(4, 0.0, 89.0, 0);
    check_sector(4, 0.0, 90.0, 1);
    check_sector(4, 0.0, 269.0, 2);
    check_sector(1, 0.0, 200.0, 0);
    check_sector(12, 0.0, 30.0, 1);
    check_sector(12, 0.0, 29.0, 0);
}

#[test]
fn sector_uses_world_axes_as_documented() {
    // yaw 0 faces −Z: +X is on the right (clockwise 90° → sector 2 of 8).
    assert_eq!(
        compass_sector(Vec3::ZERO, 0.0, Vec3::new(0.0, 0.0, -1.0), 8),
        0
    );
    assert_eq!(
        compass_sector(Vec3::ZERO, 0.0, Vec3::new(1.0, 0.0, 0.0), 8),
        2
    );
    assert_eq!(
        compass_sector(Vec3::ZERO, 0.0, Vec3::new(-1.0, 0.0, 0.0), 8),
        6
    );
    assert_eq!(
        compass_sector(Vec3::ZERO, 0.0, Vec3::new(0.0, 0.0, 1.0), 8),
        4
    );
    // yaw +90° (counter-clockwise) faces −X; −Z is now on the right.
    let yaw = FRAC_PI_2;
    assert_eq!(
        compass_sector(Vec3::ZERO, yaw, Vec3::new(-1.0, 0.0, 0.0), 8),
        0
    );
    assert_eq!(
        compass_sector(Vec3::ZERO, yaw, Vec3::new(0.0, 0.0, -1.0), 8),
        2
    );
    assert_eq!(
        compass_sector(Vec3::ZERO, yaw, Vec3::new(0.0, 0.0, 1.0), 8),
        6
    );
    // Height is ignored.
    assert_eq!(
        compass_sector(Vec3::ZERO, PI, Vec3::new(0.0, 5.0, 1.0), 8),
        0
    );
}

#[test]
fn empty_sectors_are_zero_and_values_clamp() {
    let cfg = ProximityConfig::hm3d();
    let agent = Vec3::new(1.0, 0.0, 2.0);
    let yaw = 0.3;
    let people = [
        at(agent, yaw, 10.0, 0.0), // on the agent: value 1 (clamped at 1), sector 0
        at(agent, yaw, 100.0, 4.5), // sector 2: 1 - 4.5/9 = 0.5
        at(agent, yaw, 200.0, 9.0), // sector 4: exactly D_c → 0
        at(agent, yaw, 300.0, 20.0), // sector 6: beyond D_c → 0 (clamped)
    ];
    let dists: Vec<f32> = people
        .iter()
        .map(|p| proximity::euclidean_xz(agent, *p))
        .collect();
    let mut out = [f32::NAN; 8];
    compass(agent, yaw, &people, &dists, &cfg, &mut out);
    let expected = [1.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0];
    for (j, (g, e)) in out.iter().zip(expected).enumerate() {
        assert!(
            approx(*g, e),
            "sector {j}: got {g}, expected {e} (all {out:?})"
        );
    }
    compass(agent, yaw, &[], &[], &cfg, &mut out);
    assert_eq!(out, [0.0; 8]);
}

#[test]
fn nearest_person_wins_within_a_sector() {
    let cfg = ProximityConfig::gibson(); // D_c = 6
    let agent = Vec3::ZERO;
    for order in [[0usize, 1, 2], [2, 1, 0], [1, 2, 0]] {
        let all = [
            at(agent, 0.0, 50.0, 5.0),
            at(agent, 0.0, 60.0, 1.5),
            at(agent, 0.0, 80.0, 3.0),
        ];
        let people: Vec<Vec3> = order.iter().map(|&i| all[i]).collect();
        let dists: Vec<f32> = people.iter().map(|p| p.length()).collect();
        let mut out = [0.0; 8];
        compass(agent, 0.0, &people, &dists, &cfg, &mut out);
        assert!(approx(out[1], 1.0 - 1.5 / 6.0), "{out:?}");
        assert_eq!(out.iter().filter(|v| **v > 0.0).count(), 1);
    }
}

#[test]
fn non_finite_distance_counts_as_far() {
    let cfg = ProximityConfig::default();
    let people = [Vec3::new(0.0, 0.0, -1.0), Vec3::new(1.0, 0.0, 0.0)];
    let mut out = [0.0; 8];
    compass(
        Vec3::ZERO,
        0.0,
        &people,
        &[f32::INFINITY, f32::NAN],
        &cfg,
        &mut out,
    );
    assert_eq!(out, [0.0; 8]);
}
