//! Library half of the `trainer` binary: the training run that composes `runtime` (the run
//! configuration, datasets, the vectorised environments with their observation encoder, the
//! batched step loop, checkpoints) with `ppo` (the learner).
//!
//! - [`train`]: one run in `runs/NAME/` — `config.toml`, `metrics.jsonl` + `metrics.csv` per
//!   update, `eval.jsonl`, `curve.png`, the final evaluation's trajectory log and episode
//!   videos in `eval_end/` ([`final_eval`], with `eval.videos`), atomic checkpoints under `checkpoints/` with a
//!   `latest` pointer, exact `--resume`, Ctrl-C → checkpoint, NaN/inf → one-line error with the
//!   last good checkpoint left untouched; DD-PPO over MPI with the `distributed` feature;
//! - [`evaluate`]: success / SPL / human collision of a policy over the first episodes of a
//!   split (the before/after numbers of a run), through `runtime::run_episodes`.
//!
//! Must not know: the command line (only `main` parses it), how images are rendered or
//! observations encoded (only `runtime`), the network's internals (only `policy::Policy`'s
//! acting / evaluation API), or PPO's maths (only `ppo`).

pub mod final_eval;
mod metrics;
mod model;
mod rollout;
mod run;
pub mod run_files;

pub use metrics::{EpisodeMeans, MetricsLog, Window, plot_curve};
pub use model::PolicyAdapter;
pub use rollout::{RolloutTiming, group_ranges};
pub use run::{EvalPlan, TrainOptions, TrainSummary, evaluate, evaluate_logged, train};
pub use run_files::{MetricsRecord, RunFolder};

use std::path::PathBuf;

/// Everything that can stop a run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TrainError {
    /// Configuration, data, environments, the policy or checkpoints (`runtime`).
    #[error(transparent)]
    Runtime(#[from] runtime::RuntimeError),
    /// A configuration value is unusable (the message names the key).
    #[error("config: {0}")]
    Config(String),
    #[error(transparent)]
    Task(#[from] task::TaskError),
    #[error(transparent)]
    Policy(#[from] policy::PolicyError),
    #[error(transparent)]
    Ppo(#[from] ppo::PpoError),
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    /// A NaN or inf appeared in a loss, gradient or parameter; the run stopped.
    #[error(
        "non-finite {what} at update {update}: training stopped; the last good checkpoint is {last_good}"
    )]
    NonFinite {
        what: String,
        update: u64,
        last_good: String,
    },
    /// A checkpoint cannot be resumed from.
    #[error("resume: {0}")]
    Resume(String),
    /// The thread stepping half of the environments (overlapped rollout) panicked.
    #[error("the environment worker thread panicked")]
    WorkerPanicked,
    /// Reading or writing a run file failed; `doing` says what for (may be empty).
    #[error("{}: {doing}{source}", path.display())]
    Io {
        path: PathBuf,
        doing: &'static str,
        source: std::io::Error,
    },
    /// The learning curve could not be drawn (`plotting`; the message names the file).
    #[error(transparent)]
    Plot(#[from] plotting::PlotError),
    /// A `metrics.jsonl` row is not a JSON object of numbers.
    #[error("{}:{line}: not a metrics row: {source}", path.display())]
    MetricsRow {
        path: PathBuf,
        line: usize,
        source: serde_json::Error,
    },
    /// Writing the TensorBoard event file failed.
    #[error(transparent)]
    TensorBoard(#[from] tblog::TblogError),
    /// DD-PPO ranks disagree (e.g. parameters after the sync check).
    #[error("dd-ppo: {0}")]
    Distributed(String),
}

impl TrainError {
    /// The I/O error on `path` while `doing` (a prefix such as `"cannot remove it: "`, or
    /// empty), for `map_err`.
    pub(crate) fn io<'a>(
        path: &'a std::path::Path,
        doing: &'static str,
    ) -> impl FnOnce(std::io::Error) -> Self + 'a {
        move |source| Self::Io {
            path: path.to_path_buf(),
            doing,
            source,
        }
    }
}

/// Result of this crate.
pub type Result<T> = std::result::Result<T, TrainError>;
