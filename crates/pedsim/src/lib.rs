//! Pedestrians for SocialNav: people walking navmesh shortest paths start → end → start …
//! (looping, turning in place before every new segment), the spawning rules of the paper's
//! reference code, and an optional reactive mode in which people avoid each other and the
//! agent with ORCA (reciprocal velocity obstacles, the RVO2 algorithm).
//!
//! Must not know: rendering, learning, the task's reward or the agent's policy. The agent is
//! seen only as a moving disc (`AgentDisc`).
//!
//! Determinism: spawning draws from the caller's RNG; stepping uses no randomness at all (the
//! ORCA symmetry breaker is a fixed "pass on the right" bias), so a crowd built from the same
//! [`PersonSpec`]s replays exactly. Stepping allocates nothing: routes are precomputed at
//! construction.

mod orca;
mod spawn;

pub use orca::OrcaConfig;
pub use spawn::{SpawnConfig, spawn_people};

use glam::{Vec2, Vec3};
use scene::{NavMesh, Pose, wrap_angle, yaw_from_direction};

/// Errors of this crate.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PedsimError {
    /// A person's start and end are not connected on the navmesh.
    #[error("person {index}: no navmesh path from {start} to {end}")]
    NoPath {
        /// Person index.
        index: usize,
        /// Start position.
        start: Vec3,
        /// End position.
        end: Vec3,
    },
    /// A person's speed is not a positive finite number.
    #[error("person {index}: speed {speed_mps} m/s is not positive and finite")]
    InvalidSpeed {
        /// Person index.
        index: usize,
        /// The offending speed.
        speed_mps: f32,
    },
    /// A position is not finite.
    #[error("person {index}: non-finite position {position}")]
    NonFinite {
        /// Person index.
        index: usize,
        /// The offending position.
        position: Vec3,
    },
    /// Spawning gave up.
    #[error("spawning person {index}: no valid {what} after {tries} tries")]
    Spawn {
        /// Person index.
        index: usize,
        /// What could not be found ("start" or "end").
        what: &'static str,
        /// Tries made.
        tries: u32,
    },
    /// A configuration value is out of range.
    #[error("invalid pedsim config: {0}")]
    Config(String),
}

/// Result alias of this crate.
pub type Result<T> = std::result::Result<T, PedsimError>;

/// One person as stored in an episode: walks `start → end → start …` at `speed_mps`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PersonSpec {
    /// Start position (on the navmesh), world metres.
    pub start: Vec3,
    /// End position (on the navmesh), world metres.
    pub end: Vec3,
    /// Walking speed, m/s.
    pub speed_mps: f32,
}

/// Motion parameters of the people (not their spawning; see [`SpawnConfig`]).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct PedsimConfig {
    /// Simulation time step, seconds (reference: 1.0).
    pub dt_s: f32,
    /// In-place turning speed before each new segment, degrees/s (reference: 10).
    pub turn_speed_deg_s: f32,
    /// Radius of a person's disc for ORCA, metres.
    pub person_radius_m: f32,
    /// Reactive mode: people avoid each other and the agent with ORCA (off in the paper).
    pub reactive: bool,
    /// ORCA parameters, used only when `reactive`.
    pub orca: OrcaConfig,
}

impl Default for PedsimConfig {
    fn default() -> Self {
        Self {
            dt_s: 1.0,
            turn_speed_deg_s: 10.0,
            person_radius_m: 0.25,
            reactive: false,
            orca: OrcaConfig::default(),
        }
    }
}

/// The agent as people see it in reactive mode: a disc moving at constant velocity that does
/// not reciprocate (people take full responsibility for avoiding it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AgentDisc {
    /// Floor position, world metres.
    pub position: Vec3,
    /// Velocity in the xz plane (y ignored), m/s.
    pub velocity: Vec3,
    /// Disc radius, metres.
    pub radius_m: f32,
}

/// What a person is doing.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    /// Turning in place toward `target_yaw` before walking segment `seg`.
    Turning { target_yaw: f32 },
    /// Walking along segment `seg`.
    Walking,
}

/// One person's precomputed closed route and current state.
#[derive(Debug, Clone)]
struct Person {
    spec: PersonSpec,
    /// Closed route `p0 … pn … p1` (start → end → back); segment `i` goes from
    /// `route[i]` to `route[(i + 1) % len]`. A single point when start == end.
    route: Vec<Vec3>,
    /// Length of each segment.
    seg_len: Vec<f32>,
    /// Yaw of each segment's direction.
    seg_yaw: Vec<f32>,
    /// Total length of the closed route.
    loop_len: f32,
    seg: usize,
    /// Distance walked along the current segment (non-reactive mode).
    along: f32,
    phase: Phase,
    velocity: Vec3,
}

impl Person {
    fn new(index: usize, spec: PersonSpec, navmesh: &NavMesh) -> Result<Self> {
        if !(spec.speed_mps.is_finite() && spec.speed_mps > 0.0) {
            return Err(PedsimError::InvalidSpeed {
                index,
                speed_mps: spec.speed_mps,
            });
        }
        for p in [spec.start, spec.end] {
            if !p.is_finite() {
                return Err(PedsimError::NonFinite { index, position: p });
            }
        }
        let path = navmesh
            .shortest_path(spec.start, spec.end)
            .ok_or(PedsimError::NoPath {
                index,
                start: spec.start,
                end: spec.end,
            })?;
        // Drop repeated (or nearly repeated) waypoints: a zero-length segment has no heading.
        let mut fwd: Vec<Vec3> = Vec::with_capacity(path.len());
        for p in path {
            if fwd.last().is_none_or(|q| planar(p - *q).length() > 1e-4) {
                fwd.push(p);
            }
        }
        if fwd.is_empty() {
            fwd.push(spec.start);
        }
        // Closed loop: p0 … pn then pn-1 … p1 (the closing segment p1 → p0 is implicit).
        let mut route = fwd.clone();
        if fwd.len() > 1 {
            route.extend(fwd[1..fwd.len() - 1].iter().rev());
        }
        let n = route.len();
        let mut seg_len = Vec::with_capacity(n);
        let mut seg_yaw = Vec::with_capacity(n);
        for i in 0..n {
            let d = route[(i + 1) % n] - route[i];
            seg_len.push(planar(d).length());
            seg_yaw.push(if planar(d).length() > 0.0 {
                yaw_from_direction(d)
            } else {
                0.0
            });
        }
        let loop_len = seg_len.iter().sum();
        Ok(Self {
            spec,
            route,
            seg_len,
            seg_yaw,
            loop_len,
            seg: 0,
            along: 0.0,
            phase: Phase::Walking,
            velocity: Vec3::ZERO,
        })
    }

    fn is_static(&self) -> bool {
        self.route.len() < 2
    }

    fn start_pose(&self) -> Pose {
        Pose::new(self.route[0], self.seg_yaw[0])
    }

    fn reset(&mut self, pose: &mut Pose) {
        self.seg = 0;
        self.along = 0.0;
        self.phase = Phase::Walking;
        self.velocity = Vec3::ZERO;
        *pose = self.start_pose();
    }

    /// Turns `pose` toward `target` for at most `budget` seconds; returns the time left.
    fn turn(pose: &mut Pose, target: f32, turn_rate: f32, budget: f32) -> (f32, bool) {
        let err = wrap_angle(target - pose.yaw_rad);
        let need = err.abs() / turn_rate;
        if need <= budget {
            pose.yaw_rad = target;
            (budget - need, true)
        } else {
            pose.yaw_rad = wrap_angle(pose.yaw_rad + err.signum() * turn_rate * budget);
            (0.0, false)
        }
    }

    /// Enters the next segment (turning first unless already aligned).
    fn next_segment(&mut self) {
        self.seg = (self.seg + 1) % self.route.len();
        self.along = 0.0;
        self.phase = Phase::Turning {
            target_yaw: self.seg_yaw[self.seg],
        };
    }

    /// Exact polyline walking: turning and walking share the step's time budget.
    fn step_scripted(&mut self, pose: &mut Pose, cfg: &PedsimConfig, turn_rate: f32) {
        if self.is_static() {
            self.velocity = Vec3::ZERO;
            return;
        }
        let start = pose.position;
        let mut budget = cfg.dt_s;
        // Each iteration consumes time or ends a segment; bounded by the route length so a
        // degenerate route can never spin forever.
        for _ in 0..(2 * self.route.len() + 2) {
            if budget <= 0.0 {
                break;
            }
            match self.phase {
                Phase::Turning { target_yaw } => {
                    let (left, done) = Self::turn(pose, target_yaw, turn_rate, budget);
                    budget = left;
                    if done {
                        self.phase = Phase::Walking;
                    }
                }
                Phase::Walking => {
                    let len = self.seg_len[self.seg];
                    let remaining = len - self.along;
                    let can = self.spec.speed_mps * budget;
                    let a = self.route[self.seg];
                    let b = self.route[(self.seg + 1) % self.route.len()];
                    pose.yaw_rad = self.seg_yaw[self.seg];
                    if can < remaining {
                        self.along += can;
                        budget = 0.0;
                        pose.position = a.lerp(b, self.along / len);
                    } else {
                        budget -= remaining / self.spec.speed_mps;
                        pose.position = b;
                        self.next_segment();
                    }
                }
            }
        }
        self.velocity = (pose.position - start) / cfg.dt_s;
    }
}

/// The people of one episode: their routes, states and poses.
#[derive(Debug, Clone)]
pub struct Crowd {
    cfg: PedsimConfig,
    people: Vec<Person>,
    poses: Vec<Pose>,
    /// Scratch for ORCA (reused every step; no per-step allocation).
    orca_scratch: orca::Scratch,
    new_velocities: Vec<Vec2>,
    time_s: f64,
}

impl Crowd {
    /// Builds the people of `specs` on `navmesh` (each route is computed here, once) and puts
    /// them at their starts, facing their first segment.
    pub fn new(specs: &[PersonSpec], navmesh: &NavMesh, cfg: &PedsimConfig) -> Result<Self> {
        validate_config(cfg)?;
        let people = specs
            .iter()
            .enumerate()
            .map(|(i, s)| Person::new(i, *s, navmesh))
            .collect::<Result<Vec<_>>>()?;
        let poses = people.iter().map(Person::start_pose).collect();
        let n = people.len();
        Ok(Self {
            cfg: *cfg,
            people,
            poses,
            orca_scratch: orca::Scratch::with_capacity(n + 1),
            new_velocities: vec![Vec2::ZERO; n],
            time_s: 0.0,
        })
    }

    /// Puts everyone back at their start (time 0).
    pub fn reset(&mut self) {
        for (p, pose) in self.people.iter_mut().zip(&mut self.poses) {
            p.reset(pose);
        }
        self.time_s = 0.0;
    }

    /// Number of people.
    pub fn len(&self) -> usize {
        self.people.len()
    }

    /// Whether there are no people.
    pub fn is_empty(&self) -> bool {
        self.people.is_empty()
    }

    /// Current floor poses (heading = walking direction, or the in-place turn in progress).
    pub fn poses(&self) -> &[Pose] {
        &self.poses
    }

    /// Velocity of person `i` over the last step (xz, m/s).
    pub fn velocity(&self, i: usize) -> Vec3 {
        self.people[i].velocity
    }

    /// The specs the crowd was built from.
    pub fn spec(&self, i: usize) -> &PersonSpec {
        &self.people[i].spec
    }

    /// Length of person `i`'s closed route (start → end → start), metres.
    pub fn loop_length_m(&self, i: usize) -> f32 {
        self.people[i].loop_len
    }

    /// Time person `i` needs for one full loop: walking plus every in-place turn, seconds.
    pub fn loop_time_s(&self, i: usize) -> f32 {
        let p = &self.people[i];
        if p.is_static() {
            return 0.0;
        }
        let rate = self.cfg.turn_speed_deg_s.to_radians();
        let n = p.route.len();
        let turning: f32 = (0..n)
            .map(|k| wrap_angle(p.seg_yaw[(k + 1) % n] - p.seg_yaw[k]).abs() / rate)
            .sum();
        p.loop_len / p.spec.speed_mps + turning
    }

    /// The motion config.
    pub fn config(&self) -> &PedsimConfig {
        &self.cfg
    }

    /// Simulated time since the last reset, seconds.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// Advances everyone by one time step `cfg.dt_s`.
    ///
    /// Without reactive mode people follow their routes exactly and `agent` is ignored. In
    /// reactive mode each walking person's preferred velocity points at its next waypoint,
    /// ORCA makes it collision-free with the other people and `agent`, and the move is
    /// filtered through `navmesh.try_step` (sliding along walls).
    pub fn step(&mut self, navmesh: &NavMesh, agent: Option<&AgentDisc>) {
        let turn_rate = self.cfg.turn_speed_deg_s.to_radians();
        if self.cfg.reactive {
            self.step_reactive(navmesh, agent, turn_rate);
        } else {
            for (p, pose) in self.people.iter_mut().zip(&mut self.poses) {
                p.step_scripted(pose, &self.cfg, turn_rate);
            }
        }
        self.time_s += f64::from(self.cfg.dt_s);
    }

    /// One reactive step: preferred velocities, ORCA, then the navmesh-filtered move.
    fn step_reactive(&mut self, navmesh: &NavMesh, agent: Option<&AgentDisc>, turn_rate: f32) {
        self.preferred_velocities(turn_rate);
        self.avoid(agent);
        self.advance(navmesh);
    }

    /// Each person's preferred velocity into `new_velocities` (turning first, with the step's
    /// time budget).
    fn preferred_velocities(&mut self, turn_rate: f32) {
        let dt = self.cfg.dt_s;
        let n = self.people.len();
        for i in 0..n {
            let p = &mut self.people[i];
            let pose = &mut self.poses[i];
            let mut pref = Vec2::ZERO;
            if !p.is_static() {
                let mut budget = dt;
                if let Phase::Turning { target_yaw } = p.phase {
                    let (left, done) = Person::turn(pose, target_yaw, turn_rate, budget);
                    budget = left;
                    if done {
                        p.phase = Phase::Walking;
                    }
                }
                if p.phase == Phase::Walking && budget > 0.0 {
                    let target = p.route[(p.seg + 1) % p.route.len()];
                    let d = planar2(target - pose.position);
                    let dist = d.length();
                    if dist > 1e-6 {
                        // Average speed over the step: the turn eats part of it.
                        let speed = (p.spec.speed_mps * budget / dt).min(dist / dt);
                        pref = d / dist * speed;
                    }
                }
            }
            self.new_velocities[i] = pref;
        }
    }

    /// `new_velocities` through ORCA against the other people (reciprocal) and the agent
    /// (full responsibility).
    fn avoid(&mut self, agent: Option<&AgentDisc>) {
        let dt = self.cfg.dt_s;
        let orca_cfg = self.cfg.orca;
        let r = self.cfg.person_radius_m;
        let n = self.people.len();
        for i in 0..n {
            let me = orca::Disc {
                position: planar2(self.poses[i].position),
                velocity: planar2(self.people[i].velocity),
                radius: r,
            };
            let pref = self.new_velocities[i];
            let others = (0..n)
                .filter(|&j| j != i)
                .map(|j| {
                    (
                        orca::Disc {
                            position: planar2(self.poses[j].position),
                            velocity: planar2(self.people[j].velocity),
                            radius: r,
                        },
                        0.5,
                    )
                })
                .chain(agent.map(|a| {
                    (
                        orca::Disc {
                            position: planar2(a.position),
                            velocity: planar2(a.velocity),
                            radius: a.radius_m,
                        },
                        1.0,
                    )
                }));
            let v = orca::solve(
                &orca::Mover {
                    disc: &me,
                    pref,
                    max_speed: self.people[i].spec.speed_mps,
                },
                others,
                &orca_cfg,
                dt,
                &mut self.orca_scratch,
            );
            // A person turning in place prefers to stand still; ORCA may still push it aside.
            self.new_velocities[i] = v;
        }
    }

    /// Moves everyone by `new_velocities` (navmesh-filtered) and advances the routes.
    fn advance(&mut self, navmesh: &NavMesh) {
        let dt = self.cfg.dt_s;
        let orca_cfg = self.cfg.orca;
        let n = self.people.len();
        for i in 0..n {
            let p = &mut self.people[i];
            let pose = &mut self.poses[i];
            let v = self.new_velocities[i];
            let from = pose.position;
            if v.length_squared() > 0.0 {
                let to = from + Vec3::new(v.x, 0.0, v.y) * dt;
                pose.position = navmesh.try_step(from, to).position;
            }
            let moved = planar(pose.position - from);
            p.velocity = moved / dt;
            if p.phase == Phase::Walking && !p.is_static() {
                if moved.length() > 1e-4 {
                    pose.yaw_rad = yaw_from_direction(moved);
                }
                let target = p.route[(p.seg + 1) % p.route.len()];
                if planar(target - pose.position).length() <= orca_cfg.arrive_radius_m {
                    p.next_segment();
                    // After a detour the new heading is toward the next waypoint from here.
                    let next = p.route[(p.seg + 1) % p.route.len()];
                    let d = planar(next - pose.position);
                    if d.length() > 1e-6 {
                        p.phase = Phase::Turning {
                            target_yaw: yaw_from_direction(d),
                        };
                    }
                }
            }
        }
    }
}

fn validate_config(cfg: &PedsimConfig) -> Result<()> {
    let pos = |v: f32| v.is_finite() && v > 0.0;
    if !pos(cfg.dt_s) {
        return Err(PedsimError::Config(format!(
            "dt_s {} must be > 0",
            cfg.dt_s
        )));
    }
    if !pos(cfg.turn_speed_deg_s) {
        return Err(PedsimError::Config(format!(
            "turn_speed_deg_s {} must be > 0",
            cfg.turn_speed_deg_s
        )));
    }
    if !pos(cfg.person_radius_m) {
        return Err(PedsimError::Config(format!(
            "person_radius_m {} must be > 0",
            cfg.person_radius_m
        )));
    }
    if !pos(cfg.orca.time_horizon_s) || !pos(cfg.orca.arrive_radius_m) {
        return Err(PedsimError::Config(
            "orca time_horizon_s and arrive_radius_m must be > 0".into(),
        ));
    }
    Ok(())
}

/// The xz part of a vector (y zeroed).
fn planar(v: Vec3) -> Vec3 {
    Vec3::new(v.x, 0.0, v.z)
}

/// The xz part of a vector as a 2D vector `(x, z)`.
fn planar2(v: Vec3) -> Vec2 {
    Vec2::new(v.x, v.z)
}
