//! Real floors are not flat: pits, bumps, a hill and a ramp (issue 17). The navmesh's heights
//! must follow the walkable surface, so floor points in walkable pits and bumps are navigable.

use glam::Vec3;
use rand::SeedableRng;
use scene::{NavMesh, NavMeshConfig};

use crate::support::MeshBuilder;

/// 8 × 8 m: a 0.6 m deep pit, a 0.35 m bump, a 0.5 m hill and a 14° ramp along +z, every slope
/// under 26° (walkable).
fn floor_y(x: f32, z: f32) -> f32 {
    let g =
        |cx: f32, cz: f32, s: f32| (-((x - cx).powi(2) + (z - cz).powi(2)) / (2.0 * s * s)).exp();
    -0.6 * g(2.5, 2.5, 0.9)
        + 0.35 * g(5.5, 2.5, 0.7)
        + 0.5 * g(4.0, 6.0, 1.4)
        + 0.25 * (z - 6.0).max(0.0)
}

fn uneven_navmesh(cfg: &NavMeshConfig) -> NavMesh {
    let mesh = MeshBuilder::default()
        .terrain((0.0, 0.0, 8.0, 8.0), 0.1, floor_y)
        .build();
    NavMesh::build(&mesh, cfg).unwrap()
}

/// Floor points every 0.25 m away from the edges (the agent radius is eroded there).
fn floor_points() -> Vec<Vec3> {
    let mut out = Vec::new();
    for k in 0..=24 {
        for i in 0..=24 {
            let (x, z) = (1.0 + 0.25 * i as f32, 1.0 + 0.25 * k as f32);
            out.push(Vec3::new(x, floor_y(x, z), z));
        }
    }
    out
}

/// Vertical distances of the navmesh to the floor at sampled navigable points, sorted.
fn height_errors(nav: &NavMesh) -> Vec<f32> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(17);
    let mut err: Vec<f32> = (0..2000)
        .map(|_| {
            let p = nav.sample_navigable(&mut rng, false);
            (p.y - floor_y(p.x, p.z)).abs()
        })
        .collect();
    err.sort_by(f32::total_cmp);
    err
}

#[test]
fn navmesh_heights_follow_pits_bumps_and_ramps_within_5_cm() {
    let nav = uneven_navmesh(&NavMeshConfig::default());
    let err = height_errors(&nav);
    let (median, p90, worst) = (
        err[err.len() / 2],
        err[err.len() * 9 / 10],
        err[err.len() - 1],
    );
    eprintln!("detail mesh: height error median {median:.4} m, p90 {p90:.4} m, worst {worst:.4} m");
    assert!(worst <= 0.05, "worst height error {worst} m > 0.05 m");
    for p in floor_points() {
        assert!(nav.is_navigable(p), "floor point {p} is not navigable");
        let s = nav.snap(p).unwrap();
        assert!(
            s.distance(p) <= 0.05,
            "floor point {p} snapped to {s} ({:.3} m)",
            s.distance(p)
        );
    }
    // a step across the pit stays on the floor
    let r = nav.try_step(
        Vec3::new(1.5, floor_y(1.5, 2.5), 2.5),
        Vec3::new(2.5, 0.0, 2.5),
    );
    assert!(
        (r.position.y - floor_y(2.5, 2.5)).abs() <= 0.05,
        "{}",
        r.position
    );
}

/// The regression this replaces: heights interpolated from the polygons' corners alone (no
/// interior samples) miss the pit and the bump, by the amounts the issue measured on a scan.
#[test]
fn corner_interpolated_heights_miss_the_pit_regression() {
    let cfg = NavMeshConfig {
        detail_sample_dist_m: 0.0,
        ..NavMeshConfig::default()
    };
    let nav = uneven_navmesh(&cfg);
    let err = height_errors(&nav);
    let worst = err[err.len() - 1];
    let off = floor_points()
        .iter()
        .filter(|p| nav.snap(**p).is_none_or(|s| s.distance(**p) > 0.05))
        .count();
    eprintln!(
        "corners only: height error median {:.4} m, worst {worst:.4} m; {off} of 625 floor \
         points snap more than 0.05 m away",
        err[err.len() / 2]
    );
    assert!(
        worst > 0.1,
        "corner heights unexpectedly follow the floor ({worst} m)"
    );
    assert!(off > 0);
}

/// On a flat floor the detail mesh adds nothing: heights equal the corner interpolation's
/// (procedural house with furniture; within 1 mm).
#[test]
fn flat_floors_keep_their_heights() {
    let cfg = scene::SceneConfig::default();
    let house = scene::generate_house(5, &scene::HouseConfig::default());
    let detail = NavMesh::build(&house.mesh, &cfg.navmesh).unwrap();
    let corners = NavMesh::build(
        &house.mesh,
        &NavMeshConfig {
            detail_sample_dist_m: 0.0,
            ..cfg.navmesh.clone()
        },
    )
    .unwrap();
    assert_eq!(detail.polygon_count(), corners.polygon_count());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let mut worst = 0.0f32;
    for _ in 0..2000 {
        let p = detail.sample_navigable(&mut rng, true);
        let q = corners.snap(p).unwrap();
        assert!(q.x == p.x && q.z == p.z, "{p} vs {q}");
        worst = worst.max((q.y - p.y).abs());
    }
    assert!(worst <= 1e-3, "flat floor heights moved by {worst} m");
}
