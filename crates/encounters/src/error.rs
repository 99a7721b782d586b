//! The crate's error type.

use std::path::PathBuf;

/// Errors of reading, writing and checking trajectory logs.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EncounterError {
    /// A file could not be opened, read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// A line is not a JSON episode log of the documented schema.
    #[error("{}:{line}: not a trajectory log episode: {source}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// The cause.
        #[source]
        source: serde_json::Error,
    },
    /// An episode parsed but breaks a rule of the schema.
    #[error("{}:{line}: episode {episode_id:?}: {reason}", path.display())]
    InvalidLog {
        /// The file (`<memory>` for logs checked in memory).
        path: PathBuf,
        /// 1-based line number (0 for logs checked in memory).
        line: usize,
        /// The episode's id.
        episode_id: String,
        /// What is wrong.
        reason: String,
    },
    /// A log could not be serialised.
    #[error("episode {episode_id:?}: cannot serialise: {source}")]
    Serialise {
        /// The episode's id.
        episode_id: String,
        /// The cause.
        #[source]
        source: serde_json::Error,
    },
}

/// Result with [`EncounterError`].
pub type Result<T> = std::result::Result<T, EncounterError>;
