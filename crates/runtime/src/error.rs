//! The error type of `runtime`.

use std::path::PathBuf;

/// Why a dataset split cannot be used (inside [`RuntimeError::Dataset`], which names the root
/// and the split).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DatasetProblem {
    /// The split file cannot be read.
    #[error(transparent)]
    Split(episodes::EpisodesError),
    /// An episode has no goal.
    #[error("episode {0} has no goal")]
    NoGoal(String),
    /// An episode stores no people while `dataset.people` is `require_stored`.
    #[error(
        "episode {episode_id} of scene {scene_id} stores no people (info.people) and dataset.people is require_stored"
    )]
    PeopleNotStored {
        /// The episode.
        episode_id: String,
        /// Its scene.
        scene_id: String,
    },
    /// The filters left nothing.
    #[error("no episodes left (max_geodesic_m {max_geodesic_m}, max_scenes {max_scenes})")]
    NoneLeft {
        /// The geodesic filter.
        max_geodesic_m: f32,
        /// The scene limit.
        max_scenes: usize,
    },
    /// Every episode failed validation against its navmesh.
    #[error(
        "all {total} episodes fail validation against the navmesh{}",
        first.as_ref().map(|(id, why)| format!(" (first: episode {id}: {why})")).unwrap_or_default()
    )]
    AllRejected {
        /// Episodes of the split.
        total: usize,
        /// The first rejected episode and why.
        first: Option<(String, String)>,
    },
}

/// Everything that can stop a run of the runtime: configuration, data, environments, the
/// policy, checkpoints. Lower layers' errors are wrapped, never turned into strings.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RuntimeError {
    /// A configuration value is unusable (the message names the key).
    #[error("config: {0}")]
    Config(String),
    /// A value of the config file is unusable (the message names the key).
    #[error("config file {}: {reason}", path.display())]
    ConfigFile {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The config file cannot be read.
    #[error("config file {}: {source}", path.display())]
    ConfigRead {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The config file is not TOML.
    #[error("config file {}: malformed toml: {}", path.display(), crate::config::one_line(source))]
    ConfigToml {
        /// The file.
        path: PathBuf,
        /// The parser's error (shown on one line).
        #[source]
        source: Box<toml::de::Error>,
    },
    /// The merged configuration does not fit [`crate::TrainConfig`] (a value of the wrong type).
    #[error("config: {origin}: {}", crate::config::one_line(source))]
    ConfigValue {
        /// Where the values came from (the file, or `the command line`).
        origin: String,
        /// The deserialiser's error (shown on one line).
        #[source]
        source: Box<toml::de::Error>,
    },
    /// A configuration does not serialise as TOML.
    #[error("config: {what} does not serialise as toml: {source}")]
    ConfigWrite {
        /// Which (`the config`, `the preset`, ...).
        what: &'static str,
        /// The serialiser's error.
        #[source]
        source: toml::ser::Error,
    },
    /// `model` names no policy configuration.
    #[error("config: model: {0}")]
    Model(#[source] policy::PolicyError),
    /// The `policy` section is rejected by the policy crate.
    #[error("config: policy: {0}")]
    PolicyConfig(#[source] policy::PolicyError),
    /// The `ppo` section is rejected by the ppo crate (its message names the key).
    #[error("config: {0}")]
    PpoConfig(#[source] ppo::PpoError),
    /// The `task` section is rejected by the task crate (the message names the key under
    /// `task.`).
    #[error("config: {}", TaskKey(.0))]
    TaskConfig(#[source] task::TaskError),
    /// `--task-preset` names no task preset.
    #[error("config: --task-preset: {0}")]
    TaskPreset(#[source] task::TaskError),
    /// `imitation.teacher` names no scripted agent.
    #[error("config: imitation.teacher: {0}")]
    Teacher(#[source] task::TaskError),
    /// An override or file names a key the configuration does not have.
    #[error("unknown config key `{key}` (from {origin})")]
    UnknownKey {
        /// The dotted key.
        key: String,
        /// Where it came from (`--set`, a file).
        origin: String,
    },
    /// A resume would change keys a resume may not change.
    #[error(
        "resume: {}: a resume cannot change {}; it may change only {} (eval.*); start a new run (--run-name) to change the rest",
        path.display(), changed.join(", "), crate::config::RESUME_MAY_CHANGE.join(", ")
    )]
    ResumeChanges {
        /// The run's stored config.toml.
        path: PathBuf,
        /// The keys that differ.
        changed: Vec<String>,
    },
    /// A dataset split cannot be used.
    #[error("dataset {}: split {split}: {problem}", root.display())]
    Dataset {
        /// The dataset root.
        root: PathBuf,
        /// The split.
        split: String,
        /// What is wrong.
        problem: DatasetProblem,
    },
    /// A scene of the dataset cannot be loaded.
    #[error("scene {}: {source}", path.display())]
    Scene {
        /// The scene file.
        path: PathBuf,
        /// The scene loader's error.
        source: scene::SceneError,
    },
    /// The renderer could not be created.
    #[error("render: {0}")]
    Render(#[from] render::RenderError),
    /// The simulator (or its sensor) refused an episode or a step.
    #[error(transparent)]
    Task(#[from] task::TaskError),
    /// The policy failed.
    #[error(transparent)]
    Policy(#[from] policy::PolicyError),
    /// PPO (storage, checkpoint files) failed.
    #[error(transparent)]
    Ppo(#[from] ppo::PpoError),
    /// A tensor operation failed.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    /// The sensor's frames do not have the size the policy expects.
    #[error(
        "frames are {width}×{height} but the policy expects {}×{} (height × width: {h}×{w})",
        w,
        h
    )]
    FrameSize {
        /// Frame width.
        width: u32,
        /// Frame height.
        height: u32,
        /// The policy's image height.
        h: usize,
        /// The policy's image width.
        w: usize,
    },
    /// The policy sees images but its environments have no sensor.
    #[error("the policy sees images but its environments have no sensor")]
    NoSensor,
    /// A checkpoint is missing, malformed or does not belong to this run.
    #[error("checkpoint {}: {reason}", path.display())]
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// Why it cannot be used.
        reason: String,
    },
    /// A checkpoint's tensors are refused: unreadable, not finite, or not the weights its
    /// metadata hashed.
    #[error("checkpoint {}: {source}", path.display())]
    Weights {
        /// The file.
        path: PathBuf,
        /// What is wrong with them.
        source: Box<crate::checkpoint::WeightsError>,
    },
    /// A checkpoint's stored configuration does not parse as this build's [`crate::TrainConfig`].
    #[error("checkpoint {}: stored config: {}", path.display(), crate::config::one_line(source))]
    StoredConfig {
        /// The file.
        path: PathBuf,
        /// The deserialiser's error (shown on one line).
        #[source]
        source: Box<toml::de::Error>,
    },
    /// A resume found no checkpoint in the run folder.
    #[error("resume: {}: no checkpoint (checkpoints/ckpt-*.safetensors) to resume from", run_dir.display())]
    NoCheckpoint {
        /// The run folder.
        run_dir: PathBuf,
    },
    /// No checkpoint of the run folder verifies (each was tried, newest first).
    #[error("no checkpoint of {} verifies ({tried} tried); the newest: {newest}", run_dir.display())]
    NoCheckpointVerifies {
        /// The run folder.
        run_dir: PathBuf,
        /// Checkpoints tried.
        tried: usize,
        /// Why the newest failed.
        newest: Box<RuntimeError>,
    },
    /// Reading or writing a file failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
}

/// A task config error as the key the user wrote: `task.{field} …` for a field's message
/// (which starts with its path under the task), else `task: {error}`.
struct TaskKey<'a>(&'a task::TaskError);

impl std::fmt::Display for TaskKey<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.0 {
            task::TaskError::Config(m) => write!(f, "task.{m}"),
            e => write!(f, "task: {e}"),
        }
    }
}

/// Result of this crate.
pub type Result<T> = std::result::Result<T, RuntimeError>;

pub(crate) fn io_err(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> RuntimeError + '_ {
    move |source| RuntimeError::Io {
        path: path.to_path_buf(),
        source,
    }
}
