//! The regression guard for learning itself: a short run (bounded by environment steps, not by
//! time) on an easy configuration must end clearly above the untrained policy. Easy: plain
//! PointNav (no people) to goals 1–3 m away in one procedural house, the depth-only `baseline`
//! model at 36×36, evaluated with the Gaussian mean on the same short episodes. Measured when
//! written (docs/LEARNING.md): success 0.000 → 0.475, return −0.90 → 5.36; the bounds below
//! are about half of that, so the test fails on broken learning, not on noise.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use episodes::{DatasetConfig, EpisodeCounts, generate_dataset, procedural_jobs};
use runtime::{PeopleMode, Preset, TrainConfig, preset_config};
use trainer::train;

use crate::common::{opts, run_dir};

/// One house, 60 training episodes with goals 1–3 m from the start.
pub(crate) fn easy_dataset() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("trainer-it-easy-dataset");
        if !dir.join("train/train.json.gz").is_file() {
            let houses = EpisodeCounts {
                train: 1,
                val: 0,
                test: 0,
            };
            let counts = EpisodeCounts {
                train: 60,
                val: 0,
                test: 0,
            };
            let mut cfg = DatasetConfig::default();
            cfg.generator.rules.min_geodesic_m = 1.0;
            cfg.generator.rules.max_geodesic_m = 3.0;
            let jobs = procedural_jobs(&houses, &counts, 11);
            generate_dataset(&jobs, &dir, &cfg, &|_| {}).expect("dataset generates");
        }
        dir
    })
}

/// The easy configuration: the depth-only `baseline` at 36×36, 8 environments × 32 steps,
/// no people, 60-step episodes, evaluated with the Gaussian mean on `eval_episodes` training
/// episodes before and after `total_steps` steps.
pub(crate) fn easy_config(seed: u64, total_steps: u64, eval_episodes: usize) -> TrainConfig {
    let mut c = preset_config(Preset::Quickstart, "baseline").expect("preset");
    // the guard is for RL itself: no imitation warm-up
    c.imitation = runtime::ImitationConfig::default();
    c.seed = seed;
    c.num_envs = 8;
    c.policy.image_size = (36, 36);
    c.camera.width = 36;
    c.camera.height = 36;
    c.policy.hidden = 32;
    c.policy.visual_features = 32;
    c.ppo.num_steps = 32;
    c.backend = render::Backend::Raycast;
    c.task.max_steps = 60;
    c.total_steps = total_steps;
    c.checkpoint_interval = 0;
    c.dataset.root = easy_dataset().to_path_buf();
    c.dataset.max_geodesic_m = 0.0;
    c.dataset.people = PeopleMode::None;
    c.eval.split = "train".into();
    c.eval.episodes = eval_episodes;
    c.eval.at_start = true;
    c.eval.at_end = true;
    c
}

#[test]
fn a_short_run_on_easy_pointnav_beats_the_untrained_policy() {
    let c = easy_config(3, 16_384, 40);
    c.validate().expect("easy config is valid");
    let dir = run_dir("learning-easy");
    let mut o = opts(&dir, false, u64::MAX);
    o.max_updates = None;
    let s = train(&c, &o).expect("training runs");
    let (start, end) = (
        s.eval_start.expect("eval at start"),
        s.eval_end.expect("eval at end"),
    );
    eprintln!(
        "easy PointNav: success {:.3} -> {:.3}, SPL {:.3} -> {:.3}, return {:.2} -> {:.2} ({} steps, {:.0} s)",
        start.success, end.success, start.spl, end.spl, start.ret, end.ret, s.env_steps, s.wall_s
    );
    assert_eq!(start.episodes, 40);
    assert!(
        end.success >= start.success + 0.2 && end.success >= 0.25,
        "after {} steps the policy succeeds in {:.3} of the easy episodes, the untrained one in \
         {:.3}: learning regressed",
        s.env_steps,
        end.success,
        start.success
    );
    assert!(
        end.ret > start.ret + 2.0,
        "return {:.2} -> {:.2}",
        start.ret,
        end.ret
    );
}
