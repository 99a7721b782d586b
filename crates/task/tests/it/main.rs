//! Integration tests of `task`.

mod agents;
mod climb;
mod determinism;
mod env;
mod logs;
mod planner;
mod reference;
mod validation;
mod vec_env;

use std::sync::Arc;

use glam::{Vec2, Vec3};
use scene::{Material, Pose, Scene, SceneConfig, SceneMesh};
use task::{EpisodeSpec, PersonSpec};

/// A flat floor made of axis-aligned rectangles `(x0, z0, x1, z1)` at y = 0 (Recast erodes
/// the walkable area by the agent radius, 0.18 m).
pub fn floor_scene(rects: &[(f32, f32, f32, f32)]) -> Arc<Scene> {
    floor_scene_with(rects, &SceneConfig::default())
}

/// [`floor_scene`] with a scene config (e.g. keeping every floor island).
pub fn floor_scene_with(rects: &[(f32, f32, f32, f32)], cfg: &SceneConfig) -> Arc<Scene> {
    let mut mesh = SceneMesh::default();
    for &(x0, z0, x1, z1) in rects {
        let b = mesh.positions.len() as u32;
        for (x, z) in [(x0, z0), (x0, z1), (x1, z0), (x1, z1)] {
            mesh.positions.push(Vec3::new(x, 0.0, z));
            mesh.colors.push([1.0; 4]);
            mesh.uvs.push(Vec2::ZERO);
        }
        // Normals +Y.
        mesh.indices.push([b, b + 1, b + 2]);
        mesh.indices.push([b + 2, b + 1, b + 3]);
        mesh.tri_material.extend([0, 0]);
    }
    mesh.materials.push(Material::default());
    Arc::new(Scene::from_mesh(mesh, cfg).expect("floor scene"))
}

/// A 12 m × 2 m corridor along +x (walkable z ∈ [0.18, 1.82] after erosion).
pub fn corridor() -> Arc<Scene> {
    floor_scene(&[(0.0, 0.0, 12.0, 2.0)])
}

/// Yaw whose forward is +x.
pub const FACING_PLUS_X: f32 = -std::f32::consts::FRAC_PI_2;

/// An episode in `scene` from `start` (yaw) to `goal` with `people`.
pub fn episode(
    id: &str,
    start: Vec3,
    yaw: f32,
    goal: Vec3,
    people: Vec<PersonSpec>,
) -> EpisodeSpec {
    EpisodeSpec {
        episode_id: id.into(),
        scene_id: "test".into(),
        start: Pose::new(start, yaw),
        goal,
        geodesic_distance_m: 0.0,
        people,
    }
}

/// xz distance.
pub fn dist_xz(a: Vec3, b: Vec3) -> f32 {
    (a.x - b.x).hypot(a.z - b.z)
}
