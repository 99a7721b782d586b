//! Which scenes a scenes folder holds, whatever its layout, and the split of each.
//!
//! Layouts (habitat's usual `data/scene_datasets/{dataset}/…`; the folder given is the
//! `{dataset}` one, so every `scene_id` is `{dataset}/{path below it}` and resolves against
//! its parent, habitat's `scenes_dir`):
//! - **HM3D**: folders `NNNNN-id` (at any depth, e.g. under `train/`, `val/`) holding
//!   `id.basis.glb` (preferred) or `id.glb`; scene name `NNNNN-id`.
//! - **MP3D**: folders `id` holding `id.glb`; scene name `id`.
//! - **flat** (Gibson, the habitat test scenes, any folder of meshes): `*.glb` / `*.gltf` /
//!   `*.obj` files at any depth; scene name = the file stem.
//!
//! Habitat's side files are not scenes: `*.navmesh`, `*.semantic.glb`, `*_semantic.*`, `*.house`.
//!
//! Splits, first match wins: the split list (val / test names); HM3D's numbering (0–799
//! train, 800–829 val, 830–899 test; by number alone only when the lists are empty) for names
//! `NNNNN-id`; a `train` / `val` / `test` folder the scene lies under; else train.

use std::collections::BTreeSet;
use std::fs;
use std::path::{Path, PathBuf};

use crate::dataset::{EpisodeCounts, SceneJob, SceneSource, SkippedScene, Split, SplitList};
use crate::{Error, Result};

/// How a scene sits in the scenes folder (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum SceneLayout {
    /// `NNNNN-id/id.basis.glb`.
    Hm3d,
    /// `id/id.glb`.
    Mp3d,
    /// A mesh file named for its scene.
    Flat,
}

impl SceneLayout {
    /// Lower-case name for messages.
    pub fn as_str(self) -> &'static str {
        match self {
            SceneLayout::Hm3d => "hm3d",
            SceneLayout::Mp3d => "mp3d",
            SceneLayout::Flat => "flat",
        }
    }
}

/// What [`discover_scenes`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct FoundScenes {
    /// One job per scene, sorted by split, then name.
    pub jobs: Vec<SceneJob>,
    /// The layout of each job (parallel to `jobs`).
    pub layouts: Vec<SceneLayout>,
    /// Scenes (or HM3D folders) not turned into jobs, and why.
    pub skipped: Vec<SkippedScene>,
}

/// Mesh extensions, most preferred first (HM3D ships both `.basis.glb` and `.glb`).
const MESH_EXTS: [&str; 4] = ["basis.glb", "glb", "gltf", "obj"];
/// Deepest folder level searched below the scenes folder.
const MAX_DEPTH: usize = 5;

/// Finds the scenes under `dir` in any of the layouts of the module docs. Scene ids are
/// `{dir name}/{path relative to dir}`, so `dir`'s parent is habitat's `scenes_dir`. Each scene
/// name appears once (the first path in sort order; later ones are skipped as duplicates).
pub fn discover_scenes(
    dir: &Path,
    splits: &SplitList,
    counts: &EpisodeCounts,
) -> Result<FoundScenes> {
    let mut found = Vec::new();
    let mut skipped = Vec::new();
    walk(dir, 0, &mut found, &mut skipped)?;
    found.sort_by(|a, b| a.mesh.cmp(&b.mesh));
    let prefix = dir
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or("scenes")
        .to_string();
    let mut seen = BTreeSet::new();
    let mut jobs: Vec<(SceneJob, SceneLayout)> = Vec::new();
    for f in found {
        let rel = f.mesh.strip_prefix(dir).unwrap_or(&f.mesh);
        let parts: Vec<String> = rel
            .components()
            .map(|c| c.as_os_str().to_string_lossy().into_owned())
            .collect();
        let Some(split) = split_of(splits, &f.name, f.layout, &parts) else {
            skipped.push(SkippedScene {
                path: f.mesh,
                reason: "not in any HM3D-S split".into(),
            });
            continue;
        };
        if !seen.insert(f.name.clone()) {
            skipped.push(SkippedScene {
                path: f.mesh,
                reason: format!("duplicate scene name {}", f.name),
            });
            continue;
        }
        jobs.push((
            SceneJob {
                split,
                name: f.name,
                scene_id: format!("{prefix}/{}", parts.join("/")),
                source: SceneSource::File(f.mesh),
                episodes: counts.of(split),
            },
            f.layout,
        ));
    }
    jobs.sort_by(|a, b| (a.0.split, &a.0.name).cmp(&(b.0.split, &b.0.name)));
    let (jobs, layouts) = jobs.into_iter().unzip();
    Ok(FoundScenes {
        jobs,
        layouts,
        skipped,
    })
}

/// The split of scene `name` whose mesh lies at `parts` (path components below the scenes
/// folder), by the rules of the module docs; `None`: an HM3D number outside every split.
fn split_of(
    splits: &SplitList,
    name: &str,
    layout: SceneLayout,
    parts: &[String],
) -> Option<Split> {
    if layout == SceneLayout::Hm3d {
        return splits.split_of(name);
    }
    if splits.val.contains(name) {
        return Some(Split::Val);
    }
    if splits.test.contains(name) {
        return Some(Split::Test);
    }
    let folders = &parts[..parts.len().saturating_sub(1)];
    let by_folder = folders.iter().find_map(|p| match p.as_str() {
        "train" => Some(Split::Train),
        "val" => Some(Split::Val),
        "test" => Some(Split::Test),
        _ => None,
    });
    Some(by_folder.unwrap_or(Split::Train))
}

struct Found {
    name: String,
    mesh: PathBuf,
    layout: SceneLayout,
}

fn is_hm3d_folder_name(name: &str) -> bool {
    let Some((num, id)) = name.split_once('-') else {
        return false;
    };
    num.len() == 5 && num.bytes().all(|b| b.is_ascii_digit()) && !id.is_empty()
}

/// `(stem, extension rank)` of a mesh file name, `None` for other files and habitat's side files.
fn mesh_stem(file: &str) -> Option<(&str, usize)> {
    let (rank, stem) = MESH_EXTS
        .iter()
        .enumerate()
        .find_map(|(r, ext)| Some((r, file.strip_suffix(ext)?.strip_suffix('.')?)))?;
    let side = stem.is_empty() || stem.ends_with(".semantic") || stem.ends_with("_semantic");
    (!side).then_some((stem, rank))
}

fn walk(
    dir: &Path,
    depth: usize,
    found: &mut Vec<Found>,
    skipped: &mut Vec<SkippedScene>,
) -> Result<()> {
    let io = |e: std::io::Error| Error::Io {
        path: dir.to_path_buf(),
        source: e,
    };
    let mut entries: Vec<PathBuf> = fs::read_dir(dir)
        .map_err(io)?
        .map(|e| e.map(|e| e.path()).map_err(io))
        .collect::<Result<_>>()?;
    entries.sort();
    let name_of = |p: &Path| {
        p.file_name()
            .and_then(|n| n.to_str())
            .unwrap_or_default()
            .to_string()
    };
    let here = name_of(dir);
    // mesh files of this folder, one per stem (the preferred extension)
    let mut meshes: Vec<(String, usize, PathBuf)> = Vec::new();
    for p in entries.iter().filter(|p| p.is_file()) {
        let file = name_of(p);
        let Some((stem, rank)) = mesh_stem(&file) else {
            continue;
        };
        match meshes.iter_mut().find(|m| m.0 == stem) {
            Some(m) if rank < m.1 => *m = (stem.to_string(), rank, p.clone()),
            Some(_) => {}
            None => meshes.push((stem.to_string(), rank, p.clone())),
        }
    }
    if depth > 0 && is_hm3d_folder_name(&here) {
        let id = here.split_once('-').map_or("", |(_, id)| id);
        match meshes.into_iter().find(|m| m.0 == id && m.1 <= 1) {
            Some(m) => found.push(Found {
                name: here,
                mesh: m.2,
                layout: SceneLayout::Hm3d,
            }),
            None => skipped.push(SkippedScene {
                path: dir.to_path_buf(),
                reason: format!("no {id}.basis.glb or {id}.glb"),
            }),
        }
        return Ok(());
    }
    for (stem, _, mesh) in meshes {
        let layout = if depth > 0 && stem == here {
            SceneLayout::Mp3d
        } else {
            SceneLayout::Flat
        };
        found.push(Found {
            name: stem,
            mesh,
            layout,
        });
    }
    if depth < MAX_DEPTH {
        for p in entries.iter().filter(|p| p.is_dir()) {
            walk(p, depth + 1, found, skipped)?;
        }
    }
    Ok(())
}
