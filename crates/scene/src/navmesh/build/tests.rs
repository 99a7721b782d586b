use super::*;

fn sq(x0: f32, z0: f32, s: f32, base: u32) -> (Vec<Vec3>, Vec<u32>) {
    let v = vec![
        Vec3::new(x0, 0.0, z0),
        Vec3::new(x0 + s, 0.0, z0),
        Vec3::new(x0 + s, 0.0, z0 + s),
        Vec3::new(x0, 0.0, z0 + s),
    ];
    (v, (base..base + 4).collect())
}

#[test]
fn convex_overlap_separates_touching_and_disjoint_squares() {
    let (mut v, a) = sq(0.0, 0.0, 1.0, 0);
    for (x, want) in [(0.5, true), (1.0, false), (2.0, false), (-0.99, true)] {
        let (w, b) = sq(x, 0.2, 1.0, 4);
        v.truncate(4);
        v.extend(w);
        assert_eq!(convex_overlap(&v, &a, &b), want, "offset {x}");
    }
}

#[test]
fn polygons_given_clockwise_are_reoriented_and_split_into_islands() {
    let (mut v, a) = sq(0.0, 0.0, 2.0, 0);
    let (w, mut b) = sq(5.0, 0.0, 1.0, 4);
    v.extend(w);
    b.reverse(); // clockwise
    let cfg = NavMeshConfig {
        keep_all_floor_islands: true,
        ..NavMeshConfig::default()
    };
    let nav = NavMesh::from_polygons(v, vec![a, b], &cfg).unwrap();
    assert_eq!(nav.island_count(), 2);
    assert_eq!(
        nav.largest_island(),
        nav.island_of(Vec3::new(1.0, 0.0, 1.0)).unwrap()
    );
    assert!((nav.navigable_area_m2() - 5.0).abs() < 1e-5);
    assert!(nav.is_navigable(Vec3::new(5.5, 0.0, 0.5)));
    assert_eq!(
        nav.geodesic_distance(Vec3::new(1.0, 0.0, 1.0), Vec3::new(5.5, 0.0, 0.5)),
        f32::INFINITY
    );
    assert!(
        (nav.geodesic_distance(Vec3::new(0.1, 0.0, 0.1), Vec3::new(1.9, 0.0, 1.9))
            - 1.8 * 2f32.sqrt())
        .abs()
            < 1e-5
    );
    assert_eq!(nav.boundary_edges().len(), 8);
}
