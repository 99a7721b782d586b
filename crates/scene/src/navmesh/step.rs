//! Stepping: the sliding move of [`NavMesh::try_step`] (habitat's `allow_sliding`).

use glam::{Vec2, Vec3, Vec3Swizzles};

use super::{NONE, NavMesh, Poly, closest_on_segment};

const MAX_STEP_POLYS: usize = 96;

/// Result of [`NavMesh::try_step`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepResult {
    /// Where the agent ends up (on the navmesh).
    pub position: Vec3,
    /// The move was shortened by the navmesh (moved less than asked − 1e-5 m, in xz).
    pub hit_navmesh: bool,
}

impl NavMesh {
    /// Moves from `from` towards `to`, sliding along the navmesh boundary like habitat's
    /// `allow_sliding` (Detour's `moveAlongSurface`): the result is the point nearest to `to`
    /// among the polygons reachable from `from` within the circle spanned by the move, and
    /// within `|to − from|` of `from` (xz). Detour's projection alone can end up to twice as far
    /// as asked near a concave corner; here such a point is replaced by the polygon's point
    /// nearest `to` on the circle of radius `|to − from|` about `from`, so a step never moves
    /// farther than asked. `hit_navmesh` is habitat's test (moved less than asked − 1e-5 m, xz
    /// distances). `from` off the navmesh is snapped first. Allocation-free.
    pub fn try_step(&self, from: Vec3, to: Vec3) -> StepResult {
        let (start, start_poly) = match self.locate(from) {
            Some(pi) => (
                Vec3::new(from.x, self.height_at(&self.polys[pi], from.xz()), from.z),
                pi,
            ),
            None => match self.snap_with_polygon(from) {
                Some(s) => s,
                None => {
                    return StepResult {
                        position: from,
                        hit_navmesh: true,
                    };
                }
            },
        };
        let s = start.xz();
        let t = to.xz();
        let center = 0.5 * (s + t);
        let radius = 0.5 * s.distance(t) + 1e-3;
        let r2 = radius * radius;
        let mut stack = [0u32; MAX_STEP_POLYS];
        let mut visited = [0u32; MAX_STEP_POLYS];
        let mut nvisited = 1usize;
        let mut nstack = 1usize;
        stack[0] = start_poly as u32;
        visited[0] = start_poly as u32;
        let mut best = s;
        let mut best_poly = start_poly;
        let mut best_d2 = f32::INFINITY;
        let reach = s.distance(t);
        while nstack > 0 {
            nstack -= 1;
            let pi = stack[nstack] as usize;
            let p = &self.polys[pi];
            if self.contains_xz(p, t) {
                best = t;
                best_poly = pi;
                break;
            }
            let mut near = t;
            let mut near_d2 = f32::INFINITY;
            let mut a = self.pv(p, p.count - 1).xz();
            for k in 0..p.count {
                let b = self.pv(p, k).xz();
                let c = closest_on_segment(a, b, t);
                let d2 = c.distance_squared(t);
                if d2 < near_d2 {
                    near_d2 = d2;
                    near = c;
                }
                // edge k-1 → k is stored at index (k + count - 1) % count
                let n = self.poly_nei[(p.first + (k + p.count - 1) % p.count) as usize];
                if n != NONE
                    && closest_on_segment(a, b, center).distance_squared(center) <= r2
                    && !visited[..nvisited].contains(&n)
                    && nvisited < MAX_STEP_POLYS
                {
                    visited[nvisited] = n;
                    nvisited += 1;
                    stack[nstack] = n;
                    nstack += 1;
                }
                a = b;
            }
            // the polygon's point nearest `t`, kept within `reach` of the start
            let near = if near.distance_squared(s) <= reach * reach * (1.0 + 1e-6) {
                Some(near)
            } else {
                self.nearest_on_circle(p, t, s, reach)
            };
            if let Some(c) = near {
                let d2 = c.distance_squared(t);
                if d2 < best_d2 {
                    best_d2 = d2;
                    best = c;
                    best_poly = pi;
                }
            }
        }
        let y = self.height_at(&self.polys[best_poly], best);
        let position = Vec3::new(best.x, y, best.y);
        let asked = from.xz().distance(t);
        let moved = from.xz().distance(best);
        StepResult {
            position,
            hit_navmesh: moved < asked - 1e-5,
        }
    }

    /// The point of convex polygon `p` nearest `t` (outside it) among those within `reach` of
    /// `s` (xz), when the polygon's unconstrained nearest point is farther than `reach`: then the
    /// constrained one lies on the circle (the distance is convex), at the crossing of the
    /// circle with the polygon's edges nearest `t`. `None` when the circle misses the polygon.
    fn nearest_on_circle(&self, p: &Poly, t: Vec2, s: Vec2, reach: f32) -> Option<Vec2> {
        let r2 = reach * reach;
        let mut out = None;
        let mut out_d2 = f32::INFINITY;
        let mut a = self.pv(p, p.count - 1).xz();
        for k in 0..p.count {
            let b = self.pv(p, k).xz();
            // |a + u (b − a) − s|² = r²
            let d = b - a;
            let f = a - s;
            let (qa, qb, qc) = (d.dot(d), 2.0 * f.dot(d), f.dot(f) - r2);
            let disc = qb * qb - 4.0 * qa * qc;
            if qa > 0.0 && disc >= 0.0 {
                let sq = disc.sqrt();
                for u in [(-qb - sq) / (2.0 * qa), (-qb + sq) / (2.0 * qa)] {
                    if (0.0..=1.0).contains(&u) {
                        let c = a + d * u;
                        let d2 = c.distance_squared(t);
                        if d2 < out_d2 {
                            out_d2 = d2;
                            out = Some(c);
                        }
                    }
                }
            }
            a = b;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::navmesh::NavMeshConfig;

    /// Regression: Detour's projection slid past a concave corner to 0.403 m for a 0.381 m
    /// step; the step now ends on the circle of the asked length.
    #[test]
    fn try_step_into_a_concave_corner_never_moves_farther_than_asked() {
        // L: A = [0,2]×[0,1], B = [1,2]×[1,3]; the reflex corner is (1, 1)
        let v = |x: f32, z: f32| Vec3::new(x, 0.0, z);
        let verts = vec![
            v(0.0, 0.0),
            v(1.0, 0.0),
            v(2.0, 0.0),
            v(2.0, 1.0),
            v(1.0, 1.0),
            v(0.0, 1.0),
            v(2.0, 3.0),
            v(1.0, 3.0),
        ];
        let polys = vec![vec![0, 1, 4, 5], vec![1, 2, 3, 4], vec![4, 3, 6, 7]];
        let nav = NavMesh::from_polygons(verts, polys, &NavMeshConfig::default()).unwrap();
        let (from, to) = (v(0.8, 0.9), v(0.95, 1.25));
        let asked = from.distance(to);
        let r = nav.try_step(from, to);
        let moved = from.distance(r.position);
        assert!(moved <= asked + 1e-5, "moved {moved} > asked {asked}");
        // Detour's answer (1.0, 1.25) is 0.403 m away; the clamped one is on B's left wall
        let want = v(1.0, 0.9 + (asked * asked - 0.04).sqrt());
        assert!(r.position.distance(want) < 1e-5, "{} vs {want}", r.position);
        assert!(nav.is_navigable(r.position));
        // many random steps around the corner: never farther than asked
        for i in 0..2000 {
            let a = i as f32 * 0.618_034;
            let from = v(1.0 + 0.3 * a.cos(), 1.0 + 0.3 * (1.7 * a).sin());
            let Some(from) = nav.snap(from) else { continue };
            let ang = i as f32 * 2.399_963;
            let to = from + Vec3::new(ang.cos(), 0.0, ang.sin()) * 0.4;
            let r = nav.try_step(from, to);
            let d = from.distance(r.position);
            assert!(d <= 0.4 + 1e-5, "step {i}: {from} → {to} moved {d}");
            assert!(nav.is_navigable(r.position), "step {i}: {} off", r.position);
        }
    }

    #[test]
    fn closest_point_on_a_segment_clamps_to_its_ends() {
        let (a, b) = (Vec2::ZERO, Vec2::new(2.0, 0.0));
        assert_eq!(
            closest_on_segment(a, b, Vec2::new(1.0, 3.0)),
            Vec2::new(1.0, 0.0)
        );
        assert_eq!(closest_on_segment(a, b, Vec2::new(-1.0, 1.0)), a);
        assert_eq!(closest_on_segment(a, b, Vec2::new(5.0, -1.0)), b);
    }
}
