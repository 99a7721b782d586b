//! Human collisions read from a trajectory log: what kind of collision ended an episode
//! ([`classify_collision`]), and the authors' end-of-step measure of a collision
//! ([`end_of_step_contact`]) to set beside our swept test.
//!
//! The collision step `t` is the first record whose `human_collision` flag is set (the last
//! record when only the episode's flag is); the person is the one whose `collision` flag is set
//! at `t`, else the nearest (Euclidean) person at `t`. Both parties' motion is their xz
//! displacement over the move into the collision, record `t − 1` → `t`. First match wins:
//! 1. **at the start**: `t ≤ start_steps` (3): the collision came within the first actions,
//!    before the agent could react to the person;
//! 2. **stationary agent**: the agent moved less than `still_m` (0.025 m, a tenth of a
//!    full-speed 1 s step at 0.25 m/s): the person walked into a standing (or turning) agent;
//! 3. **standing person**: the person moved less than `still_m`: the agent walked into a person
//!    who stood;
//! 4. with `Δ` = the angle between the two displacement directions, in `[0°, 180°]`:
//!    **head-on** when `Δ ≥ head_on_deg` (135°), **from behind** when `Δ ≤ from_behind_deg`
//!    (45°: both moving the same way, one catching up with the other), otherwise **from the
//!    side**.
//!
//! The authors' measure: a person within `contact_m` (0.3 m, centre to centre in the xz plane)
//! of the agent at the end of any step (records `t ≥ 1`; record 0 is the reset, not a step).
//! Our episodes end at the swept test's first collision, so this counts the end-of-step contacts
//! of the episodes as we played them; it never changes an episode.

use serde::{Deserialize, Serialize};
use trajectory::EpisodeLog;

/// Thresholds of the collision classification and of the end-of-step measure.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CollisionConfig {
    /// A collision at record `t ≤ start_steps` is "at the start" (3).
    pub start_steps: usize,
    /// A party that moved less than this over the collision step stood still, metres (0.025).
    pub still_m: f32,
    /// `Δ` at or above this is head-on, degrees (135).
    pub head_on_deg: f32,
    /// `Δ` at or below this is from behind, degrees (45).
    pub from_behind_deg: f32,
    /// The authors' collision distance at the end of a step, metres (0.3).
    pub contact_m: f32,
}

impl Default for CollisionConfig {
    fn default() -> Self {
        Self {
            start_steps: 3,
            still_m: 0.025,
            head_on_deg: 135.0,
            from_behind_deg: 45.0,
            contact_m: 0.3,
        }
    }
}

/// The kinds of human collision, in the order the rules are tried (first match wins).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CollisionClass {
    /// Within the first `start_steps` actions.
    AtStart,
    /// The agent stood still; the person walked into it.
    StationaryAgent,
    /// The person stood still; the agent walked into it.
    StandingPerson,
    /// Opposite directions (`Δ ≥ head_on_deg`).
    HeadOn,
    /// Same direction (`Δ ≤ from_behind_deg`).
    FromBehind,
    /// Anything between.
    FromSide,
}

impl CollisionClass {
    /// Every class, in rule order.
    pub const ALL: [CollisionClass; 6] = [
        CollisionClass::AtStart,
        CollisionClass::StationaryAgent,
        CollisionClass::StandingPerson,
        CollisionClass::HeadOn,
        CollisionClass::FromBehind,
        CollisionClass::FromSide,
    ];

    /// snake_case name, as in JSON.
    pub fn name(self) -> &'static str {
        match self {
            CollisionClass::AtStart => "at_start",
            CollisionClass::StationaryAgent => "stationary_agent",
            CollisionClass::StandingPerson => "standing_person",
            CollisionClass::HeadOn => "head_on",
            CollisionClass::FromBehind => "from_behind",
            CollisionClass::FromSide => "from_side",
        }
    }

    /// Human-readable label (table headings).
    pub fn label(self) -> &'static str {
        match self {
            CollisionClass::AtStart => "at the start",
            CollisionClass::StationaryAgent => "into a stationary agent",
            CollisionClass::StandingPerson => "into a standing person",
            CollisionClass::HeadOn => "head-on",
            CollisionClass::FromBehind => "from behind",
            CollisionClass::FromSide => "from the side",
        }
    }
}

/// One classified human collision.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CollisionEvent {
    /// Record index of the collision step.
    pub t: usize,
    /// The person hit.
    pub person: usize,
    /// Its kind.
    pub class: CollisionClass,
    /// Agent xz displacement over the collision step, metres.
    pub agent_moved_m: f32,
    /// Person xz displacement over the collision step, metres.
    pub person_moved_m: f32,
    /// `Δ` between the two displacement directions, degrees; `None` when either stood still.
    pub delta_deg: Option<f32>,
}

fn planar(a: [f32; 3], b: [f32; 3]) -> (f32, f32) {
    (b[0] - a[0], b[2] - a[2])
}

/// The human collision of `log`, classified; `None` when the episode has none (neither a
/// step's nor the episode's `human_collision` flag) or no steps.
pub fn classify_collision(log: &EpisodeLog, cfg: &CollisionConfig) -> Option<CollisionEvent> {
    let t = match log.steps.iter().position(|s| s.human_collision) {
        Some(t) => t,
        None if log.human_collision && !log.steps.is_empty() => log.steps.len() - 1,
        None => return None,
    };
    let step = &log.steps[t];
    let person = step.people.iter().position(|p| p.collision).or_else(|| {
        step.people
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.euclidean_m.total_cmp(&b.1.euclidean_m))
            .map(|(i, _)| i)
    })?;
    let prev = &log.steps[t.saturating_sub(1)];
    let da = planar(prev.agent.position, step.agent.position);
    let dp = planar(prev.people[person].position, step.people[person].position);
    let agent_moved_m = da.0.hypot(da.1);
    let person_moved_m = dp.0.hypot(dp.1);
    let delta_deg = (agent_moved_m >= cfg.still_m && person_moved_m >= cfg.still_m).then(|| {
        let cos = (da.0 * dp.0 + da.1 * dp.1) / (agent_moved_m * person_moved_m);
        cos.clamp(-1.0, 1.0).acos().to_degrees()
    });
    let class = if t <= cfg.start_steps {
        CollisionClass::AtStart
    } else if agent_moved_m < cfg.still_m {
        CollisionClass::StationaryAgent
    } else if person_moved_m < cfg.still_m {
        CollisionClass::StandingPerson
    } else {
        match delta_deg {
            Some(d) if d >= cfg.head_on_deg => CollisionClass::HeadOn,
            Some(d) if d <= cfg.from_behind_deg => CollisionClass::FromBehind,
            _ => CollisionClass::FromSide,
        }
    };
    Some(CollisionEvent {
        t,
        person,
        class,
        agent_moved_m,
        person_moved_m,
        delta_deg,
    })
}

/// The first record `t ≥ 1` at whose end some person is closer than `contact_m` to the agent
/// (the logged xz centre distance `euclidean_m`): the authors' collision test; `None` when
/// there is none.
pub fn end_of_step_contact(log: &EpisodeLog, contact_m: f32) -> Option<usize> {
    log.steps
        .iter()
        .enumerate()
        .skip(1)
        .find(|(_, s)| s.people.iter().any(|p| p.euclidean_m < contact_m))
        .map(|(t, _)| t)
}
