//! The navmesh of one floor for the agent cylinder, with islands, geodesics and sliding steps.
//!
//! # Pipeline and why
//! Triangles → `rerecast` (voxelise at `cell_size_m`, filter ledges / low ceilings, erode by the
//! agent radius, watershed regions, contours, convex polygons) → our own polygon soup (world
//! metres, CCW seen from above, welded vertices) → islands by shared edges → keep the floor
//! (the largest island; optionally also the disjoint islands in its height band, never table
//! tops that overlap the floor seen from above, since the path mesh is 2D) → a `polyanya` mesh
//! for optimal any-angle paths.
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
//! on our convex polygons through a uniform grid, allocation-free.

use glam::{Vec2, Vec3, Vec3A, Vec3Swizzles};

use crate::error::{Error, Result};
use crate::mesh::SceneMesh;

mod field;
pub use field::GoalField;

const NONE: u32 = u32::MAX;
const MAX_STEP_POLYS: usize = 96;

/// Navmesh build parameters (paper / habitat defaults for the agent cylinder).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct NavMeshConfig {
    /// Agent radius; the walkable area is eroded by it.
    pub agent_radius_m: f32,
    /// Agent height: spans with less clearance above are not walkable.
    pub agent_height_m: f32,
    /// Highest step the agent climbs.
    pub max_climb_m: f32,
    /// Steepest walkable slope.
    pub max_slope_deg: f32,
    /// Voxel size on the floor plane (0.03 m: the radius is 6 whole cells).
    pub cell_size_m: f32,
    /// Voxel size along +Y.
    pub cell_height_m: f32,
    /// Contour simplification tolerance in cells (Recast's `maxSimplificationError`).
    pub max_simplification_error_cells: f32,
    /// Longest boundary edge before Recast splits it (0 disables).
    pub max_edge_len_m: f32,
    /// Regions smaller than this area (m²) are dropped by Recast.
    pub min_region_area_m2: f32,
    /// Regions smaller than this area (m²) are merged into neighbours.
    pub merge_region_area_m2: f32,
    /// Keep the other islands of the floor too (insides of closed boxes, tops of low furniture),
    /// as habitat does; by default only the floor island (the largest) is kept, so every
    /// navigable point is reachable from every other.
    pub keep_all_floor_islands: bool,
    /// With `keep_all_floor_islands`, other islands are kept only if they lie within this height
    /// of the floor island (and do not overlap it seen from above). 0.3 m: just above the
    /// climb, below sofa seats (0.45 m) and beds, so furniture tops are never "floor".
    pub floor_band_m: f32,
    /// Point queries accept a point this far above / below the navmesh surface.
    pub max_y_delta_m: f32,
}

impl Default for NavMeshConfig {
    fn default() -> Self {
        Self {
            agent_radius_m: 0.18,
            agent_height_m: 0.88,
            max_climb_m: 0.2,
            max_slope_deg: 30.0,
            cell_size_m: 0.03,
            cell_height_m: 0.01,
            max_simplification_error_cells: 1.1,
            max_edge_len_m: 0.0,
            min_region_area_m2: 0.05,
            merge_region_area_m2: 0.5,
            keep_all_floor_islands: false,
            floor_band_m: 0.3,
            max_y_delta_m: 0.5,
        }
    }
}

impl NavMeshConfig {
    /// Largest extent of a scene along any axis (its vertices' bounding box), metres. Far past
    /// any building; a mesh with one vertex kilometres away is an error, not a huge voxel grid.
    pub const MAX_EXTENT_M: f32 = 1000.0;
    /// Most voxel columns (x × z cells of the bounding box at `cell_size_m`) a build may use:
    /// 2²⁴, e.g. 120 × 120 m at the default 0.03 m cells, about 1.5 GB of heightfield at worst.
    /// A bigger floor (or a smaller cell) is an error naming the cell count, never an
    /// allocation of gigabytes or a build of minutes.
    pub const MAX_GRID_CELLS: u64 = 1 << 24;
    /// Most voxel layers (y extent + agent height at `cell_height_m`): Recast stores span
    /// heights in 16 bits and panics past them.
    pub const MAX_HEIGHT_CELLS: u64 = 60_000;
    /// Smallest `cell_size_m` accepted.
    pub const MIN_CELL_SIZE_M: f32 = 0.005;
    /// Smallest `cell_height_m` accepted.
    pub const MIN_CELL_HEIGHT_M: f32 = 0.001;

    /// Checks every field for range and finiteness; errors name the field.
    pub fn validate(&self) -> Result<()> {
        let pos = |v: f32, name: &str| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(Error::InvalidConfig(format!(
                    "navmesh {name} must be positive, got {v}"
                )))
            }
        };
        pos(self.agent_radius_m, "agent_radius_m")?;
        pos(self.agent_height_m, "agent_height_m")?;
        pos(self.cell_size_m, "cell_size_m")?;
        pos(self.cell_height_m, "cell_height_m")?;
        if self.cell_size_m < Self::MIN_CELL_SIZE_M {
            return Err(Error::InvalidConfig(format!(
                "navmesh cell_size_m {} is below the limit of {} m",
                self.cell_size_m,
                Self::MIN_CELL_SIZE_M
            )));
        }
        if self.cell_height_m < Self::MIN_CELL_HEIGHT_M {
            return Err(Error::InvalidConfig(format!(
                "navmesh cell_height_m {} is below the limit of {} m",
                self.cell_height_m,
                Self::MIN_CELL_HEIGHT_M
            )));
        }
        let non_neg = |v: f32, name: &str| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(Error::InvalidConfig(format!(
                    "navmesh {name} must be a finite number >= 0, got {v}"
                )))
            }
        };
        non_neg(
            self.max_simplification_error_cells,
            "max_simplification_error_cells",
        )?;
        non_neg(self.max_edge_len_m, "max_edge_len_m")?;
        non_neg(self.min_region_area_m2, "min_region_area_m2")?;
        non_neg(self.merge_region_area_m2, "merge_region_area_m2")?;
        non_neg(self.floor_band_m, "floor_band_m")?;
        pos(self.max_y_delta_m, "max_y_delta_m")?;
        if !(self.max_slope_deg > 0.0 && self.max_slope_deg < 90.0) {
            return Err(Error::InvalidConfig(format!(
                "navmesh max_slope_deg must be in (0, 90), got {}",
                self.max_slope_deg
            )));
        }
        if !self.max_climb_m.is_finite() || self.max_climb_m < 0.0 {
            return Err(Error::InvalidConfig(format!(
                "navmesh max_climb_m must be >= 0, got {}",
                self.max_climb_m
            )));
        }
        Ok(())
    }
}

/// Result of [`NavMesh::try_step`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepResult {
    /// Where the agent ends up (on the navmesh).
    pub position: Vec3,
    /// The move was shortened by the navmesh (moved less than asked − 1e-5 m, in xz).
    pub hit_navmesh: bool,
}

#[derive(Debug, Clone)]
struct Poly {
    /// Range into `poly_verts` / `poly_nei`.
    first: u32,
    count: u32,
    island: u32,
    area: f32,
    min: Vec2,
    max: Vec2,
}

#[derive(Debug, Clone)]
struct Island {
    area_m2: f32,
    radius_m: f32,
    /// Range into `island_polys` / `island_cum`.
    first: u32,
    count: u32,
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
    islands: Vec<Island>,
    largest: usize,
    island_polys: Vec<u32>,
    /// Cumulative polygon area within each island (parallel to `island_polys`).
    island_cum: Vec<f32>,
    /// Cumulative area over all polygons (index = polygon).
    all_cum: Vec<f32>,
    grid: Grid,
    pathfinder: polyanya::Mesh,
}

impl std::fmt::Debug for NavMesh {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NavMesh")
            .field("polygons", &self.polys.len())
            .field("islands", &self.islands.len())
            .field("navigable_area_m2", &self.navigable_area_m2())
            .finish()
    }
}

/// Polygon soup straight out of Recast (world metres).
struct RawPolys {
    verts: Vec<Vec3>,
    polys: Vec<Vec<u32>>,
}

impl NavMesh {
    /// Builds the navmesh of `mesh`'s floor for the agent in `cfg`.
    ///
    /// Errors: [`Error::NoWalkableFloor`] when no polygon survives (no upward-facing triangle,
    /// too little clearance, everything eroded away), [`Error::Navmesh`] when Recast fails.
    /// The scene name in errors is `mesh`; [`crate::Scene::load`] replaces it with the path.
    pub fn build(mesh: &SceneMesh, cfg: &NavMeshConfig) -> Result<NavMesh> {
        cfg.validate()?;
        let raw = recast_polygons(mesh, cfg)?;
        Self::from_polygons(raw.verts, raw.polys, cfg)
    }

    /// Builds a navmesh from convex polygons given directly (world metres, any winding,
    /// vertices shared by index where polygons meet). Islands and the floor filter apply.
    pub fn from_polygons(
        verts: Vec<Vec3>,
        polys: Vec<Vec<u32>>,
        cfg: &NavMeshConfig,
    ) -> Result<NavMesh> {
        let no_floor = |reason: &str| Error::NoWalkableFloor {
            scene: "mesh".into(),
            reason: reason.into(),
        };
        // orient CCW seen from above (x, z as a right-handed 2D frame), drop degenerate ones
        let mut polys: Vec<Vec<u32>> = polys
            .into_iter()
            .filter_map(|mut p| {
                if p.len() < 3 || p.iter().any(|&i| i as usize >= verts.len()) {
                    return None;
                }
                let a = signed_area(p.iter().map(|&i| verts[i as usize].xz()));
                if a.abs() < 1e-8 {
                    return None;
                }
                if a < 0.0 {
                    p.reverse();
                }
                Some(p)
            })
            .collect();
        if polys.is_empty() {
            return Err(no_floor("no walkable polygon for the agent"));
        }
        // islands on the raw soup, keep the floor
        let nei = neighbours(&polys, verts.len());
        let (comp, ncomp) = components(&polys, &nei);
        let mut comp_area = vec![0.0f32; ncomp];
        let mut comp_y = vec![(f32::INFINITY, f32::NEG_INFINITY); ncomp];
        for (pi, p) in polys.iter().enumerate() {
            let c = comp[pi] as usize;
            comp_area[c] += signed_area(p.iter().map(|&i| verts[i as usize].xz()));
            for &i in p {
                let y = verts[i as usize].y;
                comp_y[c].0 = comp_y[c].0.min(y);
                comp_y[c].1 = comp_y[c].1.max(y);
            }
        }
        let mut order: Vec<usize> = (0..ncomp).collect();
        order.sort_by(|&a, &b| comp_area[b].total_cmp(&comp_area[a]).then(a.cmp(&b)));
        let floor = order[0];
        let (fy0, fy1) = comp_y[floor];
        let mut kept: Vec<usize> = (0..polys.len())
            .filter(|&pi| comp[pi] as usize == floor)
            .collect();
        let others = if cfg.keep_all_floor_islands {
            &order[1..]
        } else {
            &[][..]
        };
        for &c in others {
            let (y0, y1) = comp_y[c];
            if y0 < fy0 - cfg.floor_band_m || y1 > fy1 + cfg.floor_band_m {
                continue;
            }
            let members: Vec<usize> = (0..polys.len())
                .filter(|&pi| comp[pi] as usize == c)
                .collect();
            let overlaps = members.iter().any(|&a| {
                kept.iter()
                    .any(|&b| convex_overlap(&verts, &polys[a], &polys[b]))
            });
            if !overlaps {
                kept.extend(members);
            }
        }
        kept.sort_unstable();
        // compact vertices
        let mut remap = vec![NONE; verts.len()];
        let mut new_verts = Vec::new();
        let mut new_polys = Vec::with_capacity(kept.len());
        for &pi in &kept {
            let p: Vec<u32> = polys[pi]
                .iter()
                .map(|&i| {
                    if remap[i as usize] == NONE {
                        remap[i as usize] = new_verts.len() as u32;
                        new_verts.push(verts[i as usize]);
                    }
                    remap[i as usize]
                })
                .collect();
            new_polys.push(p);
        }
        polys = new_polys;
        let verts = new_verts;
        Self::assemble(verts, polys, cfg.clone())
    }

    fn assemble(verts: Vec<Vec3>, polys_in: Vec<Vec<u32>>, cfg: NavMeshConfig) -> Result<NavMesh> {
        let nei = neighbours(&polys_in, verts.len());
        let (comp, ncomp) = components(&polys_in, &nei);
        let mut poly_verts = Vec::new();
        let mut poly_nei = Vec::new();
        let mut polys = Vec::with_capacity(polys_in.len());
        for (pi, p) in polys_in.iter().enumerate() {
            let first = poly_verts.len() as u32;
            poly_verts.extend_from_slice(p);
            poly_nei.extend_from_slice(&nei[pi]);
            let pts = p.iter().map(|&i| verts[i as usize].xz());
            let (min, max) = pts.clone().fold(
                (Vec2::splat(f32::INFINITY), Vec2::splat(f32::NEG_INFINITY)),
                |(lo, hi), q| (lo.min(q), hi.max(q)),
            );
            polys.push(Poly {
                first,
                count: p.len() as u32,
                island: comp[pi],
                area: signed_area(pts),
                min,
                max,
            });
        }
        // islands: area, polygon lists with cumulative areas, radius about the vertex centroid
        let mut island_polys: Vec<u32> = (0..polys.len() as u32).collect();
        island_polys.sort_by_key(|&p| (polys[p as usize].island, p));
        let mut islands = Vec::with_capacity(ncomp);
        let mut island_cum = Vec::with_capacity(polys.len());
        let mut start = 0usize;
        for c in 0..ncomp as u32 {
            let mut end = start;
            let mut acc = 0.0f32;
            let mut centroid = Vec3::ZERO;
            let mut nv = 0usize;
            while end < island_polys.len() && polys[island_polys[end] as usize].island == c {
                let p = &polys[island_polys[end] as usize];
                acc += p.area;
                island_cum.push(acc);
                for k in 0..p.count {
                    centroid += verts[poly_verts[(p.first + k) as usize] as usize];
                    nv += 1;
                }
                end += 1;
            }
            centroid /= nv.max(1) as f32;
            let mut radius = 0.0f32;
            for &pi in &island_polys[start..end] {
                let p = &polys[pi as usize];
                for k in 0..p.count {
                    let v = verts[poly_verts[(p.first + k) as usize] as usize];
                    radius = radius.max(v.distance(centroid));
                }
            }
            islands.push(Island {
                area_m2: acc,
                radius_m: radius,
                first: start as u32,
                count: (end - start) as u32,
            });
            start = end;
        }
        let largest = (0..islands.len())
            .max_by(|&a, &b| {
                islands[a]
                    .area_m2
                    .total_cmp(&islands[b].area_m2)
                    .then(b.cmp(&a))
            })
            .unwrap_or(0);
        let mut all_cum = Vec::with_capacity(polys.len());
        let mut acc = 0.0;
        for p in &polys {
            acc += p.area;
            all_cum.push(acc);
        }
        let grid = build_grid(&polys);
        let pathfinder = build_polyanya(&verts, &polys_in)?;
        let mut poly_nei_edge = vec![NONE; poly_nei.len()];
        let mut vert_boundary = vec![false; verts.len()];
        for (pi, p) in polys_in.iter().enumerate() {
            let n = p.len();
            for k in 0..n {
                let slot = polys[pi].first as usize + k;
                let q = poly_nei[slot];
                if q == NONE {
                    vert_boundary[p[k] as usize] = true;
                    vert_boundary[p[(k + 1) % n] as usize] = true;
                    continue;
                }
                let other = &polys_in[q as usize];
                let m = other.len();
                poly_nei_edge[slot] = (0..m)
                    .find(|&e| other[e] == p[(k + 1) % n] && other[(e + 1) % m] == p[k])
                    .map_or(NONE, |e| e as u32);
            }
        }
        Ok(NavMesh {
            cfg,
            verts,
            poly_verts,
            poly_nei,
            poly_nei_edge,
            vert_boundary,
            polys,
            islands,
            largest,
            island_polys,
            island_cum,
            all_cum,
            grid,
            pathfinder,
        })
    }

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

    /// Height of polygon `p` at xz `q` (fan-triangle interpolation; `q` inside or on it).
    fn height_at(&self, p: &Poly, q: Vec2) -> f32 {
        let v0 = self.pv(p, 0);
        for k in 1..p.count - 1 {
            let (v1, v2) = (self.pv(p, k), self.pv(p, k + 1));
            let (a, b, c) = (v0.xz(), v1.xz(), v2.xz());
            let d = (b - a).perp_dot(c - a);
            if d.abs() < 1e-12 {
                continue;
            }
            let l1 = (q - a).perp_dot(c - a) / d;
            let l2 = (b - a).perp_dot(q - a) / d;
            let l0 = 1.0 - l1 - l2;
            if l0 >= -1e-4 && l1 >= -1e-4 && l2 >= -1e-4 {
                return l0 * v0.y + l1 * v1.y + l2 * v2.y;
            }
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

    /// Points for polyanya: the snapped points, nudged into their polygon if polyanya misses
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
        a * (1.0 - s) + b * (s * (1.0 - r2)) + c * (s * r2)
    }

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

/// Per polygon, per edge `i → i+1`: the neighbouring polygon sharing it, or `NONE`.
fn neighbours(polys: &[Vec<u32>], nverts: usize) -> Vec<Vec<u32>> {
    use std::collections::HashMap;
    let mut edge: HashMap<(u32, u32), u32> = HashMap::with_capacity(polys.len() * 6);
    for (pi, p) in polys.iter().enumerate() {
        for k in 0..p.len() {
            edge.insert((p[k], p[(k + 1) % p.len()]), pi as u32);
        }
    }
    let _ = nverts;
    polys
        .iter()
        .map(|p| {
            (0..p.len())
                .map(|k| {
                    edge.get(&(p[(k + 1) % p.len()], p[k]))
                        .copied()
                        .unwrap_or(NONE)
                })
                .collect()
        })
        .collect()
}

fn components(polys: &[Vec<u32>], nei: &[Vec<u32>]) -> (Vec<u32>, usize) {
    let mut comp = vec![NONE; polys.len()];
    let mut n = 0u32;
    let mut stack = Vec::new();
    for s in 0..polys.len() {
        if comp[s] != NONE {
            continue;
        }
        comp[s] = n;
        stack.push(s);
        while let Some(p) = stack.pop() {
            for &q in &nei[p] {
                if q != NONE && comp[q as usize] == NONE {
                    comp[q as usize] = n;
                    stack.push(q as usize);
                }
            }
        }
        n += 1;
    }
    (comp, n as usize)
}

/// Do two convex polygons overlap with positive area seen from above (separating axis test)?
fn convex_overlap(verts: &[Vec3], a: &[u32], b: &[u32]) -> bool {
    let pa: Vec<Vec2> = a.iter().map(|&i| verts[i as usize].xz()).collect();
    let pb: Vec<Vec2> = b.iter().map(|&i| verts[i as usize].xz()).collect();
    for (p, _) in [(&pa, &pb), (&pb, &pa)] {
        for k in 0..p.len() {
            let e = p[(k + 1) % p.len()] - p[k];
            let axis = Vec2::new(-e.y, e.x);
            let proj = |s: &Vec<Vec2>| {
                s.iter()
                    .map(|v| v.dot(axis))
                    .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), d| {
                        (lo.min(d), hi.max(d))
                    })
            };
            let (a0, a1) = proj(&pa);
            let (b0, b1) = proj(&pb);
            let eps = 1e-4 * axis.length();
            if a1 <= b0 + eps || b1 <= a0 + eps {
                return false;
            }
        }
    }
    true
}

fn build_grid(polys: &[Poly]) -> Grid {
    let (lo, hi) = polys.iter().fold(
        (Vec2::splat(f32::INFINITY), Vec2::splat(f32::NEG_INFINITY)),
        |(lo, hi), p| (lo.min(p.min), hi.max(p.max)),
    );
    let ext = (hi - lo).max(Vec2::splat(1e-3));
    // about two polygons a cell, cells no smaller than 0.25 m
    let target = ((ext.x * ext.y) / (polys.len().max(1) as f32 * 0.5)).sqrt();
    let cell = target.clamp(0.25, 4.0);
    let nx = ((ext.x / cell).ceil() as u32).max(1) + 1;
    let nz = ((ext.y / cell).ceil() as u32).max(1) + 1;
    let origin = lo - Vec2::splat(1e-3);
    let ncell = (nx * nz) as usize;
    let mut counts = vec![0u32; ncell + 1];
    let range = |p: &Poly| {
        let a = ((p.min - origin) / cell).floor().max(Vec2::ZERO);
        let b = ((p.max - origin) / cell).floor();
        (
            a.x as u32,
            a.y as u32,
            (b.x as u32).min(nx - 1),
            (b.y as u32).min(nz - 1),
        )
    };
    for p in polys {
        let (x0, z0, x1, z1) = range(p);
        for z in z0..=z1 {
            for x in x0..=x1 {
                counts[(z * nx + x) as usize + 1] += 1;
            }
        }
    }
    for i in 0..ncell {
        counts[i + 1] += counts[i];
    }
    let mut fill = counts.clone();
    let mut items = vec![0u32; counts[ncell] as usize];
    for (pi, p) in polys.iter().enumerate() {
        let (x0, z0, x1, z1) = range(p);
        for z in z0..=z1 {
            for x in x0..=x1 {
                let c = (z * nx + x) as usize;
                items[fill[c] as usize] = pi as u32;
                fill[c] += 1;
            }
        }
    }
    Grid {
        origin,
        cell,
        nx,
        nz,
        starts: counts,
        items,
    }
}

fn build_polyanya(verts: &[Vec3], polys: &[Vec<u32>]) -> Result<polyanya::Mesh> {
    let mut vert_polys: Vec<Vec<u32>> = vec![Vec::new(); verts.len()];
    for (pi, p) in polys.iter().enumerate() {
        for &v in p {
            vert_polys[v as usize].push(pi as u32);
        }
    }
    let vertices: Vec<polyanya::Vertex> = verts
        .iter()
        .zip(vert_polys)
        .map(|(v, mut ps)| {
            ps.push(u32::MAX);
            polyanya::Vertex::new(v.xz(), ps)
        })
        .collect();
    let polygons: Vec<polyanya::Polygon> = polys
        .iter()
        .map(|p| polyanya::Polygon::new(p.clone(), false))
        .collect();
    let mut mesh = polyanya::Mesh::new(vertices, polygons).map_err(|e| Error::Navmesh {
        scene: "mesh".into(),
        reason: format!("polyanya rejected the polygons: {e}"),
    })?;
    mesh.reorder_neighbors_ccw_and_fix_corners();
    mesh.update_is_one_way();
    mesh.merge_polygons();
    mesh.bake();
    Ok(mesh)
}

/// Recast: triangles → convex polygons in world metres.
/// The limits of [`NavMeshConfig`] on a bounding box `lo..hi` (finite, extent, voxel columns
/// and layers, margins included); the reason on failure.
fn check_extent(lo: Vec3, hi: Vec3, cfg: &NavMeshConfig) -> std::result::Result<(), String> {
    if !(lo.is_finite() && hi.is_finite()) {
        return Err("vertex coordinates are not finite".into());
    }
    let ext = hi - lo;
    let max = NavMeshConfig::MAX_EXTENT_M;
    if ext.max_element() > max {
        return Err(format!(
            "scene extent {:.0} × {:.0} × {:.0} m (x × y × z) is beyond the limit of {max} m \
             per axis (a stray far-away vertex?)",
            ext.x, ext.y, ext.z
        ));
    }
    let (cs, ch) = (f64::from(cfg.cell_size_m), f64::from(cfg.cell_height_m));
    let nx = (f64::from(ext.x) / cs).ceil() + 5.0;
    let nz = (f64::from(ext.z) / cs).ceil() + 5.0;
    let cols = nx * nz;
    if cols > NavMeshConfig::MAX_GRID_CELLS as f64 {
        return Err(format!(
            "floor of {:.0} × {:.0} m at cell size {} m is {cols:.3e} voxel columns, beyond \
             the limit of {:.3e} (NavMeshConfig::MAX_GRID_CELLS; use a larger cell_size_m)",
            ext.x,
            ext.z,
            cfg.cell_size_m,
            NavMeshConfig::MAX_GRID_CELLS as f64
        ));
    }
    let layers = ((f64::from(ext.y) + f64::from(cfg.agent_height_m)) / ch).ceil();
    if layers > NavMeshConfig::MAX_HEIGHT_CELLS as f64 {
        return Err(format!(
            "scene height {:.1} m at cell height {} m is {layers:.0} voxel layers, beyond the \
             limit of {} (NavMeshConfig::MAX_HEIGHT_CELLS)",
            ext.y,
            cfg.cell_height_m,
            NavMeshConfig::MAX_HEIGHT_CELLS
        ));
    }
    Ok(())
}

fn recast_polygons(mesh: &SceneMesh, cfg: &NavMeshConfig) -> Result<RawPolys> {
    let nav_err = |reason: String| Error::Navmesh {
        scene: "mesh".into(),
        reason,
    };
    let no_floor = |reason: &str| Error::NoWalkableFloor {
        scene: "mesh".into(),
        reason: reason.into(),
    };
    if mesh.indices.is_empty() {
        return Err(no_floor("the mesh has no triangles"));
    }
    // Recast indexes out of bounds on a NaN vertex; loaders reject them naming the line or
    // vertex, this covers meshes built in memory
    if let Some((i, p)) = mesh
        .positions
        .iter()
        .enumerate()
        .find(|(_, p)| !p.is_finite())
    {
        return Err(nav_err(format!("vertex {i} is not finite ({p})")));
    }
    if let Some(t) = mesh
        .indices
        .iter()
        .find(|t| t.iter().any(|&i| i as usize >= mesh.positions.len()))
    {
        return Err(nav_err(format!(
            "triangle {t:?} indexes past the {} vertices",
            mesh.positions.len()
        )));
    }
    let mut tm = rerecast::TriMesh {
        vertices: mesh.positions.iter().map(|p| Vec3A::from(*p)).collect(),
        indices: mesh
            .indices
            .iter()
            .map(|t| glam::UVec3::new(t[0], t[1], t[2]))
            .collect(),
        area_types: vec![rerecast::AreaType::NOT_WALKABLE; mesh.indices.len()],
    };
    tm.mark_walkable_triangles(cfg.max_slope_deg.to_radians());
    if !tm.area_types.iter().any(|a| a.is_walkable()) {
        return Err(no_floor(&format!(
            "no upward-facing triangle within {}° of +Y",
            cfg.max_slope_deg
        )));
    }
    let Some(mut aabb) = tm.compute_aabb() else {
        return Err(no_floor("the mesh has no vertices"));
    };
    let cs = cfg.cell_size_m;
    let ch = cfg.cell_height_m;
    check_extent(aabb.min, aabb.max, cfg).map_err(nav_err)?;
    // a margin of 2 cells so that geometry on the bounds is rasterised whole
    aabb.min -= glam::Vec3::new(2.0 * cs, 0.0, 2.0 * cs);
    aabb.max += glam::Vec3::new(2.0 * cs, cfg.agent_height_m, 2.0 * cs);
    let walkable_height = (cfg.agent_height_m / ch).ceil() as u16;
    let walkable_climb = (cfg.max_climb_m / ch).floor() as u16;
    let walkable_radius = (cfg.agent_radius_m / cs - 1e-3).ceil() as u16;
    let mut hf = rerecast::HeightfieldBuilder {
        aabb,
        cell_size: cs,
        cell_height: ch,
    }
    .build()
    .map_err(|e| nav_err(e.to_string().to_lowercase()))?;
    hf.rasterize_triangles(&tm, walkable_climb)
        .map_err(|e| nav_err(e.to_string().to_lowercase()))?;
    hf.filter_low_hanging_walkable_obstacles(walkable_climb);
    hf.filter_ledge_spans(walkable_height, walkable_climb);
    hf.filter_walkable_low_height_spans(walkable_height);
    let mut chf = hf
        .into_compact(walkable_height, walkable_climb)
        .map_err(|e| nav_err(e.to_string().to_lowercase()))?;
    chf.erode_walkable_area(walkable_radius);
    chf.build_distance_field();
    let cell_area = cs * cs;
    let min_region = (cfg.min_region_area_m2 / cell_area).sqrt().round() as u16;
    let merge_region = (cfg.merge_region_area_m2 / cell_area).sqrt().round() as u16;
    chf.build_regions(
        0,
        min_region.saturating_mul(min_region),
        merge_region.saturating_mul(merge_region),
    )
    .map_err(|e| nav_err(e.to_string().to_lowercase()))?;
    let max_edge = if cfg.max_edge_len_m > 0.0 {
        (cfg.max_edge_len_m / cs) as u16
    } else {
        0
    };
    let contours = chf.build_contours(
        cfg.max_simplification_error_cells,
        max_edge,
        rerecast::BuildContoursFlags::DEFAULT,
    );
    if contours.contours.is_empty() {
        return Err(no_floor(
            "no area is wide and tall enough for the agent after erosion",
        ));
    }
    let pm = contours
        .into_polygon_mesh(6)
        .map_err(|e| nav_err(e.to_string().to_lowercase()))?;
    let verts: Vec<Vec3> = pm
        .vertices
        .iter()
        .map(|v| {
            Vec3::new(
                pm.aabb.min.x + v.x as f32 * pm.cell_size,
                pm.aabb.min.y + v.y as f32 * pm.cell_height,
                pm.aabb.min.z + v.z as f32 * pm.cell_size,
            )
        })
        .collect();
    let polys: Vec<Vec<u32>> = pm
        .polygons()
        .map(|p| p.map(u32::from).collect::<Vec<u32>>())
        .filter(|p| p.len() >= 3)
        .collect();
    if polys.is_empty() {
        return Err(no_floor("no walkable polygon for the agent"));
    }
    Ok(RawPolys { verts, polys })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sq(x0: f32, z0: f32, s: f32, base: u32) -> (Vec<Vec3>, Vec<u32>) {
        let v = vec![
            Vec3::new(x0, 0.0, z0),
            Vec3::new(x0 + s, 0.0, z0),
            Vec3::new(x0 + s, 0.0, z0 + s),
            Vec3::new(x0, 0.0, z0 + s),
        ];
        (v, (base..base + 4).collect())
    }

    #[test]
    fn convex_overlap_separates_touching_and_disjoint_squares() {
        let (mut v, a) = sq(0.0, 0.0, 1.0, 0);
        for (x, want) in [(0.5, true), (1.0, false), (2.0, false), (-0.99, true)] {
            let (w, b) = sq(x, 0.2, 1.0, 4);
            v.truncate(4);
            v.extend(w);
            assert_eq!(convex_overlap(&v, &a, &b), want, "offset {x}");
        }
    }

    #[test]
    fn polygons_given_clockwise_are_reoriented_and_split_into_islands() {
        let (mut v, a) = sq(0.0, 0.0, 2.0, 0);
        let (w, mut b) = sq(5.0, 0.0, 1.0, 4);
        v.extend(w);
        b.reverse(); // clockwise
        let cfg = NavMeshConfig {
            keep_all_floor_islands: true,
            ..NavMeshConfig::default()
        };
        let nav = NavMesh::from_polygons(v, vec![a, b], &cfg).unwrap();
        assert_eq!(nav.island_count(), 2);
        assert_eq!(
            nav.largest_island(),
            nav.island_of(Vec3::new(1.0, 0.0, 1.0)).unwrap()
        );
        assert!((nav.navigable_area_m2() - 5.0).abs() < 1e-5);
        assert!(nav.is_navigable(Vec3::new(5.5, 0.0, 0.5)));
        assert_eq!(
            nav.geodesic_distance(Vec3::new(1.0, 0.0, 1.0), Vec3::new(5.5, 0.0, 0.5)),
            f32::INFINITY
        );
        assert!(
            (nav.geodesic_distance(Vec3::new(0.1, 0.0, 0.1), Vec3::new(1.9, 0.0, 1.9))
                - 1.8 * 2f32.sqrt())
            .abs()
                < 1e-5
        );
        assert_eq!(nav.boundary_edges().len(), 8);
    }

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
