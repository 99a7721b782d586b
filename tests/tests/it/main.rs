//! End-to-end tests across socnav's crates (one binary): the trajectory-log contract between
//! `task` and `encounters`, the shipped `data/hm3ds` dataset run through `task`, the ray-cast
//! sensor inside a `task::VecEnv`, `proximity`'s targets as `task` observes them, and a bounded
//! fuzz of the file loaders (scenes, episodes, checkpoints).

mod dataset;
mod fuzz;
mod proximity_targets;
mod sensor;

use std::sync::Arc;

use glam::{Vec2, Vec3};
use scene::{Material, Pose, Scene, SceneConfig, SceneMesh};
use task::{EpisodeSpec, PersonSpec};

/// The shipped procedural HM3D-S-style dataset.
pub const DATASET_ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../data/hm3ds");

/// A flat floor at y = 0 over the rectangle `(x0, z0)–(x1, z1)` (Recast erodes the walkable
/// area by the agent radius, 0.18 m).
pub fn floor_scene(x0: f32, z0: f32, x1: f32, z1: f32) -> Arc<Scene> {
    let mut mesh = SceneMesh::default();
    for (x, z) in [(x0, z0), (x0, z1), (x1, z0), (x1, z1)] {
        mesh.positions.push(Vec3::new(x, 0.0, z));
        mesh.colors.push([0.8, 0.8, 0.8, 1.0]);
        mesh.uvs.push(Vec2::ZERO);
    }
    // Counter-clockwise seen from above: normals +Y.
    mesh.indices.push([0, 1, 2]);
    mesh.indices.push([2, 1, 3]);
    mesh.tri_material.extend([0, 0]);
    mesh.materials.push(Material::default());
    let mut scene = Scene::from_mesh(mesh, &SceneConfig::default()).expect("floor scene");
    scene.name = "floor".into();
    Arc::new(scene)
}

/// Yaw whose forward is +x (forward = `(-sin yaw, 0, -cos yaw)`).
pub const FACING_PLUS_X: f32 = -std::f32::consts::FRAC_PI_2;

/// An episode on the `floor` scene.
pub fn floor_episode(
    id: &str,
    start: Vec3,
    yaw: f32,
    goal: Vec3,
    people: Vec<PersonSpec>,
) -> EpisodeSpec {
    EpisodeSpec {
        episode_id: id.into(),
        scene_id: "floor".into(),
        start: Pose::new(start, yaw),
        goal,
        geodesic_distance_m: 0.0,
        people,
    }
}
