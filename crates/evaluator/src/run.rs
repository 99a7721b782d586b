//! The evaluation loop: scripted agents episode-parallel over rayon, checkpoints through
//! `runtime`'s batched step loop over a `task::VecEnv` (with the renderer when the policy sees
//! images); every episode logged in the trajectory schema of `encounters`.

use std::collections::{BTreeSet, HashMap};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use indicatif::ProgressBar;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use runtime::{Batch, LoadedPolicy, play_episodes};
use scene::Scene;
use task::{EpisodeList, EpisodeMetrics, EpisodeSpec, TaskConfig, VecEnv, episode_rng};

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

/// One run (one seed) of one agent: per-episode measures and logs, in episode order.
#[derive(Debug, Clone)]
pub struct RunOutput {
    /// The run's seed.
    pub seed: u64,
    /// Measures per episode (from the simulator: continuous minimum distance, STL).
    pub metrics: Vec<EpisodeMetrics>,
    /// Trajectory logs per episode.
    pub logs: Vec<encounters::EpisodeLog>,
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
    let results = episodes
        .par_iter()
        .enumerate()
        .map(
            |(j, spec)| -> Result<(EpisodeMetrics, encounters::EpisodeLog)> {
                let mut agent = task::scripted_agent(name, task::OracleConfig::default())?;
                let scene = data.scenes[&spec.scene_id].clone();
                let mut env = task::Env::new(cfg.clone(), scene, spec.clone())?;
                let mut rng = episode_rng(seed, j, 0);
                let m = task::run_episode(&mut env, agent.as_mut(), &mut rng)?;
                let log = env
                    .take_log()
                    .ok_or_else(|| EvalError::NoLog(spec.episode_id.clone()))?;
                pb.inc(1);
                Ok((m, convert_log(log, name, seed)))
            },
        )
        .collect::<Result<Vec<_>>>()?;
    let (metrics, logs) = results.into_iter().unzip();
    Ok(RunOutput {
        seed,
        metrics,
        logs,
    })
}

/// Runs a checkpoint's policy on `episodes`: `num_envs` environments batched through the
/// network, images rendered by `sensor` when the policy uses them (visibility then comes from
/// the person mask; otherwise from line of sight + field of view).
#[allow(clippy::too_many_arguments)]
pub fn run_policy(
    loaded: &LoadedPolicy,
    cfg: &TaskConfig,
    data: &EvalEpisodes,
    episodes: &[EpisodeSpec],
    seed: u64,
    num_envs: usize,
    deterministic: bool,
    sensor: Option<Box<dyn task::sensor::Sensor>>,
    pb: &ProgressBar,
) -> Result<RunOutput> {
    let policy = &loaded.policy;
    let pcfg = policy.config();
    let total = episodes.len();
    if total == 0 {
        return Ok(RunOutput {
            seed,
            metrics: Vec::new(),
            logs: Vec::new(),
        });
    }
    let mut cfg = cfg.clone();
    cfg.record_log = true;
    let n = num_envs.clamp(1, total);
    let used: BTreeSet<&str> = episodes.iter().map(|e| e.scene_id.as_str()).collect();
    let scenes = used
        .into_iter()
        .map(|id| (id.to_string(), data.scenes[id].clone()));
    let list = EpisodeList::new(scenes, episodes.to_vec(), &cfg)?;
    let needs_images = pcfg.rgb || pcfg.depth;
    let sensor = if needs_images { sensor } else { None };
    let venv = VecEnv::new(&cfg, n, Arc::new(list), seed, sensor)?;
    let mut batch = Batch::new(venv, pcfg, cfg.proximity.compass_sectors)?;
    let device = policy.initial_hidden(1)?.device().clone();
    let quotas = runtime::split_quotas(total, n);
    let mut done = vec![0usize; n];
    let mut results: Vec<Option<(EpisodeMetrics, encounters::EpisodeLog)>> = vec![None; total];
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(7);
    let agent_name = loaded.path.display().to_string();
    play_episodes(
        &mut batch,
        policy,
        &quotas,
        deterministic,
        &mut rng,
        &device,
        |venv: &mut VecEnv, i, f: task::FinishedEpisode| -> Result<()> {
            let log = venv
                .take_finished_log(i)
                .ok_or_else(|| EvalError::NoLog(f.metrics.episode_id.clone()))?;
            results[i + n * done[i]] = Some((f.metrics, convert_log(log, &agent_name, seed)));
            done[i] += 1;
            pb.inc(1);
            Ok(())
        },
    )?;
    let (metrics, logs) = results.into_iter().flatten().unzip();
    Ok(RunOutput {
        seed,
        metrics,
        logs,
    })
}

/// A `task` trajectory log in `encounters`' types (the same JSON schema, field by field).
pub fn convert_log(log: task::EpisodeLog, agent: &str, seed: u64) -> encounters::EpisodeLog {
    let steps = log
        .steps
        .into_iter()
        .map(|s| encounters::TrajectoryStep {
            t: s.t,
            agent: encounters::PoseRecord {
                position: s.agent.position.to_array(),
                yaw_rad: s.agent.yaw_rad,
            },
            action: s.action,
            lin_vel_norm: s.lin_vel_norm,
            people: s
                .people
                .into_iter()
                .map(|p| encounters::PersonRecord {
                    position: p.position.to_array(),
                    yaw_rad: p.yaw_rad,
                    visible: p.visible,
                    geodesic_m: p.geodesic_m.unwrap_or(f32::INFINITY),
                    euclidean_m: p.euclidean_m,
                    collision: p.collision,
                })
                .collect(),
            human_collision: s.human_collision,
            hit_navmesh: s.hit_navmesh,
        })
        .collect();
    encounters::EpisodeLog {
        schema_version: log.schema_version,
        episode_id: log.episode_id,
        scene_id: log.scene_id,
        agent: Some(log.agent.unwrap_or_else(|| agent.to_string())),
        seed: Some(log.seed.unwrap_or(seed)),
        goal_position: log.goal_position.map(|g| g.to_array()),
        start_goal_geodesic_m: log.start_goal_geodesic_m,
        success: log.success,
        human_collision: log.human_collision,
        steps,
    }
}
