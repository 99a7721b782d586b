//! What to evaluate, on which episodes, and where the report goes.

use std::path::PathBuf;

use encounters::EncounterConfig;

/// One agent to evaluate.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum AgentSpec {
    /// A scripted agent of `task`: `oracle`, `oracle_yield`, `planner` or `random`.
    Scripted(String),
    /// A trainer checkpoint (`runs/NAME/checkpoints/ckpt-NNNNNN.safetensors`).
    Checkpoint(PathBuf),
}

impl AgentSpec {
    /// The scripted agents, in the report's order.
    pub fn scripted_all() -> Vec<AgentSpec> {
        ["oracle", "oracle_yield", "random"]
            .into_iter()
            .map(|s| AgentSpec::Scripted(s.into()))
            .collect()
    }
}

/// Which episodes of an agent's first run become videos (`--videos-of`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum VideoSelect {
    /// The first episodes, in split order.
    #[default]
    First,
    /// Episodes that did not reach the goal (timeouts, collisions, stops short).
    Failures,
    /// Episodes that ended by a human collision.
    Collisions,
    /// For each encounter class the paper plots (blind corner, intersection, frontal,
    /// person following), the first episodes holding an encounter of it.
    Encounters,
}

impl std::str::FromStr for VideoSelect {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        Ok(match s {
            "first" => Self::First,
            "failures" => Self::Failures,
            "collisions" => Self::Collisions,
            "encounters" => Self::Encounters,
            _ => {
                return Err(format!(
                    "unknown video selection {s:?} (expected first, failures, collisions or encounters)"
                ));
            }
        })
    }
}

/// An evaluation run. `Default`: the shipped test split, 3 seeds, the scripted agents or the
/// newest checkpoint (empty `agents`), people as stored in the episodes, report in `report/`.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalConfig {
    /// Agents; empty = the newest checkpoint under `runs_dir`, else every scripted agent.
    pub agents: Vec<AgentSpec>,
    /// Folder of training runs searched when `agents` is empty.
    pub runs_dir: PathBuf,
    /// Dataset root holding `{split}/{split}.json.gz` (relative: to the workspace root).
    pub dataset: PathBuf,
    /// Folder the episodes' scene ids resolve against; `None` = the dataset root.
    pub scenes_dir: Option<PathBuf>,
    /// Build the scenes' navmeshes on every floor (`scene::NavMeshConfig::all_floors`), for a
    /// dataset generated with `gen-hm3ds --all-floors` (docs/REAL_SCENES.md).
    pub all_floors: bool,
    /// Split to evaluate on.
    pub split: String,
    /// Evaluate the first this many episodes of the split (`None` = all). More than the split
    /// holds needs `resample_people` (the list is then cycled, each pass with new people).
    pub episodes: Option<usize>,
    /// Number of seeds (runs) per agent; tables show mean ± std over them.
    pub seeds: usize,
    /// First seed; the runs use `first_seed .. first_seed + seeds`.
    pub first_seed: u64,
    /// Draw fresh people for every (seed, episode) with the task's spawn rules instead of the
    /// episodes' stored ones, so seeds also vary the crowd (the reference resamples people at
    /// every reset).
    pub resample_people: bool,
    /// Render backend when a checkpoint needs images.
    pub backend: render::Backend,
    /// Task preset (`paper` or `reference`). Scripted agents always run a preset (`paper`
    /// when `None`); checkpoints run the task they were trained with when `None`, and this
    /// preset when it is given (e.g. the paper's 500-step rules for a checkpoint trained with
    /// the quickstart's 200-step timeout), so every agent of a table plays the same task.
    pub task_preset: Option<String>,
    /// One row per model: checkpoints whose runs share a Table-1 model are pooled into one
    /// agent whose runs are all their (checkpoint, seed) runs, so the table's mean ± std is
    /// over independently trained runs (the paper's Table 1 pools five).
    pub pool_by_model: bool,
    /// PSC threshold, metres (iGibson 0.5; Falcon 1.0).
    pub psc_threshold_m: f32,
    /// Encounter-protocol thresholds.
    pub encounter: EncounterConfig,
    /// Environments stepped together for a checkpoint (batch of the policy).
    pub num_envs: usize,
    /// Act with the policy's Gaussian mean (the paper's evaluation) instead of sampling.
    pub deterministic: bool,
    /// Report folder (written atomically: built beside it, then renamed over it).
    pub out: PathBuf,
    /// Draw a progress bar on stderr.
    pub progress: bool,
    /// Episode videos (animated GIF: RGB, depth, top-down map, captions) of each agent's
    /// first this many episodes of its first run, embedded in the report (0 = none).
    pub videos: usize,
    /// Top-down maps of sample encounters: at most this many per class.
    pub maps_per_class: usize,
    /// Which episodes become the `videos` (with `Encounters`: `videos` per class).
    pub videos_of: VideoSelect,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self {
            agents: Vec::new(),
            runs_dir: PathBuf::from("runs"),
            dataset: PathBuf::from("data/hm3ds"),
            scenes_dir: None,
            all_floors: false,
            split: "test".into(),
            episodes: None,
            seeds: 3,
            first_seed: 0,
            resample_people: false,
            backend: render::Backend::Auto,
            task_preset: None,
            pool_by_model: false,
            psc_threshold_m: 0.5,
            encounter: EncounterConfig::default(),
            num_envs: 8,
            deterministic: true,
            out: PathBuf::from("report"),
            progress: false,
            videos: 0,
            maps_per_class: 1,
            videos_of: VideoSelect::First,
        }
    }
}
