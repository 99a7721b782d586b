//! Integration tests of `pedsim`.

mod motion;
mod orca;
mod spawn;

use glam::Vec3;
use scene::{NavMesh, NavMeshConfig};

/// An L-shaped floor from three 2 m-wide quads: x ∈ [0, 6] × z ∈ [0, 2] plus x ∈ [4, 6] ×
/// z ∈ [2, 8]. The shortest path from (1, 1) to (5, 7) bends at the inner corner (4, 2).
pub fn l_floor() -> NavMesh {
    let v = |x: f32, z: f32| Vec3::new(x, 0.0, z);
    let verts = vec![
        v(0.0, 0.0), // 0
        v(4.0, 0.0), // 1
        v(4.0, 2.0), // 2
        v(0.0, 2.0), // 3
        v(6.0, 0.0), // 4
        v(6.0, 2.0), // 5
        v(6.0, 8.0), // 6
        v(4.0, 8.0), // 7
    ];
    let polys = vec![vec![0, 1, 2, 3], vec![1, 4, 5, 2], vec![2, 5, 6, 7]];
    NavMesh::from_polygons(verts, polys, &NavMeshConfig::default()).expect("l floor")
}

/// A straight corridor x ∈ [0, length] × z ∈ [0, width].
pub fn corridor(length: f32, width: f32) -> NavMesh {
    let v = |x: f32, z: f32| Vec3::new(x, 0.0, z);
    let verts = vec![v(0.0, 0.0), v(length, 0.0), v(length, width), v(0.0, width)];
    NavMesh::from_polygons(verts, vec![vec![0, 1, 2, 3]], &NavMeshConfig::default())
        .expect("corridor")
}

/// xz distance.
pub fn dist_xz(a: Vec3, b: Vec3) -> f32 {
    (a.x - b.x).hypot(a.z - b.z)
}
