//! Integration tests of the `episodes` crate (one test binary).

mod dataset;
mod floors;
mod format;
mod generate;
mod layouts;

use std::path::{Path, PathBuf};

/// A fresh, empty scratch folder for one test.
pub fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("episodes-{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

/// The shared real-data folder (`../shared/data` from the repository root).
pub fn shared_data(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data")
        .join(rel)
}

/// A procedural house scene with the default configs.
pub fn house(seed: u64) -> scene::Scene {
    scene::Scene::procedural(
        seed,
        &scene::HouseConfig::default(),
        &scene::SceneConfig::default(),
    )
    .expect("procedural house")
}

/// Writes a Wavefront OBJ of one horizontal `w` × `d` metre floor quad at y = 0.
pub fn write_floor_obj(path: &Path, w: f32, d: f32) {
    let obj = format!("v 0 0 0\nv {w} 0 0\nv {w} 0 {d}\nv 0 0 {d}\nf 1 3 2\nf 1 4 3\n");
    std::fs::write(path, obj).expect("write obj");
}
