//! Helpers: analytic meshes built from boxes, exact shortest paths around convex obstacles.

use std::path::{Path, PathBuf};

use glam::{Vec2, Vec3};
use scene::{Material, SceneMesh};

pub fn simple_room_path() -> &'static Path {
    Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/data/scenes/simple_room.glb"
    ))
}

/// A fresh directory under the system temp dir for one test.
pub fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("scene-it-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[derive(Default)]
pub struct MeshBuilder {
    pub mesh: SceneMesh,
}

impl MeshBuilder {
    fn quad(&mut self, p: [Vec3; 4], normal: Vec3) {
        let v0 = self.mesh.positions.len() as u32;
        let n = (p[1] - p[0]).cross(p[2] - p[0]);
        let order = if n.dot(normal) >= 0.0 {
            p
        } else {
            [p[0], p[3], p[2], p[1]]
        };
        for q in order {
            self.mesh.positions.push(q);
            self.mesh.colors.push([1.0; 4]);
            self.mesh.uvs.push(Vec2::ZERO);
        }
        self.mesh.indices.push([v0, v0 + 1, v0 + 2]);
        self.mesh.indices.push([v0, v0 + 2, v0 + 3]);
        self.mesh.tri_material.extend([0, 0]);
    }
    /// Upward floor quad at y = 0.
    pub fn floor(&mut self, x0: f32, z0: f32, x1: f32, z1: f32) -> &mut Self {
        let v = |x, z| Vec3::new(x, 0.0, z);
        self.quad([v(x0, z0), v(x1, z0), v(x1, z1), v(x0, z1)], Vec3::Y);
        self
    }
    /// Closed axis-aligned box.
    pub fn cuboid(&mut self, lo: Vec3, hi: Vec3) -> &mut Self {
        let v = Vec3::new;
        let (x0, y0, z0, x1, y1, z1) = (lo.x, lo.y, lo.z, hi.x, hi.y, hi.z);
        self.quad(
            [v(x0, y1, z0), v(x1, y1, z0), v(x1, y1, z1), v(x0, y1, z1)],
            Vec3::Y,
        );
        self.quad(
            [v(x0, y0, z0), v(x1, y0, z0), v(x1, y0, z1), v(x0, y0, z1)],
            Vec3::NEG_Y,
        );
        self.quad(
            [v(x0, y0, z0), v(x1, y0, z0), v(x1, y1, z0), v(x0, y1, z0)],
            Vec3::NEG_Z,
        );
        self.quad(
            [v(x0, y0, z1), v(x1, y0, z1), v(x1, y1, z1), v(x0, y1, z1)],
            Vec3::Z,
        );
        self.quad(
            [v(x0, y0, z0), v(x0, y0, z1), v(x0, y1, z1), v(x0, y1, z0)],
            Vec3::NEG_X,
        );
        self.quad(
            [v(x1, y0, z0), v(x1, y0, z1), v(x1, y1, z1), v(x1, y1, z0)],
            Vec3::X,
        );
        self
    }
    /// A 2.5 m wall, `t` thick, over the xz rectangle.
    pub fn wall(&mut self, x0: f32, z0: f32, x1: f32, z1: f32) -> &mut Self {
        self.cuboid(Vec3::new(x0, 0.0, z0), Vec3::new(x1, 2.5, z1))
    }
    /// Upward height field `y = h(x, z)` over the xz rectangle, one vertex every `step` metres.
    pub fn terrain(
        &mut self,
        (x0, z0, x1, z1): (f32, f32, f32, f32),
        step: f32,
        h: impl Fn(f32, f32) -> f32,
    ) -> &mut Self {
        let (nx, nz) = (
            ((x1 - x0) / step).round() as u32,
            ((z1 - z0) / step).round() as u32,
        );
        let v = |i: u32, k: u32| {
            let (x, z) = (x0 + i as f32 * step, z0 + k as f32 * step);
            Vec3::new(x, h(x, z), z)
        };
        for k in 0..nz {
            for i in 0..nx {
                self.quad(
                    [v(i, k), v(i + 1, k), v(i + 1, k + 1), v(i, k + 1)],
                    Vec3::Y,
                );
            }
        }
        self
    }
    pub fn build(&mut self) -> SceneMesh {
        let mut m = std::mem::take(&mut self.mesh);
        m.materials.push(Material::default());
        m
    }
}

/// Exact shortest path length from `a` to `b` around a convex obstacle given as the discs
/// of radius `r` about `centers` (the Minkowski sum of a convex corner set and the agent disc):
/// the taut string is the convex hull chain of {a, b, discs} that avoids the segment ab.
/// Valid when segment ab does not cross the other walls (checked by the caller's layout).
pub fn around_discs(a: Vec2, b: Vec2, centers: &[Vec2], r: f32) -> f32 {
    let mut pts: Vec<[f64; 2]> = vec![[a.x as f64, a.y as f64], [b.x as f64, b.y as f64]];
    let n = 20_000;
    for c in centers {
        for k in 0..n {
            let t = k as f64 / n as f64 * std::f64::consts::TAU;
            // circumscribed polygon vertices (radius r / cos(π/n)): never shorter than the arc
            let rr = r as f64 / (std::f64::consts::PI / n as f64).cos();
            pts.push([c.x as f64 + rr * t.cos(), c.y as f64 + rr * t.sin()]);
        }
    }
    let hull = convex_hull(pts);
    let per: f64 = (0..hull.len())
        .map(|i| dist(hull[i], hull[(i + 1) % hull.len()]))
        .sum();
    // a and b must both be hull vertices and adjacent (the segment ab is one hull edge)
    (per - dist([a.x as f64, a.y as f64], [b.x as f64, b.y as f64])) as f32
}

fn dist(p: [f64; 2], q: [f64; 2]) -> f64 {
    ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt()
}

fn convex_hull(mut p: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
    p.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut lower: Vec<[f64; 2]> = Vec::new();
    for &q in &p {
        while lower.len() >= 2 && cross(lower[lower.len() - 2], lower[lower.len() - 1], q) <= 0.0 {
            lower.pop();
        }
        lower.push(q);
    }
    let mut upper: Vec<[f64; 2]> = Vec::new();
    for &q in p.iter().rev() {
        while upper.len() >= 2 && cross(upper[upper.len() - 2], upper[upper.len() - 1], q) <= 0.0 {
            upper.pop();
        }
        upper.push(q);
    }
    lower.pop();
    upper.pop();
    lower.extend(upper);
    lower
}

/// Relative error `|got − want| / want`.
pub fn rel_err(got: f32, want: f32) -> f32 {
    (got - want).abs() / want
}
