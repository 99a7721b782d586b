//! [`NavMeshConfig`]: the navmesh build parameters and their limits.

use crate::error::{Error, Result};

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
    /// Keep every island on every floor, as habitat does: multi-floor scans, floors joined by
    /// stairs, and also furniture tops and the insides of closed boxes (the episode generator's
    /// island-radius rule and `largest_island_only: false` keep episodes off those). Off: one
    /// floor, the largest island (plus `keep_all_floor_islands`); floors joined by walkable
    /// stairs are one island and stay together either way.
    pub all_floors: bool,
    /// Point queries accept a point this far above / below the navmesh surface.
    pub max_y_delta_m: f32,
    /// Spacing of the height samples inside each polygon (Recast's `detailSampleDist`, in
    /// metres here; Recast and habitat use 6 cells). Below 0.9 cells only the edges are sampled.
    pub detail_sample_dist_m: f32,
    /// Most a polygon's height triangles may depart from the sampled floor before another
    /// sample is added (Recast's `detailSampleMaxError`, metres here; habitat: 1 cell height).
    pub detail_max_error_m: f32,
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
            all_floors: false,
            max_y_delta_m: 0.5,
            detail_sample_dist_m: 0.15,
            detail_max_error_m: 0.02,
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
        non_neg(self.detail_sample_dist_m, "detail_sample_dist_m")?;
        non_neg(self.detail_max_error_m, "detail_max_error_m")?;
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
