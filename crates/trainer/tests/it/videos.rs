//! The final evaluation's episode videos and trajectory log (`eval.videos`, issue 18 part 3):
//! `eval_end/video_K.gif` for the first episodes in split order, every episode's log in
//! `eval_end/trajectories.jsonl`, and the same numbers as an evaluation without them.

use std::sync::Arc;

use image::AnimationDecoder;
use render::video::frame_steps;
use trainer::train;

use crate::common::{opts, run_dir, tiny_config};

fn gif_frames(path: &std::path::Path) -> usize {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    image::codecs::gif::GifDecoder::new(std::io::Cursor::new(bytes))
        .expect("a GIF")
        .into_frames()
        .collect_frames()
        .expect("the GIF decodes")
        .len()
}

/// The tiny run, finished by one update of 2 envs × 8 steps (so its final evaluation runs), then
/// evaluated on `episodes` val episodes of at most `max_steps` with `videos` videos.
fn one_update_then(max_steps: u32, episodes: usize, videos: usize) -> runtime::TrainConfig {
    let mut cfg = tiny_config();
    cfg.task.max_steps = max_steps;
    cfg.total_steps = 16;
    cfg.eval.episodes = episodes;
    cfg.eval.at_start = false;
    cfg.eval.at_end = true;
    cfg.eval.videos = videos;
    cfg
}

#[test]
fn the_final_evaluation_writes_videos_of_its_first_episodes_and_every_log() {
    let cfg = one_update_then(25, 3, 2);
    let dir = run_dir("videos");
    // a video of an earlier final evaluation in the folder is not left beside the new ones
    std::fs::create_dir_all(dir.join("eval_end")).unwrap();
    std::fs::write(dir.join("eval_end/video_5.gif"), b"old").unwrap();
    let mut o = opts(&dir, false, u64::MAX);
    o.max_updates = None;
    let s = train(&cfg, &o).expect("the run and its final evaluation");
    let end = s.eval_end.expect("final evaluation");
    assert_eq!(end.episodes, 3);

    let out = dir.join("eval_end");
    let text = std::fs::read_to_string(out.join("trajectories.jsonl")).expect("the logs");
    let logs: Vec<task::EpisodeLog> = text
        .lines()
        .map(|l| serde_json::from_str(l).expect("a schema line"))
        .collect();
    // every evaluated episode, in split order: the val split's first three
    let data = runtime::load_dataset(&cfg.dataset, "val", &cfg.task).unwrap();
    let ids: Vec<&str> = logs.iter().map(|l| l.episode_id.as_str()).collect();
    let want: Vec<&str> = data.episodes[..3]
        .iter()
        .map(|e| e.episode_id.as_str())
        .collect();
    assert_eq!(ids, want);
    // the logs tell the numbers eval.jsonl has
    let success = logs.iter().filter(|l| l.success).count() as f64 / 3.0;
    let hit = logs.iter().filter(|l| l.human_collision).count() as f64 / 3.0;
    assert_eq!((success, hit), (end.success, end.human_collision));
    for l in &logs {
        assert_eq!(l.seed, Some(cfg.seed ^ 0xe7a1));
        assert!(l.agent.as_deref().is_some_and(|a| a.contains("videos")));
    }
    // one video per asked-for episode, one frame per logged step (capped), animated
    for (k, log) in logs[..2].iter().enumerate() {
        let n = gif_frames(&out.join(format!("video_{k}.gif")));
        assert_eq!(n, frame_steps(log.steps.len(), 120).len(), "video_{k}");
        assert!(n > 1, "video_{k}: {n} frame(s)");
    }
    assert!(!out.join("video_2.gif").exists(), "two videos asked for");
    assert!(
        !out.join("video_5.gif").exists(),
        "the earlier video is removed"
    );

    // --overwrite clears the folder with the rest of the run
    let mut o = opts(&dir, false, u64::MAX);
    o.overwrite = true;
    o.max_updates = Some(0);
    train(&cfg, &o).expect("overwrite, no update");
    assert!(!out.exists(), "eval_end/ removed by --overwrite");
}

/// The trainer's evaluation numbers are its logs' measures: every episode is logged, in
/// split order, and the rates and lengths recounted from the logs are the reported ones.
#[test]
fn the_evaluation_numbers_are_its_logs_measures() {
    let mut cfg = tiny_config();
    cfg.task.max_steps = 30;
    let data = Arc::new(runtime::load_dataset(&cfg.dataset, "val", &cfg.task).expect("val"));
    let (_, policy) =
        runtime::build_policy(&cfg.policy, 1, &candle_core::Device::Cpu).expect("policy");
    let plan = trainer::EvalPlan {
        episodes: 5,
        deterministic: false,
        seed: 3,
    };
    let plain = trainer::evaluate(&policy, &cfg, data.clone(), plan).expect("eval");
    let (logged, logs) = trainer::evaluate_logged(&policy, &cfg, data.clone(), plan).expect("eval");
    assert_eq!(plain, logged);
    let ids: Vec<&str> = logs.iter().map(|l| l.episode_id.as_str()).collect();
    let split: Vec<&str> = data.episodes[..5]
        .iter()
        .map(|e| e.episode_id.as_str())
        .collect();
    assert_eq!(ids, split, "every episode logged, in split order");
    let rate =
        |f: &dyn Fn(&task::EpisodeLog) -> bool| logs.iter().filter(|l| f(l)).count() as f64 / 5.0;
    assert_eq!(rate(&|l| l.success), logged.success);
    assert_eq!(rate(&|l| l.human_collision), logged.human_collision);
    let steps: usize = logs.iter().map(|l| l.steps.len() - 1).sum();
    assert_eq!(steps as f64 / 5.0, logged.steps);
}

#[test]
fn a_video_that_cannot_be_written_loses_neither_the_run_nor_its_numbers() {
    let cfg = one_update_then(20, 2, 1);
    let dir = run_dir("videos-unwritable");
    std::fs::create_dir_all(&dir).unwrap();
    // a file where the folder should go: eval_end/ cannot be created
    std::fs::write(dir.join("eval_end"), b"in the way").unwrap();
    let mut o = opts(&dir, false, u64::MAX);
    o.max_updates = None;
    let s = train(&cfg, &o).expect("the run finishes");
    assert_eq!(s.eval_end.expect("final evaluation").episodes, 2);
    let eval = std::fs::read_to_string(dir.join("eval.jsonl")).unwrap();
    assert!(eval.contains("\"when\":\"end\""), "{eval}");
    assert!(s.last_checkpoint.is_some_and(|p| p.is_file()));
    assert_eq!(std::fs::read(dir.join("eval_end")).unwrap(), b"in the way");
}
