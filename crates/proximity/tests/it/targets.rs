use crate::{approx, at};
use glam::Vec3;
use proximity::{
    DistanceKind, ProximityConfig, ProximityTargets, compass, euclidean_xz, targets, targets_into,
};
use std::cell::Cell;

#[test]
fn presets_carry_paper_values() {
    let d = ProximityConfig::default();
    assert_eq!(d, ProximityConfig::hm3d());
    assert_eq!(
        (d.risk_radius_m, d.compass_radius_m, d.compass_sectors),
        (3.0, 9.0, 8)
    );
    assert_eq!(d.risk_distance, DistanceKind::Euclidean);
    assert_eq!(d.compass_distance, DistanceKind::Euclidean);
    assert_eq!(ProximityConfig::gibson().compass_radius_m, 6.0);
    assert_eq!(
        ProximityConfig::reference().risk_distance,
        DistanceKind::Geodesic
    );
    assert!(!d.needs_geodesic() && ProximityConfig::reference().needs_geodesic());
}

#[test]
fn config_deserialises_with_defaults() {
    let cfg: ProximityConfig =
        serde_json::from_str(r#"{"compass_radius_m": 6.0, "risk_distance": "geodesic"}"#).unwrap();
    assert_eq!(cfg.compass_radius_m, 6.0);
    assert_eq!(cfg.risk_distance, DistanceKind::Geodesic);
    assert_eq!(cfg.risk_radius_m, 3.0);
    assert_eq!(cfg.compass_sectors, 8);
}

#[test]
fn targets_match_the_separate_functions() {
    // A deterministic spread of poses and crowds (LCG, no RNG crate needed).
    let mut s = 0x2545_f491_u64;
    let mut next = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((s >> 33) as f32) / (1u64 << 31) as f32
    };
    let cfg = ProximityConfig::default();
    let mut out = ProximityTargets::default();
    for _ in 0..500 {
        let agent = Vec3::new(next() * 20.0 - 10.0, 0.0, next() * 20.0 - 10.0);
        let yaw = next() * 14.0 - 7.0;
        let n = (next() * 6.0) as usize;
        let people: Vec<Vec3> = (0..n)
            .map(|_| Vec3::new(next() * 20.0 - 10.0, next(), next() * 20.0 - 10.0))
            .collect();
        let dists: Vec<f32> = people.iter().map(|p| euclidean_xz(agent, *p)).collect();
        let mut expected = [0.0; 8];
        compass(agent, yaw, &people, &dists, &cfg, &mut expected);
        targets_into(agent, yaw, &people, &cfg, None, &mut out);
        assert_eq!(out.compass, expected);
        assert_eq!(out.risk, proximity::risk(&dists, &cfg));
        assert!(out.risk >= 0.0 && out.risk <= 1.0);
    }
}

#[test]
fn geodesic_variant_uses_the_closure() {
    let agent = Vec3::new(0.0, 0.0, 0.0);
    let people = [at(agent, 0.0, 10.0, 1.0), at(agent, 0.0, 100.0, 4.0)];
    let calls = Cell::new(0);
    // A wall in the way: the path is twice as long as the straight line.
    let geo = |a: Vec3, b: Vec3| {
        calls.set(calls.get() + 1);
        2.0 * euclidean_xz(a, b)
    };
    let geo_dyn: &dyn Fn(Vec3, Vec3) -> f32 = &geo;

    // Paper default: Euclidean everywhere, closure never called.
    let t = targets(
        agent,
        0.0,
        &people,
        &ProximityConfig::default(),
        Some(geo_dyn),
    );
    assert_eq!(calls.get(), 0);
    assert!(approx(t.risk, 1.0 - 1.0 / 3.0));
    assert!(approx(t.compass[0], 1.0 - 1.0 / 9.0));
    assert!(approx(t.compass[2], 1.0 - 4.0 / 9.0));

    // Reference: risk on geodesic, compass Euclidean; one call per person.
    let t = targets(
        agent,
        0.0,
        &people,
        &ProximityConfig::reference(),
        Some(geo_dyn),
    );
    assert_eq!(calls.get(), 2);
    assert!(approx(t.risk, 1.0 - 2.0 / 3.0));
    assert!(approx(t.compass[0], 1.0 - 1.0 / 9.0));

    // Both geodesic: still one call per person.
    let cfg = ProximityConfig {
        compass_distance: DistanceKind::Geodesic,
        ..ProximityConfig::reference()
    };
    let t = targets(agent, 0.0, &people, &cfg, Some(geo_dyn));
    assert_eq!(calls.get(), 4);
    assert!(approx(t.compass[0], 1.0 - 2.0 / 9.0));
    assert!(approx(t.compass[2], 1.0 - 8.0 / 9.0));

    // No path to anyone: everything 0.
    let no_path = |_: Vec3, _: Vec3| f32::INFINITY;
    let t = targets(agent, 0.0, &people, &cfg, Some(&no_path));
    assert_eq!(t.risk, 0.0);
    assert_eq!(t.compass, vec![0.0; 8]);

    // No closure: Euclidean, as documented.
    let t = targets(agent, 0.0, &people, &cfg, None);
    assert!(approx(t.risk, 1.0 - 1.0 / 3.0));
}

#[test]
fn sector_count_follows_config_and_buffer_is_reused() {
    let cfg = ProximityConfig {
        compass_sectors: 4,
        ..ProximityConfig::default()
    };
    let people = [Vec3::new(1.0, 0.0, 0.0)]; // right of a yaw-0 agent
    let mut out = ProximityTargets::default();
    targets_into(Vec3::ZERO, 0.0, &people, &cfg, None, &mut out);
    assert_eq!(out.compass.len(), 4);
    assert!(approx(out.compass[1], 1.0 - 1.0 / 9.0));
    let ptr = out.compass.as_ptr();
    targets_into(Vec3::ZERO, 0.0, &[], &cfg, None, &mut out);
    assert_eq!(out.compass, vec![0.0; 4]);
    assert_eq!(out.compass.as_ptr(), ptr, "no reallocation on reuse");
    assert_eq!(out.risk, 0.0);
}
