//! Where vectorised environments get their episodes: [`EpisodeSource`], a fixed list and a
//! procedural sampler, plus the per-environment RNG derivation.

use std::collections::HashMap;
use std::sync::Arc;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use scene::Scene;

use crate::episode::{EpisodeSpec, validate_episode};
use crate::procedural::{ProceduralConfig, sample_episode};
use crate::{Result, TaskConfig, TaskError};

/// An episode ready to run: its scene and its spec.
#[derive(Debug, Clone)]
pub struct SceneEpisode {
    /// The scene (shared between environments).
    pub scene: Arc<Scene>,
    /// The episode.
    pub spec: EpisodeSpec,
}

/// Which episode an environment asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EpisodeRequest {
    /// Index of the environment in its vector.
    pub env_index: usize,
    /// Number of environments in the vector.
    pub num_envs: usize,
    /// Episodes this environment has finished so far (0 for its first episode).
    pub episode_count: u64,
    /// The run's environment steps when the episode is drawn: this environment's steps so far
    /// times `num_envs` (every environment of a vector steps together), what a curriculum
    /// keyed on training progress reads (`runtime::SampledEpisodes`).
    pub env_steps: u64,
}

/// Yields episodes deterministically from the request and an RNG seeded from
/// `(seed, env_index, episode_count)` (see [`episode_rng`]); shared by all environment
/// threads, so it must not keep mutable state.
pub trait EpisodeSource: Send + Sync {
    /// The episode for `req`.
    fn episode(&self, req: &EpisodeRequest, rng: &mut ChaCha8Rng) -> Result<SceneEpisode>;
}

/// SplitMix64 finaliser: a bijective 64-bit mix.
fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The RNG of environment `env_index`'s episode number `episode_count` in a run seeded with
/// `seed`: independent of thread count and of the other environments.
pub fn episode_rng(seed: u64, env_index: usize, episode_count: u64) -> ChaCha8Rng {
    let s = splitmix64(splitmix64(splitmix64(seed) ^ env_index as u64) ^ episode_count);
    ChaCha8Rng::seed_from_u64(s)
}

/// A fixed list of validated episodes over a set of scenes. Environment `i` of `n` runs
/// episodes `i, i + n, i + 2n, …` (wrapping), so `n` environments cover the list once in
/// `ceil(len / n)` episodes each.
#[derive(Debug, Clone)]
pub struct EpisodeList {
    scenes: HashMap<String, Arc<Scene>>,
    episodes: Vec<EpisodeSpec>,
}

impl EpisodeList {
    /// Validates every episode against its scene (by `scene_id`); the first bad episode is
    /// reported by id.
    pub fn new(
        scenes: impl IntoIterator<Item = (String, Arc<Scene>)>,
        episodes: Vec<EpisodeSpec>,
        cfg: &TaskConfig,
    ) -> Result<Self> {
        let scenes: HashMap<_, _> = scenes.into_iter().collect();
        if episodes.is_empty() {
            return Err(TaskError::Source("episode list is empty".into()));
        }
        for e in &episodes {
            let scene = scenes
                .get(&e.scene_id)
                .ok_or_else(|| TaskError::BadEpisode {
                    episode_id: e.episode_id.clone(),
                    reason: format!("scene {:?} is not loaded", e.scene_id),
                })?;
            validate_episode(&scene.navmesh, e, cfg)?;
        }
        Ok(Self { scenes, episodes })
    }

    /// Number of episodes.
    pub fn len(&self) -> usize {
        self.episodes.len()
    }

    /// Whether the list is empty (never, once built).
    pub fn is_empty(&self) -> bool {
        self.episodes.is_empty()
    }

    /// The episodes.
    pub fn episodes(&self) -> &[EpisodeSpec] {
        &self.episodes
    }

    /// The scene of `scene_id`.
    pub fn scene(&self, scene_id: &str) -> Option<&Arc<Scene>> {
        self.scenes.get(scene_id)
    }

    /// Index of the episode served for `req`.
    pub fn index_of(&self, req: &EpisodeRequest) -> usize {
        let k = req.env_index as u64 + req.num_envs as u64 * req.episode_count;
        (k % self.episodes.len() as u64) as usize
    }
}

impl EpisodeSource for EpisodeList {
    fn episode(&self, req: &EpisodeRequest, _rng: &mut ChaCha8Rng) -> Result<SceneEpisode> {
        let spec = self.episodes[self.index_of(req)].clone();
        let scene = self.scenes[&spec.scene_id].clone();
        Ok(SceneEpisode { scene, spec })
    }
}

/// Samples fresh episodes (with people) over a set of scenes for every request: training
/// without a dataset. The scene is drawn uniformly from the request's RNG.
#[derive(Debug, Clone)]
pub struct ProceduralSource {
    scenes: Vec<Arc<Scene>>,
    cfg: ProceduralConfig,
}

impl ProceduralSource {
    /// A sampler over `scenes` (at least one).
    pub fn new(scenes: Vec<Arc<Scene>>, cfg: ProceduralConfig) -> Result<Self> {
        if scenes.is_empty() {
            return Err(TaskError::Source("procedural source needs a scene".into()));
        }
        Ok(Self { scenes, cfg })
    }
}

impl EpisodeSource for ProceduralSource {
    fn episode(&self, req: &EpisodeRequest, rng: &mut ChaCha8Rng) -> Result<SceneEpisode> {
        use rand::Rng;
        let scene = self.scenes[rng.random_range(0..self.scenes.len())].clone();
        let id = format!("env{}-ep{}", req.env_index, req.episode_count);
        let spec = sample_episode(&scene, &scene.name, id, &self.cfg, rng)?;
        Ok(SceneEpisode { scene, spec })
    }
}
