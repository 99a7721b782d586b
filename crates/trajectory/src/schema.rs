//! Trajectory-log types (the schema of `docs/TRAJECTORY_SCHEMA.md`, version
//! [`SCHEMA_VERSION`]; version [`LOG_V1`] files still load): one [`EpisodeLog`] per episode,
//! holding one [`TrajectoryStep`] per time step. Simulators write these; every scorer reads
//! them.

use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// Version written in [`EpisodeLog::schema_version`]; readers reject newer versions. Version 2
/// adds the optional [`EpisodeLog::simulator`] header; nothing else changed.
pub const SCHEMA_VERSION: u32 = 2;

/// The first version of the schema (no [`EpisodeLog::simulator`]); such logs still load.
pub const LOG_V1: u32 = 1;

/// A pose on the floor: habitat convention (+Y up, forward −Z, yaw about +Y counter-clockwise
/// seen from above, forward = `(-sin yaw, 0, -cos yaw)`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PoseRecord {
    /// World position in metres `[x, y, z]`.
    pub position: [f32; 3],
    /// Heading about +Y in radians.
    pub yaw_rad: f32,
}

/// One person at one step, as seen from the agent.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PersonRecord {
    /// World position in metres `[x, y, z]`.
    pub position: [f32; 3],
    /// Heading about +Y in radians (same convention as the agent).
    pub yaw_rad: f32,
    /// Whether the agent's camera sees the person at this step (instance mask non-empty, or
    /// line of sight + field of view when no renderer runs). `blind(t) = !visible`.
    pub visible: bool,
    /// Agent–person shortest-path distance on the navmesh in metres; `null` in JSON
    /// (`f32::INFINITY` in memory) when there is no path.
    #[serde(
        serialize_with = "ser_dist",
        deserialize_with = "de_dist",
        default = "inf"
    )]
    pub geodesic_m: f32,
    /// Agent–person straight-line distance in the xz plane, metres.
    pub euclidean_m: f32,
    /// Whether this person is the one the agent hit at this step (see
    /// [`TrajectoryStep::human_collision`]); optional, default `false`.
    #[serde(default, skip_serializing_if = "is_false")]
    pub collision: bool,
}

impl PersonRecord {
    /// The distance of the encounter protocol: geodesic, or Euclidean when there is no path.
    #[inline]
    pub fn distance_m(&self) -> f32 {
        if self.geodesic_m.is_finite() {
            self.geodesic_m
        } else {
            self.euclidean_m
        }
    }
}

/// One time step of an episode.
///
/// Record `t = 0` is the state right after reset (action `[0, 0]`, flags `false`). Record `t`
/// for `t ≥ 1` is the state after the `t`-th action: `action` is that action, and
/// `lin_vel_norm`, `human_collision` and `hit_navmesh` describe the move from `t − 1` to `t`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TrajectoryStep {
    /// Step index; consecutive records have consecutive `t`.
    pub t: u32,
    /// Agent pose at this step.
    pub agent: PoseRecord,
    /// The action `(lin_vel, ang_vel)` in `[-1, 1]²` that led to this step (`ang > 0` is
    /// clockwise).
    pub action: [f32; 2],
    /// Agent linear velocity during the move into this step divided by the maximum linear
    /// velocity: in `[-1, 1]`, negative when moving backwards (the task writes the clipped
    /// commanded `lin_vel`). ALV averages this.
    pub lin_vel_norm: f32,
    /// Every person of the episode, in a fixed order (person `i` is index `i` at every step).
    pub people: Vec<PersonRecord>,
    /// The agent hit a person during the move into this step (which ends the episode).
    pub human_collision: bool,
    /// The move into this step was shortened by the navmesh (a wall).
    pub hit_navmesh: bool,
}

/// One episode: a header and its steps. Serialised as one JSON object per line of a
/// `.jsonl` file (`encounters::read_jsonl` reads one).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeLog {
    /// Schema version ([`SCHEMA_VERSION`]).
    #[serde(default = "schema_version")]
    pub schema_version: u32,
    /// Episode id (habitat's string id).
    pub episode_id: String,
    /// Scene id or path.
    pub scene_id: String,
    /// Who produced the trajectory (checkpoint path, `oracle`, …); optional.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub agent: Option<String>,
    /// Seed of the run that produced the log; optional.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// Goal position `[x, y, z]`; optional.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub goal_position: Option<[f32; 3]>,
    /// Geodesic start→goal distance ℓ in metres (for SPL); optional.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_goal_geodesic_m: Option<f32>,
    /// The episode reached its goal.
    pub success: bool,
    /// The episode ended by hitting a person.
    pub human_collision: bool,
    /// What only the simulator knows of the episode (version 2; absent from version-1 logs and
    /// from logs of other simulators): with it, [`crate::episode_metrics`] gives exactly the
    /// simulator's own measures, STL and timeouts included.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub simulator: Option<SimulatorFacts>,
    /// The steps, `t = 0, 1, …` in order.
    pub steps: Vec<TrajectoryStep>,
}

/// What a log's steps cannot tell and the simulator can: the navmesh's optimal time, the step
/// length, why the episode ended, the closest approach between steps, the final geodesic goal
/// distance and the clipping of the actions.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SimulatorFacts {
    /// STL's optimal time: the navmesh shortest path at full speed plus the turns in place,
    /// seconds.
    pub optimal_time_s: f32,
    /// Simulated time per step, seconds.
    pub dt_s: f32,
    /// The episode ended by the step limit.
    pub timeout: bool,
    /// Closest agent–person centre distance over the episode, continuous over each move
    /// (the swept test), metres; `null` without people.
    pub min_person_distance_m: Option<f32>,
    /// Geodesic distance to the goal at the end, metres.
    pub distance_to_goal_m: f32,
    /// Actions that had to be clipped to `[-1, 1]` (the log holds the clipped ones).
    pub clipped_actions: u32,
    /// Steps whose linear velocity was negative (with an asymmetric velocity range not the
    /// sign of the logged action).
    pub backwards_steps: u32,
}

impl EpisodeLog {
    /// An episode with no steps yet, failed, no collision, optional fields unset (version
    /// [`SCHEMA_VERSION`]).
    pub fn new(episode_id: impl Into<String>, scene_id: impl Into<String>) -> Self {
        Self {
            schema_version: SCHEMA_VERSION,
            episode_id: episode_id.into(),
            scene_id: scene_id.into(),
            agent: None,
            seed: None,
            goal_position: None,
            start_goal_geodesic_m: None,
            success: false,
            human_collision: false,
            simulator: None,
            steps: Vec::new(),
        }
    }

    /// Number of people (the length of every step's `people`).
    pub fn people_count(&self) -> usize {
        self.steps.first().map_or(0, |s| s.people.len())
    }

    /// Checks what the encounter protocol relies on; the reason names the offending step.
    pub fn validate(&self) -> std::result::Result<(), String> {
        if self.schema_version > SCHEMA_VERSION {
            return Err(format!(
                "schema version {} is newer than the supported {SCHEMA_VERSION}",
                self.schema_version
            ));
        }
        let n = self.people_count();
        let first_t = self.steps.first().map_or(0, |s| s.t);
        for (k, s) in self.steps.iter().enumerate() {
            if u64::from(s.t) != u64::from(first_t) + k as u64 {
                return Err(format!(
                    "step {k} has t = {} but {} was expected (t must be consecutive)",
                    s.t,
                    u64::from(first_t) + k as u64
                ));
            }
            if s.people.len() != n {
                return Err(format!(
                    "step t = {} has {} people, the first step has {n}",
                    s.t,
                    s.people.len()
                ));
            }
            let agent_ok = s.agent.position.iter().all(|v| v.is_finite())
                && s.agent.yaw_rad.is_finite()
                && s.lin_vel_norm.is_finite();
            if !agent_ok {
                return Err(format!(
                    "step t = {} has a non-finite agent pose or velocity",
                    s.t
                ));
            }
            for (i, p) in s.people.iter().enumerate() {
                let ok = p.position.iter().all(|v| v.is_finite())
                    && p.euclidean_m.is_finite()
                    && p.euclidean_m >= 0.0
                    && !p.geodesic_m.is_nan()
                    && p.geodesic_m >= 0.0;
                if !ok {
                    return Err(format!(
                        "step t = {}, person {i}: position or distances are not finite and \
                         non-negative (geodesic may be null)",
                        s.t
                    ));
                }
            }
        }
        Ok(())
    }
}

/// A log without `schema_version` is of the first version.
fn schema_version() -> u32 {
    LOG_V1
}

fn inf() -> f32 {
    f32::INFINITY
}

fn is_false(b: &bool) -> bool {
    !*b
}

fn ser_dist<S: Serializer>(v: &f32, s: S) -> std::result::Result<S::Ok, S::Error> {
    if v.is_finite() {
        s.serialize_f32(*v)
    } else {
        s.serialize_none()
    }
}

fn de_dist<'de, D: Deserializer<'de>>(d: D) -> std::result::Result<f32, D::Error> {
    Ok(Option::<f32>::deserialize(d)?.unwrap_or(f32::INFINITY))
}
