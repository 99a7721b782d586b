//! Scripted agents for baselines, tests and teachers: `oracle`, `oracle_yield`, `planner`
//! (the privileged planner, module `planner`) and `random`.
//!
//! Scripted agents may read privileged state (the navmesh, the goal, the people) through the
//! [`Env`] they are given.

mod planner;

pub use planner::{Planner, PlannerConfig};

use glam::Vec3;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use scene::{wrap_angle, yaw_from_direction};

use crate::env::Env;
use crate::metrics::EpisodeMetrics;
use crate::{Result, TaskError};

/// Something that picks actions `[lin_vel, ang_vel]` in `[-1, 1]²`.
pub trait Agent: Send {
    /// Called after each reset, before the first `act` of the episode.
    fn reset(&mut self, _env: &Env) {}
    /// The action for the env's current state.
    fn act(&mut self, env: &Env, rng: &mut ChaCha8Rng) -> [f32; 2];
}

/// Parameters of the oracle agents.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct OracleConfig {
    /// Move only when the heading is within this of the next waypoint, degrees.
    pub align_tolerance_deg: f32,
    /// `oracle_yield`: stop while a person is closer than this in front, metres.
    pub yield_distance_m: f32,
    /// `oracle_yield`: "in front" = within this of the heading, degrees.
    pub yield_half_angle_deg: f32,
}

impl Default for OracleConfig {
    fn default() -> Self {
        Self {
            align_tolerance_deg: 5.0,
            yield_distance_m: 1.0,
            yield_half_angle_deg: 90.0,
        }
    }
}

/// Follows the navmesh shortest path to the goal at full speed, blind to people: turns toward
/// the next waypoint, goes when roughly aligned. With `yield_to_people` it is
/// `oracle_yield`: it stands still (still turning) while a person is within
/// `yield_distance_m` in front.
#[derive(Debug, Clone, Default)]
pub struct Oracle {
    cfg: OracleConfig,
    yield_to_people: bool,
}

impl Oracle {
    /// The blind oracle.
    pub fn new(cfg: OracleConfig) -> Self {
        Self {
            cfg,
            yield_to_people: false,
        }
    }

    /// The oracle that yields to people in front.
    pub fn yielding(cfg: OracleConfig) -> Self {
        Self {
            cfg,
            yield_to_people: true,
        }
    }

    /// The next waypoint of the shortest path from the agent to the goal.
    fn next_waypoint(env: &Env) -> Vec3 {
        let pos = env.pose().position;
        let goal = env.goal();
        match env.scene().navmesh.shortest_path(pos, goal) {
            Some(path) => path
                .iter()
                .skip(1)
                .copied()
                .find(|w| (*w - pos).x.hypot((*w - pos).z) > 1e-3)
                .unwrap_or(goal),
            None => goal,
        }
    }

    fn person_in_front(&self, env: &Env) -> bool {
        let pose = env.pose();
        let half = self.cfg.yield_half_angle_deg.to_radians();
        env.people().iter().any(|p| {
            let d = p.position - pose.position;
            let dist = d.x.hypot(d.z);
            dist < self.cfg.yield_distance_m
                && wrap_angle(yaw_from_direction(d) - pose.yaw_rad).abs() < half
        })
    }
}

impl Agent for Oracle {
    fn act(&mut self, env: &Env, _rng: &mut ChaCha8Rng) -> [f32; 2] {
        let cfg = env.config();
        let pose = env.pose();
        let wp = Self::next_waypoint(env);
        let d = wp - pose.position;
        let dist = d.x.hypot(d.z);
        let err = if dist > 0.0 {
            wrap_angle(yaw_from_direction(d) - pose.yaw_rad)
        } else {
            0.0
        };
        let max_turn = cfg.max_ang_vel_deg_s.to_radians() * cfg.dt_s;
        // +ang is clockwise, i.e. decreases yaw.
        let ang = (-err / max_turn).clamp(-1.0, 1.0);
        let aligned = err.abs() <= self.cfg.align_tolerance_deg.to_radians();
        let blocked = self.yield_to_people && self.person_in_front(env);
        let lin = cfg.linear_action(if aligned && !blocked {
            (dist / (cfg.max_lin_vel_mps * cfg.dt_s)).min(1.0)
        } else {
            0.0
        });
        [lin, ang]
    }
}

/// Uniform random actions in `[-1, 1]²`.
#[derive(Debug, Clone, Copy, Default)]
pub struct RandomAgent;

impl Agent for RandomAgent {
    fn act(&mut self, _env: &Env, rng: &mut ChaCha8Rng) -> [f32; 2] {
        [rng.random_range(-1.0..=1.0), rng.random_range(-1.0..=1.0)]
    }
}

/// The names [`scripted_agent`] knows, in the report's order.
pub const SCRIPTED_AGENTS: [&str; 4] = ["oracle", "oracle_yield", "planner", "random"];

/// A scripted agent by name: `oracle`, `oracle_yield`, `planner` (its default
/// [`PlannerConfig`] with `cfg` as the waypoint following) or `random`.
pub fn scripted_agent(name: &str, cfg: OracleConfig) -> Result<Box<dyn Agent>> {
    match name {
        "oracle" => Ok(Box::new(Oracle::new(cfg))),
        "oracle_yield" => Ok(Box::new(Oracle::yielding(cfg))),
        "planner" => Ok(Box::new(Planner::new(PlannerConfig {
            oracle: cfg,
            ..PlannerConfig::default()
        }))),
        "random" => Ok(Box::new(RandomAgent)),
        other => Err(TaskError::Config(format!(
            "unknown scripted agent {other:?} (expected oracle, oracle_yield, planner or random)"
        ))),
    }
}

/// Runs `env`'s current episode to its end with `agent` (the env must be freshly reset);
/// returns its measures.
pub fn run_episode(
    env: &mut Env,
    agent: &mut dyn Agent,
    rng: &mut ChaCha8Rng,
) -> Result<EpisodeMetrics> {
    agent.reset(env);
    while !env.is_done() {
        let a = agent.act(env, rng);
        env.step(a)?;
    }
    Ok(env.metrics())
}
