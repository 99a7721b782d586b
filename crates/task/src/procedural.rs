//! Procedural episodes over procedural houses, for tests and benches (the `episodes` crate
//! builds the real HM3D-S datasets). Sampling follows habitat's PointNav generator and
//! pedsim's spawning rules.

use std::sync::Arc;

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use scene::{HouseConfig, Pose, Scene, SceneConfig};

use crate::episode::EpisodeSpec;
use crate::source::episode_rng;
use crate::{Result, TaskError};

/// How procedural episodes are drawn.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct ProceduralConfig {
    /// Houses generated (episodes are spread over them round-robin).
    pub num_scenes: usize,
    /// Scene / navmesh build.
    pub scene: SceneConfig,
    /// Minimum start → goal geodesic, metres (habitat: 1).
    pub min_geodesic_m: f32,
    /// Maximum start → goal geodesic, metres (habitat: 30).
    pub max_geodesic_m: f32,
    /// Geodesic / Euclidean ratio below which a pair is "too easy" (habitat: 1.1).
    pub min_geodesic_ratio: f32,
    /// Probability of keeping a too-easy pair anyway (habitat's retry rule: 0.2).
    pub easy_accept_prob: f32,
    /// Start and goal on the same floor: |Δy| ≤ this, metres (habitat: 0.5).
    pub max_dy_m: f32,
    /// Start's island radius at least this, metres (habitat: 1.5).
    pub min_island_radius_m: f32,
    /// People (set `num_people` to 0 for none).
    pub spawn: pedsim::SpawnConfig,
    /// Start/goal pairs tried per episode before giving up.
    pub max_tries: u32,
}

impl Default for ProceduralConfig {
    fn default() -> Self {
        Self {
            num_scenes: 4,
            scene: SceneConfig::default(),
            min_geodesic_m: 1.0,
            max_geodesic_m: 30.0,
            min_geodesic_ratio: 1.1,
            easy_accept_prob: 0.2,
            max_dy_m: 0.5,
            min_island_radius_m: 1.5,
            spawn: pedsim::SpawnConfig::paper(),
            max_tries: 10_000,
        }
    }
}

/// Generated scenes and episodes.
#[derive(Debug, Clone)]
pub struct ProceduralEpisodes {
    /// The houses, `scenes[k].name == "procedural:SEED"`.
    pub scenes: Vec<Arc<Scene>>,
    /// The episodes; `scene_id` is their scene's name.
    pub episodes: Vec<EpisodeSpec>,
}

impl ProceduralEpisodes {
    /// `(scene_id, scene)` pairs, as [`crate::EpisodeList::new`] takes them.
    pub fn scene_map(&self) -> impl Iterator<Item = (String, Arc<Scene>)> + '_ {
        self.scenes.iter().map(|s| (s.name.clone(), s.clone()))
    }
}

/// Draws one episode in `scene`: start on the largest island (island radius ≥
/// `min_island_radius_m`), goal on the same island with geodesic in `[min, max]`, |Δy| ≤
/// `max_dy_m`, habitat's ratio rule, random start yaw; then people by
/// [`pedsim::spawn_people`].
pub fn sample_episode(
    scene: &Scene,
    scene_id: &str,
    episode_id: String,
    cfg: &ProceduralConfig,
    rng: &mut ChaCha8Rng,
) -> Result<EpisodeSpec> {
    let nav = &scene.navmesh;
    for _ in 0..cfg.max_tries {
        let start = nav.sample_navigable(rng, true);
        if nav.island_radius(start) < cfg.min_island_radius_m {
            continue;
        }
        let goal = nav.sample_navigable(rng, true);
        if (goal.y - start.y).abs() > cfg.max_dy_m {
            continue;
        }
        let g = nav.geodesic_distance(start, goal);
        if !(g.is_finite() && (cfg.min_geodesic_m..=cfg.max_geodesic_m).contains(&g)) {
            continue;
        }
        let e = (goal - start).length();
        if e > 0.0 && g / e < cfg.min_geodesic_ratio && rng.random::<f32>() > cfg.easy_accept_prob {
            continue;
        }
        let yaw = rng.random_range(-std::f32::consts::PI..std::f32::consts::PI);
        let people = pedsim::spawn_people(nav, start, &cfg.spawn, rng)?;
        return Ok(EpisodeSpec {
            episode_id,
            scene_id: scene_id.to_string(),
            start: Pose::new(start, yaw),
            goal,
            geodesic_distance_m: g,
            people,
        });
    }
    Err(TaskError::Source(format!(
        "scene {scene_id}: no start/goal pair found in {} tries",
        cfg.max_tries
    )))
}

/// `n` procedural episodes over `cfg.num_scenes` houses generated from `seed` (scene `k` is
/// house seed `seed + k`); episode `i` lives in scene `i % num_scenes` and is drawn from
/// [`episode_rng`]`(seed, 0, i)`, so the set is the same on any thread count.
pub fn procedural_episodes(
    seed: u64,
    n: usize,
    house: &HouseConfig,
    cfg: &ProceduralConfig,
) -> Result<ProceduralEpisodes> {
    if cfg.num_scenes == 0 {
        return Err(TaskError::Config("num_scenes must be > 0".into()));
    }
    let scenes = (0..cfg.num_scenes as u64)
        .into_par_iter()
        .map(|k| Scene::procedural(seed.wrapping_add(k), house, &cfg.scene).map(Arc::new))
        .collect::<std::result::Result<Vec<_>, _>>()?;
    let episodes = (0..n)
        .into_par_iter()
        .map(|i| {
            let scene = &scenes[i % scenes.len()];
            let mut rng = episode_rng(seed, 0, i as u64);
            sample_episode(scene, &scene.name, format!("{i}"), cfg, &mut rng)
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(ProceduralEpisodes { scenes, episodes })
}
