//! Whole datasets: which scenes go to which split, parallel generation over scenes with resume,
//! and per-scene reports.
//!
//! Each scene is one job: load (or build and export) the scene, sample its episodes with a seed
//! derived from its id, write `{split}/content/{name}.json.gz` atomically. A scene whose content
//! file already exists and parses is skipped (resume). A scene that fails (too small, unreadable)
//! is reported by name and the others go on.

use std::collections::BTreeSet;
use std::fs;
use std::path::{Path, PathBuf};
use std::time::Instant;

use rayon::prelude::*;
use serde::Deserialize;

use crate::format::{
    Episode, content_file_path, read_episodes_file, split_file_path, write_episodes_file,
    write_split_file,
};
use crate::generate::{GeneratorConfig, generate_scene_episodes, scene_seed};
use crate::{Error, Result};

/// A dataset split.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Split {
    /// Training scenes (HM3D 0–799).
    Train,
    /// Validation scenes (HM3D 800–829).
    Val,
    /// Test scenes (HM3D 830–899).
    Test,
}

impl Split {
    /// All splits in order.
    pub const ALL: [Split; 3] = [Split::Train, Split::Val, Split::Test];

    /// Folder / file name of the split (`train`, `val`, `test`).
    pub fn as_str(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::Test => "test",
        }
    }

    /// The split of an HM3D scene number under the paper's ranges: 0–799 train, 800–829 val,
    /// 830–899 test; `None` beyond.
    pub fn of_hm3d_number(n: u32) -> Option<Split> {
        match n {
            0..=799 => Some(Split::Train),
            800..=829 => Some(Split::Val),
            830..=899 => Some(Split::Test),
            _ => None,
        }
    }
}

impl std::fmt::Display for Split {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The paper's HM3D-S split lists (`hm3d_s_splits.json`): val and test scene folder names;
/// every other scene numbered 0–799 is train.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SplitList {
    /// Val scene folders, e.g. `00800-TEEsavR23oF`.
    pub val: BTreeSet<String>,
    /// Test scene folders.
    pub test: BTreeSet<String>,
}

impl SplitList {
    /// Reads a split list file (`{"val": [...], "test": [...]}`; other keys ignored).
    pub fn load(path: &Path) -> Result<Self> {
        #[derive(Deserialize)]
        struct Raw {
            val: Vec<String>,
            test: Vec<String>,
        }
        let text = fs::read_to_string(path).map_err(|e| Error::Io {
            path: path.to_path_buf(),
            source: e,
        })?;
        let raw: Raw = serde_json::from_str(&text).map_err(|source| Error::SplitList {
            path: path.to_path_buf(),
            source,
        })?;
        let list = Self {
            val: raw.val.into_iter().collect(),
            test: raw.test.into_iter().collect(),
        };
        if let Some(both) = list.val.intersection(&list.test).next() {
            return Err(Error::SceneInTwoSplits {
                path: path.to_path_buf(),
                scene: both.clone(),
            });
        }
        Ok(list)
    }

    /// The split of a scene folder `NNNNN-id`: the lists first, then the number ranges
    /// (val/test by number only when the lists are empty); `None` outside every split.
    pub fn split_of(&self, folder: &str) -> Option<Split> {
        if self.val.contains(folder) {
            return Some(Split::Val);
        }
        if self.test.contains(folder) {
            return Some(Split::Test);
        }
        let n: u32 = folder.split('-').next()?.parse().ok()?;
        match Split::of_hm3d_number(n)? {
            Split::Train => Some(Split::Train),
            s if self.val.is_empty() && self.test.is_empty() => Some(s),
            _ => None,
        }
    }
}

/// Where a job's scene comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum SceneSource {
    /// A mesh file (HM3D `.basis.glb` / `.glb`, any format `scene::Scene::load` reads).
    File(PathBuf),
    /// A procedural house: generated with this seed, exported as GLB to
    /// `resolve_scene_path(out, scene_id)`, then loaded back from that file, so training and
    /// evaluation see exactly the navmesh the episodes were sampled on.
    Procedural {
        /// House seed.
        seed: u64,
    },
}

/// One scene to generate.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneJob {
    /// Split the scene belongs to.
    pub split: Split,
    /// Content file stem (`00000-kfPV7w3FaU5`, `house_0007`).
    pub name: String,
    /// `scene_id` written in the episodes (relative to the scenes dir).
    pub scene_id: String,
    /// The mesh.
    pub source: SceneSource,
    /// Episodes to sample.
    pub episodes: usize,
}

/// Episodes per scene for each split (paper: 10 000 / 15 / 7).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeCounts {
    /// Per train scene.
    pub train: usize,
    /// Per val scene.
    pub val: usize,
    /// Per test scene.
    pub test: usize,
}

impl Default for EpisodeCounts {
    fn default() -> Self {
        Self {
            train: 10_000,
            val: 15,
            test: 7,
        }
    }
}

impl EpisodeCounts {
    /// Count for a split.
    pub fn of(&self, split: Split) -> usize {
        match split {
            Split::Train => self.train,
            Split::Val => self.val,
            Split::Test => self.test,
        }
    }
}

/// A scene folder of the HM3D download that was not turned into a job, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct SkippedScene {
    /// The folder.
    pub path: PathBuf,
    /// Why (outside every split, no mesh file).
    pub reason: String,
}

/// Salt that makes a house's geometry seed differ from its episode seed (`"house"` in ASCII).
const HOUSE_SEED_SALT: u64 = 0x0068_6f75_7365;

/// Jobs for a procedural dataset: `houses.train` + `houses.val` + `houses.test` houses numbered
/// `house_0000`, … across the splits in that order (so val/test houses are unseen in training),
/// scene ids `procedural/house_NNNN.glb`, house seeds derived from the base seed and the id.
pub fn procedural_jobs(
    houses: &EpisodeCounts,
    counts: &EpisodeCounts,
    base_seed: u64,
) -> Vec<SceneJob> {
    let mut jobs = Vec::new();
    let mut index = 0usize;
    for split in Split::ALL {
        for _ in 0..houses.of(split) {
            let name = format!("house_{index:04}");
            let scene_id = format!("procedural/{name}.glb");
            jobs.push(SceneJob {
                split,
                name,
                source: SceneSource::Procedural {
                    seed: scene_seed(base_seed ^ HOUSE_SEED_SALT, &scene_id),
                },
                scene_id,
                episodes: counts.of(split),
            });
            index += 1;
        }
    }
    jobs
}

/// Everything a dataset run needs besides the jobs.
#[derive(Debug, Clone, Default)]
pub struct DatasetConfig {
    /// Episode rules and people spawning.
    pub generator: GeneratorConfig,
    /// Navmesh build settings (agent size, cell size, up axis).
    pub scene: scene::SceneConfig,
    /// Procedural house settings (for `SceneSource::Procedural`).
    pub house: scene::HouseConfig,
    /// Base seed; each scene's seed is `scene_seed(base_seed, scene_id)`.
    pub base_seed: u64,
}

/// What happened to one scene.
#[derive(Debug, Clone, PartialEq)]
pub enum SceneStatus {
    /// Episodes sampled and written.
    Generated,
    /// A finished content file was found and kept (resume).
    Resumed,
    /// The scene was skipped; the message names it and says why.
    Failed(String),
}

/// Distances of one episode, for the summary and the plots.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeStats {
    /// Geodesic start → goal, metres.
    pub geodesic_m: f32,
    /// Euclidean (3-D) start → goal, metres.
    pub euclidean_m: f32,
    /// Geodesic / Euclidean.
    pub ratio: f32,
}

impl EpisodeStats {
    /// Stats of one episode (Euclidean distance in 3-D, as habitat's generator).
    pub fn of(ep: &Episode) -> Self {
        let s = glam::Vec3::from_array(ep.start_position);
        let g = ep.goal_position().unwrap_or(s);
        let euclidean_m = s.distance(g);
        let geodesic_m = ep.info.geodesic_distance;
        Self {
            geodesic_m,
            euclidean_m,
            ratio: geodesic_m / euclidean_m.max(1e-6),
        }
    }
}

/// The outcome of one scene job.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneReport {
    /// The job's split.
    pub split: Split,
    /// The job's content file stem.
    pub name: String,
    /// The job's scene id.
    pub scene_id: String,
    /// The content file (written, kept, or not written on failure).
    pub path: PathBuf,
    /// Generated, resumed or failed.
    pub status: SceneStatus,
    /// Per-episode distances (empty on failure).
    pub stats: Vec<EpisodeStats>,
    /// Wall time spent on the scene, seconds.
    pub elapsed_s: f64,
}

/// Generates every job into `out` in parallel over scenes (on the current rayon pool), calling
/// `on_scene_done` as each scene finishes (for a progress bar). Reports come back in job order.
///
/// A failing scene (bad file, bad geometry, even a panic below) is reported (status `Failed`,
/// naming the scene and the reason) and the rest go on; only a
/// failure to write a split's top-level file is an error of the whole run. Output does not
/// depend on the thread count: each scene draws from its own seed.
pub fn generate_dataset(
    jobs: &[SceneJob],
    out: &Path,
    cfg: &DatasetConfig,
    on_scene_done: &(dyn Fn(&SceneReport) + Sync),
) -> Result<Vec<SceneReport>> {
    let mut names = BTreeSet::new();
    for job in jobs {
        if !names.insert((job.split, job.name.as_str())) {
            return Err(Error::InvalidConfig(format!(
                "two scenes write {}/content/{}.json.gz",
                job.split, job.name
            )));
        }
    }
    let splits: BTreeSet<Split> = jobs.iter().map(|j| j.split).collect();
    for split in splits {
        let top = split_file_path(out, split.as_str());
        if read_episodes_file(&top).is_err() {
            write_split_file(out, split.as_str())?;
        }
    }
    Ok(jobs
        .par_iter()
        .map(|job| {
            let t0 = Instant::now();
            let path = content_file_path(out, job.split.as_str(), &job.name);
            // A panic in a lower layer (Recast, polyanya) on some unforeseen geometry fails
            // this scene only, like an error: the batch goes on. Nothing is shared between
            // jobs but the callback, so unwinding leaves no broken state behind.
            let ran = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                run_job(job, out, &path, cfg)
            }));
            let (status, stats) = match ran {
                Ok(Ok((status, eps))) => (status, eps.iter().map(EpisodeStats::of).collect()),
                Ok(Err(e)) => (
                    SceneStatus::Failed(format!("{}: {e}", job.scene_id)),
                    Vec::new(),
                ),
                Err(panic) => (
                    SceneStatus::Failed(format!(
                        "{}: internal error (panic) while building it: {}",
                        job.scene_id,
                        panic_message(panic.as_ref())
                    )),
                    Vec::new(),
                ),
            };
            let report = SceneReport {
                split: job.split,
                name: job.name.clone(),
                scene_id: job.scene_id.clone(),
                path,
                status,
                stats,
                elapsed_s: t0.elapsed().as_secs_f64(),
            };
            on_scene_done(&report);
            report
        })
        .collect())
}

fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    p.downcast_ref::<&str>()
        .map(|s| (*s).to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "no message".into())
}

/// Loads the job's scene: the file, or the procedural house exported to GLB first (atomically,
/// only when missing) and loaded back from it.
pub fn load_job_scene(job: &SceneJob, out: &Path, cfg: &DatasetConfig) -> Result<scene::Scene> {
    match &job.source {
        SceneSource::File(path) => Ok(scene::Scene::load(path, &cfg.scene)?),
        SceneSource::Procedural { seed } => {
            let glb = crate::format::resolve_scene_path(out, &job.scene_id);
            if !glb.is_file() {
                let house = scene::generate_house(*seed, &cfg.house);
                crate::format::write_atomic(&glb, &scene::glb_bytes(&house.mesh))?;
            }
            Ok(scene::Scene::load(&glb, &cfg.scene)?)
        }
    }
}

fn run_job(
    job: &SceneJob,
    out: &Path,
    path: &Path,
    cfg: &DatasetConfig,
) -> Result<(SceneStatus, Vec<Episode>)> {
    let procedural_glb_ok = match job.source {
        SceneSource::Procedural { .. } => {
            crate::format::resolve_scene_path(out, &job.scene_id).is_file()
        }
        SceneSource::File(_) => true,
    };
    if procedural_glb_ok
        && path.is_file()
        && let Ok(eps) = read_episodes_file(path)
        && eps.len() == job.episodes
        && eps.iter().all(|e| e.scene_id == job.scene_id)
    {
        return Ok((SceneStatus::Resumed, eps));
    }
    let scene = load_job_scene(job, out, cfg)?;
    let eps = generate_scene_episodes(
        &scene.navmesh,
        &job.scene_id,
        job.episodes,
        &cfg.generator,
        scene_seed(cfg.base_seed, &job.scene_id),
    )?;
    write_episodes_file(path, &eps)?;
    Ok((SceneStatus::Generated, eps))
}
