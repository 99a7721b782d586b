//! The error type of `task`.

use glam::Vec3;

/// Errors of the task crate.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TaskError {
    /// An episode's start is not on the navmesh (within the snap tolerance).
    #[error("episode {episode_id}: start {start} is off the navmesh ({distance_m:.3} m from it)")]
    StartOffNavmesh {
        /// Episode id.
        episode_id: String,
        /// The start position.
        start: Vec3,
        /// Distance to the nearest navigable point (∞ if none).
        distance_m: f32,
    },
    /// An episode's goal cannot be reached from its start.
    #[error("episode {episode_id}: goal {goal} is unreachable from start {start}")]
    GoalUnreachable {
        /// Episode id.
        episode_id: String,
        /// The start position.
        start: Vec3,
        /// The goal position.
        goal: Vec3,
    },
    /// An episode field is malformed (non-finite numbers, scene mismatch, …).
    #[error("episode {episode_id}: {reason}")]
    BadEpisode {
        /// Episode id.
        episode_id: String,
        /// What is wrong.
        reason: String,
    },
    /// An episode's people could not be built.
    #[error("episode {episode_id}: people: {source}")]
    People {
        /// Episode id.
        episode_id: String,
        /// The pedsim error.
        source: pedsim::PedsimError,
    },
    /// Spawning people for a generated episode failed.
    #[error("spawning people: {0}")]
    Spawn(#[from] pedsim::PedsimError),
    /// A scene could not be built or loaded.
    #[error("scene: {0}")]
    Scene(#[from] scene::SceneError),
    /// A configuration value is out of range.
    #[error("invalid task config: {0}")]
    Config(String),
    /// `step` was called on a finished episode.
    #[error("episode {0} is done: reset before stepping")]
    EpisodeDone(String),
    /// A vector environment got the wrong number of actions.
    #[error("got {got} actions for {expected} environments")]
    ActionCount {
        /// Actions passed.
        got: usize,
        /// Environments.
        expected: usize,
    },
    /// Restoring a vector environment: replaying environment `env`'s saved actions ended its
    /// episode before the last one (the saved state does not belong to this episode).
    #[error("environment {env}: replayed episode ended at step {step} of {actions}")]
    Replay {
        /// Environment (within the vector environment).
        env: usize,
        /// The step that ended the episode.
        step: usize,
        /// Actions saved.
        actions: usize,
    },
    /// The episode source could not provide an episode.
    #[error("episode source: {0}")]
    Source(String),
    /// The sensor failed.
    #[error(transparent)]
    Sensor(#[from] crate::sensor::SensorError),
    /// Writing a trajectory log failed.
    #[error("writing trajectory log: {0}")]
    Io(#[from] std::io::Error),
    /// Serialising a trajectory log failed.
    #[error("serialising trajectory log: {0}")]
    Json(#[from] serde_json::Error),
}

impl TaskError {
    /// What is wrong with the episode an error is about, without the `episode ID: ` its
    /// message starts with (a list of rejected episodes names each id once); `None` for an
    /// error that is not about one episode.
    pub fn episode_problem(&self) -> Option<String> {
        match self {
            TaskError::StartOffNavmesh {
                start, distance_m, ..
            } => Some(format!(
                "start {start} is off the navmesh ({distance_m:.3} m from it)"
            )),
            TaskError::GoalUnreachable { start, goal, .. } => {
                Some(format!("goal {goal} is unreachable from start {start}"))
            }
            TaskError::BadEpisode { reason, .. } => Some(reason.clone()),
            TaskError::People { source, .. } => Some(format!("people: {source}")),
            _ => None,
        }
    }
}

/// Result alias of this crate.
pub type Result<T> = std::result::Result<T, TaskError>;
