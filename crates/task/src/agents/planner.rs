//! `planner`: the privileged planner ("know the ceiling", issue 24).
//!
//! It sees what the simulator knows — the navmesh, the goal and the people with their routes —
//! and plans around the people in space and time. Its collisions mark what is avoidable, its
//! success is the ceiling a learned agent is measured against.
//!
//! Every step:
//! 1. **Predict** the people `horizon_steps` ahead by stepping a copy of the env's
//!    [`pedsim::Crowd`] (their back-and-forth routes, speeds and in-place turns). Without
//!    reactive mode this is exactly what will happen; in reactive mode the copy does not see
//!    the agent (people's ORCA reactions are ignored, they only make things safer).
//! 2. **Check the oracle's plan**: the blind oracle's waypoint following (the same rule as
//!    [`super::Oracle`]) simulated over the horizon with the task's kinematics (move along the
//!    heading, filtered by `NavMesh::try_step`, then turn). When it never comes within
//!    `comfort_m` of a predicted person, the planner acts as the oracle.
//! 3. Otherwise **search** candidate plans: a prefix action `(lin, ang)` from a discretised set
//!    held for `k` steps, then the oracle's waypoint following for the rest of the horizon.
//!    A plan's cost, in seconds, is the time to the goal (the step it arrives, or the horizon
//!    plus `geodesic / v_max` plus the turn still needed toward the next waypoint), plus a
//!    penalty per step closer than `comfort_m` to a person, plus a hard penalty for a predicted
//!    contact (swept, as the env tests it, within `human_collision_distance_m + margin_m`),
//!    larger the earlier it comes. The first action of the cheapest plan is taken (the oracle's
//!    plan wins ties), and everything is planned again next step.
//!
//! Deterministic: no randomness, a fixed candidate order, strict improvement to replace the
//! best. Goal distances come from a per-episode `GoalField`, built on the first `reset`/`act`
//! of an episode (and again whenever the env's scene or goal changes, so it also works under a
//! `VecEnv`'s auto-reset).

use std::sync::Arc;

use glam::Vec3;
use rand_chacha::ChaCha8Rng;
use scene::{GoalField, Scene, forward_from_yaw, wrap_angle, yaw_from_direction};

use super::{Agent, OracleConfig};
use crate::env::{Env, closest_approach};

/// Parameters of the [`Planner`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct PlannerConfig {
    /// How far ahead people are predicted and plans simulated, steps.
    pub horizon_steps: u32,
    /// Clearance kept beyond the task's `human_collision_distance_m`, metres.
    pub margin_m: f32,
    /// Closer than this to a person costs `proximity_cost_s` per step (scaled), metres; also
    /// the distance under which the oracle's own plan is no longer trusted.
    pub comfort_m: f32,
    /// Cost of one step spent at the collision distance, seconds (falls quadratically to 0 at
    /// `comfort_m`).
    pub proximity_cost_s: f32,
    /// Cost of a predicted contact at the last step of the horizon, seconds; one `horizon`
    /// step earlier adds this again.
    pub collision_cost_s: f32,
    /// Cost of each metre driven beyond the plan's progress along the geodesic (a detour,
    /// backing up and coming again), seconds per metre: keeps SPL up.
    pub detour_cost_s_per_m: f32,
    /// The waypoint following of the oracle's plan (its `align_tolerance_deg`).
    pub oracle: OracleConfig,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        Self {
            horizon_steps: 15,
            margin_m: 0.1,
            comfort_m: 0.7,
            proximity_cost_s: 1.0,
            collision_cost_s: 1000.0,
            detour_cost_s_per_m: 8.0,
            oracle: OracleConfig::default(),
        }
    }
}

/// Prefix actions are held for one of these step counts.
const HOLD_STEPS: [u32; 5] = [1, 2, 3, 5, 8];
/// Angular actions of the prefixes.
const ANG_ACTIONS: [f32; 5] = [-1.0, -0.5, 0.0, 0.5, 1.0];
/// Linear speeds of the prefixes as fractions of `max_lin_vel_mps` (negative = backwards, used
/// only where the task's range allows it).
const LIN_FRACTIONS: [f32; 5] = [1.0, 0.5, 0.0, -0.5, -1.0];
/// A waypoint closer than this counts as reached by the simulated waypoint following, metres.
const WAYPOINT_REACHED_M: f32 = 0.02;

/// The privileged planner (see the module docs). `Send`, deterministic, allocation per step
/// limited to the path query and the crowd copy.
#[derive(Debug, Clone, Default)]
pub struct Planner {
    cfg: PlannerConfig,
    field: Option<EpisodeField>,
    /// Predicted people positions, `(horizon + 1) × people`, row `t` = after `t` steps.
    pred: Vec<Vec3>,
    /// Acts that ran the search (the oracle's plan was not clean), since construction.
    searches: u64,
    /// Acts, since construction.
    acts: u64,
}

/// The goal field of one episode and what it was built for.
#[derive(Debug, Clone)]
struct EpisodeField {
    scene: Arc<Scene>,
    goal: Vec3,
    field: GoalField,
}

/// One simulated plan's prefix: `(lin speed m/s, ang action)` held for `steps`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Prefix {
    lin_mps: f32,
    ang: f32,
    steps: u32,
}

/// Kinematics and thresholds of one act, read from the task config.
#[derive(Debug, Clone, Copy)]
struct Limits {
    v_max: f32,
    max_turn_rad: f32,
    dt: f32,
    align_rad: f32,
    success_m: f32,
    contact_m: f32,
    comfort_m: f32,
}

impl Planner {
    /// A planner with `cfg`.
    pub fn new(cfg: PlannerConfig) -> Self {
        Self {
            cfg,
            ..Self::default()
        }
    }

    /// `(acts, acts that searched)` since construction: how often people forced a plan.
    pub fn search_counts(&self) -> (u64, u64) {
        (self.acts, self.searches)
    }

    fn ensure_field(&mut self, env: &Env) {
        let fresh = self
            .field
            .as_ref()
            .is_some_and(|f| Arc::ptr_eq(&f.scene, env.scene()) && f.goal == env.goal());
        if !fresh {
            self.field = Some(EpisodeField {
                scene: env.scene().clone(),
                goal: env.goal(),
                field: env.scene().navmesh.goal_field(env.goal()),
            });
        }
    }

    /// Fills `pred` with the people's positions over the horizon.
    fn predict(&mut self, env: &Env) {
        let h = self.cfg.horizon_steps as usize;
        let mut crowd = env.crowd().clone();
        self.pred.clear();
        self.pred.extend(crowd.poses().iter().map(|p| p.position));
        for _ in 0..h {
            crowd.step(&env.scene().navmesh, None);
            self.pred.extend(crowd.poses().iter().map(|p| p.position));
        }
    }

    fn limits(&self, env: &Env) -> Limits {
        let c = env.config();
        let contact_m = c.human_collision_distance_m + self.cfg.margin_m;
        Limits {
            v_max: c.max_lin_vel_mps,
            max_turn_rad: c.max_ang_vel_deg_s.to_radians() * c.dt_s,
            dt: c.dt_s,
            align_rad: self.cfg.oracle.align_tolerance_deg.to_radians(),
            success_m: c.success_distance_m,
            contact_m,
            comfort_m: self.cfg.comfort_m.max(contact_m + 1e-3),
        }
    }

    /// Cost of one plan (seconds) and its first action `[lin m/s, ang]`. With `clean_only`
    /// it stops at the first step closer than `comfort_m` to a person and returns `None`.
    fn simulate(
        &self,
        env: &Env,
        lim: &Limits,
        path: &[Vec3],
        prefix: Option<Prefix>,
        clean_only: bool,
    ) -> Option<(f32, [f32; 2])> {
        let navmesh = &env.scene().navmesh;
        let n = env.people().len();
        let h = self.cfg.horizon_steps;
        let mut pos = env.pose().position;
        let mut yaw = env.pose().yaw_rad;
        let mut wp = 1usize.min(path.len().saturating_sub(1));
        let mut first = None;
        let mut penalty = 0.0f32;
        let mut arrived = None;
        let mut contact = None;
        let mut driven_m = 0.0f32;
        for t in 1..=h {
            let (lin_mps, ang) = match prefix {
                Some(p) if t <= p.steps => (p.lin_mps, p.ang),
                _ => follow(pos, yaw, path, &mut wp, lim),
            };
            first.get_or_insert([lin_mps, ang]);
            let from = pos;
            if lin_mps != 0.0 {
                let asked = from + forward_from_yaw(yaw) * (lin_mps * lim.dt);
                pos = navmesh.try_step(from, asked).position;
                driven_m += planar_len(pos - from);
            }
            yaw = wrap_angle(yaw - ang * lim.max_turn_rad);
            let row = t as usize * n;
            let prev = row - n;
            for i in 0..n {
                let d = closest_approach(from, pos, self.pred[prev + i], self.pred[row + i]);
                if d < lim.comfort_m {
                    if clean_only {
                        return None;
                    }
                    let x = (lim.comfort_m - d) / (lim.comfort_m - lim.contact_m);
                    penalty += self.cfg.proximity_cost_s * x.min(1.0).powi(2);
                }
                if d < lim.contact_m && contact.is_none() {
                    contact = Some(t);
                }
            }
            if contact.is_some() {
                break;
            }
            if pos != from && self.goal_distance(env, pos) < lim.success_m {
                arrived = Some(t);
                break;
            }
        }
        if clean_only {
            return first.map(|a| (0.0, a));
        }
        let d_end = if arrived.is_some() {
            0.0
        } else {
            self.goal_distance(env, pos)
        };
        let time_s = match arrived {
            Some(t) => t as f32 * lim.dt,
            None => {
                let steps_done = contact.unwrap_or(h) as f32;
                let target = path.get(wp).copied().unwrap_or(pos);
                let err = heading_error(pos, yaw, target);
                steps_done * lim.dt + d_end / lim.v_max + err.abs() / lim.max_turn_rad * lim.dt
            }
        };
        let progress_m = env.distance_to_goal_m() - d_end;
        let detour = self.cfg.detour_cost_s_per_m * (driven_m - progress_m).max(0.0);
        let collision = contact.map_or(0.0, |t| {
            self.cfg.collision_cost_s * (1.0 + (h - t) as f32 / h as f32)
        });
        first.map(|a| (time_s + penalty + collision + detour, a))
    }

    fn goal_distance(&self, env: &Env, p: Vec3) -> f32 {
        match &self.field {
            Some(f) => f.field.distance(&env.scene().navmesh, p),
            None => env.scene().navmesh.geodesic_distance(p, env.goal()),
        }
    }
}

/// The oracle's waypoint following from `(pos, yaw)` along `path` (advancing `wp` past reached
/// waypoints): `(lin m/s, ang action)`.
fn follow(pos: Vec3, yaw: f32, path: &[Vec3], wp: &mut usize, lim: &Limits) -> (f32, f32) {
    while *wp + 1 < path.len() && planar_len(path[*wp] - pos) <= WAYPOINT_REACHED_M {
        *wp += 1;
    }
    let Some(&target) = path.get(*wp) else {
        return (0.0, 0.0);
    };
    let dist = planar_len(target - pos);
    let err = heading_error(pos, yaw, target);
    let ang = (-err / lim.max_turn_rad).clamp(-1.0, 1.0);
    let lin = if err.abs() <= lim.align_rad {
        (dist / lim.dt).min(lim.v_max)
    } else {
        0.0
    };
    (lin, ang)
}

/// Signed yaw from the heading at `pos` to `target` (0 when on it).
fn heading_error(pos: Vec3, yaw: f32, target: Vec3) -> f32 {
    let d = target - pos;
    if planar_len(d) > 1e-6 {
        wrap_angle(yaw_from_direction(d) - yaw)
    } else {
        0.0
    }
}

fn planar_len(v: Vec3) -> f32 {
    v.x.hypot(v.z)
}

impl Agent for Planner {
    fn reset(&mut self, env: &Env) {
        self.ensure_field(env);
    }

    fn act(&mut self, env: &Env, _rng: &mut ChaCha8Rng) -> [f32; 2] {
        self.ensure_field(env);
        self.acts += 1;
        let cfg = env.config();
        let lim = self.limits(env);
        let pos = env.pose().position;
        let goal = env.goal();
        let path = env
            .scene()
            .navmesh
            .shortest_path(pos, goal)
            .map(|mut p| {
                p.dedup_by(|b, a| planar_len(*b - *a) <= 1e-3);
                p
            })
            .unwrap_or_else(|| vec![pos, goal]);
        let to_action = |a: [f32; 2]| [cfg.linear_action(a[0] / lim.v_max), a[1]];
        if env.people().is_empty() {
            let mut wp = 1usize.min(path.len() - 1);
            let (lin, ang) = follow(pos, env.pose().yaw_rad, &path, &mut wp, &lim);
            return to_action([lin, ang]);
        }
        self.predict(env);
        if let Some((_, a)) = self.simulate(env, &lim, &path, None, true) {
            return to_action(a);
        }
        self.searches += 1;
        let mut best = self
            .simulate(env, &lim, &path, None, false)
            .unwrap_or((f32::INFINITY, [0.0, 0.0]));
        for &frac in &LIN_FRACTIONS {
            let lin_mps = frac * lim.v_max;
            if lin_mps < cfg.min_lin_vel_mps - 1e-6 {
                continue;
            }
            for &ang in &ANG_ACTIONS {
                for &steps in &HOLD_STEPS {
                    if steps > self.cfg.horizon_steps {
                        continue;
                    }
                    let prefix = Prefix {
                        lin_mps,
                        ang,
                        steps,
                    };
                    if let Some(c) = self.simulate(env, &lim, &path, Some(prefix), false)
                        && c.0 < best.0 - 1e-4
                    {
                        best = c;
                    }
                }
            }
        }
        to_action(best.1)
    }
}
