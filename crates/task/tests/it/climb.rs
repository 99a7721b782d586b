//! SPL on a path that climbs (issue 17): `p` sums 3D distances between positions, as
//! habitat-lab does, so walking up a ramp is longer than its footprint.

use std::sync::Arc;

use glam::{Vec2, Vec3};
use scene::{Material, Scene, SceneConfig, SceneMesh};
use task::{Env, TaskConfig};

use crate::{FACING_PLUS_X, episode};

/// A 2 m wide strip along +x: flat at y = 0 for x ∈ [0, 2], a ramp up 1 m over x ∈ [2, 6]
/// (14°), flat at y = 1 for x ∈ [6, 10].
fn ramp_scene() -> Arc<Scene> {
    let y = |x: f32| ((x - 2.0) / 4.0).clamp(0.0, 1.0);
    let mut mesh = SceneMesh::default();
    let xs = [0.0f32, 2.0, 6.0, 10.0];
    for w in xs.windows(2) {
        let b = mesh.positions.len() as u32;
        for (x, z) in [(w[0], 0.0), (w[0], 2.0), (w[1], 0.0), (w[1], 2.0)] {
            mesh.positions.push(Vec3::new(x, y(x), z));
            mesh.colors.push([1.0; 4]);
            mesh.uvs.push(Vec2::ZERO);
        }
        mesh.indices.push([b, b + 1, b + 2]);
        mesh.indices.push([b + 2, b + 1, b + 3]);
        mesh.tri_material.extend([0, 0]);
    }
    mesh.materials.push(Material::default());
    Arc::new(Scene::from_mesh(mesh, &SceneConfig::default()).expect("ramp scene"))
}

#[test]
fn spl_path_length_counts_the_climb_up_a_ramp() {
    let (start, goal) = (Vec3::new(1.0, 0.0, 1.0), Vec3::new(8.0, 1.0, 1.0));
    let mut spec = episode("ramp", start, FACING_PLUS_X, goal, vec![]);
    spec.geodesic_distance_m = 7.0;
    let mut env = Env::new(TaskConfig::paper(), ramp_scene(), spec).unwrap();
    let (mut p3, mut p2) = (0.0f32, 0.0f32);
    let mut prev = env.pose().position;
    while !env.is_done() {
        env.step([1.0, 0.0]).unwrap();
        let q = env.pose().position;
        p3 += q.distance(prev);
        p2 += (q - prev).with_y(0.0).length();
        prev = q;
    }
    let m = env.metrics();
    assert!(m.success, "{m:?}");
    assert!(prev.y > 0.9, "ended at {prev}, not on the upper flat");
    // the ramp's 4 m footprint is √17 m long: 0.123 m more than the horizontal path
    assert!(
        p3 - p2 > 0.11 && p3 - p2 < 0.13,
        "3D {p3} vs horizontal {p2}"
    );
    assert!(
        (m.path_length_m - p3).abs() < 1e-4,
        "{} vs {p3}",
        m.path_length_m
    );
    assert!((m.spl - 7.0 / p3.max(7.0)).abs() < 1e-6, "spl {}", m.spl);
}
