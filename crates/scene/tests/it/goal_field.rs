//! `NavMesh::goal_field` (exact one-to-all distances to a goal) against polyanya's
//! point-to-point `geodesic_distance`, the reference.

use glam::{Vec3, Vec3Swizzles};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use scene::{HouseConfig, NavMesh, NavMeshConfig, Scene, SceneConfig};

use crate::support::simple_room_path;

#[derive(Default)]
struct Stats {
    points: usize,
    infinite: usize,
    max_abs_err: f32,
    goals: usize,
    candidates: usize,
}

fn close(got: f32, want: f32) -> bool {
    if want.is_infinite() || got.is_infinite() {
        return got == want;
    }
    (got - want).abs() <= 1e-3 + 1e-3 * want.abs()
}

/// Query points for one goal: random navigable points (every island), points of the goal's
/// polygon, polygon corners and edge midpoints (boundaries), and off-mesh points.
fn query_points(nav: &NavMesh, goal: Vec3, rng: &mut ChaCha8Rng, n: usize) -> Vec<Vec3> {
    let mut pts: Vec<Vec3> = (0..n).map(|_| nav.sample_navigable(rng, false)).collect();
    if let Some(gp) = nav.locate(goal) {
        let corners: Vec<Vec3> = nav.polygon(gp).collect();
        for (i, &c) in corners.iter().enumerate() {
            let d = corners[(i + 1) % corners.len()];
            pts.push(c);
            pts.push(0.5 * (c + d));
            pts.push(goal.lerp(c, rng.random::<f32>()));
        }
    }
    for _ in 0..n / 4 {
        let pi = rng.random_range(0..nav.polygon_count());
        let corners: Vec<Vec3> = nav.polygon(pi).collect();
        let k = rng.random_range(0..corners.len());
        let (c, d) = (corners[k], corners[(k + 1) % corners.len()]);
        pts.push(c);
        pts.push(c.lerp(d, rng.random::<f32>()));
    }
    let (lo, hi) = nav.bounds();
    for _ in 0..n / 8 {
        pts.push(Vec3::new(
            rng.random_range(lo.x - 0.5..hi.x + 0.5),
            lo.y,
            rng.random_range(lo.z - 0.5..hi.z + 0.5),
        ));
    }
    pts
}

fn check_goal(nav: &NavMesh, goal: Vec3, rng: &mut ChaCha8Rng, n: usize, st: &mut Stats) {
    let field = nav.goal_field(goal);
    st.candidates += field.candidate_count();
    st.goals += 1;
    for p in query_points(nav, field.goal(), rng, n) {
        let want = nav.geodesic_distance(p, goal);
        let got = field.distance(nav, p);
        if !close(got, want) {
            // diagnostics: the reference path's corners and the field's candidates rooted there
            for w in nav.shortest_path(p, goal).unwrap_or_default() {
                let roots: Vec<_> = field
                    .debug_candidates()
                    .into_iter()
                    .filter(|c| c.1.distance(w.xz()) < 1e-4)
                    .collect();
                println!(
                    "corner {w}: polyanya {} field {} candidates rooted here {roots:?}",
                    nav.geodesic_distance(w, goal),
                    field.distance(nav, w)
                );
            }
        }
        assert!(
            close(got, want),
            "goal {goal} point {p}: field {got} vs polyanya {want} (polygon {:?})",
            nav.locate(p)
        );
        st.points += 1;
        if want.is_infinite() {
            st.infinite += 1;
        } else {
            st.max_abs_err = st.max_abs_err.max((got - want).abs());
        }
    }
}

/// `nav`'s polygons again (vertices welded by position) plus a 1 m square 2 m beyond its bounds.
fn with_island(nav: &NavMesh) -> NavMesh {
    let mut verts: Vec<Vec3> = Vec::new();
    let mut polys = Vec::new();
    let index = |v: Vec3, verts: &mut Vec<Vec3>| match verts.iter().position(|&w| w == v) {
        Some(i) => i as u32,
        None => {
            verts.push(v);
            verts.len() as u32 - 1
        }
    };
    for pi in 0..nav.polygon_count() {
        polys.push(nav.polygon(pi).map(|v| index(v, &mut verts)).collect());
    }
    let (_, hi) = nav.bounds();
    let base = verts.len() as u32;
    for (dx, dz) in [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)] {
        verts.push(Vec3::new(hi.x + 2.0 + dx, hi.y, hi.z + 2.0 + dz));
    }
    polys.push((base..base + 4).collect());
    let cfg = NavMeshConfig {
        keep_all_floor_islands: true,
        ..NavMeshConfig::default()
    };
    NavMesh::from_polygons(verts, polys, &cfg).unwrap()
}

/// Goals: random points, a polygon corner (a boundary vertex) and an edge midpoint.
fn goals(nav: &NavMesh, rng: &mut ChaCha8Rng, n: usize) -> Vec<Vec3> {
    let mut g: Vec<Vec3> = (0..n).map(|_| nav.sample_navigable(rng, true)).collect();
    let pi = rng.random_range(0..nav.polygon_count());
    let corners: Vec<Vec3> = nav.polygon(pi).collect();
    g.push(corners[0]);
    g.push(0.5 * (corners[1] + corners[2]));
    g
}

#[test]
fn goal_field_matches_polyanya_on_procedural_houses() {
    let mut st = Stats::default();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let all_islands = SceneConfig {
        navmesh: NavMeshConfig {
            keep_all_floor_islands: true,
            ..NavMeshConfig::default()
        },
        ..SceneConfig::default()
    };
    for seed in 0..12u64 {
        let cfg = if seed % 2 == 0 {
            all_islands.clone()
        } else {
            SceneConfig::default()
        };
        let scene = Scene::procedural(seed, &HouseConfig::default(), &cfg).unwrap();
        let nav = &scene.navmesh;
        for goal in goals(nav, &mut rng, 4) {
            check_goal(nav, goal, &mut rng, 200, &mut st);
        }
    }
    // a house plus a disjoint square: unreachable points must be ∞ in both
    let house = Scene::procedural(3, &HouseConfig::default(), &SceneConfig::default()).unwrap();
    let nav = with_island(&house.navmesh);
    assert_eq!(nav.island_count(), 2);
    for goal in goals(&nav, &mut rng, 3) {
        check_goal(&nav, goal, &mut rng, 300, &mut st);
    }
    assert!(st.infinite > 20, "{} unreachable points", st.infinite);
    println!(
        "goal field vs polyanya, 12 houses: {} points ({} unreachable), max |err| {:.2e} m, {:.0} candidates a goal",
        st.points,
        st.infinite,
        st.max_abs_err,
        st.candidates as f32 / st.goals as f32
    );
    assert!(st.points > 10_000);
}

#[test]
fn goal_field_matches_polyanya_on_simple_room() {
    let cfg = SceneConfig {
        load: scene::LoadConfig {
            up_axis: scene::UpAxis::Z,
        },
        navmesh: NavMeshConfig::default(),
    };
    let scene = Scene::load(simple_room_path(), &cfg).unwrap();
    let nav = &scene.navmesh;
    let mut st = Stats::default();
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    for goal in goals(nav, &mut rng, 6) {
        check_goal(nav, goal, &mut rng, 250, &mut st);
    }
    println!(
        "goal field vs polyanya, simple_room: {} points, max |err| {:.2e} m",
        st.points, st.max_abs_err
    );
    assert!(st.points > 1500);
}

/// Two squares joined by a corridor around a wall, plus a disjoint island: bends at two
/// corners, and ∞ on the island.
#[test]
fn goal_field_bends_around_corners_and_is_infinite_across_islands() {
    // U shape: left leg x∈[0,1] z∈[0,3], bottom z∈[2,3] x∈[0,3], right leg x∈[2,3] z∈[0,3]
    let v = |x: f32, z: f32| Vec3::new(x, 0.0, z);
    let verts = vec![
        v(0.0, 0.0),
        v(1.0, 0.0),
        v(1.0, 2.0),
        v(0.0, 2.0),
        v(0.0, 3.0),
        v(1.0, 3.0),
        v(2.0, 2.0),
        v(2.0, 3.0),
        v(3.0, 2.0),
        v(3.0, 3.0),
        v(2.0, 0.0),
        v(3.0, 0.0),
        // island
        v(5.0, 0.0),
        v(6.0, 0.0),
        v(6.0, 1.0),
        v(5.0, 1.0),
    ];
    let polys = vec![
        vec![0, 1, 2, 3],
        vec![3, 2, 5, 4],
        vec![2, 6, 7, 5],
        vec![6, 8, 9, 7],
        vec![10, 11, 8, 6],
        vec![12, 13, 14, 15],
    ];
    let cfg = NavMeshConfig {
        keep_all_floor_islands: true,
        ..NavMeshConfig::default()
    };
    let nav = NavMesh::from_polygons(verts, polys, &cfg).unwrap();
    let goal = v(0.5, 0.5);
    let field = nav.goal_field(goal);
    let p = v(2.5, 0.5);
    // taut string: (0.5,0.5) → (1,2) → (2,2) → (2.5,0.5)
    let want = 2.0 * (0.5f32 * 0.5 + 1.5 * 1.5).sqrt() + 1.0;
    assert!((field.distance(&nav, p) - want).abs() < 1e-5);
    assert!((nav.geodesic_distance(p, goal) - want).abs() < 1e-3);
    assert_eq!(field.distance(&nav, v(5.5, 0.5)), f32::INFINITY);
    assert!(
        (field.distance(&nav, v(0.9, 1.9)) - v(0.9, 1.9).xz().distance(goal.xz())).abs() < 1e-6
    );
    assert_eq!(field.distance(&nav, goal), 0.0);
}
