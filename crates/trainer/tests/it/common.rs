use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use episodes::{DatasetConfig, EpisodeCounts, generate_dataset, procedural_jobs};
use runtime::{Preset, TrainConfig, preset_config};
use trainer::TrainOptions;

/// A tiny procedural dataset (one train house, one val house), generated once per test run.
pub fn dataset() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("trainer-it-dataset");
        if !dir.join("train/train.json.gz").is_file() {
            let houses = EpisodeCounts {
                train: 1,
                val: 1,
                test: 0,
            };
            let counts = EpisodeCounts {
                train: 40,
                val: 10,
                test: 0,
            };
            let jobs = procedural_jobs(&houses, &counts, 7);
            generate_dataset(&jobs, &dir, &DatasetConfig::default(), &|_| {})
                .expect("dataset generates");
        }
        dir
    })
}

/// 2 envs, 36×36 images, a 16-wide network, rollouts of 8 steps: a few updates in seconds.
pub fn tiny_config() -> TrainConfig {
    let mut c = preset_config(Preset::Quickstart, "proximity_aux").expect("preset");
    c.num_envs = 2;
    // RL alone: the quickstart's imitation warm-up is tested in imitation.rs
    c.imitation = runtime::ImitationConfig::default();
    c.policy.image_size = (36, 36);
    c.camera.width = 36;
    c.camera.height = 36;
    c.policy.hidden = 16;
    c.policy.visual_features = 16;
    c.policy.goal_embed = 8;
    c.policy.prev_action_embed = 8;
    c.ppo.num_steps = 8;
    c.ppo.ppo_epoch = 2;
    c.backend = render::Backend::Raycast;
    c.total_steps = 1_000_000;
    c.checkpoint_interval = 1;
    c.keep_checkpoints = 0;
    c.eval.episodes = 0;
    c.dataset.root = dataset().to_path_buf();
    c.dataset.max_geodesic_m = 0.0;
    c.validate().expect("tiny config is valid");
    c
}

/// A fresh, empty run folder named after the test.
pub fn run_dir(name: &str) -> PathBuf {
    let d = PathBuf::from(env!("CARGO_TARGET_TMPDIR"))
        .join("trainer-it-runs")
        .join(name);
    let _ = std::fs::remove_dir_all(&d);
    d
}

pub fn opts(dir: &Path, resume: bool, updates: u64) -> TrainOptions {
    let mut o = TrainOptions::new(dir);
    o.resume = resume;
    o.max_updates = Some(updates);
    o.quiet = true;
    o
}
