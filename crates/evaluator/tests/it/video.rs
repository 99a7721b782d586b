//! Episode videos (issue 18 part 3): an animated GIF per episode in the report folder and
//! inlined in `index.html`, decoded here frame by frame.

use evaluator::{AgentSpec, EvalConfig, evaluate};
use image::AnimationDecoder;
use render::video::frame_steps;

use crate::{dataset, scratch};

#[test]
fn the_report_embeds_an_animated_video_of_the_episode() {
    let dir = scratch("videos");
    let out = dir.join("report");
    let got = evaluate(&EvalConfig {
        agents: vec![AgentSpec::Scripted("oracle".into())],
        dataset: dataset(),
        episodes: Some(2),
        seeds: 1,
        videos: 1,
        backend: render::Backend::Raycast,
        out: out.clone(),
        ..EvalConfig::default()
    })
    .expect("evaluation with a video runs");
    let gif = std::fs::read(out.join("video_0.gif")).expect("video_0.gif written");
    assert!(!out.join("video_1.gif").exists(), "one video asked for");
    let frames = image::codecs::gif::GifDecoder::new(std::io::Cursor::new(&gif))
        .unwrap()
        .into_frames()
        .collect_frames()
        .expect("the GIF decodes");
    // one frame per logged step (records t = 0..=steps), thinned past the 120-frame cap
    let logs = encounters::read_jsonl(out.join("trajectories.jsonl")).unwrap();
    assert_eq!(frames.len(), frame_steps(logs[0].steps.len(), 120).len());
    assert!(frames.len() > 1, "an animation: {} frame(s)", frames.len());
    // RGB | depth | map over a caption strip: the agents' 64×64 camera shown 4× (256×256
    // panels), not a 160×120 thumbnail
    let (w, h) = frames[0].buffer().dimensions();
    assert_eq!((w, h), (3 * 256, 256 + render::video::CAPTION_PX));
    // the first and last frames differ (the agent moved), and the RGB panel is not blank
    let (a, b) = (frames[0].buffer(), frames[frames.len() - 1].buffer());
    assert_ne!(a.as_raw(), b.as_raw());
    let lit = (0..256)
        .flat_map(|x| (0..256).map(move |y| (x, y)))
        .filter(|&(x, y)| a.get_pixel(x, y).0[..3] != [255, 255, 255])
        .count();
    assert!(lit > 256 * 256 / 2, "RGB panel mostly drawn: {lit}");
    let html = std::fs::read_to_string(out.join("index.html")).unwrap();
    assert!(html.contains("class=\"video\"") && html.contains("data:image/gif;base64,"));
    assert!(html.contains("Episode video: oracle"));
    assert_eq!(got.report.agents.len(), 1);
}

/// `evaluator score --scenes-dir --videos`: logs scored with their scenes get the same videos
/// and walled maps as the evaluation that wrote them, byte for byte; without the scenes the
/// maps have no walls, and videos are refused.
#[test]
fn scored_logs_with_their_scenes_get_the_evaluations_videos_and_maps() {
    let dir = scratch("score_videos");
    let run = dir.join("run");
    evaluate(&EvalConfig {
        agents: vec![AgentSpec::Scripted("oracle".into())],
        dataset: dataset(),
        episodes: Some(30),
        seeds: 1,
        videos: 1,
        backend: render::Backend::Raycast,
        out: run.clone(),
        ..EvalConfig::default()
    })
    .expect("evaluation");
    let logs = vec![run.join("trajectories.jsonl")];
    let scored = dir.join("scored");
    evaluator::score_logs(&evaluator::ScoreConfig {
        logs: logs.clone(),
        out: scored.clone(),
        scenes_dir: Some(dataset()),
        videos: 1,
        backend: render::Backend::Raycast,
        ..evaluator::ScoreConfig::default()
    })
    .expect("scored with scenes");
    let read = |d: &std::path::Path, f: &str| std::fs::read(d.join(f)).unwrap();
    assert_eq!(read(&run, "video_0.gif"), read(&scored, "video_0.gif"));
    let maps: Vec<String> = std::fs::read_dir(&run)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("map_"))
        .collect();
    assert!(
        !maps.is_empty(),
        "the oracle meets people in the 30 val episodes"
    );
    for m in &maps {
        assert_eq!(read(&run, m), read(&scored, m), "{m}");
    }
    // without the scenes: no walls (another picture), and no videos
    let bare = dir.join("bare");
    evaluator::score_logs(&evaluator::ScoreConfig {
        logs: logs.clone(),
        out: bare.clone(),
        ..evaluator::ScoreConfig::default()
    })
    .expect("scored without scenes");
    assert_ne!(read(&run, &maps[0]), read(&bare, &maps[0]));
    assert!(!bare.join("video_0.gif").exists());
    let e = evaluator::score_logs(&evaluator::ScoreConfig {
        logs,
        out: dir.join("refused"),
        videos: 1,
        ..evaluator::ScoreConfig::default()
    })
    .unwrap_err()
    .to_string();
    assert!(e.contains("--scenes-dir") && !e.contains('\n'), "{e}");
    assert!(!dir.join("refused").exists());
}

/// `--videos-of failures|collisions|encounters`: the videos are of the episodes chosen, and
/// their titles say why.
#[test]
fn videos_of_chooses_the_episodes() {
    let dir = scratch("videos_of");
    let run = |select: evaluator::VideoSelect, name: &str| {
        let out = dir.join(name);
        evaluate(&EvalConfig {
            agents: vec![AgentSpec::Scripted("random".into())],
            dataset: dataset(),
            episodes: Some(12),
            seeds: 1,
            videos: 1,
            videos_of: select,
            backend: render::Backend::Raycast,
            out: out.clone(),
            ..EvalConfig::default()
        })
        .expect("evaluation with videos");
        let logs = encounters::read_jsonl(out.join("trajectories.jsonl")).unwrap();
        let html = std::fs::read_to_string(out.join("index.html")).unwrap();
        (logs, html, out)
    };
    // the random agent fails every episode: the first failure is the first episode
    let (logs, html, out) = run(evaluator::VideoSelect::Failures, "failures");
    assert!(logs.iter().all(|l| !l.success));
    assert!(
        html.contains("Episode video (failure): random"),
        "failure title"
    );
    assert!(out.join("video_0.gif").is_file() && !out.join("video_1.gif").exists());
    // collisions: a video only when some episode ended by a collision, and then of it
    let (logs, html, out) = run(evaluator::VideoSelect::Collisions, "collisions");
    let first = logs.iter().position(|l| l.human_collision);
    assert_eq!(out.join("video_0.gif").is_file(), first.is_some());
    if let Some(i) = first {
        let label = evaluator::plot::episode_label(&logs[i]);
        assert!(html.contains(&format!("Episode video (collision): random - {label}")));
    }
    // encounters: at most one per class, titled with its class
    let (_, html, _) = run(evaluator::VideoSelect::Encounters, "encounters");
    let n = html.matches("Episode video (").count();
    assert!(n <= 4, "{n} videos");
    assert!(
        !html.contains("Episode video: random"),
        "no untitled choice"
    );
    assert_eq!("encounters".parse(), Ok(evaluator::VideoSelect::Encounters));
    let e = "worst".parse::<evaluator::VideoSelect>().unwrap_err();
    assert!(e.contains("worst") && e.contains("failures"), "{e}");
}
