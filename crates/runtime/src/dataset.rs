//! Episodes of a dataset split with their scenes, validated against the task, and the two
//! ways environments draw from them: sampled (training) and in split order (evaluation).

use std::collections::{BTreeSet, HashMap, HashSet};
use std::path::Path;
use std::sync::Arc;

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use scene::{Scene, SceneConfig};
use task::{EpisodeRequest, EpisodeSource, EpisodeSpec, SceneEpisode, TaskConfig};

use crate::config::{CurriculumStage, DatasetSource, PeopleMode, resolve_data_path};
use crate::{DatasetProblem, Result, RuntimeError};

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
    /// Where each episode's people come from (the config's `people`).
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
    fn episode(&self, mut spec: EpisodeSpec, rng: &mut ChaCha8Rng) -> task::Result<SceneEpisode> {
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
                    .map_err(|source| task::TaskError::People {
                        episode_id: spec.episode_id.clone(),
                        source,
                    })?;
        }
        Ok(SceneEpisode { scene, spec })
    }
}

/// Loads the scenes `ids` name (habitat's rule, [`episodes::resolve_scene_path`] against
/// `scenes_dir`), in parallel, with every floor's navmesh when `all_floors`; keyed by id. A
/// scene that does not load is an error naming its file.
pub fn load_scenes<'a>(
    scenes_dir: &Path,
    ids: impl IntoIterator<Item = &'a str>,
    all_floors: bool,
) -> Result<HashMap<String, Arc<Scene>>> {
    let ids: BTreeSet<&str> = ids.into_iter().collect();
    let mut scene_cfg = SceneConfig::default();
    scene_cfg.navmesh.all_floors = all_floors;
    ids.into_par_iter()
        .map(|id| {
            let path = episodes::resolve_scene_path(scenes_dir, id);
            Scene::load(&path, &scene_cfg)
                .map(|s| (id.to_string(), Arc::new(s)))
                .map_err(|source| RuntimeError::Scene { path, source })
        })
        .collect()
}

/// Loads `split` of the dataset: episodes (filtered by `max_geodesic_m`, limited to
/// `max_scenes`), their scenes (in parallel), each episode validated against its scene.
pub fn load_dataset(cfg: &DatasetSource, split: &str, task: &TaskConfig) -> Result<Dataset> {
    let root = resolve_data_path(&cfg.root);
    let bad = |problem: DatasetProblem| RuntimeError::Dataset {
        root: root.clone(),
        split: split.to_string(),
        problem,
    };
    let raw = episodes::load_split(&root, split).map_err(|e| bad(DatasetProblem::Split(e)))?;
    let scenes_dir = if cfg.scenes_dir.as_os_str().is_empty() {
        root.clone()
    } else {
        resolve_data_path(&cfg.scenes_dir)
    };
    let Selected {
        specs,
        mut rejections,
        unstored,
    } = select_episodes(&raw, cfg).map_err(bad)?;
    let used: BTreeSet<&str> = specs.iter().map(|s| s.scene_id.as_str()).collect();
    let scenes = load_scenes(&scenes_dir, used, cfg.all_floors)?;
    let total = specs.len() + rejections.len();
    let mut episodes = validate_episodes(specs, &scenes, task, &mut rejections);
    if episodes.is_empty() {
        return Err(bad(DatasetProblem::AllRejected {
            total,
            first: rejections.first().cloned(),
        }));
    }
    if cfg.people == PeopleMode::None {
        for e in &mut episodes {
            e.people.clear();
        }
    }
    // a task that resamples people at every reset (the `reference` preset, as the authors'
    // `SocialNavigationTask.reset`) turns stored people into resampled ones; `none` stays none
    let people = match cfg.people {
        PeopleMode::Stored | PeopleMode::RequireStored if task.resample_people_at_reset => {
            PeopleMode::Resample
        }
        other => other,
    };
    let people_at_reset: HashSet<(String, String)> = episodes
        .iter()
        .map(|e| (e.scene_id.clone(), e.episode_id.clone()))
        .filter(|k| unstored.contains(k))
        .collect();
    let people_note = (people == PeopleMode::Stored && !people_at_reset.is_empty()).then(|| {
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
        people,
        spawn: task.spawn,
        people_at_reset,
        people_note,
    })
}

/// The episodes of a split that pass the filters, before their scenes are loaded.
struct Selected {
    specs: Vec<EpisodeSpec>,
    /// Episodes whose format is unusable: id and why.
    rejections: Vec<(String, String)>,
    /// `(scene, episode)` of the kept episodes that store no people.
    unstored: HashSet<(String, String)>,
}

/// The episodes of `raw` in the first `max_scenes` scenes (by id) and within
/// `max_geodesic_m`, as specs; episodes with a format problem are rejected.
fn select_episodes(
    raw: &[episodes::Episode],
    cfg: &DatasetSource,
) -> std::result::Result<Selected, DatasetProblem> {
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
    for e in raw {
        if !keep.contains(e.scene_id.as_str()) {
            continue;
        }
        if cfg.max_geodesic_m > 0.0 && e.geodesic_distance_m() > cfg.max_geodesic_m {
            continue;
        }
        if !e.stores_people() {
            if cfg.people == PeopleMode::RequireStored {
                return Err(DatasetProblem::PeopleNotStored {
                    episode_id: e.episode_id.clone(),
                    scene_id: e.scene_id.clone(),
                });
            }
            unstored.insert((e.scene_id.clone(), e.episode_id.clone()));
        }
        if let Some(why) = e.format_problem() {
            rejections.push((e.episode_id.clone(), why));
            continue;
        }
        let goal = e
            .goal_position()
            .ok_or_else(|| DatasetProblem::NoGoal(e.episode_id.clone()))?;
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
        return Err(DatasetProblem::NoneLeft {
            max_geodesic_m: cfg.max_geodesic_m,
            max_scenes: cfg.max_scenes,
        });
    }
    Ok(Selected {
        specs,
        rejections,
        unstored,
    })
}

/// The specs that validate against their scene's navmesh (in parallel, kept in order); the
/// others are appended to `rejections` with why.
fn validate_episodes(
    specs: Vec<EpisodeSpec>,
    scenes: &HashMap<String, Arc<Scene>>,
    task: &TaskConfig,
    rejections: &mut Vec<(String, String)>,
) -> Vec<EpisodeSpec> {
    let checked: Vec<(EpisodeSpec, Option<String>)> = specs
        .into_par_iter()
        .map(|s| {
            let why = task::validate_episode(&scenes[&s.scene_id].navmesh, &s, task)
                .err()
                .map(|e| e.episode_problem().unwrap_or_else(|| e.to_string()));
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
    episodes
}

/// Writes every rejected episode of `data` (split `split`) to stderr, one line each:
/// `rejected episode ID of split SPLIT: REASON`.
pub fn report_rejections(split: &str, data: &Dataset) {
    for (id, why) in &data.rejections {
        eprintln!("rejected episode {id} of split {split}: {why}");
    }
}

/// Training source: every request draws an episode uniformly (with replacement) from the
/// request's RNG, so environments do not march through the split in file order. With a
/// staged curriculum ([`DatasetSource::curriculum`]) the draw is from the episodes of the
/// stage the request's `env_steps` fall in; the source itself never changes, so the draw
/// depends on the request alone.
#[derive(Debug, Clone)]
pub struct SampledEpisodes {
    data: Arc<Dataset>,
    /// `(until_steps, indices into data.episodes)` per stage, in order.
    stages: Vec<(u64, Vec<usize>)>,
}

impl SampledEpisodes {
    /// Draws from all of `data`'s episodes.
    pub fn new(data: Arc<Dataset>) -> Self {
        Self {
            data,
            stages: Vec::new(),
        }
    }

    /// Draws from `data` under the staged `curriculum`; a stage no episode of `data` fits is
    /// an error naming it.
    pub fn staged(data: Arc<Dataset>, curriculum: &[CurriculumStage]) -> Result<Self> {
        let stages = curriculum
            .iter()
            .enumerate()
            .map(|(k, st)| {
                let within: Vec<usize> = (0..data.episodes.len())
                    .filter(|&i| data.episodes[i].geodesic_distance_m <= st.max_geodesic_m)
                    .collect();
                if within.is_empty() {
                    return Err(RuntimeError::Config(format!(
                        "dataset.curriculum: stage {k} (max_geodesic_m {}) keeps none of the \
                         split's {} episodes",
                        st.max_geodesic_m,
                        data.episodes.len()
                    )));
                }
                Ok((st.until_steps, within))
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self { data, stages })
    }

    /// Episodes each stage draws from, `(until_steps, count)`, in order (empty without a
    /// curriculum; after the last stage every episode of the dataset).
    pub fn stage_sizes(&self) -> Vec<(u64, usize)> {
        self.stages.iter().map(|(u, v)| (*u, v.len())).collect()
    }
}

impl EpisodeSource for SampledEpisodes {
    fn episode(&self, req: &EpisodeRequest, rng: &mut ChaCha8Rng) -> task::Result<SceneEpisode> {
        let stage = self.stages.iter().find(|(until, _)| req.env_steps < *until);
        let index = match stage {
            Some((_, within)) => within[rng.random_range(0..within.len())],
            None => rng.random_range(0..self.data.episodes.len()),
        };
        let spec = self.data.episodes[index].clone();
        self.data.episode(spec, rng)
    }
}

/// Evaluation source: environment `i` of `n` runs episodes `i, i + n, …` in split order.
#[derive(Debug, Clone)]
pub struct OrderedEpisodes(pub Arc<Dataset>);

impl EpisodeSource for OrderedEpisodes {
    fn episode(&self, req: &EpisodeRequest, rng: &mut ChaCha8Rng) -> task::Result<SceneEpisode> {
        let k = req.env_index as u64 + req.num_envs as u64 * req.episode_count;
        let spec = self.0.episodes[(k % self.0.episodes.len() as u64) as usize].clone();
        self.0.episode(spec, rng)
    }
}

/// Whether `path` looks like a dataset root holding `split`.
pub fn has_split(root: &Path, split: &str) -> bool {
    episodes::split_file_path(&resolve_data_path(root), split).is_file()
}
