//! The crate's error type.

use std::path::PathBuf;

/// Everything that can go wrong in `ppo`.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PpoError {
    /// A tensor operation failed.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    /// The model (an `ActorCritic` implementation) reported an error of its own.
    #[error("model: {0}")]
    Model(Box<dyn std::error::Error + Send + Sync>),
    /// A loss or a gradient was NaN or infinite; the update was not applied.
    #[error("non-finite {what}: the update was not applied")]
    NonFinite { what: String },
    /// A buffer or tensor had the wrong length or shape.
    #[error("shape mismatch for {what}: expected {expected}, got {got}")]
    Shape {
        what: String,
        expected: String,
        got: String,
    },
    /// A configuration or call argument is unusable.
    #[error("invalid {what}: {reason}")]
    Invalid { what: String, reason: String },
    /// A rollout storage was used out of order (full, empty, returns not computed).
    #[error("rollout storage: {0}")]
    Storage(String),
    /// Reading or writing a file failed.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// A checkpoint file is malformed or does not match the model.
    #[error("checkpoint {}: {reason}", path.display())]
    Checkpoint { path: PathBuf, reason: String },
    /// The safetensors crate cannot write or read a checkpoint file.
    #[error("checkpoint {}: {context}: {source}", path.display())]
    Safetensors {
        path: PathBuf,
        /// What was being done (`not a safetensors file`, `tensor views`, ...).
        context: &'static str,
        #[source]
        source: safetensors::SafeTensorError,
    },
    /// A checkpoint's metadata (the caller's `meta` entry) does not (de)serialise.
    #[error("checkpoint {}: metadata: {source}", path.display())]
    CheckpointMeta {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
    /// A checkpoint tensor cannot be rebuilt on the device.
    #[error("checkpoint {}: tensor {name:?}: {source}", path.display())]
    CheckpointTensor {
        path: PathBuf,
        /// The tensor's name in the file.
        name: String,
        /// candle's error (boxed: it is large).
        #[source]
        source: Box<candle_core::Error>,
    },
    /// A data-parallel shard ended its pass before an exchange the others waited in
    /// ([`crate::ShardLink::all_gather`]); its own error, if any, is the one reported.
    #[error("data-parallel shard {shard} ended its pass before the shards' exchange")]
    ShardStopped { shard: usize },
    /// The distributed communicator failed.
    #[error("communicator: {0}")]
    Comm(String),
}

impl PpoError {
    /// Wraps an error of the model implementation (e.g. `policy::Error`).
    pub fn model(e: impl std::error::Error + Send + Sync + 'static) -> Self {
        Self::Model(Box::new(e))
    }

    pub(crate) fn shape(
        what: impl Into<String>,
        expected: impl ToString,
        got: impl ToString,
    ) -> Self {
        Self::Shape {
            what: what.into(),
            expected: expected.to_string(),
            got: got.to_string(),
        }
    }

    pub(crate) fn invalid(what: impl Into<String>, reason: impl Into<String>) -> Self {
        Self::Invalid {
            what: what.into(),
            reason: reason.into(),
        }
    }
}

/// `Result` with the crate's [`PpoError`].
pub type Result<T> = std::result::Result<T, PpoError>;

// the crate's own modules say `Error` (short, and their code unchanged by the rename); the
// public name follows the workspace rule `{Crate}Error`
pub(crate) use self::PpoError as Error;
