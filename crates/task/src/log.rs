//! Trajectory logs (the one record of an episode, crate `trajectory`: for the evaluator, the
//! trainer's final evaluation and the encounter protocol) and the trajectory hash.
//!
//! `task` writes `trajectory`'s types (docs/TRAJECTORY_SCHEMA.md), turning its glam values
//! into `[f32; 3]` arrays, and closes each log with what only the simulator knows
//! ([`SimulatorFacts`]), so that `trajectory::episode_metrics` of a log is the episode's
//! [`EpisodeMetrics`]. A log file is JSON lines: one [`EpisodeLog`] object per line.

use std::io::Write;

use scene::Pose;

use crate::env::Env;
use crate::metrics::EpisodeMetrics;
use crate::{EpisodeSpec, Result};

pub use trajectory::{
    EpisodeLog, PersonRecord, PoseRecord, SCHEMA_VERSION, SimulatorFacts, TrajectoryStep,
};

/// Records `env`'s current state as the step that took `action`; `step_dist[i]` is person
/// `i`'s closest approach during the step.
pub(crate) fn record_step(env: &Env, action: [f32; 2], step_dist: &[f32]) -> TrajectoryStep {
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
                position: p.position.to_array(),
                yaw_rad: p.yaw_rad,
                visible,
                // the schema's `null` (no path) is infinity in memory
                geodesic_m: if geo.is_finite() { geo } else { f32::INFINITY },
                euclidean_m,
                collision: out.info.human_collision
                    && step_dist
                        .get(i)
                        .is_some_and(|d| *d < cfg.human_collision_distance_m),
            }
        })
        .collect();
    TrajectoryStep {
        t: env.steps(),
        agent: pose_record(&agent),
        action,
        lin_vel_norm: action[0],
        people,
        human_collision: out.info.human_collision,
        hit_navmesh: out.info.hit_navmesh,
    }
}

fn pose_record(p: &Pose) -> PoseRecord {
    PoseRecord {
        position: p.position.to_array(),
        yaw_rad: p.yaw_rad,
    }
}

/// The log of `spec` before its reset state is recorded; `ell_m` is SPL's ℓ.
pub(crate) fn start(spec: &EpisodeSpec, ell_m: f32) -> EpisodeLog {
    EpisodeLog {
        goal_position: Some(spec.goal.to_array()),
        start_goal_geodesic_m: Some(ell_m),
        ..EpisodeLog::new(spec.episode_id.clone(), spec.scene_id.clone())
    }
}

/// Closes `log` with the episode's end and what only the simulator knows (the measures `m`,
/// STL's optimal time `t_opt_s`, the step length `dt_s`).
pub(crate) fn finish(log: &mut EpisodeLog, m: &EpisodeMetrics, t_opt_s: f32, dt_s: f32) {
    log.success = m.success;
    log.human_collision = m.human_collision;
    log.simulator = Some(SimulatorFacts {
        optimal_time_s: t_opt_s,
        dt_s,
        timeout: m.timeout,
        min_person_distance_m: m.min_person_distance_m,
        distance_to_goal_m: m.distance_to_goal_m,
        clipped_actions: m.clipped_actions,
        backwards_steps: m.backwards_steps,
    });
}

/// Writes `log` as one JSON line.
pub fn write_json_line<W: Write>(log: &EpisodeLog, mut w: W) -> Result<()> {
    serde_json::to_writer(&mut w, log)?;
    w.write_all(b"\n")?;
    Ok(())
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
