//! Proximity-Aware task targets: Risk and Proximity Compass as pure functions of the agent
//! pose and people positions (SPEC §5, paper §4.2).
//!
//! With `δ_i = pos(person_i) − pos(agent)` in the xz plane:
//! - **Risk** = `clamp(1 − min_i d_i / D_r, 0, 1)`, `D_r` = 3 m;
//! - **Proximity Compass**: `k` sectors (default 8); the angle of `δ_i` measured *clockwise*
//!   (seen from above) from the agent heading, in `[0, 2π)`; sector `j` covers
//!   `[2πj/k, 2π(j+1)/k)`, so sector 0 starts at the heading (it is not centred on it);
//!   sector value = `clamp(1 − min d_i / D_c, 0, 1)` over the people in it, 0 when empty.
//!
//! `d_i` is the Euclidean xz distance by default (the paper's formula) or a geodesic
//! distance supplied by the caller as a closure ([`DistanceKind`]; the reference code uses
//! geodesic distance for risk). A non-finite distance (no path, NaN) counts as "far": it
//! contributes 0.
//!
//! Conventions (habitat): +Y up, forward −Z; `yaw_rad` about +Y, counter-clockwise seen
//! from above, forward = `(-sin yaw, 0, -cos yaw)`; so "clockwise of the heading" is towards
//! the agent's right, `(cos yaw, 0, -sin yaw)`.
//!
//! Must not know: the simulator (`scene`, `pedsim`, `task`), wgpu or candle. Every input is a
//! plain `glam::Vec3` or number; nothing here allocates except [`targets`].

use glam::Vec3;
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;

/// Which distance a proximity feature uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DistanceKind {
    /// Straight-line distance in the xz plane (the paper's `‖δ‖₂`).
    #[default]
    Euclidean,
    /// Shortest-path distance on the navmesh, from a caller-supplied closure.
    Geodesic,
}

/// Parameters of the Risk and Proximity-Compass targets. `Default` is the paper on HM3D-S.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ProximityConfig {
    /// `D_r`: distance at which risk falls to 0 (paper: 3 m).
    pub risk_radius_m: f32,
    /// `D_c`: distance at which a compass sector falls to 0 (paper: 9 m HM3D, 6 m Gibson).
    pub compass_radius_m: f32,
    /// `k`: number of compass sectors (paper: 8).
    pub compass_sectors: usize,
    /// Distance used by the risk (paper formula: Euclidean; reference code: geodesic).
    pub risk_distance: DistanceKind,
    /// Distance used by the compass (paper and reference: Euclidean).
    pub compass_distance: DistanceKind,
}

impl Default for ProximityConfig {
    fn default() -> Self {
        Self::hm3d()
    }
}

impl ProximityConfig {
    /// Paper values for HM3D-S: `D_r` = 3 m, `D_c` = 9 m, 8 sectors, Euclidean distances.
    pub fn hm3d() -> Self {
        Self {
            risk_radius_m: 3.0,
            compass_radius_m: 9.0,
            compass_sectors: 8,
            risk_distance: DistanceKind::Euclidean,
            compass_distance: DistanceKind::Euclidean,
        }
    }

    /// Paper values for Gibson4+: as [`ProximityConfig::hm3d`] with `D_c` = 6 m.
    pub fn gibson() -> Self {
        Self {
            compass_radius_m: 6.0,
            ..Self::hm3d()
        }
    }

    /// The authors' reference code: as the paper on HM3D, but risk on geodesic distance.
    pub fn reference() -> Self {
        Self {
            risk_distance: DistanceKind::Geodesic,
            ..Self::hm3d()
        }
    }

    /// Whether any feature needs a geodesic distance.
    pub fn needs_geodesic(&self) -> bool {
        self.risk_distance == DistanceKind::Geodesic
            || self.compass_distance == DistanceKind::Geodesic
    }
}

/// Risk and compass values of one step.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ProximityTargets {
    /// Risk in `[0, 1]`.
    pub risk: f32,
    /// One value in `[0, 1]` per sector, clockwise from the heading (`compass_sectors` long).
    pub compass: Vec<f32>,
}

/// Straight-line distance between `a` and `b` in the xz plane (y ignored).
#[inline]
pub fn euclidean_xz(a: Vec3, b: Vec3) -> f32 {
    let dx = b.x - a.x;
    let dz = b.z - a.z;
    (dx * dx + dz * dz).sqrt()
}

/// `clamp(1 − dist / radius, 0, 1)`; a non-finite (no path) or NaN distance gives 0.
#[inline]
pub fn proximity_value(dist_m: f32, radius_m: f32) -> f32 {
    let v = 1.0 - dist_m / radius_m;
    if v.is_nan() { 0.0 } else { v.clamp(0.0, 1.0) }
}

/// Risk from the agent–person distances: `clamp(1 − min d / D_r, 0, 1)`; 0 with no people.
pub fn risk(dists_m: &[f32], cfg: &ProximityConfig) -> f32 {
    let min = dists_m
        .iter()
        .copied()
        .filter(|d| !d.is_nan())
        .fold(f32::INFINITY, f32::min);
    proximity_value(min, cfg.risk_radius_m)
}

/// Angle of `person_pos − agent_pos` measured clockwise (seen from above) from the agent
/// heading, in `[0, 2π)`, computed in f64. A person exactly at the agent gives 0.
pub fn clockwise_angle(agent_pos: Vec3, agent_yaw_rad: f32, person_pos: Vec3) -> f64 {
    let dx = f64::from(person_pos.x) - f64::from(agent_pos.x);
    let dz = f64::from(person_pos.z) - f64::from(agent_pos.z);
    if dx == 0.0 && dz == 0.0 {
        return 0.0; // atan2(±0, ±0) would depend on the signs of zeros
    }
    let yaw = f64::from(agent_yaw_rad);
    let (s, c) = yaw.sin_cos();
    // forward = (-sin, -cos), right (clockwise of forward) = (cos, -sin) in (x, z).
    let ahead = -s * dx - c * dz;
    let right = c * dx - s * dz;
    let a = right.atan2(ahead);
    if a < 0.0 { a + TAU } else { a }
}

/// Relative tolerance (in sector widths) below which an angle just short of a sector boundary
/// is put in the sector that starts there: it absorbs f32 rounding of positions placed exactly
/// on a boundary (≈ 8e-6 rad for k = 8) without moving boundaries measurably.
const BOUNDARY_SNAP: f64 = 1e-5;

/// Compass sector of `person_pos` (0 = starting at the heading, counting clockwise), for `k`
/// sectors. `k = 0` is treated as 1.
pub fn compass_sector(agent_pos: Vec3, agent_yaw_rad: f32, person_pos: Vec3, k: usize) -> usize {
    let k = k.max(1);
    let a = clockwise_angle(agent_pos, agent_yaw_rad, person_pos);
    let s = a * k as f64 / TAU + BOUNDARY_SNAP;
    // s ∈ [0, k + snap); an angle a hair below 2π belongs to sector 0 after snapping.
    (s.floor() as usize) % k
}

/// Proximity Compass from people positions and their (already chosen) distances to the agent.
///
/// `out.len()` is the number of sectors `k` (normally `cfg.compass_sectors`); `people` and
/// `dists_m` pair up index by index (extra entries of the longer one are ignored). Only
/// `cfg.compass_radius_m` is read from `cfg`. Allocates nothing.
pub fn compass(
    agent_pos: Vec3,
    agent_yaw_rad: f32,
    people: &[Vec3],
    dists_m: &[f32],
    cfg: &ProximityConfig,
    out: &mut [f32],
) {
    debug_assert_eq!(people.len(), dists_m.len(), "one distance per person");
    out.fill(0.0);
    let k = out.len();
    if k == 0 {
        return;
    }
    for (&p, &d) in people.iter().zip(dists_m) {
        let j = compass_sector(agent_pos, agent_yaw_rad, p, k);
        // The nearest person of a sector gives the largest value: max over values = min over d.
        out[j] = out[j].max(proximity_value(d, cfg.compass_radius_m));
    }
}

/// Risk and compass of one step, writing into `out` (its compass resized to
/// `cfg.compass_sectors`; after the first call nothing is allocated).
///
/// `geodesic(agent, person)` gives the navmesh distance (∞ when there is no path); it is
/// called at most once per person and only when a feature of `cfg` asks for
/// [`DistanceKind::Geodesic`]. With `geodesic = None` every distance is Euclidean, whatever
/// `cfg` asks (use [`ProximityConfig::needs_geodesic`] to check you pass one).
pub fn targets_into(
    agent_pos: Vec3,
    agent_yaw_rad: f32,
    people: &[Vec3],
    cfg: &ProximityConfig,
    geodesic: Option<&dyn Fn(Vec3, Vec3) -> f32>,
    out: &mut ProximityTargets,
) {
    let k = cfg.compass_sectors.max(1);
    out.compass.clear();
    out.compass.resize(k, 0.0);
    let mut min_risk_d = f32::INFINITY;
    for &p in people {
        let eucl = euclidean_xz(agent_pos, p);
        let geo = match geodesic {
            Some(g) if cfg.needs_geodesic() => g(agent_pos, p),
            _ => eucl,
        };
        let pick = |kind| match kind {
            DistanceKind::Euclidean => eucl,
            DistanceKind::Geodesic => geo,
        };
        let d_risk = pick(cfg.risk_distance);
        if d_risk < min_risk_d {
            min_risk_d = d_risk;
        }
        let j = compass_sector(agent_pos, agent_yaw_rad, p, k);
        let v = proximity_value(pick(cfg.compass_distance), cfg.compass_radius_m);
        out.compass[j] = out.compass[j].max(v);
    }
    out.risk = proximity_value(min_risk_d, cfg.risk_radius_m);
}

/// Risk and compass of one step (see [`targets_into`], which reuses its output buffer).
pub fn targets(
    agent_pos: Vec3,
    agent_yaw_rad: f32,
    people: &[Vec3],
    cfg: &ProximityConfig,
    geodesic: Option<&dyn Fn(Vec3, Vec3) -> f32>,
) -> ProximityTargets {
    let mut out = ProximityTargets::default();
    targets_into(agent_pos, agent_yaw_rad, people, cfg, geodesic, &mut out);
    out
}
