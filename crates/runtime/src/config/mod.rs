//! The training configuration ([`TrainConfig`]), its presets, and how a TOML file and
//! `--set key=value` overrides are laid over a preset.
//!
//! Resolution order: preset (`quickstart` or `paper`) for the chosen model → the TOML file →
//! `--set` overrides (in order). Every key of the file and of every override must already exist
//! in the preset's tree, so a typo is an error naming the key, never a silently ignored value.

use std::path::PathBuf;

use policy::PolicyConfig;
use ppo::PpoConfig;
use serde::{Deserialize, Serialize};
use task::TaskConfig;
use task::sensor::CameraConfig;

use crate::{Result, RuntimeError};

mod presets;
mod resolve;

pub use presets::preset_config;
pub(crate) use resolve::one_line;
pub use resolve::{
    ConfigSources, RESUME_MAY_CHANGE, check_resume_config, parse_override, read_config_file,
    resolve_config, resolve_data_path, workspace_root,
};

/// A named starting point for a configuration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Preset {
    /// CPU-sized: small CNN on 64×64 RGB-D, 8 environments, short rollouts; learns within
    /// minutes on 2 cores.
    #[default]
    Quickstart,
    /// The quickstart trained for 500 k steps (under an hour on 2 cores): the CPU run behind
    /// Table 1, scored under the paper's task rules by the evaluator (docs/LEARNING.md).
    Cpu,
    /// The paper's sizes: ResNet-18 on 224×224 RGB-D, rollouts of 128 steps (meant for a GPU).
    Paper,
    /// The authors' reference code end to end (docs/PRESETS.md): the paper's sizes with the
    /// `reference` task (end-of-step collision, success wins, people resampled at every reset),
    /// the reference policy (dropout 0.1, their action head, regressor offset 0) and PPO
    /// (`aux_loss_coef` 2.0, no advantage normalisation), 6 environments, 32 600 updates.
    Reference,
}

impl std::str::FromStr for Preset {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "quickstart" => Ok(Self::Quickstart),
            "cpu" => Ok(Self::Cpu),
            "paper" => Ok(Self::Paper),
            "reference" => Ok(Self::Reference),
            other => Err(format!(
                "unknown preset `{other}` (expected quickstart, cpu, paper or reference)"
            )),
        }
    }
}

/// Where an episode's people come from (training and the trainer's evaluations alike).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PeopleMode {
    /// The people stored in each episode (`info.people`; reproducible, SPEC §3 **+**). An
    /// episode that stores none (habitat's own files, the authors' HM3D-S) gets people spawned
    /// at every reset with the task's spawn rules, as the authors' code does; the dataset
    /// loader says so once per dataset.
    #[default]
    Stored,
    /// As `stored`, but an episode without `info.people` is an error naming it.
    RequireStored,
    /// No people at all: plain PointNav (the first rung of the sanity ladder).
    None,
    /// Fresh people at every reset, drawn with the task's spawn rules (`task.spawn`: count,
    /// speeds) from the episode's own RNG stream, as the authors' reference code does.
    Resample,
}

/// Where the training (and evaluation) episodes come from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetSource {
    /// Dataset root holding `{split}/{split}.json.gz` (habitat PointNav-v1 layout). A relative
    /// path is taken relative to the workspace root (found from the executable or the current
    /// folder), so `cargo run -p trainer` works from anywhere in the repository.
    pub root: PathBuf,
    /// Training split.
    pub split: String,
    /// Folder the episodes' `scene_id`s are resolved against; empty = the dataset root (the
    /// procedural datasets `gen-hm3ds` writes keep their houses there).
    pub scenes_dir: PathBuf,
    /// Use at most this many scenes of the split (0 = all), the first in name order.
    pub max_scenes: usize,
    /// Keep only episodes whose geodesic start–goal distance is at most this (0 = all): a
    /// simple curriculum for short CPU runs.
    pub max_geodesic_m: f32,
    /// Where the episodes' people come from: `stored`, `require_stored`, `none` or `resample`.
    #[serde(default)]
    pub people: PeopleMode,
    /// Build the scenes' navmeshes on every floor (`scene::NavMeshConfig::all_floors`, as
    /// habitat); must match how the episodes were generated (`gen-hm3ds --all-floors`).
    #[serde(default)]
    pub all_floors: bool,
    /// A staged curriculum over training progress (empty = none): while the run's
    /// environment steps are below a stage's `until_steps` (the first such stage), training
    /// draws only episodes within that stage's `max_geodesic_m`; after the last stage,
    /// `max_geodesic_m` above applies. Keyed on the environment steps when an episode is
    /// drawn, so it is the same on any thread count and after a resume.
    #[serde(default)]
    pub curriculum: Vec<CurriculumStage>,
}

/// One stage of [`DatasetSource::curriculum`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CurriculumStage {
    /// The stage lasts until the run has taken this many environment steps.
    pub until_steps: u64,
    /// Longest geodesic start–goal distance of its episodes, metres (> 0).
    pub max_geodesic_m: f32,
}

/// The evaluation run before and after training (the "before / after" numbers).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainEvalConfig {
    /// Episodes per evaluation (0 = none).
    pub episodes: usize,
    /// Split to evaluate on (from the dataset root): its first `episodes` episodes (all of
    /// them when it has fewer). Falls back to the training split when absent.
    pub split: String,
    /// Keep only evaluation episodes with a geodesic distance of at most this (0 = all; the
    /// training curriculum `dataset.max_geodesic_m` does not apply here).
    pub max_geodesic_m: f32,
    /// Evaluate the untrained policy before the first update.
    pub at_start: bool,
    /// Evaluate the final policy after the last update.
    pub at_end: bool,
    /// Act with the Gaussian mean (the paper's evaluation) instead of sampling.
    pub deterministic: bool,
    /// Where the evaluation episodes' people come from (independent of `dataset.people`, so a
    /// run can train on resampled crowds and still be scored on the stored ones).
    #[serde(default)]
    pub people: PeopleMode,
    /// Episode videos of the final evaluation: `eval_end/video_K.gif` in the run folder for
    /// its first `videos` episodes (split order), with every episode's trajectory log in
    /// `eval_end/trajectories.jsonl` (for `evaluator score`). 0 = neither.
    #[serde(default)]
    pub videos: usize,
}

/// Imitation of a scripted teacher (a warm start for CPU-sized runs: on in the `quickstart`
/// preset, [`ImitationConfig::warm_start`]; off in `cpu`, and `paper` and `reference` stay pure
/// RL as published). The teacher
/// (`task::scripted_agent`: `oracle`, `oracle_yield`, …, which read privileged state) labels
/// every training step with the action it would take, and the policy's Gaussian mean μ is
/// pulled towards it by the imitation loss `mean ‖μ(s) − a_teacher(s)‖²` (both in `[-1, 1]²`):
/// - for the first `warmup_steps` environment steps the **teacher drives** (the environments
///   step with its actions) and each update is behaviour cloning
///   (`ppo::update_with` with `Objective::Imitation`: `coef` × the imitation loss + the value and auxiliary
///   losses, no surrogate, no entropy bonus);
/// - after that the **policy drives** and the update is PPO plus the imitation loss weighted
///   `coef · (1 − (t − warmup_steps) / anneal_steps)`, falling to 0 (the states are the
///   learner's, as in DAgger, and PPO's ratios stay on-policy); `anneal_steps = 0`: no
///   imitation term after the warm-up, pure PPO.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImitationConfig {
    /// The teacher's scripted-agent name; empty = no imitation (pure RL).
    pub teacher: String,
    /// The imitation loss weight during the warm-up and at the start of the annealing.
    pub coef: f32,
    /// Environment steps driven by the teacher, trained by behaviour cloning.
    pub warmup_steps: u64,
    /// Minibatches per epoch of a warm-up update (0 = `ppo.num_mini_batch`), at most one per
    /// environment (a run with fewer environments uses `num_envs`): more, smaller minibatches
    /// give more Adam steps for the same compute, which cloning needs.
    pub warmup_num_mini_batch: usize,
    /// Learning rate of the warm-up updates (0 = `ppo.lr`).
    pub warmup_lr: f64,
    /// Standard deviation of the Gaussian noise added to the teacher's actions while it
    /// drives (DART): the clone then sees recoveries from small errors, and its
    /// previous-action input is not the teacher's command (which it would learn to copy).
    pub warmup_noise_std: f32,
    /// Environment steps after the warm-up over which the PPO run's imitation weight falls
    /// from `coef` to 0.
    pub anneal_steps: u64,
    /// The teacher's parameters (alignment tolerance, yielding distance).
    pub oracle: task::OracleConfig,
}

impl Default for ImitationConfig {
    fn default() -> Self {
        Self {
            teacher: String::new(),
            coef: 1.0,
            warmup_steps: 0,
            warmup_num_mini_batch: 0,
            warmup_lr: 0.0,
            warmup_noise_std: 0.0,
            anneal_steps: 0,
            oracle: task::OracleConfig::default(),
        }
    }
}

impl ImitationConfig {
    /// The quickstart preset's warm start (= `data/configs/imitation.toml`, docs/LEARNING.md
    /// §7, §12): the blind shortest-path `oracle` drives the first 24 576 steps with N(0, 0.5²)
    /// noise on its actions and the policy clones it (8 minibatches per epoch, lr 1e-3); then
    /// PPO takes over, the imitation weight falling from 1 to 0 over the next 24 576 steps.
    /// 30.8 ± 3.8 % test success over 5 seeds against 24.3 ± 3.5 % without it (Welch's
    /// t = 2.82, p = 0.02).
    pub fn warm_start() -> Self {
        Self {
            teacher: "oracle".into(),
            coef: 1.0,
            warmup_steps: 24_576,
            warmup_num_mini_batch: 8,
            warmup_lr: 1e-3,
            warmup_noise_std: 0.5,
            anneal_steps: 24_576,
            oracle: task::OracleConfig::default(),
        }
    }

    /// Whether the run imitates.
    pub fn enabled(&self) -> bool {
        !self.teacher.is_empty()
    }

    /// Whether the teacher drives (and the update is behaviour cloning) at `env_steps`.
    pub fn teacher_drives(&self, env_steps: u64) -> bool {
        self.enabled() && env_steps < self.warmup_steps
    }

    /// The imitation loss weight of an update starting at `env_steps`.
    pub fn coef_at(&self, env_steps: u64) -> f32 {
        if !self.enabled() {
            return 0.0;
        }
        if env_steps < self.warmup_steps {
            return self.coef;
        }
        if self.anneal_steps == 0 {
            return 0.0;
        }
        let left = 1.0 - (env_steps - self.warmup_steps) as f64 / self.anneal_steps as f64;
        (f64::from(self.coef) * left.max(0.0)) as f32
    }
}

/// Everything a training run needs; written to `runs/NAME/config.toml` resolved.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Preset the configuration started from (informative).
    pub preset: Preset,
    /// Run folder name under `runs_dir`; empty = `{model}-{preset}-seed{seed}`.
    pub run_name: String,
    /// Folder holding the runs (relative paths: to the current folder).
    pub runs_dir: PathBuf,
    /// Seed of everything: weights, episodes, action noise, minibatch order.
    pub seed: u64,
    /// Environments per process (per rank in DD-PPO).
    pub num_envs: usize,
    /// Stop after this many environment steps (summed over ranks).
    pub total_steps: u64,
    /// Write a checkpoint every this many updates (0 = only at the end and on Ctrl-C).
    pub checkpoint_interval: u64,
    /// Keep this many most recent checkpoints (0 = all).
    pub keep_checkpoints: usize,
    /// Print a metrics line every this many updates (besides the progress bar).
    pub log_interval: u64,
    /// Recent finished episodes the logged success / SPL / collision rates are over.
    pub metrics_window: usize,
    /// Rayon threads for environments and candle (0 = rayon's default, one per core).
    pub threads: usize,
    /// Render backend: `auto`, `wgpu` or `raycast`.
    pub backend: render::Backend,
    /// Overlap stepping and rendering half of the environments with inference on the other
    /// half during the rollout (two environment groups, each with its own sensor; rollout.rs);
    /// needs at least 2 environments. Same results as the sequential rollout up to f32
    /// rounding. Off in both presets: on the 2-core CPU box it is ≈10 % slower, since an act
    /// on half the batch costs as much as one on all of it (docs/bench/trainer.md); it is meant
    /// for machines where inference and rendering do not share the same cores.
    #[serde(default)]
    pub overlap_rollout: bool,
    /// Table-1 model row the policy was built from (`baseline`, …, `proximity_aux`).
    pub model: String,
    pub policy: PolicyConfig,
    pub camera: CameraConfig,
    pub task: TaskConfig,
    pub ppo: PpoConfig,
    pub dataset: DatasetSource,
    pub eval: TrainEvalConfig,
    /// Imitation of a scripted teacher (none by default).
    #[serde(default)]
    pub imitation: ImitationConfig,
}

impl TrainConfig {
    /// Checks what the run cannot start with (each message names the key).
    pub fn validate(&self) -> Result<()> {
        let bad = |key: &str, why: String| Err(RuntimeError::Config(format!("{key}: {why}")));
        if self.num_envs == 0 {
            return bad("num_envs", "must be at least 1".into());
        }
        let name = &self.run_name;
        if name.contains(['/', '\\']) || name == "." || name == ".." || name.contains('\0') {
            return bad(
                "run_name",
                format!(
                    "{name:?} is not a folder name (no path separators, `.` or `..`): runs \
                     live under runs_dir"
                ),
            );
        }
        if self.total_steps == 0 {
            return bad("total_steps", "must be at least 1".into());
        }
        let mut last_until = 0;
        for (k, stage) in self.dataset.curriculum.iter().enumerate() {
            if stage.until_steps <= last_until {
                return bad(
                    "dataset.curriculum",
                    format!(
                        "stage {k}'s until_steps {} must exceed the previous stage's {last_until} \
                         (stages run in order of training progress)",
                        stage.until_steps
                    ),
                );
            }
            if !(stage.max_geodesic_m.is_finite() && stage.max_geodesic_m > 0.0) {
                return bad(
                    "dataset.curriculum",
                    format!(
                        "stage {k}'s max_geodesic_m {} is not a distance > 0 m",
                        stage.max_geodesic_m
                    ),
                );
            }
            last_until = stage.until_steps;
        }
        if self.ppo.num_mini_batch > self.num_envs {
            return bad(
                "ppo.num_mini_batch",
                format!(
                    "{} exceeds num_envs {} (minibatches split the environments)",
                    self.ppo.num_mini_batch, self.num_envs
                ),
            );
        }
        if self.imitation.enabled() {
            task::scripted_agent(&self.imitation.teacher, self.imitation.oracle)
                .map_err(RuntimeError::Teacher)?;
            if !(self.imitation.warmup_lr.is_finite() && self.imitation.warmup_lr >= 0.0) {
                return bad(
                    "imitation.warmup_lr",
                    format!("{} is not a finite rate >= 0", self.imitation.warmup_lr),
                );
            }
            if !(self.imitation.warmup_noise_std.is_finite()
                && self.imitation.warmup_noise_std >= 0.0)
            {
                return bad(
                    "imitation.warmup_noise_std",
                    format!(
                        "{} is not a finite std >= 0",
                        self.imitation.warmup_noise_std
                    ),
                );
            }
            if !(self.imitation.coef.is_finite() && self.imitation.coef >= 0.0) {
                return bad(
                    "imitation.coef",
                    format!("{} is not a finite weight >= 0", self.imitation.coef),
                );
            }
        }
        if self.metrics_window == 0 {
            return bad("metrics_window", "must be at least 1".into());
        }
        if self.log_interval == 0 {
            return bad("log_interval", "must be at least 1".into());
        }
        // a camera of another size than policy.image_size is area-resized to it by the
        // observation encoder (the reference preset's 640x480 render into 224x224)
        if self.camera.width == 0 || self.camera.height == 0 {
            return bad(
                "camera",
                format!(
                    "{}x{} (width x height) has no pixels",
                    self.camera.width, self.camera.height
                ),
            );
        }
        if self.policy.aux_params.compass_sectors != self.task.proximity.compass_sectors {
            return bad(
                "policy.aux_params.compass_sectors",
                format!(
                    "{} differs from task.proximity.compass_sectors {}",
                    self.policy.aux_params.compass_sectors, self.task.proximity.compass_sectors
                ),
            );
        }
        self.policy.validate().map_err(RuntimeError::PolicyConfig)?;
        self.ppo.validate().map_err(RuntimeError::PpoConfig)?;
        // a task field's message starts with its path under `task`: the error says the key as
        // written
        self.task.validate().map_err(RuntimeError::TaskConfig)?;
        Ok(())
    }

    /// The run folder name: `run_name`, or `{model}-{preset}-seed{seed}`.
    pub fn resolved_run_name(&self) -> String {
        if self.run_name.is_empty() {
            let p = match self.preset {
                Preset::Quickstart => "quickstart",
                Preset::Cpu => "cpu",
                Preset::Paper => "paper",
                Preset::Reference => "reference",
            };
            format!("{}-{p}-seed{}", self.model, self.seed)
        } else {
            self.run_name.clone()
        }
    }

    /// The configuration as TOML text (what `config.toml` holds).
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string_pretty(self).map_err(|source| RuntimeError::ConfigWrite {
            what: "the config",
            source,
        })
    }
}
