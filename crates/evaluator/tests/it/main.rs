//! Integration tests of the evaluator library: end to end on the shipped test split, bad
//! checkpoints, atomic report folders that never replace a non-report, a trained checkpoint,
//! and the Chromium check.

mod checkpoint;
mod end_to_end;
mod floors;
mod heldout;
mod out_dir;
mod people;
mod pooled;
mod pooling;
mod report_check;
mod report_format;
mod score;
mod titles;
mod video;

use std::path::{Path, PathBuf};

/// The shipped procedural dataset.
pub fn dataset() -> PathBuf {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/hm3ds")).to_path_buf()
}

/// A fresh scratch folder named after the test.
pub fn scratch(name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join("evaluator-it")
        .join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("scratch folder");
    d
}
