//! Encounter extraction and classification (SPEC §8, paper §5).

use serde::{Deserialize, Serialize};
use std::f32::consts::{FRAC_PI_2, PI, TAU};
use trajectory::{EpisodeLog, PersonRecord, PoseRecord, TrajectoryStep};

/// Thresholds of the encounter protocol. `Default` = the authors' reference values.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct EncounterConfig {
    /// `D_max`: the agent–person distance (geodesic, Euclidean if no path) stays below this
    /// for the whole encounter (3 m).
    pub d_max_m: f32,
    /// `Θ_max`: the person is within ± this angle of the agent heading at `t1` and for the
    /// first `t_front` steps (60°).
    pub theta_max_deg: f32,
    /// `T_front`: steps `t1 … t1 + t_front − 1` must meet the heading rule, else the
    /// candidate resets (8).
    pub t_front: usize,
    /// `T_min`: an encounter needs `t2 − t1 > t_min` (20).
    pub t_min: usize,
    /// `T_blind`: `blinded` = not visible at each of steps `t1 … t1 + t_blind − 1` (4).
    pub t_blind: usize,
    /// Slack on the angle between the agent and person directions, radians (0.2π).
    pub slack_rad: f32,
    /// Blind corner needs `d_diff(t1)` = geodesic − Euclidean distance above this (0.5 m).
    pub d_diff_m: f32,
    /// Number of bins of the AD/ALV vs completion curves (20).
    pub bins: usize,
    /// **+** A displacement over the encounter shorter than this has no direction of its own:
    /// the heading at `t1` stands in for it (not in the paper or the reference; 0.01 m).
    pub min_displacement_m: f32,
}

impl Default for EncounterConfig {
    fn default() -> Self {
        Self {
            d_max_m: 3.0,
            theta_max_deg: 60.0,
            t_front: 8,
            t_min: 20,
            t_blind: 4,
            slack_rad: 0.2 * PI,
            d_diff_m: 0.5,
            bins: 20,
            min_displacement_m: 0.01,
        }
    }
}

/// The encounter classes, in the order the rules are tried (first match wins).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EncounterClass {
    /// Person initially hidden behind geometry, then seen.
    BlindCorner,
    /// Paths cross at about 90°.
    Intersection,
    /// Opposite directions, roughly parallel.
    Frontal,
    /// Same direction.
    PersonFollowing,
    /// None of the above.
    Other,
}

impl EncounterClass {
    /// Every class, in rule order.
    pub const ALL: [EncounterClass; 5] = [
        EncounterClass::BlindCorner,
        EncounterClass::Intersection,
        EncounterClass::Frontal,
        EncounterClass::PersonFollowing,
        EncounterClass::Other,
    ];

    /// snake_case name, as in JSON.
    pub fn name(self) -> &'static str {
        match self {
            EncounterClass::BlindCorner => "blind_corner",
            EncounterClass::Intersection => "intersection",
            EncounterClass::Frontal => "frontal",
            EncounterClass::PersonFollowing => "person_following",
            EncounterClass::Other => "other",
        }
    }

    /// Human-readable label for tables and plots.
    pub fn label(self) -> &'static str {
        match self {
            EncounterClass::BlindCorner => "Blind corner",
            EncounterClass::Intersection => "Intersection",
            EncounterClass::Frontal => "Frontal",
            EncounterClass::PersonFollowing => "Person following",
            EncounterClass::Other => "Other",
        }
    }

    /// Position in [`EncounterClass::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }
}

impl std::fmt::Display for EncounterClass {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// One encounter of the agent with one person, with the quantities its class came from.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Encounter {
    /// Person index (into every step's `people`).
    pub person: usize,
    /// First step, as an index into [`EpisodeLog::steps`].
    pub t1: usize,
    /// Last step (inclusive), as an index into [`EpisodeLog::steps`]; `t2 − t1 > T_min`.
    pub t2: usize,
    /// The class (first matching rule).
    pub class: EncounterClass,
    /// The agent hit this person at a step of `[t1, t2]` (see [`crate`] docs).
    pub collided: bool,
    /// Not visible at each of the first `T_blind` steps.
    pub blinded: bool,
    /// Visible at some step of the encounter.
    pub seen: bool,
    /// The agent and person displacement segments `t1 → t2` intersect.
    pub intersect: bool,
    /// `Δ = |Δ^i − Δ^a|` wrapped to `[0, π]`, radians.
    pub delta_rad: f32,
    /// `d_diff(t1)` = geodesic − Euclidean distance at `t1` (0 when there is no path), metres.
    pub d_diff_t1_m: f32,
    /// Mean of `lin_vel_norm` over `[t1, t2]` (this encounter's ALV).
    pub alv: f32,
    /// Mean agent–person distance over `[t1, t2]` (this encounter's AD), metres.
    pub ad_m: f32,
    /// Smallest agent–person distance over `[t1, t2]`, metres.
    pub min_distance_m: f32,
}

impl Encounter {
    /// Number of steps, `t2 − t1 + 1`.
    pub fn len(&self) -> usize {
        self.t2 - self.t1 + 1
    }

    /// Never true (an encounter has more than `T_min + 1` steps); for clippy's sake.
    pub fn is_empty(&self) -> bool {
        false
    }
}

/// Every encounter of `log`, ordered by end step then person.
pub fn extract_encounters(log: &EpisodeLog, cfg: &EncounterConfig) -> Vec<Encounter> {
    let mut out = Vec::new();
    extract_encounters_into(log, cfg, &mut out);
    out
}

/// As [`extract_encounters`], appending to `out` (nothing is allocated per step; one small
/// state vector per call). Works on unvalidated logs too: a person missing at a step counts
/// as far away there.
pub fn extract_encounters_into(log: &EpisodeLog, cfg: &EncounterConfig, out: &mut Vec<Encounter>) {
    let steps = &log.steps;
    let n_people = steps.iter().map(|s| s.people.len()).max().unwrap_or(0);
    if n_people == 0 {
        return;
    }
    let cos_max = cfg.theta_max_deg.to_radians().cos();
    // Candidate start per person (None = no candidate).
    let mut start: Vec<Option<usize>> = vec![None; n_people];
    for (t, step) in steps.iter().enumerate() {
        // The heading's sin/cos, computed at most once per step and only when needed.
        let mut heading: Option<(f32, f32)> = None;
        for (i, cand) in start.iter_mut().enumerate() {
            let near = step
                .people
                .get(i)
                .is_some_and(|p| p.distance_m() < cfg.d_max_m);
            match *cand {
                None => {
                    if near && in_front(&step.agent, &step.people[i], cos_max, &mut heading) {
                        *cand = Some(t);
                    }
                }
                Some(t1) => {
                    if !near {
                        close(log, cfg, i, t1, t - 1, out);
                        *cand = None;
                    } else if t - t1 < cfg.t_front
                        && !in_front(&step.agent, &step.people[i], cos_max, &mut heading)
                    {
                        *cand = None; // heading rule broken early: the candidate resets
                    }
                }
            }
        }
    }
    if let Some(last) = steps.len().checked_sub(1) {
        for (i, cand) in start.iter().enumerate() {
            if let Some(t1) = *cand {
                close(log, cfg, i, t1, last, out);
            }
        }
    }
}

/// Whether `p` lies within ±Θ_max of the agent heading (`cos_max` = cos Θ_max).
#[inline]
fn in_front(
    agent: &PoseRecord,
    p: &PersonRecord,
    cos_max: f32,
    heading: &mut Option<(f32, f32)>,
) -> bool {
    let (s, c) = *heading.get_or_insert_with(|| agent.yaw_rad.sin_cos());
    let dx = p.position[0] - agent.position[0];
    let dz = p.position[2] - agent.position[2];
    let len = (dx * dx + dz * dz).sqrt();
    let ahead = -s * dx - c * dz;
    len == 0.0 || ahead >= len * cos_max
}

/// Ends a candidate `[t1, t2]` of person `i`: keeps it when long enough, classified.
fn close(
    log: &EpisodeLog,
    cfg: &EncounterConfig,
    i: usize,
    t1: usize,
    t2: usize,
    out: &mut Vec<Encounter>,
) {
    if t2 < t1 || t2 - t1 <= cfg.t_min {
        return;
    }
    out.push(classify(log, cfg, i, t1, t2));
}

/// Classifies the interval `[t1, t2]` of person `i` (indices into `log.steps`, every step
/// holding person `i`) and measures it. Public so tools can score hand-picked intervals.
///
/// # Panics
/// If `t2 ≥ log.steps.len()`, `t1 > t2`, or a step of the interval lacks person `i`.
pub fn classify(
    log: &EpisodeLog,
    cfg: &EncounterConfig,
    i: usize,
    t1: usize,
    t2: usize,
) -> Encounter {
    let window = &log.steps[t1..=t2];
    let person = |s: &TrajectoryStep| s.people[i];
    let first = &window[0];
    let last = &window[window.len() - 1];
    let p1 = person(first);
    let p2 = person(last);

    let blinded = window
        .iter()
        .take(cfg.t_blind.max(1))
        .all(|s| !person(s).visible)
        && window.len() >= cfg.t_blind;
    let seen = window.iter().any(|s| person(s).visible);
    let d_diff = if p1.geodesic_m.is_finite() {
        p1.geodesic_m - p1.euclidean_m
    } else {
        0.0
    };

    let a1 = xz(first.agent.position);
    let a2 = xz(last.agent.position);
    let q1 = xz(p1.position);
    let q2 = xz(p2.position);
    let dir_a = direction(a1, a2, first.agent.yaw_rad, cfg.min_displacement_m);
    let dir_i = direction(q1, q2, p1.yaw_rad, cfg.min_displacement_m);
    let delta = angle_between(dir_a, dir_i);
    let intersect = segments_intersect(a1, a2, q1, q2);

    let class = if blinded && seen && d_diff > cfg.d_diff_m {
        EncounterClass::BlindCorner
    } else if !blinded && (delta - FRAC_PI_2).abs() <= cfg.slack_rad && intersect {
        EncounterClass::Intersection
    } else if !blinded && (delta - PI).abs() <= cfg.slack_rad {
        EncounterClass::Frontal
    } else if !blinded && delta <= cfg.slack_rad {
        EncounterClass::PersonFollowing
    } else {
        EncounterClass::Other
    };

    let (mut v_sum, mut d_sum, mut d_min, mut collided) = (0.0f64, 0.0f64, f32::INFINITY, false);
    for s in window {
        let p = person(s);
        let d = p.distance_m();
        v_sum += f64::from(s.lin_vel_norm);
        d_sum += f64::from(d);
        d_min = d_min.min(d);
        collided |= step_hit_person(s, i);
    }
    let n = window.len() as f64;
    Encounter {
        person: i,
        t1,
        t2,
        class,
        collided,
        blinded,
        seen,
        intersect,
        delta_rad: delta,
        d_diff_t1_m: d_diff,
        alv: (v_sum / n) as f32,
        ad_m: (d_sum / n) as f32,
        min_distance_m: d_min,
    }
}

/// Whether the agent hit person `i` at step `s`: the step's `human_collision` flag, attributed
/// to `i` when some person carries the `collision` flag, to every person otherwise.
#[inline]
pub fn step_hit_person(s: &TrajectoryStep, i: usize) -> bool {
    if !s.human_collision {
        return false;
    }
    match s.people.get(i) {
        Some(p) if p.collision => true,
        Some(_) => !s.people.iter().any(|q| q.collision),
        None => false,
    }
}

#[inline]
fn xz(p: [f32; 3]) -> (f32, f32) {
    (p[0], p[2])
}

/// Direction (radians, `atan2(dz, dx)`) of the displacement `a → b`, or of the heading
/// `yaw_rad` when the displacement is shorter than `min_len`.
fn direction(a: (f32, f32), b: (f32, f32), yaw_rad: f32, min_len: f32) -> f32 {
    let (dx, dz) = (b.0 - a.0, b.1 - a.1);
    if (dx * dx + dz * dz).sqrt() < min_len {
        // forward = (-sin yaw, -cos yaw) in (x, z)
        (-yaw_rad.cos()).atan2(-yaw_rad.sin())
    } else {
        dz.atan2(dx)
    }
}

/// `|a − b|` wrapped to `[0, π]`.
pub fn angle_between(a: f32, b: f32) -> f32 {
    let d = (a - b).abs() % TAU;
    if d > PI { TAU - d } else { d }
}

/// Segments closer than this touch, and touching segments intersect (SPEC §8 edge rule), metres.
pub const TOUCH_TOLERANCE_M: f64 = 1e-6;

/// Whether the closed segments `p1p2` and `q1q2` (xz) intersect: they cross, overlap, or come
/// within [`TOUCH_TOLERANCE_M`] of each other (so a rounding error in a log cannot turn a
/// touch into a miss). Computed in f64.
pub fn segments_intersect(p1: (f32, f32), p2: (f32, f32), q1: (f32, f32), q2: (f32, f32)) -> bool {
    type P = (f64, f64);
    let f = |p: (f32, f32)| -> P { (f64::from(p.0), f64::from(p.1)) };
    let (p1, p2, q1, q2) = (f(p1), f(p2), f(q1), f(q2));
    fn orient(a: P, b: P, c: P) -> f64 {
        (b.0 - a.0) * (c.1 - a.1) - (b.1 - a.1) * (c.0 - a.0)
    }
    /// Distance from `c` to the closed segment `ab`.
    fn point_segment(a: P, b: P, c: P) -> f64 {
        let (dx, dz) = (b.0 - a.0, b.1 - a.1);
        let len2 = dx * dx + dz * dz;
        let t = if len2 > 0.0 {
            (((c.0 - a.0) * dx + (c.1 - a.1) * dz) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (a.0 + t * dx - c.0).hypot(a.1 + t * dz - c.1)
    }
    let d1 = orient(q1, q2, p1);
    let d2 = orient(q1, q2, p2);
    let d3 = orient(p1, p2, q1);
    let d4 = orient(p1, p2, q2);
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0))
        && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0))
    {
        return true;
    }
    // no proper crossing: the segments' distance is an endpoint's distance to the other one
    let gap = point_segment(q1, q2, p1)
        .min(point_segment(q1, q2, p2))
        .min(point_segment(p1, p2, q1))
        .min(point_segment(p1, p2, q2));
    gap <= TOUCH_TOLERANCE_M
}
