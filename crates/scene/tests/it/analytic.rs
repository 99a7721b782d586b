//! Geodesic exactness, sliding and line of sight on layouts built here with known answers.

use glam::{Vec2, Vec3, Vec3Swizzles};
use scene::{NavMesh, NavMeshConfig, Scene, SceneConfig};

use crate::support::{MeshBuilder, around_discs, rel_err};

const R: f32 = 0.18;

/// An L-shaped corridor 1.2 m wide: a leg along +x (z ∈ [0, 1.2], x ∈ [0, 6]) and a leg along
/// +z (x ∈ [4.8, 6], z ∈ [0, 6]); 0.1 m walls outside the free space.
fn l_corridor() -> scene::SceneMesh {
    let mut b = MeshBuilder::default();
    // the floor is the L only (a floor behind the walls would be a bigger island)
    b.floor(0.0, 0.0, 6.0, 1.2).floor(4.8, 1.2, 6.0, 6.0);
    let t = 0.1;
    b.wall(-t, -t, 6.0 + t, 0.0) // south
        .wall(6.0, 0.0, 6.0 + t, 6.0 + t) // east
        .wall(-t, 0.0, 0.0, 1.2 + t) // west end
        .wall(4.8 - t, 6.0, 6.0, 6.0 + t) // north end
        // the inner corner at (4.8, 1.2): walls along z = 1.2 and x = 4.8
        .wall(-t, 1.2, 4.8, 1.2 + t)
        .wall(4.8 - t, 1.2, 4.8, 6.0);
    b.build()
}

#[test]
fn l_corridor_geodesic_within_one_percent_of_exact() {
    let nav = NavMesh::build(&l_corridor(), &NavMeshConfig::default()).unwrap();
    let corner = Vec2::new(4.8, 1.2);
    // pairs on both legs, each bending around the inner corner
    let cases = [
        (Vec2::new(0.5, 0.6), Vec2::new(5.4, 5.5)),
        (Vec2::new(1.0, 0.4), Vec2::new(5.2, 4.0)),
        (Vec2::new(2.5, 0.9), Vec2::new(5.6, 3.0)),
        (Vec2::new(0.4, 1.0), Vec2::new(5.0, 5.7)),
    ];
    for (a, b) in cases {
        let want = around_discs(a, b, &[corner], R);
        let got = nav.geodesic_distance(Vec3::new(a.x, 0.0, a.y), Vec3::new(b.x, 0.0, b.y));
        let e = rel_err(got, want);
        println!(
            "l-corridor {a} → {b}: navmesh {got:.4} exact {want:.4} err {:.3}%",
            100.0 * e
        );
        assert!(
            e < 0.01,
            "{a} → {b}: {got} vs exact {want} ({:.2}%)",
            100.0 * e
        );
        assert!(got > a.distance(b), "must bend around the corner");
        // waypoints start and end at the query points and sum to the distance
        let path = nav
            .shortest_path(Vec3::new(a.x, 0.0, a.y), Vec3::new(b.x, 0.0, b.y))
            .unwrap();
        assert!(path.len() >= 3, "a bent path has a waypoint: {path:?}");
        assert!((path[0].xz() - a).length() < 1e-4, "{path:?}");
        assert!((path.last().unwrap().xz() - b).length() < 1e-4, "{path:?}");
        let len: f32 = path.windows(2).map(|w| w[0].distance(w[1])).sum();
        assert!(
            (len - got).abs() < 1e-3 * got,
            "path length {len} vs distance {got}"
        );
    }
}

/// An 8 × 6 m room split at x = 4 by a 0.1 m wall with a 1 m gap at z ∈ [2.5, 3.5].
fn wall_with_gap() -> scene::SceneMesh {
    let mut b = MeshBuilder::default();
    b.floor(-0.5, -0.5, 8.5, 6.5);
    let t = 0.1;
    b.wall(-t, -t, 8.0 + t, 0.0)
        .wall(-t, 6.0, 8.0 + t, 6.0 + t)
        .wall(-t, 0.0, 0.0, 6.0)
        .wall(8.0, 0.0, 8.0 + t, 6.0)
        .wall(3.95, 0.0, 4.05, 2.5)
        .wall(3.95, 3.5, 4.05, 6.0);
    b.build()
}

#[test]
fn wall_with_gap_geodesic_within_one_percent_of_exact() {
    let nav = NavMesh::build(&wall_with_gap(), &NavMeshConfig::default()).unwrap();
    assert_eq!(nav.island_count(), 1, "the gap joins both halves");
    let lower = [Vec2::new(3.95, 2.5), Vec2::new(4.05, 2.5)];
    let upper = [Vec2::new(3.95, 3.5), Vec2::new(4.05, 3.5)];
    let cases = [
        (Vec2::new(1.0, 1.0), Vec2::new(7.0, 1.0), &lower),
        (Vec2::new(0.7, 0.5), Vec2::new(6.5, 2.0), &lower),
        (Vec2::new(2.0, 5.5), Vec2::new(7.5, 4.5), &upper),
    ];
    for (a, b, discs) in cases {
        let want = around_discs(a, b, discs.as_slice(), R);
        let got = nav.geodesic_distance(Vec3::new(a.x, 0.0, a.y), Vec3::new(b.x, 0.0, b.y));
        let e = rel_err(got, want);
        println!(
            "gap wall {a} → {b}: navmesh {got:.4} exact {want:.4} err {:.3}%",
            100.0 * e
        );
        assert!(
            e < 0.01,
            "{a} → {b}: {got} vs exact {want} ({:.2}%)",
            100.0 * e
        );
    }
    // straight through the gap: the Euclidean distance
    let (a, b) = (Vec3::new(1.0, 0.0, 3.0), Vec3::new(7.0, 0.0, 3.0));
    assert!(rel_err(nav.geodesic_distance(a, b), 6.0) < 1e-3);
}

#[test]
fn gap_narrower_than_the_agent_splits_islands_and_distance_is_infinite() {
    let mut b = MeshBuilder::default();
    b.floor(-0.5, -0.5, 8.5, 6.5);
    let t = 0.1;
    b.wall(-t, -t, 8.0 + t, 0.0)
        .wall(-t, 6.0, 8.0 + t, 6.0 + t)
        .wall(-t, 0.0, 0.0, 6.0)
        .wall(8.0, 0.0, 8.0 + t, 6.0)
        .wall(3.45, 0.0, 3.55, 2.85)
        .wall(3.45, 3.15, 3.55, 6.0); // 0.30 m gap < 0.36 m agent
    let mesh = b.build();
    let (a, z) = (Vec3::new(1.0, 0.0, 3.0), Vec3::new(7.5, 0.0, 3.0));
    // by default only the floor island (the larger, right half) is kept
    let nav = NavMesh::build(&mesh, &NavMeshConfig::default()).unwrap();
    assert_eq!(nav.island_count(), 1);
    assert!(!nav.is_navigable(a) && nav.is_navigable(z));
    let all = NavMeshConfig {
        keep_all_floor_islands: true,
        ..NavMeshConfig::default()
    };
    let nav = NavMesh::build(&mesh, &all).unwrap();

    // two halves (Recast may leave a sliver in the gap as a third, tiny island)
    assert!(nav.island_count() >= 2);
    let (ia, iz) = (nav.island_of(a).unwrap(), nav.island_of(z).unwrap());
    assert_ne!(ia, iz);
    assert_eq!(nav.largest_island(), iz);
    assert!(nav.island_area_m2(ia) + nav.island_area_m2(iz) > 0.98 * nav.navigable_area_m2());
    assert_eq!(nav.geodesic_distance(a, z), f32::INFINITY);
    assert!(nav.shortest_path(a, z).is_none());
    let total: f32 = (0..nav.island_count()).map(|i| nav.island_area_m2(i)).sum();
    assert!(rel_err(total, nav.navigable_area_m2()) < 1e-5);
}

#[test]
fn try_step_moves_freely_and_slides_along_walls() {
    let nav = NavMesh::build(&wall_with_gap(), &NavMeshConfig::default()).unwrap();
    // free move
    let from = Vec3::new(2.0, 0.0, 2.0);
    let s = nav.try_step(from, Vec3::new(2.2, 0.0, 2.1));
    assert!(!s.hit_navmesh);
    assert!((s.position.xz() - glam::Vec2::new(2.2, 2.1)).length() < 1e-5);
    assert!(s.position.y.abs() < 0.02, "on the floor: {}", s.position);
    // diagonal into the south wall (free space ends at z = 0.18 + quantisation): slide along x
    let from = Vec3::new(2.0, 0.0, 0.4);
    let s = nav.try_step(from, Vec3::new(2.3, 0.0, 0.0));
    assert!(s.hit_navmesh);
    assert!(
        (s.position.x - 2.3).abs() < 0.02,
        "slid along the wall: {}",
        s.position
    );
    assert!(
        s.position.z > 0.17 && s.position.z < 0.25,
        "stopped at the wall: {}",
        s.position
    );
    assert!(nav.is_navigable(s.position));
    // straight into the dividing wall: stops before it, no tunnelling
    let from = Vec3::new(3.5, 0.0, 1.0);
    let s = nav.try_step(from, Vec3::new(4.5, 0.0, 1.0));
    assert!(s.hit_navmesh);
    assert!(
        s.position.x < 3.95 - 0.17 && s.position.x > 3.5,
        "{}",
        s.position
    );
    // many random steps stay on the navmesh
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    for _ in 0..2000 {
        let p = nav.sample_navigable(&mut rng, true);
        let ang: f32 = rng.random_range(0.0..std::f32::consts::TAU);
        let len: f32 = rng.random_range(0.0..0.6);
        let s = nav.try_step(p, p + Vec3::new(ang.cos(), 0.0, ang.sin()) * len);
        assert!(nav.is_navigable(s.position), "{p} → {}", s.position);
        let moved = s.position.xz().distance(p.xz());
        // Detour's projection can overshoot the asked length near concave corners (habitat
        // has the same), never beyond twice the step
        assert!(
            moved <= 2.0 * len + 1e-4,
            "{p} → {} moved {moved} > 2 × {len}",
            s.position
        );
        assert_eq!(s.hit_navmesh, moved < len - 1e-5);
        assert_eq!(nav.island_of(s.position), nav.island_of(p));
    }
}

#[test]
fn navigable_queries_snap_and_sampling() {
    let nav = NavMesh::build(&wall_with_gap(), &NavMeshConfig::default()).unwrap();
    // inside the eroded area
    assert!(nav.is_navigable(Vec3::new(1.0, 0.0, 1.0)));
    // within the agent radius of a wall, inside the wall, outside the house, too high
    assert!(!nav.is_navigable(Vec3::new(0.1, 0.0, 3.0)));
    assert!(!nav.is_navigable(Vec3::new(4.0, 0.0, 1.0)));
    assert!(!nav.is_navigable(Vec3::new(-2.0, 0.0, 1.0)));
    assert!(!nav.is_navigable(Vec3::new(1.0, 1.5, 1.0)));
    // snap: to the nearest point of the eroded free space
    let s = nav.snap(Vec3::new(4.0, 0.0, 1.0)).unwrap();
    assert!(nav.is_navigable(s));
    assert!(
        (s.x - (3.95 - R)).abs() < 0.04 || (s.x - (4.05 + R)).abs() < 0.04,
        "{s}"
    );
    assert!((s.z - 1.0).abs() < 1e-3, "{s}");
    let s = nav.snap(Vec3::new(-3.0, 2.0, -3.0)).unwrap();
    assert!(s.distance(Vec3::new(R, 0.0, R)) < 0.1, "corner: {s}");
    // area ≈ (8 − 2r)(6 − 2r) − wall strip, within quantisation
    let want =
        (8.0 - 2.0 * R) * (6.0 - 2.0 * R) - (0.1 + 2.0 * R) * (6.0 - 2.0 * R - (1.0 - 2.0 * R));
    assert!(
        rel_err(nav.navigable_area_m2(), want) < 0.03,
        "{} vs {want}",
        nav.navigable_area_m2()
    );
    // sampling: seeded, navigable, spread over both halves
    use rand::SeedableRng;
    let mut r1 = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let mut r2 = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let mut left = 0;
    for _ in 0..1000 {
        let p = nav.sample_navigable(&mut r1, false);
        assert_eq!(p, nav.sample_navigable(&mut r2, false));
        assert!(nav.is_navigable(p), "{p}");
        left += (p.x < 4.0) as usize;
    }
    assert!(
        (400..600).contains(&left),
        "area-uniform: {left} of 1000 on the left"
    );
    let ir = nav.island_radius(Vec3::new(1.0, 0.0, 1.0));
    assert!(ir > 4.0 && ir < 5.5, "island radius {ir}");
    assert_eq!(nav.island_radius(Vec3::new(-2.0, 0.0, 1.0)), 0.0);
}

#[test]
fn line_of_sight_is_blocked_by_walls_not_by_air() {
    let scene = Scene::from_mesh(wall_with_gap(), &SceneConfig::default()).unwrap();
    let a = Vec3::new(1.0, 0.0, 1.0);
    assert!(
        scene.line_of_sight(a, Vec3::new(3.0, 0.0, 5.0), 1.0),
        "same half"
    );
    assert!(
        !scene.line_of_sight(a, Vec3::new(7.0, 0.0, 1.0), 1.0),
        "through the wall"
    );
    assert!(
        scene.line_of_sight(Vec3::new(1.0, 0.0, 3.0), Vec3::new(7.0, 0.0, 3.0), 1.0),
        "through the gap"
    );
    assert!(
        scene.line_of_sight(a, Vec3::new(7.0, 0.0, 1.0), 2.6),
        "over the 2.5 m wall"
    );
}
