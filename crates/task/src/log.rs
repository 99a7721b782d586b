//! Trajectory logs (for the evaluator and the encounter protocol) and the trajectory hash.
//!
//! The serde layout is the one `encounters` reads (docs/TRAJECTORY_SCHEMA.md); `task` keeps
//! its own copy of the types because the simulator must not depend on the scorer. A log file
//! is JSON lines: one [`EpisodeLog`] object per line. Round-tripping through `encounters`'
//! reader is tested in the workspace's top-level `tests/` crate.

use std::io::Write;

use glam::Vec3;
use scene::Pose;

use crate::env::Env;
use crate::metrics::EpisodeMetrics;
use crate::{EpisodeSpec, Result};

/// Version of docs/TRAJECTORY_SCHEMA.md written in [`EpisodeLog::schema_version`].
pub const SCHEMA_VERSION: u32 = 1;

/// One person at one step (the schema's `PersonRecord`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PersonRecord {
    /// World position, metres.
    pub position: Vec3,
    /// Heading about +Y, radians.
    pub yaw_rad: f32,
    /// Visible to the agent's camera (instance mask when rendered, else line of sight + FOV).
    pub visible: bool,
    /// Agent–person geodesic distance, metres; `None` (JSON `null`) when no path connects them.
    pub geodesic_m: Option<f32>,
    /// Agent–person Euclidean xz distance, metres.
    pub euclidean_m: f32,
    /// This is the person the agent hit during the move into this step.
    #[serde(default, skip_serializing_if = "is_false")]
    pub collision: bool,
}

fn is_false(b: &bool) -> bool {
    !*b
}

/// One step of an episode; step 0 is the state after the reset (action `[0, 0]`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrajectoryStep {
    /// Step index (0 = after reset).
    pub t: u32,
    /// Agent floor pose after the step (`{"position": [x, y, z], "yaw_rad": …}`).
    pub agent: Pose,
    /// Clipped action `[lin_vel, ang_vel]` of the step.
    pub action: [f32; 2],
    /// Normalised linear velocity of the step: the clipped commanded `lin_vel` in `[-1, 1]`.
    pub lin_vel_norm: f32,
    /// The people after the step.
    pub people: Vec<PersonRecord>,
    /// A human collision happened during the step.
    pub human_collision: bool,
    /// The navmesh shortened the move.
    pub hit_navmesh: bool,
}

impl TrajectoryStep {
    /// Records `env`'s current state as the step that took `action`; `step_dist[i]` is
    /// person `i`'s closest approach during the step.
    pub(crate) fn record(env: &Env, action: [f32; 2], step_dist: &[f32]) -> Self {
        let cfg = env.config();
        let scene = env.scene();
        let agent = env.pose();
        let out = env.last_outcome();
        let half_fov = 0.5 * cfg.visibility.hfov_deg.to_radians();
        let people = env
            .people()
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let d = p.position - agent.position;
                let euclidean_m = d.x.hypot(d.z);
                let geo = scene.navmesh.geodesic_distance(agent.position, p.position);
                let bearing = scene::wrap_angle(scene::yaw_from_direction(d) - agent.yaw_rad);
                let visible = euclidean_m <= cfg.visibility.max_range_m
                    && bearing.abs() <= half_fov
                    && scene.line_of_sight(agent.position, p.position, cfg.visibility.height_m);
                PersonRecord {
                    position: p.position,
                    yaw_rad: p.yaw_rad,
                    visible,
                    geodesic_m: geo.is_finite().then_some(geo),
                    euclidean_m,
                    collision: out.info.human_collision
                        && step_dist
                            .get(i)
                            .is_some_and(|d| *d < cfg.human_collision_distance_m),
                }
            })
            .collect();
        Self {
            t: env.steps(),
            agent,
            action,
            lin_vel_norm: action[0],
            people,
            human_collision: out.info.human_collision,
            hit_navmesh: out.info.hit_navmesh,
        }
    }
}

/// The full log of one episode: one JSON line of docs/TRAJECTORY_SCHEMA.md.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EpisodeLog {
    /// Schema version ([`SCHEMA_VERSION`]).
    pub schema_version: u32,
    /// Episode id.
    pub episode_id: String,
    /// Scene id.
    pub scene_id: String,
    /// Who drove (checkpoint path, `oracle`, …); set by the caller.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub agent: Option<String>,
    /// Seed of the run; set by the caller.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// Goal position.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub goal_position: Option<Vec3>,
    /// ℓ: geodesic start → goal (SPL's), metres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_goal_geodesic_m: Option<f32>,
    /// The episode ended in success.
    pub success: bool,
    /// The episode ended by a human collision.
    pub human_collision: bool,
    /// Steps from the reset (`t = 0`) to the end.
    pub steps: Vec<TrajectoryStep>,
}

impl EpisodeLog {
    pub(crate) fn new(spec: &EpisodeSpec, ell_m: f32) -> Self {
        Self {
            schema_version: SCHEMA_VERSION,
            episode_id: spec.episode_id.clone(),
            scene_id: spec.scene_id.clone(),
            agent: None,
            seed: None,
            goal_position: Some(spec.goal),
            start_goal_geodesic_m: Some(ell_m),
            success: false,
            human_collision: false,
            steps: Vec::new(),
        }
    }

    pub(crate) fn finish(&mut self, m: &EpisodeMetrics) {
        self.success = m.success;
        self.human_collision = m.human_collision;
    }

    /// Writes the log as one JSON line.
    pub fn write_json_line<W: Write>(&self, mut w: W) -> Result<()> {
        serde_json::to_writer(&mut w, self)?;
        w.write_all(b"\n")?;
        Ok(())
    }
}

/// A 64-bit FNV-1a style hash over the words of a trajectory (f32 bit patterns), stable
/// across platforms, thread counts and Rust versions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TrajectoryHash(u64);

impl TrajectoryHash {
    const OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
    const PRIME: u64 = 0x0000_0100_0000_01b3;

    /// The empty hash.
    pub fn new() -> Self {
        Self(Self::OFFSET)
    }

    /// Mixes in one 32-bit word.
    #[inline]
    pub fn word(&mut self, w: u32) {
        self.0 = (self.0 ^ u64::from(w)).wrapping_mul(Self::PRIME);
    }

    /// Mixes in an f32 (by bit pattern; -0.0 and 0.0 differ).
    #[inline]
    pub fn f32(&mut self, x: f32) {
        self.word(x.to_bits());
    }

    fn pose(&mut self, p: &Pose) {
        self.f32(p.position.x);
        self.f32(p.position.y);
        self.f32(p.position.z);
        self.f32(p.yaw_rad);
    }

    pub(crate) fn add_state(&mut self, agent: &Pose, action: [f32; 2], people: &[Pose]) {
        self.pose(agent);
        self.f32(action[0]);
        self.f32(action[1]);
        for p in people {
            self.pose(p);
        }
    }

    pub(crate) fn add_outcome(&mut self, reward: f32, info: &crate::StepInfo) {
        self.f32(reward);
        self.word(
            u32::from(info.success)
                | u32::from(info.hit_navmesh) << 1
                | u32::from(info.moving_backwards) << 2
                | u32::from(info.human_collision) << 3
                | u32::from(info.timeout) << 4,
        );
    }

    /// The hash value.
    pub fn value(&self) -> u64 {
        self.0
    }
}

impl Default for TrajectoryHash {
    fn default() -> Self {
        Self::new()
    }
}
