//! The road from environments to the policy that training and evaluation share, between the
//! learning crates (`task`, `render`, `policy`, `ppo`, `episodes`) and the binaries
//! (`trainer`, `evaluator`):
//!
//! - [`config`]: the run configuration ([`TrainConfig`] and its parts, presets, TOML files and
//!   `--set` overrides, the keys a resume may change);
//! - [`dataset`]: a split's validated episodes and scenes ([`load_dataset`]), drawn sampled
//!   ([`SampledEpisodes`], training) or in split order ([`OrderedEpisodes`], evaluation);
//! - [`encoder`]: the one observation encoder ([`ObsEncoder`]: observations and frames →
//!   rollout rows → [`policy::PolicyInput`]);
//! - [`batch`]: the one batched step loop ([`Batch`]: act, step, encode over a
//!   [`task::VecEnv`]; [`play_episodes`] for evaluations);
//! - [`evaluation`]: the one policy evaluation ([`evaluate_policy`]: the trainer's and the
//!   evaluator's, every episode a trajectory log);
//! - [`checkpoint`]: the one checkpoint module (format, metadata, `latest`, save/load with
//!   verification, the newest checkpoint that verifies for a resume with corrupt ones set
//!   aside, [`load_policy`]).
//!
//! Must not know: the command line (no clap; only binaries parse it), how images are rendered
//! (only `render::create_sensor` and `task`'s `Sensor`), PPO's maths (only `ppo`'s storage and
//! checkpoint files) or the network's internals (only `policy::Policy`).

pub mod batch;
pub mod checkpoint;
pub mod config;
pub mod dataset;
pub mod encoder;
mod error;
pub mod evaluation;

pub use batch::{Acted, Batch, play_episodes, split_quotas};
pub use checkpoint::{
    CHECKPOINT_FORMAT, LoadedPolicy, RankMeta, RunMeta, WeightsError, build_policy,
    latest_checkpoint, load_policy, named_vars, newest_checkpoint, params_hash, verify_weights,
};
pub use config::{
    ConfigSources, CurriculumStage, DatasetSource, ImitationConfig, PeopleMode, Preset,
    RESUME_MAY_CHANGE, TrainConfig, TrainEvalConfig, check_resume_config, parse_override,
    preset_config, resolve_config, resolve_data_path, workspace_root,
};
pub use dataset::{Dataset, OrderedEpisodes, SampledEpisodes, has_split, load_dataset};
pub use encoder::{
    AreaResize, AuxField, ObsEncoder, ObsField, aux_fields, expert_action_spec, obs_fields,
};
pub use error::{DatasetProblem, Result, RuntimeError};
pub use evaluation::{EvaluatedEpisode, PolicyEvaluation, evaluate_policy};

/// The device the policy and PPO run on: the first CUDA GPU when built with `cuda` and one is
/// visible, else the CPU. Made once per process and shared: candle treats two handles to one
/// GPU as two devices, so every caller (training, its evaluations, the evaluator) must get
/// this one.
pub fn compute_device() -> candle_core::Device {
    #[cfg(feature = "cuda")]
    {
        static DEVICE: std::sync::OnceLock<candle_core::Device> = std::sync::OnceLock::new();
        DEVICE
            .get_or_init(|| {
                candle_core::Device::cuda_if_available(0).unwrap_or(candle_core::Device::Cpu)
            })
            .clone()
    }
    #[cfg(not(feature = "cuda"))]
    {
        candle_core::Device::Cpu
    }
}

/// Makes `threads` (> 0) the thread count of every compute pool in the process, as
/// `TrainConfig::threads` promises: candle sizes its GEMM parallelism and its element-wise
/// worker pool from `RAYON_NUM_THREADS` / `CANDLE_NUM_THREADS` (or the physical core count),
/// never from the rayon pool a caller builds, so without this a `threads = 1` run still
/// splits every matrix product in two and keeps a second candle worker spinning between ops
/// (docs/bench/trainer.md). Variables the user set are kept. `threads = 0` changes nothing.
///
/// With `data_parallel` > 1 (`ppo.data_parallel`: minibatch shards on their own one-thread
/// pools) candle gets one thread instead, whatever `threads` is: its element-wise pool is one
/// process-wide pool behind a lock, which the shards would queue for (and its worker spin
/// between their ops), and a GEMM split for two threads inside a one-thread shard pool runs
/// slower than an unsplit one (docs/bench/policy.md). The caller then sizes rayon's global
/// pool itself (the trainer: `threads`, or one thread per core).
///
/// # Safety
/// It writes the process environment: call it before the process starts any other thread
/// (the binaries do, right after reading their configuration).
#[allow(unsafe_code)]
pub unsafe fn set_compute_threads(threads: usize, data_parallel: usize) {
    let candle = if data_parallel > 1 { 1 } else { threads };
    if candle == 0 {
        return;
    }
    for var in ["RAYON_NUM_THREADS", "CANDLE_NUM_THREADS"] {
        if std::env::var_os(var).is_none() {
            // SAFETY: the caller guarantees no other thread reads or writes the environment
            unsafe { std::env::set_var(var, candle.to_string()) };
        }
    }
}
