//! One SocialNav environment: kinematics with sliding, people, reward, termination,
//! observations, per-episode measures and the optional trajectory log.

use std::sync::Arc;

use glam::Vec3;
use pedsim::{AgentDisc, Crowd};
use proximity::ProximityTargets;
use scene::{GoalField, Pose, Scene, forward_from_yaw, wrap_angle, yaw_from_direction};

use crate::episode::{CheckedEpisode, EpisodeSpec, validate_episode};
use crate::log::{EpisodeLog, TrajectoryHash, TrajectoryStep};
use crate::metrics::{EpisodeMetrics, MetricsAcc, optimal_time_s};
use crate::reward::{RewardEvents, reward};
use crate::{Result, TaskConfig, TaskError};

/// What the agent (and the auxiliary tasks) observe after a step; images come separately
/// from the sensor.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Observation {
    /// Goal in the agent frame as polar `(rho, phi)`: `rho` the xz distance in metres, `phi`
    /// the bearing in radians in `(-π, π]`, counter-clockwise (to the left) positive, as
    /// habitat's PointGoal-with-GPS+compass sensor reports it.
    pub goal_polar: [f32; 2],
    /// `(rho, cos phi, sin phi)`, the policy's position-encoder input.
    pub goal_input: [f32; 3],
    /// The (clipped) action of the previous step, `[0, 0]` after a reset.
    pub prev_action: [f32; 2],
    /// Agent floor pose (privileged).
    pub pose: Pose,
    /// Risk and Proximity Compass targets (privileged, training only).
    pub proximity: ProximityTargets,
}

/// Flags and measures of one step.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct StepInfo {
    /// The geodesic distance to the goal fell below `success_distance_m` (and no collision,
    /// unless `success_beats_collision`).
    pub success: bool,
    /// The navmesh shortened the move (sliding along or stopped by a wall).
    pub hit_navmesh: bool,
    /// `lin_vel < 0`.
    pub moving_backwards: bool,
    /// The agent came within `human_collision_distance_m` of a person during the step (or at
    /// its end without `continuous_collision`), and the step is not a success that beats it.
    pub human_collision: bool,
    /// The step limit ended the episode (a truncation, not a failure of the dynamics).
    pub timeout: bool,
    /// The action had a component outside `[-1, 1]` and was clipped.
    pub action_clipped: bool,
    /// Geodesic distance to the goal after the step, metres.
    pub distance_to_goal_m: f32,
    /// Closest agent–person centre distance during the step (∞ without people), metres.
    pub min_person_distance_m: f32,
}

/// Reward, termination and info of one step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepOutcome {
    /// Reward of the step.
    pub reward: f32,
    /// The episode ended with this step.
    pub done: bool,
    /// Flags and measures.
    pub info: StepInfo,
}

/// The agent's part of one step ([`Env::step`]).
struct AgentMove {
    from: Vec3,
    to: Vec3,
    /// Linear velocity asked for, m/s.
    lin_vel: f32,
    hit_navmesh: bool,
    /// 3D distance moved, metres.
    moved: f32,
}

/// The people's part of one step: the closest agent–person distance during it, and whether
/// every person ends the step at least `psc_distance_m` away.
struct PeopleDistances {
    min_d: f32,
    all_far: bool,
}

/// A SocialNav environment running one episode at a time.
#[derive(Debug, Clone)]
pub struct Env {
    cfg: TaskConfig,
    scene: Arc<Scene>,
    spec: EpisodeSpec,
    checked: CheckedEpisode,
    /// Exact geodesic distance to the goal from anywhere (built once per episode).
    goal_field: GoalField,
    crowd: Crowd,
    pose: Pose,
    velocity: Vec3,
    d_goal: f32,
    steps: u32,
    done: bool,
    obs: Observation,
    last: StepOutcome,
    people_pos: Vec<Vec3>,
    prev_people_pos: Vec<Vec3>,
    /// Closest approach of each person during the last step.
    step_dist: Vec<f32>,
    acc: MetricsAcc,
    hash: TrajectoryHash,
    log: Option<EpisodeLog>,
    t_opt_s: f32,
}

impl Env {
    /// Validates `spec` against `scene` and resets to its start.
    pub fn new(cfg: TaskConfig, scene: Arc<Scene>, spec: EpisodeSpec) -> Result<Self> {
        cfg.validate()?;
        let (checked, goal_field, crowd, t_opt_s) = prepare(&cfg, &scene, &spec)?;
        let n = spec.people.len();
        let mut env = Self {
            cfg,
            scene,
            spec,
            checked,
            goal_field,
            crowd,
            pose: Pose::default(),
            velocity: Vec3::ZERO,
            d_goal: 0.0,
            steps: 0,
            done: false,
            obs: Observation::default(),
            last: StepOutcome::default(),
            people_pos: Vec::with_capacity(n),
            prev_people_pos: Vec::with_capacity(n),
            step_dist: Vec::with_capacity(n),
            acc: MetricsAcc::default(),
            hash: TrajectoryHash::new(),
            log: None,
            t_opt_s,
        };
        env.restart();
        Ok(env)
    }

    /// Switches to another episode (validated) and resets to its start.
    pub fn reset_to(&mut self, scene: Arc<Scene>, spec: EpisodeSpec) -> Result<&Observation> {
        let (checked, goal_field, crowd, t_opt_s) = prepare(&self.cfg, &scene, &spec)?;
        self.scene = scene;
        self.spec = spec;
        self.checked = checked;
        self.goal_field = goal_field;
        self.crowd = crowd;
        self.t_opt_s = t_opt_s;
        self.restart();
        Ok(&self.obs)
    }

    /// Restarts the current episode from its start.
    pub fn reset(&mut self) -> &Observation {
        self.restart();
        &self.obs
    }

    fn restart(&mut self) {
        self.crowd.reset();
        self.pose = Pose::new(self.checked.start, wrap_angle(self.spec.start.yaw_rad));
        self.velocity = Vec3::ZERO;
        self.d_goal = self.checked.geodesic_m;
        self.steps = 0;
        self.done = false;
        self.people_pos.clear();
        self.people_pos
            .extend(self.crowd.poses().iter().map(|p| p.position));
        self.prev_people_pos.clone_from(&self.people_pos);
        self.step_dist.clear();
        self.step_dist.resize(self.people_pos.len(), f32::INFINITY);
        self.acc = MetricsAcc::new();
        self.hash = TrajectoryHash::new();
        self.last = StepOutcome {
            reward: 0.0,
            done: false,
            info: StepInfo {
                distance_to_goal_m: self.d_goal,
                min_person_distance_m: self.nearest_person_now(),
                ..StepInfo::default()
            },
        };
        self.obs.prev_action = [0.0; 2];
        self.update_observation();
        self.hash
            .add_state(&self.pose, [0.0; 2], self.crowd.poses());
        self.log = self.cfg.record_log.then(|| {
            let mut log = crate::log::start(&self.spec, self.ell_m());
            log.steps.push(self.log_step([0.0; 2]));
            log
        });
    }

    /// Advances one time step with `action = [lin_vel, ang_vel]` in `[-1, 1]²` (clipped;
    /// `ang_vel > 0` turns clockwise): the agent moves, then the people; the goal distance,
    /// termination and [`reward`] follow; then the step is recorded.
    pub fn step(&mut self, action: [f32; 2]) -> Result<StepOutcome> {
        if self.done {
            return Err(TaskError::EpisodeDone(self.spec.episode_id.clone()));
        }
        let (a, clipped) = clip_action(action);
        let agent = self.move_agent(a);
        let people = self.move_people(agent.from, agent.to);
        let cfg = &self.cfg;
        let touched = people.min_d < cfg.human_collision_distance_m;

        // Goal distance (a pure turn cannot change it).
        let d_prev = self.d_goal;
        if agent.moved > 0.0 {
            let d = self.goal_field.distance(&self.scene.navmesh, agent.to);
            if d.is_finite() {
                self.d_goal = d;
            }
        }
        let reached = self.d_goal < cfg.success_distance_m;
        let (success, human_collision) = if cfg.success_beats_collision {
            (reached, touched && !reached)
        } else {
            (reached && !touched, touched)
        };
        self.steps += 1;
        let timeout = !success && !human_collision && self.steps >= cfg.max_steps;
        let done = success || human_collision || timeout;
        let moving_backwards = agent.lin_vel < 0.0;
        // the new state's observation (its Risk target is a reward term)
        self.obs.prev_action = a;
        self.update_observation();
        let reward = reward(
            &RewardEvents {
                d_goal_before_m: d_prev,
                d_goal_after_m: self.d_goal,
                hit_navmesh: agent.hit_navmesh,
                moving_backwards,
                success,
                human_collision,
                risk: self.obs.proximity.risk,
            },
            &self.cfg.reward,
        );
        let info = StepInfo {
            success,
            hit_navmesh: agent.hit_navmesh,
            moving_backwards,
            human_collision,
            timeout,
            action_clipped: clipped,
            distance_to_goal_m: self.d_goal,
            min_person_distance_m: people.min_d,
        };
        self.done = done;
        self.last = StepOutcome { reward, done, info };
        self.record_step(a, agent.moved, people.all_far);
        Ok(self.last)
    }

    /// The agent's move under the clipped action `a`: translate along the current heading,
    /// filter through the navmesh with sliding, then turn (habitat's velocity-control
    /// integration order). Updates the pose and velocity.
    fn move_agent(&mut self, a: [f32; 2]) -> AgentMove {
        let cfg = &self.cfg;
        let dt = cfg.dt_s;
        let from = self.pose.position;
        let lin_vel = cfg.linear_velocity(a[0]);
        let asked = forward_from_yaw(self.pose.yaw_rad) * (lin_vel * dt);
        let asked_len = asked.length();
        let (to, hit_navmesh) = if asked_len > 0.0 {
            let r = self.scene.navmesh.try_step(from, from + asked);
            let moved = planar_len(r.position - from);
            (r.position, moved < asked_len - cfg.hit_eps_m)
        } else {
            (from, false)
        };
        let yaw_rate = -a[1] * cfg.max_ang_vel_deg_s.to_radians();
        self.pose = Pose::new(to, wrap_angle(self.pose.yaw_rad + yaw_rate * dt));
        self.velocity = (to - from) / dt;
        AgentMove {
            from,
            to,
            lin_vel,
            hit_navmesh,
            // SPL's p sums 3D distances between positions, as habitat-lab (a climb counts)
            moved: (to - from).length(),
        }
    }

    /// The people's move over the same interval (in reactive mode they see the agent's
    /// motion `from → to`), and each one's distance to the agent during the step.
    fn move_people(&mut self, from: Vec3, to: Vec3) -> PeopleDistances {
        let cfg = &self.cfg;
        self.prev_people_pos.copy_from_slice(&self.people_pos);
        self.crowd.step(
            &self.scene.navmesh,
            Some(&AgentDisc {
                position: from,
                velocity: self.velocity,
                radius_m: cfg.agent_radius_m,
            }),
        );
        let mut min_d = f32::INFINITY;
        let mut all_far = true;
        for (i, pose) in self.crowd.poses().iter().enumerate() {
            let q1 = pose.position;
            self.people_pos[i] = q1;
            let end_d = planar_len(q1 - to);
            all_far &= end_d >= cfg.psc_distance_m;
            let d = if cfg.continuous_collision {
                closest_approach(from, to, self.prev_people_pos[i], q1)
            } else {
                end_d
            };
            self.step_dist[i] = d;
            min_d = min_d.min(d);
        }
        PeopleDistances { min_d, all_far }
    }

    /// Measures, observation, trajectory hash and log after the step that `self.last` holds.
    fn record_step(&mut self, a: [f32; 2], moved: f32, all_far: bool) {
        let StepOutcome { reward, done, info } = self.last;
        self.acc.add_step(moved, &info, all_far);
        self.hash.add_state(&self.pose, a, self.crowd.poses());
        self.hash.add_outcome(reward, &info);
        if self.log.is_some() {
            let s = self.log_step(a);
            if let Some(log) = &mut self.log {
                log.steps.push(s);
                if done {
                    let m = self.acc.metrics(
                        &self.spec,
                        self.checked.geodesic_m,
                        self.t_opt_s,
                        &self.cfg,
                        self.steps,
                    );
                    crate::log::finish(log, &m, self.t_opt_s, self.cfg.dt_s);
                }
            }
        }
    }

    fn update_observation(&mut self) {
        let d = self.checked.goal - self.pose.position;
        let rho = planar_len(d);
        let phi = if rho > 0.0 {
            wrap_angle(yaw_from_direction(d) - self.pose.yaw_rad)
        } else {
            0.0
        };
        self.obs.goal_polar = [rho, phi];
        self.obs.goal_input = [rho, phi.cos(), phi.sin()];
        self.obs.pose = self.pose;
        let navmesh = &self.scene.navmesh;
        let geo = |a: Vec3, b: Vec3| navmesh.geodesic_distance(a, b);
        let geodesic: Option<&dyn Fn(Vec3, Vec3) -> f32> = if self.cfg.proximity.needs_geodesic() {
            Some(&geo)
        } else {
            None
        };
        proximity::targets_into(
            self.pose.position,
            self.pose.yaw_rad,
            &self.people_pos,
            &self.cfg.proximity,
            geodesic,
            &mut self.obs.proximity,
        );
    }

    fn nearest_person_now(&self) -> f32 {
        self.people_pos
            .iter()
            .map(|q| planar_len(*q - self.pose.position))
            .fold(f32::INFINITY, f32::min)
    }

    fn log_step(&self, action: [f32; 2]) -> TrajectoryStep {
        crate::log::record_step(self, action, &self.step_dist)
    }

    /// SPL's ℓ: the stored geodesic, or this navmesh's when the episode carries none.
    fn ell_m(&self) -> f32 {
        if self.spec.geodesic_distance_m > 0.0 {
            self.spec.geodesic_distance_m
        } else {
            self.checked.geodesic_m
        }
    }

    /// The configuration.
    pub fn config(&self) -> &TaskConfig {
        &self.cfg
    }

    /// The scene.
    pub fn scene(&self) -> &Arc<Scene> {
        &self.scene
    }

    /// The episode being run.
    pub fn episode(&self) -> &EpisodeSpec {
        &self.spec
    }

    /// Start, goal (snapped) and geodesic of the episode on this scene's navmesh.
    pub fn checked(&self) -> &CheckedEpisode {
        &self.checked
    }

    /// Goal position on the navmesh.
    pub fn goal(&self) -> Vec3 {
        self.checked.goal
    }

    /// Agent floor pose.
    pub fn pose(&self) -> Pose {
        self.pose
    }

    /// Agent velocity over the last step (xz), m/s.
    pub fn velocity(&self) -> Vec3 {
        self.velocity
    }

    /// The people (poses, routes, speeds).
    pub fn crowd(&self) -> &Crowd {
        &self.crowd
    }

    /// People's floor poses.
    pub fn people(&self) -> &[Pose] {
        self.crowd.poses()
    }

    /// The latest observation.
    pub fn observation(&self) -> &Observation {
        &self.obs
    }

    /// The latest step's outcome (reward 0 and no flags right after a reset).
    pub fn last_outcome(&self) -> &StepOutcome {
        &self.last
    }

    /// Steps taken in this episode.
    pub fn steps(&self) -> u32 {
        self.steps
    }

    /// Whether the episode has ended.
    pub fn is_done(&self) -> bool {
        self.done
    }

    /// Geodesic distance to the goal, metres.
    pub fn distance_to_goal_m(&self) -> f32 {
        self.d_goal
    }

    /// Optimal episode time used by STL, seconds (see [`crate::metrics::optimal_time_s`]).
    pub fn optimal_time_s(&self) -> f32 {
        self.t_opt_s
    }

    /// The episode's measures so far (final once `is_done`).
    pub fn metrics(&self) -> EpisodeMetrics {
        self.acc.metrics(
            &self.spec,
            self.checked.geodesic_m,
            self.t_opt_s,
            &self.cfg,
            self.steps,
        )
    }

    /// Hash of the trajectory so far (agent poses, actions, people poses, rewards, flags):
    /// a golden value for determinism tests.
    pub fn trajectory_hash(&self) -> u64 {
        self.hash.value()
    }

    /// The trajectory log, when `record_log` is on.
    pub fn log(&self) -> Option<&EpisodeLog> {
        self.log.as_ref()
    }

    /// Takes the trajectory log out (recording stops until the next reset).
    pub fn take_log(&mut self) -> Option<EpisodeLog> {
        self.log.take()
    }

    /// Replaces the latest logged step's visibility with the camera's instance mask
    /// (person `i` visible iff some pixel reads `i + 1`).
    pub fn set_visibility_from_mask(&mut self, mask: &[u8]) {
        if let Some(step) = self.log.as_mut().and_then(|l| l.steps.last_mut()) {
            for (i, p) in step.people.iter_mut().enumerate() {
                let id = u8::try_from(i + 1).unwrap_or(u8::MAX);
                p.visible = mask.contains(&id);
            }
        }
    }
}

/// Validates and builds what an episode needs: checked positions, the goal's distance field,
/// people and STL's t_opt. The start's geodesic is re-read from the field so that every goal
/// distance of the episode (the first reward included) comes from the same exact source.
fn prepare(
    cfg: &TaskConfig,
    scene: &Scene,
    spec: &EpisodeSpec,
) -> Result<(CheckedEpisode, GoalField, Crowd, f32)> {
    let mut checked = validate_episode(&scene.navmesh, spec, cfg)?;
    let goal_field = scene.navmesh.goal_field(checked.goal);
    let d = goal_field.distance(&scene.navmesh, checked.start);
    if d.is_finite() {
        checked.geodesic_m = d;
    }
    let crowd = Crowd::new(&spec.people, &scene.navmesh, &cfg.pedsim()).map_err(|source| {
        TaskError::People {
            episode_id: spec.episode_id.clone(),
            source,
        }
    })?;
    let t_opt = optimal_time_s(&scene.navmesh, &checked, spec.start.yaw_rad, cfg);
    Ok((checked, goal_field, crowd, t_opt))
}

/// Clips both components to `[-1, 1]` (NaN becomes 0); reports whether anything changed.
pub fn clip_action(a: [f32; 2]) -> ([f32; 2], bool) {
    let mut clipped = false;
    let out = a.map(|x| {
        let y = if x.is_nan() { 0.0 } else { x.clamp(-1.0, 1.0) };
        clipped |= y != x;
        y
    });
    (out, clipped)
}

/// Closest xz distance between two points moving linearly over the same interval:
/// agent `p0 → p1`, person `q0 → q1`.
pub fn closest_approach(p0: Vec3, p1: Vec3, q0: Vec3, q1: Vec3) -> f32 {
    let d0 = glam::Vec2::new(q0.x - p0.x, q0.z - p0.z);
    let dv = glam::Vec2::new((q1.x - q0.x) - (p1.x - p0.x), (q1.z - q0.z) - (p1.z - p0.z));
    let vv = dv.length_squared();
    let t = if vv > 0.0 {
        (-d0.dot(dv) / vv).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (d0 + dv * t).length()
}

fn planar_len(v: Vec3) -> f32 {
    (v.x * v.x + v.z * v.z).sqrt()
}
