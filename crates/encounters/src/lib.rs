//! The paper's encounter protocol (§5; SPEC §8) over trajectory logs: extraction and
//! classification of agent–person encounters (blind corner, intersection, frontal, person
//! following, other) and per-class metrics (count, ESR, ALV, AD, AD/ALV vs completion).
//!
//! Logs are crate `trajectory`'s [`EpisodeLog`] (the documented JSON-lines schema of
//! `docs/TRAJECTORY_SCHEMA.md`, one episode per line; the types are re-exported here), so
//! trajectories from any simulator can be scored; their per-episode navigation metrics and
//! the intervals over episodes are `trajectory`'s too.
//!
//! Definitions, all thresholds in [`EncounterConfig`]:
//! - distance = geodesic, Euclidean when there is no path;
//! - an encounter with person `i` is a maximal interval `[t1, t2]` of steps with distance
//!   `< D_max`, the person within `±Θ_max` of the agent heading at each of steps
//!   `t1 … t1 + T_front − 1` (a break there resets the candidate), and `t2 − t1 > T_min`;
//! - `blinded`: not visible at each of steps `t1 … t1 + T_blind − 1`; "not blind at the start"
//!   = not `blinded`; `Δ = |Δ^i − Δ^a|` wrapped to `[0, π]` between the directions of the
//!   displacements `t1 → t2` of person and agent; `intersect`: those segments intersect;
//! - first match wins: blind corner (`blinded`, seen during the encounter,
//!   `d_diff(t1) > 0.5 m`), intersection (`|Δ − π/2| ≤ slack`, intersect), frontal
//!   (`|Δ − π| ≤ slack`), person following (`Δ ≤ slack`), other;
//! - an encounter *collided* when the agent hit that person at a step of `[t1, t2]` (the
//!   step's `human_collision` flag, attributed by the person's `collision` flag when present);
//!   since a human collision ends the episode, that is "the episode ended by a collision with
//!   this person during the encounter". ESR = share of encounters that did not collide.
//!
//! Also from the log alone: the kind of each human collision (at the start, into a stationary
//! agent, into a standing person, head-on, from behind, from the side; [`classify_collision`])
//! and the authors' end-of-step collision measure ([`end_of_step_contact`]).
//!
//! Must not know: the simulator (`scene`, `pedsim`, `task`), wgpu or candle.

mod collision;
mod error;
mod extract;
mod io;
mod stats;

pub use collision::{
    CollisionClass, CollisionConfig, CollisionEvent, classify_collision, end_of_step_contact,
};
pub use error::{EncounterError, Result};
pub use extract::{
    Encounter, EncounterClass, EncounterConfig, TOUCH_TOLERANCE_M, angle_between, classify,
    extract_encounters, extract_encounters_into, segments_intersect, step_hit_person,
};
pub use io::{parse_line, read_jsonl, read_jsonl_from, write_episode, write_jsonl};
pub use stats::{ClassStats, EncounterAccumulator, EncounterReport, aggregate, analyse};
pub use trajectory::{
    EpisodeLog, LOG_V1, MeanCi, MeanStd, PersonRecord, PoseRecord, RateCi, SCHEMA_VERSION,
    SimulatorFacts, TrajectoryStep, Z95, t95,
};
