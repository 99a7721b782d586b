//! Episode specifications and their validation against a scene.

use glam::Vec3;
use pedsim::PersonSpec;
use scene::{NavMesh, Pose};

use crate::{Result, TaskConfig, TaskError};

/// One SocialNav episode: where the agent starts, where the goal is, and who walks around.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EpisodeSpec {
    /// Unique id within its dataset (habitat's `episode_id`).
    pub episode_id: String,
    /// Scene the episode takes place in (habitat's `scene_id`).
    pub scene_id: String,
    /// Agent start pose.
    pub start: Pose,
    /// Goal position.
    pub goal: Vec3,
    /// Geodesic start → goal distance stored with the episode (SPL's ℓ), metres.
    pub geodesic_distance_m: f32,
    /// The people of the episode.
    pub people: Vec<PersonSpec>,
}

/// An episode checked against a navmesh: start and goal snapped onto it, geodesic measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CheckedEpisode {
    /// Start position on the navmesh.
    pub start: Vec3,
    /// Goal position on the navmesh (the navigable point nearest the stored goal).
    pub goal: Vec3,
    /// Geodesic start → goal on this navmesh, metres.
    pub geodesic_m: f32,
}

/// Rejects an episode whose start is off the navmesh (beyond
/// `cfg.start_snap_tolerance_m`), whose goal is unreachable from the start (another island,
/// or farther than `cfg.success_distance_m` from the navmesh), whose numbers are not finite,
/// or whose people have a speed that is not positive or a start or end off the navmesh
/// (beyond the same tolerance). Errors name the episode.
pub fn validate_episode(
    navmesh: &NavMesh,
    spec: &EpisodeSpec,
    cfg: &TaskConfig,
) -> Result<CheckedEpisode> {
    let bad = |reason: String| TaskError::BadEpisode {
        episode_id: spec.episode_id.clone(),
        reason,
    };
    if !spec.start.position.is_finite() || !spec.start.yaw_rad.is_finite() {
        return Err(bad(format!("non-finite start pose {:?}", spec.start)));
    }
    if !spec.goal.is_finite() {
        return Err(bad(format!("non-finite goal {}", spec.goal)));
    }
    if !(spec.geodesic_distance_m.is_finite() && spec.geodesic_distance_m >= 0.0) {
        return Err(bad(format!(
            "geodesic_distance {} is not a finite non-negative number",
            spec.geodesic_distance_m
        )));
    }
    let start = if navmesh.is_navigable(spec.start.position) {
        spec.start.position
    } else {
        let snapped = navmesh.snap(spec.start.position);
        let distance_m = snapped.map_or(f32::INFINITY, |s| s.distance(spec.start.position));
        match snapped {
            Some(s) if distance_m <= cfg.start_snap_tolerance_m => s,
            _ => {
                return Err(TaskError::StartOffNavmesh {
                    episode_id: spec.episode_id.clone(),
                    start: spec.start.position,
                    distance_m,
                });
            }
        }
    };
    let unreachable = || TaskError::GoalUnreachable {
        episode_id: spec.episode_id.clone(),
        start: spec.start.position,
        goal: spec.goal,
    };
    // A goal farther from the navmesh than the success radius can never be reached.
    let goal = if navmesh.is_navigable(spec.goal) {
        spec.goal
    } else {
        navmesh
            .snap(spec.goal)
            .filter(|g| g.distance(spec.goal) <= cfg.success_distance_m)
            .ok_or_else(unreachable)?
    };
    let geodesic_m = navmesh.geodesic_distance(start, goal);
    if !geodesic_m.is_finite() {
        return Err(unreachable());
    }
    for (i, p) in spec.people.iter().enumerate() {
        if !(p.start.is_finite() && p.end.is_finite()) {
            return Err(bad(format!("person {i} has a non-finite start or end")));
        }
        if !(p.speed_mps.is_finite() && p.speed_mps > 0.0) {
            return Err(bad(format!(
                "person {i} speed {} m/s is not positive",
                p.speed_mps
            )));
        }
        for (what, at) in [("start", p.start), ("end", p.end)] {
            let off_m = if navmesh.is_navigable(at) {
                0.0
            } else {
                navmesh.snap(at).map_or(f32::INFINITY, |s| s.distance(at))
            };
            if off_m > cfg.start_snap_tolerance_m {
                return Err(bad(format!(
                    "person {i} {what} {at} is off the navmesh ({off_m} m from it, beyond \
                     start_snap_tolerance_m {})",
                    cfg.start_snap_tolerance_m
                )));
            }
        }
    }
    Ok(CheckedEpisode {
        start,
        goal,
        geodesic_m,
    })
}
