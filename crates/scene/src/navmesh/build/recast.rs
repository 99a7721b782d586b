//! The Recast half of the navmesh build: the mesh checked, voxelised into a polygon mesh, its
//! detail heights, and the errors that name the step that failed.

use super::*;

fn nav_err(reason: String) -> Error {
    Error::Navmesh {
        scene: "mesh".into(),
        reason,
    }
}

fn step_err(step: &'static str) -> impl FnOnce(Box<dyn std::error::Error + Send + Sync>) -> Error {
    move |e| Error::NavmeshStep {
        scene: "mesh".into(),
        step,
        source: e,
    }
}

fn no_floor(reason: &str) -> Error {
    Error::NoWalkableFloor {
        scene: "mesh".into(),
        reason: reason.into(),
    }
}

/// The navmesh polygons of `mesh` by Recast: walkable triangles, heightfield, regions,
/// contours, polygons, then each polygon's detail triangles (its heights).
pub(super) fn recast_polygons(mesh: &SceneMesh, cfg: &NavMeshConfig) -> Result<RawPolys> {
    check_mesh(mesh)?;
    let (pm, chf) = recast_polygon_mesh(mesh, cfg)?;
    detailed_polygons(&pm, &chf, cfg)
}

/// `mesh` has triangles, finite vertices and indices within them (Recast indexes out of
/// bounds otherwise).
fn check_mesh(mesh: &SceneMesh) -> Result<()> {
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
    Ok(())
}

/// Recast from the walkable triangles to the polygon mesh, with the compact heightfield its
/// detail mesh samples.
fn recast_polygon_mesh(
    mesh: &SceneMesh,
    cfg: &NavMeshConfig,
) -> Result<(rerecast::PolygonNavmesh, rerecast::CompactHeightfield)> {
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
    .map_err(|e| step_err("heightfield")(e.into()))?;
    hf.rasterize_triangles(&tm, walkable_climb)
        .map_err(|e| step_err("rasterisation")(e.into()))?;
    hf.filter_low_hanging_walkable_obstacles(walkable_climb);
    hf.filter_ledge_spans(walkable_height, walkable_climb);
    hf.filter_walkable_low_height_spans(walkable_height);
    let mut chf = hf
        .into_compact(walkable_height, walkable_climb)
        .map_err(|e| step_err("compact heightfield")(e.into()))?;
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
    .map_err(|e| step_err("regions")(e.into()))?;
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
        .map_err(|e| step_err("polygon mesh")(e.into()))?;
    Ok((pm, chf))
}

/// The polygon mesh's vertices in world metres, its polygons (3 corners or more) and each
/// one's detail triangles on the spans.
fn detailed_polygons(
    pm: &rerecast::PolygonNavmesh,
    chf: &rerecast::CompactHeightfield,
    cfg: &NavMeshConfig,
) -> Result<RawPolys> {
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
    // heights per polygon from the heightfield (Recast's detail mesh); Recast lifts its detail
    // vertices one cell above the spans, we put them back on the spans as the polygon corners.
    // No samples (0): no detail mesh (rerecast's would index an empty hull), the corners' fan.
    let dm = if cfg.detail_sample_dist_m > 0.0 {
        rerecast::DetailNavmesh::new(pm, chf, cfg.detail_sample_dist_m, cfg.detail_max_error_m)
            .map_err(|e| step_err("detail mesh")(e.into()))?
    } else {
        rerecast::DetailNavmesh::default()
    };
    let lift = Vec3::new(0.0, pm.cell_height, 0.0);
    let (polys, detail): (Vec<Vec<u32>>, Vec<Vec<[Vec3; 3]>>) = pm
        .polygons()
        .enumerate()
        .map(|(i, p)| {
            // a polygon without triangles (none built, or Recast gave none) gets its fan later
            let tris = dm.meshes.get(i).map_or_else(Vec::new, |sub| {
                let dv =
                    &dm.vertices[sub.base_vertex_index as usize..][..sub.vertex_count as usize];
                dm.triangles[sub.base_triangle_index as usize..][..sub.triangle_count as usize]
                    .iter()
                    .map(|t| t.map(|k| dv[k as usize] - lift))
                    .collect()
            });
            (p.map(u32::from).collect::<Vec<u32>>(), tris)
        })
        .filter(|(p, _)| p.len() >= 3)
        .unzip();
    if polys.is_empty() {
        return Err(no_floor("no walkable polygon for the agent"));
    }
    Ok(RawPolys {
        verts,
        polys,
        detail,
    })
}
