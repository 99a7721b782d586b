//! The habitat test scene `simple_room.glb` (+Z up): floor slab top at 0.15 m, a closed
//! 2 × 2 × 2 m box, a table whose four 0.15 m legs stand 0.35 m apart (too close for the
//! 0.36 m agent) under a 1.4 m top the agent fits under.

use glam::{Vec2, Vec3};
use scene::{LoadConfig, NavMeshConfig, Scene, SceneConfig, UpAxis, load_mesh};

use crate::support::{around_discs, rel_err, simple_room_path};

const FLOOR_Y: f32 = 0.1535;
/// Leg cluster footprint (world xz after +Z → +Y): x ∈ [−0.075, 0.575], z ∈ [−0.575, 0.075].
const LEGS_MIN: Vec2 = Vec2::new(-0.075, -0.575);
const LEGS_MAX: Vec2 = Vec2::new(0.575, 0.075);

fn cfg() -> SceneConfig {
    SceneConfig {
        load: LoadConfig { up_axis: UpAxis::Z },
        navmesh: NavMeshConfig::default(),
    }
}

fn at(x: f32, z: f32) -> Vec3 {
    Vec3::new(x, FLOOR_Y, z)
}

#[test]
fn navmesh_lies_on_the_room_floor() {
    let mesh = load_mesh(simple_room_path(), &cfg().load).unwrap();
    assert_eq!(mesh.triangle_count(), 84);
    let (lo, hi) = mesh.bounds().unwrap();
    assert!(hi.y < 2.2 && lo.y > -0.1, "+Z up converted: {lo} {hi}");
    let scene = Scene::load(simple_room_path(), &cfg()).unwrap();
    let nav = &scene.navmesh;
    let (nlo, nhi) = nav.bounds();
    let r = 0.18;
    assert!(
        nlo.x >= lo.x + r - 0.05 && nhi.x <= hi.x - r + 0.05,
        "{nlo} {nhi}"
    );
    assert!(
        nlo.z >= lo.z + r - 0.05 && nhi.z <= hi.z - r + 0.05,
        "{nlo} {nhi}"
    );
    assert!(
        (nlo.y - FLOOR_Y).abs() < 0.02 && (nhi.y - FLOOR_Y).abs() < 0.02,
        "on the slab top"
    );
    assert_eq!(
        nav.island_count(),
        1,
        "only the floor island (the box inside is dropped)"
    );
    // floor eroded by r, minus the box and the leg cluster, both inflated by r
    let floor = (hi.x - lo.x - 2.0 * r) * (hi.z - lo.z - 2.0 * r);
    let inflated = |w: f32| w * w + 4.0 * w * r + std::f32::consts::PI * r * r;
    let want = floor - inflated(2.0) - inflated(0.65);
    let got = nav.navigable_area_m2();
    println!("navigable {got:.2} m², analytic {want:.2} m²");
    assert!(rel_err(got, want) < 0.02, "{got} vs {want}");
}

#[test]
fn table_legs_block_but_the_agent_fits_under_the_top() {
    let scene = Scene::load(simple_room_path(), &cfg()).unwrap();
    let nav = &scene.navmesh;
    let c = 0.5 * (LEGS_MIN + LEGS_MAX);
    assert!(!nav.is_navigable(at(c.x, c.y)), "inside the table's legs");
    assert!(!nav.is_navigable(at(0.0, 0.0)), "a leg");
    assert!(!nav.is_navigable(at(2.37, 1.39)), "inside the closed box");
    assert!(
        nav.is_navigable(at(0.85, 0.35)),
        "under the table top, clear of the legs"
    );
    assert!(nav.is_navigable(at(-3.0, 3.0)));
    assert!(
        !nav.is_navigable(at(-3.0, 3.0) + Vec3::Y),
        "1 m above the floor"
    );
}

#[test]
fn geodesic_around_the_table_corner_is_exact_within_one_percent() {
    let scene = Scene::load(simple_room_path(), &cfg()).unwrap();
    let nav = &scene.navmesh;
    // opposite sides of the leg cluster; the short way bends around its south-west corner
    let cases = [
        (Vec2::new(-1.0, 0.6), Vec2::new(1.2, -1.2)),
        (Vec2::new(-0.9, 0.3), Vec2::new(0.9, -1.3)),
    ];
    for (a, b) in cases {
        let corner = LEGS_MIN; // south-west (min x, min z)
        let want = around_discs(a, b, &[corner], 0.18);
        let got = nav.geodesic_distance(at(a.x, a.y), at(b.x, b.y));
        let e = rel_err(got, want);
        println!(
            "table {a} → {b}: navmesh {got:.4} exact {want:.4} straight {:.4} err {:.3}%",
            a.distance(b),
            100.0 * e
        );
        assert!(got > a.distance(b) + 0.01, "longer than the straight line");
        assert!(e < 0.01, "{got} vs {want} ({:.2}%)", 100.0 * e);
        assert!(
            scene
                .navmesh
                .shortest_path(at(a.x, a.y), at(b.x, b.y))
                .unwrap()
                .len()
                >= 3
        );
    }
    // line of sight: the legs block a ray at 0.5 m, the top blocks one at 1.13 m, none at 1.8 m
    let (a, b) = (at(-1.0, 0.0), at(1.5, 0.0));
    assert!(!scene.line_of_sight(a, b, 0.5));
    assert!(!scene.line_of_sight(a, b, 1.13 - FLOOR_Y));
    assert!(scene.line_of_sight(a, b, 1.8));
}
