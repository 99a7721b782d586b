//! Scene meshes (glTF/OBJ), the navmesh of one floor, geodesics and procedural houses.
//!
//! Must not know: rendering (wgpu), learning (candle), people or the task.
//! Coordinates: world metres, +Y up, forward −Z (habitat), at every public boundary.
//!
//! - [`load_mesh`] reads `.glb`/`.gltf`/`.obj` into a world-space [`SceneMesh`].
//! - [`NavMesh::build`] makes the walkable floor for the agent cylinder (Recast → polygons →
//!   polyanya) and answers `is_navigable`, `snap`, `geodesic_distance`, `shortest_path`,
//!   `sample_navigable`, `try_step` (sliding), islands; [`NavMesh::goal_field`] builds an
//!   exact distance field to one goal ([`GoalField`], ~40× faster per query than polyanya).
//! - [`Scene`] bundles a mesh, its navmesh and a triangle grid for [`Scene::line_of_sight`].
//! - [`generate_house`] makes seeded apartments; [`write_glb`] writes any mesh as `.glb`.

pub mod error;
pub mod gltf_write;
pub mod load;
pub mod mesh;
pub mod navmesh;
pub mod pose;
pub mod procedural;
mod scene;

pub use error::{Result, SceneError};
pub use gltf_write::{glb_bytes, mesh_hash, write_glb};
pub use load::{LoadConfig, UpAxis, load_mesh};
pub use mesh::{Material, SceneMesh, Texture};
pub use navmesh::{GoalField, NavMesh, NavMeshConfig, StepResult};
pub use pose::{Pose, forward_from_yaw, wrap_angle, yaw_from_direction};
pub use procedural::{Doorway, House, HouseConfig, Room, generate_house};
pub use scene::{Scene, SceneConfig};
