//! The navmesh of a scene's floors for the agent cylinder, with islands, geodesics and sliding
//! steps.
//!
//! # Pipeline and why
//! Triangles → `rerecast` (voxelise at `cell_size_m`, filter ledges / low ceilings, erode by the
//! agent radius, watershed regions, contours, convex polygons, and the detail mesh: height
//! triangles per polygon sampled from the voxels, so heights follow pits, bumps and ramps) → our
//! own polygon soup (world metres, CCW seen from above, welded vertices) → islands by shared
//! edges → keep the floor (the largest island; optionally also the disjoint islands in its
//! height band, never table tops that overlap the floor seen from above) or, with `all_floors`,
//! every island as habitat does → a `polyanya` mesh for optimal any-angle paths (left unmerged
//! and sheared by height where floors overlap seen from above, so a search keeps to its floor).
//!
//! Recast rather than exact obstacle footprints (polyanya's `Triangulation` +
//! `set_agent_radius`): real scenes (HM3D, Gibson) come as triangle soups with stairs, ramps,
//! clutter and overhangs (the agent walks under tables), and only a voxel method turns those into
//! "where can a 0.88 m tall, 0.18 m wide cylinder stand" robustly. Its cost is quantisation: the
//! walls grow by up to one cell and Recast rounds the radius up to whole cells. We therefore
//! default to `cell_size_m = 0.03` (the 0.18 m radius is exactly 6 cells) and a tight contour
//! simplification, which keeps geodesics within ~0.5% of the exact Euclidean shortest path
//! in the tests (`tests/it/navmesh.rs`) while a procedural house still builds in tens of ms.
//!
//! Point queries (`is_navigable`, `snap`, `try_step`, `island_of`) do not use polyanya: they run
//! on our convex polygons through a uniform grid (the polygon nearest in height where floors
//! overlap), allocation-free.
//!
//! # Code map
//! - `config`: [`NavMeshConfig`] and its limits.
//! - `build`: Recast → polygon soup → islands and the floor filter → the assembled mesh.
//! - `path`: geodesics and shortest paths through polyanya.
//! - `step`: [`NavMesh::try_step`], the sliding move.
//! - `field`: [`GoalField`], the exact per-goal distance field.
//! - here: the types and the point queries (locate, snap, islands, sampling).

use glam::{Vec2, Vec3, Vec3Swizzles};

mod build;
mod config;
mod field;
mod path;
mod step;

pub use config::NavMeshConfig;
pub use field::GoalField;
pub use step::StepResult;

const NONE: u32 = u32::MAX;

#[derive(Debug, Clone)]
struct Poly {
    /// Range into `poly_verts` / `poly_nei`.
    first: u32,
    count: u32,
    island: u32,
    area: f32,
    min: Vec2,
    max: Vec2,
    /// Range into `detail`: the triangles carrying the polygon's heights.
    detail_first: u32,
    detail_count: u32,
}

#[derive(Debug, Clone)]
struct Island {
    area_m2: f32,
    radius_m: f32,
    /// Range into `island_polys` / `island_cum`.
    first: u32,
    count: u32,
}

/// The cell lists of an `nx × nz` grid in compressed rows: `starts` (`nx·nz + 1` offsets into
/// `items`, cell `z·nx + x`) and `items`, where item `i` (of `n`) is listed, in order, in every
/// cell of its inclusive cell rectangle `cells(i) = (x0, z0, x1, z1)`. The one bucketing of the
/// navmesh's polygon grid and the scene's triangle grid.
pub(crate) fn cell_lists(
    (nx, nz): (u32, u32),
    n: usize,
    cells: impl Fn(usize) -> (u32, u32, u32, u32),
) -> (Vec<u32>, Vec<u32>) {
    let ncell = (nx * nz) as usize;
    let each_cell = |i: usize, f: &mut dyn FnMut(usize)| {
        let (x0, z0, x1, z1) = cells(i);
        for z in z0..=z1 {
            for x in x0..=x1 {
                f((z * nx + x) as usize);
            }
        }
    };
    let mut starts = vec![0u32; ncell + 1];
    for i in 0..n {
        each_cell(i, &mut |c| starts[c + 1] += 1);
    }
    for c in 0..ncell {
        starts[c + 1] += starts[c];
    }
    let mut fill = starts.clone();
    let mut items = vec![0u32; starts[ncell] as usize];
    for i in 0..n {
        each_cell(i, &mut |c| {
            items[fill[c] as usize] = i as u32;
            fill[c] += 1;
        });
    }
    (starts, items)
}

/// Uniform grid over the xz bounds: each cell lists the polygons whose box touches it.
#[derive(Debug, Clone)]
struct Grid {
    origin: Vec2,
    cell: f32,
    nx: u32,
    nz: u32,
    starts: Vec<u32>,
    items: Vec<u32>,
}

impl Grid {
    fn cell_of(&self, p: Vec2) -> Option<(u32, u32)> {
        let c = (p - self.origin) / self.cell;
        if c.x < 0.0 || c.y < 0.0 {
            return None;
        }
        let (x, z) = (c.x as u32, c.y as u32);
        (x < self.nx && z < self.nz).then_some((x, z))
    }
    fn items(&self, x: u32, z: u32) -> &[u32] {
        let i = (z * self.nx + x) as usize;
        &self.items[self.starts[i] as usize..self.starts[i + 1] as usize]
    }
}

/// The walkable region of one floor: convex polygons (world metres, +Y up) with islands, and a
/// polyanya mesh of the same area for exact any-angle shortest paths.
#[derive(Clone)]
pub struct NavMesh {
    cfg: NavMeshConfig,
    verts: Vec<Vec3>,
    poly_verts: Vec<u32>,
    poly_nei: Vec<u32>,
    /// Per polygon edge with a neighbour: the index of the same edge within the neighbour.
    poly_nei_edge: Vec<u32>,
    /// Per vertex: it lies on the navmesh boundary (a corner a shortest path may bend at).
    vert_boundary: Vec<bool>,
    polys: Vec<Poly>,
    /// Height triangles of every polygon (Recast's detail mesh; the polygon's own fan for
    /// polygons given directly), world metres; they cover the polygon seen from above.
    detail: Vec<[Vec3; 3]>,
    islands: Vec<Island>,
    largest: usize,
    island_polys: Vec<u32>,
    /// Cumulative polygon area within each island (parallel to `island_polys`).
    island_cum: Vec<f32>,
    /// Cumulative area over all polygons (index = polygon).
    all_cum: Vec<f32>,
    grid: Grid,
    pathfinder: polyanya::Mesh,
    /// Some polygons overlap seen from above (several floors): the polyanya mesh is left
    /// unmerged (its polygon `i` is ours) and path queries name their polygons.
    layered: bool,
}

impl std::fmt::Debug for NavMesh {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NavMesh")
            .field("polygons", &self.polys.len())
            .field("islands", &self.islands.len())
            .field("layered", &self.layered)
            .field("navigable_area_m2", &self.navigable_area_m2())
            .finish()
    }
}

impl NavMesh {
    /// The configuration the navmesh was built with.
    pub fn config(&self) -> &NavMeshConfig {
        &self.cfg
    }

    /// Number of convex polygons.
    pub fn polygon_count(&self) -> usize {
        self.polys.len()
    }

    /// Corners of polygon `i` (CCW seen from above), world metres.
    pub fn polygon(&self, i: usize) -> impl Iterator<Item = Vec3> + '_ {
        let p = &self.polys[i];
        self.poly_verts[p.first as usize..(p.first + p.count) as usize]
            .iter()
            .map(|&v| self.verts[v as usize])
    }

    /// Island of polygon `i`.
    pub fn polygon_island(&self, i: usize) -> usize {
        self.polys[i].island as usize
    }

    #[inline]
    fn pv(&self, p: &Poly, k: u32) -> Vec3 {
        self.verts[self.poly_verts[(p.first + k) as usize] as usize]
    }

    #[inline]
    fn contains_xz(&self, p: &Poly, q: Vec2) -> bool {
        if q.x < p.min.x - 1e-6
            || q.y < p.min.y - 1e-6
            || q.x > p.max.x + 1e-6
            || q.y > p.max.y + 1e-6
        {
            return false;
        }
        let mut a = self.pv(p, p.count - 1).xz();
        for k in 0..p.count {
            let b = self.pv(p, k).xz();
            if (b - a).perp_dot(q - a) < -1e-7 {
                return false;
            }
            a = b;
        }
        true
    }

    /// Height of polygon `p` at xz `q` (`q` inside or on it): the detail triangle under `q`,
    /// or, for a `q` just outside every one (rounding at edges), the least-outside triangle's
    /// plane with clamped weights.
    fn height_at(&self, p: &Poly, q: Vec2) -> f32 {
        let tris =
            &self.detail[p.detail_first as usize..(p.detail_first + p.detail_count) as usize];
        let mut best = None;
        let mut best_out = f32::INFINITY;
        for t in tris {
            let (a, b, c) = (t[0].xz(), t[1].xz(), t[2].xz());
            let d = (b - a).perp_dot(c - a);
            if d.abs() < 1e-12 {
                continue;
            }
            let l1 = (q - a).perp_dot(c - a) / d;
            let l2 = (b - a).perp_dot(q - a) / d;
            let l0 = 1.0 - l1 - l2;
            let out = -l0.min(l1).min(l2);
            if out <= 1e-4 {
                return l0 * t[0].y + l1 * t[1].y + l2 * t[2].y;
            }
            if out < best_out {
                best_out = out;
                let w = Vec3::new(l0, l1, l2).max(Vec3::ZERO);
                let w = w / w.element_sum();
                best = Some(w.x * t[0].y + w.y * t[1].y + w.z * t[2].y);
            }
        }
        if let Some(y) = best {
            return y;
        }
        let mut s = 0.0;
        for k in 0..p.count {
            s += self.pv(p, k).y;
        }
        s / p.count as f32
    }

    /// Closest point of convex polygon `p` to `q` in xz.
    fn closest_in_poly(&self, p: &Poly, q: Vec2) -> Vec2 {
        if self.contains_xz(p, q) {
            return q;
        }
        let mut best = q;
        let mut best_d = f32::INFINITY;
        let mut a = self.pv(p, p.count - 1).xz();
        for k in 0..p.count {
            let b = self.pv(p, k).xz();
            let c = closest_on_segment(a, b, q);
            let d = c.distance_squared(q);
            if d < best_d {
                best_d = d;
                best = c;
            }
            a = b;
        }
        best
    }

    /// The polygon containing `p` (xz inside, surface within `max_y_delta_m`), nearest in height.
    pub fn locate(&self, p: Vec3) -> Option<usize> {
        let q = p.xz();
        let (x, z) = self.grid.cell_of(q)?;
        let mut best = None;
        let mut best_dy = self.cfg.max_y_delta_m;
        for &pi in self.grid.items(x, z) {
            let poly = &self.polys[pi as usize];
            if self.contains_xz(poly, q) {
                let dy = (self.height_at(poly, q) - p.y).abs();
                if dy <= best_dy {
                    best_dy = dy;
                    best = Some(pi as usize);
                }
            }
        }
        best
    }

    /// Is `p` on the navmesh (inside a polygon seen from above, within `max_y_delta_m` of it)?
    pub fn is_navigable(&self, p: Vec3) -> bool {
        self.locate(p).is_some()
    }

    /// Nearest navmesh point to `p` (3D distance to the polygon surfaces) and its polygon.
    pub fn snap_with_polygon(&self, p: Vec3) -> Option<(Vec3, usize)> {
        if !p.is_finite() {
            return None;
        }
        if let Some(pi) = self.locate(p) {
            let poly = &self.polys[pi];
            return Some((Vec3::new(p.x, self.height_at(poly, p.xz()), p.z), pi));
        }
        let q = p.xz();
        let mut best: Option<(Vec3, usize)> = None;
        let mut best_d2 = f32::INFINITY;
        let consider = |pi: u32, best: &mut Option<(Vec3, usize)>, best_d2: &mut f32| {
            let poly = &self.polys[pi as usize];
            // box lower bound
            let dq = (poly.min - q).max(q - poly.max).max(Vec2::ZERO);
            if dq.length_squared() >= *best_d2 {
                return;
            }
            let c = self.closest_in_poly(poly, q);
            let h = self.height_at(poly, c);
            let cand = Vec3::new(c.x, h, c.y);
            let d2 = cand.distance_squared(p);
            if d2 < *best_d2 {
                *best_d2 = d2;
                *best = Some((cand, pi as usize));
            }
        };
        match self.grid.cell_of(q) {
            Some((cx, cz)) => {
                let (cx, cz) = (cx as i64, cz as i64);
                let max_r = self.grid.nx.max(self.grid.nz) as i64;
                for r in 0..=max_r {
                    // every cell at ring r is at least (r - 1) cells away in xz
                    let lb = ((r - 1).max(0) as f32) * self.grid.cell;
                    if lb * lb >= best_d2 {
                        break;
                    }
                    for z in (cz - r)..=(cz + r) {
                        for x in (cx - r)..=(cx + r) {
                            if (x - cx).abs() != r && (z - cz).abs() != r {
                                continue;
                            }
                            if x < 0
                                || z < 0
                                || x >= self.grid.nx as i64
                                || z >= self.grid.nz as i64
                            {
                                continue;
                            }
                            for &pi in self.grid.items(x as u32, z as u32) {
                                consider(pi, &mut best, &mut best_d2);
                            }
                        }
                    }
                }
            }
            None => {
                for pi in 0..self.polys.len() as u32 {
                    consider(pi, &mut best, &mut best_d2);
                }
            }
        }
        best
    }

    /// Nearest navigable point to `p` (`None` only for a non-finite `p`).
    pub fn snap(&self, p: Vec3) -> Option<Vec3> {
        self.snap_with_polygon(p).map(|(q, _)| q)
    }

    /// Island of the polygon containing `p`, `None` off the navmesh.
    pub fn island_of(&self, p: Vec3) -> Option<usize> {
        self.locate(p).map(|pi| self.polys[pi].island as usize)
    }

    /// Index of the island with the largest area (the floor).
    pub fn largest_island(&self) -> usize {
        self.largest
    }

    /// Number of islands.
    pub fn island_count(&self) -> usize {
        self.islands.len()
    }

    /// Area of `island` in m² (0 for an unknown island).
    pub fn island_area_m2(&self, island: usize) -> f32 {
        self.islands.get(island).map_or(0.0, |i| i.area_m2)
    }

    /// Total navigable area in m².
    pub fn navigable_area_m2(&self) -> f32 {
        self.all_cum.last().copied().unwrap_or(0.0)
    }

    /// Radius of the island containing `p` (habitat's `island_radius`: the largest distance
    /// from the island's vertex centroid to its vertices); 0 off the navmesh.
    pub fn island_radius(&self, p: Vec3) -> f32 {
        self.island_of(p).map_or(0.0, |i| self.islands[i].radius_m)
    }

    /// A uniformly random navigable point (area-weighted), on the largest island if asked.
    pub fn sample_navigable<R: rand::Rng + ?Sized>(
        &self,
        rng: &mut R,
        largest_island_only: bool,
    ) -> Vec3 {
        let pi = if largest_island_only {
            let isl = &self.islands[self.largest];
            let cum = &self.island_cum[isl.first as usize..(isl.first + isl.count) as usize];
            let u = rng.random::<f32>() * isl.area_m2;
            let k = cum.partition_point(|&c| c <= u).min(cum.len() - 1);
            self.island_polys[isl.first as usize + k] as usize
        } else {
            let u = rng.random::<f32>() * self.navigable_area_m2();
            self.all_cum
                .partition_point(|&c| c <= u)
                .min(self.polys.len() - 1)
        };
        let p = &self.polys[pi];
        // pick a fan triangle by area, then a uniform point in it
        let v0 = self.pv(p, 0);
        let mut u = rng.random::<f32>() * p.area;
        let mut tri = (v0, self.pv(p, 1), self.pv(p, 2));
        for k in 1..p.count - 1 {
            let (v1, v2) = (self.pv(p, k), self.pv(p, k + 1));
            let a = 0.5 * (v1.xz() - v0.xz()).perp_dot(v2.xz() - v0.xz());
            tri = (v0, v1, v2);
            if u <= a {
                break;
            }
            u -= a;
        }
        let (r1, r2) = (rng.random::<f32>(), rng.random::<f32>());
        let s = r1.sqrt();
        let (a, b, c) = tri;
        let q = (a * (1.0 - s) + b * (s * (1.0 - r2)) + c * (s * r2)).xz();
        Vec3::new(q.x, self.height_at(p, q), q.y)
    }
    /// Boundary edges (edges with no neighbouring polygon), for top-down maps.
    pub fn boundary_edges(&self) -> Vec<(Vec3, Vec3)> {
        let mut out = Vec::new();
        for p in &self.polys {
            for k in 0..p.count {
                if self.poly_nei[(p.first + k) as usize] == NONE {
                    out.push((self.pv(p, k), self.pv(p, (k + 1) % p.count)));
                }
            }
        }
        out
    }

    /// Axis-aligned bounds `(min, max)` of the navmesh vertices.
    pub fn bounds(&self) -> (Vec3, Vec3) {
        self.verts.iter().fold(
            (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
            |(lo, hi), v| (lo.min(*v), hi.max(*v)),
        )
    }
}

fn signed_area(pts: impl Iterator<Item = Vec2> + Clone) -> f32 {
    let v: Vec<Vec2> = pts.collect();
    let n = v.len();
    let mut a = 0.0;
    for i in 0..n {
        a += v[i].perp_dot(v[(i + 1) % n]);
    }
    0.5 * a
}

#[inline]
fn closest_on_segment(a: Vec2, b: Vec2, q: Vec2) -> Vec2 {
    let d = b - a;
    let l2 = d.length_squared();
    if l2 <= 0.0 {
        return a;
    }
    let t = ((q - a).dot(d) / l2).clamp(0.0, 1.0);
    a + d * t
}
