//! HM3D-S episode datasets: habitat PointNav-v1 `json.gz` reading/writing and the episode
//! generator (SPEC §9).
//!
//! - [`format`](mod@format): the habitat JSON types ([`Episode`]), deterministic gzip files, split layout
//!   (`{split}/{split}.json.gz` + `{split}/content/{scene}.json.gz`), [`load_split`] and
//!   [`resolve_scene_path`].
//! - [`generate`]: habitat's PointNav sampling rules on a `scene::NavMesh`, people from `pedsim`,
//!   one RNG per scene seeded from its id ([`scene_seed`]), and [`check_episode`].
//! - [`discover`]: the scenes of a scenes folder in any layout (HM3D, MP3D, flat: Gibson, the
//!   habitat test scenes) and their splits ([`discover_scenes`]).
//! - [`dataset`]: split lists, procedural-house jobs, parallel resumable generation over scenes
//!   ([`generate_dataset`]).
//!
//! Must not know: the task (`task::EpisodeSpec` is mapped by its users from [`Episode`]'s
//! accessors), rendering, learning, or the command line.

pub mod dataset;
pub mod discover;
pub mod error;
pub mod format;
pub mod generate;

pub use dataset::{
    DatasetConfig, EpisodeCounts, EpisodeStats, SceneJob, SceneReport, SceneSource, SceneStatus,
    SkippedScene, Split, SplitList, generate_dataset, load_job_scene, procedural_jobs,
};
pub use discover::{FoundScenes, SceneLayout, discover_scenes};
pub(crate) use error::Error;
pub use error::{EpisodesError, Result};
pub use format::{
    Episode, EpisodeInfo, GOAL_RADIUS_M, Goal, PersonJson, ShortestPathPoint, content_file_path,
    load_split, read_episodes_file, resolve_scene_path, split_file_path, write_episodes_file,
    write_split_file,
};
pub use generate::{
    EpisodeRules, GeneratorConfig, RuleViolation, check_episode, generate_scene_episodes,
    ratio_sample_rate, scene_seed,
};
