//! Library half of the `trainer` binary: the training run loop that composes `task` (the
//! environments), `render` (their camera), `policy` (the network) and `ppo` (the learner).
//!
//! - [`TrainConfig`] (serde/TOML) with the `quickstart` and `paper` presets
//!   ([`preset_config`]), resolved from a preset, a TOML file and `--set key=value`
//!   overrides ([`resolve_config`]);
//! - [`train`]: one run in `runs/NAME/` — `config.toml`, `metrics.jsonl` + `metrics.csv` per
//!   update, `eval.jsonl`, `curve.png`, atomic checkpoints under `checkpoints/` with a
//!   `latest` pointer, exact `--resume`, Ctrl-C → checkpoint, NaN/inf → one-line error with the
//!   last good checkpoint left untouched; DD-PPO over MPI with the `distributed` feature;
//! - [`evaluate`]: success / SPL / human-collision of a policy over the first episodes of a
//!   split (the before/after numbers of a run);
//! - [`Cli`] and [`run_cli`]: what `main` calls.
//!
//! Must not know: how images are rendered (only `render::create_sensor`), the network's
//! internals (only `policy::Policy`'s acting / evaluation API), or PPO's maths (only `ppo`).

mod cli;
mod config;
mod envs;
mod metrics;
mod model;
mod rollout;
mod run;
mod run_files;

pub use cli::{Cli, run_cli};
pub use config::{
    ConfigSources, DatasetConfig, EvalConfig, PeopleMode, Preset, RESUME_MAY_CHANGE, TrainConfig,
    check_resume_config, parse_override, preset_config, resolve_config, resolve_data_path,
    workspace_root,
};
pub use envs::{
    Dataset, EnvPool, EnvState, Finished, OrderedEpisodes, SampledEpisodes, load_dataset,
};
pub use metrics::{EpisodeStats, MetricsLog, Window, plot_curve};
pub use model::{PolicyAdapter, build_policy, named_vars, params_hash, verify_weights};
pub use rollout::{RolloutTiming, group_ranges};
pub use run::{RunSummary, TrainOptions, evaluate, latest_checkpoint, train};

use std::path::PathBuf;

/// Everything that can stop a run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A configuration value is unusable (the message names the key).
    #[error("config: {0}")]
    Config(String),
    /// The config file is missing or malformed.
    #[error("config file {}: {reason}", path.display())]
    ConfigFile { path: PathBuf, reason: String },
    /// An override or file names a key the configuration does not have.
    #[error("unknown config key `{key}` (from {origin})")]
    UnknownKey { key: String, origin: String },
    /// The dataset or a scene cannot be loaded.
    #[error("dataset: {0}")]
    Dataset(String),
    #[error("render: {0}")]
    Render(String),
    #[error(transparent)]
    Task(#[from] task::TaskError),
    #[error(transparent)]
    Policy(#[from] policy::PolicyError),
    #[error(transparent)]
    Ppo(#[from] ppo::Error),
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
    #[error("{}: {reason}", path.display())]
    Io { path: PathBuf, reason: String },
    #[error("plot: {0}")]
    Plot(String),
    /// DD-PPO ranks disagree (e.g. parameters after the sync check).
    #[error("dd-ppo: {0}")]
    Distributed(String),
}

/// Result of this crate.
pub type Result<T> = std::result::Result<T, Error>;
