//! What the final evaluation leaves besides its numbers (with `eval.videos` > 0): in
//! `RUN_DIR/eval_end/`,
//!
//! - `trajectories.jsonl`: every evaluated episode's trajectory log (docs/TRAJECTORY_SCHEMA.md),
//!   so `evaluator score RUN_DIR/eval_end/trajectories.jsonl` gives the full report of the run's
//!   final policy without evaluating it again;
//! - `video_K.gif`: the first `eval.videos` episodes in split order as animations (RGB | depth
//!   | top-down map, captioned; [`render::video`]), `K` = 0, 1, ….
//!
//! Every file is written atomically, and the videos of an earlier final evaluation of the same
//! run folder are removed first, so the folder always shows one evaluation.

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

use render::video::{EpisodeTrack, VideoConfig, episode_videos};
use scene::Scene;

use crate::{Result, TrainError};

/// Is `name` one of this module's videos (`video_K.gif`)?
fn is_video(name: &str) -> bool {
    name.strip_prefix("video_")
        .and_then(|r| r.strip_suffix(".gif"))
        .is_some_and(|k| !k.is_empty() && k.bytes().all(|b| b.is_ascii_digit()))
}

/// Writes `logs` (split order, each labelled with `agent` and `seed`) and the videos of the
/// first `videos` of them, rendered with `backend`, into `dir`; says what it wrote.
pub fn write(
    dir: &Path,
    mut logs: Vec<task::EpisodeLog>,
    scenes: &HashMap<String, Arc<Scene>>,
    backend: render::Backend,
    videos: usize,
    (agent, seed): (&str, u64),
    say: &dyn Fn(String),
) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(TrainError::io(dir, "cannot create the folder: "))?;
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        if is_video(&e.file_name().to_string_lossy()) {
            let p = e.path();
            std::fs::remove_file(&p)
                .map_err(TrainError::io(&p, "cannot remove an earlier video: "))?;
        }
    }
    let mut jsonl = Vec::new();
    for log in &mut logs {
        log.agent.get_or_insert_with(|| agent.to_string());
        log.seed.get_or_insert(seed);
        task::log::write_json_line(log, &mut jsonl)?;
    }
    let path = dir.join("trajectories.jsonl");
    ppo::write_atomic(&path, &jsonl)?;

    let vcfg = VideoConfig::default();
    let (mut sensor, _) =
        render::create_sensor(backend, vcfg.camera).map_err(runtime::RuntimeError::from)?;
    let tracks: Vec<EpisodeTrack> = logs.iter().map(EpisodeTrack::of_log).collect();
    let made = episode_videos(sensor.as_mut(), scenes, &tracks, videos, &vcfg)
        .map_err(runtime::RuntimeError::from)?;
    for (k, (i, gif)) in made.iter().enumerate() {
        let log = &logs[*i];
        let outcome = tracks[*i].outcome();
        let file = dir.join(format!("video_{k}.gif"));
        ppo::write_atomic(&file, gif)?;
        say(format!(
            "eval: {}: scene {} episode {} ({outcome}, {} steps)",
            file.display(),
            log.scene_id,
            log.episode_id,
            log.steps.len().saturating_sub(1)
        ));
    }
    say(format!(
        "eval: {} episode logs in {} (score them with `evaluator score`)",
        logs.len(),
        path.display()
    ));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::is_video;

    #[test]
    fn only_numbered_gifs_are_videos() {
        assert!(is_video("video_0.gif") && is_video("video_12.gif"));
        for n in [
            "video_.gif",
            "video_a.gif",
            "video_0.png",
            "my_video_0.gif",
            "curve.png",
        ] {
            assert!(!is_video(n), "{n}");
        }
    }
}
