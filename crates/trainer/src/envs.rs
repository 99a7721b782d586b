//! Episodes from a dataset split, and the pool of environments the trainer steps: rayon over
//! environments, auto-reset, one batched render per step, observations packed straight into the
//! rollout's f32 rows, and an exact restore (replay of each environment's current episode) for
//! `--resume`.

use std::collections::{BTreeSet, HashMap, HashSet};
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use scene::{Scene, SceneConfig};
use serde::{Deserialize, Serialize};
use task::sensor::{Frame, SceneHandle, Sensor, View};
use task::{
    Env, Episode, EpisodeMetrics, EpisodeRequest, EpisodeSource, EpisodeSpec, TaskConfig,
    episode_rng,
};

use crate::config::{DatasetConfig, PeopleMode, resolve_data_path};
use crate::model::{AUX_COMPASS, AUX_RISK, OBS_DEPTH, OBS_GOAL, OBS_PREV_ACTION, OBS_RGB};
use crate::{Error, Result};

/// Validated episodes of one split and their scenes.
#[derive(Debug, Clone)]
pub struct Dataset {
    pub scenes: HashMap<String, Arc<Scene>>,
    pub episodes: Vec<EpisodeSpec>,
    /// Episodes of the split dropped by validation against our navmesh.
    pub rejected: usize,
    /// Each dropped episode's id and why (its format or its validation against the navmesh),
    /// in file order; `rejections.len() == rejected`.
    pub rejections: Vec<(String, String)>,
    /// Where each episode's people come from ([`DatasetConfig::people`]).
    pub people: PeopleMode,
    /// Spawn rules for [`PeopleMode::Resample`] (the task's).
    pub spawn: pedsim::SpawnConfig,
    /// `(scene_id, episode_id)` of the episodes that store no people (`info.people` absent):
    /// under [`PeopleMode::Stored`] they get people spawned at every reset.
    pub people_at_reset: HashSet<(String, String)>,
    /// What the loader said about those episodes (once per dataset, also on stderr).
    pub people_note: Option<String>,
}

impl Dataset {
    /// Episode `spec` as an environment plays it: its scene, and its people per
    /// [`Dataset::people`] (resampled ones drawn from `rng`, the episode's own stream, so a
    /// resumed run replays the same crowd).
    fn episode(&self, mut spec: EpisodeSpec, rng: &mut ChaCha8Rng) -> task::Result<Episode> {
        let scene = self.scenes[&spec.scene_id].clone();
        let spawn = match self.people {
            PeopleMode::Resample => true,
            PeopleMode::Stored => self
                .people_at_reset
                .contains(&(spec.scene_id.clone(), spec.episode_id.clone())),
            PeopleMode::RequireStored | PeopleMode::None => false,
        };
        if spawn {
            spec.people =
                pedsim::spawn_people(&scene.navmesh, spec.start.position, &self.spawn, rng)
                    .map_err(|e| {
                        task::TaskError::Config(format!(
                            "resampling people of episode {}: {e}",
                            spec.episode_id
                        ))
                    })?;
        }
        Ok(Episode { scene, spec })
    }
}

/// Loads `split` of the dataset: episodes (filtered by `max_geodesic_m`, limited to
/// `max_scenes`), their scenes (in parallel), each episode validated against its scene.
pub fn load_dataset(cfg: &DatasetConfig, split: &str, task: &TaskConfig) -> Result<Dataset> {
    let root = resolve_data_path(&cfg.root);
    let raw = episodes::load_split(&root, split)
        .map_err(|e| Error::Dataset(format!("{}: split {split}: {e}", root.display())))?;
    let scenes_dir = if cfg.scenes_dir.as_os_str().is_empty() {
        root.clone()
    } else {
        resolve_data_path(&cfg.scenes_dir)
    };
    let mut ids: Vec<String> = raw
        .iter()
        .map(|e| e.scene_id.clone())
        .collect::<BTreeSet<_>>()
        .into_iter()
        .collect();
    if cfg.max_scenes > 0 {
        ids.truncate(cfg.max_scenes);
    }
    let keep: BTreeSet<&str> = ids.iter().map(String::as_str).collect();
    let mut specs = Vec::new();
    let mut rejections: Vec<(String, String)> = Vec::new();
    let mut unstored = HashSet::new();
    for e in &raw {
        if !keep.contains(e.scene_id.as_str()) {
            continue;
        }
        if cfg.max_geodesic_m > 0.0 && e.geodesic_distance_m() > cfg.max_geodesic_m {
            continue;
        }
        if !e.stores_people() {
            if cfg.people == PeopleMode::RequireStored {
                return Err(Error::Dataset(format!(
                    "{}: split {split}: episode {} of scene {} stores no people (info.people) \
                     and dataset.people is require_stored",
                    root.display(),
                    e.episode_id,
                    e.scene_id
                )));
            }
            unstored.insert((e.scene_id.clone(), e.episode_id.clone()));
        }
        if let Some(why) = e.format_problem() {
            rejections.push((e.episode_id.clone(), why));
            continue;
        }
        let goal = e.goal_position().ok_or_else(|| {
            Error::Dataset(format!(
                "{}: split {split}: episode {} has no goal",
                root.display(),
                e.episode_id
            ))
        })?;
        specs.push(EpisodeSpec {
            episode_id: e.episode_id.clone(),
            scene_id: e.scene_id.clone(),
            start: e.start_pose(),
            goal,
            geodesic_distance_m: e.geodesic_distance_m(),
            people: e.people_specs(),
        });
    }
    if specs.is_empty() {
        return Err(Error::Dataset(format!(
            "{}: split {split}: no episodes left (max_geodesic_m {}, max_scenes {})",
            root.display(),
            cfg.max_geodesic_m,
            cfg.max_scenes
        )));
    }
    let used: BTreeSet<&str> = specs.iter().map(|s| s.scene_id.as_str()).collect();
    let mut scene_cfg = SceneConfig::default();
    scene_cfg.navmesh.all_floors = cfg.all_floors;
    let scenes = used
        .into_par_iter()
        .map(|id| {
            let path = episodes::resolve_scene_path(&scenes_dir, id);
            Scene::load(&path, &scene_cfg)
                .map(|s| (id.to_string(), Arc::new(s)))
                .map_err(|e| Error::Dataset(format!("scene {}: {e}", path.display())))
        })
        .collect::<Result<HashMap<_, _>>>()?;
    let total = specs.len() + rejections.len();
    let checked: Vec<(EpisodeSpec, Option<String>)> = specs
        .into_par_iter()
        .map(|s| {
            let why = task::validate_episode(&scenes[&s.scene_id].navmesh, &s, task)
                .err()
                .map(|e| {
                    let e = e.to_string();
                    let prefix = format!("episode {}: ", s.episode_id);
                    e.strip_prefix(&prefix).map_or(e.clone(), str::to_string)
                });
            (s, why)
        })
        .collect();
    let mut episodes = Vec::with_capacity(checked.len());
    for (s, why) in checked {
        match why {
            None => episodes.push(s),
            Some(why) => rejections.push((s.episode_id, why)),
        }
    }
    if episodes.is_empty() {
        let first = rejections
            .first()
            .map(|(id, why)| format!(" (first: episode {id}: {why})"))
            .unwrap_or_default();
        return Err(Error::Dataset(format!(
            "{}: split {split}: all {total} episodes fail validation against the navmesh{first}",
            root.display()
        )));
    }
    if cfg.people == PeopleMode::None {
        for e in &mut episodes {
            e.people.clear();
        }
    }
    let people_at_reset: HashSet<(String, String)> = episodes
        .iter()
        .map(|e| (e.scene_id.clone(), e.episode_id.clone()))
        .filter(|k| unstored.contains(k))
        .collect();
    let people_note =
        (cfg.people == PeopleMode::Stored && !people_at_reset.is_empty()).then(|| {
            format!(
                "{}: split {split}: {} of {} episodes store no people (info.people); people are \
             spawned at every reset with the task's spawn rules ({} per episode; \
             dataset.people = \"require_stored\" refuses such episodes)",
                root.display(),
                people_at_reset.len(),
                episodes.len(),
                task.spawn.num_people
            )
        });
    if let Some(note) = &people_note {
        eprintln!("{note}");
    }
    Ok(Dataset {
        rejected: rejections.len(),
        rejections,
        scenes,
        episodes,
        people: cfg.people,
        spawn: task.spawn,
        people_at_reset,
        people_note,
    })
}

/// Writes every rejected episode of `data` (split `split`) to stderr, one line each:
/// `rejected episode ID of split SPLIT: REASON`.
pub fn report_rejections(split: &str, data: &Dataset) {
    for (id, why) in &data.rejections {
        eprintln!("rejected episode {id} of split {split}: {why}");
    }
}

/// Training source: every request draws an episode uniformly (with replacement) from the
/// request's RNG, so environments do not march through the split in file order.
#[derive(Debug, Clone)]
pub struct SampledEpisodes(pub Arc<Dataset>);

impl EpisodeSource for SampledEpisodes {
    fn episode(&self, _req: &EpisodeRequest, rng: &mut ChaCha8Rng) -> task::Result<Episode> {
        let spec = self.0.episodes[rng.random_range(0..self.0.episodes.len())].clone();
        self.0.episode(spec, rng)
    }
}

/// Evaluation source: environment `i` of `n` runs episodes `i, i + n, …` in split order.
#[derive(Debug, Clone)]
pub struct OrderedEpisodes(pub Arc<Dataset>);

impl EpisodeSource for OrderedEpisodes {
    fn episode(&self, req: &EpisodeRequest, rng: &mut ChaCha8Rng) -> task::Result<Episode> {
        let k = req.env_index as u64 + req.num_envs as u64 * req.episode_count;
        let spec = self.0.episodes[(k % self.0.episodes.len() as u64) as usize].clone();
        self.0.episode(spec, rng)
    }
}

/// An episode that ended in the last step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Finished {
    pub metrics: EpisodeMetrics,
    /// Sum of the episode's rewards.
    pub ret: f32,
}

/// What restores one environment exactly: its episode number and the actions of the current
/// episode so far (replayed on resume; the environment is deterministic given them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EnvState {
    pub episode_count: u64,
    pub actions: Vec<[f32; 2]>,
    pub ret: f32,
}

#[derive(Debug)]
struct Slot {
    env: Env,
    index: usize,
    episode_count: u64,
    actions: Vec<[f32; 2]>,
    ret: f32,
    finished: Option<Finished>,
    active: bool,
}

/// Seconds spent in the last [`EnvPool::step`].
#[derive(Debug, Clone, Copy, Default)]
pub struct StepTiming {
    pub env_s: f64,
    pub render_s: f64,
}

/// `N` environments with one batch sensor.
pub struct EnvPool {
    slots: Vec<Slot>,
    source: Arc<dyn EpisodeSource>,
    seed: u64,
    total_envs: usize,
    sensor: Box<dyn Sensor>,
    handles: HashMap<usize, (Arc<Scene>, SceneHandle)>,
    frames: Vec<Frame>,
    depth_scale: f32,
}

impl std::fmt::Debug for EnvPool {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EnvPool")
            .field("num_envs", &self.slots.len())
            .finish_non_exhaustive()
    }
}

fn request(index: usize, total: usize, count: u64) -> EpisodeRequest {
    EpisodeRequest {
        env_index: index,
        num_envs: total,
        episode_count: count,
    }
}

impl EnvPool {
    /// `num_envs` environments with global indices `first_index..` out of `total_envs` (DD-PPO
    /// ranks take disjoint index ranges), each at its first episode, rendered.
    pub fn new(
        cfg: &TaskConfig,
        num_envs: usize,
        source: Arc<dyn EpisodeSource>,
        seed: u64,
        first_index: usize,
        total_envs: usize,
        sensor: Box<dyn Sensor>,
    ) -> Result<Self> {
        let states = vec![
            EnvState {
                episode_count: 0,
                actions: Vec::new(),
                ret: 0.0,
            };
            num_envs
        ];
        Self::restore(cfg, &states, source, seed, first_index, total_envs, sensor)
    }

    /// Environments at the given states: each one's episode `episode_count` replayed through
    /// `actions`.
    pub fn restore(
        cfg: &TaskConfig,
        states: &[EnvState],
        source: Arc<dyn EpisodeSource>,
        seed: u64,
        first_index: usize,
        total_envs: usize,
        sensor: Box<dyn Sensor>,
    ) -> Result<Self> {
        let slots = states
            .par_iter()
            .enumerate()
            .map(|(i, st)| -> Result<Slot> {
                let index = first_index + i;
                let mut rng = episode_rng(seed, index, st.episode_count);
                let ep = source.episode(&request(index, total_envs, st.episode_count), &mut rng)?;
                let mut env = Env::new(cfg.clone(), ep.scene, ep.spec)?;
                for (k, a) in st.actions.iter().enumerate() {
                    let out = env.step(*a)?;
                    if out.done {
                        return Err(Error::Resume(format!(
                            "environment {i}: replayed episode ended at step {} of {}",
                            k + 1,
                            st.actions.len()
                        )));
                    }
                }
                Ok(Slot {
                    env,
                    index,
                    episode_count: st.episode_count,
                    actions: st.actions.clone(),
                    ret: st.ret,
                    finished: None,
                    active: true,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let frames = vec![Frame::new(sensor.camera()); slots.len()];
        let depth_scale = 1.0 / sensor.camera().max_depth_m;
        let mut pool = Self {
            slots,
            source,
            seed,
            total_envs,
            sensor,
            handles: HashMap::new(),
            frames,
            depth_scale,
        };
        pool.render()?;
        Ok(pool)
    }

    pub fn num_envs(&self) -> usize {
        self.slots.len()
    }

    /// The state [`EnvPool::restore`] takes.
    pub fn states(&self) -> Vec<EnvState> {
        self.slots
            .iter()
            .map(|s| EnvState {
                episode_count: s.episode_count,
                actions: s.actions.clone(),
                ret: s.ret,
            })
            .collect()
    }

    /// Stops stepping environment `i` (evaluation: it has run its share of episodes).
    pub fn deactivate(&mut self, i: usize) {
        self.slots[i].active = false;
    }

    pub fn is_active(&self, i: usize) -> bool {
        self.slots[i].active
    }

    /// Steps every active environment (resetting those whose episode ends), writes rewards and
    /// masks (1 − done; inactive environments get reward 0, mask 1), and renders the new views.
    pub fn step(
        &mut self,
        actions: &[[f32; 2]],
        rewards: &mut [f32],
        masks: &mut [f32],
    ) -> Result<StepTiming> {
        let t0 = Instant::now();
        let source = &*self.source;
        let (seed, total) = (self.seed, self.total_envs);
        self.slots
            .par_iter_mut()
            .zip(actions.par_iter())
            .zip(rewards.par_iter_mut().zip(masks.par_iter_mut()))
            .try_for_each(|((slot, a), (r, m))| -> Result<()> {
                slot.finished = None;
                if !slot.active {
                    *r = 0.0;
                    *m = 1.0;
                    return Ok(());
                }
                let out = slot.env.step(*a)?;
                *r = out.reward;
                slot.ret += out.reward;
                slot.actions.push(*a);
                *m = if out.done { 0.0 } else { 1.0 };
                if out.done {
                    slot.finished = Some(Finished {
                        metrics: slot.env.metrics(),
                        ret: slot.ret,
                    });
                    slot.episode_count += 1;
                    slot.actions.clear();
                    slot.ret = 0.0;
                    let mut rng = episode_rng(seed, slot.index, slot.episode_count);
                    let ep = source
                        .episode(&request(slot.index, total, slot.episode_count), &mut rng)?;
                    slot.env.reset_to(ep.scene, ep.spec)?;
                }
                Ok(())
            })?;
        let t1 = Instant::now();
        self.render()?;
        Ok(StepTiming {
            env_s: (t1 - t0).as_secs_f64(),
            render_s: t1.elapsed().as_secs_f64(),
        })
    }

    fn render(&mut self) -> Result<()> {
        for slot in &self.slots {
            let scene = slot.env.scene();
            let key = Arc::as_ptr(scene) as usize;
            if !self.handles.contains_key(&key) {
                let h = self
                    .sensor
                    .add_scene(&scene.mesh)
                    .map_err(|e| Error::Render(e.to_string()))?;
                self.handles.insert(key, (scene.clone(), h));
            }
        }
        let views: Vec<View<'_>> = self
            .slots
            .iter()
            .map(|s| View {
                scene: self.handles[&(Arc::as_ptr(s.env.scene()) as usize)].1,
                agent: s.env.pose(),
                people: s.env.people(),
            })
            .collect();
        self.sensor
            .render(&views, &mut self.frames)
            .map_err(|e| Error::Render(e.to_string()))?;
        Ok(())
    }

    /// Episodes that ended in the last step: `(env, result)`.
    pub fn finished(&self) -> impl Iterator<Item = (usize, &Finished)> + '_ {
        self.slots
            .iter()
            .enumerate()
            .filter_map(|(i, s)| s.finished.as_ref().map(|f| (i, f)))
    }

    /// Writes the current observations into `out` (one slice per buffer name, N × len each, in
    /// `names` order): images channels-last in [0, 1], goal `(rho, cos, sin)`, previous action.
    pub fn write_obs(&self, names: &[&str], out: &mut [&mut [f32]]) {
        let n = self.slots.len();
        for (name, buf) in names.iter().zip(out.iter_mut()) {
            let w = buf.len() / n;
            let frames = &self.frames;
            let slots = &self.slots;
            let scale = self.depth_scale;
            buf.par_chunks_mut(w)
                .enumerate()
                .for_each(|(i, dst)| match *name {
                    OBS_RGB => {
                        for (d, s) in dst.iter_mut().zip(&frames[i].rgb) {
                            *d = f32::from(*s) * (1.0 / 255.0);
                        }
                    }
                    OBS_DEPTH => {
                        for (d, s) in dst.iter_mut().zip(&frames[i].depth_m) {
                            *d = (s * scale).clamp(0.0, 1.0);
                        }
                    }
                    OBS_GOAL => dst.copy_from_slice(&slots[i].env.observation().goal_input),
                    OBS_PREV_ACTION => dst.copy_from_slice(&slots[i].env.observation().prev_action),
                    AUX_RISK => dst[0] = slots[i].env.observation().proximity.risk,
                    AUX_COMPASS => {
                        let c = &slots[i].env.observation().proximity.compass;
                        let k = dst.len().min(c.len());
                        dst[..k].copy_from_slice(&c[..k]);
                        dst[k..].fill(0.0);
                    }
                    _ => dst.fill(0.0),
                });
        }
    }
}

/// Whether `path` looks like a dataset root holding `split`.
pub fn has_split(root: &Path, split: &str) -> bool {
    episodes::split_file_path(&resolve_data_path(root), split).is_file()
}
