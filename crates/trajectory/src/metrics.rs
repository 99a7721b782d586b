//! Per-episode measures (SPEC §8): success, SPL, STL, path length, human collision, PSC,
//! minimum distance to people, steps. One fold, [`Tally`], computes them: the simulator feeds
//! it step by step while it runs, [`episode_metrics`] feeds it from a log; both end in
//! [`Tally::metrics`], so a log that carries its [`SimulatorFacts`] gives the simulator's
//! numbers bit for bit.

use crate::schema::{EpisodeLog, SimulatorFacts, TrajectoryStep};

/// The measures of one finished (or running) episode.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EpisodeMetrics {
    /// Episode id.
    pub episode_id: String,
    /// Scene id.
    pub scene_id: String,
    /// Reached the goal (geodesic < success distance) without a human collision.
    pub success: bool,
    /// Success weighted by path length: `S · ℓ / max(p, ℓ)`, `p` = [`Self::path_length_m`];
    /// NaN from a log without ℓ.
    pub spl: f32,
    /// Success weighted by time length: `S · t_opt / max(t, t_opt)`; NaN from a log without
    /// [`SimulatorFacts`].
    pub stl: f32,
    /// The episode ended by hitting a person.
    pub human_collision: bool,
    /// The episode ended by the step limit (`false` from a log without [`SimulatorFacts`]).
    pub timeout: bool,
    /// Share of steps with every person at least the PSC distance away (1 with no people).
    pub psc: f32,
    /// Closest agent–person centre distance over the episode, metres (continuous over each
    /// step from the simulator; the smallest logged end-of-step distance from a log without
    /// [`SimulatorFacts`]); `None` without people.
    pub min_person_distance_m: Option<f32>,
    /// Steps taken.
    pub steps: u32,
    /// Distance walked, metres: 3D distances between consecutive positions summed (habitat's
    /// SPL path length; a climb counts).
    pub path_length_m: f32,
    /// ℓ: the episode's stored geodesic start → goal, metres (NaN from a log without it).
    pub geodesic_distance_m: f32,
    /// Geodesic distance to the goal at the end, metres (NaN from a log without
    /// [`SimulatorFacts`]).
    pub distance_to_goal_m: f32,
    /// Steps whose move the navmesh shortened.
    pub hit_navmesh_steps: u32,
    /// Steps with `lin_vel < 0`.
    pub backwards_steps: u32,
    /// Actions that had to be clipped to `[-1, 1]` (0 from a log without [`SimulatorFacts`]).
    pub clipped_actions: u32,
}

/// What one step adds to a [`Tally`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepFacts {
    /// 3D distance the agent moved, metres.
    pub moved_m: f32,
    /// Every person at least the PSC distance away at the end of the step.
    pub all_people_far: bool,
    /// Closest agent–person distance during the step, metres (∞ without people).
    pub min_person_distance_m: f32,
    /// The navmesh shortened the move.
    pub hit_navmesh: bool,
    /// `lin_vel < 0`.
    pub moving_backwards: bool,
    /// The action had to be clipped.
    pub action_clipped: bool,
    /// The step reached the goal.
    pub success: bool,
    /// The step hit a person.
    pub human_collision: bool,
    /// The step hit the step limit.
    pub timeout: bool,
    /// Geodesic distance to the goal after the step, metres.
    pub distance_to_goal_m: f32,
}

/// What [`Tally::metrics`] needs besides the steps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeStart<'a> {
    /// Episode id.
    pub episode_id: &'a str,
    /// Scene id.
    pub scene_id: &'a str,
    /// ℓ, SPL's geodesic start → goal, metres.
    pub ell_m: f32,
    /// Geodesic distance to the goal at the start (the goal distance of an episode with no
    /// step yet), metres.
    pub start_distance_to_goal_m: f32,
    /// STL's optimal time, seconds.
    pub optimal_time_s: f32,
    /// Simulated time per step, seconds.
    pub dt_s: f32,
}

/// Running sums of an episode: the one fold behind every [`EpisodeMetrics`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tally {
    path_length_m: f32,
    psc_steps: u32,
    min_person_distance_m: f32,
    hit_steps: u32,
    backwards_steps: u32,
    clipped: u32,
    success: bool,
    collision: bool,
    timeout: bool,
    distance_to_goal_m: f32,
    steps: u32,
}

impl Default for Tally {
    fn default() -> Self {
        Self::new()
    }
}

impl Tally {
    /// No step yet.
    pub fn new() -> Self {
        Self {
            path_length_m: 0.0,
            psc_steps: 0,
            min_person_distance_m: f32::INFINITY,
            hit_steps: 0,
            backwards_steps: 0,
            clipped: 0,
            success: false,
            collision: false,
            timeout: false,
            distance_to_goal_m: 0.0,
            steps: 0,
        }
    }

    /// Adds one step.
    pub fn add_step(&mut self, s: &StepFacts) {
        self.path_length_m += s.moved_m;
        self.psc_steps += u32::from(s.all_people_far);
        self.min_person_distance_m = self.min_person_distance_m.min(s.min_person_distance_m);
        self.hit_steps += u32::from(s.hit_navmesh);
        self.backwards_steps += u32::from(s.moving_backwards);
        self.clipped += u32::from(s.action_clipped);
        self.success |= s.success;
        self.collision |= s.human_collision;
        self.timeout |= s.timeout;
        self.distance_to_goal_m = s.distance_to_goal_m;
        self.steps += 1;
    }

    /// Steps added.
    pub fn steps(&self) -> u32 {
        self.steps
    }

    /// The measures of the episode so far.
    pub fn metrics(&self, ep: &EpisodeStart<'_>) -> EpisodeMetrics {
        let ell = ep.ell_m;
        let steps = self.steps;
        let s = if self.success { 1.0 } else { 0.0 };
        let spl = s * ell / self.path_length_m.max(ell).max(f32::MIN_POSITIVE);
        let t = steps as f32 * ep.dt_s;
        let t_opt = ep.optimal_time_s;
        let stl = s * t_opt / t.max(t_opt).max(f32::MIN_POSITIVE);
        EpisodeMetrics {
            episode_id: ep.episode_id.to_owned(),
            scene_id: ep.scene_id.to_owned(),
            success: self.success,
            spl,
            stl,
            human_collision: self.collision,
            timeout: self.timeout,
            psc: if steps == 0 {
                1.0
            } else {
                self.psc_steps as f32 / steps as f32
            },
            min_person_distance_m: self
                .min_person_distance_m
                .is_finite()
                .then_some(self.min_person_distance_m),
            steps,
            path_length_m: self.path_length_m,
            geodesic_distance_m: ell,
            distance_to_goal_m: if steps == 0 {
                ep.start_distance_to_goal_m
            } else {
                self.distance_to_goal_m
            },
            hit_navmesh_steps: self.hit_steps,
            backwards_steps: self.backwards_steps,
            clipped_actions: self.clipped,
        }
    }
}

/// The measures of a logged episode, PSC counting the moves that end with every person at
/// least `psc_distance_m` away (Euclidean, xz). With the log's [`SimulatorFacts`] these are
/// the simulator's own numbers (for PSC when `psc_distance_m` is the task's); without them
/// STL and the final goal distance are NaN, `timeout` is `false`, no action counts as clipped,
/// a step is backwards when its logged `lin_vel` is negative, and the minimum distance is the smallest logged one (steps `t = 0` included).
pub fn episode_metrics(log: &EpisodeLog, psc_distance_m: f32) -> EpisodeMetrics {
    let facts = log.simulator;
    let mut tally = Tally::new();
    for w in log.steps.windows(2) {
        tally.add_step(&logged_step(&w[0], &w[1], psc_distance_m));
    }
    tally.success = log.success;
    tally.collision = log.human_collision;
    match facts {
        Some(f) => {
            tally.timeout = f.timeout;
            tally.min_person_distance_m = f.min_person_distance_m.unwrap_or(f32::INFINITY);
            tally.distance_to_goal_m = f.distance_to_goal_m;
            tally.clipped = f.clipped_actions;
            tally.backwards_steps = f.backwards_steps;
        }
        None => {
            let at_reset = log.steps.first().map_or(f32::INFINITY, nearest_person_m);
            tally.min_person_distance_m = tally.min_person_distance_m.min(at_reset);
            tally.distance_to_goal_m = f32::NAN;
        }
    }
    let unknown = SimulatorFacts {
        optimal_time_s: f32::NAN,
        dt_s: f32::NAN,
        timeout: false,
        min_person_distance_m: None,
        distance_to_goal_m: f32::NAN,
        clipped_actions: 0,
        backwards_steps: 0,
    };
    let f = facts.unwrap_or(unknown);
    tally.metrics(&EpisodeStart {
        episode_id: &log.episode_id,
        scene_id: &log.scene_id,
        ell_m: log.start_goal_geodesic_m.unwrap_or(f32::NAN),
        start_distance_to_goal_m: f.distance_to_goal_m,
        optimal_time_s: f.optimal_time_s,
        dt_s: f.dt_s,
    })
}

/// The step `b` (after `a`) as a [`Tally`] sees it; its end-of-step distances stand for the
/// closest approach until the log's facts say otherwise.
fn logged_step(a: &TrajectoryStep, b: &TrajectoryStep, psc_distance_m: f32) -> StepFacts {
    let (p, q) = (a.agent.position, b.agent.position);
    let d = [q[0] - p[0], q[1] - p[1], q[2] - p[2]];
    StepFacts {
        // glam's `length`: (x·x + y·y) + z·z, then the root
        moved_m: (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt(),
        all_people_far: b.people.iter().all(|p| p.euclidean_m >= psc_distance_m),
        min_person_distance_m: nearest_person_m(b),
        hit_navmesh: b.hit_navmesh,
        moving_backwards: b.action[0] < 0.0,
        action_clipped: false,
        success: false,
        human_collision: false,
        timeout: false,
        distance_to_goal_m: f32::NAN,
    }
}

fn nearest_person_m(s: &TrajectoryStep) -> f32 {
    s.people
        .iter()
        .map(|p| p.euclidean_m)
        .fold(f32::INFINITY, f32::min)
}
