//! The crate's one error type.

use std::path::PathBuf;

/// Everything that can go wrong reading, writing or generating episode datasets.
///
/// Messages are lower-case and name the file (or scene) and the reason.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EpisodesError {
    /// A file or folder could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// A `.json.gz` file is not a valid gzip stream (truncated, not gzip, ...).
    #[error("{}: invalid gzip: {reason}", path.display())]
    Gzip {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// The JSON is malformed or lacks a field habitat's format requires.
    #[error("{}: invalid episode json: {reason}", path.display())]
    Json {
        /// The file.
        path: PathBuf,
        /// What is wrong with it (serde's message, with line and column).
        reason: String,
    },
    /// A split has no top-level `{split}/{split}.json.gz`.
    #[error("{}: missing split file (expected habitat's {{split}}/{{split}}.json.gz)", path.display())]
    MissingSplitFile {
        /// The expected file.
        path: PathBuf,
    },
    /// An episode holds a NaN or infinite number, which JSON cannot carry.
    #[error("episode {episode_id}: non-finite value in {field}")]
    NonFinite {
        /// The episode.
        episode_id: String,
        /// The field.
        field: &'static str,
    },
    /// The scene cannot host episodes under the sampling rules.
    #[error("scene {scene} is too small for the episode rules: {reason}")]
    SceneTooSmall {
        /// The scene id.
        scene: String,
        /// Which rule could not be met.
        reason: String,
    },
    /// A scene could not be loaded or built.
    #[error(transparent)]
    Scene(#[from] scene::SceneError),
    /// A configuration value is out of its valid range.
    #[error("invalid config: {0}")]
    InvalidConfig(String),
    /// The HM3D split list is malformed.
    #[error("{}: invalid split list: {reason}", path.display())]
    SplitList {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
}

/// `Result` with this crate's [`EpisodesError`].
pub type Result<T> = std::result::Result<T, EpisodesError>;

// the crate's own modules say `Error` (short, and their code unchanged by the rename); the
// public name follows the workspace rule `{Crate}Error`
pub(crate) use self::EpisodesError as Error;
