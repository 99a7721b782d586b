//! Trainer checkpoints: finding the newest one under `runs/`, and rebuilding its policy from
//! the configuration the trainer stores in the checkpoint's metadata.

use std::path::{Path, PathBuf};
use std::time::SystemTime;

use candle_core::Device;
use policy::Policy;
use serde::Deserialize;

use crate::error::{EvalError, Result};

/// The part of the trainer's checkpoint metadata the evaluator needs (the trainer writes more).
#[derive(Debug, Clone, Deserialize)]
struct CheckpointMeta {
    format: String,
    update: u64,
    #[serde(default)]
    env_steps: u64,
    /// The run's resolved `TrainConfig`, as TOML.
    config: String,
    /// Hash of the weights' bits (`trainer::params_hash`), checked on load.
    params_hash: u64,
}

/// Format tag of the trainer's main checkpoint files.
pub const TRAINER_FORMAT: &str = "socnav-trainer-checkpoint-1";

/// A policy rebuilt from a checkpoint, with the run configuration it was trained under.
pub struct LoadedPolicy {
    /// The checkpoint file.
    pub path: PathBuf,
    /// The network with the checkpoint's weights.
    pub policy: Policy,
    /// The training run's configuration (task, camera, backend, model).
    pub config: trainer::TrainConfig,
    /// PPO update the checkpoint was written at.
    pub update: u64,
    /// Environment steps trained.
    pub env_steps: u64,
}

impl std::fmt::Debug for LoadedPolicy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LoadedPolicy")
            .field("path", &self.path)
            .field("model", &self.config.model)
            .field("update", &self.update)
            .finish_non_exhaustive()
    }
}

/// Loads `path` (a trainer main checkpoint, `ckpt-NNNNNN.safetensors`), rebuilds the network of
/// its stored configuration and assigns the weights, after checking them (every value finite,
/// the metadata's `params_hash` matches: `trainer::verify_weights`). Every failure is one
/// [`EvalError::Checkpoint`] naming the file.
pub fn load_policy(path: &Path, device: &Device) -> Result<LoadedPolicy> {
    let bad = |reason: String| EvalError::Checkpoint {
        path: path.to_path_buf(),
        reason,
    };
    if !path.is_file() {
        return Err(bad("no such file".into()));
    }
    let ck: ppo::Checkpoint<CheckpointMeta> =
        ppo::load_checkpoint(path, device).map_err(|e| bad(strip_path(&e.to_string(), path)))?;
    if ck.meta.format != TRAINER_FORMAT {
        return Err(bad(format!(
            "format {:?}, expected {TRAINER_FORMAT:?} (a rank file? pass the main ckpt-*.safetensors)",
            ck.meta.format
        )));
    }
    // flipped data bytes or NaN weights would otherwise evaluate "fine"
    trainer::verify_weights(&ck.tensors, None, ck.meta.params_hash).map_err(bad)?;
    let config: trainer::TrainConfig = toml::from_str(&ck.meta.config)
        .map_err(|e| bad(format!("stored config: {}", one_line(&e.to_string()))))?;
    let (varmap, policy) = trainer::build_policy(&config.policy, config.seed, device)
        .map_err(|e| bad(format!("building the {} policy: {e}", config.model)))?;
    ppo::assign_vars(&trainer::named_vars(&varmap), &ck.tensors)
        .map_err(|e| bad(format!("weights: {e}")))?;
    Ok(LoadedPolicy {
        path: path.to_path_buf(),
        policy,
        config,
        update: ck.meta.update,
        env_steps: ck.meta.env_steps,
    })
}

/// The newest checkpoint under `runs_dir`: of every `runs_dir/*/checkpoints/latest` pointer
/// that names an existing file, the most recently modified file. `None` when there is none.
pub fn newest_checkpoint(runs_dir: &Path) -> Option<PathBuf> {
    let entries = std::fs::read_dir(runs_dir).ok()?;
    let mut best: Option<(SystemTime, PathBuf)> = None;
    for entry in entries.flatten() {
        let run = entry.path();
        if !run.is_dir() {
            continue;
        }
        let Some(ck) = trainer::latest_checkpoint(&run) else {
            continue;
        };
        let t = std::fs::metadata(&ck)
            .and_then(|m| m.modified())
            .unwrap_or(SystemTime::UNIX_EPOCH);
        if best.as_ref().is_none_or(|(bt, bp)| (t, &ck) > (*bt, bp)) {
            best = Some((t, ck));
        }
    }
    best.map(|(_, p)| p)
}

fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// Drops a leading "checkpoint PATH:" from a lower layer's message (we name the file once).
fn strip_path(msg: &str, path: &Path) -> String {
    let msg = one_line(msg);
    let p = path.display().to_string();
    for prefix in [format!("checkpoint {p}: "), format!("{p}: ")] {
        if let Some(rest) = msg.strip_prefix(&prefix) {
            return rest.to_string();
        }
    }
    msg
}
