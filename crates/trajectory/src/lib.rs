//! The trajectory log, the one record of an episode (`docs/TRAJECTORY_SCHEMA.md`): one
//! [`EpisodeLog`] per episode, one [`TrajectoryStep`] per time step, one [`PersonRecord`] per
//! person; with what only the simulator knows ([`SimulatorFacts`]: STL's optimal time, the
//! step length, the timeout flag, the continuous closest approach, …) when a simulator wrote
//! it. `task` writes it; `encounters`, `evaluator` and `trainer` read it.
//!
//! Also here, so that every reader scores an episode the same way:
//! - the per-episode measures ([`EpisodeMetrics`]), one fold over the steps ([`Tally`]) that
//!   the simulator feeds while it runs and [`episode_metrics`] feeds from a log;
//! - their aggregation over episodes, seeds and runs ([`MeanStd`], [`MeanCi`], [`RateCi`]).
//!
//! Must not know: the simulator (`scene`, `task`), glam (positions are `[f32; 3]` world
//! metres, habitat convention), wgpu, candle, or any file format beyond serde's derive.

mod metrics;
mod schema;
mod stats;

pub use metrics::{EpisodeMetrics, EpisodeStart, StepFacts, Tally, episode_metrics};
pub use schema::{
    EpisodeLog, LOG_V1, PersonRecord, PoseRecord, SCHEMA_VERSION, SimulatorFacts, TrajectoryStep,
};
pub use stats::{
    MeanCi, MeanStd, RateCi, TwoProportion, Welch, Z95, normal_two_sided_p, student_t_two_sided_p,
    t95,
};
