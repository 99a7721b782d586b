//! The evaluation loop: scripted agents episode-parallel over rayon, checkpoints through
//! `runtime`'s batched step loop over a `task::VecEnv` (with the renderer when the policy sees
//! images); every episode logged in the trajectory schema (crate `trajectory`), the one record
//! its measures are computed from.

use std::collections::{BTreeSet, HashMap};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use indicatif::ProgressBar;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use runtime::{LoadedPolicy, PolicyEvaluation};
use scene::Scene;
use task::{EpisodeList, EpisodeSpec, TaskConfig, episode_rng};
use trajectory::{EpisodeLog, EpisodeMetrics};

use crate::error::{EvalError, Result};

/// The episodes of a split with their scenes, in split order.
#[derive(Debug, Clone)]
pub struct EvalEpisodes {
    /// Scenes by `scene_id`.
    pub scenes: HashMap<String, Arc<Scene>>,
    /// Episodes as stored (people included).
    pub episodes: Vec<EpisodeSpec>,
    /// Episodes of the split dropped because they fail validation on our navmesh.
    pub rejected: usize,
    /// The dataset root the split came from.
    pub root: PathBuf,
    /// `(scene_id, episode_id)` of episodes that store no people: spawned at every run, as
    /// with `resample` (`runtime::Dataset::people_at_reset`).
    pub people_at_reset: std::collections::HashSet<(String, String)>,
}

/// Loads `split` of the dataset at `root` (relative: to the workspace root), validated
/// against `task`.
pub fn load_episodes(
    root: &Path,
    scenes_dir: Option<&Path>,
    all_floors: bool,
    split: &str,
    task: &TaskConfig,
) -> Result<EvalEpisodes> {
    let abs = runtime::resolve_data_path(root);
    let cfg = runtime::DatasetSource {
        root: abs.clone(),
        split: split.into(),
        scenes_dir: scenes_dir
            .map(runtime::resolve_data_path)
            .unwrap_or_default(),
        max_scenes: 0,
        max_geodesic_m: 0.0,
        // the evaluator resamples people itself (`run_episodes`, per seed and episode)
        people: runtime::PeopleMode::Stored,
        all_floors,
        curriculum: Vec::new(),
    };
    let data = runtime::load_dataset(&cfg, split, task)?;
    // every rejected episode once, with its reason (the report keeps the count)
    runtime::dataset::report_rejections(split, &data);
    Ok(EvalEpisodes {
        scenes: data.scenes,
        episodes: data.episodes,
        rejected: data.rejected,
        root: abs,
        people_at_reset: data.people_at_reset,
    })
}

/// The episodes one run plays: the first `count` of the split (cycled when `count` exceeds
/// it), with people redrawn from `(seed, index)` when `resample` is on, the task resamples
/// people at every reset (`resample_people_at_reset`, the `reference` preset) or the episode
/// stores none. Repeated episodes get the id `ID~PASS`.
pub fn run_episodes(
    data: &EvalEpisodes,
    count: usize,
    seed: u64,
    resample: bool,
    task: &TaskConfig,
) -> Result<Vec<EpisodeSpec>> {
    let n = data.episodes.len();
    (0..count)
        .map(|j| {
            let mut spec = data.episodes[j % n].clone();
            // an episode that stores no people gets them here, as with `resample`
            let unstored = data
                .people_at_reset
                .contains(&(spec.scene_id.clone(), spec.episode_id.clone()));
            if j >= n {
                spec.episode_id = format!("{}~{}", spec.episode_id, j / n);
            }
            if resample || task.resample_people_at_reset || unstored {
                let scene = &data.scenes[&spec.scene_id];
                // stream 1: the people; the agent's RNG uses episode_rng(seed, j, 0)
                let mut rng = episode_rng(seed, j, 1);
                spec.people = pedsim::spawn_people(
                    &scene.navmesh,
                    spec.start.position,
                    &task.spawn,
                    &mut rng,
                )
                .map_err(|source| task::TaskError::People {
                    episode_id: spec.episode_id.clone(),
                    source,
                })?;
            }
            Ok(spec)
        })
        .collect()
}

/// One run (one seed) of one agent: per-episode logs and their measures, in episode order.
#[derive(Debug, Clone)]
pub struct RunOutput {
    /// The run's seed.
    pub seed: u64,
    /// Measures per episode: [`trajectory::episode_metrics`] of each log (the simulator's own
    /// numbers where the log carries its facts: continuous minimum distance, STL, timeout).
    pub metrics: Vec<EpisodeMetrics>,
    /// Trajectory logs per episode.
    pub logs: Vec<EpisodeLog>,
}

impl RunOutput {
    /// The run of `seed` made of `logs`, PSC counted at `psc_distance_m`.
    pub fn of_logs(seed: u64, logs: Vec<EpisodeLog>, psc_distance_m: f32) -> Self {
        let metrics = logs
            .iter()
            .map(|l| trajectory::episode_metrics(l, psc_distance_m))
            .collect();
        Self {
            seed,
            metrics,
            logs,
        }
    }
}

/// `log` labelled with who drove it and the run's seed (labels already set are kept).
fn labelled(mut log: EpisodeLog, agent: &str, seed: u64) -> EpisodeLog {
    log.agent.get_or_insert_with(|| agent.to_string());
    log.seed.get_or_insert(seed);
    log
}

/// Runs scripted agent `name` on `episodes` (episode-parallel; episode `j`'s agent RNG is
/// `episode_rng(seed, j, 0)`, so results do not depend on the thread count).
pub fn run_scripted(
    name: &str,
    cfg: &TaskConfig,
    data: &EvalEpisodes,
    episodes: &[EpisodeSpec],
    seed: u64,
    pb: &ProgressBar,
) -> Result<RunOutput> {
    task::scripted_agent(name, task::OracleConfig::default())?;
    let mut cfg = cfg.clone();
    cfg.record_log = true;
    let logs = episodes
        .par_iter()
        .enumerate()
        .map(|(j, spec)| -> Result<EpisodeLog> {
            let mut agent = task::scripted_agent(name, task::OracleConfig::default())?;
            let scene = data.scenes[&spec.scene_id].clone();
            let mut env = task::Env::new(cfg.clone(), scene, spec.clone())?;
            let mut rng = episode_rng(seed, j, 0);
            task::run_episode(&mut env, agent.as_mut(), &mut rng)?;
            let log = env
                .take_log()
                .ok_or_else(|| EvalError::NoLog(spec.episode_id.clone()))?;
            pb.inc(1);
            Ok(labelled(log, name, seed))
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(RunOutput::of_logs(seed, logs, cfg.psc_distance_m))
}

/// Runs a checkpoint's policy on `episodes` through `runtime::evaluate_policy` (the
/// trainer's road): `num_envs` environments batched through the network, images rendered by
/// `sensor` when the policy uses them (visibility then comes from the person mask; otherwise
/// from line of sight + field of view).
pub fn run_policy(
    loaded: &LoadedPolicy,
    cfg: &TaskConfig,
    data: &EvalEpisodes,
    episodes: &[EpisodeSpec],
    play: &PolicyPlay,
    sensor: Option<Box<dyn task::sensor::Sensor>>,
    pb: &ProgressBar,
) -> Result<RunOutput> {
    let pcfg = loaded.policy.config();
    let used: BTreeSet<&str> = episodes.iter().map(|e| e.scene_id.as_str()).collect();
    let scenes = used
        .into_iter()
        .map(|id| (id.to_string(), data.scenes[id].clone()));
    let list = EpisodeList::new(scenes, episodes.to_vec(), cfg)?;
    let mut rng = ChaCha8Rng::seed_from_u64(play.seed);
    rng.set_stream(7);
    let mut played = runtime::evaluate_policy(
        &loaded.policy,
        PolicyEvaluation {
            task: cfg,
            source: Arc::new(list),
            episodes: episodes.len(),
            num_envs: play.num_envs,
            deterministic: play.deterministic,
            seed: play.seed,
            rng,
            sensor: if pcfg.rgb || pcfg.depth { sensor } else { None },
        },
        &mut || pb.inc(1),
    )?;
    played.sort_by_key(|e| e.index);
    let agent = loaded.path.display().to_string();
    let logs = played
        .into_iter()
        .map(|e| labelled(e.log, &agent, play.seed))
        .collect();
    Ok(RunOutput::of_logs(play.seed, logs, cfg.psc_distance_m))
}

/// How a checkpoint plays a run: its seed, the environments stepped together, the Gaussian
/// mean or samples.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PolicyPlay {
    /// The run's seed.
    pub seed: u64,
    /// Environments stepped together.
    pub num_envs: usize,
    /// Act with the Gaussian mean.
    pub deterministic: bool,
}
