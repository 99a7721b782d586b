//! A loaded scene: its mesh, its navmesh and a triangle grid for line-of-sight queries.

use std::path::Path;

use glam::{Vec2, Vec3, Vec3Swizzles};

use crate::error::Result;
use crate::load::{LoadConfig, load_mesh};
use crate::mesh::SceneMesh;
use crate::navmesh::{NavMesh, NavMeshConfig};
use crate::procedural::{HouseConfig, Room, generate_house};

/// How to load a scene and build its navmesh.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct SceneConfig {
    /// File reading (up axis).
    pub load: LoadConfig,
    /// Navmesh build for the agent cylinder.
    pub navmesh: NavMeshConfig,
}

/// Mesh + navmesh (+ an acceleration grid for [`Scene::line_of_sight`]).
#[derive(Debug, Clone)]
pub struct Scene {
    /// World-space triangles (+Y up) with materials, for the renderer.
    pub mesh: SceneMesh,
    /// The floor's navmesh.
    pub navmesh: NavMesh,
    /// Named rooms (procedural houses only; empty for loaded files).
    pub rooms: Vec<Room>,
    /// Where the scene came from (file path or `procedural:SEED`).
    pub name: String,
    los: TriGrid,
}

impl Scene {
    /// Loads a `.glb`/`.gltf`/`.obj` file and builds its navmesh; errors name the file.
    pub fn load(path: &Path, cfg: &SceneConfig) -> Result<Scene> {
        let mesh = load_mesh(path, &cfg.load)?;
        let name = path.display().to_string();
        let mut s = Self::from_mesh(mesh, cfg).map_err(|e| e.with_scene(&name))?;
        s.name = name;
        Ok(s)
    }

    /// Builds the navmesh and line-of-sight grid of a mesh already in world space (+Y up).
    pub fn from_mesh(mesh: SceneMesh, cfg: &SceneConfig) -> Result<Scene> {
        let navmesh = NavMesh::build(&mesh, &cfg.navmesh)?;
        let los = TriGrid::build(&mesh);
        Ok(Scene {
            mesh,
            navmesh,
            rooms: Vec::new(),
            name: "mesh".into(),
            los,
        })
    }

    /// Generates procedural house `seed` and builds its navmesh.
    pub fn procedural(seed: u64, house: &HouseConfig, cfg: &SceneConfig) -> Result<Scene> {
        let h = generate_house(seed, house);
        let name = format!("procedural:{seed}");
        let mut s = Self::from_mesh(h.mesh, cfg).map_err(|e| e.with_scene(&name))?;
        s.rooms = h.rooms;
        s.name = name;
        Ok(s)
    }

    /// Is the segment between floor points `a` and `b`, raised by `height_m`, free of scene
    /// triangles? (Both ends excluded by 1e-4 of the segment, so touching surfaces count as
    /// visible.)
    pub fn line_of_sight(&self, a: Vec3, b: Vec3, height_m: f32) -> bool {
        let up = Vec3::new(0.0, height_m, 0.0);
        !self.los.segment_hits(&self.mesh, a + up, b + up)
    }
}

/// Uniform xz grid of triangle indices, with each triangle's y range for quick rejects.
#[derive(Debug, Clone)]
struct TriGrid {
    origin: Vec2,
    cell: f32,
    nx: u32,
    nz: u32,
    starts: Vec<u32>,
    items: Vec<u32>,
    y_range: Vec<(f32, f32)>,
}

impl TriGrid {
    fn build(mesh: &SceneMesh) -> TriGrid {
        let (lo, hi) = mesh
            .bounds()
            .map(|(lo, hi)| (lo.xz(), hi.xz()))
            .unwrap_or((Vec2::ZERO, Vec2::ONE));
        let ext = (hi - lo).max(Vec2::splat(1e-3));
        let cell = 0.5f32.max((ext.x * ext.y / 40_000.0).sqrt());
        let nx = (ext.x / cell).ceil() as u32 + 1;
        let nz = (ext.y / cell).ceil() as u32 + 1;
        let origin = lo - Vec2::splat(1e-3);
        let tri_range = |t: usize| {
            let [a, b, c] = mesh.triangle(t);
            let mn = a.min(b).min(c);
            let mx = a.max(b).max(c);
            let c0 = ((mn.xz() - origin) / cell).floor().max(Vec2::ZERO);
            let c1 = ((mx.xz() - origin) / cell).floor();
            (
                c0.x as u32,
                c0.y as u32,
                (c1.x.max(0.0) as u32).min(nx - 1),
                (c1.y.max(0.0) as u32).min(nz - 1),
                (mn.y, mx.y),
            )
        };
        let y_range = (0..mesh.triangle_count()).map(|t| tri_range(t).4).collect();
        let (starts, items) = crate::navmesh::cell_lists((nx, nz), mesh.triangle_count(), |t| {
            let (x0, z0, x1, z1, _) = tri_range(t);
            (x0, z0, x1, z1)
        });
        TriGrid {
            origin,
            cell,
            nx,
            nz,
            starts,
            items,
            y_range,
        }
    }

    fn segment_hits(&self, mesh: &SceneMesh, p0: Vec3, p1: Vec3) -> bool {
        let (ylo, yhi) = (p0.y.min(p1.y), p0.y.max(p1.y));
        let d = p1 - p0;
        // 2D DDA over the cells the segment crosses (clipped to the grid)
        let a = (p0.xz() - self.origin) / self.cell;
        let b = (p1.xz() - self.origin) / self.cell;
        let dir = b - a;
        let steps = (dir.x.abs().ceil() + dir.y.abs().ceil()) as usize + 2;
        let mut x = a.x.floor() as i64;
        let mut z = a.y.floor() as i64;
        let (ex, ez) = (b.x.floor() as i64, b.y.floor() as i64);
        let sx = if dir.x > 0.0 { 1 } else { -1 };
        let sz = if dir.y > 0.0 { 1 } else { -1 };
        let inv = Vec2::new(
            if dir.x != 0.0 {
                1.0 / dir.x.abs()
            } else {
                f32::INFINITY
            },
            if dir.y != 0.0 {
                1.0 / dir.y.abs()
            } else {
                f32::INFINITY
            },
        );
        let fx = if dir.x > 0.0 {
            x as f32 + 1.0 - a.x
        } else {
            a.x - x as f32
        };
        let fz = if dir.y > 0.0 {
            z as f32 + 1.0 - a.y
        } else {
            a.y - z as f32
        };
        let mut tmax = Vec2::new(fx * inv.x, fz * inv.y);
        for _ in 0..steps.max(1) {
            if x >= 0 && z >= 0 && (x as u32) < self.nx && (z as u32) < self.nz {
                let c = (z as u32 * self.nx + x as u32) as usize;
                for &t in &self.items[self.starts[c] as usize..self.starts[c + 1] as usize] {
                    let (ty0, ty1) = self.y_range[t as usize];
                    if ty1 < ylo || ty0 > yhi {
                        continue;
                    }
                    if segment_triangle(p0, d, mesh.triangle(t as usize)) {
                        return true;
                    }
                }
            }
            if x == ex && z == ez {
                break;
            }
            if tmax.x < tmax.y {
                x += sx;
                tmax.x += inv.x;
            } else {
                z += sz;
                tmax.y += inv.y;
            }
        }
        false
    }
}

/// Möller–Trumbore, two-sided, hit strictly inside the segment `p0 + t·d`, `t ∈ (1e-4, 1 − 1e-4)`.
#[inline]
fn segment_triangle(p0: Vec3, d: Vec3, [a, b, c]: [Vec3; 3]) -> bool {
    let e1 = b - a;
    let e2 = c - a;
    let pv = d.cross(e2);
    let det = e1.dot(pv);
    if det.abs() < 1e-12 {
        return false;
    }
    let inv = 1.0 / det;
    let tv = p0 - a;
    let u = tv.dot(pv) * inv;
    if !(0.0..=1.0).contains(&u) {
        return false;
    }
    let qv = tv.cross(e1);
    let v = d.dot(qv) * inv;
    if v < 0.0 || u + v > 1.0 {
        return false;
    }
    let t = e2.dot(qv) * inv;
    t > 1e-4 && t < 1.0 - 1e-4
}
