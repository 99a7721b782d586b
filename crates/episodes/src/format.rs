//! Habitat PointNav-v1 episode files (`json.gz`), read and written byte-stably.
//!
//! Layout of one split (habitat's `PointNavDatasetV1` with per-scene content files):
//! `{root}/{split}/{split}.json.gz` holding `{"episodes": []}` plus
//! `{root}/{split}/content/{scene}.json.gz` holding that scene's episodes.
//!
//! The serde types mirror habitat's JSON field by field, in habitat's key order, so a file we
//! write loads in habitat-lab unchanged (every key is one `NavigationEpisode(**episode)` and
//! `NavigationGoal(**goal)` accept) and a habitat file reads here. Output is deterministic:
//! fixed key order, shortest round-trip float formatting (ryu), gzip with a zero mtime and
//! a fixed OS byte, so the same episodes always give the same bytes.

use std::fs;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use glam::Vec3;
use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// Goal radius habitat's generator writes (`shortest_path_success_distance`), metres.
pub const GOAL_RADIUS_M: f32 = 0.2;

/// One person of an episode (**+** over habitat: stored in `info.people`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PersonJson {
    /// Start point `[x, y, z]`, world metres (on the navmesh).
    pub start: [f32; 3],
    /// End point `[x, y, z]`; the person walks start → end → start … in a loop.
    pub end: [f32; 3],
    /// Walking speed, m/s.
    pub speed: f32,
}

/// `info` of an episode: habitat's geodesic distance plus our people.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(from = "InfoJson", into = "InfoJson")]
pub struct EpisodeInfo {
    /// Geodesic start → goal distance, metres.
    pub geodesic_distance: f32,
    /// People of the episode; empty when the file stores none (see `people_stored`).
    pub people: Vec<PersonJson>,
    /// The file has `info.people` (our generator always writes it, `[]` for an episode
    /// without people). Habitat's own files and the authors' HM3D-S episodes have none: their
    /// people are spawned at every reset, and readers must not take that for "nobody".
    /// Written back only when true, so such a file round-trips unchanged.
    pub people_stored: bool,
}

/// `info` as the JSON holds it: `people` may be absent.
#[derive(Serialize, Deserialize)]
struct InfoJson {
    geodesic_distance: f32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    people: Option<Vec<PersonJson>>,
}

impl From<InfoJson> for EpisodeInfo {
    fn from(j: InfoJson) -> Self {
        Self {
            geodesic_distance: j.geodesic_distance,
            people_stored: j.people.is_some(),
            people: j.people.unwrap_or_default(),
        }
    }
}

impl From<EpisodeInfo> for InfoJson {
    fn from(i: EpisodeInfo) -> Self {
        Self {
            geodesic_distance: i.geodesic_distance,
            people: (i.people_stored || !i.people.is_empty()).then_some(i.people),
        }
    }
}

/// One goal (`NavigationGoal`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Goal {
    /// Goal position `[x, y, z]`.
    pub position: [f32; 3],
    /// Success radius, metres (habitat writes 0.2; may be null in other datasets).
    pub radius: Option<f32>,
}

/// One point of a habitat shortest path (`ShortestPathPoint`); kept only so that files carrying
/// them round-trip. Our generator writes `shortest_paths: null`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShortestPathPoint {
    /// Agent position.
    pub position: [f32; 3],
    /// Agent rotation `[x, y, z, w]`.
    pub rotation: [f32; 4],
    /// Discrete action index, if any.
    pub action: Option<i64>,
}

/// One PointNav episode exactly as habitat's JSON holds it (`NavigationEpisode`).
///
/// Key order is habitat's generator's. `start_room` and `shortest_paths` are written as `null`
/// by our generator; readers accept the `[[]]` of the HM3D-S files.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Episode {
    /// Episode id, a string (habitat: the episode's index in its scene).
    pub episode_id: String,
    /// Scene path relative to habitat's `scenes_dir` (see [`crate::resolve_scene_path`]).
    pub scene_id: String,
    /// Agent start `[x, y, z]`, +Y up.
    pub start_position: [f32; 3],
    /// Agent start rotation `[x, y, z, w]`, a yaw about +Y.
    pub start_rotation: [f32; 4],
    /// Geodesic distance and people.
    pub info: EpisodeInfo,
    /// Goals; PointNav has exactly one.
    pub goals: Vec<Goal>,
    /// Room id; always null here.
    #[serde(default)]
    pub start_room: Option<String>,
    /// Shortest paths; null from our generator, `[[]]` in HM3D-S.
    #[serde(default)]
    pub shortest_paths: Option<Vec<Vec<ShortestPathPoint>>>,
}

impl Episode {
    /// An episode in habitat's form from typed values (yaw → quaternion via `scene::Pose`).
    pub fn new(
        episode_id: String,
        scene_id: String,
        start: scene::Pose,
        goal: Vec3,
        geodesic_distance_m: f32,
        people: &[pedsim::PersonSpec],
    ) -> Self {
        Self {
            episode_id,
            scene_id,
            start_position: start.position.to_array(),
            start_rotation: start.rotation_xyzw(),
            info: EpisodeInfo {
                geodesic_distance: geodesic_distance_m,
                people: people
                    .iter()
                    .map(|p| PersonJson {
                        start: p.start.to_array(),
                        end: p.end.to_array(),
                        speed: p.speed_mps,
                    })
                    .collect(),
                people_stored: true,
            },
            goals: vec![Goal {
                position: goal.to_array(),
                radius: Some(GOAL_RADIUS_M),
            }],
            start_room: None,
            shortest_paths: None,
        }
    }

    /// Agent start pose (yaw recovered from `start_rotation`).
    pub fn start_pose(&self) -> scene::Pose {
        scene::Pose::new(
            Vec3::from_array(self.start_position),
            scene::Pose::yaw_from_xyzw(self.start_rotation),
        )
    }

    /// Position of the first goal (PointNav has one); `None` for an episode without goals.
    pub fn goal_position(&self) -> Option<Vec3> {
        self.goals.first().map(|g| Vec3::from_array(g.position))
    }

    /// Geodesic start → goal distance, metres.
    pub fn geodesic_distance_m(&self) -> f32 {
        self.info.geodesic_distance
    }

    /// Does the episode store its people (`info.people` present, possibly empty)? Habitat's
    /// own files and the authors' HM3D-S ones do not.
    pub fn stores_people(&self) -> bool {
        self.info.people_stored
    }

    /// The stored people as pedsim's spawn records (empty for habitat's own files).
    pub fn people_specs(&self) -> Vec<pedsim::PersonSpec> {
        self.info
            .people
            .iter()
            .map(|p| pedsim::PersonSpec {
                start: Vec3::from_array(p.start),
                end: Vec3::from_array(p.end),
                speed_mps: p.speed,
            })
            .collect()
    }

    /// Why the episode's numbers are unusable, if they are: a non-finite number, a
    /// `start_rotation` that is not a unit quaternion (`[0, 0, 0, 0]` has no yaw), or a person
    /// whose speed is not positive. Names the field; readers list the episode with the reason
    /// rather than guess a value.
    pub fn format_problem(&self) -> Option<String> {
        if let Some(field) = self.first_non_finite() {
            return Some(format!("{field} holds a non-finite number"));
        }
        let q = self.start_rotation;
        let norm = q.iter().map(|x| x * x).sum::<f32>().sqrt();
        if (norm - 1.0).abs() > 1e-3 {
            return Some(format!(
                "start_rotation {q:?} is not a unit quaternion (norm {norm})"
            ));
        }
        for (i, p) in self.info.people.iter().enumerate() {
            if p.speed <= 0.0 {
                return Some(format!(
                    "info.people[{i}].speed {} m/s is not positive",
                    p.speed
                ));
            }
        }
        None
    }

    /// The first non-finite number of the episode, named by field, if any.
    fn first_non_finite(&self) -> Option<&'static str> {
        let fin = |v: &[f32]| v.iter().all(|x| x.is_finite());
        if !fin(&self.start_position) {
            return Some("start_position");
        }
        if !fin(&self.start_rotation) {
            return Some("start_rotation");
        }
        if !self.info.geodesic_distance.is_finite() {
            return Some("info.geodesic_distance");
        }
        for p in &self.info.people {
            if !fin(&p.start) || !fin(&p.end) || !p.speed.is_finite() {
                return Some("info.people");
            }
        }
        for g in &self.goals {
            if !fin(&g.position) || g.radius.is_some_and(|r| !r.is_finite()) {
                return Some("goals");
            }
        }
        None
    }
}

/// The top-level object of a habitat episode file.
#[derive(Serialize, Deserialize)]
struct EpisodesFile<E> {
    episodes: E,
}

/// Path of a split's top-level file: `{root}/{split}/{split}.json.gz`.
pub fn split_file_path(root: &Path, split: &str) -> PathBuf {
    root.join(split).join(format!("{split}.json.gz"))
}

/// Path of a split's content folder: `{root}/{split}/content`.
pub fn content_dir(root: &Path, split: &str) -> PathBuf {
    root.join(split).join("content")
}

/// Path of one scene's content file: `{root}/{split}/content/{scene}.json.gz`.
pub fn content_file_path(root: &Path, split: &str, scene: &str) -> PathBuf {
    content_dir(root, split).join(format!("{scene}.json.gz"))
}

/// Serialises episodes to habitat's JSON (compact, fixed key order), not yet compressed.
pub fn to_json(episodes: &[Episode]) -> Result<Vec<u8>> {
    for e in episodes {
        if let Some(field) = e.first_non_finite() {
            return Err(Error::NonFinite {
                episode_id: e.episode_id.clone(),
                field,
            });
        }
    }
    serde_json::to_vec(&EpisodesFile { episodes }).map_err(|source| Error::Json {
        path: PathBuf::from("<memory>"),
        source,
    })
}

/// Gzips bytes deterministically (mtime 0, no file name, fixed OS byte, level 6).
pub fn gzip_bytes(data: &[u8]) -> Vec<u8> {
    let mut enc = flate2::GzBuilder::new()
        .mtime(0)
        .operating_system(255)
        .write(
            Vec::with_capacity(data.len() / 4 + 64),
            flate2::Compression::new(6),
        );
    // writing into a Vec cannot fail
    enc.write_all(data).expect("gzip into memory");
    enc.finish().expect("gzip into memory")
}

/// Writes `bytes` to `path` atomically: a temporary file beside it, then a rename, so a reader
/// (or a resumed run) never sees a partial file. Creates the parent folders.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let io = |e: std::io::Error| Error::Io {
        path: path.to_path_buf(),
        source: e,
    };
    if let Some(parent) = path.parent() {
        fs::create_dir_all(parent).map_err(io)?;
    }
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(format!(".tmp{}", std::process::id()));
    let tmp = PathBuf::from(tmp);
    let res = (|| {
        let mut f = fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        fs::rename(&tmp, path)
    })();
    if res.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    res.map_err(io)
}

/// Writes one habitat episode file (`{"episodes": [...]}`, gzipped) atomically.
pub fn write_episodes_file(path: &Path, episodes: &[Episode]) -> Result<()> {
    let json = to_json(episodes).map_err(|e| match e {
        Error::Json { source, .. } => Error::Json {
            path: path.to_path_buf(),
            source,
        },
        other => other,
    })?;
    write_atomic(path, &gzip_bytes(&json))
}

/// Reads one habitat episode file (`json.gz`, or plain `.json`), naming the file in any error.
pub fn read_episodes_file(path: &Path) -> Result<Vec<Episode>> {
    let raw = fs::read(path).map_err(|e| Error::Io {
        path: path.to_path_buf(),
        source: e,
    })?;
    let json = if raw.starts_with(&[0x1f, 0x8b]) {
        let mut out = Vec::with_capacity(raw.len() * 8);
        flate2::read::MultiGzDecoder::new(&raw[..])
            .read_to_end(&mut out)
            .map_err(|source| Error::Gzip {
                path: path.to_path_buf(),
                source,
            })?;
        out
    } else if path.extension().is_some_and(|x| x == "gz") {
        return Err(Error::NotGzip {
            path: path.to_path_buf(),
        });
    } else {
        raw
    };
    let file: EpisodesFile<Vec<Episode>> =
        serde_json::from_slice(&json).map_err(|source| Error::Json {
            path: path.to_path_buf(),
            source,
        })?;
    Ok(file.episodes)
}

/// Writes a split's top-level file holding `{"episodes": []}` (the content files hold the
/// episodes), atomically.
pub fn write_split_file(root: &Path, split: &str) -> Result<()> {
    write_episodes_file(&split_file_path(root, split), &[])
}

/// Loads every episode of a split, as habitat's `PointNavDatasetV1` does: when
/// `{split}/content/` exists, all its `*.json.gz` files in name order (the top-level file only
/// has to exist); otherwise the episodes of the top-level file.
pub fn load_split(root: &Path, split: &str) -> Result<Vec<Episode>> {
    let top = split_file_path(root, split);
    let dir = content_dir(root, split);
    if dir.is_dir() {
        if !top.is_file() {
            return Err(Error::MissingSplitFile { path: top });
        }
        let mut episodes = Vec::new();
        for path in list_content_files(&dir)? {
            episodes.extend(read_episodes_file(&path)?);
        }
        Ok(episodes)
    } else if top.is_file() {
        read_episodes_file(&top)
    } else {
        Err(Error::MissingSplitFile { path: top })
    }
}

/// The `*.json.gz` files of a content folder, sorted by name.
pub fn list_content_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let io = |e: std::io::Error| Error::Io {
        path: dir.to_path_buf(),
        source: e,
    };
    let mut files = Vec::new();
    for entry in fs::read_dir(dir).map_err(io)? {
        let path = entry.map_err(io)?.path();
        let is_gz = path
            .file_name()
            .and_then(|n| n.to_str())
            .is_some_and(|n| n.ends_with(".json.gz"));
        if is_gz && path.is_file() {
            files.push(path);
        }
    }
    files.sort();
    Ok(files)
}

/// Habitat's default scene prefix, stripped from scene ids before joining (as habitat does).
pub const DEFAULT_SCENE_PATH_PREFIX: &str = "data/scene_datasets/";

/// Resolves an episode's `scene_id` to a file, habitat's rule: an absolute id is returned as is;
/// otherwise `data/scene_datasets/` is stripped and the rest joined to `scenes_dir`.
///
/// For the procedural datasets `gen-hm3ds` writes, `scenes_dir` is the dataset root (the house
/// GLBs lie in `{root}/procedural/`); for HM3D it is the folder holding the HM3D folder (ids
/// start with that folder's name, e.g. `hm3d/train/00000-kfPV7w3FaU5/kfPV7w3FaU5.basis.glb`).
pub fn resolve_scene_path(scenes_dir: &Path, scene_id: &str) -> PathBuf {
    let p = Path::new(scene_id);
    if p.is_absolute() {
        return p.to_path_buf();
    }
    let rel = scene_id
        .strip_prefix(DEFAULT_SCENE_PATH_PREFIX)
        .unwrap_or(scene_id);
    scenes_dir.join(rel)
}
