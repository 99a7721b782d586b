//! Spawning people for an episode (SPEC §3, the reference code's rules).

use glam::Vec3;
use rand::Rng;
use scene::NavMesh;

use crate::{PedsimError, PersonSpec, Result};

/// Where and how fast people are spawned.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct SpawnConfig {
    /// People per episode (paper: 3).
    pub num_people: usize,
    /// Lower bound of the uniform speed draw, m/s.
    pub speed_min_mps: f32,
    /// Upper bound of the uniform speed draw, m/s.
    pub speed_max_mps: f32,
    /// Initial minimum start–end geodesic distance, metres (shrinks on failed tries).
    pub min_geodesic_m: f32,
    /// Factor applied to the minimum geodesic after each failed end-point try.
    pub shrink: f32,
    /// Same floor: |Δy| below this between the agent start, a person's start and its end.
    pub max_dy_m: f32,
    /// A person's start is farther than this from the agent start (xz), metres.
    pub min_agent_distance_m: f32,
    /// Tries per point before giving up.
    pub max_tries: u32,
}

impl SpawnConfig {
    /// The paper: speeds U[0.45, 0.50] m/s.
    pub fn paper() -> Self {
        Self {
            num_people: 3,
            speed_min_mps: 0.45,
            speed_max_mps: 0.50,
            min_geodesic_m: 3.0,
            shrink: 0.95,
            max_dy_m: 0.6,
            min_agent_distance_m: 0.5,
            max_tries: 1000,
        }
    }

    /// The authors' reference code: speeds U[0.15, 0.25) m/s.
    pub fn reference() -> Self {
        Self {
            speed_min_mps: 0.15,
            speed_max_mps: 0.25,
            ..Self::paper()
        }
    }
}

impl Default for SpawnConfig {
    fn default() -> Self {
        Self::paper()
    }
}

/// Draws `cfg.num_people` people for an episode whose agent starts at `agent_start`.
///
/// Each person's start is a navigable point on the agent's island, on the agent's floor
/// (|Δy| < `max_dy_m`) and more than `min_agent_distance_m` from the agent start. Its end is on
/// the same island and floor with a start–end geodesic above a threshold that starts at
/// `min_geodesic_m` and shrinks by `shrink` after each failed try (so spawning always ends in
/// a small room). Speeds are uniform in `[speed_min_mps, speed_max_mps)`.
pub fn spawn_people<R: Rng + ?Sized>(
    navmesh: &NavMesh,
    agent_start: Vec3,
    cfg: &SpawnConfig,
    rng: &mut R,
) -> Result<Vec<PersonSpec>> {
    let speeds_ok = cfg.speed_min_mps > 0.0 && cfg.speed_max_mps >= cfg.speed_min_mps;
    let shrink_ok = cfg.shrink > 0.0 && cfg.shrink < 1.0;
    if !(speeds_ok && shrink_ok) {
        return Err(PedsimError::Config(format!(
            "spawn speeds [{}, {}) must be positive and ordered, shrink {} in (0, 1)",
            cfg.speed_min_mps, cfg.speed_max_mps, cfg.shrink
        )));
    }
    let island = navmesh.island_of(agent_start);
    // Sampling the largest island only (when the agent is on it) wastes no draws.
    let on_largest = island == Some(navmesh.largest_island());
    let mut out = Vec::with_capacity(cfg.num_people);
    for index in 0..cfg.num_people {
        let start = sample(navmesh, rng, cfg.max_tries, on_largest, |p| {
            navmesh.island_of(p) == island
                && (p.y - agent_start.y).abs() < cfg.max_dy_m
                && planar_dist(p, agent_start) > cfg.min_agent_distance_m
        })
        .ok_or(PedsimError::Spawn {
            index,
            what: "start",
            tries: cfg.max_tries,
        })?;
        let mut threshold = cfg.min_geodesic_m;
        let mut end = None;
        for _ in 0..cfg.max_tries {
            let p = navmesh.sample_navigable(rng, on_largest);
            if navmesh.island_of(p) == island && (p.y - start.y).abs() < cfg.max_dy_m {
                let g = navmesh.geodesic_distance(start, p);
                if g.is_finite() && g > threshold {
                    end = Some(p);
                    break;
                }
            }
            threshold *= cfg.shrink;
        }
        let end = end.ok_or(PedsimError::Spawn {
            index,
            what: "end",
            tries: cfg.max_tries,
        })?;
        let speed_mps = if cfg.speed_max_mps > cfg.speed_min_mps {
            rng.random_range(cfg.speed_min_mps..cfg.speed_max_mps)
        } else {
            cfg.speed_min_mps
        };
        out.push(PersonSpec {
            start,
            end,
            speed_mps,
        });
    }
    Ok(out)
}

fn sample<R: Rng + ?Sized>(
    navmesh: &NavMesh,
    rng: &mut R,
    tries: u32,
    largest_island_only: bool,
    ok: impl Fn(Vec3) -> bool,
) -> Option<Vec3> {
    (0..tries)
        .map(|_| navmesh.sample_navigable(rng, largest_island_only))
        .find(|p| ok(*p))
}

fn planar_dist(a: Vec3, b: Vec3) -> f32 {
    glam::Vec2::new(a.x - b.x, a.z - b.z).length()
}
