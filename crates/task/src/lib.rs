//! The SocialNav task: episodes, kinematics with sliding, reward, termination, vectorised
//! environments, metrics, trajectory logs and scripted agents (SPEC §1, §3, §5, §8).
//!
//! - [`Env`]: one episode at a time — `Env::new(cfg, scene, spec)` / `reset_to` → `step(action)`
//!   → [`StepOutcome`] (reward, done, [`StepInfo`]) and [`Observation`] (goal polar, previous
//!   action, pose, proximity targets).
//! - [`VecEnv`]: `N` envs stepped in parallel (rayon), auto-reset from an [`EpisodeSource`],
//!   optional batch [`sensor::Sensor`].
//! - [`EpisodeMetrics`] per episode (success, SPL, STL, PSC, minimum distance, …),
//!   [`EpisodeLog`] trajectory logs as JSON lines, a trajectory hash for golden tests.
//! - Scripted agents ([`Oracle`], the privileged [`Planner`], [`RandomAgent`]) and a
//!   procedural episode sampler ([`procedural_episodes`]) for tests, baselines and benches.
//!
//! Must not know: wgpu (images arrive through [`sensor::Sensor`]), candle, or the encounter
//! scorer (`encounters` reads the logs written here: both use crate `trajectory`'s types).

pub mod agents;
pub mod config;
pub mod env;
pub mod episode;
pub mod error;
pub mod log;
pub mod metrics;
pub mod procedural;
pub mod reward;
pub mod sensor;
pub mod source;
pub mod vec_env;

pub use agents::{
    Agent, Oracle, OracleConfig, Planner, PlannerConfig, RandomAgent, SCRIPTED_AGENTS, run_episode,
    scripted_agent,
};
pub use config::{TaskConfig, VisibilityConfig};
pub use env::{Env, Observation, StepInfo, StepOutcome, clip_action, closest_approach};
pub use episode::{CheckedEpisode, EpisodeSpec, validate_episode};
pub use error::{Result, TaskError};
pub use log::{
    EpisodeLog, PersonRecord, PoseRecord, SCHEMA_VERSION, SimulatorFacts, TrajectoryHash,
    TrajectoryStep,
};
pub use metrics::{EpisodeMetrics, MetricsSummary, mean_std, optimal_time_s};
pub use pedsim::PersonSpec;
pub use procedural::{ProceduralConfig, ProceduralEpisodes, procedural_episodes, sample_episode};
pub use reward::{RewardConfig, RewardEvents, reward};
pub use source::{
    EpisodeList, EpisodeRequest, EpisodeSource, ProceduralSource, SceneEpisode, episode_rng,
};
pub use vec_env::{EnvRange, EnvState, FinishedEpisode, StepTiming, VecEnv};
