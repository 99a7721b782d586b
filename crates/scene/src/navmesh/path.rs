//! Path queries through polyanya: geodesic distances and shortest paths.

use glam::{Vec2, Vec3, Vec3Swizzles};

use super::NavMesh;

impl NavMesh {
    /// them (points exactly on a boundary).
    fn path_ends(&self, a: Vec3, b: Vec3) -> Option<((Vec3, usize), (Vec3, usize))> {
        let sa = self.snap_with_polygon(a)?;
        let sb = self.snap_with_polygon(b)?;
        if self.polys[sa.1].island != self.polys[sb.1].island {
            return None;
        }
        Some((sa, sb))
    }

    fn polyanya_point(&self, (p, pi): (Vec3, usize)) -> Vec2 {
        let q = p.xz();
        if self.pathfinder.point_in_mesh(q) {
            return q;
        }
        let poly = &self.polys[pi];
        let mut c = Vec2::ZERO;
        for k in 0..poly.count {
            c += self.pv(poly, k).xz();
        }
        c /= poly.count as f32;
        let d = c - q;
        let len = d.length();
        if len < 1e-6 {
            return q;
        }
        q + d * (1e-3 / len).min(1.0)
    }

    /// Geodesic (shortest walkable) distance between `a` and `b` after snapping both to the
    /// navmesh; `f32::INFINITY` across islands or when no path exists.
    pub fn geodesic_distance(&self, a: Vec3, b: Vec3) -> f32 {
        let Some((sa, sb)) = self.path_ends(a, b) else {
            return f32::INFINITY;
        };
        if sa.1 == sb.1 {
            return sa.0.xz().distance(sb.0.xz());
        }
        let (pa, pb) = (self.polyanya_point(sa), self.polyanya_point(sb));
        match self.pathfinder.path(pa, pb) {
            Some(path) => path.length,
            None => f32::INFINITY,
        }
    }

    /// Shortest path from `a` to `b` as waypoints on the navmesh, starting at snapped `a` and
    /// ending at snapped `b`; `None` across islands.
    pub fn shortest_path(&self, a: Vec3, b: Vec3) -> Option<Vec<Vec3>> {
        let (sa, sb) = self.path_ends(a, b)?;
        if sa.1 == sb.1 {
            return Some(vec![sa.0, sb.0]);
        }
        let (pa, pb) = (self.polyanya_point(sa), self.polyanya_point(sb));
        let path = self.pathfinder.path(pa, pb)?;
        let mut out = Vec::with_capacity(path.path.len() + 1);
        out.push(sa.0);
        let n = path.path.len();
        for (k, w) in path.path.iter().enumerate() {
            if k + 1 == n {
                out.push(sb.0);
            } else {
                let w3 = Vec3::new(w.x, sa.0.y, w.y);
                out.push(self.snap(w3).unwrap_or(w3));
            }
        }
        if out.len() == 1 {
            out.push(sb.0);
        }
        Some(out)
    }
}
