//! Path queries through polyanya: geodesic distances and shortest paths.

use glam::{Vec2, Vec3, Vec3Swizzles};

use super::{NONE, NavMesh};

impl NavMesh {
    /// Both ends snapped to the navmesh with their polygons; `None` across islands.
    fn path_ends(&self, a: Vec3, b: Vec3) -> Option<((Vec3, usize), (Vec3, usize))> {
        let sa = self.snap_with_polygon(a)?;
        let sb = self.snap_with_polygon(b)?;
        if self.polys[sa.1].island != self.polys[sb.1].island {
            return None;
        }
        Some((sa, sb))
    }

    /// The point for polyanya: the snapped point, nudged into its polygon if polyanya misses it
    /// (a point exactly on a boundary). On a mesh whose polygons overlap seen from above (floors
    /// joined by stairs) it also names the polygon, so the search starts on the right floor.
    fn polyanya_point(&self, (p, pi): (Vec3, usize)) -> polyanya::Coords {
        let q = p.xz();
        let poly = &self.polys[pi];
        let mut c = Vec2::ZERO;
        for k in 0..poly.count {
            c += self.pv(poly, k).xz();
        }
        c /= poly.count as f32;
        let d = c - q;
        let len = d.length();
        let nudged = if len < 1e-6 {
            q
        } else {
            q + d * (1e-3 / len).min(1.0)
        };
        if self.layered {
            // unmerged polyanya mesh: its polygon i is ours
            for pt in [q, nudged] {
                if let Some(c) = self
                    .pathfinder
                    .get_closest_points_on_layers(pt, Default::default())
                    .into_iter()
                    .find(|c| c.polygon() == pi as u32 && c.position() == pt)
                {
                    return c;
                }
            }
            return nudged.into();
        }
        if self.pathfinder.point_in_mesh(q) {
            return q.into();
        }
        nudged.into()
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
        // each waypoint's height from the polygon the path reaches it in (walking the segment
        // across shared edges), so a path up the stairs is on the upper floor at its top
        let (mut prev, mut poly) = (sa.0, sa.1);
        for (k, w) in path.path.iter().enumerate() {
            if k + 1 == n {
                out.push(sb.0);
                break;
            }
            let here = match self.walk_segment(poly, prev.xz(), *w) {
                Some(pi) => {
                    poly = pi;
                    Vec3::new(w.x, self.height_at(&self.polys[pi], *w), w.y)
                }
                None => {
                    let w3 = Vec3::new(w.x, prev.y, w.y);
                    match self.snap_with_polygon(w3) {
                        Some((q, pi)) => {
                            poly = pi;
                            q
                        }
                        None => w3,
                    }
                }
            };
            out.push(here);
            prev = here;
        }
        if out.len() == 1 {
            out.push(sb.0);
        }
        Some(out)
    }

    /// The polygon holding `b` when walking the straight segment `a → b` from polygon `p` (which
    /// holds `a`) across shared edges; `None` if the segment leaves the navmesh (rounding at a
    /// vertex). Seen from above the floors may overlap; the walk stays on its own.
    fn walk_segment(&self, mut p: usize, a: Vec2, b: Vec2) -> Option<usize> {
        let d = b - a;
        let mut from = NONE;
        for _ in 0..self.polys.len() {
            let poly = &self.polys[p];
            if self.contains_xz(poly, b) {
                return Some(p);
            }
            // the exit edge: the crossed edge farthest along the segment
            let mut exit: Option<(f32, u32)> = None;
            for k in 0..poly.count {
                let (va, vb) = (
                    self.pv(poly, k).xz(),
                    self.pv(poly, (k + 1) % poly.count).xz(),
                );
                let e = vb - va;
                let den = d.perp_dot(e);
                if den.abs() < 1e-12 {
                    continue;
                }
                let t = (va - a).perp_dot(e) / den;
                let u = (va - a).perp_dot(d) / den;
                let n = self.poly_nei[(poly.first + k) as usize];
                if !(-1e-4..=1.0 + 1e-4).contains(&u) || n == from {
                    continue;
                }
                if exit.is_none_or(|(bt, bn)| t > bt + 1e-6 || (t > bt - 1e-6 && bn == NONE)) {
                    exit = Some((t, n));
                }
            }
            let (_, n) = exit?;
            if n == NONE {
                return None;
            }
            from = p as u32;
            p = n as usize;
        }
        None
    }
}
