//! The evaluation loop: scripted agents episode-parallel over rayon, checkpoints batched over a
//! `task::VecEnv` (with the renderer when the policy sees images); every episode logged in the
//! trajectory schema of `encounters`.

use std::collections::{BTreeSet, HashMap};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use candle_core::Tensor;
use indicatif::ProgressBar;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use scene::Scene;
use task::{EpisodeList, EpisodeMetrics, EpisodeSpec, TaskConfig, VecEnv, episode_rng};

use crate::checkpoint::LoadedPolicy;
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
    /// with `resample` (`trainer::Dataset::people_at_reset`).
    pub people_at_reset: std::collections::HashSet<(String, String)>,
}

/// Loads `split` of the dataset at `root` (relative: to the workspace root), validated
/// against `task`.
pub fn load_episodes(
    root: &Path,
    scenes_dir: Option<&Path>,
    split: &str,
    task: &TaskConfig,
) -> Result<EvalEpisodes> {
    let abs = trainer::resolve_data_path(root);
    let cfg = trainer::DatasetConfig {
        root: abs.clone(),
        split: split.into(),
        scenes_dir: scenes_dir
            .map(trainer::resolve_data_path)
            .unwrap_or_default(),
        max_scenes: 0,
        max_geodesic_m: 0.0,
        // the evaluator resamples people itself (`run_episodes`, per seed and episode)
        people: trainer::PeopleMode::Stored,
        all_floors: false,
    };
    let data = trainer::load_dataset(&cfg, split, task).map_err(|e| {
        // trainer says "dataset: ROOT: …"; we name the root once
        let msg = e.to_string();
        let msg = msg.strip_prefix("dataset: ").unwrap_or(&msg);
        let root = format!("{}: ", abs.display());
        EvalError::Dataset {
            path: abs.clone(),
            reason: msg.strip_prefix(&root).unwrap_or(msg).to_string(),
        }
    })?;
    // every rejected episode once, with its reason (the report keeps the count)
    for (id, why) in &data.rejections {
        eprintln!("rejected episode {id} of split {split}: {why}");
    }
    Ok(EvalEpisodes {
        scenes: data.scenes,
        episodes: data.episodes,
        rejected: data.rejected,
        root: abs,
        people_at_reset: data.people_at_reset,
    })
}

/// The episodes one run plays: the first `count` of the split (cycled when `count` exceeds
/// it), with people redrawn from `(seed, index)` when `resample` is on or the episode stores
/// none. Repeated episodes get
/// the id `ID~PASS`.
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
            if resample || unstored {
                let scene = &data.scenes[&spec.scene_id];
                // stream 1: the people; the agent's RNG uses episode_rng(seed, j, 0)
                let mut rng = episode_rng(seed, j, 1);
                spec.people = pedsim::spawn_people(
                    &scene.navmesh,
                    spec.start.position,
                    &task.spawn,
                    &mut rng,
                )
                .map_err(|e| {
                    EvalError::Config(format!(
                        "resampling people of episode {}: {e}",
                        spec.episode_id
                    ))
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
                let log = env.take_log().ok_or_else(|| {
                    EvalError::Config(format!("episode {}: no trajectory log", spec.episode_id))
                })?;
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
    if needs_images && sensor.is_none() {
        return Err(EvalError::Render(format!(
            "{} needs images but no sensor was created",
            loaded.path.display()
        )));
    }
    let mut venv = VecEnv::new(&cfg, n, Arc::new(list), seed, sensor)?;
    let dev = policy
        .initial_hidden(1)
        .map_err(|e| EvalError::Policy(e.to_string()))?
        .device()
        .clone();
    let quota: Vec<usize> = (0..n).map(|i| (total - i).div_ceil(n)).collect();
    let mut done = vec![0usize; n];
    let mut results: Vec<Option<(EpisodeMetrics, encounters::EpisodeLog)>> = vec![None; total];
    let mut hidden = policy
        .initial_hidden(n)
        .map_err(|e| EvalError::Policy(e.to_string()))?;
    let mut masks = vec![0.0f32; n];
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(7);
    let (h, w) = pcfg.image_size;
    let mut rgb = vec![0.0f32; if pcfg.rgb { n * h * w * 3 } else { 0 }];
    let mut depth = vec![0.0f32; if pcfg.depth { n * h * w } else { 0 }];
    let mut goal = vec![0.0f32; n * 3];
    let mut prev = vec![0.0f32; n * 2];
    let mut actions = vec![[0.0f32; 2]; n];
    let agent_name = loaded.path.display().to_string();
    let depth_scale = 1.0 / loaded.config.camera.max_depth_m.max(1e-6);
    let perr = |e: candle_core::Error| EvalError::Policy(e.to_string());
    while done.iter().zip(&quota).any(|(d, q)| d < q) {
        for i in 0..n {
            let o = venv.observation(i);
            goal[i * 3..i * 3 + 3].copy_from_slice(&o.goal_input);
            prev[i * 2..i * 2 + 2].copy_from_slice(&o.prev_action);
        }
        if let Some(frames) = venv.frames() {
            pack_images(
                frames,
                pcfg.rgb,
                pcfg.depth,
                (h, w),
                depth_scale,
                &mut rgb,
                &mut depth,
            )
            .map_err(EvalError::Render)?;
        }
        let input = policy::PolicyInput {
            rgb: if pcfg.rgb {
                Some(Tensor::from_slice(&rgb, (n, h, w, 3), &dev).map_err(perr)?)
            } else {
                None
            },
            depth: if pcfg.depth {
                Some(Tensor::from_slice(&depth, (n, h, w, 1), &dev).map_err(perr)?)
            } else {
                None
            },
            goal: Tensor::from_slice(&goal, (n, 3), &dev).map_err(perr)?,
            prev_action: Tensor::from_slice(&prev, (n, 2), &dev).map_err(perr)?,
            masks: Tensor::from_slice(&masks, (n, 1), &dev).map_err(perr)?,
        };
        let out = policy
            .act(&input, &hidden, deterministic, &mut rng)
            .map_err(|e| EvalError::Policy(e.to_string()))?;
        let acts = out.action.to_vec2::<f32>().map_err(perr)?;
        for (a, v) in actions.iter_mut().zip(acts) {
            *a = [v[0], v[1]];
        }
        venv.step(&actions)?;
        for i in 0..n {
            masks[i] = 1.0;
            let Some(m) = venv.finished(i).cloned() else {
                continue;
            };
            masks[i] = 0.0;
            let log = venv.take_finished_log(i);
            if done[i] < quota[i] {
                let idx = i + n * done[i];
                let log = log.ok_or_else(|| {
                    EvalError::Config(format!("episode {}: no trajectory log", m.episode_id))
                })?;
                results[idx] = Some((m, convert_log(log, &agent_name, seed)));
                pb.inc(1);
            }
            done[i] += 1;
        }
        hidden = out.hidden;
    }
    let (metrics, logs) = results.into_iter().flatten().unzip();
    Ok(RunOutput {
        seed,
        metrics,
        logs,
    })
}

/// Frames → the policy's channels-last f32 images (RGB in [0, 1], depth · `depth_scale`
/// clipped to [0, 1], as the trainer feeds them).
fn pack_images(
    frames: &[task::sensor::Frame],
    use_rgb: bool,
    use_depth: bool,
    (h, w): (usize, usize),
    depth_scale: f32,
    rgb: &mut [f32],
    depth: &mut [f32],
) -> std::result::Result<(), String> {
    let px = h * w;
    for (i, f) in frames.iter().enumerate() {
        if (f.height as usize, f.width as usize) != (h, w) {
            return Err(format!(
                "frames are {}×{} but the policy expects {h}×{w}",
                f.height, f.width
            ));
        }
        if use_rgb {
            for (d, s) in rgb[i * px * 3..(i + 1) * px * 3].iter_mut().zip(&f.rgb) {
                *d = f32::from(*s) * (1.0 / 255.0);
            }
        }
        if use_depth {
            for (d, s) in depth[i * px..(i + 1) * px].iter_mut().zip(&f.depth_m) {
                *d = (s * depth_scale).clamp(0.0, 1.0);
            }
        }
    }
    Ok(())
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
