//! Scene meshes (glTF/OBJ), the navmesh of one floor, geodesics and procedural houses.
//!
//! Must not know: rendering (wgpu), learning (candle), people or the task.
//! Coordinates: world metres, +Y up, forward −Z (habitat), at every public boundary.

pub mod mesh;
pub mod pose;

pub use mesh::{Material, SceneMesh, Texture};
pub use pose::{Pose, forward_from_yaw, wrap_angle, yaw_from_direction};
