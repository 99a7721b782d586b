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
    /// A `.json.gz` file's gzip stream cannot be decoded (truncated, corrupt).
    #[error("{}: invalid gzip: {source}", path.display())]
    Gzip {
        /// The file.
        path: PathBuf,
        /// The decoder's error.
        #[source]
        source: std::io::Error,
    },
    /// A `.json.gz` file does not start with gzip's magic bytes.
    #[error("{}: invalid gzip: not a gzip stream (bad magic bytes)", path.display())]
    NotGzip {
        /// The file.
        path: PathBuf,
    },
    /// The JSON is malformed or lacks a field habitat's format requires.
    #[error("{}: invalid episode json: {source}", path.display())]
    Json {
        /// The file (`<memory>` for `to_json`).
        path: PathBuf,
        /// serde's error, with line and column.
        #[source]
        source: serde_json::Error,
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
    /// The HM3D split list is not the JSON it should be.
    #[error("{}: invalid split list: {source}", path.display())]
    SplitList {
        /// The file.
        path: PathBuf,
        /// serde's error.
        #[source]
        source: serde_json::Error,
    },
    /// The HM3D split list puts one scene in two splits.
    #[error("{}: invalid split list: scene {scene} is in both val and test", path.display())]
    SceneInTwoSplits {
        /// The file.
        path: PathBuf,
        /// The scene.
        scene: String,
    },
}

/// `Result` with this crate's [`EpisodesError`].
pub type Result<T> = std::result::Result<T, EpisodesError>;

// the crate's own modules say `Error` (short, and their code unchanged by the rename); the
// public name follows the workspace rule `{Crate}Error`
pub(crate) use self::EpisodesError as Error;
