//! Several floors (issue 17 part 3): a ground floor, a second floor above part of it, joined by
//! a straight staircase (16 risers of 0.156 m, treads 0.3 m). Seen from above the floors
//! overlap, so queries must keep to the floor they start on.

use glam::{Vec3, Vec3Swizzles};
use scene::{NavMesh, NavMeshConfig, SceneMesh};

use crate::support::MeshBuilder;

const UPPER_Y: f32 = 2.5;

/// Ground floor 10 × 6 m at y = 0; upper floor x ∈ [6.8, 10] at y = 2.5 (a 0.1 m slab, 2.4 m
/// of headroom below); with `stairs`, steps along +x over x ∈ [2, 6.8], z ∈ [0, 1.2].
fn two_floors(stairs: bool) -> SceneMesh {
    let mut b = MeshBuilder::default();
    b.floor(0.0, 0.0, 10.0, 6.0);
    b.cuboid(
        Vec3::new(6.8, UPPER_Y - 0.1, 0.0),
        Vec3::new(10.0, UPPER_Y, 6.0),
    );
    if stairs {
        let rise = UPPER_Y / 16.0;
        for k in 0..16 {
            let x0 = 2.0 + 0.3 * k as f32;
            b.cuboid(
                Vec3::new(x0, 0.0, 0.0),
                Vec3::new(x0 + 0.3, rise * (k + 1) as f32, 1.2),
            );
        }
    }
    b.build()
}

fn all_floors() -> NavMeshConfig {
    NavMeshConfig {
        all_floors: true,
        ..NavMeshConfig::default()
    }
}

#[test]
fn stairs_join_two_overlapping_floors_and_paths_keep_to_their_floor() {
    let nav = NavMesh::build(&two_floors(true), &all_floors()).unwrap();
    let below = Vec3::new(8.5, 0.0, 3.5);
    let above = Vec3::new(8.5, UPPER_Y, 3.5);
    assert!(nav.is_navigable(below) && nav.is_navigable(above));
    assert_ne!(nav.locate(below), nav.locate(above));
    assert_eq!(
        nav.island_of(below),
        nav.island_of(above),
        "the stairs join them"
    );
    assert!((nav.snap(above).unwrap().y - UPPER_Y).abs() < 0.05);
    // on one floor: straight lines, whichever floor lies above or below
    for (a, b) in [
        (below, Vec3::new(8.5, 0.0, 1.0)),
        (above, Vec3::new(8.5, UPPER_Y, 1.0)),
    ] {
        let d = nav.geodesic_distance(a, b);
        assert!((d - 2.5).abs() < 0.02, "{a} → {b}: {d}");
    }
    // between floors: round by the stairs. Seen from above: to the foot of the stairs
    // (x 2, z ≤ 1.02), 4.8 m of stairs, then to the point: ≈ 14.8 m
    let d = nav.geodesic_distance(below, above);
    assert!(d > 14.0 && d < 15.5, "geodesic between floors {d}");
    let path = nav.shortest_path(below, above).unwrap();
    assert!(path.iter().all(|p| nav.is_navigable(*p)), "{path:?}");
    assert!(path.windows(2).all(|w| w[1].y >= w[0].y - 0.05), "{path:?}");
    assert!((path.last().unwrap().y - UPPER_Y).abs() < 0.05);
    let len: f32 = path.windows(2).map(|w| w[0].xz().distance(w[1].xz())).sum();
    assert!((len - d).abs() < 0.02 * d, "path {len} vs geodesic {d}");
    // the per-goal field agrees, from either floor
    let field = nav.goal_field(above);
    for p in [
        below,
        Vec3::new(4.0, 0.0, 4.0),
        Vec3::new(9.5, UPPER_Y, 5.5),
    ] {
        let (f, g) = (field.distance(&nav, p), nav.geodesic_distance(p, above));
        assert!(
            (f - g).abs() <= 1e-3 * g.max(1.0),
            "{p}: field {f} vs polyanya {g}"
        );
    }
}

#[test]
fn one_floor_mode_keeps_the_largest_island_and_all_floors_keeps_both() {
    let mesh = two_floors(false);
    let above = Vec3::new(8.5, UPPER_Y, 3.5);
    let one = NavMesh::build(&mesh, &NavMeshConfig::default()).unwrap();
    assert_eq!(one.island_count(), 1);
    assert!(
        !one.is_navigable(above),
        "one floor: the upper floor is dropped"
    );
    assert!(one.is_navigable(Vec3::new(8.5, 0.0, 3.5)));
    let all = NavMesh::build(&mesh, &all_floors()).unwrap();
    assert_eq!(all.island_count(), 2);
    assert!(all.is_navigable(above));
    assert_eq!(
        all.geodesic_distance(Vec3::new(8.5, 0.0, 3.5), above),
        f32::INFINITY,
        "no stairs: no path"
    );
}

/// Both floors have the same wall (z ∈ [3, 3.1], x ∈ [6.8, 9]) with a 1 m gap at its east end,
/// so their corners coincide seen from above. From the ground floor north of the wall to the
/// upper floor north of it: round the ground-floor wall to the stairs, up, and through the
/// upper floor's gap, whose corners the search already reached, cheaper, on the ground floor.
/// Regression: polyanya, which prunes roots by position seen from above, found no path (∞) until
/// the layered mesh was sheared by height.
#[test]
fn stacked_walls_with_coinciding_corners_do_not_hide_the_path_upstairs() {
    let mut mesh = two_floors(true);
    let mut b = MeshBuilder { mesh };
    b.cuboid(Vec3::new(6.8, 0.0, 3.0), Vec3::new(9.0, 2.4, 3.1));
    b.cuboid(
        Vec3::new(6.8, UPPER_Y, 3.0),
        Vec3::new(9.0, UPPER_Y + 2.4, 3.1),
    );
    mesh = b.build();
    let nav = NavMesh::build(&mesh, &all_floors()).unwrap();
    let (start, goal) = (Vec3::new(8.0, 0.0, 5.0), Vec3::new(8.0, UPPER_Y, 5.0));
    let exact = nav.goal_field(goal).distance(&nav, start);
    let d = nav.geodesic_distance(start, goal);
    eprintln!("stacked walls: polyanya {d}, goal field {exact}");
    assert!(exact.is_finite() && exact > 15.0, "field {exact}");
    assert!(
        (d - exact).abs() <= 1e-3 * exact,
        "geodesic {d} vs exact {exact}"
    );
    let path = nav.shortest_path(start, goal).unwrap();
    let len: f32 = path.windows(2).map(|w| w[0].xz().distance(w[1].xz())).sum();
    assert!(
        (len - exact).abs() <= 0.01 * exact,
        "path {len} vs exact {exact}: {path:?}"
    );
    assert!((path.last().unwrap().y - UPPER_Y).abs() < 0.05);
}
