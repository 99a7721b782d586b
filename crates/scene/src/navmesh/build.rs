//! Building: Recast → our polygon soup → islands and the floor filter → the assembled mesh
//! (polygons, neighbours, islands, the point grid, the polyanya mesh).

use glam::{Vec2, Vec3, Vec3A, Vec3Swizzles};

use super::{Grid, Island, NONE, NavMesh, NavMeshConfig, Poly, cell_lists, signed_area};
use crate::error::{Error, Result};
use crate::mesh::SceneMesh;

mod recast;

use recast::recast_polygons;

/// Polygon soup straight out of Recast (world metres), with each polygon's detail triangles.
struct RawPolys {
    verts: Vec<Vec3>,
    polys: Vec<Vec<u32>>,
    detail: Vec<Vec<[Vec3; 3]>>,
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
        Self::from_parts(raw.verts, raw.polys, Some(raw.detail), cfg)
    }

    /// Builds a navmesh from convex polygons given directly (world metres, any winding,
    /// vertices shared by index where polygons meet). Islands and the floor filter apply.
    /// Heights inside a polygon are interpolated from its corners.
    pub fn from_polygons(
        verts: Vec<Vec3>,
        polys: Vec<Vec<u32>>,
        cfg: &NavMeshConfig,
    ) -> Result<NavMesh> {
        Self::from_parts(verts, polys, None, cfg)
    }

    /// [`NavMesh::from_polygons`] with optional height triangles per polygon (`None`: each
    /// polygon's own fan): polygons oriented, the floor's islands kept, vertices compacted.
    fn from_parts(
        verts: Vec<Vec3>,
        polys: Vec<Vec<u32>>,
        detail: Option<Vec<Vec<[Vec3; 3]>>>,
        cfg: &NavMeshConfig,
    ) -> Result<NavMesh> {
        let (polys, detail) = oriented_polygons(&verts, polys, detail);
        if polys.is_empty() {
            return Err(Error::NoWalkableFloor {
                scene: "mesh".into(),
                reason: "no walkable polygon for the agent".into(),
            });
        }
        let kept = floor_polygons(&verts, &polys, cfg);
        let (verts, polys, detail) = compact(&verts, &polys, detail, &kept);
        Self::assemble(verts, polys, detail, cfg.clone())
    }

    /// The navmesh of compacted polygons: records, islands, cumulative areas, the grid, the
    /// pathfinder and the edge links.
    fn assemble(
        verts: Vec<Vec3>,
        polys_in: Vec<Vec<u32>>,
        detail_in: Vec<Vec<[Vec3; 3]>>,
        cfg: NavMeshConfig,
    ) -> Result<NavMesh> {
        let nei = neighbours(&polys_in, verts.len());
        let (comp, ncomp) = components(&polys_in, &nei);
        let mut poly_verts = Vec::new();
        let mut poly_nei = Vec::new();
        let mut polys = Vec::with_capacity(polys_in.len());
        let mut detail = Vec::new();
        for (pi, p) in polys_in.iter().enumerate() {
            let detail_first = detail.len() as u32;
            detail.extend_from_slice(&detail_in[pi]);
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
                detail_first,
                detail_count: detail_in[pi].len() as u32,
            });
        }
        let (islands, island_polys, island_cum) = islands(&verts, &poly_verts, &polys, ncomp);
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
        let layered = any_overlap(&verts, &polys_in, &polys, &grid);
        let pathfinder = build_polyanya(&verts, &polys_in, layered)?;
        let (poly_nei_edge, vert_boundary) = edge_links(&polys_in, &polys, &poly_nei, verts.len());
        Ok(NavMesh {
            cfg,
            verts,
            poly_verts,
            poly_nei,
            poly_nei_edge,
            vert_boundary,
            polys,
            detail,
            islands,
            largest,
            island_polys,
            island_cum,
            all_cum,
            grid,
            pathfinder,
            layered,
        })
    }
}

/// Islands (area, radius about the vertex centroid, their polygons) with the polygons sorted
/// by island and each island's cumulative areas.
fn islands(
    verts: &[Vec3],
    poly_verts: &[u32],
    polys: &[Poly],
    ncomp: usize,
) -> (Vec<Island>, Vec<u32>, Vec<f32>) {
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
    (islands, island_polys, island_cum)
}

/// Per polygon edge, the index of the same edge in the neighbour across it (`NONE` on the
/// boundary), and which vertices lie on the boundary.
fn edge_links(
    polys_in: &[Vec<u32>],
    polys: &[Poly],
    poly_nei: &[u32],
    nverts: usize,
) -> (Vec<u32>, Vec<bool>) {
    let mut poly_nei_edge = vec![NONE; poly_nei.len()];
    let mut vert_boundary = vec![false; nverts];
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
    (poly_nei_edge, vert_boundary)
}

/// The polygons oriented counter-clockwise seen from above (x, z as a right-handed 2D frame),
/// degenerate ones (fewer than 3 corners, an index past `verts`, no area) dropped, each with
/// its height triangles (given, else its own fan).
#[allow(clippy::type_complexity)]
fn oriented_polygons(
    verts: &[Vec3],
    polys: Vec<Vec<u32>>,
    detail: Option<Vec<Vec<[Vec3; 3]>>>,
) -> (Vec<Vec<u32>>, Vec<Vec<[Vec3; 3]>>) {
    let mut detail = detail.map(Vec::into_iter);
    polys
        .into_iter()
        .filter_map(|mut p| {
            let tris = detail.as_mut().and_then(Iterator::next);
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
            let tris = tris.filter(|t| !t.is_empty()).unwrap_or_else(|| {
                let v = |k: usize| verts[p[k] as usize];
                (1..p.len() - 1).map(|k| [v(0), v(k), v(k + 1)]).collect()
            });
            Some((p, tris))
        })
        .unzip()
}

/// The polygons kept: the largest island (the floor) and, with `keep_all_floor_islands`, the
/// other islands within `floor_band_m` of its heights that overlap none of it (every polygon
/// with `all_floors`); sorted.
fn floor_polygons(verts: &[Vec3], polys: &[Vec<u32>], cfg: &NavMeshConfig) -> Vec<usize> {
    // islands on the raw soup
    let nei = neighbours(polys, verts.len());
    let (comp, ncomp) = components(polys, &nei);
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
    if cfg.all_floors {
        kept = (0..polys.len()).collect();
    }
    let others = if cfg.keep_all_floor_islands && !cfg.all_floors {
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
                .any(|&b| convex_overlap(verts, &polys[a], &polys[b]))
        });
        if !overlaps {
            kept.extend(members);
        }
    }
    kept.sort_unstable();
    kept
}

/// The `kept` polygons (and their height triangles) over the vertices they use, renumbered
/// in order of first use.
#[allow(clippy::type_complexity)]
fn compact(
    verts: &[Vec3],
    polys: &[Vec<u32>],
    mut detail: Vec<Vec<[Vec3; 3]>>,
    kept: &[usize],
) -> (Vec<Vec3>, Vec<Vec<u32>>, Vec<Vec<[Vec3; 3]>>) {
    let mut remap = vec![NONE; verts.len()];
    let mut new_verts = Vec::new();
    let mut new_polys = Vec::with_capacity(kept.len());
    let mut new_detail = Vec::with_capacity(kept.len());
    for &pi in kept {
        new_detail.push(std::mem::take(&mut detail[pi]));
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
    (new_verts, new_polys, new_detail)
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
    let (starts, items) = cell_lists((nx, nz), polys.len(), |i| range(&polys[i]));
    Grid {
        origin,
        cell,
        nx,
        nz,
        starts,
        items,
    }
}

/// Do any two polygons overlap with positive area seen from above (floors above each other)?
fn any_overlap(verts: &[Vec3], polys: &[Vec<u32>], boxes: &[Poly], grid: &Grid) -> bool {
    for z in 0..grid.nz {
        for x in 0..grid.nx {
            let items = grid.items(x, z);
            for (k, &a) in items.iter().enumerate() {
                for &b in &items[k + 1..] {
                    let (pa, pb) = (&boxes[a as usize], &boxes[b as usize]);
                    let apart = pa.max.x <= pb.min.x
                        || pb.max.x <= pa.min.x
                        || pa.max.y <= pb.min.y
                        || pb.max.y <= pa.min.y;
                    if !apart && convex_overlap(verts, &polys[a as usize], &polys[b as usize]) {
                        return true;
                    }
                }
            }
        }
    }
    false
}

/// Shear of the polyanya mesh of overlapping floors: x and z move by this times the height.
/// polyanya prunes search roots by their position seen from above, so two floors' corners at the
/// same x, z (stacked walls) would hide the upper one's paths; 1e-5 m per metre of height makes
/// them distinct (2.5e-5 m between floors 2.5 m apart, several float steps at 100 m) and moves
/// lengths by far less than the 1% geodesics are held to.
const LAYER_SHEAR: f32 = 1e-5;

/// The polyanya mesh of our polygons. One floor: merged into larger convex polygons. Overlapping
/// floors (`layered`): unmerged, so its polygon indices are ours, and sheared by
/// [`LAYER_SHEAR`].
fn build_polyanya(verts: &[Vec3], polys: &[Vec<u32>], layered: bool) -> Result<polyanya::Mesh> {
    let shear = if layered { LAYER_SHEAR } else { 0.0 };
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
            polyanya::Vertex::new(v.xz() + Vec2::splat(shear * v.y), ps)
        })
        .collect();
    let polygons: Vec<polyanya::Polygon> = polys
        .iter()
        .map(|p| polyanya::Polygon::new(p.clone(), false))
        .collect();
    let mut mesh =
        polyanya::Mesh::new(vertices, polygons).map_err(|source| Error::NavmeshStep {
            scene: "mesh".into(),
            step: "polyanya rejected the polygons",
            source: Box::new(source),
        })?;
    mesh.reorder_neighbors_ccw_and_fix_corners();
    mesh.update_is_one_way();
    if !layered {
        mesh.merge_polygons();
    }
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

// errors of the Recast build name the scene `mesh`; `Scene` renames it (`with_scene`)
#[cfg(test)]
mod tests;
