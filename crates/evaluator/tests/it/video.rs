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
    // RGB | depth | map over a caption strip, 160×120 panels
    let (w, h) = frames[0].buffer().dimensions();
    assert_eq!((w, h), (480, 142));
    // the first and last frames differ (the agent moved), and the RGB panel is not blank
    let (a, b) = (frames[0].buffer(), frames[frames.len() - 1].buffer());
    assert_ne!(a.as_raw(), b.as_raw());
    let lit = (0..160)
        .flat_map(|x| (0..120).map(move |y| (x, y)))
        .filter(|&(x, y)| a.get_pixel(x, y).0[..3] != [255, 255, 255])
        .count();
    assert!(lit > 160 * 120 / 2, "RGB panel mostly drawn: {lit}");
    let html = std::fs::read_to_string(out.join("index.html")).unwrap();
    assert!(html.contains("class=\"video\"") && html.contains("data:image/gif;base64,"));
    assert!(html.contains("Episode video: oracle"));
    assert_eq!(got.report.agents.len(), 1);
}
